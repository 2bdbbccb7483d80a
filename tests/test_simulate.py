"""Simulate: a closed-loop shift on paper_two_aisle keeps every pallet accounted for, keeps vehicles out of
each other's aisle cells under no_passing, is deterministic for a seed, ranks the policies as the paper's
TISA does, drives shortest paths, and refuses bad input on the command line with one line."""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from conftest import PAPER_LAYOUT
from pipeline.sim import fleet, stats
from pipeline.sim.plan import Plan, plan_of
from pipeline.sim.run import load_plan, load_promoted
from pipeline.stages import ingest, segment
from pipeline import audit
from pipeline.tools import bench
from pipeline.__main__ import main
from pipeline.audit import log_pattern, read_log
from pipeline.config import LayoutError, load_settings
from pipeline.artifacts import load_layout
from pipeline.core.grid import AREA


@pytest.fixture(scope="module")
def art(tmp_path_factory):
    """An artifacts root holding layouts/paper_two_aisle ingested and segmented."""
    root = tmp_path_factory.mktemp("sim") / "artifacts"
    ingest.run(PAPER_LAYOUT, root)
    segment.run(PAPER_LAYOUT, root)
    return root


@pytest.fixture(scope="module")
def plan(art):
    settings = load_settings(PAPER_LAYOUT)
    return load_plan(art / PAPER_LAYOUT.name, settings, "tasks.yaml")


def shift(hours=2.0, rate=240.0, vehicles=4, rule="slowdown", **kw):
    """Busy settings: at 240 tasks/h four vehicles are saturated, so pending queues form and policies differ."""
    return dataclasses.replace(load_settings(PAPER_LAYOUT).simulate, hours=hours, task_rate_per_hour=rate,
                               vehicles=vehicles, traffic_rule=rule, **{"scene_seconds": 0.0, **kw})


def cli(capsys, *args) -> tuple[int, str, str]:
    """`python -m pipeline ARGS...` run in this process (test_cli.py runs the real one): (exit status, stdout,
    stderr)."""
    capsys.readouterr()                                              # drop what earlier steps printed
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def trace(plan, cfg, policy="oracle", seed=0, on_scene=None):
    return fleet.Fleet(plan, cfg, fleet.make_policy(plan.grid, policy), seed, on_scene).run()


# ---------------------------------------------------------------- paths and docks

def test_next_hops_follow_shortest_paths(plan):
    """From every operating-area cell, walking the next hops reaches the pick cell in exactly `dist` metres."""
    grid = plan.grid
    area = grid.area_cells
    for slot in (0, 40, 63):
        hop = plan.hops(slot)
        here, walked = area.copy(), np.zeros(len(area))
        for _ in range(len(area)):                           # at most one visit per cell on a shortest path
            moving = hop[here] >= 0
            if not moving.any():
                break
            nxt = hop[here[moving]]
            k = np.argmax(plan.nbr[here[moving]] == nxt[:, None], axis=1)
            walked[moving] += plan.step[here[moving], k]
            here[moving] = nxt
        assert (here == grid.pick[slot]).all()
        np.testing.assert_allclose(walked, grid.dist[slot, area], atol=grid.dist.unit / 2 + 1e-6)
        assert set(np.round(plan.step[np.isfinite(plan.step)], 6)) == {1.2, round(1.2 * math.sqrt(2), 6)}


def test_docks_from_tasks_yaml_and_the_default_corner(plan):
    grid = plan.grid
    assert plan.dock_names == ["D1"] and plan.dock_cells.tolist() == [grid.snap(grid.dock_xy, 1.3)[0][0]]
    assert plan.dock_field[plan.dock_cells[0]] == 0
    nodock = dataclasses.replace(grid, dock_ids=[], dock_xy=np.zeros((0, 2)))
    regions = np.where(plan.aisle.reshape(grid.shape) >= 0, plan.aisle.reshape(grid.shape), -2)
    default = plan_of(nodock, regions, 1.3)
    # The lower-left corner of the map is the grid origin (-1.2, -1.2): the nearest area cell is row 22, column 1.
    assert default.dock_cells.tolist() == [22 * grid.shape[1] + 1]
    assert default.dock_names == ["default (lower-left)"]
    other = plan_of(nodock, regions, 1.3, "upper-right")
    assert other.dock_cells.tolist() == [1 * grid.shape[1] + 10]
    with pytest.raises(LayoutError, match="default_dock"):
        plan_of(nodock, regions, 1.3, "middle")


