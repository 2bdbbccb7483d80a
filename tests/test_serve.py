"""Decisions and the service: ModelPolicy.decide's confidence, the /decisions records of dispatch, serve and
simulate, a fresh clone's dispatch and service with the committed model (layout.npz and segment.npz rebuilt,
never retrained), the HTTP contract and its refusals, the model swap, the rotating decision log, and a short
load test (no timing asserted)."""
from __future__ import annotations

import dataclasses
import json
import shutil
import threading
import time

import jsonschema
import numpy as np
import pytest
import torch
from fastapi.testclient import TestClient

from conftest import REPO
from pipeline.tools import bench
from pipeline.__main__ import main
from pipeline.artifacts import load_layout, load_regions, save_layout
from pipeline.artifacts.promotion import promote, read_card
from pipeline.artifacts.policy import ensure_derived
from pipeline.audit import SCHEMA_DIR, log_pattern, read_log, sha256_file
from pipeline.config import LayoutError, load_settings
from pipeline.core.grid import build_layout
from pipeline.core.policy import ModelPolicy, Requests, requests_of
from pipeline.core.states import frame_of
from pipeline.serve.app import create_app
from pipeline.sim import fleet
from pipeline.sim.plan import plan_of
from pipeline.sim.run import load_promoted

NAME = "paper_two_aisle"
DECISION = json.loads((SCHEMA_DIR / "pipeline.Decision.json").read_text())
GOOD = {"vehicle": {"x": 3.0, "y": 10.0}, "pending": ["T001", "T040", "T060"], "destinations": ["T002", "T003"]}
STATES = [GOOD, {"vehicle": {"x": 9.0, "y": 20.0}, "pending": ["T007"]},
          {"vehicle": {"x": 1.8, "y": 4.2}, "pending": ["T017", "T001", "T049", "T033", "T050"],
           "destinations": ["T018", "T034", "T035"]}]


def fresh_clone(root):
    """(layout dir, artifacts root) as a fresh clone has them: the layout folder and the committed promoted
    model, no layout.npz or segment.npz."""
    layout = root / "layouts" / NAME
    shutil.copytree(REPO / "layouts" / NAME, layout)
    shutil.copytree(REPO / "artifacts" / NAME / "promoted", root / "artifacts" / NAME / "promoted")
    return layout, root / "artifacts"


@pytest.fixture(scope="module")
def clone(tmp_path_factory):
    """A fresh clone whose derived artifacts were rebuilt once (tests copy its artifacts to change them)."""
    layout, artifacts = fresh_clone(tmp_path_factory.mktemp("clone"))
    assert ensure_derived(layout, artifacts / NAME, load_settings(layout)) == ["layout.npz", "segment.npz"]
    return layout, artifacts


def own_artifacts(clone, tmp_path):
    layout, artifacts = clone
    shutil.copytree(artifacts / NAME, tmp_path / "art" / NAME, ignore=shutil.ignore_patterns("logs"))
    return layout, tmp_path / "art"


def decisions_in(folder):
    out = []
    for f in sorted(folder.glob(log_pattern())):
        out += read_log(f)["messages"].get("/decisions", [])
    return out


# ---------------------------------------------------------------- confidence

class Fixed(torch.nn.Module):
    """Scores 0, 1, 2, ... per slot, whatever the state."""

    def __init__(self, n_slots):
        super().__init__()
        self.n = n_slots

    def forward(self, x):
        return torch.arange(self.n, dtype=torch.float32).expand(x.shape[0], self.n)


def test_confidence_is_the_softmax_margin_of_the_two_best_pending(clone):
    layout, artifacts = clone
    grid = load_layout(artifacts / NAME / "layout.npz")
    policy = ModelPolicy({3: Fixed(len(grid.task_ids))}, frame_of(grid))
    req = Requests(np.array([grid.pick[0]] * 3), np.array([[0, 5, 9], [4, 4, 4], [2, 3, 2]]), np.array([3, 1, 2]),
                   np.zeros((3, len(grid.aisle_names)), np.int64), [[], [1], []])
    chosen, confidence = policy.decide(grid, req)
    assert chosen.tolist() == [9, 4, 3] and policy.choose(grid, req).tolist() == chosen.tolist()
    p = np.exp([0, 5, 9]) / np.exp([0, 5, 9]).sum()
    assert confidence[0] == pytest.approx(p[2] - p[1])
    assert confidence[1] == 1.0                                          # one task pending
    assert confidence[2] == pytest.approx(np.tanh(0.5))                  # e/(1+e) - 1/(1+e)


# ---------------------------------------------------------------- a fresh clone, dispatch and inspect

