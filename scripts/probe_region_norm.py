"""Does the fast net's group LayerNorm keep the aisle's destination count? (issue 12's diagnosis)

    python scripts/probe_region_norm.py ARTIFACTS LAYOUT_DIR [MODEL] [--states N]

For N states of 8 vehicles and 5 pending tasks (the coverage stream), the 7 other destinations are
placed anew with k in the first aisle and 7 - k in the second (random free slots), k = 0..7. For the
first aisle's region feature vector r_k (the trunk's features summed over the aisle, what the scorer
reads for its slots), it prints, per step k -> k+1, the mean over states of the step after the
LayerNorm, |LN(r_k+1) - LN(r_k)|, and before it, relative to r_k's spread over channels. A LayerNorm
is blind to scale: if the step after it shrinks as k grows while the step before does not, the count
is normalised away. Only for a layout of two aisles and a promoted folder or model file of the fast preset.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # this checkout's pipeline, not an installed one
from coverage_errors import arguments, opened  # noqa: E402  (scripts/ is on the path when run)
from pipeline.core.metrics import coverage_states
from pipeline.core.states import render


def main() -> None:
    a = arguments(states=(int, 300))
    with opened(a, "probe") as (settings, out, log, grid, frame, policy, what):
        net = policy.nets[int(policy.scenario_of(np.array([5]))[0])]
        ta = grid.task_aisle
        s = coverage_states(grid, 8, 5, a.states, settings.seed)
        rng = np.random.default_rng(1)
        first = np.flatnonzero(ta == 0)[0]                       # a slot of the first aisle: its region
        steps_after, steps_before = [], []
        for i in range(len(s)):
            free = [np.setdiff1d(np.flatnonzero(ta == k), s.pending[i]) for k in range(2)]
            rs = []
            for k in range(8):
                dest = np.concatenate([rng.choice(free[0], k, replace=False), rng.choice(free[1], 7 - k, replace=False)])
                x = torch.as_tensor(render(frame, s.vehicle[i:i + 1], s.pending[i:i + 1], dest[None])).float()
                b, _, h, w = x.shape
                ys = torch.linspace(-1, 1, h).view(1, 1, h, 1).expand(b, 1, h, w)
                xs = torch.linspace(-1, 1, w).view(1, 1, 1, w).expand(b, 1, h, w)
                with torch.no_grad():
                    f = net.features(torch.cat([x, ys, xs], 1)).flatten(2)          # (1, C, h*w)
                    r = torch.einsum("bcn,rn->bcr", f, net.region_avg)[0, :, net.slot_region[first]]   # (C,)
                rs.append(r)
            r = torch.stack(rs)                                                    # (8, C)
            with torch.no_grad():
                ln = net.norms[1](r) if net.norms is not None else r
            steps_after.append((ln[1:] - ln[:-1]).norm(dim=1).numpy())
            steps_before.append(((r[1:] - r[:-1]).norm(dim=1) / r[:-1].std(dim=1)).numpy())
        after, before = np.mean(steps_after, 0), np.mean(steps_before, 0)
        print(f"model: {what}; {len(s)} states of 8 vehicles, 5 pending; first aisle's destinations k -> k+1")
        print("| k -> k+1 | " + " | ".join(f"{k}->{k + 1}" for k in range(7)) + " |")
        print("|---|" + "---|" * 7)
        print("| step after the LayerNorm | " + " | ".join(f"{v:.3f}" for v in after) + " |")
        print("| step before it / spread | " + " | ".join(f"{v:.3f}" for v in before) + " |")


if __name__ == "__main__":
    main()