# ---------------------------------------------------------------- the shift

@pytest.mark.parametrize("rule", ["slowdown", "no_passing", "none"])
@pytest.mark.parametrize("policy", ["oracle", "random"])
def test_every_pallet_is_accounted_for(plan, rule, policy):
    cfg = shift(rule=rule)
    tr = trace(plan, cfg, policy)
    arrived, assigned, reached, picked, dropped = (np.array(getattr(tr, k)) for k in
                                                   ("arrived", "assigned", "reached", "picked", "dropped"))
    n = len(arrived)
    assert n > 300 and all(len(getattr(tr, k)) == n for k in ("task_slot", "vehicle", "assigned", "dropped"))
    # Each task: one time per stage at most, in order (nan = not yet), by one vehicle.
    for earlier, later in ((arrived, assigned), (assigned, reached), (reached, picked), (picked, dropped)):
        done = np.isfinite(later)
        assert np.isfinite(earlier[done]).all() and (earlier[done] <= later[done] + 1e-9).all()
    assert ((np.array(tr.vehicle) >= 0) == np.isfinite(assigned)).all()
    # Picked ones are dropped unless still on the forks at the end, one per carrying vehicle at most.
    carried = np.isfinite(picked) & ~np.isfinite(dropped)
    carrying = [v for v, p in enumerate(tr.end_phase) if p in (fleet.TO_DOCK, fleet.DROPPING)]
    assert sorted(np.array(tr.vehicle)[carried].tolist()) == carrying
    # A slot holds one task at a time: from its arrival until its pallet is picked.
    slots = np.array(tr.task_slot)
    for s in np.unique(slots):
        k = np.flatnonzero(slots == s)
        assert (arrived[k[1:]] >= picked[k[:-1]] - 1e-9).all()
    summary = fleet.summarise(tr, cfg)
    t = summary["tasks"]
    assert t["appeared"] == n == t["picked"] + t["pending_at_end"] + t["assigned_not_picked"]
    assert t["picked"] == t["dropped"] + t["carried_at_end"]
    assert summary["dispatches"] == int(np.isfinite(assigned).sum())
    assert sum(summary["pallets_by_hour"]) == t["dropped"]
    assert summary["pallets_per_hour"] == t["dropped"] / cfg.hours
    assert summary["distance_m"] > 0 and summary["wait_p95_s"] >= summary["wait_mean_s"] > 0
    if rule == "none":
        assert summary["traffic_lost_s"] == 0


def test_no_two_vehicles_in_one_aisle_cell_under_no_passing(plan):
    """Checked independently on snapshots every half second: the aisle cells vehicles are on or moving into
    are distinct. Under the slowdown rule the same fleet does share cells, so the check has teeth."""
    aisle = plan.aisle

    def shared(rule):
        cfg = shift(hours=1.0, vehicles=8, rule=rule, scene_seconds=0.5)
        clashes, snaps = [], []

        def look(snap):
            held = [c for c in snap["cell"] + snap["nxt"] if c >= 0 and aisle[c] >= 0]
            snaps.append(1)
            if len(held) != len(set(held)):
                clashes.append(snap["t"])
        summary = fleet.summarise(trace(plan, cfg, "std", 1, look), cfg)
        assert len(snaps) == 7201
        return clashes, summary
    clashes, summary = shared("no_passing")
    assert clashes == [] and summary["aisle_cell_sharing_s"] == 0
    assert summary["blocked_s"] > 0                      # vehicles did wait for each other
    clashes, summary = shared("slowdown")
    assert clashes and summary["aisle_cell_sharing_s"] > 0


