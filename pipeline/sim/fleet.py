"""The fleet: one closed-loop shift, event by event, and the summary of what happened.

The model. Vehicles drive the plan's shortest paths (plan.py). Pickup tasks appear as a Poisson process
(`task_rate_per_hour`) at slots drawn uniformly among the free ones (not pending, not assigned, not being
picked); an arrival that finds no free slot is counted and dropped. A free vehicle with pending tasks asks the
policy for one, given exactly what `dispatch` gets: its cell, the pending tasks, the other vehicles'
destinations (their assigned pickups not yet picked). It drives there (speed_empty), picks (pick_seconds),
carries the pallet to the nearest dock (speed_loaded), drops (drop_seconds) and is free again. Vehicles start on
distinct random operating-area cells outside the aisles. With orders or batteries (orders.py: priorities, due
times, docks by share, states of charge, chargers) the state also carries them, a loaded vehicle drives to its
task's dock, and a charge answer sends a vehicle to a charger; with those settings at their defaults nothing
of it runs.

Where a vehicle is: the cell it is moving into while it moves, else its cell. Traffic rules (settings
`simulate.traffic_rule`, CLI --traffic-rule):
  slowdown (default)  a move into an aisle cell runs at speed / (1 + slowdown_per_vehicle * n), n the other
                      vehicles in that aisle region (any phase: driving, picking, waiting);
  no_passing          a vehicle does not enter an aisle cell that another vehicle is on or moving into; it
                      takes another shortest-path-descending neighbour if one is free, waits otherwise, and
                      after `no_passing_patience` seconds may sidestep to any free neighbour (head-on
                      deadlocks); no slowdown;
  aisle_exclusive     one vehicle per aisle: the others wait at its mouth, first come first in (traffic.py,
                      which says why no shift can deadlock); outside the aisles cells are not exclusive; no
                      slowdown;
  none                free flow (the reference the traffic loss is measured against).
Time lost to traffic: the time every vehicle spent beyond free flow (slowed moves, waits), in seconds; its
share of the fleet's time (vehicles x shift seconds); under aisle_exclusive the mean and p95 wait at the mouths
per entry into an aisle (0 when it was free; a vehicle still waiting at the end: until then; None under the
other rules, where nobody waits at a mouth: no_passing's waits are at any held aisle cell, in blocked_s).

The simulation is event driven and exact (no time step): between two events (a move or a service ends, a task
arrives, a scene is due, a battery runs out) every speed is constant. It is deterministic for a seed:
arrivals, slot draws, start cells, the random policy, orders and batteries draw from six generators spawned
from numpy's SeedSequence(seed), so two policies with one seed see the same arrival times and orders (common
random numbers: differences are paired). Free vehicles ask the policy in vehicle order; with a simulate.fleet_*
setting on, the fleet planner decides instead (planner.py: batch matching, reassignment, parking, the clairvoyant
lookahead). The figures: summary.py.
"""
from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Callable

import numpy as np

from ..config import LayoutError, Settings, Simulate
from ..core.attributes import Hierarchy
from ..core.grid import Layout
from .orders import Energy, Orders, state_attributes
from .plan import Plan
from .planner import Planner, matching_on, planner_figures, planner_on
from .summary import (CHARGING, DROPPING, IDLE, PICKING, SERVICES, STRANDED, TO_CHARGER, TO_DOCK, TO_PICK, Trace,
                      battery_figures, order_figures, summarise)
from .traffic import AisleExclusive

POLICIES = ("std", "oracle", "opentcs", "model", "random")
EPS = 1e-9   # seconds / metres: what counts as "now" when events coincide


# ---------------------------------------------------------------- policies: one direct array call per dispatch

Policy = Callable[..., int]


