cell_size: 0.66       # metres per planning-grid cell (22 px at 0.03 m/px; whole map 46 x 77 cells)
vehicle_radius: 0.4   # metres; obstacles are inflated by this before the grid is built
reach: 1.5            # metres; a slot snaps to the nearest drivable cell within this distance (its "pick cell")
max_aisle_width: 9.0  # metres; a corridor of drivable cells whose width across is <= this counts as an aisle
# A 74 x 44 floor: the default train.stride (auto) runs the highway trunk on 3 x 3 blocks here.
# One model, trained on the 5-pending states, for both scenarios; 5 epochs.
train: {epochs: 5, share: true}
gate: {eval_states: 20000}