def floor_plan(name: str, area: np.ndarray, aisles: list[list[tuple[int, int]]], dock_xy) -> Plan:
    """A plan drawn cell by cell (1 m cells, the bottom row from y = 0 to 1): `area` (H, W) drivable cells, each
    aisle a list of (row, col) cells, a slot on each of them, its region that aisle; the rest cross-aisle."""
    from scipy.sparse.csgraph import dijkstra

    from pipeline.core.distances import move_graph
    from pipeline.core.grid import Layout
    from pipeline.core.segmentation import BLOCKED_REGION, CROSS_AISLE
    h, w = area.shape
    regions = np.where(area, CROSS_AISLE, BLOCKED_REGION)
    for a, cells in enumerate(aisles):
        for r, c in cells:
            regions[r, c] = a
    pick = np.array([r * w + c for cells in aisles for r, c in cells])
    names = [chr(ord("A") + a) for a in range(len(aisles))]
    grid = Layout(name=name, cell_size=1.0, origin=np.zeros(2), cells=np.where(area, AREA, 0).astype(np.uint8),
                  task_ids=[f"T{i}" for i in range(len(pick))], aisle_names=names,
                  task_aisle=np.repeat(np.arange(len(aisles)), [len(cells) for cells in aisles]),
                  task_xy=np.zeros((len(pick), 2)), pick=pick,
                  dist=dijkstra(move_graph(area, 1.0), directed=False, indices=pick).astype(np.float32),
                  dock_ids=["D"], dock_xy=np.array([dock_xy], float), map_shape=(h, w), resolution=1.0)
    return plan_of(grid, regions, reach=0.5)


def single_lane_plan():
    """Two one-cell-wide aisles (columns 1 and 5, rows 1-5) between cross-aisles (rows 0 and 6), the dock in
    the bottom cross-aisle: vehicles meet head-on in an aisle, where no_passing leaves nothing to pass by."""
    area = np.zeros((7, 7), bool)
    area[[0, 6], :] = True
    area[1:6, [1, 5]] = True
    return floor_plan("lanes", area, [[(r, c) for r in range(1, 6)] for c in (1, 5)], (3.5, 0.5))


def test_no_passing_in_single_lane_aisles_keeps_going():
    """Head-on meetings are left by a sidestep after the patience; the shift runs to its end, every pallet is
    accounted for, and no aisle cell is ever shared."""
    lanes = single_lane_plan()
    assert lanes.dock_cells.tolist() == [6 * 7 + 3]
    cfg = shift(hours=1.0, rate=200.0, vehicles=4, rule="no_passing")
    summary = fleet.summarise(trace(lanes, cfg, "std", 0), cfg)
    t = summary["tasks"]
    assert t["appeared"] == t["picked"] + t["pending_at_end"] + t["assigned_not_picked"]
    assert summary["aisle_cell_sharing_s"] == 0 and summary["blocked_s"] > 0 and summary["sidesteps"] > 0
    assert summary["pallets_per_hour"] > 20


PINNED = Path(__file__).parent / "fixtures" / "sim_pinned.json"


def pinned_shifts(plan, lanes) -> dict:
    """The shifts whose figures tests/fixtures/sim_pinned.json holds: every rule of before aisle_exclusive, on
    paper_two_aisle (busy, two policies) and on the single-lane floor (head-on meetings, sidesteps)."""
    out = {}
    for rule in ("slowdown", "no_passing", "none"):
        for name, p, policies in (("paper_two_aisle", plan, ("oracle", "std")), ("lanes", lanes, ("std",))):
            cfg = shift(hours=1.0, rate=200.0 if name == "lanes" else 240.0, rule=rule)
            for policy in policies:
                summary = fleet.shift(p, cfg, policy, 3)
                summary.pop("wall_s")
                out[f"{name}/{rule}/{policy}"] = summary
    return out


