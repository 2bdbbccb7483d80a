"""The training row quiet and beside a CPU-bound neighbour (issue 23): how each way of running torch's CPU
threads holds when another process wants a core.

Each variant trains the same network on the same states for a fixed number of batches, in a child process
of its own (the OpenMP settings are read once, when torch loads), first alone, then with one busy-loop
process beside it, then two of them started together (as two `make layout` runs would be; the slower
one's time). The variants:
  fixed     train.threads threads throughout (the product before core.threads; libgomp's default waiting)
  product   the training loop's own choice: train.threads, lowered to the cores the others leave free
            (train.threads_from_load, core.threads)
  1 thread  one intra-op thread throughout: no barrier to wait at, half the cores
  PASSIVE   train.threads threads throughout with OMP_WAIT_POLICY=PASSIVE: a waiting thread sleeps at once
Printed: each variant's quiet seconds (ratio against fixed's quiet), its busy and its pair seconds (ratios
against its own quiet; for the pair the goal is 2x, as two trainings share two cores). Nothing is asserted: the machine is shared and noisy.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

from .common import PAPER, ROOT, show

# (name, environment over the parent's, threads (0: train.threads), adapt to the load); None removes a variable
VARIANTS = (("fixed", {"OMP_WAIT_POLICY": None}, 0, False),
            ("product", {"OMP_WAIT_POLICY": None}, 0, True),
            ("1 thread", {"OMP_WAIT_POLICY": None}, 1, False),
            ("PASSIVE", {"OMP_WAIT_POLICY": "PASSIVE"}, 0, False))
NEIGHBOUR = "while True: pass"


def child(layout: str, steps: int, threads: int | None, adapt: bool) -> dict:
    """Train `steps` batches of the layout's own network on its largest scenario; returns seconds and the
    weights' digest (this process's torch, with the environment it was started with)."""
    import dataclasses
    import hashlib

    import torch

    from ...config import load_settings
    from ...core.grid import build_layout
    from ...core.batching import batchable
    from ...core.learn import batch_loss, batch_size, build_net, distance_weight, model_config
    from ...core.segmentation import segment
    from ...core.states import draw, frame_of
    from ...core.threads import Threads
    folder = Path(layout)
    settings = load_settings(folder)
    grid = build_layout(folder, settings)[0]
    frame = frame_of(grid)
    cfg = model_config(settings.train, frame.shape, len(grid.task_ids))
    governor = Threads(threads or settings.train.threads, adapt)    # as train_scenario runs it
    # the costliest states training meets: the pending mix's largest count (train.pending_mix) that the slots
    # the other vehicles leave free allow, with as many vehicles as the scenario's
    sc = max(settings.scenarios, key=lambda s: s.pending)
    most = min(max([sc.pending, *settings.train.pending_mix]), len(grid.task_ids) - sc.vehicles + 1)
    sc = dataclasses.replace(sc, pending=most)
    batch = batch_size(settings.train, cfg.preset)
    data = batchable(frame, draw(grid, sc, batch * (steps + 1), settings.seed, "train"), grid,
                     grid.dist.largest() if cfg.distance_head else None)
    torch.manual_seed(0)
    net = build_net(grid, segment(grid, settings.max_aisle_width).regions, frame, cfg)
    aux = distance_weight(net, settings.train, data)
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3)

    def step(i):
        governor.tick()
        loss = batch_loss(net, data, torch.arange(i * batch, (i + 1) * batch), cfg.preset, settings.train, aux)[0]
        opt.zero_grad()
        loss.backward()
        opt.step()
    step(0)                                                        # warm-up
    t0 = time.perf_counter()
    for i in range(1, steps + 1):
        step(i)
    seconds = time.perf_counter() - t0
    digest = hashlib.sha256(b"".join(p.detach().numpy().tobytes() for p in net.parameters())).hexdigest()[:16]
    return {"seconds": seconds, "threads": governor.most, "changes": len(governor.changes), "batch": batch,
            "preset": cfg.preset, "weights": digest}


def timed(layout: Path, steps: int, env: dict, threads: int, adapt: bool, busy: bool, runs: int = 1) -> dict:
    """`runs` child runs started together (the slowest one's figures), with a busy-loop neighbour beside them
    when `busy`."""
    full = {k: v for k, v in os.environ.items() if k not in env or env[k] is not None}
    full.update({k: v for k, v in env.items() if v is not None})
    full["PYTHONPATH"] = str(ROOT) + os.pathsep + full.get("PYTHONPATH", "")
    neighbour = subprocess.Popen([sys.executable, "-c", NEIGHBOUR]) if busy else None
    # -c, not -m: the bench package imports this module, and runpy warns when a module it runs is already loaded
    argv = [sys.executable, "-c", "import sys; from pipeline.tools.bench.busy import main; main(sys.argv[1:])",
            str(layout), str(steps), str(threads), str(int(adapt))]
    try:
        children = [subprocess.Popen(argv, env=full, stdout=subprocess.PIPE, text=True) for _ in range(runs)]
        outs = [c.communicate()[0] for c in children]
    finally:
        if neighbour is not None:
            neighbour.kill()
            neighbour.wait()
    if any(c.returncode for c in children):
        raise RuntimeError(f"bench busy_training: a child run of {layout} failed")
    return max((json.loads(o.strip().splitlines()[-1]) for o in outs), key=lambda r: r["seconds"])


def floors(b, root: Path) -> list[tuple[str, Path, int]]:
    """(name, layout folder, batches) of the floors the row trains on: paper_two_aisle (fast preset) and the
    synthetic S floor (floor preset), long enough (10-15 s) that core.threads' patience of a few seconds is a
    small part of a run, as it is of a real training's minutes; --quick (the tests' smoke run of the first
    variant's quiet and busy runs) one batch on synth's tiny floor, whose children spend a few seconds less each
    on the layout and the network than on paper_two_aisle's. The synthetic floors are written under `root`."""
    from ...synth import PRESETS, from_flags, write
    if b.quick:
        write(root / "synth_tiny", PRESETS["tiny"])
        return [("synth_tiny", root / "synth_tiny", 1)]
    write(root / "synth_S", from_flags("S", {}))
    return [("paper_two_aisle", PAPER, 200), ("synth_S", root / "synth_S", 100)]


def busy_training(b, figures: dict) -> dict:
    import tempfile
    with tempfile.TemporaryDirectory(prefix="bench-busy-") as tmp:
        return {name: variants(b, name, folder, steps) for name, folder, steps in floors(b, Path(tmp))}


def variants(b, name: str, folder: Path, steps: int) -> dict:
    """Each variant's quiet, busy and pair runs on one floor (all of VARIANTS; --quick, the first)."""
    rows = {}
    for variant, env, threads, adapt in VARIANTS[:1] if b.quick else VARIANTS:     # --quick: a smoke run
        quiet = timed(folder, steps, env, threads, adapt, busy=False)
        loaded = timed(folder, steps, env, threads, adapt, busy=True)
        # --quick leaves out the pair: two more children, each importing torch, whose code path is the one
        # child's started twice (timed's `runs`)
        pair = None if b.quick else timed(folder, steps, env, threads, adapt, busy=False, runs=2)
        rows[variant] = {"quiet_s": quiet["seconds"], "busy_s": loaded["seconds"],
                         "pair_s": pair and pair["seconds"],
                         "threads": quiet["threads"],
                         "weights": quiet["weights"], "batch": quiet["batch"], "changes_quiet": quiet["changes"],
                         "changes_busy": loaded["changes"]}
        base = rows["fixed"]["quiet_s"]
        show(f"busy {name[:15]} {variant}", f"{quiet['seconds']:.2f} s quiet", f"fixed's quiet {base:.2f} s",
             quiet["seconds"] / base, f"{steps} batches of {quiet['batch']}, {quiet['threads']} threads")
        show(f"busy {name[:15]} {variant}", f"{loaded['seconds']:.2f} s busy", f"its quiet {quiet['seconds']:.2f} s",
             loaded["seconds"] / quiet["seconds"], f"one busy-loop neighbour; {loaded['changes']} thread changes")
        if pair is not None:
            show(f"busy {name[:15]} {variant}", f"{pair['seconds']:.2f} s pair", f"its quiet {quiet['seconds']:.2f} s",
                 pair["seconds"] / quiet["seconds"], "two such trainings started together (the slower one)")
    return rows


def main(argv: list[str]) -> None:
    """A child run: LAYOUT STEPS THREADS (0: train.threads) ADAPT (1 or 0); prints child()'s figures as JSON."""
    layout, steps, threads, adapt = argv[0], int(argv[1]), int(argv[2]), argv[3] == "1"
    print(json.dumps(child(layout, steps, threads or None, adapt)))
