"""The fleet: one closed-loop shift, event by event, and the summary of what happened.

The model. Vehicles drive the plan's shortest paths (plan.py). Pickup tasks appear as a Poisson process
(`task_rate_per_hour`) at slots drawn uniformly among the free ones (not pending, not assigned, not being
picked); an arrival that finds no free slot is counted and dropped. A free vehicle with pending tasks asks the
policy for one, given exactly what `dispatch` gets: its cell, the pending tasks, the other vehicles'
destinations (their assigned pickups not yet picked). It drives there (speed_empty), picks (pick_seconds),
carries the pallet to the nearest dock (speed_loaded), drops (drop_seconds) and is free again. Vehicles start on
distinct random operating-area cells outside the aisles.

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
arrives, a scene is due) every speed is constant. It is deterministic for a seed: arrivals, slot draws,
start cells and the random policy draw from four generators spawned from numpy's SeedSequence(seed), so
two policies with one seed see the same arrival times (common random numbers: differences are paired).

Figures: pallets per hour (dropped at a dock); wait from a task's arrival to a vehicle reaching its slot
(the start of the pick; `wait_mean_all_s` also counts tasks never reached, until the end of the shift);
TISA in the loop: at each dispatch, 1 + the other vehicles' destinations in the chosen task's aisle (the
paper's definition, what the policy sees; `aisle_vehicles_at_dispatch` counts the other vehicles physically
in that aisle instead); pending tasks at each dispatch (1.0: no choice was ever made, and every policy is
the same). Free vehicles ask the policy in vehicle order.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..config import LayoutError, Simulate
from ..core.grid import Layout
from .plan import Plan
from .traffic import AisleExclusive

POLICIES = ("std", "oracle", "model", "random")
IDLE, TO_PICK, PICKING, TO_DOCK, DROPPING = range(5)
PHASES = ("idle", "to_pick", "picking", "to_dock", "dropping")
EPS = 1e-9   # seconds / metres: what counts as "now" when events coincide


# ---------------------------------------------------------------- policies: one direct array call per dispatch

Policy = Callable[[int, np.ndarray, np.ndarray, np.random.Generator], int]


def make_policy(grid: Layout, name: str, model=None, on_decision: Callable[[dict], None] | None = None) -> Policy:
    """policy(vehicle_cell, pending slots (P,), other vehicles' destination slots (K,), rng) -> chosen slot.
    oracle / std / model go through dispatch.choose on a one-state Requests, exactly as `dispatch` decides.
    With `on_decision`, the model decides through ModelPolicy.decide (the same argmax) and each decision
    goes to on_decision(message) as a pipeline.Decision message; the sink never changes a choice."""
    from ..core.policy import Requests, choose, decision_messages
    if name == "random":
        return lambda cell, pending, dest, rng: int(pending[rng.integers(len(pending))])
    if name not in POLICIES:
        raise LayoutError(f"--policy is {name!r}; expected one of {', '.join(POLICIES)}")
    n_aisles = len(grid.aisle_names)

    def decide(cell, pending, dest, rng):
        counts = np.bincount(grid.task_aisle[dest], minlength=n_aisles)[None, :]       # (1, A)
        req = Requests(np.array([cell]), pending[None, :], np.array([len(pending)]), counts, [dest.tolist()])
        if name != "model" or on_decision is None:
            return int(choose(grid, req, name, model)[0])
        t0 = time.perf_counter()
        chosen, confidence = model.decide(grid, req)
        ms = 1000 * (time.perf_counter() - t0)
        sha = model.weights_sha256.get(int(model.scenario_of(req.n_pending)[0]), "")
        on_decision(decision_messages(grid, req, chosen, confidence, [sha], ms, source="simulate")[0])
        return int(chosen[0])
    return decide


# ---------------------------------------------------------------- the simulation

@dataclass
class Trace:
    """What happened, for the summary and the tests. Task arrays are by task in order of appearance."""
    task_slot: list = field(default_factory=list)       # slot index
    arrived: list = field(default_factory=list)         # s
    assigned: list = field(default_factory=list)        # s (nan: never)
    reached: list = field(default_factory=list)         # s, vehicle at the slot, pick starts (nan: never)
    picked: list = field(default_factory=list)          # s, pallet on the forks (nan: never)
    dropped: list = field(default_factory=list)         # s, pallet at a dock (nan: never)
    vehicle: list = field(default_factory=list)         # vehicle index (-1: none)
    tisa: list = field(default_factory=list)            # per dispatch
    aisle_vehicles: list = field(default_factory=list)  # per dispatch: others physically in the chosen aisle
    choices: list = field(default_factory=list)         # per dispatch: pending tasks the vehicle chose among
    lost_arrivals: int = 0                              # arrivals that found no free slot
    distance_m: float = 0.0
    traffic_lost_s: float = 0.0                         # vehicle-seconds beyond free flow
    blocked_s: float = 0.0                              # vehicle-seconds waiting to enter a held aisle cell
    busy_s: float = 0.0                                 # vehicle-seconds not idle
    sharing_s: float = 0.0                              # seconds during which two vehicles held one aisle cell
    sidesteps: int = 0
    mouth_waits: list = field(default_factory=list)     # aisle_exclusive: s waited at the mouth, per entry
    aisle_entries: list = field(default_factory=list)   # aisle_exclusive: (s, zone, vehicle) per entry, in order
    end_phase: list = field(default_factory=list)       # phase of each vehicle at the end


class Fleet:
    """One shift. Vehicle state is kept in Python lists: a fleet is a handful of vehicles, and scalar work on
    lists is faster than on tiny arrays; the per-cell work (paths, next hops) is precomputed in Plan."""

    def __init__(self, plan: Plan, cfg: Simulate, policy: Policy, seed: int,
                 on_scene: Callable[[dict], None] | None = None):
        self.plan, self.cfg, self.policy, self.on_scene = plan, cfg, policy, on_scene
        self.rng_arrival, self.rng_slot, self.rng_start, self.rng_policy = (
            np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4))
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
            if self.nxt[v] < 0:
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
        t, n = 0.0, len(self.cell)
        while True:
            sp = self.speeds()
            t_next = min(end, next_arrival, next_scene)
            for v in range(n):
                if sp[v] > 0:
                    t_next = min(t_next, t + self.left[v] / sp[v])
                elif self.phase[v] in (PICKING, DROPPING):
                    t_next = min(t_next, self.until[v])
                elif (self.no_passing and self.blocked[v] == self.blocked[v]
                      and self.blocked[v] + cfg.no_passing_patience > t):
                    t_next = min(t_next, self.blocked[v] + cfg.no_passing_patience)   # may sidestep then
            self.advance(t_next - t, sp)
            t = t_next
            if t >= end - EPS:
                break
            wants = []                                               # vehicles that need a next move
            for v in range(n):
                if self.nxt[v] >= 0 and self.left[v] <= EPS:         # a move ends: the vehicle is on its new cell
                    if self.exclusive is not None:
                        self.exclusive.moved(v, self.cell[v], self.nxt[v])
                    self.cell[v], self.nxt[v] = self.nxt[v], -1
                    wants.append(v)
                elif self.phase[v] in (PICKING, DROPPING) and self.until[v] <= t + EPS:
                    self.service_done(v, t)
                    if self.phase[v] == TO_DOCK:
                        wants.append(v)
                elif self.phase[v] in (TO_PICK, TO_DOCK) and self.nxt[v] < 0:
                    wants.append(v)                                  # waiting at a held cell: try again
            while next_arrival <= t + EPS:
                self.arrive(next_arrival)
                next_arrival += self.rng_arrival.exponential(gap)
            for v in range(n):                                       # free vehicles ask the policy
                if self.phase[v] == IDLE and self.pending:
                    self.dispatch(v, t)
                    wants.append(v)
            for v in sorted(set(wants)):
                self.drive(v, t)
            if t >= next_scene - EPS:
                self.on_scene(self.snapshot(t))
                next_scene += scene_every
        if self.on_scene is not None and math.isfinite(scene_every):
            self.on_scene(self.snapshot(end))
        tr.end_phase = list(self.phase)
        if self.exclusive is not None:
            tr.mouth_waits, tr.aisle_entries = self.exclusive.waits_at(end), self.exclusive.entries
        return tr

    def advance(self, dt: float, sp: list[float]) -> None:
        """Move every vehicle on by dt seconds at constant speeds, and book the time."""
        if dt <= 0:
            return
        tr = self.trace
        for v in range(len(self.cell)):
            if self.phase[v] != IDLE:
                tr.busy_s += dt
            if sp[v] > 0:
                d = min(self.left[v], sp[v] * dt)
                if self.left[v] - d <= EPS * max(1.0, sp[v]):         # this move ends at the event (float noise)
                    d = self.left[v]
                self.left[v] -= d
                tr.distance_m += d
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
        free = np.flatnonzero(~self.slot_busy)
        if not len(free):
            self.trace.lost_arrivals += 1
            return
        slot = int(free[self.rng_slot.integers(len(free))])
        tr = self.trace
        self.slot_busy[slot] = True
        self.pending.append(len(tr.task_slot))
        for key, value in (("task_slot", slot), ("arrived", t), ("assigned", math.nan), ("reached", math.nan),
                           ("picked", math.nan), ("dropped", math.nan), ("vehicle", -1)):
            getattr(tr, key).append(value)

    def dispatch(self, v: int, t: float) -> None:
        tr, slot_of = self.trace, self.trace.task_slot
        pending = np.array([slot_of[k] for k in self.pending], np.int64)
        dest = np.array([self.target[u] for u in range(len(self.cell))
                         if u != v and self.phase[u] in (TO_PICK, PICKING)], np.int64)
        slot = self.policy(self.cell[v], pending, dest, self.rng_policy)
        k = self.pending.pop(int(np.flatnonzero(pending == slot)[0]))
        chosen = self.plan.grid.task_aisle[slot]
        tr.tisa.append(1 + int((self.plan.grid.task_aisle[dest] == chosen).sum()))
        tr.aisle_vehicles.append(self.in_aisle(chosen, v))
        tr.choices.append(len(pending))
        tr.assigned[k], tr.vehicle[k] = t, v
        self.phase[v], self.task[v], self.target[v] = TO_PICK, k, slot

    def service_done(self, v: int, t: float) -> None:
        k, tr = self.task[v], self.trace
        self.until[v] = math.inf
        if self.phase[v] == PICKING:
            tr.picked[k] = t
            self.slot_busy[tr.task_slot[k]] = False                  # the slot may get a new task now
            self.phase[v], self.target[v] = TO_DOCK, self.plan.n_slots
        else:
            tr.dropped[k] = t
            self.phase[v], self.task[v], self.target[v] = IDLE, -1, -1

    def drive(self, v: int, t: float) -> None:
        """Start the next move towards the target, or the service when there; under no_passing or
        aisle_exclusive maybe wait."""
        here, plan = self.cell[v], self.plan
        nxt = int(plan.hops(self.target[v])[here])
        if nxt < 0:                                                  # at the target
            self.blocked[v] = math.nan
            if self.phase[v] == TO_PICK:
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


# ---------------------------------------------------------------- summary

def summarise(tr: Trace, cfg: Simulate) -> dict:
    """The figures of one shift (plain Python numbers; the same trace gives the same dict)."""
    picked, dropped = np.isfinite(tr.picked), np.isfinite(tr.dropped)
    assigned, reached = np.isfinite(tr.assigned), np.isfinite(tr.reached)
    wait = np.array(tr.reached)[reached] - np.array(tr.arrived)[reached]       # s, arrival -> vehicle at the slot
    end = cfg.hours * 3600.0
    pending_age = end - np.array(tr.arrived)[~assigned] if (~assigned).any() else np.zeros(0)
    # The same, with tasks no vehicle reached counted until the end of the shift (a lower bound on their wait):
    # without them a rule that leaves far tasks waiting looks better than it is.
    wait_all = np.where(reached, np.array(tr.reached), end) - np.array(tr.arrived) if tr.arrived else np.zeros(0)

    def r(x, nd=4):
        return None if x is None or not math.isfinite(x) else round(float(x), nd)
    return {
        "pallets_per_hour": r(dropped.sum() / cfg.hours),
        "wait_mean_s": r(wait.mean()) if len(wait) else None,
        "wait_p95_s": r(np.percentile(wait, 95)) if len(wait) else None,
        "wait_mean_all_s": r(wait_all.mean()) if len(wait_all) else None,
        "tisa_mean": r(np.mean(tr.tisa)) if tr.tisa else None,
        "aisle_vehicles_at_dispatch": r(np.mean(tr.aisle_vehicles)) if tr.aisle_vehicles else None,
        "traffic_lost_s": r(tr.traffic_lost_s, 2),
        "blocked_s": r(tr.blocked_s, 2),
        "distance_m": r(tr.distance_m, 2),
        "dispatches": len(tr.tisa),
        "pending_at_dispatch": r(np.mean(tr.choices)) if tr.choices else None,   # 1.0: nothing to choose
        "dispatches_with_a_choice": int((np.array(tr.choices) > 1).sum()),
        "utilisation": r(tr.busy_s / (end * cfg.vehicles)),
        "tasks": {"appeared": len(tr.task_slot), "picked": int(picked.sum()), "dropped": int(dropped.sum()),
                  "pending_at_end": int((~assigned).sum()), "assigned_not_picked": int((assigned & ~picked).sum()),
                  "carried_at_end": int((picked & ~dropped).sum()), "lost_no_free_slot": tr.lost_arrivals},
        "oldest_pending_s": r(pending_age.max(), 2) if len(pending_age) else 0.0,
        "aisle_cell_sharing_s": r(tr.sharing_s, 2),
        "sidesteps": tr.sidesteps,
        "traffic_share": r(tr.traffic_lost_s / (end * cfg.vehicles), 6),     # of the fleet's vehicle-seconds
        "mouth_wait_mean_s": r(np.mean(tr.mouth_waits), 2) if tr.mouth_waits else None,
        "mouth_wait_p95_s": r(np.percentile(tr.mouth_waits, 95), 2) if tr.mouth_waits else None,
        "pallets_by_hour": np.bincount((np.array(tr.dropped)[dropped] // 3600).astype(int),
                                       minlength=math.ceil(cfg.hours)).tolist(),
    }


def shift(plan: Plan, cfg: Simulate, policy_name: str, seed: int, model=None, on_scene=None,
            on_decision=None) -> dict:
    """The simulator's one entry: a shift of `cfg.hours` with `cfg.vehicles` vehicles under the policy named
    (Fleet.run), summarised; `wall_s` is the only field that is not deterministic. on_scene(snapshot): every
    cfg.scene_seconds; on_decision(message): every model decision (make_policy)."""
    policy = make_policy(plan.grid, policy_name, model, on_decision)
    threads = None
    if model is not None and policy_name == "model":
        import torch
        # One state per forward pass: one thread. Several threads for one small state contend with each
        # other on a busy machine (docs/experiments.md has the measurement), and the goal is per core anyway.
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
    t0 = time.perf_counter()
    try:
        tr = Fleet(plan, cfg, policy, seed, on_scene).run()
    finally:
        if threads is not None:
            torch.set_num_threads(threads)
    wall = time.perf_counter() - t0
    head = {"layout": plan.grid.name, "policy": policy_name, "seed": seed, "vehicles": cfg.vehicles, "hours": cfg.hours,
            "task_rate_per_hour": cfg.task_rate_per_hour, "traffic_rule": cfg.traffic_rule}
    return {**head, **summarise(tr, cfg), "wall_s": round(wall, 3)}