def test_todays_rules_give_the_figures_they_gave(plan):
    """The figures of slowdown, no_passing and none are those of the simulator before aisle_exclusive (commit
    b45f484 wrote the file with pinned_shifts): a new rule or field must leave them as they are. Fields added
    since are not in the file, so only the ones it has are compared."""
    kept = json.loads(PINNED.read_text())
    now = pinned_shifts(plan, single_lane_plan())
    assert set(now) == set(kept)
    for key, summary in kept.items():
        assert {k: now[key][k] for k in summary} == summary, key


# ---------------------------------------------------------------- aisle_exclusive

def holders(plan, snap) -> list[set]:
    """The vehicles in each aisle region in a snapshot: on one of its cells or moving into one."""
    out = [set() for _ in plan.grid.aisle_names]
    for v, cells in enumerate(zip(snap["cell"], snap["nxt"])):
        for a in {plan.aisle[c] for c in cells if c >= 0 and plan.aisle[c] >= 0}:
            out[a].add(v)
    return out


def exclusive_run(plan, starts, tasks, hours=0.04):
    """A quiet aisle_exclusive shift (std) from vehicles on `starts` ((row, col) each) with `tasks` tasks
    pending at 0 s and no later arrival: (trace, snapshots every 0.25 s, shorter than any move)."""
    cfg = dataclasses.replace(shift(hours=hours, vehicles=len(starts), rule="aisle_exclusive"),
                              task_rate_per_hour=1e-6, scene_seconds=0.25)
    snaps = []
    run = fleet.Fleet(plan, cfg, fleet.make_policy(plan.grid, "std"), 0, snaps.append)
    w = plan.grid.shape[1]
    run.cell = [r * w + c for r, c in starts]
    for _ in range(tasks):
        run.arrive(0.0)
    return run.run(), snaps


def test_aisle_exclusive_two_vehicles_meet_at_both_mouths():
    """A through aisle (column 2) between two cross-aisles; vehicle 1 is one cell from the top mouth, vehicle 0
    two from the bottom one. Vehicle 1 enters first; vehicle 0 waits at the bottom mouth, which vehicle 1 drives
    onto on its way to the dock (cells outside the aisle are not exclusive); vehicle 0 enters once it is out."""
    area = np.zeros((7, 5), bool)
    area[[0, 6], :] = True
    area[1:6, 2] = True
    lane = floor_plan("through", area, [[(r, 2) for r in range(1, 6)]], (0.5, 0.5))
    tr, snaps = exclusive_run(lane, starts=[(6, 4), (0, 1)], tasks=2)
    assert [v for _, _, v in tr.aisle_entries] == [1, 0]
    assert max(len(holders(lane, s)[0]) for s in snaps) == 1
    assert tr.mouth_waits[0] == 0 and tr.mouth_waits[1] > tr.picked[tr.vehicle.index(1)]   # waited out the pick
    mouth = 6 * 5 + 2
    assert lane.aisle[mouth] < 0 and any(s["cell"][0] == mouth and mouth in (s["cell"][1], s["nxt"][1])
                                         for s in snaps)
    assert np.isfinite(tr.dropped).all()


def test_aisle_exclusive_three_vehicles_enter_in_order_of_arrival_at_the_mouth():
    """A dead-end aisle (column 3, rows 0-3) off a cross-aisle (row 4); vehicles 1, 2 and 0 are 1, 2 and 3 cells
    from its mouth, on both sides of it: they enter in that order, one at a time, each after the one before has
    picked, and every task is done."""
    area = np.zeros((5, 7), bool)
    area[4, :] = True
    area[:4, 3] = True
    dead_end = floor_plan("dead_end", area, [[(r, 3) for r in range(4)]], (0.5, 0.5))
    tr, snaps = exclusive_run(dead_end, starts=[(4, 6), (4, 2), (4, 5)], tasks=3)
    assert [v for _, _, v in tr.aisle_entries] == [1, 2, 0]
    assert max(len(holders(dead_end, s)[0]) for s in snaps) == 1
    assert len(tr.dropped) == 3 and np.isfinite(tr.dropped).all()
    entered = {v: t for t, _, v in tr.aisle_entries}
    picked = dict(zip(tr.vehicle, tr.picked))
    assert picked[1] < entered[2] and picked[2] < entered[0]
    assert tr.mouth_waits[0] == 0 and 0 < tr.mouth_waits[1] < tr.mouth_waits[2]


