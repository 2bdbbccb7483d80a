"""Simulate: a closed-loop fleet simulation of one shift, to see whether traffic-aware dispatch moves more pallets.

Reads:  artifacts/<layout>/layout.npz (grid, pick cells, path fields, docks), artifacts/<layout>/segment.npz
        (aisle regions), artifacts/<layout>/promoted/ (only for --policy model), layouts/<name>/layout.yaml
Writes: artifacts/<layout>/sim/<policy>-seed<S>.json (summary; also printed), logs/simulate-*.mcap
        (foxglove.SceneUpdate on /scene every `scene_seconds` of simulated time, the grid on /grid, pallets per
        hour on /progress, the summary on /metrics); with --compare sim/compare.{md,png}, with --sweep sim/sweep.md

The model. Vehicles drive on the planning grid, one cell move at a time (cell_size or cell_size * sqrt 2
metres), each move to the neighbour that lies on a shortest path to the target: the descent of the target's
path field (ingest's `dist` row for a pick cell; for the docks one multi-source Dijkstra field, so a loaded
vehicle heads for the nearest dock). Pickup tasks appear as a Poisson process (`task_rate_per_hour`) at
slots drawn uniformly among the free ones (not pending, not assigned, not being picked); an arrival that
finds no free slot is counted and dropped. A free vehicle with pending tasks asks the policy for one, given
exactly what `dispatch` gets: its cell, the pending tasks, the other vehicles' destinations (their
assigned pickups not yet picked). It drives there (speed_empty), picks (pick_seconds), carries the pallet
to the nearest dock (speed_loaded), drops (drop_seconds) and is free again. Docks are tasks.yaml's
`docks:`; without them, the operating-area cell nearest the map corner `default_dock` (lower-left unless
configured). Vehicles start on distinct random operating-area cells outside the aisles.

Where a vehicle is: the cell it is moving into while it moves, else its cell. Traffic rules (settings
`simulate.traffic_rule`, CLI --traffic-rule):
  slowdown (default)  a move into an aisle cell runs at speed / (1 + slowdown_per_vehicle * n), n the other
                      vehicles in that aisle region (any phase: driving, picking, waiting);
  no_passing          a vehicle does not enter an aisle cell that another vehicle is on or moving into; it
                      takes another shortest-path-descending neighbour if one is free, waits otherwise, and
                      after `no_passing_patience` seconds may sidestep to any free neighbour (head-on
                      deadlocks); no slowdown;
  none                free flow (the reference the traffic loss is measured against).
Time lost to traffic: the time every vehicle spent beyond free flow (slowed moves, waits), in seconds.

The simulation is event driven and exact (no time step): between two events (a move or a service ends, a task
arrives, a scene is due) every speed is constant. It is deterministic for a seed: arrivals, slot draws,
start cells and the random policy draw from four generators spawned from numpy's SeedSequence(seed), so
two policies with one seed see the same arrival times (common random numbers: differences are paired).

Figures: pallets per hour (dropped at a dock); wait from a task's arrival to a vehicle reaching its slot
(the start of the pick; `wait_mean_all_s` also counts tasks never reached, until the end of the shift);
TISA in the loop: at each dispatch, 1 + the other vehicles' destinations in the chosen task's aisle (the
paper's definition, what the policy sees; `aisle_vehicles_at_dispatch` counts the other vehicles physically
in that aisle instead); pending tasks at each dispatch (1.0: no choice was ever made, and every policy is
the same). Free vehicles ask the policy in vehicle order. Scene messages carry simulated time in their
timestamps; their MCAP log time is the wall clock of the run (AuditLog's), a few seconds for a whole shift.

Commands (layout.yaml `simulate: {traffic_rule: no_passing, ...}` sets any field of config.Simulate):
  python -m pipeline simulate --layout DIR [--policy std|oracle|model|random] [--vehicles 4] [--hours 8]
                              [--rate 60] [--seed 0] [--traffic-rule slowdown|no_passing|none] [--scene-seconds 10]
  python -m pipeline simulate --layout DIR --compare [--seeds 10]   std, oracle, model (if promoted), random
  python -m pipeline simulate --layout DIR --sweep [--seeds 10]     std vs oracle, sweep_rates x sweep_fleets
"""
from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, get_args

