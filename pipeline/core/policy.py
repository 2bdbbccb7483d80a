"""Dispatch decisions in arrays: a batch of states in, one chosen slot each, by a rule or by the networks.

The service, the file dispatcher and the simulator all decide through `choose`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..config import LayoutError
from .grid import Layout
from .model import frozen_for_one
from .oracle import oracle_from_counts
from .states import render

POLICIES = ("oracle", "std", "model")


@dataclass
class Requests:
    vehicle: np.ndarray      # (N,) flat cell
    pending: np.ndarray      # (N, Pmax) slot indices, short rows padded with their first slot
    n_pending: np.ndarray    # (N,)
    counts: np.ndarray       # (N, A) other-vehicle destinations per aisle
    dest: list[list[int]]


def choose(grid: Layout, req: Requests, policy: str, model=None) -> np.ndarray:
    """(N,) chosen slot per request."""
    if policy == "oracle":
        return oracle_from_counts(grid.dist, grid.task_aisle, req.counts, req.vehicle, req.pending)
    if policy == "std":
        # Nearest task; padding repeats a row's first slot, so it never changes the answer.
        return oracle_from_counts(grid.dist, grid.task_aisle, np.zeros_like(req.counts), req.vehicle, req.pending)
    if policy == "model":
        return model.choose(grid, req)
    raise LayoutError(f"--policy is {policy!r}; expected one of {', '.join(POLICIES)}")


class ModelPolicy:
    """The promoted networks of a layout, one per scenario; a state goes to the scenario whose number
    of pending tasks is closest to its own. The decision is the best-scoring pending slot."""

    def __init__(self, nets: dict[int, object], frame):
        self.nets, self.frame = nets, frame
        self.for_one: dict[int, object] = {}   # pending count -> its net frozen for one state (model.frozen_for_one)

    def net(self, p: int, x):
        """The network for states nearest p pending tasks; for a single state, its frozen copy (built once)."""
        if len(x) != 1:
            return self.nets[p]
        if p not in self.for_one:
            self.for_one[p] = frozen_for_one(self.nets[p], x)
        return self.for_one[p]

    def choose(self, grid: Layout, req: Requests) -> np.ndarray:
        n, n_slots = len(req.vehicle), len(grid.task_ids)
        chosen = np.empty(n, np.int64)
        keys = np.array(sorted(self.nets))
        which = keys[np.abs(keys[None, :] - req.n_pending[:, None]).argmin(1)]   # (N,) scenario's pending count
        has_dest = np.array([len(d) > 0 for d in req.dest])
        width = max([len(d) for d in req.dest] + [1])
        dest = np.array([d + [d[0]] * (width - len(d)) if d else [0] * width for d in req.dest], np.int64)
        for p in np.unique(which):
            for with_dest in (True, False):
                rows = np.flatnonzero((which == p) & (has_dest == with_dest))
                if not len(rows):
                    continue
                d = dest[rows] if with_dest else dest[rows, :0]
                x = torch.from_numpy(render(self.frame, req.vehicle[rows], req.pending[rows], d)).float()
                mask = torch.zeros(len(rows), n_slots, dtype=torch.bool)
                mask[torch.arange(len(rows))[:, None], torch.from_numpy(req.pending[rows])] = True
                net = self.net(p, x)
                with torch.inference_mode():
                    scores = net(x).masked_fill(~mask, float("-inf"))
                chosen[rows] = scores.argmax(1).numpy()
        return chosen
