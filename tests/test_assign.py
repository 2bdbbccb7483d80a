"""POST /v1/assign (serve/assign.py, issue 38): one assignment per vehicle from the fleet planner's matching, the
paper's rule when one vehicle asks, a joint matching no worse than vehicle-order greedy, reassignment of a
vehicle driving empty (and none within its hold), the /assignments log, and every refusal naming its field."""
from __future__ import annotations

import dataclasses
import json
import shutil

import jsonschema
import numpy as np
import pytest
from fastapi.testclient import TestClient
from hypothesis import given, settings as hsettings, strategies as st

from conftest import REPO
from pipeline.audit import SCHEMA_DIR, log_pattern, read_log
from pipeline.config import load_settings
from pipeline.core.policy import choose, requests_of
from pipeline.serve.app import create_app
from pipeline.serve.assign import AssignRequest, matched

ASSIGNMENT = json.loads((SCHEMA_DIR / "pipeline.Assignment.json").read_text())


@pytest.fixture(scope="module")
def served(paper, tmp_path_factory):
    """(client, grid, settings, log folder): the service on the `paper` fixture's layout with the committed
    promoted model."""
    layout, artifacts = paper
    root = tmp_path_factory.mktemp("assign")
    art = shutil.copytree(artifacts, root / "artifacts")
    shutil.copytree(REPO / "artifacts" / layout.name / "promoted", art / layout.name / "promoted")
    logs = root / "logs"
    with TestClient(create_app(layout, art, log_dir=logs)) as client:
        yield client, client.app.state.grid, load_settings(layout), logs


def centre(grid, task: str, settings) -> dict:
    """A position on the pick cell of `task` (metres, map frame)."""
    xy = grid.cell_centres(np.array([grid.pick[grid.task_ids.index(task)]]))[0]
    return {"x": float(xy[0]), "y": float(xy[1])}


def spot(grid, rng) -> dict:
    """A random position on the drivable floor: an operating-area cell's centre."""
    xy = grid.cell_centres(np.array([rng.choice(grid.area_cells)]))[0]
    return {"x": float(xy[0]), "y": float(xy[1])}


def test_every_vehicle_gets_its_own_task_and_the_request_is_logged(served):
    client, grid, s, logs = served
    before = client.get("/v1/health").json()["decisions_served"]
    body = {"vehicles": [{"id": "F1", "x": 3.0, "y": 10.0}, {"id": "F2", "x": 9.0, "y": 20.0},
                         {"id": "F3", "x": 1.8, "y": 4.2}],
            "pending": ["T001", "T040", "T060", "T007"], "destinations": ["T002"]}
    answer = client.post("/v1/assign", json=body)
    assert answer.status_code == 200, answer.text
    got = answer.json()
    tasks = [a["task"] for a in got["assignments"]]
    assert [a["vehicle"] for a in got["assignments"]] == ["F1", "F2", "F3"]
    assert len(set(tasks)) == 3 and set(tasks) <= set(body["pending"])
    assert got["unassigned"] == [t for t in body["pending"] if t not in tasks] and got["reassigned"] == []
    aisle = {t: grid.aisle_names[grid.task_aisle[grid.task_ids.index(t)]] for t in tasks + body["destinations"]}
    for a in got["assignments"]:
        going = [t for t in tasks + body["destinations"] if aisle[t] == a["aisle"]]
        assert a["aisle"] == aisle[a["task"]] and a["tisa"] == len(going)
        assert a["path_m"] > 0
    assert client.get("/v1/health").json()["decisions_served"] == before + 3
    client.app.state.decision_log.close()          # the open file, complete; the next request opens another
    logged = [m for f in sorted(logs.glob(log_pattern())) for m in read_log(f)["messages"].get("/assignments", [])]
    assert logged[-1]["assignments"] == got["assignments"] and logged[-1]["request"]["pending"] == body["pending"]
    jsonschema.validate(logged[-1], ASSIGNMENT)


def test_a_lone_vehicle_is_assigned_as_the_papers_rule_chooses(served):
    """One free vehicle, fleet_aisle_s above every path time: the rule's choice (fewest heading, then nearest),
    ties aside (the same aisle count and path metres)."""
    client, grid, s, _ = served
    rng = np.random.default_rng(3)
    for _ in range(20):
        ids = [str(t) for t in rng.choice(grid.task_ids, size=int(rng.integers(2, 8)) + 3, replace=False)]
        state = {"vehicle": spot(grid, rng),
                 "pending": ids[3:], "destinations": ids[:3]}
        req, _ = requests_of([state], grid, s.reach)
        rule = int(choose(grid, req, "oracle")[0])
        got = client.post("/v1/assign", json={"vehicles": [{"id": "F1", **state["vehicle"]}],
                                              "pending": ids[3:], "destinations": ids[:3]}).json()
        task = grid.task_ids.index(got["assignments"][0]["task"])
        count = req.counts[0, grid.task_aisle]
        assert (count[task], grid.dist[task, req.vehicle[0]]) == (count[rule], grid.dist[rule, req.vehicle[0]])


