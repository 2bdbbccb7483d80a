"""The simulator with orders and batteries (docs/attributes.md, "The simulator"): with the new settings at their
defaults a shift is today's; on a hand-drawn corridor a battery-blind std strands where the oracle charges
first, with the times worked out by hand; a late task's accounting; charging time and a charger's queue;
the same orders under every policy; bad settings refused in one line."""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from conftest import PAPER_LAYOUT
from pipeline.config import Battery, LayoutError, Settings, load_settings
from pipeline.core.distances import move_graph
from pipeline.core.grid import AREA, Layout
from pipeline.core.segmentation import BLOCKED_REGION, CROSS_AISLE
from pipeline.sim import fleet, stats
from pipeline.sim.plan import plan_of
from pipeline.sim.run import orders_words
from pipeline.sim.summary import battery_figures, order_figures, summarise
from pipeline.stages import ingest, segment

W = 21


def corridor(chargers=((5, 1),), docks=((5, 0),)):
    """A 6 x 21 floor of 1 m cells: the bottom row (row 5) a cross-aisle, aisle A up column 10 and aisle B up
    column 20 (rows 0-4). Slots N at (4, 10), 11 m from the dock D's cell (5, 0), and F at (0, 20), 25 m from it;
    F2 at (1, 20). Chargers at the cells given, by default (5, 1), a metre from the dock; more docks are E, ...
    No diagonal move exists."""
    area = np.zeros((6, W), bool)
    area[5, :] = True
    area[:5, [10, 20]] = True
    regions = np.where(area, CROSS_AISLE, BLOCKED_REGION)
    regions[:5, 10], regions[:5, 20] = 0, 1
    slots = [(4, 10), (0, 20), (1, 20)]
    pick = np.array([r * W + c for r, c in slots])
    grid = Layout(name="corridor", cell_size=1.0, origin=np.zeros(2), cells=np.where(area, AREA, 0).astype(np.uint8),
                  task_ids=["N", "F", "F2"], aisle_names=["A", "B"], task_aisle=np.array([0, 1, 1]),
                  task_xy=np.zeros((3, 2)), pick=pick,
                  dist=dijkstra(move_graph(area, 1.0), directed=False, indices=pick).astype(np.float32),
                  dock_ids=["DEFG"[d] for d in range(len(docks))], dock_xy=np.zeros((len(docks), 2)),
                  map_shape=area.shape, resolution=1.0)
    cells = [r * W + c for r, c in chargers]
    grid = dataclasses.replace(grid, task_xy=grid.cell_centres(pick),
                               dock_xy=grid.cell_centres([r * W + c for r, c in docks]),
                               charger_ids=[f"C{i + 1}" for i in range(len(cells))],
                               charger_xy=grid.cell_centres(cells).reshape(-1, 2))
    return plan_of(grid, regions, reach=0.5)


def settings_of(hours=0.1, vehicles=1, battery=True, **simulate) -> Settings:
    """Batteries on: 1% of a full battery per metre, empty or loaded, no lift drain, a 0.1 reserve, 1% a second
    on a charger; no arrivals but the tasks a test puts down at 0 s; scenes every 0.25 s (so that the loop
    looks at 0 s)."""
    cfg = dataclasses.replace(load_settings(PAPER_LAYOUT).simulate, hours=hours, vehicles=vehicles,
                              **{"battery": battery, "task_rate_per_hour": 1e-6, "traffic_rule": "none",
                                 "scene_seconds": 0.25, **simulate})
    return dataclasses.replace(Settings(), reach=0.5, simulate=cfg,
                               battery=Battery(drain_per_m_empty=0.01, drain_per_m_loaded=0.01, drain_per_lift=0.0,
                                               reserve=0.1, charge_per_s=0.01))


def run(plan, settings, policy, starts, tasks, battery=None, due=None, priority=None):
    """A shift of `policy` from vehicles on `starts` ((row, col) each) with `tasks` (slot ids) pending at 0 s:
    (trace, summary). `battery`: each vehicle's state of charge at 0 s; `due`, `priority`: per task."""
    cfg = settings.simulate
    rule = fleet.hierarchy(plan, cfg, settings)
    f = fleet.Fleet(plan, cfg, fleet.make_policy(plan.grid, policy, rule=rule), 0, lambda snap: None, rule)
    f.cell = [r * W + c for r, c in starts]
    f.with_attrs = True                                              # the state carries the attributes set here
    if battery is not None:
        f.energy.level = list(battery)
    for k, tid in enumerate(tasks):
        f.slot_busy[:] = True
        f.slot_busy[plan.grid.task_ids.index(tid)] = False          # the one slot free: the arrival takes it
        f.arrive(0.0)
        f.trace.due[k] = math.inf if due is None else due[k]
        f.trace.priority[k] = 0 if priority is None else priority[k]
    f.slot_busy[:] = False
    for k, tid in enumerate(tasks):
        f.slot_busy[plan.grid.task_ids.index(tid)] = True
    tr = f.run()
    return tr, {**summarise(tr, cfg), **order_figures(tr, cfg), **battery_figures(tr, cfg)}