def make_policy(grid: Layout, name: str, model=None, on_decision: Callable[[dict], None] | None = None,
                rule: Hierarchy | None = None) -> Policy:
    """policy(vehicle_cell, pending slots (P,), other vehicles' destination slots (K,), rng, attrs=None) -> chosen
    slot, or -1 - charger (a charge answer); attrs: the state's core.attributes.Attributes (1, P), None when the
    shift has no orders or batteries. oracle / std / opentcs / model go through core.policy.choose on a one-state
    Requests, exactly as `dispatch` decides (`rule`: the settings' hierarchy). With `on_decision`, the model
    decides through ModelPolicy.decide (the same argmax) and each decision goes to on_decision(message) as a
    pipeline.Decision message; the sink never changes a choice. random is blind to attributes and batteries."""
    from ..core.policy import Requests, choose, decision_messages
    if name == "random":
        return lambda cell, pending, dest, rng, attrs=None: int(pending[rng.integers(len(pending))])
    if name not in POLICIES:
        raise LayoutError(f"--policy is {name!r}; expected one of {', '.join(POLICIES)}")
    n_aisles = len(grid.aisle_names)

    def decide(cell, pending, dest, rng, attrs=None):
        counts = np.bincount(grid.task_aisle[dest], minlength=n_aisles)[None, :]       # (1, A)
        req = Requests(np.array([cell]), pending[None, :], np.array([len(pending)]), counts, [dest.tolist()], attrs)
        if name != "model" or on_decision is None:
            return int(choose(grid, req, name, model, rule)[0])
        t0 = time.perf_counter()
        chosen, confidence = model.decide(grid, req, rule)
        ms = 1000 * (time.perf_counter() - t0)
        sha = model.weights_sha256.get(int(model.scenario_of(req.n_pending)[0]), "")
        on_decision(decision_messages(grid, req, chosen, confidence, [sha], ms, source="simulate")[0])
        return int(chosen[0])
    return decide


# ---------------------------------------------------------------- the simulation

