# One planning cell per pallet slot keeps the network input small (10 x 22 cells).
cell_size: 1.2
vehicle_radius: 0.4
reach: 1.3
max_aisle_width: 9.0
# Fresh states every epoch, with every (pending count, fleet size) pair of the mixes in every epoch:
# the model meets 1-70 pending tasks and 2-8 vehicles, not only the paper's 4 vehicles with 3 or 5
# tasks. One LayerNorm over all the scorer's features ("joint"): with one per feature group, the model
# missed one more destination among 7 at 8 vehicles (docs/results.md, "Coverage").
# The network reads what orders and vehicles carry (priorities, due times, batteries: docs/attributes.md): the
# promoted model gained the attribute head, and only the head trained, so it decides every state without them
# as before.
train: {fresh: true, fleet_mix: [2, 3, 4, 5, 6, 7, 8], mix_per: batch, norm: joint, attributes: true}
