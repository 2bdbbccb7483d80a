"""The fleet planner: decisions for the fleet, not for one free vehicle at a time (docs/fleet.md). Off unless a
`simulate.fleet_*` setting turns it on (planner_on); then Fleet.assign asks it instead of asking the policy for
each free vehicle in vehicle order, and a shift with every fleet_* setting at its default is today's, bit for bit.

batch (fleet_batch)       the free vehicles of one moment and the pending tasks: a min-cost matching
                          (scipy.optimize.linear_sum_assignment) on path time (metres / speed_empty, from the cell a
                          vehicle is on or moving into) plus fleet_aisle_s per vehicle outside the matching already
                          heading to the task's aisle (driving to a pick there, or picking). Every free vehicle gets
                          a task while one is pending, as under the rule. With one free vehicle and fleet_aisle_s
                          above every path time it is the paper's rule (ties aside); two vehicles of one matching
                          do not count each other's aisle.
reassign (fleet_reassign) when a task arrives or a vehicle becomes free, the matching also holds the vehicles
                          driving empty to a pick, with their tasks; each of those tasks stays assigned (to the
                          vehicle that reaches it soonest, in the matching), and keeping its own task is worth
                          fleet_hysteresis_s to a vehicle, and a vehicle whose task changed (it lost one, or took
                          one another vehicle held) stays out of the matchings for fleet_hysteresis_s, so no task
                          goes back to a vehicle within that time. A vehicle left without a task is free: it ends
                          its cell move, then waits, parks or takes the next task.
park (fleet_park)         a free vehicle with nothing pending drives to a parking cell: among the cells outside the
                          aisles next to an aisle (mouths) and the docks (core/parking.py: at most 64, evenly thinned),
                          the one that most lowers the arrival-weighted path distance from the slots to the
                          nearest free vehicle (weights: tasks arrived at each slot in this shift, plus one). The
                          choice among pending tasks stays the policy's, or the matching's.
lookahead                 the clairvoyant bound (fleet_lookahead_s > 0, with reassignment): an arrival is revealed
                          this many seconds early, its slot drawn then (from the same stream, among the slots free
                          then), and is pending for the planner from then on, for vehicles that the tasks already
                          there leave without one and that would reach it at most JUST_IN_TIME_S early (a vehicle
                          parked at an aisle slot for minutes would block the aisle); one that reaches it early
                          waits for it (reassignable), its wait counted from its arrival. Not deployable: it says how much knowing the
                          future is worth to this planner; it is not a proven bound on every policy.

The matching itself (its costs, the hysteresis, the tiers) is core/matching.py's, which the service's
POST /v1/assign asks too. Under the `model` policy its costs are the network's scores (core/netcosts.py): the
network taught the rule, read by the matching. Orders and batteries are not modelled by the matching (refused); parking keeps them,
as it leaves the choice to the policy.
"""
from __future__ import annotations

import math

import numpy as np

from ..config import LayoutError, Simulate
from ..core.matching import JUST_IN_TIME_S, Problem, solve
from ..core.parking import parking_cells, placements
from .summary import IDLE, PICKING, TO_PICK

def matching_on(cfg: Simulate) -> bool:
    """Whether a fleet_* setting asks for the matching (batch, reassignment or the lookahead; parking alone not)."""
    return bool(cfg.fleet_batch or cfg.fleet_reassign or cfg.fleet_lookahead_s > 0)


def planner_on(cfg: Simulate) -> bool:
    """Whether any fleet_* setting asks for the planner."""
    return matching_on(cfg) or bool(cfg.fleet_park)


def planner_figures(tr, cfg: Simulate) -> dict:
    """The planner's own figures (none when it is off, so today's summaries keep their keys): reassignments,
    and those that left a task with no vehicle (back to pending)."""
    if not planner_on(cfg):
        return {}
    return {"reassignments": len(tr.reassigned), "reassigned_to_none": sum(1 for r in tr.reassigned if r[3] < 0)}


