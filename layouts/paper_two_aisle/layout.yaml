# One planning cell per pallet slot keeps the network input small (10 x 22 cells).
cell_size: 1.2
vehicle_radius: 0.4
reach: 1.3
max_aisle_width: 9.0