def test_aisle_exclusive_holds_one_vehicle_per_aisle_in_a_busy_shift(plan):
    """Snapshots every half second of 8 vehicles on paper_two_aisle: never two vehicles in one aisle region
    under aisle_exclusive; under no_passing the same fleet shares them (the check has teeth). The waits are
    traffic: blocked_s is the sum of the waits at the mouths, and the summary reports them."""
    def busiest(rule):
        cfg = shift(hours=0.5, vehicles=8, rule=rule, scene_seconds=0.5)
        most = []
        tr = trace(plan, cfg, "std", 1, lambda snap: most.append(max(len(h) for h in holders(plan, snap))))
        return max(most), tr, fleet.summarise(tr, cfg)
    most, tr, summary = busiest("aisle_exclusive")
    assert most == 1 and summary["traffic_share"] > 0.01
    assert summary["blocked_s"] == pytest.approx(sum(tr.mouth_waits), abs=0.01)
    assert summary["mouth_wait_p95_s"] >= summary["mouth_wait_mean_s"] > 0
    assert summary["traffic_share"] == pytest.approx(summary["traffic_lost_s"] / (8 * 1800), abs=1e-6)
    most, _, summary = busiest("no_passing")
    assert most > 1 and summary["mouth_wait_mean_s"] is None


def test_aisle_exclusive_never_deadlocks():
    """100 short saturated shifts (seeds drawn at random, 2 to 8 vehicles) on the single-lane floor, where
    vehicles meet head-on in the aisles: every wait at a mouth (those still waiting at the end counted until
    then) is shorter than the queue ahead could hold the aisle (each holder: a pick and two drives through the
    aisle's cells), so every vehicle keeps moving, and pallets are dropped in both halves of every shift."""
    lanes = single_lane_plan()
    seeds = np.random.default_rng(40).integers(0, 2**31, 100)
    # metres: a shortest path through an aisle visits each of its cells once, each move at most a diagonal
    longest_leg = np.bincount(lanes.aisle[lanes.aisle >= 0]).max() * lanes.step[np.isfinite(lanes.step)].max()
    base = shift(hours=0.15, rate=400.0, rule="aisle_exclusive")
    for k, seed in enumerate(seeds):
        vehicles = (2, 3, 4, 6, 8)[k % 5]
        cfg = dataclasses.replace(base, vehicles=vehicles)
        tr = trace(lanes, cfg, "std", int(seed))
        hold = cfg.pick_seconds + 2 * longest_leg / min(cfg.speed_empty, cfg.speed_loaded)
        assert max(tr.mouth_waits) < (vehicles - 1) * hold, (seed, vehicles)
        dropped = np.array(tr.dropped)[np.isfinite(tr.dropped)]
        half = cfg.hours * 1800
        assert (dropped < half).any() and (dropped >= half).any(), (seed, vehicles)
        assert tr.blocked_s == pytest.approx(sum(tr.mouth_waits), abs=1e-6)


def test_bench_times_aisle_exclusive_beside_no_passing(plan):
    """The bench's rule row runs both rules on one seed: each a shift's seconds (read, not asserted: the load)."""
    row = bench.rule_seconds(plan, shift(hours=0.1, vehicles=4))
    assert sorted(row) == ["aisle_exclusive_s_per_shift", "no_passing_s_per_shift"]
    assert all(isinstance(v, float) and v > 0 for v in row.values())