class Planner:
    """The fleet planner of one shift (Fleet holds one when planner_on). decide(t) sets targets on the fleet and
    returns the vehicles that must start a move now (those on a cell; a moving one turns at its next cell)."""

    def __init__(self, fleet):
        cfg = fleet.cfg
        self.fleet, self.cfg = fleet, cfg
        self.matching = matching_on(cfg)
        self.reassign = bool(cfg.fleet_reassign or cfg.fleet_lookahead_s > 0)
        if cfg.traffic_rule == "aisle_exclusive":
            raise LayoutError("layout.yaml: 'simulate.fleet_*' is on with traffic_rule aisle_exclusive; expected "
                              "slowdown, no_passing or none (a vehicle the planner redirects would keep its place "
                              "in a mouth's queue)")
        if self.matching and fleet.with_attrs:
            raise LayoutError("layout.yaml: 'simulate.fleet_batch', 'fleet_reassign' or 'fleet_lookahead_s' is on "
                              "with orders or batteries; expected neither (the matching weighs path time and "
                              "aisles only)")
        self.net = fleet.net_costs                   # core.netcosts.NetCosts: the costs from a network, or None
        if self.net is not None and cfg.fleet_lookahead_s > 0:
            raise LayoutError("--policy model with 'simulate.fleet_lookahead_s' > 0; expected 0 (the clairvoyant "
                              "bound is the rule's: a network scores the tasks that are there)")
        n, grid = len(fleet.cell), fleet.plan.grid
        self.frozen_until = [-math.inf] * n          # s: a vehicle whose task changed stays out until then
        self.tasks_seen = 0                          # tasks that had appeared at the last decision
        self.free_seen: set[int] = set()             # vehicles free at the last decision
        self.arrivals = np.zeros(len(grid.task_ids))    # tasks arrived per slot, this shift
        self.parked: dict[int, int] = {}             # free vehicle -> the parking cell it was sent to
        if cfg.fleet_park:
            plan = fleet.plan
            self.cand = parking_cells(plan.aisle, plan.nbr, plan.start_cells, plan.dock_cells)
            slots = np.arange(len(grid.task_ids))
            self.d_cand = np.asarray(grid.dist[slots[:, None], self.cand[None, :]], np.float64)   # (S, C) metres

    def decide(self, t: float) -> list[int]:
        f = self.fleet
        free = [v for v in range(len(f.cell)) if f.phase[v] == IDLE]
        news = self.news(free)
        if self.matching:
            out = self.matched(t, free, news)
        else:
            out = [v for v in free if f.pending and f.dispatch(v, t) and f.nxt[v] < 0]
        if self.cfg.fleet_park and not f.pending:
            out += self.park([v for v in free if f.phase[v] == IDLE])
        return out

    def next_event(self, t: float) -> float:
        """s: when the bound must look again (no other event may come before): the next arrival of a task it
        knows, and while a free vehicle waits for a task not yet there, every JUST_IN_TIME_S."""
        f, arrived = self.fleet, self.fleet.trace.arrived
        known = [k for k in f.pending if arrived[k] > t] + [f.task[v] for v in range(len(f.cell)) if f.phase[v] == TO_PICK]
        soon = min((arrived[k] for k in known if arrived[k] > t), default=math.inf)
        waiting = known and any(p == IDLE for p in f.phase)
        return min(soon, t + JUST_IN_TIME_S) if waiting else soon

    def news(self, free: list[int]) -> bool:
        """Whether a task appeared or a vehicle became free since the last decision (then reassignment runs)."""
        f = self.fleet
        appeared = len(f.trace.task_slot)
        np.add.at(self.arrivals, f.trace.task_slot[self.tasks_seen:appeared], 1.0)
        fresh = appeared > self.tasks_seen or not self.free_seen.issuperset(free)
        self.tasks_seen, self.free_seen = appeared, set(free)
        return fresh

    def matched(self, t: float, free: list[int], news: bool) -> list[int]:
        """The matching of the free vehicles (and, with reassignment on news, those driving empty) to the
        pending tasks (and theirs), core.matching.solve's; applied to the fleet."""
        f = self.fleet
        n = len(f.cell)
        drivers = [v for v in range(n) if f.phase[v] == TO_PICK and t >= self.frozen_until[v]] \
            if self.reassign and news else []
        if not drivers and not (free and f.pending):
            return []
        vehicles, tasks = free + drivers, list(f.pending) + [f.task[v] for v in drivers]
        outside = [u for u in range(n) if f.phase[u] in (TO_PICK, PICKING) and u not in drivers]
        problem = Problem(cells=np.array([f.where(v) for v in vehicles], np.int64),
                          rest_m=np.array([f.left[v] if f.nxt[v] >= 0 else 0.0 for v in vehicles]),
                          drivers=len(drivers), slots=np.array([f.trace.task_slot[k] for k in tasks], np.int64),
                          ready_s=np.array([f.trace.arrived[k] for k in tasks]) - t,
                          heading=np.array([f.target[u] for u in outside], np.int64))
        cfg = self.cfg
        base = self.net(problem) if self.net is not None else None
        chosen = {vehicles[r]: tasks[c] for r, c in solve(f.plan.grid, problem, cfg.speed_empty, cfg.fleet_aisle_s,
                                                          cfg.fleet_hysteresis_s, base).items()}
        return self.apply(t, vehicles, chosen, {v: f.task[v] for v in drivers}, len(f.pending))

    def apply(self, t: float, vehicles: list[int], chosen: dict[int, int], held: dict[int, int],
              choices: int) -> list[int]:
        """Give each vehicle its chosen task (none: free); `held`: the drivers' tasks before. Tasks left over go
        back to pending, in order of appearance."""
        f, tr, out, given = self.fleet, self.fleet.trace, [], []
        taken = set(held.values())
        for v in vehicles:
            k = chosen.get(v, -1)
            if k == held.get(v, -1):
                continue
            if v in held or k in taken:                     # a reassignment: both sides keep it for a while
                self.frozen_until[v] = t + self.cfg.fleet_hysteresis_s
            if k < 0:
                f.phase[v], f.task[v], f.target[v], f.blocked[v] = IDLE, -1, -1, math.nan
                continue
            f.phase[v], f.task[v], f.target[v] = TO_PICK, k, tr.task_slot[k]
            tr.assigned[k], tr.vehicle[k] = t, v
            given.append(v)
            if f.nxt[v] < 0:
                out.append(v)
        f.pending = sorted((set(f.pending) | taken) - set(chosen.values()))
        owner = {k: v for v, k in chosen.items()}
        tr.reassigned += [(t, k, v, owner.get(k, -1)) for v, k in held.items() if owner.get(k, -1) != v]
        aisle = f.plan.grid.task_aisle
        for v in given:                                     # the dispatch figures, as Fleet.dispatch keeps them
            a = aisle[f.target[v]]
            tr.tisa.append(1 + sum(1 for u in range(len(f.cell)) if u != v and f.phase[u] in (TO_PICK, PICKING)
                                   and aisle[f.target[u]] == a))
            tr.aisle_vehicles.append(f.in_aisle(a, v))
            tr.choices.append(choices)
        return out

    def park(self, free: list[int]) -> list[int]:
        """Send the free vehicles not yet placed to parking cells, one after the other (parking_cells)."""
        f = self.fleet
        self.parked = {v: c for v, c in self.parked.items() if f.phase[v] == IDLE}
        todo = [v for v in free if v not in self.parked and f.target[v] < 0]
        if not todo:
            return []
        grid = f.plan.grid
        placed = list(self.parked.values()) + [f.where(u) for u in free if u not in todo and u not in self.parked]
        slots = np.arange(len(grid.task_ids))
        cover = (np.asarray(grid.dist[slots[:, None], np.array(placed, np.int64)[None, :]], np.float64).min(axis=1)
                 if placed else np.full(len(slots), np.inf))
        out = []
        for v, j in zip(todo, placements(self.arrivals + 1.0, cover, self.d_cand, len(todo))):
            cell = self.parked[v] = int(self.cand[j])
            if cell != f.where(v):
                f.target[v] = f.plan.site_target(cell)
                if f.nxt[v] < 0:
                    out.append(v)
        return out
