"""The rows of what training and the stages cost, each floor against paper_two_aisle in the same run.

training: milliseconds per state of one training step (forward, backward and step at the preset's batch
  size, as the train stage runs it) on each floor (floor_layouts), and the network's parameters.
stage_memory: the peak RSS of each stage of `make layout`, each its own `python -m pipeline STAGE` child
  (child_peak, through LAUNCHER so that the peak is the child's own), on paper_two_aisle and the
  synthetic size classes on a bounded budget (MEMORY_BUDGET); baseline: paper_two_aisle's same stage,
  and an interpreter that only imports the stages.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ...core.grid import Layout
from ...core.states import frame_of, sample_states
from .common import PAPER, ROOT, SEED, Bench, floor_layouts, show


def label_states(grid: Layout, scenario, n: int):
    from ...core.states import label
    return label(grid, *sample_states(grid, scenario, n, np.random.default_rng(SEED)))


def training(b: Bench, figures: dict) -> dict:
    """Training cost per state on each floor (forward, backward and step at the preset's batch size, as
    the train stage runs it), against paper_two_aisle's in the same run; and the network's parameters."""
    import torch
    from ...core.batching import batchable
    from ...core.learn import batch_loss, batch_size, build_net, distance_weight, model_config
    from ...core.model import n_params
    from ...core.segmentation import segment
    f = {}
    base = None
    for name, grid, settings in floor_layouts(b):
        frame = frame_of(grid)
        cfg = model_config(settings.train, frame.shape, len(grid.task_ids))
        torch.manual_seed(0)
        net = build_net(grid, segment(grid, settings.max_aisle_width).regions, frame, cfg)
        batch = batch_size(settings.train, cfg.preset)
        sc = max(settings.scenarios, key=lambda s: s.pending)
        data = batchable(frame, label_states(grid, sc, batch * 3), grid,
                         grid.dist.largest() if cfg.distance_head else None)   # the head's targets, as train's
        aux = distance_weight(net, settings.train, data)
        opt = torch.optim.AdamW(net.parameters(), lr=1e-3)

        def step(i):
            idx = torch.arange(i * batch, (i + 1) * batch)
            loss = batch_loss(net, data, idx, cfg.preset, settings.train, aux)[0]
            opt.zero_grad()
            loss.backward()
            opt.step()
        step(0)                                                  # warm-up
        t0 = time.perf_counter()
        for i in (1, 2):
            step(i)
        per_state = (time.perf_counter() - t0) / (2 * batch) * 1000
        base = base or per_state
        f[name] = {"ms_per_state": per_state, "params": n_params(net), "preset": cfg.preset, "batch": batch}
        h, w = frame.shape
        show(f"train {name[:14]} {w}x{h}, {cfg.preset}", f"{per_state:.3f} ms/state",
             f"paper_two_aisle {base:.3f} ms/state", per_state / base,
             f"{n_params(net):,} parameters, {len(grid.task_ids)} slots, batch {batch}")
    return f


MEMORY_STAGES = ("ingest", "segment", "scenarios", "train", "evaluate")
# The bounded budget of the memory rows: one epoch (of the fast and the floor preset both) over 1,280 training
# states per scenario with 1,000 held out, and 10,000 evaluation states; the test sets keep their size.
MEMORY_BUDGET = {"scenarios": [{"train": 1280}, {"pending": 5, "train": 1280}],
                 "train": {"epochs": 1, "floor_epochs": 1, "holdout": 1000}, "gate": {"eval_states": 10000}}
MEMORY_QUICK = {"scenarios": [{"train": 1280, "test": 1000}, {"pending": 5, "train": 1280, "test": 1000}]}


# Runs argv[2:] as its own child and writes that child's peak RSS (KiB) to argv[1]. A child started from
# this process directly would count this process's memory too: exec records the peak of the memory it
# leaves (the parent's, copied by fork or shared by vfork) as the child's; this launcher's is small.
LAUNCHER = ("import resource, subprocess, sys; code = subprocess.call(sys.argv[2:]); "
            "open(sys.argv[1], 'w').write(str(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)); "
            "sys.exit(code)")


def child_peak(argv: list[str], cwd: Path, log: Path) -> tuple[int, float, float]:
    """(exit code, peak RSS in bytes, wall seconds) of one child process: its own peak (through LAUNCHER),
    not this process's nor its other children's."""
    import subprocess
    import sys
    peak_file = Path(str(log) + ".peak")
    t0 = time.perf_counter()
    with open(log, "wb") as out:
        code = subprocess.call([sys.executable, "-c", LAUNCHER, str(peak_file), *argv], cwd=cwd, stdout=out,
                               stderr=subprocess.STDOUT)
    wall = time.perf_counter() - t0
    return code, int(peak_file.read_text() or 0) * 1024, wall      # ru_maxrss: KiB on Linux


def stage_memory(b: Bench, figures: dict) -> dict:
    """Peak RSS of each stage of `make layout` (ingest, segment, scenarios, train on a bounded budget,
    evaluate), each its own `python -m pipeline STAGE` child process, on paper_two_aisle and the synthetic
    size classes; baseline: paper_two_aisle's same stage, and an interpreter that only imports the
    stages (torch and all), in the same run. --quick: paper_two_aisle's ingest, segment and scenarios only,
    with small datasets."""
    import shutil
    import sys
    import tempfile

    import yaml

    from ...config import merge
    from ...synth import from_flags, write
    f: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        code, idle, _ = child_peak([sys.executable, "-c", "import pipeline.stages.train, pipeline.stages.evaluate"],
                                   ROOT, tmp / "import.log")
        f["import_bytes"] = idle
        show("peak RSS import (no stage)", f"{idle / 1e9:.2f} GB", note="python + numpy + torch + the stages")
        floors = [("paper_two_aisle", None)] + ([] if b.quick else [(f"synth_{c}", c) for c in b.scale])
        base: dict = {}
        for name, preset in floors:
            folder = tmp / name
            if preset is None:
                shutil.copytree(PAPER, folder)
            else:
                write(folder, from_flags(preset, {}))
            over = merge(MEMORY_BUDGET, MEMORY_QUICK) if b.quick else MEMORY_BUDGET
            ly = folder / "layout.yaml"
            ly.write_text(yaml.safe_dump(merge((yaml.safe_load(ly.read_text()) if ly.exists() else None) or {}, over)))
            f[name] = {}
            for stage in MEMORY_STAGES[:3] if b.quick else MEMORY_STAGES:
                argv = [sys.executable, "-m", "pipeline", "--artifacts", str(tmp / "art"), stage, str(folder)]
                code, peak, wall = child_peak(argv, ROOT, tmp / f"{name}-{stage}.log")
                if code != 0:
                    tail = (tmp / f"{name}-{stage}.log").read_text(errors="replace").strip().splitlines()[-1:]
                    show(f"peak RSS {stage} {name[:14]}", "failed", note=f"exit {code}: {' '.join(tail)}")
                    break
                f[name][stage] = {"peak_bytes": peak, "wall_s": wall}
                base.setdefault(stage, peak)
                show(f"peak RSS {stage} {name[:14]}", f"{peak / 1e9:.2f} GB", f"paper_two_aisle {base[stage] / 1e9:.2f} GB",
                     peak / base[stage], f"{wall:.1f} s" + ("; 1 epoch of 1,280 states" if stage == "train" else ""))
    return f
