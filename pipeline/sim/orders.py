"""Orders and batteries in the loop (docs/attributes.md, "The simulator"): what each arriving task carries, and
each vehicle's battery, its drain, its charges and its stranding. Fleet (fleet.py) holds one Orders and, with
`simulate.battery`, one Energy per shift; with both at their defaults a shift is today's, bit for bit.

Orders. Every arrival, lost or not, draws four uniforms from the orders' own stream (spawned after today's four,
so theirs are unchanged): its priority class (1 with `priority_share`, else 0), whether it is urgent
(`urgent_share`) and its due time (arrival + uniform in `due_window_s`), and its drop-off dock (a named one by
`dock_shares`, else the dock nearest its pick). So the n-th arrival carries the same attributes under every
policy (common random numbers, as the arrival times are).

Batteries. Each vehicle starts with a state of charge uniform in `battery_start` (a stream of its own). Driving
drains `battery.drain_per_m_empty` per metre empty (to a pick or a charger) and `drain_per_m_loaded` per metre
with a pallet; each pick and each drop takes `drain_per_lift` when it starts. A vehicle whose battery runs out,
on the way or at a lift, is stranded: it stops where it is for the rest of the shift (on a cell, or part-way
into the next one, which it keeps holding), and its task, if any, stays unserved. The policy sees the battery in
its state; a charge answer (a negative choice, core.attributes.charger_of) sends the vehicle empty to that
charger, where it charges at `battery.charge_per_s` up to `charge_to` and is free again (with `charge_resume`, it
may leave for a task from that state of charge on). A charger charges
`vehicles_per_charger` vehicles at a time; the others wait at it in order of arrival. A vehicle sent to charge
that is already at `charge_to` (the rule finds no task it could finish even so) does not go; it idles until the
next task arrives.
"""
from __future__ import annotations

import math

import numpy as np

from ..config import Battery, LayoutError, Simulate
from ..core.attributes import Attributes, Hierarchy
from .plan import Plan

STRANDED_BELOW = 1e-12   # state of charge: what is left when the event of running out comes (float noise)


class Orders:
    """The attributes of each arrival: (priority, due time in s of the shift or inf, dock index or -1)."""

    def __init__(self, cfg: Simulate, dock_ids: list[str], rng: np.random.Generator, where: str = "tasks.yaml"):
        self.cfg, self.rng = cfg, rng
        unknown = [d for d in cfg.dock_shares if d not in dock_ids]
        if unknown:
            known = ", ".join(dock_ids) if dock_ids else "none: it lists no docks"
            raise LayoutError(f"layout.yaml: 'simulate.dock_shares' names dock {unknown[0]!r}; expected a dock id "
                              f"of {where} ({known})")
        self.docks = [dock_ids.index(d) for d in cfg.dock_shares]
        self.bounds = np.cumsum(list(cfg.dock_shares.values())).tolist()
        self.on = bool(cfg.priority_share > 0 or cfg.urgent_share > 0 or cfg.dock_shares)

    def draw(self, t: float) -> tuple[int, float, int]:
        if not self.on:
            return 0, math.inf, -1
        u = self.rng.random(4).tolist()
        cfg, (lo, hi) = self.cfg, self.cfg.due_window_s
        due = t + lo + u[2] * (hi - lo) if u[1] < cfg.urgent_share else math.inf
        dock = next((d for d, b in zip(self.docks, self.bounds) if u[3] < b), -1)
        return int(u[0] < cfg.priority_share), due, dock


def state_attributes(trace, tasks: list[int], t: float, battery: float) -> Attributes:
    """The attributes of one dispatch state (1, P): the pending tasks' classes, due_in_s (due time - now) and
    docks, the vehicle's battery (nan: none modelled)."""
    return Attributes(np.array([[trace.priority[k] for k in tasks]], np.int64),
                      np.array([[trace.due[k] - t for k in tasks]], np.float64),
                      np.array([[trace.dock[k] for k in tasks]], np.int64), np.array([battery], np.float64))


