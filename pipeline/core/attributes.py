"""What orders and vehicles carry besides places, and the rule's hierarchy over it (docs/attributes.md).

An order may carry a priority class (higher first), a due time (seconds until it must be picked) and a
drop-off dock; a vehicle may carry its battery's state of charge. The hierarchy the paper's rule sits inside:
  1. feasibility: a vehicle with a battery takes only a task it can finish (drive to the pick, pick, carry to
     the task's dock, drop) and still reach the nearest charger with settings.battery.reserve left; one that
     can take none is sent to the charger nearest it by path (a decision of its own kind);
  2. then settings.rule.order, by default: due (tasks at risk first, earliest due first: at risk when the
     slack, due_in_s less the path time to the pick at simulate.speed_empty, is below rule.at_risk_s),
     priority (highest class first), traffic (fewest other vehicles heading to the aisle), path (nearest);
  3. an exact tie on all of them goes to the task listed first in tasks.yaml (the smallest slot index).
A state that carries none of it (no attributes: Requests.attrs is None) is decided by the paper's rule in
core.oracle exactly as before; one whose attributes are all the defaults is decided the same way here (the
same keys in the same order, tests/test_attributes.py).

A chosen slot is an index >= 0; a charge decision is encoded as -1 - charger index (`charger_of`).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.sparse.csgraph import dijkstra

from ..config import LayoutError, Settings
from .distances import move_graph
from .grid import AREA, Layout
from .oracle import path_micrometres

LATEST = np.iinfo(np.int64).max // 4    # a key no real value reaches: "not at risk", "infeasible"
# What a network that reads attributes gets of each pending task (Hierarchy.features), and its values for a
# task and vehicle without attributes: open, not at risk, not the earliest due, of the highest class (all 0),
# class 0, due and slack at their "none" ends, a full battery.
FEATURES = ("open", "at_risk", "earliest_at_risk", "earliest_due", "top_priority", "priority", "due", "slack",
            "battery")
PLAIN = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 2.0, 4.0, 1.0)
DUE_SCALE_S = 600.0     # s; the due feature is due_in_s over this, clipped to [-1, 2] (2: no due time)
NO_DUE = np.array([2.0, 4.0], np.float32)    # the due and slack features of a task without a due time
LOWEST = np.iinfo(np.int64).min              # a class below every real one (np.iinfo costs microseconds a call)


@dataclass
class Attributes:
    """A batch's attributes, aligned with Requests.pending (padding repeats a row's first task's)."""
    priority: np.ndarray     # (N, P) int64 class, higher first; 0 when not given
    due_s: np.ndarray        # (N, P) float64 s until the task must be picked; inf when not given
    dock: np.ndarray         # (N, P) int64 index into Layout.dock_ids; -1: the nearest dock
    battery: np.ndarray      # (N,) float64 state of charge, 0-1; nan when not given

    @classmethod
    def plain(cls, n: int, p: int) -> "Attributes":
        return cls(np.zeros((n, p), np.int64), np.full((n, p), np.inf), np.full((n, p), -1, np.int64),
                   np.full(n, np.nan))

    def take(self, rows: np.ndarray, order: np.ndarray | None = None) -> "Attributes":
        """The rows `rows`, their task columns reordered by `order` (len(rows), P') when given."""
        cols = (lambda a: np.take_along_axis(a[rows], order, 1)) if order is not None else (lambda a: a[rows])
        return Attributes(cols(self.priority), cols(self.due_s), cols(self.dock), self.battery[rows])


def charger_of(chosen: np.ndarray) -> np.ndarray:
    """(N,) the charger index of each charge decision in `chosen`, -1 for a task."""
    chosen = np.asarray(chosen)
    return np.where(chosen < 0, -1 - chosen, -1)


def corner_cell(grid: Layout, corner: str) -> int:
    """The operating-area cell nearest a corner of the map (ties: the smallest flat index)."""
    h, w = grid.shape
    x = grid.origin[0] + (w * grid.cell_size if corner.endswith("right") else 0.0)
    y = grid.origin[1] + (h * grid.cell_size if corner.startswith("upper") else 0.0)
    area = grid.area_cells
    gap = np.hypot(*(grid.cell_centres(area) - (x, y)).T)
    return int(area[np.argmin(gap)])


def site_cells(grid: Layout, xy: np.ndarray, ids: list[str], kind: str, reach: float) -> np.ndarray:
    """(K,) operating-area cell of each dock or charger, in tasks.yaml's order; a LayoutError naming the first
    one off the drivable floor."""
    cells, _ = grid.snap(np.asarray(xy, float).reshape(-1, 2), reach)
    if (cells < 0).any():
        i = int(np.flatnonzero(cells < 0)[0])
        raise LayoutError(f"tasks.yaml: {kind} {ids[i]} at ({xy[i][0]:.2f}, {xy[i][1]:.2f}) has no operating-area "
                          f"cell within reach {reach} m; expected a {kind} on the drivable floor")
    return cells.astype(np.int64)