# ---------------------------------------------------------------- today's shifts, bit for bit


def test_defaults_leave_todays_shifts_as_they_were(paper_plan):
    """The new settings default to off, and with them off the rule and battery sections decide nothing: a
    pinned shift (tests/fixtures/sim_pinned.json) comes out the same under settings whose rule and battery are
    far from the defaults, and its new figures say so (no due task, no battery)."""
    cfg = load_settings(PAPER_LAYOUT).simulate
    assert (cfg.priority_share, cfg.urgent_share, cfg.dock_shares, cfg.battery) == (0.0, 0.0, {}, False)
    kept = json.loads((PAPER_LAYOUT.parents[1] / "tests/fixtures/sim_pinned.json").read_text())
    cfg = dataclasses.replace(cfg, hours=1.0, task_rate_per_hour=240.0, vehicles=4, scene_seconds=0.0)
    odd = dataclasses.replace(load_settings(PAPER_LAYOUT), battery=Battery(reserve=0.9, drain_per_m_empty=0.5),
                              rule=dataclasses.replace(Settings().rule, order=["priority", "path"]))
    for policy in ("oracle", "std"):
        summary = fleet.shift(paper_plan, cfg, policy, 3, settings=odd)
        want = kept[f"paper_two_aisle/slowdown/{policy}"]
        assert {k: summary[k] for k in want} == want, policy
        assert summary["late_share"] is None and summary["stranded"] is None and summary["charging_s"] is None
    assert orders_words(cfg) == ""


# ---------------------------------------------------------------- batteries, by hand

def test_battery_blind_std_strands_and_the_oracle_charges_first():
    """One vehicle on the dock's cell with 0.30 left; task F is 25 m away, so it needs 0.25 there, 0.25 back and
    0.01 from the dock to the charger: 0.51. std (and openTCS, above its reserve) takes it: 0.05 is left at the
    slot (12.5 s), the pick ends at 42.5 s, and 5 m with the pallet (3.33 s at 1.5 m/s) empties it: stranded
    at 45.83 s, the pallet never dropped. The oracle finds F infeasible and charges: 1 m to C1 (0.5 s), 0.29 to
    1.0 at 1% a second (71 s), then F: 24 m (12 s), pick, 25 m back (16.67 s), drop: dropped at 150.17 s."""
    plan = corridor()
    settings = settings_of()
    for policy in ("std", "opentcs"):
        tr, s = run(plan, settings, policy, [(5, 0)], ["F"], battery=[0.30])
        assert tr.stranded[0] == pytest.approx(12.5 + 30 + 5 / 1.5, abs=1e-6), policy
        assert tr.picked[0] == pytest.approx(42.5) and math.isnan(tr.dropped[0])
        assert tr.end_phase == [fleet.STRANDED] and tr.battery_end == [0.0]
        assert (s["stranded"], s["stranded_tasks"], s["charges"], s["charging_s"]) == (1, 1, 0, 0.0)
        assert s["utilisation"] == pytest.approx(tr.stranded[0] / 360, abs=1e-4)    # stranded is not busy
    tr, s = run(plan, settings, "oracle", [(5, 0)], ["F"], battery=[0.30])
    assert tr.charges == [[0, 0, 0.0, pytest.approx(0.5), pytest.approx(0.5), pytest.approx(71.5)]]
    assert tr.reached[0] == pytest.approx(83.5) and tr.dropped[0] == pytest.approx(83.5 + 30 + 25 / 1.5 + 20)
    assert s["stranded"] == 0 and s["pallets_per_hour"] == 10.0
    assert s["charging_s"] == pytest.approx(71.0) and s["charging_share"] == pytest.approx(71.0 / 360, abs=1e-6)
    assert s["to_charger_s"] == pytest.approx(0.5) and s["charger_wait_s"] == 0.0
    assert tr.battery_end[0] == pytest.approx(1.0 - 0.49)                   # 24 m empty + 25 m loaded


