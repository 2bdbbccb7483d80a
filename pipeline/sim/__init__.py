"""The fleet simulator, split by concern: plan (the layout as arrays), fleet (one shift and its summary:
`fleet.shift`, the one entry every caller runs a shift through), traffic (the aisle_exclusive rule's holders
and queues), planner (the fleet planner behind simulate.fleet_*), stats (tables and plot over seeds), scene
(Foxglove scenes), run (the `simulate` command's three modes over `shift`: one shift, --compare, --sweep)."""
