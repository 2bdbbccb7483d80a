"""aisle_exclusive, the traffic rule of very-narrow-aisle warehouses: one vehicle per aisle, the others queue
at its mouth.

The rule. An aisle zone is held by the vehicle that enters it, from the start of its move into a cell of the
zone until the end of its move onto a cell outside it. A vehicle whose next cell lies in a zone another one
holds waits on its cell, the mouth (the last cell before the zone on its shortest path), and joins the zone's
queue; when the zone is free, the head of the queue enters, so vehicles enter in order of arrival at any of the
zone's mouths (vehicles that arrive at one event: in vehicle order). A vehicle sent to a pick inside a held
aisle drives to the mouth and waits there like any other. Cells outside the aisles are not exclusive (as under
slowdown and none): a vehicle leaving an aisle drives onto the mouth cell where another one waits.

Zones. A zone is an aisle region of segment's (plan.aisle >= 0), except that regions a single move leads from
one to the other (a cell of one next to a cell of the other, with no cell outside the aisles between) are one
zone, held as one. On the floors measured no two regions touch, so a zone is a region there; where two do, a
vehicle could otherwise hold one region and wait for the next, while the vehicle in that one waits for the
first.

Why no shift can deadlock. A vehicle waits only at a mouth, outside every zone, and only for a zone's holder
(directly, or behind the vehicles ahead of it in the queue, which wait for the same holder). A holder never
waits: its next cell is either in its own zone, where no other vehicle is, or outside the aisles, where cells
are not exclusive; it cannot be in another zone, since a move from one zone into another would make them one.
So the wait-for graph has no cycle, each holder keeps moving (or picking) and leaves within one pick and one
shortest path (docks and start cells lie outside the aisles: Fleet refuses a layout where they do not), and
the queue, first in first out, lets every waiter in after finitely many holders.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..config import LayoutError
from .plan import Plan


def aisle_zones(plan: Plan) -> np.ndarray:
    """(N,) int64 zone of each cell, -1 outside the aisles: aisle regions, those joined by one move merged."""
    aisle, n_regions = plan.aisle, len(plan.grid.aisle_names)
    src = np.repeat(np.arange(len(aisle)), plan.nbr.shape[1])          # (N * 8,) cell of each move
    dst = plan.nbr.ravel()                                              # (N * 8,) its neighbour, -1: none
    a, b = aisle[src], np.where(dst >= 0, aisle[np.maximum(dst, 0)], -1)
    touch = (a >= 0) & (b >= 0) & (a != b)
    joined = coo_matrix((np.ones(int(touch.sum())), (a[touch], b[touch])), shape=(n_regions, n_regions))
    _, zone_of_region = connected_components(joined, directed=False)   # (A,) labels in order of first region
    return np.where(aisle >= 0, zone_of_region[np.maximum(aisle, 0)], -1).astype(np.int64)


class AisleExclusive:
    """The holders and mouth queues of one shift. Fleet asks may_enter before each move and says moved after
    each; the rule keeps each entry (for the tests) and each wait at a mouth (for the summary)."""

    def __init__(self, plan: Plan, vehicles: int, where: str = "tasks.yaml"):
        outside = plan.aisle < 0
        if not outside[plan.dock_cells].all():
            d = int(np.flatnonzero(~outside[plan.dock_cells])[0])
            raise LayoutError(f"{where}: dock cell {int(plan.dock_cells[d])} lies in aisle "
                              f"{plan.grid.aisle_names[plan.aisle[plan.dock_cells[d]]]}; traffic_rule "
                              "aisle_exclusive expects docks outside the aisles (a vehicle would hold it idle)")
        if not outside[plan.start_cells].all():
            raise LayoutError(f"{where}: no operating-area cell lies outside the aisles; traffic_rule "
                              "aisle_exclusive expects room outside them for vehicles to start and wait")
        self.zone = aisle_zones(plan).tolist()          # per cell; a list: scalar lookups, one per move
        n_zones = max(self.zone) + 1
        self.holder = [-1] * n_zones                    # vehicle holding each zone, -1: free
        self.queue: list[list[int]] = [[] for _ in range(n_zones)]   # vehicles waiting, in order of arrival
        self.since = [math.nan] * vehicles              # s, when each vehicle began to wait at a mouth
        self.entries: list[tuple[float, int, int]] = []  # (s, zone, vehicle) of every entry, in order
        self.waits: list[float] = []                    # s waited at the mouth, per entry (0: the zone was free)

    def may_enter(self, v: int, here: int, nxt: int, t: float) -> bool:
        """Whether vehicle v on cell `here` may start its move into `nxt` at time t; if not, it is queued."""
        z = self.zone[nxt]
        if z < 0 or z == self.zone[here]:               # outside, or within the zone it holds
            return True
        queue = self.queue[z]
        if self.holder[z] < 0 and (not queue or queue[0] == v):
            if queue:
                queue.pop(0)
            self.holder[z] = v
            self.entries.append((t, z, v))
            self.waits.append(t - self.since[v] if self.since[v] == self.since[v] else 0.0)
            self.since[v] = math.nan
            return True
        if v not in queue:
            queue.append(v)
            self.since[v] = t
        return False

    def moved(self, v: int, before: int, after: int) -> None:
        """Vehicle v's move from cell `before` onto `after` ended: it lets go of a zone it left."""
        z = self.zone[before]
        if z >= 0 and self.zone[after] != z:
            self.holder[z] = -1

    def waits_at(self, end: float) -> list[float]:
        """Every entry's wait, and the waits of the vehicles still queued at `end` (s), counted until then:
        without them a rule that leaves vehicles waiting at the mouths would look better than it is."""
        return self.waits + [end - self.since[v] for queue in self.queue for v in queue]
