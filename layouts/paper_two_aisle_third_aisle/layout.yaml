# paper_two_aisle with a third aisle on the right (issue 12: adapting to a changed layout). One planning cell per pallet slot.
cell_size: 1.2
vehicle_radius: 0.4
reach: 1.3
max_aisle_width: 9.0
