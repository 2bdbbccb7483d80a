cell_size: 0.6        # metres per planning-grid cell (12 px at 0.05 m/px; building ~33 x 51 cells)
vehicle_radius: 0.4   # metres; obstacles are inflated by this before the grid is built
reach: 1.5            # metres; a slot snaps to the nearest drivable cell within this distance (its "pick cell")
# The aisles are 12 cells (7.2 m) drivable across; 9.0 would also admit the 14-cell (8.4 m) gap
# between the two loose obstacles above the racks, which joins A1 and A2 into one corridor.
max_aisle_width: 7.8  # metres; a corridor of drivable cells whose width across is <= this counts as an aisle
# A 49 x 32 floor: the default train.stride (auto) runs the highway trunk on 2 x 2 blocks here, which
# makes the default budget (up to 14 epochs, with the stop rules) affordable: about 50 s an epoch.
train: {share: true}   # one model, trained on the 5-pending states, for both scenarios
# 20,000 test states per scenario (the paper has 50,000): about 25 s each to evaluate at stride 2.
gate: {eval_states: 20000}
