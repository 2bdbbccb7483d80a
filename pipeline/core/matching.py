"""The fleet's matching (issue 38, docs/fleet.md): several vehicles and the pending tasks assigned jointly, as one
min-cost matching (scipy.optimize.linear_sum_assignment), instead of one free vehicle at a time in vehicle order.
The simulator's planner (sim/planner.py) and the service's POST /v1/assign (serve/assign.py) both ask it.

A match's cost is in seconds: when the vehicle could start the task's pick (path metres from the cell it is on or
moving into, plus what is left of that move, over speed_empty; not before the task is there), plus aisle_s per
vehicle outside the matching already heading to the task's aisle (driving to a pick there, or picking): the
paper's aisle term, as a price. Vehicles driving empty to a pick may be in the matching with their own tasks
(reassignment): keeping one's own task is worth hysteresis_s, and a task a vehicle already drives to stays
assigned (to whichever vehicle of the matching reaches it soonest). A task not yet there (the simulator's
clairvoyant bound only) goes only to a vehicle that the tasks already there leave without one, and only if the
vehicle would reach it at most JUST_IN_TIME_S early.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

UNREACHABLE_S = 1e9      # s: the cost of a match with no path (linear_sum_assignment refuses inf)
JUST_IN_TIME_S = 5.0     # s: a task not yet there goes to a vehicle that would arrive at most this early
TIER_S = 1e6             # s: above any path time and aisle term, so the tiers of a matching come first


@dataclass(frozen=True)
class Problem:
    """One matching: the free vehicles first, then `drivers` vehicles driving empty, whose own tasks are the
    last `drivers` tasks in the same order."""
    cells: np.ndarray       # (V,) int64 flat cells the vehicles are on or moving into
    rest_m: np.ndarray      # (V,) metres of the cell move still to drive (0 on a cell)
    drivers: int            # how many of the vehicles (the last ones) drive empty to a pick
    slots: np.ndarray       # (T,) int64 task slots: the pending tasks, then the drivers' own
    ready_s: np.ndarray     # (T,) s until the task is there (<= 0: there now)
    heading: np.ndarray     # int64 slots that vehicles outside the matching drive to or pick at


def match(cost: np.ndarray) -> dict[int, int]:
    """row -> column of the min-cost matching of a (V, T) cost matrix (every row matched when T >= V)."""
    rows, cols = linear_sum_assignment(np.where(np.isfinite(cost), cost, UNREACHABLE_S))
    return dict(zip(rows.tolist(), cols.tolist()))


def costs(grid, p: Problem, speed_empty: float, aisle_s: float) -> np.ndarray:
    """(V, T) s: when each vehicle could start each task's pick, plus aisle_s per heading vehicle in its aisle."""
    metres = np.asarray(grid.dist[p.slots[None, :], p.cells[:, None]], np.float64) + p.rest_m[:, None]
    reach = metres / speed_empty
    start = np.where(p.ready_s > reach + JUST_IN_TIME_S, np.inf, np.maximum(reach, p.ready_s))
    counts = np.bincount(grid.task_aisle[p.heading].astype(np.int64), minlength=len(grid.aisle_names))
    return start + aisle_s * counts[grid.task_aisle[p.slots]]


def solve(grid, p: Problem, speed_empty: float, aisle_s: float, hysteresis_s: float,
          base: np.ndarray | None = None) -> dict[int, int]:
    """vehicle row -> task column of the matching; a vehicle with no reachable task is left out. `base`: the (V, T)
    seconds of each match instead of costs()' (core/netcosts.py's, read from a network; every task there now)."""
    cost = costs(grid, p, speed_empty, aisle_s) if base is None else np.array(base, np.float64)
    free, pending = len(p.cells) - p.drivers, len(p.slots) - p.drivers
    for i in range(p.drivers):                      # keeping one's own task is worth the hysteresis
        cost[free + i, pending + i] -= hysteresis_s
    future = p.ready_s > 0
    held = np.arange(len(p.slots)) >= pending
    cost[:, future] += TIER_S                       # tasks not yet there only for vehicles with nothing else
    cost[:, held & ~future] -= TIER_S               # a task a vehicle drives to stays assigned
    return {r: c for r, c in match(cost).items() if cost[r, c] < UNREACHABLE_S / 2}
