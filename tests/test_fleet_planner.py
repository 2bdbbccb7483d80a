"""The fleet planner (pipeline/sim/planner.py, issue 38): off, a shift is what it was, field by field; batch
assignment beats vehicle-order greedy where it must; reassignment never gives a task back within the
hysteresis; parking waits outside the aisles; the clairvoyant planner waits less than every other policy where
arrivals are sparse; every pallet is accounted for; bad combinations are refused with one clear line."""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from test_simulate import floor_plan, shift, single_lane_plan, trace
from pipeline.config import LayoutError
from pipeline.sim import fleet

DEFAULTS = Path(__file__).parent / "fixtures" / "sim_default_shifts.json"
MODES = {"batch": {"fleet_batch": True}, "reassign": {"fleet_reassign": True}, "park": {"fleet_park": True},
         "fleet": {"fleet_reassign": True, "fleet_park": True},
         "bound": {"fleet_reassign": True, "fleet_park": True, "fleet_lookahead_s": 300.0}}


@pytest.fixture(scope="module")
def plan(paper_plan):
    """paper_two_aisle as the simulator sees it (conftest's paper_plan)."""
    return paper_plan


def default_shifts(plan, lanes) -> dict:
    """The shifts tests/fixtures/sim_default_shifts.json holds (written by the simulator of ab033e3, before the
    planner): both fixture floors, every traffic rule, 4 and 8 vehicles, every policy but the model, seed 5."""
    out = {}
    for rule in ("slowdown", "no_passing", "aisle_exclusive", "none"):
        for name, p in (("paper_two_aisle", plan), ("lanes", lanes)):
            for vehicles in (4, 8):
                cfg = shift(hours=0.5, rate=200.0 if name == "lanes" else 300.0, vehicles=vehicles, rule=rule)
                for policy in ("std", "oracle", "opentcs", "random"):
                    summary = fleet.shift(p, cfg, policy, 5)
                    summary.pop("wall_s")
                    out[f"{name}/{rule}/{vehicles}/{policy}"] = summary
    return out


def test_a_default_shift_is_the_shift_before_the_planner(plan):
    """Every field of every summary, as the simulator before the planner gave it (the fleet_* settings off)."""
    assert default_shifts(plan, single_lane_plan()) == json.loads(DEFAULTS.read_text())


def corridor():
    """A cross-aisle row (row 1, columns 0-9) with two one-cell aisles above it (row 0, columns 1 and 5), the
    dock at its right end: from (1, c) to the aisle at column a is |c - a| + 1 metres."""
    area = np.zeros((2, 10), bool)
    area[1, :] = True
    area[0, [1, 5]] = True
    return floor_plan("corridor", area, [[(0, 1)], [(0, 5)]], (9.5, 0.5))


def put_task(f, slot: int, t: float = 0.0) -> None:
    """A task at `slot`, arrived at t, pending (what Fleet.arrive does, without the draws)."""
    tr = f.trace
    f.slot_busy[slot] = True
    f.pending.append(len(tr.task_slot))
    for key, value in (("task_slot", slot), ("arrived", t), ("assigned", math.nan), ("reached", math.nan),
                       ("picked", math.nan), ("dropped", math.nan), ("vehicle", -1), ("priority", 0),
                       ("due", math.inf), ("dock", -1)):
        getattr(tr, key).append(value)