@hsettings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 6))
def test_the_matching_drives_no_further_than_vehicle_order_greedy(served, seed, n):
    """With the aisle term off, the matching's metres in all are at most those of the vehicles taking the
    nearest pending task one after the other, in request order."""
    _, grid, s, _ = served
    rng = np.random.default_rng(seed)
    pending = [str(t) for t in rng.choice(grid.task_ids, size=n + int(rng.integers(0, 4)), replace=False)]
    req = AssignRequest(vehicles=[{"id": f"F{i}", **spot(grid, rng)} for i in range(n)], pending=pending)
    cells, _ = grid.snap(np.array([(v.x, v.y) for v in req.vehicles]), s.reach)
    slot_of = {t: i for i, t in enumerate(grid.task_ids)}
    got = matched(grid, dataclasses.replace(s.simulate, fleet_aisle_s=0.0), req, cells, slot_of)
    left, greedy = [slot_of[t] for t in pending], 0.0
    for c in cells:
        d = [float(grid.dist[k, int(c)]) for k in left]
        greedy += min(d)
        left.pop(int(np.argmin(d)))
    assert sum(a["path_m"] for a in got["assignments"]) <= greedy + 1e-3 * n


def test_a_vehicle_driving_empty_loses_its_task_to_a_nearer_one_unless_it_is_held(served):
    """F2 drives to T001 from T060 (21.9 m); F1 stands at T001's pick, T059 is 1.2 m from F2. With a hysteresis
    of 2 s the matching gives T001 to F1 and F2 takes T059; with F2's task changed 1 s ago F2 keeps T001, and
    with the layout's 30 s (more than any path on this floor saves) too."""
    client, grid, s, _ = served
    body = {"vehicles": [{"id": "F1", **centre(grid, "T001", s)}, {"id": "F2", **centre(grid, "T060", s),
                                                                   "task": "T001"}], "pending": ["T059"]}
    slot_of = {t: i for i, t in enumerate(grid.task_ids)}

    def asked(held_s, hysteresis_s):
        req = AssignRequest.model_validate({**body, "vehicles": [body["vehicles"][0],
                                                                 {**body["vehicles"][1], "held_s": held_s}]})
        cells, _ = grid.snap(np.array([(v.x, v.y) for v in req.vehicles]), s.reach)
        return matched(grid, dataclasses.replace(s.simulate, fleet_hysteresis_s=hysteresis_s), req, cells, slot_of)

    got = asked(None, 2.0)
    assert [a["task"] for a in got["assignments"]] == ["T001", "T059"]
    assert got["reassigned"] == [{"vehicle": "F2", "from": "T001", "to": "T059"}]
    assert asked(2.0, 2.0)["reassigned"] == got["reassigned"]
    for held_s in (1.0, 0.0):
        got = asked(held_s, 2.0)
        assert [a["task"] for a in got["assignments"]] == ["T059", "T001"] and got["reassigned"] == []
    assert s.simulate.fleet_hysteresis_s > 11.0                  # T001 -> T059 and T060 -> T001 at 2 m/s: 21 s
    got = client.post("/v1/assign", json=body).json()
    assert [a["task"] for a in got["assignments"]] == ["T059", "T001"] and got["reassigned"] == []


def test_more_vehicles_than_tasks_leaves_the_rest_without_one(served):
    client, grid, s, _ = served
    got = client.post("/v1/assign", json={"vehicles": [{"id": f"F{i}", "x": 3.0, "y": 4.0 + i} for i in range(3)],
                                          "pending": ["T010"]}).json()
    assert sorted(a["task"] or "" for a in got["assignments"]) == ["", "", "T010"] and got["unassigned"] == []