class Fleet:
    """One shift. Vehicle state is kept in Python lists: a fleet is a handful of vehicles, and scalar work on
    lists is faster than on tiny arrays; the per-cell work (paths, next hops) is precomputed in Plan."""

    def __init__(self, plan: Plan, cfg: Simulate, policy: Policy, seed: int,
                 on_scene: Callable[[dict], None] | None = None, rule: Hierarchy | None = None, net_costs=None):
        """`rule`: the hierarchy of the layout's settings (their rule, battery and reach; default the defaults'
        with `cfg`), which the policy decides by (make_policy's) and the docks and chargers come from;
        `net_costs`: the planner's matching costs from a network (core.netcosts.NetCosts), None: the rule's."""
        self.plan, self.cfg, self.policy, self.on_scene = plan, cfg, policy, on_scene
        # Today's four streams first: spawning more leaves them as they were (SeedSequence children by index).
        self.rng_arrival, self.rng_slot, self.rng_start, self.rng_policy, rng_orders, rng_battery = (
            np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(6))
        v = cfg.vehicles
        pool = plan.start_cells
        start = self.rng_start.choice(pool, v, replace=v > len(pool))
        self.cell = [int(c) for c in start]
        self.nxt = [-1] * v                  # cell being moved into, -1: not moving
        self.left = [0.0] * v                # metres left of the current move
        self.length = [0.0] * v              # metres of the current move
        self.phase = [IDLE] * v
        self.task = [-1] * v                 # task index being served
        self.target = [-1] * v               # slot index, or n_slots for the docks
        self.until = [math.inf] * v          # end of a pick or drop, s
        self.blocked = [math.nan] * v        # s since the vehicle waits to enter a held aisle cell (nan: not)
        self.slot_busy = np.zeros(plan.n_slots, bool)   # pending, assigned or being picked
        self.pending: list[int] = []         # task indices waiting for a vehicle, in order of arrival
        self.trace = Trace()
        self.no_passing = cfg.traffic_rule == "no_passing"
        self.slowdown = cfg.slowdown_per_vehicle if cfg.traffic_rule == "slowdown" else 0.0
        self.exclusive = AisleExclusive(plan, v) if cfg.traffic_rule == "aisle_exclusive" else None
        self.rule = rule = rule or hierarchy(plan, cfg)
        self.orders = Orders(cfg, plan.grid.dock_ids, rng_orders)
        self.energy = Energy(plan, cfg, rule.battery, rule, rng_battery, self.trace) if cfg.battery else None
        self.with_attrs = self.orders.on or self.energy is not None      # the policy sees attributes
        self.net_costs = net_costs
        self.planner = Planner(self) if planner_on(cfg) else None        # fleet_*: the fleet planner, else none

    # -- where vehicles are

    def where(self, v: int) -> int:
        return self.nxt[v] if self.nxt[v] >= 0 else self.cell[v]

    def held(self, cell: int, me: int) -> bool:
        """Another vehicle is on `cell` or moving into it."""
        return any(u != me and (self.cell[u] == cell or self.nxt[u] == cell) for u in range(len(self.cell)))

    def in_aisle(self, a: int, me: int) -> int:
        aisle = self.plan.aisle
        return sum(1 for u in range(len(self.cell)) if u != me and aisle[self.where(u)] == a)

    def speeds(self) -> list[float]:
        """m/s of each vehicle now (0 when not moving)."""
        aisle, out = self.plan.aisle, []
        for v in range(len(self.cell)):
            if self.nxt[v] < 0 or self.phase[v] == STRANDED:
                out.append(0.0)
                continue
            free = self.cfg.speed_loaded if self.phase[v] == TO_DOCK else self.cfg.speed_empty
            a = aisle[self.nxt[v]]
            out.append(free / (1 + self.slowdown * self.in_aisle(a, v)) if a >= 0 and self.slowdown else free)
        return out

    # -- the shift

    def run(self) -> Trace:
        cfg, tr = self.cfg, self.trace
        end = cfg.hours * 3600.0
        gap = 3600.0 / cfg.task_rate_per_hour                       # mean s between arrivals
        next_arrival = self.rng_arrival.exponential(gap)
        scene_every = cfg.scene_seconds if self.on_scene is not None and cfg.scene_seconds > 0 else math.inf
        next_scene = 0.0 if math.isfinite(scene_every) else math.inf
        look = cfg.fleet_lookahead_s                                # s of arrivals seen early (the bound; 0)
        t, n = 0.0, len(self.cell)
        while True:
            sp = self.speeds()
            t_next = min(end, next_arrival, next_scene)
            for v in range(n):
                if sp[v] > 0:
                    t_next = min(t_next, t + self.left[v] / sp[v])
                elif self.phase[v] in SERVICES:
                    t_next = min(t_next, self.until[v])
                elif (self.no_passing and self.blocked[v] == self.blocked[v]
                      and self.blocked[v] + cfg.no_passing_patience > t):
                    t_next = min(t_next, self.blocked[v] + cfg.no_passing_patience)   # may sidestep then
            if self.energy is not None:
                t_next = min(t_next, self.energy.empty_at(t, sp, [p == TO_DOCK for p in self.phase]))
            if look > 0:
                t_next = min(t_next, self.planner.next_event(t))         # a task a vehicle waits at arrives
            self.advance(t_next - t, sp)
            t = t_next
            for v in self.energy.out() if self.energy is not None else ():
                self.strand(v, t)
            if t >= end - EPS:
                break
            wants = []                                               # vehicles that need a next move
            for v in range(n):
                if self.nxt[v] >= 0 and self.left[v] <= EPS:         # a move ends: the vehicle is on its new cell
                    if self.exclusive is not None:
                        self.exclusive.moved(v, self.cell[v], self.nxt[v])
                    self.cell[v], self.nxt[v] = self.nxt[v], -1
                    wants.append(v)
                elif self.phase[v] in SERVICES and self.until[v] <= t + EPS:
                    self.service_done(v, t)
                    if self.phase[v] == TO_DOCK:
                        wants.append(v)
                elif self.nxt[v] < 0 and (self.phase[v] in (TO_PICK, TO_DOCK)
                                          or (self.phase[v] == IDLE and self.target[v] >= 0)):
                    wants.append(v)                                  # waiting at a held cell: try again
            while next_arrival <= t + EPS + look and next_arrival < end:
                self.arrive(next_arrival)
                next_arrival += self.rng_arrival.exponential(gap)
            wants += self.assign(t)
            for v in sorted(set(wants)):
                self.drive(v, t)
            if t >= next_scene - EPS:
                self.on_scene(self.snapshot(t))
                next_scene += scene_every
        if self.on_scene is not None and math.isfinite(scene_every):
            self.on_scene(self.snapshot(end))
        tr.end_phase = list(self.phase)
        tr.battery_end = list(self.energy.level) if self.energy is not None else []
        if self.exclusive is not None:
            tr.mouth_waits, tr.aisle_entries = self.exclusive.waits_at(end), self.exclusive.entries
        return tr

    def advance(self, dt: float, sp: list[float]) -> None:
        """Move every vehicle on by dt seconds at constant speeds, and book the time."""
        if dt <= 0:
            return
        tr = self.trace
        for v in range(len(self.cell)):
            if self.phase[v] not in (IDLE, STRANDED):
                tr.busy_s += dt
            if sp[v] > 0:
                d = min(self.left[v], sp[v] * dt)
                if self.left[v] - d <= EPS * max(1.0, sp[v]):         # this move ends at the event (float noise)
                    d = self.left[v]
                self.left[v] -= d
                tr.distance_m += d
                if self.energy is not None:
                    self.energy.drive(v, d, self.phase[v] == TO_DOCK)
                free = self.cfg.speed_loaded if self.phase[v] == TO_DOCK else self.cfg.speed_empty
                tr.traffic_lost_s += dt * (1 - sp[v] / free)
            elif self.blocked[v] == self.blocked[v]:
                tr.traffic_lost_s += dt
                tr.blocked_s += dt
        held = [c for v in range(len(self.cell)) for c in (self.cell[v], self.nxt[v])
                if c >= 0 and self.plan.aisle[c] >= 0]
        if len(held) != len(set(held)):
            tr.sharing_s += dt

    def arrive(self, t: float) -> None:
        priority, due, dock = self.orders.draw(t)                    # every arrival draws: the same n-th orders
        free = np.flatnonzero(~self.slot_busy)
        if not len(free):
            self.trace.lost_arrivals += 1
            return
        slot = int(free[self.rng_slot.integers(len(free))])
        tr = self.trace
        self.slot_busy[slot] = True
        self.pending.append(len(tr.task_slot))
        for key, value in (("task_slot", slot), ("arrived", t), ("assigned", math.nan), ("reached", math.nan),
                           ("picked", math.nan), ("dropped", math.nan), ("vehicle", -1), ("priority", priority),
                           ("due", due), ("dock", dock)):
            getattr(tr, key).append(value)
        if self.energy is not None:
            self.energy.resting.clear()                              # a new task: ask again

    def assign(self, t: float) -> list[int]:
        """The vehicles given a target now: free ones ask the policy in vehicle order, or the planner decides."""
        if self.planner is not None:
            return self.planner.decide(t)
        resumable = self.energy.resumable if self.energy is not None else (lambda v, t: False)
        asked = [v for v in range(len(self.cell))
                 if self.phase[v] == IDLE or (self.phase[v] == CHARGING and resumable(v, t))]
        return [v for v in asked if self.pending and self.dispatch(v, t)]

    def dispatch(self, v: int, t: float) -> bool:
        """Vehicle v asks the policy; False when it stays idle (sent to charge when full: orders.py)."""
        if self.energy is not None and v in self.energy.resting:
            return False
        tr, slot_of = self.trace, self.trace.task_slot
        pending = np.array([slot_of[k] for k in self.pending], np.int64)
        dest = np.array([self.target[u] for u in range(len(self.cell))
                         if u != v and self.phase[u] in (TO_PICK, PICKING)], np.int64)
        if not self.with_attrs:
            slot = self.policy(self.cell[v], pending, dest, self.rng_policy)
        else:
            battery = self.energy.now(v, t) if self.energy is not None else math.nan
            attrs = state_attributes(tr, self.pending, t, battery)
            slot = self.policy(self.cell[v], pending, dest, self.rng_policy, attrs)
            if slot < 0 and self.phase[v] == CHARGING:               # charging already: it stays
                return False
            if slot < 0:                                             # a charge answer
                target = self.energy.send(v, -1 - slot, t)
                if target >= 0:
                    self.phase[v], self.target[v] = TO_CHARGER, target
                return target >= 0
        if self.phase[v] == CHARGING:                                # simulate.charge_resume: it leaves its charger
            u, until = self.energy.done(v, t, early=True)
            self.until[v] = math.inf
            if u >= 0:
                self.until[u] = until
        k = self.pending.pop(int(np.flatnonzero(pending == slot)[0]))
        chosen = self.plan.grid.task_aisle[slot]
        tr.tisa.append(1 + int((self.plan.grid.task_aisle[dest] == chosen).sum()))
        tr.aisle_vehicles.append(self.in_aisle(chosen, v))
        tr.choices.append(len(pending))
        tr.assigned[k], tr.vehicle[k] = t, v
        self.phase[v], self.task[v], self.target[v] = TO_PICK, k, slot
        return True

    def service_done(self, v: int, t: float) -> None:
        k, tr = self.task[v], self.trace
        self.until[v] = math.inf
        if self.phase[v] == PICKING:
            tr.picked[k] = t
            self.slot_busy[tr.task_slot[k]] = False                  # the slot may get a new task now
            dock = tr.dock[k]                                        # the task's dock, or (-1) the nearest
            self.phase[v] = TO_DOCK
            self.target[v] = self.plan.n_slots if dock < 0 else self.plan.site_target(self.rule.dock_cells[dock])
        elif self.phase[v] == CHARGING:
            self.phase[v], self.target[v] = IDLE, -1
            u, until = self.energy.done(v, t)
            if u >= 0:
                self.until[u] = until
        else:
            tr.dropped[k] = t
            self.phase[v], self.task[v], self.target[v] = IDLE, -1, -1

    def drive(self, v: int, t: float) -> None:
        """Start the next move towards the target, or the service when there; under no_passing or
        aisle_exclusive maybe wait."""
        here, plan = self.cell[v], self.plan
        if self.phase[v] == STRANDED or self.target[v] < 0:         # < 0: a free vehicle the planner left
            return
        nxt = int(plan.hops(self.target[v])[here])
        if nxt < 0:                                                  # at the target
            self.blocked[v] = math.nan
            if self.phase[v] == IDLE:                                # parked (planner.py)
                self.target[v] = -1
            elif self.phase[v] == TO_CHARGER:
                self.phase[v], self.until[v] = CHARGING, self.energy.arrive(v, t)
            elif self.energy is not None and not self.energy.lift(v):
                self.strand(v, t)                                    # no energy left for the pick or drop
            elif self.phase[v] == TO_PICK:
                if self.trace.arrived[self.task[v]] > t:             # the bound's task, not there yet: wait
                    return
                self.trace.reached[self.task[v]] = t
                self.phase[v], self.until[v] = PICKING, t + self.cfg.pick_seconds
            else:
                self.phase[v], self.until[v] = DROPPING, t + self.cfg.drop_seconds
            return
        wait = False
        if self.no_passing and plan.aisle[nxt] >= 0 and self.held(nxt, v):
            nxt = self.detour(v, t)
            wait = nxt < 0
        elif self.exclusive is not None:
            wait = not self.exclusive.may_enter(v, here, nxt, t)     # at the mouth of an aisle another holds
        if wait:
            if self.blocked[v] != self.blocked[v]:
                self.blocked[v] = t
            return
        self.blocked[v] = math.nan
        k = int(np.flatnonzero(plan.nbr[here] == nxt)[0])
        self.nxt[v] = nxt
        self.left[v] = self.length[v] = float(plan.step[here, k])

    def strand(self, v: int, t: float) -> None:
        """Vehicle v's battery ran out: it stops for the rest of the shift, its task (if any) unserved."""
        self.energy.strand(v, t)
        self.phase[v], self.until[v], self.blocked[v] = STRANDED, math.inf, math.nan

    def detour(self, v: int, t: float) -> int:
        """no_passing: a free neighbour still on a descending path (nearest to the target first); after the
        patience any free neighbour (a sidestep out of a head-on block); -1: wait."""
        here, plan = self.cell[v], self.plan
        f = plan.path_field(self.target[v])
        ok = [(float(plan.step[here, k] + f[c]), int(c)) for k, c in enumerate(plan.nbr[here])
              if c >= 0 and not (plan.aisle[c] >= 0 and self.held(int(c), v))]
        down = [o for o in ok if f[o[1]] < f[here]]
        if down:
            return min(down)[1]
        waited = t - self.blocked[v] if self.blocked[v] == self.blocked[v] else 0.0
        if ok and waited >= self.cfg.no_passing_patience - EPS:
            self.trace.sidesteps += 1
            return min(ok)[1]
        return -1

    # -- what a scene shows

    def snapshot(self, t: float) -> dict:
        grid = self.plan.grid
        xy = grid.cell_centres(np.array(self.cell))
        for v in range(len(self.cell)):                              # part-way along a move
            if self.nxt[v] >= 0 and self.length[v] > 0:
                frac = 1 - self.left[v] / self.length[v]
                xy[v] += frac * (grid.cell_centres(np.array([self.nxt[v]]))[0] - xy[v])
        tr = self.trace
        return {"t": t, "xy": xy, "phase": list(self.phase), "cell": list(self.cell), "nxt": list(self.nxt),
                "task": [tr.task_slot[k] if k >= 0 else -1 for k in self.task],
                "pending": [tr.task_slot[k] for k in self.pending],
                "aisle_vehicles": self.aisle_counts()}

    def aisle_counts(self) -> np.ndarray:
        """(A,) vehicles in each aisle region now."""
        where = [self.plan.aisle[self.where(v)] for v in range(len(self.cell))]
        return np.bincount([a for a in where if a >= 0], minlength=len(self.plan.grid.aisle_names))