def test_aisle_zones_join_regions_a_move_leads_between():
    """Two regions one after the other in one aisle column (rows 1-2 and 3-4) are one zone: a vehicle in the
    first never waits for one in the second. The lanes floor's two aisles stay two zones."""
    from pipeline.sim.traffic import aisle_zones
    area = np.zeros((6, 3), bool)
    area[[0, 5], :] = True
    area[1:5, 1] = True
    split = floor_plan("split", area, [[(1, 1), (2, 1)], [(3, 1), (4, 1)]], (0.5, 0.5))
    zones = aisle_zones(split)
    assert sorted(set(zones[split.aisle >= 0].tolist())) == [0]
    lanes = single_lane_plan()
    assert sorted(set(aisle_zones(lanes)[lanes.aisle >= 0].tolist())) == [0, 1]
    tr, snaps = exclusive_run(split, starts=[(0, 0), (5, 2), (0, 2)], tasks=3, hours=0.1)
    assert np.isfinite(tr.dropped).all() and max(len(set.union(*holders(split, s))) for s in snaps) == 1


def test_aisle_exclusive_refuses_a_dock_in_an_aisle():
    area = np.zeros((5, 3), bool)
    area[4, :] = True
    area[:4, 1] = True
    docked = floor_plan("docked", area, [[(r, 1) for r in range(4)]], (1.5, 2.5))     # row 2, in the aisle
    with pytest.raises(LayoutError, match="dock cell .* lies in aisle A; traffic_rule aisle_exclusive expects"):
        trace(docked, shift(hours=0.1, vehicles=2, rule="aisle_exclusive"))


def test_same_seed_same_shift_other_seed_other_shift(plan):
    cfg = shift()
    runs = [fleet.shift(plan, cfg, "random", seed) for seed in (5, 5, 6)]
    for r in runs:
        r.pop("wall_s")
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]
    assert runs[0]["tasks"]["appeared"] != runs[2]["tasks"]["appeared"]


def test_traffic_aware_dispatch_lowers_tisa_in_the_loop(plan):
    """Over three busy seeds: random's and STD's TISA are at least the oracle's; a quiet shift (one pending task
    at a time) leaves nothing to choose, so every policy does the same."""
    cfg = shift()
    tisa = {p: np.mean([fleet.shift(plan, cfg, p, s)["tisa_mean"] for s in range(3)])
            for p in ("oracle", "std", "random")}
    assert tisa["random"] >= tisa["oracle"] and tisa["std"] >= tisa["oracle"]
    quiet = shift(rate=20.0)
    runs = [fleet.shift(plan, quiet, p, 0) for p in ("oracle", "std")]
    assert runs[0]["dispatches"] == runs[1]["dispatches"] and runs[0]["tisa_mean"] == runs[1]["tisa_mean"]


def test_bad_settings_are_refused():
    for bad in ({"traffic_rule": "overtake"}, {"speed_empty": 0.0}, {"sweep_fleets": [2, 0]}):
        with pytest.raises(LayoutError, match=next(iter(bad))):
            load_settings(PAPER_LAYOUT, {"simulate": bad})


def test_statistics():
    m, h = stats.mean_ci([1.0, 2.0, 3.0])
    assert m == 2.0 and h == pytest.approx(4.302653 * 1 / math.sqrt(3), rel=1e-5)   # t(0.975, 2) = 4.3027
    assert math.isnan(stats.mean_ci([1.0])[1])
    rows = {"std": [{"seed": s, **{k: float(s) for k, _, _ in stats.METRICS}} for s in range(3)],
            "oracle": [{"seed": s, **{k: s + 1.0 for k, _, _ in stats.METRICS}} for s in range(3)]}
    assert "| oracle | 3 | +1.00 ± 0.00 |" in stats.paired_table(rows)
    assert stats.compare_table(rows).splitlines()[2].startswith("| std | 3 | 1.00 ± 2.48 |")


# ---------------------------------------------------------------- the command line