def test_with_park_the_vehicles_left_free_are_sent_where_the_simulator_parks_them(served, paper):
    """`park`: once no task is left, the vehicles without one get the parking cells the simulator's fleet_park gives
    free vehicles one after the other (core.parking), outside the aisles; demand pulls them toward its slots; off
    (the layout's default), nothing is parked and the answer is as before."""
    from pipeline.artifacts.npz import load_regions
    from pipeline.core.attributes import Hierarchy
    from pipeline.core.parking import layout_parking, placements
    client, grid, s, _ = served
    vehicles = [{"id": f"F{i}", "x": 3.0, "y": 4.0 + i} for i in range(3)]
    plain = client.post("/v1/assign", json={"vehicles": vehicles, "pending": ["T010"]}).json()
    assert all("park" not in a for a in plain["assignments"])
    got = client.post("/v1/assign", json={"vehicles": vehicles, "pending": ["T010"], "park": True}).json()
    parked = [a for a in got["assignments"] if a["task"] is None]
    assert len(parked) == 2 and all("park" in a for a in parked) and "park" not in next(
        a for a in got["assignments"] if a["task"] == "T010")
    layout, artifacts = paper
    cand, d_cand = layout_parking(grid, load_regions(artifacts / layout.name), Hierarchy(grid, s).dock_cells)
    want = [int(cand[j]) for j in placements(np.ones(len(grid.task_ids)), np.full(len(grid.task_ids), np.inf), d_cand, 2)]
    w = grid.shape[1]
    assert [a["park"]["cell"][0] * w + a["park"]["cell"][1] for a in parked] == want
    regions = load_regions(artifacts / layout.name).ravel()
    assert all(regions[c] < 0 for c in want)                               # outside the aisles
    # a heavy demand at one slot pulls the first vehicle to the candidate nearest it
    slot = grid.task_ids.index("T030")
    pulled = client.post("/v1/assign", json={"vehicles": vehicles[:1], "park": True, "demand": {"T030": 1e6}}).json()
    cell = pulled["assignments"][0]["park"]["cell"]
    assert cell[0] * w + cell[1] == int(cand[np.argmin(d_cand[slot])])
    # the log's message validates against the schema, the parking cell in it
    logs = served[3]
    client.app.state.decision_log.close()
    logged = [m for f in sorted(logs.glob(log_pattern())) for m in read_log(f)["messages"].get("/assignments", [])]
    jsonschema.validate(logged[-1], ASSIGNMENT)
    assert logged[-1]["request"]["park"] is True and logged[-1]["assignments"][0]["park"]["cell"] == cell


V = {"id": "F1", "x": 3.0, "y": 10.0}


@pytest.mark.parametrize("body, field, words", [
    ({"vehicles": [], "pending": ["T001"]}, "body.vehicles", "at least 1"),
    ({"vehicles": [V], "pending": ["T999"]}, "body.pending[0]", "unknown task 'T999'"),
    ({"vehicles": [V, {**V, "task": "T002"}], "pending": ["T001"]}, "body.vehicles[1].id", "twice"),
    ({"vehicles": [V, {"id": "F2", "x": 3.0, "y": 9.0, "task": "T001"}], "pending": ["T001"]},
     "body.vehicles[1].task", "also body.pending[0]"),
    ({"vehicles": [V], "pending": ["T001"], "destinations": ["T001"]}, "body.destinations[0]", "also"),
    ({"vehicles": [{**V, "battery": 0.3}], "pending": ["T001"]}, "body.vehicles[0].battery", "/v1/dispatch"),
    ({"vehicles": [V], "pending": [{"id": "T001", "priority": 1}]}, "body.pending[0]", "/v1/dispatch"),
    ({"vehicles": [{**V, "x": 500.0}], "pending": ["T001"]}, "body.vehicles[0]", "operating area"),
    ({"vehicles": [{**V, "held_s": -1}], "pending": ["T001"]}, "body.vehicles[0].held_s", "greater than"),
    ({"vehicles": [V], "pending": ["T001"], "fleet": 2}, "body.fleet", "Extra inputs"),
    ({"vehicles": [V], "pending": ["T001"], "demand": {"T999": 1.0}}, "body.demand.T999", "unknown task"),
    ({"vehicles": [V], "pending": ["T001"], "demand": {"T001": -1.0}}, "body.demand.T001", "greater than"),
    ([V], "body", "expected an assignment request object"),
])
def test_a_bad_request_is_refused_naming_its_field_and_logs_nothing(served, body, field, words):
    client, *_ = served
    log = client.app.state.decision_log
    written, refused = log.written, client.get("/v1/health").json()["requests_refused"]
    answer = client.post("/v1/assign", json=body)
    assert answer.status_code == 422, answer.text
    detail = answer.json()["detail"]
    assert detail[0]["field"] == field and words in detail[0]["message"], detail
    assert log.written == written and client.get("/v1/health").json()["requests_refused"] == refused + 1


def test_a_body_that_is_not_json_says_what_the_call_expects(served):
    client, *_ = served
    answer = client.post("/v1/assign", content=b"{not json", headers={"content-type": "application/json"})
    assert answer.status_code == 422
    assert "expected an assignment request object" in answer.json()["detail"][0]["message"]