class Energy:
    """The batteries and chargers of one shift. `level` is each vehicle's state of charge; the trace keeps each
    charge (vehicle, charger, decided, arrived, plugged, done: s, nan not yet) and each vehicle's stranding."""

    def __init__(self, plan: Plan, cfg: Simulate, battery: Battery, rule: Hierarchy, rng: np.random.Generator,
                 trace, where: str = "tasks.yaml"):
        grid = plan.grid
        if not grid.charger_ids:
            raise LayoutError(f"layout.yaml: 'simulate.battery' is true but {where} lists no chargers; expected "
                              f"'chargers: [{{id, x, y}}]' in {where} for the vehicles to charge at")
        self.cfg, self.battery, self.trace = cfg, battery, trace
        self.cells = rule.charger_cells.tolist()
        if cfg.traffic_rule == "aisle_exclusive" and (plan.aisle[self.cells] >= 0).any():
            c = int(np.flatnonzero(plan.aisle[self.cells] >= 0)[0])
            raise LayoutError(f"{where}: charger {grid.charger_ids[c]} lies in aisle "
                              f"{grid.aisle_names[plan.aisle[self.cells[c]]]}; traffic_rule aisle_exclusive expects "
                              "chargers outside the aisles (a charging vehicle would hold the aisle)")
        self.targets = [plan.site_target(c) for c in self.cells]
        lo, hi = cfg.battery_start
        self.level = rng.uniform(lo, hi, cfg.vehicles).tolist()
        self.rate = {False: battery.drain_per_m_empty, True: battery.drain_per_m_loaded}
        self.plugged = [[] for _ in self.cells]        # vehicles charging at each charger
        self.queue = [[] for _ in self.cells]          # vehicles waiting at each charger, in order of arrival
        self.session = [-1] * cfg.vehicles             # each vehicle's charge in trace.charges, -1: none
        self.resting: set[int] = set()                 # sent to charge when full: idle until the next arrival
        trace.stranded = [math.nan] * cfg.vehicles

    def empty_at(self, t: float, sp: list[float], loaded: list[bool]) -> float:
        """s: the first moment a moving vehicle runs out (inf: none will before it stops)."""
        out = math.inf
        for v, s in enumerate(sp):
            if s > 0 and self.rate[loaded[v]] > 0:
                out = min(out, t + self.level[v] / (self.rate[loaded[v]] * s))
        return out

    def drive(self, v: int, metres: float, loaded: bool) -> None:
        self.level[v] -= self.rate[loaded] * metres

    def out(self) -> list[int]:
        """The vehicles not yet stranded whose battery has run out."""
        return [v for v, b in enumerate(self.level) if b <= STRANDED_BELOW and math.isnan(self.trace.stranded[v])]

    def lift(self, v: int) -> bool:
        """A pick or a drop starts: its energy taken; False when the battery cannot give it (stranded)."""
        self.level[v] -= self.battery.drain_per_lift
        return self.level[v] > STRANDED_BELOW

    def strand(self, v: int, t: float) -> None:
        self.level[v] = 0.0
        self.trace.stranded[v] = t

    def send(self, v: int, charger: int, t: float) -> int:
        """A charge answer for vehicle v: the target to drive to, or -1 when it is full already (it rests)."""
        if self.level[v] >= self.cfg.charge_to - STRANDED_BELOW:
            self.resting.add(v)
            return -1
        self.session[v] = len(self.trace.charges)
        self.trace.charges.append([v, charger, t, math.nan, math.nan, math.nan])
        return self.targets[charger]

    def arrive(self, v: int, t: float) -> float:
        """Vehicle v is at its charger: s when its charge ends (inf: it waits for a free place)."""
        charge = self.trace.charges[self.session[v]]
        charge[3] = t
        c = charge[1]
        if len(self.plugged[c]) < self.cfg.vehicles_per_charger:
            return self.plug(v, t)
        self.queue[c].append(v)
        return math.inf

    def plug(self, v: int, t: float) -> float:
        charge = self.trace.charges[self.session[v]]
        charge[4] = t
        self.plugged[charge[1]].append(v)
        return t + max(0.0, self.cfg.charge_to - self.level[v]) / self.battery.charge_per_s

    def plugged_in(self, v: int) -> bool:
        """Whether vehicle v is charging now (not driving to a charger or waiting at a full one)."""
        return self.session[v] >= 0 and v in self.plugged[self.trace.charges[self.session[v]][1]]

    def now(self, v: int, t: float) -> float:
        """Vehicle v's state of charge at t: while it is plugged in, with what its charger has added since."""
        if not self.plugged_in(v):
            return self.level[v]
        added = (t - self.trace.charges[self.session[v]][4]) * self.battery.charge_per_s
        return max(self.level[v], min(self.cfg.charge_to, self.level[v] + added))

    def resumable(self, v: int, t: float) -> bool:
        """Whether vehicle v is plugged in at or above simulate.charge_resume (it may be given a task)."""
        r = self.cfg.charge_resume
        return r is not None and self.plugged_in(v) and self.now(v, t) >= r - STRANDED_BELOW

    def done(self, v: int, t: float, early: bool = False) -> tuple[int, float]:
        """Vehicle v's charge ended at t (`early`: it leaves for a task, at what it has reached): (the vehicle that
        plugs in now, s its charge ends), or (-1, inf)."""
        charge = self.trace.charges[self.session[v]]
        charge[5] = t
        self.level[v] = self.now(v, t) if early else max(self.level[v], self.cfg.charge_to)
        self.session[v] = -1
        c = charge[1]
        self.plugged[c].remove(v)
        if self.queue[c]:
            nxt = self.queue[c].pop(0)
            return nxt, self.plug(nxt, t)
        return -1, math.inf
