"""Priorities, due times, docks and batteries (core.attributes, docs/attributes.md): a state without them is
decided exactly as before; with them, the hierarchy against a plain per-state reading of it (with its own path
search to the chargers), hand-built states with known answers, the baselines, the contract's errors, the model
deciding within what the upper levels leave, and chargers in tasks.yaml and layout.npz."""
from __future__ import annotations

import dataclasses
import io
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import draw_paper_layout, grid_dijkstra
from pipeline.artifacts.npz import load_layout, save_layout
from pipeline.config import LayoutError, Scenario, Settings
from pipeline.core.attributes import Attributes, Hierarchy, charger_of
from pipeline.core.grid import AREA, layout_digest
from pipeline.core.oracle import aisle_counts
from pipeline.core.policy import Requests, StateError, choose, decision_messages, requests_of
from pipeline.core.states import draw

CHARGERS = {"C1": (0.6, 1.8), "C2": (11.4, 19.8)}     # paper_two_aisle's lower-left and upper-right corners


@pytest.fixture(scope="module")
def grid(paper_grid):
    """paper_two_aisle with two chargers (its dock D1 at (6.0, 1.8))."""
    return dataclasses.replace(paper_grid, charger_ids=list(CHARGERS), charger_xy=np.array(list(CHARGERS.values())))


def drawn(grid, n=3000, pending=5, seed=0):
    """(States drawn as scenarios draw them, the same states as Requests without attributes)."""
    s = draw(grid, Scenario("s", 4, pending, 1, 1), n, seed, "test")
    counts = aisle_counts(grid.task_aisle, s.dest, len(grid.aisle_names))
    return s, Requests(s.vehicle, s.pending, np.full(n, pending), counts, s.dest.tolist())


def random_attrs(n, p, seed, n_docks=1):
    rng = np.random.default_rng(seed)
    return Attributes(rng.integers(0, 3, (n, p)) * (rng.random((n, p)) < 0.4),
                      np.where(rng.random((n, p)) < 0.3, rng.uniform(-30, 400, (n, p)), np.inf),
                      np.where(rng.random((n, p)) < 0.5, rng.integers(0, n_docks, (n, p)), -1),
                      np.where(rng.random(n) < 0.7, rng.uniform(0.05, 0.25, n), np.nan))


# ---------------------------------------------------------------- without attributes: as before

def test_default_attributes_decide_exactly_as_the_papers_rule(grid):
    for pending in (1, 3, 5, 20):
        s, req = drawn(grid, pending=pending)
        assert req.attrs is None and (choose(grid, req, "oracle") == s.oracle).all()
        assert (choose(grid, req, "std") == s.std).all() and (choose(grid, req, "opentcs") == s.std).all()
        req.attrs = Attributes.plain(len(s), pending)       # every attribute given, at its default
        rule = Hierarchy(grid)
        assert (choose(grid, req, "oracle", rule=rule) == s.oracle).all()
        assert (choose(grid, req, "std", rule=rule) == s.std).all()
        assert (choose(grid, req, "opentcs", rule=rule) == s.std).all()


def test_contract_states_without_attributes_carry_none(grid):
    plain = [{"vehicle": {"x": 3.0, "y": 10.0}, "pending": ["T001", "T040"], "destinations": ["T002"]}]
    assert requests_of(plain, grid, 1.3)[0].attrs is None
    ids_only = [{**plain[0], "pending": [{"id": "T001"}, "T040"]}]
    assert requests_of(ids_only, grid, 1.3)[0].attrs is None     # an object of its id alone says nothing more
    with_one = [{**plain[0], "pending": [{"id": "T001", "priority": 0}, "T040"]}]
    req = requests_of(with_one, grid, 1.3)[0]
    assert req.attrs is not None and choose(grid, req, "oracle") == choose(grid, requests_of(plain, grid, 1.3)[0], "oracle")


# ---------------------------------------------------------------- the hierarchy, state by state

