cell_size: 0.66       # metres per planning-grid cell (22 px at 0.03 m/px; whole map 46 x 77 cells)
vehicle_radius: 0.4   # metres; obstacles are inflated by this before the grid is built
reach: 1.5            # metres; a slot snaps to the nearest drivable cell within this distance (its "pick cell")
max_aisle_width: 9.0  # metres; a corridor of drivable cells whose width across is <= this counts as an aisle
# A 74 x 44 floor with 91 slots: train.preset auto takes the floor preset here (docs/results.md).
train: {share: true}
# 20,000 test states per scenario (the paper has 50,000): about 35 s each to evaluate at stride 3.
gate: {eval_states: 20000}
