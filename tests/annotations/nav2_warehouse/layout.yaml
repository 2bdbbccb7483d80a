cell_size: 0.66       # metres per planning-grid cell (22 px at 0.03 m/px; whole map 46 x 77 cells)
vehicle_radius: 0.4   # metres; obstacles are inflated by this before the grid is built
reach: 1.5            # metres; a slot snaps to the nearest drivable cell within this distance (its "pick cell")
max_aisle_width: 9.0  # metres; a corridor of drivable cells whose width across is <= this counts as an aisle
# A 74 x 44 floor with 91 slots: train.preset auto takes the floor preset here (docs/results.md).
# 360 epochs (not 60), and an exact tie of the rule taught as a tie: with both, the model agrees with
# the rule on >= 99.5% of the states in every cell of 1-70 pending tasks x 2-8 vehicles (docs/results.md,
# "Nav2 coverage"). From scratch (pretrained: off): the pretrained floor model's 15-epoch fine-tune gets
# 99.41% / 99.24% in 55 s of training, short of that (docs/pretrain.md).
train: {share: true, floor_epochs: 360, ties: any, pretrained: 'off'}
# 20,000 test states per scenario (the paper has 50,000): about 35 s each to evaluate at stride 3.
gate: {eval_states: 20000}