def test_fresh_clone_dispatches_the_committed_model(tmp_path, capsys):
    layout, artifacts = fresh_clone(tmp_path)
    states = tmp_path / "states.jsonl"
    states.write_text("".join(json.dumps(s) + "\n" for s in STATES))
    assert main(["--artifacts", str(artifacts), "dispatch", str(layout), "--policy", "model",
                 "--states", str(states)]) == 0
    out = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [o["task"] for o in out] == ["T040", "T007", "T001"]             # the oracle's answers
    assert out[1]["confidence"] == 1.0 and all(0 <= o["confidence"] <= 1 for o in out)
    art = artifacts / NAME
    card = read_card(art / "promoted")
    # Rebuilt, not retrained: the layout.npz ingest writes for this folder, the weights untouched. (The card's
    # layout_npz_sha256 is of the float32 table it was evaluated with; the compact table's bytes differ, and
    # its labels do not: tests/test_grid_table.py.)
    ingest = tmp_path / "ingest.npz"
    save_layout(build_layout(layout, load_settings(layout))[0], ingest)
    assert sha256_file(art / "layout.npz") == sha256_file(ingest) and (art / "segment.npz").is_file()
    assert all(sha256_file(art / "promoted" / name) == sha for name, sha in card["weights"].items())
    assert not (art / "train").exists()
    (log,) = (art / "logs").glob(log_pattern("dispatch"))
    decisions = read_log(log)["messages"]["/decisions"]
    assert [d["task"] for d in decisions] == [o["task"] for o in out]
    for d, s in zip(decisions, STATES):
        jsonschema.validate(d, DECISION)
        assert d["state"] == {"destinations": [], **s} and d["source"] == "dispatch" and d["latency_ms"] > 0
    assert [d["model_sha256"] for d in decisions] == [card["weights"][f"model-{s}.pt"] for s in ("s1", "s1", "s2")]

    assert main(["--artifacts", str(artifacts), "inspect", str(log), "--layout", str(layout)]) == 0
    report = capsys.readouterr().out
    assert "decisions:     3" in report and "[0.9, 1.0]" in report and "oracle agreement: 3 / 3 (100.00%)" in report


def test_derived_artifacts_are_refused_for_changed_layout_inputs(tmp_path, capsys):
    layout, artifacts = fresh_clone(tmp_path)
    with open(layout / "tasks.yaml", "a") as f:
        f.write("# edited\n")
    with pytest.raises(LayoutError, match="tasks.yaml differ"):
        ensure_derived(layout, artifacts / NAME, load_settings(layout))
    assert not (artifacts / NAME / "layout.npz").exists()


# ---------------------------------------------------------------- the simulator's decisions

def test_simulator_decision_sink_changes_nothing(clone):
    layout, artifacts = clone
    art = artifacts / NAME
    settings = load_settings(layout)
    plan = plan_of(load_layout(art / "layout.npz"), load_regions(art), settings.reach)
    model = load_promoted(art, plan)
    cfg = dataclasses.replace(settings.simulate, hours=0.5, task_rate_per_hour=240.0, scene_seconds=0.0)
    sink = []
    plain = fleet.shift(plan, cfg, "model", 3, model)
    logged = fleet.shift(plan, cfg, "model", 3, model, on_decision=sink.append)
    assert {**plain, "wall_s": 0} == {**logged, "wall_s": 0}
    assert len(sink) == plain["dispatches"] > 20
    assert all(d["source"] == "simulate" and d["task"] in d["state"]["pending"] for d in sink)
    jsonschema.validate(sink[0], DECISION)


# ---------------------------------------------------------------- the service

@pytest.fixture(scope="module")
def service(clone, tmp_path_factory):
    layout, artifacts = clone
    logs = tmp_path_factory.mktemp("servelogs")
    with TestClient(create_app(layout, artifacts, log_dir=logs)) as client:
        yield client, logs


