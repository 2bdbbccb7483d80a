"""The fleet planner's decision (sim/planner.py, docs/fleet.md), against the paper's rule deciding the same fleet
vehicle by vehicle, in the same run.

fleet_decision: on synth M (1,000 slots; --quick: synth's tiny floor and as many tasks as it has slots), 32 free
  vehicles at their shift's start cells and 200 pending tasks (arrived at once, drawn as a shift draws them):
  median ms of the planner's one matching of all of them (path times from the distance table, the aisle term,
  scipy's linear_sum_assignment, the assignment applied to the fleet), against the rule (oracle) asked for each
  free vehicle in vehicle order as a shift without the planner asks it, each taking its task from the pending
  ones. Issue 38's goal: <= 10 ms for 32 x 200. Beside them, POST /v1/assign's own work for the same 32
  vehicles (at their cells' centres) and 200 pending tasks: the request model checked, the positions snapped,
  the matching and the answer built (serve.assign: everything but HTTP and the log). And the student: the same
  matching with its costs read from the repository's pretrained floor network adapted to the floor
  (core/netcosts.py: 32 states of 200 pending tasks scored, on one thread as the simulator runs it). The row
  checks that each gives every vehicle a task.
"""
from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from .common import ROOT, Bench, show, synth_layouts

VEHICLES, PENDING = 32, 200


def fleet_decision(b: Bench, figures: dict) -> dict:
    from ...core.segmentation import segment
    from ...sim import fleet
    from ...sim.plan import plan_of
    name = "tiny" if b.quick else "M"
    with tempfile.TemporaryDirectory() as tmp:
        [(_, grid, settings)] = synth_layouts(Path(tmp), (name,))
    regions = segment(grid, settings.max_aisle_width).regions
    plan = plan_of(grid, regions, settings.reach, settings.simulate.default_dock)
    pending = min(PENDING, len(grid.task_ids))
    cfg = dataclasses.replace(settings.simulate, vehicles=VEHICLES, traffic_rule="no_passing")
    policy = fleet.make_policy(grid, "oracle")

    def state(net_costs=None, **planner):
        f = fleet.Fleet(plan, dataclasses.replace(cfg, **planner), policy, 0, net_costs=net_costs)
        for _ in range(pending):
            f.arrive(0.0)
        return f

    def planned(f):
        f.planner.matched(0.0, list(range(VEHICLES)), f.planner.news(list(range(VEHICLES))))

    def by_rule(f):
        for v in range(VEHICLES):
            if f.pending:
                f.dispatch(v, 0.0)

    times = {"assign": assign_ms(b, grid, settings, state(), pending)}
    student = student_costs(grid, regions, settings, cfg.speed_empty)
    matching = {"fleet_batch": True, "fleet_reassign": True}
    runs_of = [("planner", matching, planned), ("rule", {}, by_rule)]
    runs_of += [("student", {**matching, "net_costs": student}, planned)] if student is not None else []
    threads = torch.get_num_threads()
    torch.set_num_threads(1)                          # as the simulator runs the network (sim.fleet.shift)
    for key, planner, decide in runs_of:
        runs = []
        for _ in range(3 if b.quick else 30):
            f = state(**planner)
            t0 = time.perf_counter()
            decide(f)
            runs.append(time.perf_counter() - t0)
            assert sum(task >= 0 for task in f.task) == min(VEHICLES, pending), f"bench fleet_decision: {key} " \
                "left a vehicle without a task while tasks were pending"
        times[key] = 1000 * float(np.median(runs))
    torch.set_num_threads(threads)
    show(f"fleet decision {VEHICLES} x {pending}, synth {name}", f"{times['planner']:.2f} ms",
         f"rule per vehicle {times['rule']:.2f} ms", times["rule"] / times["planner"],
         f"one matching of {VEHICLES} free vehicles to {pending} pending tasks; goal <= 10 ms")
    show(f"POST /v1/assign {VEHICLES} x {pending}, synth {name}", f"{times['assign']:.2f} ms",
         f"rule per vehicle {times['rule']:.2f} ms", times["rule"] / times["assign"],
         "the service's check, snap, matching and answer (no HTTP, no log)")
    if student is None:
        show(f"student decision {VEHICLES} x {pending}", "skipped", note="artifacts/pretrained/ not found")
    else:
        show(f"student decision {VEHICLES} x {pending}, synth {name}", f"{times['student']:.2f} ms",
             f"rule per vehicle {times['rule']:.2f} ms", times["rule"] / times["student"],
             "the matching on the pretrained network's scores (core/netcosts.py)")
    return {"layout": f"synth_{name}", "vehicles": VEHICLES, "pending": pending, "planner_ms": times["planner"],
            "rule_ms": times["rule"], "assign_ms": times["assign"], "student_ms": times.get("student")}


def student_costs(grid, regions, settings, speed_empty: float):
    """core.netcosts.NetCosts of the repository's pretrained floor network adapted to `grid`, or None without it."""
    from ...artifacts import paths
    from ...core.learn import adapt, build_net
    from ...core.netcosts import NetCosts
    from ...core.policy import ModelPolicy
    from ...core.pretrain import pretrained_config
    from ...core.states import frame_of
    start = paths.pretrained_model(paths.pretrained_dir(ROOT / "artifacts"))
    if not start.is_file():
        return None
    frame = frame_of(grid)
    saved = torch.load(start, weights_only=True)
    net = build_net(grid, regions, frame, pretrained_config(saved["model_config"], settings.train, frame))
    adapt(net, saved["model"], None, grid, frame)
    return NetCosts(ModelPolicy({PENDING: net.eval()}, frame), grid, speed_empty)


def assign_ms(b: Bench, grid, settings, f, pending: int) -> float:
    """Median ms of serve.assign's work for the fleet `f` (its vehicles at their cells' centres, its pending
    tasks by id): the request checked and its positions snapped (serve.assign.checked), matched."""
    from ...serve.assign import checked, matched
    xy = grid.cell_centres(np.array([f.where(v) for v in range(VEHICLES)]))
    body = {"vehicles": [{"id": f"V{v}", "x": float(x), "y": float(y)} for v, (x, y) in enumerate(xy)],
            "pending": [grid.task_ids[f.trace.task_slot[k]] for k in f.pending]}
    runs = []
    for _ in range(3 if b.quick else 30):
        t0 = time.perf_counter()
        req, cells, slot_of, errors = checked(body, grid, settings.reach)
        assert not errors, f"bench fleet_decision: POST /v1/assign refused its request: {errors[0]}"
        answer = matched(grid, settings.simulate, req, cells, slot_of)
        runs.append(time.perf_counter() - t0)
        assert sum(a["task"] is not None for a in answer["assignments"]) == min(VEHICLES, pending), \
            "bench fleet_decision: POST /v1/assign left a vehicle without a task while tasks were pending"
    return 1000 * float(np.median(runs))