import numpy as np
from scipy.sparse.csgraph import dijkstra

from ..config import Corner, LayoutError, Settings, Simulate
from ..core.grid import AREA, Layout, move_graph

POLICIES = ("std", "oracle", "model", "random")
CORNERS = get_args(Corner)
IDLE, TO_PICK, PICKING, TO_DOCK, DROPPING = range(5)
PHASES = ("idle", "to_pick", "picking", "to_dock", "dropping")
# Grid moves (row, col): the four straight ones first, so an exact tie on a path prefers a straight move.
OFFSETS = ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1))
EPS = 1e-9   # seconds / metres: what counts as "now" when events coincide


# ---------------------------------------------------------------- the plan: static arrays of a layout

def neighbours(area: np.ndarray, cell_size: float) -> tuple[np.ndarray, np.ndarray]:
    """(N, 8) neighbour flat index (-1: no move) and (N, 8) move length in metres (inf: no move), N = H*W.
    The same moves as ingest.move_graph: 4-moves, and diagonals only when both side cells are drivable."""
    h, w = area.shape
    pad = np.pad(area, 1)                                    # False outside the grid
    r, c = np.divmod(np.arange(h * w), w)
    nbr = np.full((h * w, 8), -1, np.int64)
    step = np.full((h * w, 8), np.inf)
    for k, (dr, dc) in enumerate(OFFSETS):
        ok = area & pad[1 + dr:h + 1 + dr, 1 + dc:w + 1 + dc]
        if dr and dc:                                        # no corner cutting
            ok &= pad[1 + dr:h + 1 + dr, 1:w + 1] & pad[1:h + 1, 1 + dc:w + 1 + dc]
        ok = ok.ravel()
        nbr[ok, k] = (r[ok] + dr) * w + c[ok] + dc
        step[ok, k] = cell_size * (math.sqrt(2) if dr and dc else 1.0)
    return nbr, step


def next_hops(field_: np.ndarray, nbr: np.ndarray, step: np.ndarray) -> np.ndarray:
    """(N,) int64 next cell on a shortest path towards the field's zero (-1 at the target or off the area):
    the neighbour minimising move length + remaining path, for every cell at once."""
    f = np.asarray(field_, np.float64)
    cand = step + np.where(nbr >= 0, f[np.maximum(nbr, 0)], np.inf)        # (N, 8) metres via each move
    best = np.argmin(cand, axis=1)
    hop = nbr[np.arange(len(f)), best]
    return np.where(np.isfinite(f) & (f > 0) & np.isfinite(cand.min(axis=1)), hop, -1)


def corner_cell(grid: Layout, corner: str) -> int:
    """The operating-area cell nearest a corner of the map (ties: the smallest flat index)."""
    h, w = grid.shape
    x = grid.origin[0] + (w * grid.cell_size if corner.endswith("right") else 0.0)
    y = grid.origin[1] + (h * grid.cell_size if corner.startswith("upper") else 0.0)
    area = grid.area_cells
    gap = np.hypot(*(grid.cell_centres(area) - (x, y)).T)
    return int(area[np.argmin(gap)])


@dataclass
class Plan:
    """What the simulator needs of a layout, as arrays, built once per layout (see plan_of)."""
    grid: Layout
    nbr: np.ndarray                  # (N, 8) neighbour flat index, -1: no move
    step: np.ndarray                 # (N, 8) metres, inf: no move
    aisle: np.ndarray                # (N,) aisle index of each cell, -1 outside aisles
    dock_cells: np.ndarray           # (D,) flat cells
    dock_field: np.ndarray           # (N,) float64 path metres to the nearest dock
    start_cells: np.ndarray          # (M,) cells vehicles may start on: operating area, outside aisles
    dock_names: list[str]
    aisle_boxes: np.ndarray          # (A, 4) x0, y0, x1, y1 metres: bounding box of each aisle region (scenes)
    _hops: dict = field(default_factory=dict)

    @property
    def n_slots(self) -> int:
        return len(self.grid.task_ids)

    def hops(self, target: int) -> np.ndarray:
        """Next-hop row towards task slot `target`, or towards the nearest dock for target == n_slots; cached."""
        row = self._hops.get(target)
        if row is None:
            f = self.dock_field if target == self.n_slots else self.grid.dist[target]
            row = self._hops[target] = next_hops(f, self.nbr, self.step)
        return row

    def path_field(self, target: int) -> np.ndarray:
        """(N,) path metres to task slot `target`, or to the nearest dock for target == n_slots."""
        return self.dock_field if target == self.n_slots else self.grid.dist[target]