def test_cli_single_run_writes_summary_and_replayable_log(art, capsys):
    import jsonschema
    code, out, err = cli(capsys, "--artifacts", art, "simulate", "--layout", PAPER_LAYOUT, "--policy", "std",
                         "--hours", "0.5", "--seed", "7", "--traffic-rule", "no_passing", "--scene-seconds", "30")
    assert code == 0, err
    summary = json.loads(out)
    out = art / PAPER_LAYOUT.name / "sim" / "std-seed7.json"
    assert json.loads(out.read_text()) == summary
    assert [summary[k] for k in ("policy", "seed", "hours", "traffic_rule")] == ["std", 7, 0.5, "no_passing"]
    assert not list(out.parent.glob("*.tmp"))
    logs = sorted((art / PAPER_LAYOUT.name / "logs").glob(log_pattern("simulate")))
    log = read_log(logs[-1])
    assert log["complete"] and log["topics"]["/scene"] == 61       # 0, 30, ..., 1800 s
    assert log["schemas"]["/scene"] == "foxglove.SceneUpdate"
    scene = log["messages"]["/scene"][-1]                           # the last one (read_log keeps only it)
    schema = json.loads((audit.SCHEMA_DIR / "foxglove.SceneUpdate.json").read_text())
    jsonschema.validate(scene, schema)
    ents = {e["id"]: e for e in scene["entities"]}
    assert set(ents) == {"vehicles", "tasks", "aisles"} and len(ents["vehicles"]["cubes"]) == 4
    # Scenes sit on the log's timeline at start + simulated time, so Foxglove replays the shift.
    origin_ns = int(log["messages"]["/run"][0]["started_ns"])
    stamps = {e["timestamp"]["sec"] * 10**9 + e["timestamp"]["nsec"] for e in ents.values()}
    assert len(stamps) == 1 and all(e["frame_id"] == "map" for e in ents.values())
    assert stamps == {origin_ns + 1800 * 10**9}
    assert log["messages"]["/metrics"][-1]["metrics"]["pallets_per_hour"] == summary["pallets_per_hour"]


def test_cli_compare_and_sweep(art, capsys):
    code, out, err = cli(capsys, "--artifacts", art, "simulate", PAPER_LAYOUT, "--compare", "--seeds", "2",
                         "--hours", "0.25", "--rate", "200", "--ray", "off", "--traffic-rule", "aisle_exclusive")
    assert code == 0, err
    sim = art / PAPER_LAYOUT.name / "sim"
    md = (sim / "compare.md").read_text()
    for name in ("std", "oracle", "random"):
        assert f"| {name} | 2 |" in md
    head = md.splitlines()[2].split(" | ")
    row = dict(zip(head, next(line for line in md.splitlines() if line.startswith("| std | 2 |")).split(" | ")))
    assert "traffic aisle_exclusive" in md and row["traffic share"].endswith("%") and row["mouth wait s"] != "n/a"
    assert "model: skipped, no promoted model" in md and "| model |" not in md
    assert (sim / "compare.png").read_bytes()[:4] == b"\x89PNG"
    assert md.split("\n\n")[1] in out                                # the table is printed
    code, out, err = cli(capsys, "--artifacts", art, "simulate", PAPER_LAYOUT, "--sweep", "--seeds", "2",
                         "--hours", "0.1", "--ray", "off")
    assert code == 0, err
    diffs, levels = (sim / "sweep.md").read_text().split("Levels")
    for table in (diffs, levels):                                     # 4 rates x 3 fleets in each
        assert len([line for line in table.splitlines() if line.startswith("| ") and line[2].isdigit()]) == 12
    head = diffs.splitlines()[2].split(" | ")
    row = dict(zip(head, next(line for line in diffs.splitlines() if line.startswith("| 240 | 8 |")).split(" | ")))
    assert row["Δ mouth wait s"] == "n/a" and row["Δ traffic share"].endswith("%")      # slowdown: no mouths


def test_the_model_against_the_oracle_paired_by_seed():
    def row(seed, distance):
        return {"seed": seed, **{k: 1.0 for k, _, _ in stats.METRICS}, "distance_m": distance}
    runs = {"std": [row(0, 90.0), row(1, 90.0)], "oracle": [row(0, 100.0), row(1, 200.0)],
            "model": [row(0, 101.0), row(1, 204.0), row(2, 50.0)]}        # seed 2: no oracle run to pair with
    table = stats.paired_table(runs, "oracle", ("model",))
    assert "| policy − oracle |" in table and "| model | 2 |" in table and "| std |" not in table
    mean, half = stats.relative_diff(runs, "model", "oracle", "distance_m")
    assert mean == pytest.approx(1.5) and half > 0                    # +1% and +2%


