cell_size: 0.66       # metres per planning-grid cell (22 px at 0.03 m/px; whole map 46 x 77 cells)
vehicle_radius: 0.4   # metres; obstacles are inflated by this before the grid is built
reach: 1.5            # metres; a slot snaps to the nearest drivable cell within this distance (its "pick cell")
max_aisle_width: 9.0  # metres; a corridor of drivable cells whose width across is <= this counts as an aisle
# Training on this 74 x 44 floor costs about 15x paper_two_aisle's per epoch: a shorter budget.
train: {epochs: 2, holdout: 2000}
gate: {eval_states: 20000}