@pytest.mark.parametrize("policy", ["std", "oracle"])
def test_batch_assignment_beats_vehicle_order_greedy(policy):
    """Vehicle 0 at column 4, vehicle 1 at column 9, tasks in the aisles at columns 5 and 1: in vehicle order
    vehicle 0 takes the near one (2 m) and vehicle 1 drives 9 m (the rule: the other aisle, the same); the
    matching sends vehicle 0 to column 1 (4 m) and vehicle 1 to column 5 (5 m): 9 m in all, not 11."""
    p = corridor()
    w = 10
    slot_at = {int(c) % w: s for s, c in enumerate(p.grid.pick)}          # column -> slot (row 0)
    cost = {}
    for name, extra in (("greedy", {}), ("batch", {"fleet_batch": True})):
        f = fleet.Fleet(p, shift(hours=0.1, vehicles=2, **extra), fleet.make_policy(p.grid, policy), 0)
        f.cell = [1 * w + 4, 1 * w + 9]
        for col in (5, 1):
            put_task(f, slot_at[col])
        f.assign(0.0)
        targets = [int(p.grid.pick[f.target[v]]) % w for v in range(2)]
        cost[name] = sum(float(p.grid.dist[f.target[v], f.cell[v]]) for v in range(2))
        assert f.pending == [] and targets == ([5, 1] if name == "greedy" else [1, 5])
    assert cost == {"greedy": 11.0, "batch": 9.0}


def test_the_matching_keeps_the_rule_s_aisle_term(plan):
    """With one free vehicle, the matching's lexicographic aisle term is the paper's rule: the same choice as
    the oracle on states where an aisle is crowded."""
    rng = np.random.default_rng(0)
    choose = fleet.make_policy(plan.grid, "oracle")
    agree = 0
    for _ in range(40):
        f = fleet.Fleet(plan, shift(hours=0.1, vehicles=3, fleet_batch=True), choose, 0)
        slots = rng.choice(plan.n_slots, 6, replace=False)
        for s in slots[:4]:
            put_task(f, int(s))
        for u, s in zip((1, 2), slots[4:]):                                  # two others drive to a pick
            put_task(f, int(s))
            f.pending.remove(len(f.trace.task_slot) - 1)
            f.phase[u], f.task[u], f.target[u] = fleet.TO_PICK, len(f.trace.task_slot) - 1, int(s)
        expected = choose(f.cell[0], np.array([f.trace.task_slot[k] for k in f.pending]), slots[4:], None)
        f.assign(0.0)
        agree += f.target[0] == expected
    assert agree >= 38                                                     # ties in path metres may differ


@pytest.mark.parametrize("rule", ["slowdown", "no_passing"])
def test_reassignment_never_gives_a_task_back_within_the_hysteresis(plan, rule):
    """Busy shifts with reassignment: tasks do change vehicles, and no task goes back to a vehicle it left
    within fleet_hysteresis_s; every pallet is accounted for."""
    for hysteresis in (1.0, 2.0):                       # paths here are short: 30 s would stop nearly every one
        cfg = shift(hours=1.0, rate=300.0, vehicles=8, rule=rule, fleet_reassign=True, fleet_park=True,
                    fleet_hysteresis_s=hysteresis)
        tr = trace(plan, cfg, "oracle", 2)
        assert len(tr.reassigned) > 0
        left: dict = {}
        for t, k, before, after in tr.reassigned:
            assert t - left.get((k, after), -math.inf) >= hysteresis - 1e-9, (k, after)
            left[(k, before)] = t
        summary = fleet.summarise(tr, cfg)["tasks"]
        assert summary["appeared"] == summary["picked"] + summary["pending_at_end"] + summary["assigned_not_picked"]


