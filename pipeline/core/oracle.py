"""The paper's hierarchical dispatching rule (the oracle), the STD rule, and TISA, on batches of states.

A batch of N states is three integer arrays: `vehicle` (N,) flat cell of the deciding vehicle,
`pending` (N, P) task slots it may take, `dest` (N, V-1) the other vehicles' assigned pickups.
Labelling is array indexing into the layout's pick-cell distance table `dist` (S, cells), which
ingest computes once, so a batch costs no path search.

Oracle: among aisles holding a pending task, keep those with the fewest other-vehicle destinations;
among their pending tasks take the smallest path distance from the vehicle. STD: the smallest path
distance. Ties (the rule the tests and the dataset rely on): distances are compared rounded to the
micrometre, and an exact tie goes to the task listed first in tasks.yaml (the smallest slot index).
A choice that ties the oracle's exactly (ties_oracle) is as good under the rule; metrics report agreement
with and without such ties counted (accuracy_pending, accuracy_rule).
TISA of a choice: 1 + the number of other vehicles whose destination lies in the chosen task's aisle.
"""
from __future__ import annotations

import numpy as np


def aisle_counts(task_aisle: np.ndarray, dest: np.ndarray, n_aisles: int) -> np.ndarray:
    """(N, A) number of other-vehicle destinations in each aisle."""
    n = dest.shape[0]
    flat = (np.arange(n)[:, None] * n_aisles + task_aisle[dest]).ravel()
    return np.bincount(flat, minlength=n * n_aisles).reshape(n, n_aisles)


def _pick(keys: np.ndarray, pending: np.ndarray, n_slots: int) -> np.ndarray:
    """Slot with the smallest integer key per row; exact ties to the smallest slot index."""
    best = np.argmin(keys * (n_slots + 1) + pending, axis=1)   # int64: (key, slot) order, exactly
    return np.take_along_axis(pending, best[:, None], axis=1)[:, 0]


def path_micrometres(dist: np.ndarray, vehicle: np.ndarray, pending: np.ndarray) -> np.ndarray:
    """(N, P) int64 path distance from the vehicle to each pending pick cell, micrometres."""
    d = dist[pending, vehicle[:, None]]                      # (N, P) metres, float32
    return np.rint(d.astype(np.float64) * 1e6).astype(np.int64)


def std_choice(dist, vehicle, pending) -> np.ndarray:
    """(N,) slot chosen by the Shortest Travel Distance rule."""
    return _pick(path_micrometres(dist, vehicle, pending), pending, dist.shape[0])


def oracle_choice(dist, task_aisle, n_aisles, vehicle, pending, dest) -> np.ndarray:
    """(N,) slot chosen by the hierarchical rule."""
    return oracle_from_counts(dist, task_aisle, aisle_counts(task_aisle, dest, n_aisles), vehicle, pending)


def rule_keys(dist, task_aisle, counts, vehicle, slots) -> np.ndarray:
    """(N, K) int64 the rule's key of each of `slots` (N, K): smaller is better, equal is an exact tie that
    only the slot index breaks. Traffic dominates: one more destination outweighs any path (1e10 um = 10 km)."""
    traffic = np.take_along_axis(counts, task_aisle[slots], axis=1)
    return traffic.astype(np.int64) * 10**10 + path_micrometres(dist, vehicle, slots)


def oracle_from_counts(dist, task_aisle, counts, vehicle, pending) -> np.ndarray:
    """The hierarchical rule given (N, A) destination counts per aisle (states with any number of them)."""
    return _pick(rule_keys(dist, task_aisle, counts, vehicle, pending), pending, dist.shape[0])


def key_groups(keys: np.ndarray) -> np.ndarray:
    """(N, P) rule keys in the rule's order -> tie groups: positions with the same number hold tasks the rule
    ranks exactly equal (the same aisle traffic and path to the micrometre), numbered 0, 1, ... along the
    order. Without ties it is 0..P-1."""
    steps = np.diff(keys, axis=1) != 0
    return np.concatenate([np.zeros((len(keys), 1), np.int64), np.cumsum(steps, axis=1)], axis=1)


def ties_oracle(dist, task_aisle, n_aisles, vehicle, dest, choice, oracle) -> np.ndarray:
    """(N,) bool: `choice` ranks exactly equal to the oracle's choice under the rule (the same task, or one
    that only the tie-break by slot index puts after it)."""
    counts = aisle_counts(task_aisle, dest, n_aisles)
    both = np.stack([choice, oracle], axis=1)
    keys = rule_keys(dist, task_aisle, counts, vehicle, both)
    return keys[:, 0] == keys[:, 1]


def oracle_order(dist, task_aisle, n_aisles, vehicle, pending, dest) -> np.ndarray:
    """(N, P) the pending slots in the order the rule takes them: the first is the oracle's choice, the
    k-th is its choice once the first k-1 are gone (the other vehicles' destinations stay)."""
    return oracle_ranking(dist, task_aisle, n_aisles, vehicle, pending, dest)[0]


def oracle_ranking(dist, task_aisle, n_aisles, vehicle, pending, dest) -> tuple[np.ndarray, np.ndarray]:
    """(oracle_order, its tie groups (key_groups)) from one lookup of the rule's keys.

    The destinations stay, so every task keeps its key, and taking the best k times over is one sort by
    (key, slot index): the order _pick applies, in one pass over the distance table instead of P."""
    return ranking_from_counts(dist, task_aisle, aisle_counts(task_aisle, dest, n_aisles), vehicle, pending)


def ranking_from_counts(dist, task_aisle, counts, vehicle, pending) -> tuple[np.ndarray, np.ndarray]:
    """oracle_ranking given (N, A) destination counts per aisle (states with any number of them), as
    oracle_from_counts is oracle_choice."""
    keys = rule_keys(dist, task_aisle, counts, vehicle, pending)
    by = np.argsort(keys * (dist.shape[0] + 1) + pending, axis=1, kind="stable")   # distinct: slots differ
    return np.take_along_axis(pending, by, axis=1), key_groups(np.take_along_axis(keys, by, axis=1))


def tisa(task_aisle, n_aisles, choice, dest) -> np.ndarray:
    """(N,) traffic intensity in the selected aisle: 1 + destinations sharing the chosen aisle."""
    counts = aisle_counts(task_aisle, dest, n_aisles)
    return 1 + counts[np.arange(len(choice)), task_aisle[choice]]


def naive_oracle(dist_fn, task_aisle, vehicle, pending, dest) -> int:
    """The same rule for one state, written plainly with a path search per call (for benchmarks and tests).

    `dist_fn(cell, slot)` returns the path distance in metres.
    """
    counts = {}
    for d in dest:
        counts[task_aisle[d]] = counts.get(task_aisle[d], 0) + 1
    best = None
    for slot in pending:
        key = (counts.get(task_aisle[slot], 0), round(dist_fn(vehicle, slot) * 1e6), slot)
        best = key if best is None or key < best else best
    return best[2]
