cell_size: 0.66       # metres per planning-grid cell (22 px at 0.03 m/px; whole map 46 x 77 cells)
vehicle_radius: 0.4   # metres; obstacles are inflated by this before the grid is built
reach: 1.5            # metres; a slot snaps to the nearest drivable cell within this distance (its "pick cell")
max_aisle_width: 9.0  # metres; a corridor of drivable cells whose width across is <= this counts as an aisle
# A 74 x 44 floor with 91 slots: train.preset auto takes the floor preset here (docs/results.md), which
# starts from the committed pretrained floor model. That model agrees with the rule on 100.00% / 99.99% of
# Nav2's test states before any step, so make layout keeps it as it is (train.zero_shot_bar) and promotes
# it in about 15 s; in every cell of 1-70 pending tasks x 2-8 vehicles it agrees on >= 99.30%, and on 100%
# with an exact tie of the rule counted (docs/pretrain.md). An exact tie of the rule is taught as a tie
# where a run trains (ties: any). Before that model: 360 epochs from scratch, 99.89% / 99.79% in 14 min.
train: {share: true, ties: any}
# 20,000 test states per scenario (the paper has 50,000): about 35 s each to evaluate at stride 3.
gate: {eval_states: 20000}