def plain_rule(grid, req, i, settings, charger_dist):
    """The hierarchy for state i read plainly: a loop over its tasks, the charger distances from a path search
    of their own (charger_dist[c][cell])."""
    b, r, a = settings.battery, settings.rule, req.attrs
    v, n = int(req.vehicle[i]), int(req.n_pending[i])
    dock_cells = grid.snap(grid.dock_xy, settings.reach)[0]
    home = [min(charger_dist[c][d] for c in range(len(charger_dist))) for d in dock_cells]
    best, best_key = None, None
    for j in range(n):
        s = int(req.pending[i, j])
        to_pick = float(grid.dist[s, v])
        if not math.isnan(a.battery[i]):
            legs = [float(grid.dist[s, d]) for d in dock_cells]
            d = int(a.dock[i, j]) if a.dock[i, j] >= 0 else int(np.argmin(legs))
            need = b.drain_per_m_empty * (to_pick + home[d]) + b.drain_per_m_loaded * legs[d] + 2 * b.drain_per_lift
            if a.battery[i] - need < b.reserve:
                continue
        due = float(a.due_s[i, j])
        at_risk = math.isfinite(due) and due - to_pick / settings.simulate.speed_empty < r.at_risk_s
        key = {"due": round(due * 1e3) if at_risk else math.inf, "priority": -int(a.priority[i, j]),
               "traffic": int(req.counts[i, grid.task_aisle[s]]), "path": round(to_pick * 1e6)}
        k = tuple(key[lv] for lv in r.order) + (s,)
        if best_key is None or k < best_key:
            best, best_key = s, k
    if best is None:
        return -1 - int(np.argmin([charger_dist[c][v] for c in range(len(charger_dist))]))
    return best


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1), order=st.permutations(["due", "priority", "traffic", "path"]),
       at_risk=st.sampled_from([0.0, 60.0, 300.0]))
def test_the_hierarchy_matches_a_plain_reading_of_it(grid, seed, order, at_risk):
    cfg = Settings(reach=1.3)
    cfg = dataclasses.replace(cfg, rule=dataclasses.replace(cfg.rule, order=order, at_risk_s=at_risk))
    s, req = drawn(grid, n=40, pending=6, seed=seed % 1000)
    req.attrs = random_attrs(40, 6, seed)
    area = grid.cells == AREA
    cells = grid.snap(grid.charger_xy, cfg.reach)[0]
    charger_dist = [grid_dijkstra(area, grid.cell_size, int(c)) for c in cells]
    got = choose(grid, req, "oracle", rule=Hierarchy(grid, cfg))
    assert got.tolist() == [plain_rule(grid, req, i, cfg, charger_dist) for i in range(40)]


def one_state(grid, pending, vehicle=(1.8, 4.2), destinations=(), battery=None):
    state = {"vehicle": {"x": vehicle[0], "y": vehicle[1], **({"battery": battery} if battery is not None else {})},
             "pending": pending, "destinations": list(destinations)}
    return requests_of([state], grid, 1.3)[0]


def answer(grid, req, policy="oracle", rule=None):
    c = int(choose(grid, req, policy, rule=rule)[0])
    return grid.task_ids[c] if c >= 0 else ("charge", grid.charger_ids[-1 - c])


def test_known_answers(grid):
    # The vehicle at (1.8, 4.2) stands at T001 in A1; T040 lies in A2, farther.
    assert answer(grid, one_state(grid, ["T001", "T040"])) == "T001"
    # A task due soon (at risk) goes first, however far; one due late enough is not at risk and waits its turn.
    assert answer(grid, one_state(grid, ["T001", {"id": "T040", "due_in_s": 90}])) == "T040"
    assert answer(grid, one_state(grid, ["T001", {"id": "T040", "due_in_s": 900}])) == "T001"
    # Of two tasks at risk, the earliest due.
    assert answer(grid, one_state(grid, [{"id": "T001", "due_in_s": 100}, {"id": "T040", "due_in_s": 50}])) == "T040"
    # A higher class beats the aisle's traffic and the path.
    assert answer(grid, one_state(grid, ["T001", {"id": "T040", "priority": 2}])) == "T040"
    assert answer(grid, one_state(grid, [{"id": "T001", "priority": 3}, {"id": "T040", "priority": 2}])) == "T001"
    # The paper's rule within a class: two vehicles head to A1, so A2's task.
    assert answer(grid, one_state(grid, ["T001", "T040"], destinations=["T002", "T003"])) == "T040"
    # A full battery changes nothing; an empty one sends the vehicle to the nearest charger (C1, lower left).
    assert answer(grid, one_state(grid, ["T001", "T040"], battery=1.0)) == "T001"
    assert answer(grid, one_state(grid, ["T001", "T040"], battery=0.05)) == ("charge", "C1")
    assert answer(grid, one_state(grid, ["T001"], vehicle=(10.2, 19.8), battery=0.0)) == ("charge", "C2")


