"""Where a model's coverage errors are (issue 12): per cell, the states split by the other vehicles'
destination counts in the two aisles, and the model's errors among them.

    python scripts/coverage_errors.py ARTIFACTS LAYOUT_DIR [MODEL] [--cells 8x2,8x3,...] [--states N]

ARTIFACTS: the --artifacts root the coverage command used (it holds <layout>/layout.npz, segment.npz).
MODEL: a promoted folder or a model.pt (default: ARTIFACTS/<layout>/promoted). The states are the
coverage command's own (same seed stream, same count), so the error counts add up to its table.
A state is "contested" when both aisles hold a pending task, and the nearest pending task lies in the
busier aisle: there the rule's aisle count overrides the distance. Only for layouts of two aisles.
"""
from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # this checkout's pipeline, not an installed one
from pipeline.artifacts import load_layout  # noqa: E402
from pipeline.core.learn import batchable, predict
from pipeline.core.metrics import coverage_states
from pipeline.core.oracle import aisle_counts
from pipeline.core.states import frame_of
from pipeline.coverage import load_nets
from pipeline.stage import begin


def arguments(**options) -> argparse.Namespace:
    """ARTIFACTS LAYOUT_DIR [MODEL], and --NAME options given as name=(type, default)."""
    ap = argparse.ArgumentParser()
    ap.add_argument("artifacts")
    ap.add_argument("layout")
    ap.add_argument("model", nargs="?")
    for name, (kind, default) in options.items():
        ap.add_argument("--" + name, type=kind, default=default)
    return ap.parse_args()


@contextlib.contextmanager
def opened(a: argparse.Namespace, tag: str):
    """Inside the coverage stage's audit log (tagged with `tag`): (settings, out, log, grid, frame, policy,
    what), with the model that MODEL names (default: the promoted one)."""
    settings, out, log = begin("coverage", Path(a.layout), Path(a.artifacts), extra_config={tag: True})
    with log:
        grid = load_layout(out / "layout.npz")
        frame = frame_of(grid)
        policy, what = load_nets(out, Path(a.model) if a.model else out / "promoted", grid, frame, log)
        yield settings, out, log, grid, frame, policy, what


def main() -> None:
    a = arguments(cells=(str, "8x2,8x3,8x5,8x10,8x20,6x5,4x5"), states=(int, 2000))
    with opened(a, "diagnose") as (settings, out, log, grid, frame, policy, what):
        n_aisles = len(grid.aisle_names)
        if n_aisles != 2:
            raise SystemExit(f"{a.layout}: {n_aisles} aisles; this script splits states by two aisles' counts")
        ta = grid.task_aisle
        print(f"model: {what}")
        print("| V | P | split (busier-quieter) | states | contested | errors | wrong aisle | errors in contested "
              "| path gap, contested / their errors (m) |")
        print("|---|---|---|---|---|---|---|---|---|")
        for cell in a.cells.split(","):
            v, p = map(int, cell.split("x"))
            s = coverage_states(grid, v, p, a.states, settings.seed)
            net = policy.nets[int(policy.scenario_of(np.array([p]))[0])]
            chosen = predict(net, batchable(frame, s, grid))[0].cpu().numpy()
            counts = aisle_counts(ta, s.dest, n_aisles)                     # (N, 2)
            hi, lo = counts.max(1), counts.min(1)
            has = np.stack([(ta[s.pending] == k).any(1) for k in range(2)], 1)   # (N, 2) aisle holds a pending task
            busier = counts.argmax(1)
            contested = has.all(1) & (hi != lo) & (ta[s.std] == busier)
            wrong = chosen != s.oracle
            wrong_aisle = ta[chosen] != ta[s.oracle]
            # how much longer the rule's task is than the nearest one: what the aisle count has to outweigh
            gap = grid.dist[s.oracle, s.vehicle] - grid.dist[s.std, s.vehicle]

            def gaps(m):
                return f"{gap[m & contested].mean():.1f} / " + (f"{gap[m & contested & wrong].mean():.1f}"
                                                               if (m & contested & wrong).any() else "-")
            for h, l in sorted({(int(x), int(y)) for x, y in zip(hi, lo)}, reverse=True):
                m = (hi == h) & (lo == l)
                print(f"| {v} | {p} | {h}-{l} | {m.sum()} | {(m & contested).sum()} | {(m & wrong).sum()} | "
                      f"{(m & wrong_aisle).sum()} | {(m & wrong & contested).sum()} | {gaps(m)} |")
            print(f"| {v} | {p} | all | {len(s)} | {contested.sum()} | {wrong.sum()} | {wrong_aisle.sum()} | "
                  f"{(wrong & contested).sum()} | {gaps(np.ones(len(s), bool))} |")


if __name__ == "__main__":
    main()