BAD = {   # body -> (field, fragment of the message)
    "not a state": (5, "body", "expected a state object or a list"),
    "empty list": ([], "body", "expected 1 to"),
    "no vehicle": ({"pending": ["T001"]}, "body.vehicle", "Field required"),
    "vehicle y a string": ({**GOOD, "vehicle": {"x": 1.0, "y": "2"}}, "body.vehicle.y", "valid number"),
    "pending not a list": ([GOOD, GOOD, {**GOOD, "pending": "T001"}], "body[2].pending", "valid list"),
    "unknown key": ({**GOOD, "priority": 3}, "body.priority", "Extra inputs"),
    "unknown task": ([GOOD, {**GOOD, "pending": ["T001", "T999"]}], "body[1].pending", "unknown task T999"),
    "unknown destination": ({**GOOD, "destinations": ["X1"]}, "body.destinations", "unknown task X1"),
    "empty pending": ([GOOD, {**GOOD, "pending": []}], "body[1].pending", "'pending' is empty"),
    "task twice": ({**GOOD, "pending": ["T001", "T001"]}, "body.pending", "twice"),
    "vehicle far off": ({**GOOD, "vehicle": {"x": 100.0, "y": 100.0}}, "body.vehicle", "more than 1.3 m"),
    "bad state past the first check slice": ([GOOD] * 290 + [{**GOOD, "vehicle": {"x": 1.0, "y": "2"}}] + [GOOD] * 9,
                                             "body[290].vehicle.y", "valid number"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_requests_name_the_field_and_the_service_lives_on(service, case):
    client, _ = service
    body, field, fragment = BAD[case]
    r = client.post("/v1/dispatch", json=body)
    assert r.status_code == 422, r.text
    (err,) = r.json()["detail"]
    assert err["field"] == field and fragment in err["message"], err
    assert client.post("/v1/dispatch", json=GOOD).json()["task"] == "T040"


def test_invalid_json_is_refused(service):
    client, _ = service
    r = client.post("/v1/dispatch", content=b'{"vehicle": ', headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json()["detail"][0]["field"] == "body"
    assert "not valid JSON" in r.json()["detail"][0]["message"]


def test_dispatch_health_model(service, clone):
    client, logs = service
    card = read_card(clone[1] / NAME / "promoted")
    r = client.post("/v1/dispatch", json=GOOD)
    one = r.json()
    assert {"task", "aisle", "tisa", "confidence", "model_sha256", "latency_ms"} <= set(one)
    assert 0 < bench.swap.server_ms(r) < 60_000                       # Server-Timing: app;dur=<ms>
    assert one["model_sha256"] == card["weights"]["model-s1.pt"] and (one["task"], one["aisle"], one["tisa"]) == ("T040", "A2", 1)
    many = client.post("/v1/dispatch", json=STATES).json()
    assert [m["task"] for m in many] == ["T040", "T007", "T001"] and many[1]["confidence"] == 1.0
    health = client.get("/v1/health").json()
    assert health["status"] == "ok" and health["model_sha256"] == card["weights"] and health["model_error"] is None
    assert health["decisions_served"] == health["decisions_logged"] >= 4 and health["uptime_s"] > 0
    assert client.get("/v1/model").json() == card


def test_a_batch_is_answered_as_its_states_one_by_one(service, clone):
    """A batch runs on the exported graph with a batch axis, its passes on threads side by side; every answer
    is the one the same state gets alone (the one-state graph) and the one the eager network gives."""
    client, _ = service
    layout, artifacts = clone
    settings = load_settings(layout)
    states = bench.load.contract_states(load_layout(artifacts / NAME / "layout.npz"), settings, 300)
    batch = client.post("/v1/dispatch", json=states).json()
    alone = [client.post("/v1/dispatch", json=s).json() for s in states[:40]]
    assert [b["task"] for b in batch[:40]] == [a["task"] for a in alone]
    policy = client.app.state.watch.get().policy
    assert policy.batch_threads >= 1 and policy.for_batches
    eager = ModelPolicy(policy.nets, policy.frame)
    eager.export_one = False
    grid = client.app.state.grid
    req, _ = requests_of(states, grid, settings.reach)
    assert [grid.task_ids[c] for c in eager.choose(grid, req)] == [b["task"] for b in batch]


def wait_for(condition, seconds=60.0):
    """Poll `condition` until it holds (the model watch runs in its own thread); False after `seconds`."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.02)
    return False


def promote_s2_for_both(art, tmp_path, card, tag="old"):
    """gate.promote's folder swap with s2's network for both scenarios: a 3-pending state is then decided
    by s2's weights."""
    shutil.copytree(art / "promoted", tmp_path / tag)
    promote(art, {"s1": tmp_path / tag / "model-s2.pt", "s2": tmp_path / tag / "model-s2.pt"},
            {k: v for k, v in card.items() if k != "weights"})


def test_a_new_model_is_swapped_in_and_a_bad_one_is_not(clone, tmp_path):
    layout, artifacts = own_artifacts(clone, tmp_path)
    art = artifacts / NAME
    app = create_app(layout, artifacts, log_dir=tmp_path / "logs", check_seconds=0)
    with TestClient(app) as client:
        card = read_card(art / "promoted")
        first = client.post("/v1/dispatch", json=GOOD).json()
        held = app.state.watch.get()                        # what a request in flight holds
        promote_s2_for_both(art, tmp_path, card)
        assert wait_for(lambda: client.get("/v1/health").json()["model_reloads"] == 1)
        second = client.post("/v1/dispatch", json=GOOD).json()
        assert first["model_sha256"] == card["weights"]["model-s1.pt"]
        assert second["model_sha256"] == card["weights"]["model-s2.pt"] and second["task"] == "T040"
        assert held.policy.weights_sha256[3] == card["weights"]["model-s1.pt"]     # the old object is intact
        assert client.get("/v1/health").json()["status"] == "ok"

        # A card whose weights do not match: the model in use stays, /v1/health says why.
        bad = read_card(art / "promoted")
        bad["weights"]["model-s1.pt"] = "0" * 64
        (art / "promoted" / "card.json").write_text(json.dumps(bad))
        assert wait_for(lambda: client.get("/v1/health").json()["status"] == "degraded")
        third = client.post("/v1/dispatch", json=GOOD).json()
        assert third["model_sha256"] == second["model_sha256"]
        health = client.get("/v1/health").json()
        assert "SHA-256" in health["model_error"] and health["model_reloads"] == 1


def test_requests_keep_the_old_model_while_the_new_one_loads(clone, tmp_path, monkeypatch):
    """The load (check, export, warm) runs in the watch's thread: requests answer at once with the old model
    meanwhile, and a load that a later promotion overtook is dropped, never swapped in."""
    from pipeline.serve import service
    layout, artifacts = own_artifacts(clone, tmp_path)
    art = artifacts / NAME
    loading, release, real_load_policy = threading.Event(), threading.Event(), service.load_policy

    def slow_load_policy(*args):                                 # after the load has read the card's stamp
        loading.set()
        assert release.wait(60)
        return real_load_policy(*args)
    app = create_app(layout, artifacts, log_dir=tmp_path / "logs", check_seconds=0)
    monkeypatch.setattr(service, "load_policy", slow_load_policy)
    with TestClient(app) as client:
        card = read_card(art / "promoted")
        promote_s2_for_both(art, tmp_path, card)
        assert loading.wait(60)                                  # the watch is loading the new model ...
        during = client.post("/v1/dispatch", json=GOOD).json()   # ... and a request is answered meanwhile
        assert during["model_sha256"] == card["weights"]["model-s1.pt"]
        # Promoted again (the first card back, as a rollback would) before the load ends.
        promote(art, {n: tmp_path / "old" / f"model-{n}.pt" for n in ("s1", "s2")},
                {k: v for k, v in card.items() if k != "weights"})
        release.set()
        watch = app.state.watch
        assert wait_for(lambda: watch.dropped == 1 and watch.reloads == 1)
        after = client.post("/v1/dispatch", json=GOOD).json()
        assert after["model_sha256"] == card["weights"]["model-s1.pt"]      # never s2's overtaken model
        assert watch.current.stamp == service.card_stamp(art / "promoted")


def test_decision_log_rotates_into_complete_files(clone, tmp_path, capsys):
    layout, artifacts = clone
    logs = tmp_path / "logs"
    with TestClient(create_app(layout, artifacts, log_dir=logs, rotate_decisions=3)) as client:
        for _ in range(2):
            assert client.post("/v1/dispatch", json=STATES).status_code == 200
        assert client.post("/v1/dispatch", json=GOOD).status_code == 200
        files = sorted(logs.glob(log_pattern("serve")))
        assert len(files) == 3 and all(read_log(f)["complete"] for f in files[:2])
    summaries = [read_log(f) for f in files]
    assert all(s["complete"] for s in summaries)                         # the last one closed at shutdown
    assert [s["topics"]["/decisions"] for s in summaries] == [3, 3, 1]
    assert [d["task"] for d in decisions_in(logs)] == ["T040", "T007", "T001"] * 2 + ["T040"]
    assert main(["inspect", str(files[0])]) == 0 and "decisions:     3" in capsys.readouterr().out


def test_no_promoted_model_is_refused_at_start(clone, tmp_path):
    layout, artifacts = own_artifacts(clone, tmp_path)
    shutil.rmtree(artifacts / NAME / "promoted")
    with pytest.raises(LayoutError, match="card.json: not found"):
        create_app(layout, artifacts)


# ---------------------------------------------------------------- the load test, briefly

@pytest.mark.slow
@pytest.mark.exports_ahead
def test_short_load_test_answers_and_logs_everything():
    # The promotion under 20 requests/s, not make bench-serve's 100: its ONNX exports (made ahead, as gate's
    # are) run in this process, beside the client threads, and at 100 a loaded 2-core machine took minutes over them.
    f = bench.serve_load(seconds=2.0, rate=10.0, clients=2, bursts=2, batch=4, full_batch=64, swap_seconds=4.0,
                         swap_rate=20.0)
    assert f["errors"] == 0 and f["requests"] > 0 and f["server_p99_ms"] > 0
    swap = f["promotion"]
    assert swap["failed"] == 0 and swap["to_first_new_s"] is not None and swap["old_after_new"] == 0
    assert f["logged"] == f["answered"] == f["served"] == f["requests"] + 2 * 4 + 3 * 64 + swap["requests"]
    assert f["log_files"] == f["log_files_complete"] >= 1