def test_a_task_taken_from_a_vehicle_does_not_go_back_within_the_hysteresis():
    """On the corridor at 2 m/s (hysteresis 1 s): vehicle 0 drives to the task at column 1 from column 9;
    vehicle 1, free at column 2, takes it (1 s against 4.5 s). Half a second later vehicle 0 stands at column 1
    and vehicle 1 at column 9, and a task arrives at column 5: giving the first task back would cost 3 s in
    all against 6 s, but vehicle 1 keeps it for the hysteresis and vehicle 0 takes the new one. Once the
    hysteresis is over, the next arrival swaps them (0.5 s + 2.5 s against 2.5 s + 4.5 s less 1 s twice)."""
    p, w = corridor(), 10
    slot_at = {int(c) % w: s for s, c in enumerate(p.grid.pick)}
    f = fleet.Fleet(p, shift(hours=0.1, vehicles=2, fleet_reassign=True, fleet_hysteresis_s=1.0),
                    fleet.make_policy(p.grid, "oracle"), 0)
    f.cell = [w + 9, w + 2]
    put_task(f, slot_at[1])
    f.pending.clear()
    f.phase[0], f.task[0], f.target[0] = fleet.TO_PICK, 0, slot_at[1]
    f.assign(0.0)
    assert (f.task, f.phase[0], f.trace.reassigned) == ([-1, 0], fleet.IDLE, [(0.0, 0, 0, 1)])
    f.cell = [w + 1, w + 9]
    put_task(f, slot_at[5], 0.5)
    f.assign(0.5)
    assert f.task == [1, 0] and len(f.trace.reassigned) == 1
    put_task(f, slot_at[5], 1.5)                         # one more arrival: the matching runs again
    f.assign(1.5)
    assert f.task == [0, 1] and f.pending == [2] and f.trace.reassigned[1:] == [(1.5, 1, 0, 1), (1.5, 0, 1, 0)]


def test_parking_waits_outside_the_aisles_and_shortens_the_wait(plan, paper):
    """One vehicle at a low rate: it parks on candidate cells outside the aisles, drives more, and tasks wait
    less for it than when it waits at the dock."""
    from pipeline.core.parking import layout_parking, parking_cells
    cells = parking_cells(plan.aisle, plan.nbr, plan.start_cells, plan.dock_cells)
    assert len(cells) and (plan.aisle[cells] < 0).all() and set(plan.dock_cells) <= set(cells)
    from pipeline.artifacts.npz import load_regions
    layout, artifacts = paper                        # the service's candidates, from the layout's files
    assert np.array_equal(layout_parking(plan.grid, load_regions(artifacts / layout.name), plan.dock_cells)[0], cells)
    waits = {}
    for name, extra in (("rule", {}), ("park", {"fleet_park": True})):
        cfg = shift(hours=2.0, rate=20.0, vehicles=1, scene_seconds=5.0, **extra)
        seen = []
        tr = trace(plan, cfg, "oracle", 4,
                   on_scene=lambda snap: seen.append((snap["phase"][0], snap["cell"][0], snap["nxt"][0])))
        waits[name] = fleet.summarise(tr, cfg)
        idle_still = {c for p, c, n in seen if p == fleet.IDLE and n < 0}
        if name == "park":
            assert idle_still - set(plan.dock_cells) and idle_still <= set(cells.tolist()) | set(plan.dock_cells)
    assert waits["park"]["wait_mean_s"] < waits["rule"]["wait_mean_s"]
    assert waits["park"]["distance_m"] > waits["rule"]["distance_m"]


def test_the_clairvoyant_planner_waits_least_where_arrivals_are_sparse(plan):
    """Two vehicles, sparse arrivals: knowing each arrival 300 s early, a vehicle is at the slot when the task
    comes; no deployable policy can beat that, and here none does."""
    cfg = shift(hours=3.0, rate=24.0, vehicles=2)
    figures = {name: fleet.shift(plan, dataclasses.replace(cfg, **MODES.get(name, {})),
                                 "std" if name == "std" else "oracle", 7)
               for name in ("std", "oracle", *MODES)}
    bound = figures.pop("bound")
    assert bound["wait_mean_s"] < 0.5 * min(s["wait_mean_s"] for s in figures.values())
    assert bound["pallets_per_hour"] >= max(s["pallets_per_hour"] for s in figures.values())


@pytest.mark.parametrize("mode", sorted(MODES))
@pytest.mark.parametrize("rule", ["slowdown", "no_passing"])
def test_every_pallet_is_accounted_for_under_every_planner(plan, mode, rule):
    cfg = shift(hours=1.0, rate=260.0, vehicles=6, rule=rule, **MODES[mode])
    s = fleet.shift(plan, cfg, "oracle", 1)
    t = s["tasks"]
    assert t["appeared"] == t["picked"] + t["pending_at_end"] + t["assigned_not_picked"]
    assert t["picked"] == t["dropped"] + t["carried_at_end"] and s["pallets_per_hour"] > 150
    assert rule != "no_passing" or s["aisle_cell_sharing_s"] == 0
    assert "reassignments" in s and "reassignments" not in fleet.shift(plan, shift(hours=0.1), "oracle", 1)