def test_a_full_charger_queues_and_the_charge_stops_at_charge_to():
    """Two vehicles with 0.30, either side of the one charger, both find the far tasks infeasible: vehicle 0
    plugs in at 0.5 s and charges 71 s; vehicle 1 arrives at 0.5 s too, waits 71 s and charges 71 s. With
    charge_to 0.8 each charges 51 s, and with two places at the charger nobody waits."""
    plan = corridor()
    tr, s = run(plan, settings_of(vehicles=2), "oracle", [(5, 0), (5, 2)], ["F", "F2"], battery=[0.30, 0.30])
    assert [c[:2] for c in tr.charges] == [[0, 0], [1, 0]]
    assert tr.charges[1][4] == pytest.approx(71.5) and tr.charges[1][5] == pytest.approx(142.5)
    assert s["charger_wait_s"] == pytest.approx(71.0) and s["charging_s"] == pytest.approx(142.0)
    tr, s = run(plan, settings_of(vehicles=2, charge_to=0.8, vehicles_per_charger=2), "oracle",
                [(5, 0), (5, 2)], ["F", "F2"], battery=[0.30, 0.30])
    assert s["charger_wait_s"] == 0.0 and s["charging_s"] == pytest.approx(2 * 51.0)
    assert [c[5] for c in tr.charges] == [pytest.approx(51.5)] * 2 and s["stranded"] == 0


def test_with_charge_resume_a_charging_vehicle_leaves_for_a_task_once_it_can_finish_it():
    """simulate.charge_resume (openTCS's "sufficiently recharged"): the oracle's vehicle of the test above plugs in
    at 0.5 s with 0.29; at 0.7, 41 s later, it is asked again, takes F (from the charger 0.50, and the 0.1 reserve)
    and leaves: 24 m to F, the pick, 25 m back, the drop, and 0.21 left. With 0.5, below what F needs, the rule
    keeps it charging until it can finish F (0.60, 31 s after it plugged in)."""
    plan = corridor()
    tr, s = run(plan, settings_of(charge_resume=0.7), "oracle", [(5, 0)], ["F"], battery=[0.30])
    assert tr.charges == [[0, 0, 0.0, pytest.approx(0.5), pytest.approx(0.5), pytest.approx(41.5)]]
    assert tr.dropped[0] == pytest.approx(41.5 + 12 + 30 + 25 / 1.5 + 20)
    assert tr.battery_end[0] == pytest.approx(0.7 - 0.49) and s["charging_s"] == pytest.approx(41.0)
    tr, s = run(plan, settings_of(charge_resume=0.5), "oracle", [(5, 0)], ["F"], battery=[0.30])
    assert len(tr.charges) == 1 and 31.5 - 1e-6 <= tr.charges[0][5] <= 32.0 + 1e-6
    assert tr.battery_end[0] >= 0.60 - 0.49 - 1e-9 and s["stranded"] == 0


def test_a_vehicle_that_cannot_finish_even_when_full_rests_until_the_next_arrival():
    """charge_to 0.4 leaves the oracle's vehicle below what F needs (0.51 + the 0.1 reserve): it charges once
    to 0.4, is sent again, does not go (it is at charge_to already) and idles; the shift still ends."""
    tr, s = run(corridor(), settings_of(charge_to=0.4), "oracle", [(5, 0)], ["F"], battery=[0.30])
    assert len(tr.charges) == 1 and tr.battery_end == [pytest.approx(0.4)] and tr.end_phase == [fleet.IDLE]
    assert np.isnan(tr.assigned[0]) and s["tasks"]["pending_at_end"] == 1


def test_battery_needs_chargers_and_a_named_dock_must_exist():
    plan = corridor(chargers=())
    with pytest.raises(LayoutError, match="'simulate.battery' is true but tasks.yaml lists no chargers"):
        run(plan, settings_of(), "oracle", [(5, 0)], ["F"])
    with pytest.raises(LayoutError, match=r"'simulate.dock_shares' names dock 'D9'; expected a dock id of "
                                          r"tasks.yaml \(D\)"):
        run(plan, settings_of(battery=False, dock_shares={"D9": 0.5}), "oracle", [(5, 0)], ["F"])
    with pytest.raises(LayoutError, match="charger C1 lies in aisle B; traffic_rule aisle_exclusive expects"):
        run(corridor(chargers=((2, 20),)), settings_of(traffic_rule="aisle_exclusive"), "oracle", [(5, 0)], ["F"])


