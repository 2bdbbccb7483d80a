"""The fleet simulator, split by concern: plan (the layout as arrays), fleet (one shift and its summary),
stats (tables and plot over seeds), scene (Foxglove scenes), run (the `simulate` command's three modes)."""
