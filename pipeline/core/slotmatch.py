"""A proposal of slots against a known answer (synth's truth, a hand annotation): slots matched one to one
within a tolerance, precision and recall, and whether the proposed aisles split the slots as the true ones
do. For the tests and the bench row of `propose` (core/racks.py); slots are (id, aisle, x, y), metres.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Score:
    matched: int             # proposed slots within `tolerance` of a true slot, one to one
    proposed: int
    true: int
    partition: bool          # the proposed aisles split the matched slots exactly as the true ones do
    split: list[str]         # true aisles whose matched slots fall in more than one proposed aisle
    merged: list[str]        # proposed aisles that hold matched slots of more than one true aisle

    @property
    def precision(self) -> float:
        return self.matched / max(1, self.proposed)

    @property
    def recall(self) -> float:
        return self.matched / max(1, self.true)


def score(proposed: list[tuple], true: list[tuple], tolerance: float) -> Score:
    """Match (id, aisle, x, y) slots one to one within `tolerance` metres (the assignment of least total
    distance), and check the aisle partition on the matched pairs."""
    from scipy.optimize import linear_sum_assignment
    from scipy.spatial.distance import cdist
    pxy = np.array([(x, y) for _, _, x, y in proposed], float).reshape(-1, 2)
    txy = np.array([(x, y) for _, _, x, y in true], float).reshape(-1, 2)
    if not len(pxy) or not len(txy):
        return Score(0, len(pxy), len(txy), not len(pxy) and not len(txy), [], [])
    d = cdist(pxy, txy)
    cost = np.where(d <= tolerance, d, 1e6)
    rows, cols = linear_sum_assignment(cost)
    keep = d[rows, cols] <= tolerance
    pairs = [(proposed[r][1], true[c][1]) for r, c in zip(rows[keep], cols[keep])]
    by_true, by_proposed = {}, {}
    for pa, ta in pairs:
        by_true.setdefault(ta, set()).add(pa)
        by_proposed.setdefault(pa, set()).add(ta)
    split = sorted(t for t, s in by_true.items() if len(s) > 1)
    merged = sorted(p for p, s in by_proposed.items() if len(s) > 1)
    return Score(len(pairs), len(pxy), len(txy), not split and not merged, split, merged)