def test_bad_orders_and_battery_settings_are_refused_in_one_line():
    for bad, words in (({"due_window_s": [900.0, 300.0]}, "expected [low, high] with low <= high"),
                       ({"dock_shares": {"D1": 0.7, "D2": 0.5}}, "its shares sum to 1.2; expected at most 1"),
                       ({"urgent_share": 1.5}, "expected a number in [0, 1]"),
                       ({"battery_start": [0.2]}, "expected a list of 2 numbers in [0, 1]"),
                       ({"battery": "yes"}, "expected true or false"),
                       ({"vehicles_per_charger": 0}, "expected a positive integer")):
        with pytest.raises(LayoutError) as exc:
            load_settings(PAPER_LAYOUT, {"simulate": bad})
        line = str(exc.value)
        assert "\n" not in line and f"'simulate.{next(iter(bad))}'" in line and words in line, line


# ---------------------------------------------------------------- orders

def test_late_tasks_and_the_wait_of_high_priority_ones_by_hand():
    """F (25 m) is due at 20 s; N (11 m, priority class 1) has no due time. The oracle takes F first (at risk:
    slack 20 - 12.5 s < 120 s) and reaches it at 12.5 s, on time; then N at 84.67 s. std takes the nearest, N
    (reached at 5.5 s), then F at 75.33 s: 55.33 s late. In a 70 s shift F is never reached by std: late, by
    50 s (counted to the end of the shift)."""
    plan, settings = corridor(), settings_of(hours=100 / 3600, battery=False)
    kw = dict(due=[math.inf, 20.0], priority=[1, 0])
    tr, s = run(plan, settings, "oracle", [(5, 0)], ["N", "F"], **kw)
    assert tr.reached == [pytest.approx(12.5 + 30 + 25 / 1.5 + 20 + 5.5), pytest.approx(12.5)]
    assert (s["late_share"], s["late_mean_min"], s["late_share_high"]) == (0.0, None, None)
    assert s["wait_mean_high_s"] == pytest.approx(84.6667, abs=1e-3)
    tr, s = run(plan, settings, "std", [(5, 0)], ["N", "F"], **kw)
    assert tr.reached == [pytest.approx(5.5), pytest.approx(5.5 + 30 + 11 / 1.5 + 20 + 12.5)]
    assert s["late_share"] == 1.0 and s["late_mean_min"] == pytest.approx((75.3333 - 20) / 60, abs=1e-4)
    assert s["wait_mean_high_s"] == 5.5
    assert s["by_priority"]["0"] == {"tasks": 1, "due": 1, "late": 1, "late_share": 1.0,
                                     "late_mean_min": pytest.approx(0.9222, abs=1e-4), "wait_mean_s": pytest.approx(75.3333, abs=1e-4)}
    _, s = run(plan, settings_of(hours=70 / 3600, battery=False), "std", [(5, 0)], ["N", "F"], **kw)
    assert s["late_share"] == 1.0 and s["late_mean_min"] == pytest.approx(50 / 60, abs=1e-4)
    _, s = run(plan, settings_of(hours=15 / 3600, battery=False), "std", [(5, 0)], ["N", "F"], **kw)
    assert s["late_share"] is None and s["by_priority"]["0"]["due"] == 0    # due after the end: not judged


def test_a_task_names_its_dock():
    """Two docks: D (5, 0), 25 m from F's pick, and E (5, 19), 6 m from it. By default a loaded vehicle drives to
    the nearer, E (dropped at 12.5 + 30 + 6 / 1.5 + 20 s); with dock_shares {D: 1} every task names D."""
    plan = corridor(docks=((5, 0), (5, 19)))
    for shares, carried in (({}, 6), ({"D": 1.0}, 25)):
        tr, _ = run(plan, settings_of(battery=False, dock_shares=shares), "std", [(5, 0)], ["F"])
        assert tr.dock == [0 if shares else -1] and tr.dropped[0] == pytest.approx(62.5 + carried / 1.5)