def plan_of(grid: Layout, regions: np.ndarray, reach: float, default_dock: str = "lower-left",
            where: str = "tasks.yaml") -> Plan:
    """Neighbours, aisle of each cell, dock cells and their path field. `where` names the tasks file in errors."""
    area = grid.cells == AREA
    if regions.shape != area.shape:
        raise LayoutError(f"segment.npz: regions are {regions.shape}, the grid {area.shape}; expected the same "
                          f"(run `python -m pipeline segment LAYOUT_DIR` again after ingest)")
    nbr, step = neighbours(area, grid.cell_size)
    aisle = np.where(area.ravel() & (regions.ravel() >= 0), regions.ravel(), -1).astype(np.int64)
    if len(grid.dock_ids):
        cells, _ = grid.snap(grid.dock_xy, reach)
        if (cells < 0).any():
            i = int(np.flatnonzero(cells < 0)[0])
            x, y = grid.dock_xy[i]
            raise LayoutError(f"{where}: dock {grid.dock_ids[i]} at ({x:.2f}, {y:.2f}) has no operating-area cell "
                              f"within reach {reach} m; expected a dock on the drivable floor")
        dock_cells, names = np.unique(cells), list(grid.dock_ids)
    else:
        if default_dock not in CORNERS:
            raise LayoutError(f"layout.yaml: 'simulate.default_dock' is {default_dock!r}; expected one of "
                              f"{', '.join(CORNERS)}")
        dock_cells, names = np.array([corner_cell(grid, default_dock)]), [f"default ({default_dock})"]
    dock_field = dijkstra(move_graph(area, grid.cell_size), directed=False, indices=dock_cells, min_only=True)
    start = np.flatnonzero(area.ravel() & (aisle < 0))
    boxes = np.zeros((len(grid.aisle_names), 4))
    for a in range(len(grid.aisle_names)):
        xy = grid.cell_centres(np.flatnonzero(aisle == a))
        if len(xy):
            half = grid.cell_size / 2
            boxes[a] = (*(xy.min(0) - half), *(xy.max(0) + half))
    return Plan(grid, nbr, step, aisle, dock_cells, dock_field, start if len(start) else grid.area_cells, names, boxes)


# ---------------------------------------------------------------- policies: one direct array call per dispatch

Policy = Callable[[int, np.ndarray, np.ndarray, np.random.Generator], int]


def make_policy(grid: Layout, name: str, model=None) -> Policy:
    """policy(vehicle_cell, pending slots (P,), other vehicles' destination slots (K,), rng) -> chosen slot.
    oracle / std / model go through dispatch.choose on a one-state Requests, exactly as `dispatch` decides."""
    from ..core.policy import Requests, choose
    if name == "random":
        return lambda cell, pending, dest, rng: int(pending[rng.integers(len(pending))])
    if name not in POLICIES:
        raise LayoutError(f"--policy is {name!r}; expected one of {', '.join(POLICIES)}")
    n_aisles = len(grid.aisle_names)

    def decide(cell, pending, dest, rng):
        counts = np.bincount(grid.task_aisle[dest], minlength=n_aisles)[None, :]       # (1, A)
        req = Requests(np.array([cell]), pending[None, :], np.array([len(pending)]), counts, [dest.tolist()])
        return int(choose(grid, req, name, model)[0])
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
                elif self.blocked[v] == self.blocked[v] and self.blocked[v] + cfg.no_passing_patience > t:
                    t_next = min(t_next, self.blocked[v] + cfg.no_passing_patience)   # may sidestep then
            self.advance(t_next - t, sp)
            t = t_next
            if t >= end - EPS:
                break
            wants = []                                               # vehicles that need a next move
            for v in range(n):
                if self.nxt[v] >= 0 and self.left[v] <= EPS:         # a move ends: the vehicle is on its new cell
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
        """Start the next move towards the target, or the service when there; under no_passing maybe wait."""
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
        if self.no_passing and plan.aisle[nxt] >= 0 and self.held(nxt, v):
            nxt = self.detour(v, t)
            if nxt < 0:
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