class Hierarchy:
    """The rule over a layout's states with attributes, for one set of settings. The charger and dock
    distances are built at the first state that needs them (one Dijkstra from the chargers)."""

    def __init__(self, grid: Layout, settings: Settings | None = None):
        self.grid, self.settings = grid, settings or Settings()
        self.rule, self.battery = self.settings.rule, self.settings.battery

    @cached_property
    def dock_cells(self) -> np.ndarray:
        """(D,) the docks' cells in tasks.yaml's order; without docks, the simulator's default dock."""
        g = self.grid
        if g.dock_ids:
            return site_cells(g, g.dock_xy, g.dock_ids, "dock", self.settings.reach)
        return np.array([corner_cell(g, self.settings.simulate.default_dock)])

    @cached_property
    def charger_cells(self) -> np.ndarray:
        return site_cells(self.grid, self.grid.charger_xy, self.grid.charger_ids, "charger", self.settings.reach)

    @cached_property
    def charger_field(self) -> np.ndarray:
        """(C, H*W) path metres from each charger to every cell (inf off the operating area)."""
        area = self.grid.cells == AREA
        return np.atleast_2d(dijkstra(move_graph(area, self.grid.cell_size), directed=False,
                                      indices=self.charger_cells))

    @cached_property
    def pick_dock(self) -> np.ndarray:
        """(S, D) path metres from each slot's pick cell to each dock."""
        return np.asarray(self.grid.dist[np.arange(len(self.grid.task_ids))[:, None], self.dock_cells[None, :]],
                          np.float64)

    def warm(self) -> "Hierarchy":
        """Build the dock and charger distances now rather than at the first state with a battery."""
        self.pick_dock
        if self.grid.charger_ids:
            self.legs
        return self

    def path_m(self, req) -> np.ndarray:
        """(N, P) path metres from the vehicle to each pending pick cell."""
        return np.asarray(self.grid.dist[req.pending, req.vehicle[:, None]], np.float64)

    @cached_property
    def legs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """((S,) path metres from each pick cell to its nearest dock, (S,) and from that dock to its nearest
        charger, (D,) from each dock to its nearest charger, (S, D) pick_dock): the legs feasible() adds up."""
        nearest = np.argmin(self.pick_dock, axis=1)
        home = self.charger_field[:, self.dock_cells].min(0)                    # dock -> nearest charger
        return self.pick_dock[np.arange(len(nearest)), nearest], home[nearest], home, self.pick_dock

    def feasible(self, req, path: np.ndarray | None = None) -> np.ndarray:
        """(N, P) bool: the vehicle can do the task and still reach a charger above the reserve (True where
        no battery is given). `path`: self.path_m(req), when the caller has it."""
        a, b = req.attrs, self.battery
        has = ~np.isnan(a.battery)
        if not has.any():
            return np.ones(req.pending.shape, bool)
        to_nearest, nearest_home, home, pick_dock = self.legs
        named = a.dock >= 0                                                     # else the nearest dock
        dock = np.maximum(a.dock, 0)
        loaded = np.where(named, pick_dock[req.pending, dock], to_nearest[req.pending])
        back = np.where(named, home[dock], nearest_home[req.pending])
        need = (b.drain_per_m_empty * ((self.path_m(req) if path is None else path) + back)
                + b.drain_per_m_loaded * loaded + 2 * b.drain_per_lift)
        return ~has[:, None] | (a.battery[:, None] - need >= b.reserve)

    def level_keys(self, req, level: str) -> np.ndarray:
        """(N, P) int64 the key of one level of rule.order: smaller is better."""
        a = req.attrs
        if level == "path":
            return path_micrometres(self.grid.dist, req.vehicle, req.pending)
        if level == "traffic":
            return np.take_along_axis(req.counts, self.grid.task_aisle[req.pending], axis=1).astype(np.int64)
        if level == "priority":
            return -a.priority.astype(np.int64)
        if level == "deadline":
            return np.where(np.isfinite(a.due_s), np.rint(np.where(np.isfinite(a.due_s), a.due_s, 0) * 1e3),
                            LATEST).astype(np.int64)
        if level == "due":
            if not np.isfinite(a.due_s).any():                 # no due times: no path lookup
                return np.full(a.due_s.shape, LATEST, np.int64)
            slack = a.due_s - self.path_m(req) / self.settings.simulate.speed_empty
            at_risk = np.isfinite(a.due_s) & (slack < self.rule.at_risk_s)
            return np.where(at_risk, np.rint(np.where(at_risk, a.due_s, 0) * 1e3), LATEST).astype(np.int64)
        raise LayoutError(f"layout.yaml: 'rule.order' names {level!r}; expected levels of due, deadline, priority, "
                          f"traffic, path")

    def open_(self, req, energy: str) -> np.ndarray:
        """(N, P) bool: the tasks a vehicle may take. energy "task": those it can finish (feasible); "critical":
        all, unless its battery is below the reserve, then none (openTCS: a vehicle at critical energy takes
        only a recharge order); "none": all."""
        if energy == "task":
            return self.feasible(req)
        low = req.attrs.battery < self.battery.reserve if energy == "critical" else np.zeros(len(req.vehicle), bool)
        return np.broadcast_to(~low[:, None], req.pending.shape)

    def keys(self, req, levels, energy: str = "task") -> list[np.ndarray]:
        """The (N, P) keys that decide, the first first: closed tasks last, then each level, then the slot."""
        return [np.where(self.open_(req, energy), 0, LATEST), *(self.level_keys(req, lv) for lv in levels),
                req.pending.astype(np.int64)]

    def charge(self, req, feasible: np.ndarray) -> np.ndarray:
        """(N,) the charger each vehicle with a battery and no feasible task goes to, -1 for the others."""
        out = np.full(len(feasible), -1, np.int64)
        stuck = ~np.isnan(req.attrs.battery) & ~feasible.any(1)
        if stuck.any():
            out[stuck] = np.argmin(self.charger_field[:, req.vehicle[stuck]], axis=0)
        return out

    def choose(self, req, levels=None, energy: str = "task") -> np.ndarray:
        """(N,) chosen slot per state, or -1 - charger for a charge decision (charger_of); `levels` default
        rule.order, `energy` as in open_."""
        keys = self.keys(req, self.rule.order if levels is None else levels, energy)
        best = np.lexsort(keys[::-1], axis=-1)[:, 0]
        chosen = req.pending[np.arange(len(best)), best]
        stuck = self.charge(req, keys[0] == 0)
        return np.where(stuck >= 0, -1 - stuck, chosen)

    def ranking(self, req) -> tuple[np.ndarray, np.ndarray]:
        """((N, P) the pending slots in the order rule.order takes them, their tie groups (core.oracle.key_groups:
        equal numbers for tasks equal on every level, which only the slot index orders)): the extended rule's
        whole order, the ranked loss's target. Closed tasks (infeasible) come last."""
        keys = self.keys(req, self.rule.order)
        by = np.lexsort(keys[::-1], axis=-1)
        levels = np.stack([np.take_along_axis(k, by, 1) for k in keys[:-1]])       # (L, N, P) in that order
        steps = (np.diff(levels, axis=2) != 0).any(0)
        ties = np.concatenate([np.zeros((len(by), 1), np.int64), np.cumsum(steps, axis=1)], axis=1)
        return np.take_along_axis(req.pending, by, 1), ties

    def features(self, req, feasible: np.ndarray | None = None, path: np.ndarray | None = None) -> np.ndarray:
        """(N, P, len(FEATURES)) float32 what a network that reads attributes gets of each pending task (docs/
        attributes.md, "The network"): whether the vehicle can finish it (open), whether it is at risk, whether it
        is the earliest due of the open tasks at risk and of all the open ones with a due time, whether its class
        is the highest of the open tasks, its class, due time and slack (scaled, clipped), and the vehicle's
        battery. The due time and slack of a task not at risk read as none unless rule.order has "deadline". A
        state without attributes gives every task PLAIN. `feasible` and `path`: self.feasible(req) and
        self.path_m(req), when the caller has them. It runs on every decision of such a network, on one state at
        a time, so it keeps to few numpy calls (np.clip, np.stack and np.where cost more than the arithmetic on
        five tasks)."""
        n, p = req.pending.shape
        out = np.empty((n, p, len(PLAIN)), np.float32)
        if req.attrs is None:
            out[...] = PLAIN
            return out
        a = req.attrs
        open_ = self.feasible(req) if feasible is None else feasible
        timed = open_ & np.isfinite(a.due_s)
        out[..., 0] = open_
        if timed.any():
            due = np.where(timed, a.due_s, np.inf)
            slack = due - (self.path_m(req) if path is None else path) / self.settings.simulate.speed_empty
            risky = timed & (slack < self.rule.at_risk_s)
            out[..., 1] = risky
            out[..., 2] = risky & (due == np.where(risky, due, np.inf).min(1, keepdims=True))
            # Only levels of rule.order order tasks by these: a due time not at risk orders nothing unless
            # "deadline" is a level, so it reads as none; the tasks the upper levels leave then have equal
            # features, and the network's own scores decide among them, as the paper's rule does.
            if "deadline" not in self.rule.order:
                timed = risky
                out[..., 3] = out[..., 2]                 # the earliest due of the tasks at risk, as above
            else:
                out[..., 3] = timed & (due == np.where(timed, due, np.inf).min(1, keepdims=True))
            out[..., 6] = np.where(timed, np.minimum(np.maximum(a.due_s / DUE_SCALE_S, -1), 2), 2.0)
            out[..., 7] = np.where(timed, np.minimum(np.maximum(slack / max(self.rule.at_risk_s, 1.0), -2), 4), 4.0)
        else:
            out[..., 1:4] = 0.0
            out[..., 6:8] = NO_DUE
        prio = np.where(open_, a.priority, LOWEST)
        out[..., 4] = open_ & (prio == prio.max(1, keepdims=True))
        out[..., 5] = np.minimum(np.maximum(a.priority, -3), 3) / 3
        out[..., 8] = np.where(np.isnan(a.battery), 1.0, a.battery)[:, None]
        return out

    @property
    def upper_levels(self) -> list[str]:
        """The levels of rule.order above the first of traffic and path: what candidates() narrows by."""
        order = list(self.rule.order)
        return order[:min([order.index(lv) for lv in ("traffic", "path") if lv in order] + [len(order)])]

    def candidates(self, req) -> tuple[np.ndarray, np.ndarray]:
        """((N, P) bool, (N,) charger or -1): the pending tasks still open when the levels of rule.order above
        the first of traffic and path have decided (the paper's rule, which the networks learned, decides
        among them), and the charge decisions."""
        keys = self.keys(req, self.upper_levels)[:-1]              # the slot breaks no tie here
        keep = np.ones(req.pending.shape, bool)
        for k in keys:
            k = np.where(keep, k, LATEST + 1)
            keep &= k == k.min(axis=1, keepdims=True)
        return keep, self.charge(req, keys[0] == 0)