def test_the_same_orders_under_every_policy(paper_plan):
    """Common random numbers: the n-th arrival carries the same class and due window under every policy, and
    switching orders and batteries on moves no arrival (their streams are spawned after today's)."""
    grid = paper_plan.grid
    plan = dataclasses.replace(paper_plan, grid=dataclasses.replace(grid, charger_ids=["C1"],
                                                                    charger_xy=np.array([[0.6, 1.8]])))
    base = dataclasses.replace(load_settings(PAPER_LAYOUT).simulate, hours=0.5, vehicles=4, task_rate_per_hour=60.0,
                               scene_seconds=0.0)
    on = dataclasses.replace(base, urgent_share=0.3, priority_share=0.3, battery=True, battery_start=[0.05, 0.3])
    settings = dataclasses.replace(load_settings(PAPER_LAYOUT), battery=Battery(
        drain_per_m_empty=0.001, drain_per_m_loaded=0.0015, drain_per_lift=0.002))      # 20x the defaults
    traces = {}
    for policy in ("std", "oracle", "opentcs", "random"):
        rule = fleet.hierarchy(plan, on, settings)
        traces[policy] = fleet.Fleet(plan, on, fleet.make_policy(grid, policy, rule=rule), 4, None, rule).run()
    plain = fleet.Fleet(plan, base, fleet.make_policy(grid, "std"), 4).run()
    assert plain.lost_arrivals == 0 and set(plain.priority) == {0} and set(plain.due) == {math.inf}
    for policy, tr in traces.items():
        assert tr.arrived == plain.arrived and tr.priority == traces["std"].priority, policy
        assert np.allclose(np.array(tr.due) - tr.arrived, np.array(traces["std"].due) - traces["std"].arrived)
    assert 0.05 < np.mean(traces["std"].priority) < 0.6 and 0.05 < np.isfinite(traces["std"].due).mean() < 0.6
    lo, hi = on.due_window_s
    window = (np.array(traces["std"].due) - traces["std"].arrived)[np.isfinite(traces["std"].due)]
    assert (window >= lo).all() and (window <= hi).all()
    # The battery-aware policies charge and the blind ones strand (from 0.05-0.3, about 0.06 a task).
    figures = {p: battery_figures(tr, on) for p, tr in traces.items()}
    assert figures["oracle"]["charges"] > 0 and figures["opentcs"]["charges"] > 0 and figures["std"]["charges"] == 0
    assert figures["std"]["stranded"] > figures["oracle"]["stranded"]


def test_the_compare_table_shows_the_new_columns_only_when_a_shift_has_them():
    row = {"seed": 0, **{k: 1.0 for k, _, _ in stats.METRICS}}
    off = {"std": [{**row, **{k: None for k in stats.OPTIONAL}}]}
    assert "| late |" not in stats.compare_table(off) and "| stranded |" not in stats.compare_table(off)
    assert stats.compare_table({"std": [row]}).splitlines()[0].endswith(
        "| late | min late | late class 1 | wait class 1 s | stranded | charging s | charging share |")


def test_cli_compare_with_orders_and_batteries(tmp_path, capsys):
    """`simulate --compare` with urgent tasks and batteries on a copy of paper_two_aisle with two chargers:
    opentcs is among the policies, and the table has the late, stranded and charging columns."""
    import shutil

    from pipeline.__main__ import main
    layout = tmp_path / "layouts" / PAPER_LAYOUT.name
    shutil.copytree(PAPER_LAYOUT, layout)
    with open(layout / "tasks.yaml", "a") as f:
        f.write("chargers:\n  - {id: C1, x: 0.6, y: 1.8}\n  - {id: C2, x: 11.4, y: 1.8}\n")
    with open(layout / "layout.yaml", "a") as f:
        f.write("simulate: {battery_start: [0.02, 0.2]}\nbattery: {drain_per_m_empty: 0.001, drain_per_m_loaded: 0.0015}\n")
    art = tmp_path / "artifacts"
    ingest.run(layout, art)
    segment.run(layout, art)
    code = main(["--artifacts", str(art), "simulate", str(layout), "--compare", "--seeds", "2", "--hours", "0.25",
                 "--vehicles", "6", "--rate", "200", "--urgent-share", "0.3", "--priority-share", "0.3",
                 "--battery", "on", "--ray", "off"])
    assert code == 0, capsys.readouterr().err
    md = (art / PAPER_LAYOUT.name / "sim" / "compare.md").read_text()
    assert "30% class 1, 30% due in 300-900 s, batteries from 0.02-0.2, charged to 1" in md
    def cells(line):
        return [c.strip() for c in line.strip().strip("|").split("|")]
    head = cells(md.splitlines()[2])
    rows = {cells(line)[0]: dict(zip(head, cells(line))) for line in md.splitlines()
            if line.startswith("| ") and " | 2 | " in line and "−" not in line}
    assert set(rows) == {"std", "oracle", "opentcs", "random"}
    for column in ("late", "min late", "late class 1", "wait class 1 s", "stranded", "charging s", "charging share"):
        assert column in head, column
    assert rows["std"]["charging s"].startswith("0 ") and not rows["oracle"]["charging s"].startswith("0 ")
    assert "With orders or batteries" in md