@pytest.mark.slow
def test_compare_with_a_promoted_model_sets_it_against_the_oracle(onboarded_copy, capsys):
    root = onboarded_copy
    code, out, err = cli(capsys, "--artifacts", root / "artifacts", "simulate", root / "layouts/tiny", "--compare",
                         "--seeds", "2", "--hours", "0.05", "--rate", "200", "--ray", "off")
    assert code == 0, err
    md = (root / "artifacts/tiny/sim/compare.md").read_text()
    against = md.split("The model against the oracle it imitates, paired by seed:")[1]
    assert "| model | 2 |" in against and "| random |" not in against
    assert "The model's distance is " in against and "% of the oracle's." in against


def test_cli_bad_input(art, tmp_path, capsys):
    def refused(*args):
        code, out, err = cli(capsys, "--artifacts", *args)
        assert code == 2, out + err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), err
        return lines[0]
    line = refused(tmp_path / "empty", "simulate", PAPER_LAYOUT)
    assert "layout.npz: not found" in line
    line = refused(art, "simulate", "--layout", PAPER_LAYOUT, "--policy", "model", "--hours", "0.1")
    assert "no promoted model" in line
    assert "traffic_rule" in refused(art, "simulate", "--layout", PAPER_LAYOUT, "--traffic-rule", "overtake")
    assert "--policy" in refused(art, "simulate", "--layout", PAPER_LAYOUT, "--policy", "nearest")
    no_segment = tmp_path / "noseg"
    ingest.run(PAPER_LAYOUT, no_segment)
    assert "segment.npz: not found" in refused(no_segment, "simulate", "--layout", PAPER_LAYOUT)


# ---------------------------------------------------------------- the model policy in the loop

@pytest.mark.slow
def test_model_policy_in_the_loop(art, tmp_path):
    """An untrained network promoted by hand: the loop runs it through dispatch.ModelPolicy, one state per call,
    and it only ever picks pending tasks (conservation holds)."""
    import hashlib
    import shutil

    from pipeline.artifacts.promotion import promote
    from pipeline.core.model import ModelConfig
    from pipeline.core.states import frame_of
    from pipeline.artifacts import save_model
    from pipeline.core.learn import build_net
    own = tmp_path / "art"
    shutil.copytree(art / PAPER_LAYOUT.name, own / PAPER_LAYOUT.name, ignore=shutil.ignore_patterns("logs", "sim"))
    out = own / PAPER_LAYOUT.name
    grid = load_layout(out / "layout.npz")
    with np.load(out / "segment.npz") as z:
        regions = z["regions"]
    import torch
    torch.manual_seed(0)
    cfg = ModelConfig(channels=8, dilations=(1, 2), head=16)
    save_model(build_net(grid, regions, frame_of(grid), cfg), cfg, tmp_path / "m.pt", {})
    promote(out, {"s1": tmp_path / "m.pt"}, {
        "layout": grid.name, "task_ids_sha256": hashlib.sha256(",".join(grid.task_ids).encode()).hexdigest(),
        "scenarios": {"s1": {"vehicles": 4, "pending": 3}}})
    plan_ = load_plan(out, load_settings(PAPER_LAYOUT), "tasks.yaml")
    model = load_promoted(out, plan_)
    cfg_sim = shift(hours=0.5)
    summary = fleet.shift(plan_, cfg_sim, "model", 0, model)
    t = summary["tasks"]
    assert summary["dispatches"] > 50 and t["appeared"] == t["picked"] + t["pending_at_end"] + t["assigned_not_picked"]
    row = bench.shift_seconds(artifacts_root=own)
    # the bench row timed both policies on the promoted model it found (the times themselves are bench's
    # figures, never bars here: the machine is shared)
    assert "model_error" not in row and row["oracle_s_per_shift"] > 0 and row["model_s_per_shift"] > 0