def test_bad_combinations_are_refused(plan):
    with pytest.raises(LayoutError, match="'simulate.fleet_\\*' is on with traffic_rule aisle_exclusive"):
        fleet.shift(plan, shift(hours=0.1, rule="aisle_exclusive", fleet_park=True), "oracle", 0)
    with pytest.raises(LayoutError, match="with orders or batteries; expected neither"):
        fleet.shift(plan, shift(hours=0.1, fleet_batch=True, priority_share=0.5), "oracle", 0)


class RuleScores:
    """A stand-in for the promoted networks that scores as the matching's rule costs: minus (path metres +
    aisle_s x speed x destinations in the task's aisle). core.netcosts fits 1 / speed to it, so its costs are
    the rule's."""

    def __init__(self, grid, aisle_s: float, speed: float):
        self.grid, self.aisle_s, self.speed, self.weights_sha256 = grid, aisle_s, speed, {}

    def scenario_of(self, n_pending):
        return np.zeros(len(n_pending), np.int64)

    def scores(self, p, vehicle, pending, dest):
        import torch
        g = self.grid
        counts = np.stack([np.bincount(g.task_aisle[d], minlength=len(g.aisle_names)) for d in dest])   # (B, A)
        metres = np.asarray(g.dist[:, vehicle], np.float64).T                                          # (B, S)
        return torch.from_numpy(-(metres + self.aisle_s * self.speed * counts[:, g.task_aisle]))


@pytest.mark.parametrize("rule", ["slowdown", "no_passing"])
def test_a_network_that_scores_as_the_rule_makes_the_student_the_teacher(plan, rule):
    """Under the model policy the matching reads the network's scores (core/netcosts.py); scores that are the
    rule's costs give the fleet planner's shift, and every state of every matching goes to on_decision."""
    cfg = shift(hours=1.0, rate=300.0, vehicles=8, rule=rule, fleet_reassign=True, fleet_park=True,
                fleet_hysteresis_s=2.0)                 # paths here are short: 30 s would stop nearly every one
    net = RuleScores(plan.grid, cfg.fleet_aisle_s, cfg.speed_empty)
    messages = []
    student = fleet.shift(plan, cfg, "model", 3, net, on_decision=messages.append)
    teacher = fleet.shift(plan, cfg, "oracle", 3)
    for s in (student, teacher):
        s.pop("wall_s"), s.pop("policy")
    assert student == teacher and teacher["reassignments"] > 0
    assert len(messages) >= teacher["dispatches"] and {m["source"] for m in messages} == {"simulate"}
    assert all(m["task"] in m["state"]["pending"] for m in messages)
    from pipeline.core.dagger import pools_from_decisions             # what retrain's roll-outs read of them
    pool, _ = pools_from_decisions(Path("roll-out"), messages, plan.grid, 0.9, 0)
    assert len(pool) == len(messages) and (pool.pending >= 0).sum(1).max() > 1


def test_the_network_s_scale_is_fitted_and_the_bound_stays_the_rule_s(plan):
    from pipeline.core.netcosts import NetCosts
    cfg = shift(hours=0.1)
    net = RuleScores(plan.grid, cfg.fleet_aisle_s, cfg.speed_empty)
    assert NetCosts(net, plan.grid, 2.0).seconds_per_score == pytest.approx(0.5)
    with pytest.raises(LayoutError, match="--policy model with 'simulate.fleet_lookahead_s' > 0; expected 0"):
        fleet.shift(plan, shift(hours=0.1, fleet_reassign=True, fleet_lookahead_s=60.0), "model", 0, net)