def simulate(plan: Plan, cfg: Simulate, policy: Policy, seed: int, on_scene=None) -> Trace:
    """One shift of `cfg.hours` with `cfg.vehicles` vehicles; on_scene(snapshot) every cfg.scene_seconds."""
    return Fleet(plan, cfg, policy, seed, on_scene).run()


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
        "pallets_by_hour": np.bincount((np.array(tr.dropped)[dropped] // 3600).astype(int),
                                       minlength=math.ceil(cfg.hours)).tolist(),
    }


def run_one(plan: Plan, cfg: Simulate, policy_name: str, seed: int, model=None, on_scene=None) -> dict:
    """Simulate and summarise one (policy, seed); `wall_s` is the only field that is not deterministic."""
    policy = make_policy(plan.grid, policy_name, model)
    threads = None
    if model is not None and policy_name == "model":
        import torch
        # One state per forward pass: one thread. Several threads on a busy machine made each decision
        # ~70x slower (300 ms instead of 4 ms on 2 loaded cores), and the goal is per core anyway.
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
    t0 = time.perf_counter()
    try:
        tr = simulate(plan, cfg, policy, seed, on_scene)
    finally:
        if threads is not None:
            torch.set_num_threads(threads)
    wall = time.perf_counter() - t0
    head = {"layout": plan.grid.name, "policy": policy_name, "seed": seed, "vehicles": cfg.vehicles, "hours": cfg.hours,
            "task_rate_per_hour": cfg.task_rate_per_hour, "traffic_rule": cfg.traffic_rule}
    return {**head, **summarise(tr, cfg), "wall_s": round(wall, 3)}


# ---------------------------------------------------------------- statistics over seeds

METRICS = (   # (summary key, column title, format)
    ("pallets_per_hour", "pallets/h", "{:.2f}"),
    ("wait_mean_s", "mean wait s", "{:.1f}"),
    ("wait_p95_s", "p95 wait s", "{:.1f}"),
    ("tisa_mean", "TISA", "{:.3f}"),
    ("traffic_lost_s", "traffic lost s", "{:.0f}"),
    ("distance_m", "distance m", "{:.0f}"),
    ("pending_at_dispatch", "pending at dispatch", "{:.2f}"),   # 1.00: never a choice to make
)


def mean_ci(values) -> tuple[float, float]:
    """(mean, half-width of the 95% confidence interval, Student t with n-1 degrees of freedom); nan if n < 2."""
    from scipy.stats import t as student
    x = np.array([v for v in values if v is not None], float)
    if len(x) == 0:
        return math.nan, math.nan
    if len(x) < 2:
        return float(x.mean()), math.nan
    return float(x.mean()), float(student.ppf(0.975, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x)))


def cell(values, fmt: str, signed: bool = False) -> str:
    """"mean ± half-width" of the 95% CI; the mean with its sign for differences."""
    m, h = mean_ci(values)
    if not math.isfinite(m):
        return "n/a"
    shown = ("{:+" + fmt[2:]).format(m) if signed else fmt.format(m)
    return shown + ("" if not math.isfinite(h) else " ± " + fmt.format(h))


