"""The fleet matching's costs read from the promoted networks (issue 38, part 2; docs/fleet.md): the network scores
each task for each vehicle, and the matching (core/matching.py) resolves the fleet's conflicts from those scores,
with its hysteresis and tiers as they are.

A network scores the pending tasks of one vehicle's state (core.policy.ModelPolicy.scores). For a matching, every
vehicle in it is one state: its cell, the matching's tasks pending, the vehicles outside the matching as the other
destinations (the rule's aisle counts). A score is turned into seconds with one scale per network and floor
(`seconds_per_score`): cost = -scale x score, plus the rest of the vehicle's cell move over speed_empty. The
scale is fitted once, on states drawn for it from their own stream (none of a shift's), as the least-squares
slope through the origin of the rule's path time (metres / speed_empty) against the score, both measured from
each state's best-scoring task, over the tasks in the aisles of fewest destinations (where the rule ranks by
path). The scores are not centred per state: a floor network
scores each vehicle-task pair by the same layers, so a row of the matching can be compared with another (which of
several vehicles is nearer a task); how well that holds is what the closed-loop figures of docs/fleet.md measure.
"""
from __future__ import annotations

import time
from typing import Callable

import numpy as np
import torch
from scipy.special import softmax

from ..config import Scenario
from .matching import Problem
from .oracle import aisle_counts
from .policy import Requests, decision_messages
from .states import sample_states

FIT_STATES = 512     # states the scale is fitted on
FIT_SEED = 38        # their stream (issue 38): none of the simulator's, which seeds from SeedSequence(seed)


class NetCosts:
    """cost(problem) -> (V, T) seconds of each vehicle taking each task, from `model`'s scores. With `on_decision`,
    each vehicle's state of a matching goes to on_decision(message) as a pipeline.Decision message (the task the
    network scores best for it alone, and its softmax margin), as the `model` policy's decisions do: what
    retrain's roll-outs gather, so that DAgger sees the states the planner meets."""

    def __init__(self, model, grid, speed_empty: float, on_decision: Callable[[dict], None] | None = None):
        self.model, self.grid, self.on_decision, self.speed_empty = model, grid, on_decision, speed_empty
        self.seconds_per_score = fit_scale(model, grid, speed_empty)

    def scores(self, cells: np.ndarray, slots: np.ndarray, heading: np.ndarray) -> np.ndarray:
        """(V, T) the network's score of each of `slots` for a vehicle on each of `cells`, the same tasks pending
        and the same vehicles `heading` for every vehicle."""
        v = len(cells)
        pending = np.tile(np.asarray(slots, np.int64), (v, 1))
        dest = np.tile(np.asarray(heading, np.int64), (v, 1)).reshape(v, len(heading))
        scenario = int(self.model.scenario_of(np.array([len(slots)]))[0])
        t0 = time.perf_counter()
        with torch.inference_mode():
            s = self.model.scores(scenario, np.asarray(cells, np.int64), pending, dest)
        out = s.numpy()[np.arange(v)[:, None], pending].astype(np.float64)
        if self.on_decision is not None:
            self.decided(cells, pending, heading, out, scenario, 1000 * (time.perf_counter() - t0) / max(1, v))
        return out

    def decided(self, cells, pending, heading, scores: np.ndarray, scenario: int, ms: float) -> None:
        """The Decision messages of one matching's states (see the class docstring)."""
        grid, v = self.grid, len(cells)
        counts = np.tile(np.bincount(grid.task_aisle[np.asarray(heading, np.int64)],
                                     minlength=len(grid.aisle_names)), (v, 1))
        req = Requests(np.asarray(cells, np.int64), pending, np.full(v, pending.shape[1]), counts,
                       [list(map(int, heading))] * v)
        top = -np.sort(-softmax(scores, axis=1), 1)
        margin = top[:, 0] - (top[:, 1] if top.shape[1] > 1 else 0.0)
        chosen = pending[np.arange(v), scores.argmax(1)]
        sha = self.model.weights_sha256.get(scenario, "")
        for m in decision_messages(grid, req, chosen, margin, [sha] * v, ms, source="simulate"):
            self.on_decision(m)

    def __call__(self, p: Problem) -> np.ndarray:
        """(V, T) s: -seconds_per_score x score, plus the rest of each vehicle's cell move (as costs() counts it)."""
        return p.rest_m[:, None] / self.speed_empty - self.seconds_per_score * self.scores(p.cells, p.slots, p.heading)


def fit_scale(model, grid, speed_empty: float) -> float:
    """s per score unit (see the module docstring); 1.0 when the draws give nothing to fit (one slot)."""
    n_slots = len(grid.task_ids)
    pending = min(10, n_slots)
    others = min(7, n_slots - pending)
    scenario = Scenario(name="netcosts", vehicles=others + 1, pending=pending)
    vehicle, pend, dest = sample_states(grid, scenario, FIT_STATES, np.random.default_rng([FIT_SEED, n_slots]))
    which = int(model.scenario_of(np.array([pending]))[0])
    with torch.inference_mode():
        s = model.scores(which, vehicle, pend, dest).numpy()
    score = np.take_along_axis(s, pend, 1).astype(np.float64)                     # (N, P)
    path_s = grid.dist[pend, vehicle[:, None]].astype(np.float64) / speed_empty  # (N, P)
    counts = np.take_along_axis(aisle_counts(grid.task_aisle, dest, len(grid.aisle_names)),
                                grid.task_aisle[pend], 1)
    least = counts == counts.min(1, keepdims=True)
    best = np.where(least, score, -np.inf).argmax(1)[:, None]
    x = (np.take_along_axis(score, best, 1) - score)[least]          # score below the best, >= 0
    y = (path_s - np.take_along_axis(path_s, best, 1))[least]         # s of path beyond the best's
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if not len(x) or float(x @ x) <= 0:
        return 1.0
    return max(float(x @ y) / float(x @ x), 1e-6)