# ---------------------------------------------------------------- one shift

def hierarchy(plan: Plan, cfg: Simulate, settings: Settings | None = None) -> Hierarchy:
    """The rule's hierarchy over a shift's states: `settings`' rule, battery and reach (default the defaults'),
    the shift's simulate section `cfg`."""
    return Hierarchy(plan.grid, replace(settings or Settings(), simulate=cfg))


def shift(plan: Plan, cfg: Simulate, policy_name: str, seed: int, model=None, on_scene=None,
          on_decision=None, settings: Settings | None = None) -> dict:
    """The simulator's one entry: a shift of `cfg.hours` with `cfg.vehicles` vehicles under the policy named
    (Fleet.run), summarised; `wall_s` is the only field that is not deterministic. on_scene(snapshot): every
    cfg.scene_seconds; on_decision(message): every model decision (make_policy); `settings`: the layout's, for
    their rule, battery and reach (default the defaults'; their simulate section is `cfg`)."""
    rule = hierarchy(plan, cfg, settings)
    policy = make_policy(plan.grid, policy_name, model, on_decision, rule)
    threads = None
    if model is not None and policy_name == "model":
        import torch
        # One state per forward pass: one thread. Several threads for one small state contend with each
        # other on a busy machine (docs/experiments.md has the measurement), and the goal is per core anyway.
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
    net_costs = None
    if model is not None and policy_name == "model" and matching_on(cfg):
        from ..core.netcosts import NetCosts
        net_costs = NetCosts(model, plan.grid, cfg.speed_empty, on_decision)   # the matching reads the network
    t0 = time.perf_counter()
    try:
        tr = Fleet(plan, cfg, policy, seed, on_scene, rule, net_costs).run()
    finally:
        if threads is not None:
            torch.set_num_threads(threads)
    wall = time.perf_counter() - t0
    head = {"layout": plan.grid.name, "policy": policy_name, "seed": seed, "vehicles": cfg.vehicles, "hours": cfg.hours,
            "task_rate_per_hour": cfg.task_rate_per_hour, "traffic_rule": cfg.traffic_rule}
    return {**head, **summarise(tr, cfg), **order_figures(tr, cfg), **battery_figures(tr, cfg),
            **planner_figures(tr, cfg), "wall_s": round(wall, 3)}