def compare_table(runs: dict[str, list[dict]]) -> str:
    """Markdown: one row per policy, mean ± 95% CI over seeds of each METRICS column."""
    lines = ["| policy | seeds | " + " | ".join(t for _, t, _ in METRICS) + " |",
             "|---|---:|" + "---:|" * len(METRICS)]
    for name, rows in runs.items():
        cells = [cell([r[k] for r in rows], f) for k, _, f in METRICS]
        lines.append(f"| {name} | {len(rows)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def paired_table(runs: dict[str, list[dict]], base: str = "std") -> str:
    """Markdown: each policy minus `base`, seed by seed (same arrivals), mean ± 95% CI of the difference."""
    if base not in runs:
        return ""
    by_seed = {r["seed"]: r for r in runs[base]}
    lines = [f"| policy − {base} | pairs | " + " | ".join(t for _, t, _ in METRICS) + " |",
             "|---|---:|" + "---:|" * len(METRICS)]
    for name, rows in runs.items():
        if name == base:
            continue
        pairs = [(r, by_seed[r["seed"]]) for r in rows if r["seed"] in by_seed]
        diffs = {k: [a[k] - b[k] for a, b in pairs if a[k] is not None and b[k] is not None] for k, _, _ in METRICS}
        lines.append(f"| {name} | {len(pairs)} | " + " | ".join(
            cell(diffs[k], f, signed=True) for k, _, f in METRICS) + " |")
    return "\n".join(lines)


def compare_png(runs: dict[str, list[dict]], path: Path, title: str) -> None:
    """Bar plot per metric, one bar per policy, error bars the 95% CI; written to a temp name, then renamed."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    cols = 4
    rows = math.ceil(len(METRICS) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.9 * rows + 0.4), dpi=110, squeeze=False)
    axes = axes.ravel()
    for ax in axes[len(METRICS):]:
        ax.axis("off")
    names = list(runs)
    colours = {"std": "#7f7f7f", "oracle": "#1f77b4", "model": "#2ca02c", "random": "#d62728"}
    for ax, (key, label, _) in zip(axes, METRICS):
        stats = [mean_ci([r[key] for r in runs[n]]) for n in names]
        means = [s[0] for s in stats]
        errs = [s[1] if math.isfinite(s[1]) else 0.0 for s in stats]
        ax.bar(names, means, yerr=errs, capsize=4, color=[colours.get(n, "#9467bd") for n in names])
        ax.set_title(label, fontsize=9)
        ax.tick_params(labelsize=8)
    fig.suptitle(title, fontsize=9)
    from ..figures import save_png
    save_png(fig, path)


SWEEP_DIFFS = (   # (summary key, column title, format) of the oracle − std columns in sweep.md
    ("pallets_per_hour", "pallets/h", "{:.2f}"),
    ("wait_mean_s", "mean wait s", "{:.1f}"),
    ("wait_mean_all_s", "mean wait incl. unreached s", "{:.1f}"),
    ("tisa_mean", "TISA", "{:.2f}"),
    ("traffic_lost_s", "traffic lost s", "{:.0f}"),
    ("distance_m", "distance m", "{:.0f}"),
)


def _paired(orc: list[dict], std: list[dict], key: str) -> list[float]:
    by_seed = {r["seed"]: r for r in std}
    return [r[key] - by_seed[r["seed"]][key] for r in orc
            if r["seed"] in by_seed and r[key] is not None and by_seed[r["seed"]][key] is not None]


def sweep_table(cells: dict[tuple[float, int], dict[str, list[dict]]]) -> str:
    """Markdown, two tables per (rate, fleet): the paired oracle − std differences (the answer), then each
    policy's levels."""
    head = (["rate/h", "fleet", "seeds", "pending at dispatch", "lost arrivals (std)", "pallets/h std"]
            + [f"Δ {t}" for _, t, _ in SWEEP_DIFFS])
    diff = ["| " + " | ".join(head) + " |", "|" + "---:|" * len(head)]
    levels_head = ["rate/h", "fleet"] + [f"{t} {p}" for _, t, _ in SWEEP_DIFFS for p in ("std", "oracle")]
    levels = ["| " + " | ".join(levels_head) + " |", "|" + "---:|" * len(levels_head)]
    for (rate, fleet), runs in sorted(cells.items()):
        std, orc = runs["std"], runs["oracle"]
        diff.append("| " + " | ".join(
            [f"{rate:g}", str(fleet), str(len(orc)), cell([r["pending_at_dispatch"] for r in orc], "{:.2f}"),
             cell([r["tasks"]["lost_no_free_slot"] for r in std], "{:.0f}"),
             cell([r["pallets_per_hour"] for r in std], "{:.2f}")]
            + [cell(_paired(orc, std, k), f, signed=True) for k, _, f in SWEEP_DIFFS]) + " |")
        levels.append("| " + " | ".join([f"{rate:g}", str(fleet)] + [
            cell([r[k] for r in rs], f) for k, _, f in SWEEP_DIFFS for rs in (std, orc)]) + " |")
    return "\n".join(diff) + "\n\nLevels (mean ± 95% CI):\n\n" + "\n".join(levels)


# ---------------------------------------------------------------- scenes for Foxglove

def _colour(r, g, b, a=1.0):
    return {"r": r, "g": g, "b": b, "a": a}


PHASE_COLOURS = [_colour(0.6, 0.6, 0.6), _colour(0.12, 0.47, 0.71), _colour(0.09, 0.75, 0.81),
                 _colour(1.0, 0.5, 0.05), _colour(0.17, 0.63, 0.17)]


def _pose(x, y, z):
    return {"position": {"x": float(x), "y": float(y), "z": float(z)},       # metres, map frame
            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def _entity(eid: str, stamp: dict, **prims) -> dict:
    e = {"timestamp": stamp, "frame_id": "map", "id": eid, "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False,
         "metadata": [], "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "lines": [], "triangles": [],
         "texts": [], "models": []}
    e.update(prims)
    return e


def _text(x, y, z, text, colour):
    return {"pose": _pose(x, y, z), "billboard": True, "font_size": 14.0, "scale_invariant": True,
            "color": colour, "text": text}


def scene_update(plan: Plan, snap: dict, origin_ns: int = 0) -> dict:
    """foxglove.SceneUpdate of one snapshot: entity "vehicles" (a cube per vehicle, coloured by phase, with a
    label), "tasks" (a sphere per pending task, red; per assigned one, yellow), "aisles" (a flat cube over each
    aisle region, darker with more vehicles in it, and its count); timestamp = origin_ns + simulated time, so
    Foxglove replays the shift on the log's timeline."""
    grid, cs = plan.grid, plan.grid.cell_size
    ns = origin_ns + int(round(snap["t"] * 1e9))
    stamp = {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}
    size = {"x": 0.8 * cs, "y": 0.8 * cs, "z": 0.6}
    vehicles = [{"pose": _pose(x, y, 0.3), "size": size, "color": PHASE_COLOURS[p]}
                for (x, y), p in zip(snap["xy"], snap["phase"])]
    labels = [_text(x, y, 1.0, f"V{v + 1} {PHASES[p]}" + (f" {grid.task_ids[s]}" if s >= 0 else ""), PHASE_COLOURS[p])
              for v, ((x, y), p, s) in enumerate(zip(snap["xy"], snap["phase"], snap["task"]))]
    ball = {"x": 0.45 * cs, "y": 0.45 * cs, "z": 0.45 * cs}
    tasks = [{"pose": _pose(*grid.task_xy[s], 0.25), "size": ball, "color": _colour(0.85, 0.1, 0.1)}
             for s in snap["pending"]]
    tasks += [{"pose": _pose(*grid.task_xy[s], 0.25), "size": ball, "color": _colour(0.95, 0.8, 0.1)}
              for s, p in zip(snap["task"], snap["phase"]) if s >= 0 and p in (TO_PICK, PICKING)]
    aisles, counts = [], []
    for a, (x0, y0, x1, y1) in enumerate(plan.aisle_boxes):
        n = int(snap["aisle_vehicles"][a])
        aisles.append({"pose": _pose((x0 + x1) / 2, (y0 + y1) / 2, 0.01),
                       "size": {"x": x1 - x0, "y": y1 - y0, "z": 0.02},
                       "color": _colour(0.55, 0.35, 0.75, min(0.85, 0.15 + 0.2 * n))})
        counts.append(_text((x0 + x1) / 2, y1 + 0.5 * cs, 0.5, f"{grid.aisle_names[a]}: {n}", _colour(1, 1, 1)))
    return {"deletions": [], "entities": [
        _entity("aisles", stamp, cubes=aisles, texts=counts),
        _entity("tasks", stamp, spheres=tasks),
        _entity("vehicles", stamp, cubes=vehicles, texts=labels)]}


# ---------------------------------------------------------------- files and the stage

def load_plan(art: Path, settings: Settings, where: str) -> Plan:
    from ..artifacts import load_layout, load_regions
    grid = load_layout(art / "layout.npz")
    return plan_of(grid, load_regions(art), settings.reach, settings.simulate.default_dock, where)


def load_promoted(art: Path, plan: Plan, log=None):
    from ..artifacts import load_policy
    promoted = art / "promoted"
    if not (promoted / "card.json").is_file():
        raise LayoutError(f"{promoted}: no promoted model for layout {plan.grid.name}; expected one from "
                          f"`python -m pipeline layout LAYOUT_DIR` (train, evaluate, gate) before --policy model")
    return load_policy(art, plan.grid, promoted, log)


def write_json(path: Path, obj: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2) + "\n")
    tmp.replace(path)


def write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def sim_overrides(**cli) -> dict:
    """settings overrides from the command line's simulate knobs (None: not given); load_settings merges
    them into layout.yaml's `simulate:` section and validates the result."""
    values = {k: v for k, v in cli.items() if v is not None}
    return {"simulate": values} if values else {}


def _summary_line(s: dict) -> str:
    return (f"{s['policy']:>7} seed {s['seed']:>3}: {s['pallets_per_hour']:.1f} pallets/h, wait "
            f"{s['wait_mean_s'] or 0:.0f} s (p95 {s['wait_p95_s'] or 0:.0f}), TISA {s['tisa_mean'] or 0:.2f}, "
            f"traffic {s['traffic_lost_s']:.0f} s, {s['distance_m']:.0f} m, {s['wall_s']:.2f} s")


def run(layout_dir: Path, artifacts_root: Path = Path("artifacts"), policy: str = "oracle", seed: int | None = None,
        **cli) -> dict:
    """`simulate --policy P`: one shift, the summary printed and written to sim/<policy>-seed<S>.json."""
    import sys

    from ..core.grid import grid_codes
    from ..stage import begin
    overrides = sim_overrides(**cli)
    if seed is not None:
        overrides["seed"] = seed
    settings, art, log = begin("simulate", Path(layout_dir), Path(artifacts_root), overrides,
                               extra_config={"policy": policy, "mode": "single"})
    with log:
        cfg = settings.simulate
        if policy not in POLICIES:
            raise LayoutError(f"--policy is {policy!r}; expected one of {', '.join(POLICIES)}")
        log.add_input("layout.npz", art / "layout.npz")
        log.add_input("segment.npz", art / "segment.npz")
        plan = load_plan(art, settings, str(Path(layout_dir) / "tasks.yaml"))
        model = load_promoted(art, plan, log) if policy == "model" else None
        grid = plan.grid
        log.grid("/grid", grid_codes(grid), grid.cell_size, tuple(grid.origin), field="occupancy")
        summary = run_one(plan, cfg, policy, settings.seed, model,
                          on_scene=lambda snap: log.log("/scene", scene_update(plan, snap, log.started_ns),
                                                        "foxglove.SceneUpdate",
                                                        log_time_ns=log.started_ns + int(snap["t"] * 1e9)))
        out = art / "sim" / f"{policy}-seed{settings.seed}.json"
        write_json(out, summary)
        for hour, pallets in enumerate(summary["pallets_by_hour"]):
            log.progress("/progress", hour + 1, pallets=pallets)        # pallets dropped in that simulated hour
        log.metrics(summary)
        print(json.dumps(summary, indent=2))
        print(f"simulate {grid.name}: {_summary_line(summary)} -> {out}", file=sys.stderr)
    return summary


def compare(layout_dir: Path, artifacts_root: Path = Path("artifacts"), seeds: int | None = None,
            policies=("std", "oracle", "model", "random"), **cli) -> dict[str, list[dict]]:
    """`simulate --compare`: every policy over seeds 0..seeds-1 -> sim/compare.md, sim/compare.png."""
    overrides = sim_overrides(**cli, seeds=seeds)
    from ..stage import begin
    settings, art, log = begin("simulate", Path(layout_dir), Path(artifacts_root), overrides,
                               extra_config={"mode": "compare", "policies": list(policies)})
    with log:
        cfg = dataclasses.replace(settings.simulate, scene_seconds=0.0)      # no scenes: figures only
        plan = load_plan(art, settings, str(Path(layout_dir) / "tasks.yaml"))
        notes, runs = [], {}
        model = None
        if "model" in policies:
            if (art / "promoted" / "card.json").is_file():
                model = load_promoted(art, plan, log)
            else:
                notes.append(f"model: skipped, no promoted model in {art / 'promoted'}")
                print(f"simulate {plan.grid.name}: {notes[-1]}")
        for name in policies:
            if name == "model" and model is None:
                continue
            runs[name] = []
            for s in range(cfg.seeds):
                summary = run_one(plan, cfg, name, s, model)
                write_json(art / "sim" / f"{name}-seed{s}.json", summary)
                runs[name].append(summary)
                log.progress(f"/compare/{name}", s, **{k: summary[k] for k, _, _ in METRICS if summary[k] is not None})
            print(f"simulate {plan.grid.name}: {name} done, {cfg.seeds} seeds, "
                  f"{np.mean([r['wall_s'] for r in runs[name]]):.2f} s per shift")
        title = (f"{plan.grid.name}: {cfg.vehicles} vehicles, {cfg.hours:g} h, {cfg.task_rate_per_hour:g} tasks/h, "
                 f"traffic {cfg.traffic_rule}; mean ± 95% CI over {cfg.seeds} seeds")
        table, paired = compare_table(runs), paired_table(runs)
        md = (f"# Closed-loop simulation: {title}\n\n{table}\n\n"
              + (f"Paired by seed (the same arrival times for every policy):\n\n{paired}\n\n" if paired else "")
              + "".join(f"- {n}\n" for n in notes)
              + "\nColumns: pallets dropped per hour; wait from a task's arrival to a vehicle reaching its slot; "
                "TISA = 1 + other vehicles' destinations in the chosen aisle at each dispatch; vehicle-seconds lost "
                "to traffic vs free flow; metres driven by the fleet; pending tasks a free vehicle chose among "
                "(1: no choice).\n")
        write_text(art / "sim" / "compare.md", md)
        compare_png(runs, art / "sim" / "compare.png", title)
        log.metrics({"runs": {n: [{k: r[k] for k, _, _ in METRICS} for r in rs] for n, rs in runs.items()},
                     "notes": notes})
        print(md)
    return runs


def sweep(layout_dir: Path, artifacts_root: Path = Path("artifacts"), seeds: int | None = None, **cli) -> dict:
    """`simulate --sweep`: std vs oracle over sweep_rates x sweep_fleets (seeds each) -> sim/sweep.md."""
    overrides = sim_overrides(**cli, seeds=seeds)
    from ..stage import begin
    settings, art, log = begin("simulate", Path(layout_dir), Path(artifacts_root), overrides,
                               extra_config={"mode": "sweep"})
    with log:
        base = dataclasses.replace(settings.simulate, scene_seconds=0.0)
        plan = load_plan(art, settings, str(Path(layout_dir) / "tasks.yaml"))
        cells = {}
        for fleet in base.sweep_fleets:
            for rate in base.sweep_rates:
                cfg = dataclasses.replace(base, task_rate_per_hour=float(rate), vehicles=int(fleet))
                runs = {name: [run_one(plan, cfg, name, s) for s in range(cfg.seeds)] for name in ("std", "oracle")}
                cells[(float(rate), int(fleet))] = runs
                log.progress("/sweep", len(cells), rate=float(rate), fleet=int(fleet),
                             **{f"{n}_pallets_per_hour": float(np.mean([r["pallets_per_hour"] for r in rs]))
                                for n, rs in runs.items()})
                print(f"simulate {plan.grid.name}: sweep rate {rate:g}/h fleet {fleet} done")
        table = sweep_table(cells)
        md = (f"# Sweep on {plan.grid.name}: std vs oracle, {base.hours:g} h shifts, traffic {base.traffic_rule}, "
              f"{base.seeds} seeds per cell\n\n{table}\n\nΔ = oracle − std, paired by seed, mean ± 95% CI "
              "(t-distribution). Wait: arrival to a vehicle reaching the slot; 'incl. unreached' also counts the "
              "tasks no vehicle reached, until the end of the shift. Lost arrivals: tasks that found every slot "
              "busy.\n")
        write_text(art / "sim" / "sweep.md", md)
        log.metrics({"cells": [{"rate": k[0], "fleet": k[1], **{n: {m: mean_ci([r[m] for r in rs])[0]
                                                                   for m, _, _ in METRICS} for n, rs in v.items()}}
                               for k, v in sorted(cells.items())]})
        print(md)
    return cells