def test_a_battery_that_cannot_finish_the_near_task_takes_the_one_it_can(grid):
    rule = Hierarchy(grid)
    # The battery is set between what the two tasks need (to the pick, the loaded leg to the dock, back to a
    # charger), so only the one needing less is feasible, and the rule takes it.
    req = one_state(grid, [{"id": "T001", "dock": "D1"}, "T040"], battery=1.0)
    assert rule.feasible(req).all()
    a, b = req.attrs, rule.battery
    legs = rule.pick_dock[req.pending[0]][:, 0]
    home = rule.charger_field[:, rule.dock_cells].min(0)[0]
    needs = b.drain_per_m_empty * (rule.path_m(req)[0] + home) + b.drain_per_m_loaded * legs + 2 * b.drain_per_lift
    a.battery[0] = b.reserve + (needs.min() + needs.max()) / 2
    feasible = rule.feasible(req)[0]
    assert feasible.tolist() == (needs <= needs.min()).tolist() and feasible.sum() == 1
    assert int(choose(grid, req, "oracle", rule=rule)[0]) == int(req.pending[0, np.argmin(needs)])
    # std is blind to batteries: it still takes the nearest.
    assert answer(grid, req, "std", rule) == answer(grid, one_state(grid, ["T001", "T040"]), "std")


def test_the_opentcs_baseline_orders_by_deadline_then_routing_cost_and_charges_only_below_the_reserve(grid):
    rule = Hierarchy(grid)
    # BY_DEADLINE: a task with a deadline before one without, even when it is not at risk.
    req = one_state(grid, ["T001", {"id": "T040", "due_in_s": 900}])
    assert answer(grid, req, "opentcs", rule) == "T040" and answer(grid, req, "oracle", rule) == "T001"
    # No priority in openTCS: the class is not read; no traffic term: the aisle's other vehicles are not read.
    assert answer(grid, one_state(grid, ["T001", {"id": "T040", "priority": 2}]), "opentcs", rule) == "T001"
    assert answer(grid, one_state(grid, ["T001", "T040"], destinations=["T002", "T003"]), "opentcs", rule) == "T001"
    # Energy: above the reserve it takes a task it may not finish; below it, it goes to charge.
    low = rule.battery.reserve + 0.001
    assert answer(grid, one_state(grid, ["T064"], battery=low), "opentcs", rule) == "T064"
    assert answer(grid, one_state(grid, ["T064"], battery=low), "oracle", rule) == ("charge", "C1")
    assert answer(grid, one_state(grid, ["T064"], battery=low - 0.002), "opentcs", rule) == ("charge", "C1")


# ---------------------------------------------------------------- the contract