# ---------------------------------------------------------------- drawn attributes and their classes

CLASSES = ("any", "at_risk", "mixed_priority", "low_battery")


def draw_attributes(rng: np.random.Generator, n: int, p: int, mix, n_docks: int) -> Attributes:
    """Attributes for n states of p pending tasks, drawn as settings.mix says (a dock only with docks)."""
    prio = np.where(rng.random((n, p)) < mix.priority_share, rng.integers(1, mix.priority_classes + 1, (n, p)), 0)
    due = np.where(rng.random((n, p)) < mix.due_share, rng.uniform(*mix.due_window_s, (n, p)), np.inf)
    dock = np.where(rng.random((n, p)) < mix.dock_share, rng.integers(0, max(n_docks, 1), (n, p)), -1) \
        if n_docks else np.full((n, p), -1)
    battery = np.where(rng.random(n) < mix.battery_share, rng.uniform(*mix.battery_range, n), np.nan)
    if mix.battery_away_share:                            # drawn last: the draws above stay as they were
        away = rng.random(n) < mix.battery_away_share
        battery = np.where(away & ~np.isnan(battery), rng.uniform(mix.battery_range[1], 1.0, n), battery)
    return Attributes(prio.astype(np.int64), due, dock.astype(np.int64), battery)


def with_chargers(grid: Layout, rule: "Hierarchy") -> Layout:
    """`grid` itself when it lists chargers; else a copy whose chargers stand where its docks are (scoring the
    battery levels on a layout that names none)."""
    if grid.charger_ids:
        return grid
    import dataclasses
    xy = grid.cell_centres(rule.dock_cells)
    return dataclasses.replace(grid, charger_ids=[f"at dock {i + 1}" for i in range(len(xy))], charger_xy=xy)


def classes(rule: Hierarchy, req) -> dict[str, np.ndarray]:
    """(N,) bool per attribute class: at_risk (a pending task at risk), mixed_priority (the pending tasks'
    classes differ), low_battery (a pending task the battery cannot finish), any (every state)."""
    n, width = req.pending.shape
    real = np.arange(width)[None, :] < req.n_pending[:, None]
    due = rule.level_keys(req, "due")
    prio = np.where(real, req.attrs.priority, req.attrs.priority[:, :1])
    return {"any": np.ones(n, bool), "at_risk": (due < LATEST).any(1),
            "mixed_priority": prio.min(1) != prio.max(1), "low_battery": (~rule.feasible(req)).any(1)}
