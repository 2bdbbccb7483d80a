"""Paired single-state decision time of the floor preset with and without train.path_distance (issue 36).

    python experiments/path_decide_time.py LAYOUT_DIR [ROUNDS]

Two untrained floor-preset networks of the layout (the same seed; one with the path input), eval mode, one
torch thread, inference_mode; each round times one decision of each on the same rendered state, in
alternating order, and the 10th percentile and the median over ROUNDS (default 1,000) are printed with their
ratio (on / off), of the wall time and of the thread's CPU time (which a loaded machine's waits do not enter).
"""
import dataclasses
import sys
import time
from pathlib import Path
import numpy as np
import torch
from pipeline.artifacts.derived import grid_and_regions
from pipeline.config import load_settings
from pipeline.core.learn import build_net, model_config
from pipeline.core.states import frame_of, render, sample_states

torch.set_num_threads(1)
folder = Path(sys.argv[1])
s = load_settings(folder)
grid, regions = grid_and_regions(folder, s)
frame = frame_of(grid)
sc = s.scenarios[1]
v, p, d = sample_states(grid, sc, 64, np.random.default_rng(0))
xs = [torch.from_numpy(render(frame, v[i:i + 1], p[i:i + 1], d[i:i + 1])).float() for i in range(64)]
nets = {}
for on in (False, True):
    train = dataclasses.replace(s.train, preset="floor", attributes=False, path_distance=on)
    cfg = model_config(train, frame.shape, len(grid.task_ids))
    torch.manual_seed(0)
    nets[on] = build_net(grid, regions, frame, cfg).eval()
times = {False: [], True: []}
cpu = {False: [], True: []}     # the thread's CPU time: on a loaded machine the wall time also counts waits
with torch.inference_mode():
    for on in (False, True):
        for x in xs[:8]:
            nets[on](x)
    for r in range(int(sys.argv[2]) if len(sys.argv) > 2 else 1000):
        x = xs[r % 64]
        for on in ((False, True) if r % 2 else (True, False)):
            t0, c0 = time.perf_counter(), time.thread_time()
            nets[on](x)
            times[on].append(time.perf_counter() - t0)
            cpu[on].append(time.thread_time() - c0)
for label, got in (("wall", times), ("thread CPU", cpu)):
    for q in (10, 50):                  # the 10th percentile: the decisions least disturbed by other processes
        m = {k: 1e3 * float(np.percentile(t, q)) for k, t in got.items()}
        print(f"{folder.name} {frame.shape}: floor preset decision, {label} time, percentile {q} of {len(got[True])}: "
              f"off {m[False]:.3f} ms, on {m[True]:.3f} ms, ratio {m[True] / m[False]:.3f}")