BAD = {
    "priority a bool": ({"id": "T001", "priority": True}, "pending[0].priority", "integer class"),
    "priority a float": ({"id": "T001", "priority": 1.5}, "pending[0].priority", "integer class"),
    "due a string": ({"id": "T001", "due_in_s": "soon"}, "pending[0].due_in_s", "seconds"),
    "due infinite": ({"id": "T001", "due_in_s": float("inf")}, "pending[0].due_in_s", "seconds"),
    "unknown dock": ({"id": "T001", "dock": "D9"}, "pending[0].dock", "dock id"),
    "unknown key": ({"id": "T001", "deadline": 3}, "pending[0].deadline", "unknown key"),
    "no id": ({"priority": 1}, "pending[0].id", "task id"),
    "a number": (7, "pending[0]", "task id or an object"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_a_bad_attribute_is_refused_naming_its_field(grid, case):
    entry, field, words = BAD[case]
    with pytest.raises(StateError) as exc:
        requests_of([{"vehicle": {"x": 3.0, "y": 10.0}, "pending": [entry, "T040"]}], grid, 1.3)
    assert exc.value.field == field and words in str(exc.value) and "expected" in str(exc.value)


def test_a_bad_battery_is_refused(grid, paper_grid):
    for value in (1.5, -0.1, "full", True):
        with pytest.raises(StateError, match="'vehicle.battery' is .*expected a state of charge from 0 to 1"):
            one_state(grid, ["T001"], battery=value)
    with pytest.raises(StateError, match="tasks.yaml lists no chargers"):
        one_state(paper_grid, ["T001"], battery=0.5)


def test_decision_messages_carry_the_attributes_and_the_charge(grid):
    req = one_state(grid, [{"id": "T001", "priority": 1, "due_in_s": 30.5, "dock": "D1"}, "T040"], battery=0.02)
    chosen = choose(grid, req, "oracle")
    assert charger_of(chosen).tolist() == [0]
    (m,) = decision_messages(grid, req, chosen, np.ones(1), ["sha"], 0.1)
    assert m["charge"] == "C1" and "task" not in m and "tisa" not in m
    assert m["state"]["vehicle"]["battery"] == 0.02
    assert m["state"]["pending"] == [{"id": "T001", "priority": 1, "due_in_s": 30.5, "dock": "D1"}, "T040"]
    again = requests_of([m["state"]], grid, 1.3)[0]            # what retraining reads back
    for f in ("priority", "due_s", "dock", "battery"):
        assert np.array_equal(getattr(again.attrs, f), getattr(req.attrs, f))


# ---------------------------------------------------------------- the model, within what the upper levels leave

def test_a_model_without_the_attribute_head_decides_within_the_upper_levels(grid, paper):
    """The committed paper_two_aisle model without its attribute head (the network it was before it gained one:
    only the head trained) on states with attributes: a charge or a lone task left needs no network; the rest it
    decides among the tasks the upper levels leave, as the extended rule does."""
    from pipeline.artifacts.policy import load_policy
    from conftest import REPO
    layout, artifacts = paper                     # segment.npz is not committed: the fixture's, for the regions
    model = load_policy(artifacts / layout.name, grid, REPO / "artifacts" / "paper_two_aisle" / "promoted")
    model.export_one = False
    for net in model.nets.values():
        net.attribute_head = None
    rule = Hierarchy(grid)
    s, req = drawn(grid, n=2000, pending=5, seed=3)
    req.attrs = random_attrs(2000, 5, 7)
    chosen, confidence = model.decide(grid, req, rule)
    oracle = choose(grid, req, "oracle", rule=rule)
    keep, charge = rule.candidates(req)
    assert ((chosen < 0) == (charge >= 0)).all() and (chosen[chosen < 0] == oracle[chosen < 0]).all()
    tasks = chosen >= 0
    inside = np.array([c in req.pending[i][keep[i]] for i, c in enumerate(chosen) if c >= 0])
    assert inside.all()
    assert (confidence[keep.sum(1) == 1] == 1.0).all()
    agreement = (chosen[tasks] == oracle[tasks]).mean()
    assert agreement >= 0.995, agreement


# ---------------------------------------------------------------- chargers in tasks.yaml and layout.npz

def test_chargers_in_tasks_yaml_through_ingest_and_dispatch(tmp_path, paper_grid, cli):
    from pipeline.serve import dispatch
    layout = draw_paper_layout(tmp_path / "paper_two_aisle")
    tasks = layout / "tasks.yaml"
    tasks.write_text(tasks.read_text() + "chargers:\n  - {id: C1, x: 0.6, y: 1.8}\n")
    states = tmp_path / "states.jsonl"
    states.write_text(json.dumps({"vehicle": {"x": 1.8, "y": 4.2, "battery": 0.01}, "pending": ["T001"]}) + "\n"
                      + json.dumps({"vehicle": {"x": 1.8, "y": 4.2}, "pending": ["T001", {"id": "T040", "priority": 1}]})
                      + "\n")
    out = dispatch.run(layout, "oracle", states, tmp_path / "art", out=io.StringIO())
    assert out[0] == {"charge": "C1", "vehicle_cell": out[0]["vehicle_cell"]} and out[1]["task"] == "T040"
    grid = load_layout(tmp_path / "art" / layout.name / "layout.npz")
    assert grid.charger_ids == ["C1"] and np.allclose(grid.charger_xy, [[0.6, 1.8]])
    # Chargers leave the digest as it was (a model fits the layout as before); without them layout.npz is
    # what it was before chargers existed.
    assert layout_digest(grid) == layout_digest(paper_grid)
    save_layout(paper_grid, tmp_path / "plain.npz")
    with np.load(tmp_path / "plain.npz") as z:
        assert "charger_ids" not in z
    tasks.write_text(tasks.read_text() + "  - {id: C1, x: 1.0, y: 1.0}\n")
    with pytest.raises(LayoutError, match="duplicate charger id C1"):
        dispatch.run(layout, "oracle", states, tmp_path / "art2", out=io.StringIO())


def test_accuracy_by_attribute_class_on_the_committed_model(paper, paper_grid):
    """evaluate's figures by class: each class's states counted as core.attributes.classes marks them (a layout
    without chargers scored with its dock as one), the accuracy the share equal to the extended rule's."""
    from conftest import REPO
    from pipeline.artifacts.models import load_model
    from pipeline.artifacts.npz import load_regions
    from pipeline.core.metrics import accuracy_by_class
    from pipeline.core.states import frame_of
    layout, artifacts = paper                     # segment.npz is not committed: the fixture's, for the regions
    frame = frame_of(paper_grid)
    net = load_model(REPO / "artifacts" / "paper_two_aisle" / "promoted" / "model-s2.pt", paper_grid,
                     load_regions(artifacts / layout.name), frame)[0]
    cfg = Settings()
    cfg = dataclasses.replace(cfg, mix=dataclasses.replace(cfg.mix, states=600))
    from pipeline.core.attrhead import reads_attributes
    assert reads_attributes(net)                  # the committed model reads them (docs/attributes.md, "The network")
    got = accuracy_by_class(net, paper_grid, frame, Scenario("s2", 4, 5, 1, 1), cfg)
    assert set(got) == {"any", "at_risk", "mixed_priority", "low_battery"}
    assert got["any"]["states"] == 600 and all(0 < v["states"] < 600 for k, v in got.items() if k != "any")
    assert all(v["network_states"] <= v["states"] for v in got.values())
    assert got["any"]["network_states"] > 100 and got["any"]["network_accuracy"] >= 0.99
    assert all(v["accuracy"] >= 0.99 for v in got.values())


def test_retraining_reads_a_logged_state_as_the_network_decided_it(grid):
    """A decision log's states with attributes become retrain's pool narrowed by the upper levels: the paper's
    rule on a pooled state (its label) is the extended rule's choice; a charge decision is left out."""
    from pipeline.core.dagger import oracle_labels, pools_from_decisions
    rule = Hierarchy(grid)
    s, req = drawn(grid, n=300, pending=6, seed=5)
    req.attrs = random_attrs(300, 6, 11)
    chosen = choose(grid, req, "oracle", rule=rule)
    messages = decision_messages(grid, req, chosen, np.ones(300), [""] * 300, 0.0)
    pool, _ = pools_from_decisions("a log", messages, grid, 1.3, 0, rule)
    tasks = chosen >= 0
    assert len(pool) == tasks.sum() and 0 < tasks.sum() < 300
    label, _ = oracle_labels(grid, pool)
    assert (label == chosen[tasks]).all()
    keep, _ = rule.candidates(req)
    assert ((pool.pending >= 0).sum(1) == keep[tasks].sum(1)).all()      # only what the upper levels left
