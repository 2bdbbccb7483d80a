"""A time-boxed CPU run of the `paper` preset: does its loss fall and its accuracy leave chance?

    python scripts/paper_preset_run.py layouts/paper_two_aisle --minutes 10

Trains the paper's network (hinge loss, batch 10, Adam, input standardised over the training
states) on a layout's first scenario training set (make layout, or the scenarios stage, writes
it) for a wall-clock budget, and prints the hinge loss and the held-out accuracy (argmax over the
pending slots, and over all slots as the paper counts it) every `--every` steps. A full-length run
is `train: {preset: paper}` in layout.yaml.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipeline.config import load_settings  # noqa: E402
from pipeline.artifacts import load_layout  # noqa: E402
from pipeline.core.model import ModelConfig, n_params  # noqa: E402
from pipeline.core.states import draw, frame_of  # noqa: E402
from pipeline.artifacts import artifacts_of  # noqa: E402
from pipeline.artifacts import load_regions, load_states  # noqa: E402
from pipeline.core.learn import batchable, build_net, loss_fn, predict  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("layout", type=Path)
    p.add_argument("--artifacts", type=Path, default=Path("artifacts"))
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--every", type=int, default=200, help="steps between held-out checks")
    p.add_argument("--holdout", type=int, default=2000)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--loss", choices=("all", "pending"), default="all",
                   help="hinge over all slots (the paper's) or over the pending slots only")
    p.add_argument("--raw-input", action="store_true", help="skip the input standardisation (to see the stall)")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    settings = load_settings(a.layout)
    out = artifacts_of(a.layout, a.artifacts)
    grid = load_layout(out / "layout.npz")
    frame = frame_of(grid)
    sc = settings.scenarios[0]
    data = batchable(frame, load_states(out / "scenarios" / f"{sc.name}-train.npz"), grid)
    hold = batchable(frame, draw(grid, sc, a.holdout, settings.seed, "eval", 1), grid)
    torch.manual_seed(settings.seed)
    net = build_net(grid, load_regions(out), frame, ModelConfig(preset="paper", gate_bias=-2.0))
    if not a.raw_input:
        net.fit_input(data.x)
    opt = torch.optim.Adam(net.parameters(), lr=a.lr)
    hinge = replace(settings.train, paper_hinge=a.loss)     # the training stage's loss: all slots, or the pending ones
    print(f"paper preset on {grid.name} {sc.name} (P={sc.pending}, chance {1 / sc.pending:.3f}): "
          f"{n_params(net):,} parameters, batch 10, Adam {a.lr}, hinge over {a.loss} slots, {a.minutes:g} min")
    gen = torch.Generator().manual_seed(settings.seed)
    order = torch.randperm(len(data), generator=gen)
    t0, step, total, seen = time.perf_counter(), 0, 0.0, 0
    while time.perf_counter() - t0 < a.minutes * 60:
        net.train()
        i = (step * 10) % len(data)
        idx = order[i:i + 10]
        scores = net(data.x[idx].float())                                # (10, S)
        loss = loss_fn("paper", hinge, scores, data.y[idx], data.mask[idx], data.order[idx])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        total, seen, step = total + loss.item(), seen + 1, step + 1
        if step % a.every == 0:
            pending, full = predict(net, hold)
            print(f"step {step:6d} ({time.perf_counter() - t0:5.0f} s, {step * 10} states): hinge loss "
                  f"{total / seen:.4f}, held-out accuracy {(pending == hold.y).float().mean():.3f} (pending) "
                  f"{(full == hold.y).float().mean():.3f} (all slots)", flush=True)
            total, seen = 0.0, 0


if __name__ == "__main__":
    main()
