"""Retrain (DAgger): selection by confidence, logs read and bad logs refused, a failed gate leaves the
promoted model byte-identical, a passing round promotes with the card's retrain fields, and a run killed
with SIGKILL continues."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO, files_under
from pipeline.audit import AuditLog, log_pattern, read_log, sha256_file
from pipeline.core.dagger import Pool, oracle_labels, select

# Tiny budgets: one short roll-out shift per round, a few hundred states, one or two epochs.
TINY_RETRAIN = {"budget": 300, "replay": 300, "rollout_rates": [240.0], "rollout_fleets": [4], "rollout_seeds": 1,
                "rollout_hours": 0.5, "heldout_seeds": 1, "fine_tune_epochs": 1, "lr": 0.003}


def with_retrain(root: Path, extra: str = "") -> Path:
    """The tiny layout with TINY_RETRAIN's retrain section, `extra` ("key: value, ...") over it."""
    import yaml
    layout = root / "layouts" / "tiny"
    settings = {**TINY_RETRAIN, **(yaml.safe_load("{" + extra + "}") or {})}
    with open(layout / "layout.yaml", "a") as f:
        f.write(f"retrain: {json.dumps(settings)}\n")           # JSON is YAML's flow style
    return layout


def test_selection_by_confidence_keeps_the_least_confident():
    conf = np.random.default_rng(0).random(1000)
    rng = np.random.default_rng(1)
    picked = select(conf, 100, "confidence", 0.0, rng)
    assert sorted(picked) == sorted(np.argsort(conf)[:100])
    mixed = select(conf, 100, "confidence", 0.2, rng)
    assert len(set(mixed)) == 100 and set(np.argsort(conf)[:80]) <= set(mixed)
    assert conf[mixed].max() > conf[np.argsort(conf)[:100]].max()     # the random fifth reaches past the 100 lowest
    uniform = select(conf, 100, "random", 0.2, rng)
    assert len(set(uniform)) == 100 and conf[uniform].mean() > 0.3
    assert list(select(conf[:50], 100, "confidence", 0.1, rng)) == list(range(50))   # fewer than the budget: all


def test_oracle_labels_of_states_of_any_size(paper_grid):
    from pipeline.core.oracle import oracle_order
    from pipeline.core.states import draw
    from pipeline.config import Scenario
    a = draw(paper_grid, Scenario("a", 4, 3), 50, 0, "test")
    b = draw(paper_grid, Scenario("b", 2, 6), 50, 0, "test")
    pool = Pool(np.concatenate([a.vehicle, b.vehicle]),
                np.full((100, 6), -1), np.full((100, 3), -1),
                np.zeros(100, np.int64))
    pool.pending[:50, :3], pool.pending[50:] = a.pending, b.pending
    pool.dest[:50], pool.dest[50:, :1] = a.dest, b.dest
    y, order = oracle_labels(paper_grid, pool)
    assert list(y) == list(a.oracle) + list(b.oracle)
    want = oracle_order(paper_grid.dist, paper_grid.task_aisle, len(paper_grid.aisle_names), a.vehicle, a.pending, a.dest)
    assert (order[:50, :3] == want).all() and (order[:50, 3:] == want[:, 2:3]).all()


def per_rank_labels(grid, pool: Pool) -> tuple[np.ndarray, np.ndarray]:
    """The oracle's order taken as retrain once did: one pass of core.oracle.oracle_from_counts per rank,
    the chosen slot removed each time, padded with the last real slot (the reference for oracle_labels)."""
    from pipeline.core.oracle import oracle_from_counts
    counts, n_pend = pool.counts(len(grid.aisle_names), grid.task_aisle), (pool.pending >= 0).sum(1)
    order = np.empty_like(pool.pending)
    for p in np.unique(n_pend):
        rows = np.flatnonzero(n_pend == p)
        rest = pool.pending[rows, :p]
        for k in range(p):
            order[rows, k] = oracle_from_counts(grid.dist, grid.task_aisle, counts[rows], pool.vehicle[rows], rest)
            if k + 1 < p:
                rest = rest[rest != order[rows, k:k + 1]].reshape(len(rows), p - k - 1)
        order[rows, p:] = order[rows, p - 1:p]
    return order[:, 0].copy(), order


def test_oracle_labels_equal_one_pass_per_rank_on_random_states(paper_grid):
    # core.oracle's one sort by (key, slot) against taking the best one rank at a time, on pools that mix
    # pending counts and fleets (exact ties included: the paper grid's mirrored aisles hold many), and the
    # tie groups Mixed keeps against the rule's keys along that order.
    from pipeline.core.dagger import Mixed, concat, pool_of_states
    from pipeline.core.oracle import key_groups, rule_keys
    from pipeline.core.states import draw, frame_of
    from pipeline.config import Scenario
    rng = np.random.default_rng(5)
    for trial in range(4):
        sizes = [(int(v), int(p)) for v, p in zip(rng.integers(1, 9, 5), rng.integers(1, 12, 5))]
        pools = [pool_of_states(draw(paper_grid, Scenario(f"r{trial}-{i}", v, p), 40, trial, "test"), i)
                 for i, (v, p) in enumerate(sizes)]
        pool = concat(pools).take(rng.permutation(200))
        y, order = oracle_labels(paper_grid, pool)
        want_y, want = per_rank_labels(paper_grid, pool)
        assert np.array_equal(y, want_y) and np.array_equal(order, want)
        counts = pool.counts(len(paper_grid.aisle_names), paper_grid.task_aisle)
        ties = key_groups(rule_keys(paper_grid.dist, paper_grid.task_aisle, counts, pool.vehicle, want))
        mixed = Mixed(paper_grid, frame_of(paper_grid), pool, depth=12)
        assert np.array_equal(mixed.ties.numpy(), ties[:, :12]) and np.array_equal(mixed.order.numpy(), want[:, :12])


def test_replay_over_the_training_mixes(paper_grid):
    # A layout trained on fresh states from the mixes replays states from every pair of them (its own
    # stream, another draw each round); without over_mixes, the scenario's own training states.
    from dataclasses import replace
    from pipeline.config import Scenario, Settings, Train
    from pipeline.core.dagger import replay_pool
    settings = Settings()
    settings = replace(settings, train=replace(Train(), pending_mix=[3, 40], fleet_mix=[2, 8]),
                       retrain=replace(settings.retrain, replay=100))
    sc = Scenario("s2", 4, 5, 200, 10)
    pool = replay_pool(paper_grid, sc, settings, 1, over_mixes=True)
    n_pending, n_dest = (pool.pending >= 0).sum(1), (pool.dest >= 0).sum(1)
    assert len(pool) == 100 and (pool.source == -1).all()
    assert set(zip(n_pending.tolist(), n_dest.tolist())) == {(3, 1), (3, 7), (40, 1), (40, 7)}
    again, other = (replay_pool(paper_grid, sc, settings, k, over_mixes=True) for k in (1, 2))
    assert np.array_equal(again.pending, pool.pending) and not np.array_equal(other.pending, pool.pending)
    plain = replay_pool(paper_grid, sc, settings, 1)
    assert ((plain.pending >= 0).sum(1) == 5).all() and len(plain) == 100


def retrain_cli(cli, root: Path, *args):
    os.chdir(root)
    return cli("retrain", "layouts/tiny", *args)


def kept_after_retrain(root: Path, cli, settings: str, said: str):
    """A retrain with `settings` in layout.yaml's retrain section: it exits 0 with `said` on stdout,
    and promoted/ is byte-identical to what it was before."""
    with_retrain(root, settings)
    promoted = root / "artifacts" / "tiny" / "promoted"
    before = files_under(promoted)
    ran = retrain_cli(cli, root)
    assert ran.returncode == 0, ran.stderr
    assert said in ran.stdout
    assert files_under(promoted) == before


@pytest.mark.slow
def test_a_candidate_that_fails_the_gate_leaves_the_promoted_model_byte_identical(onboarded_copy, cli):
    # A fine-tune at a learning rate that wrecks the network: every bar it regresses on fails.
    kept_after_retrain(onboarded_copy, cli, "lr: 30.0, fine_tune_epochs: 2", "round 1: kept: a check failed")
    result = json.loads((onboarded_copy / "artifacts/tiny/retrain/round-001/result.json").read_text())
    assert not result["promoted"] and result["gathered"] > 0 and result["labelled"] == result["selected"] > 0


@pytest.mark.slow
def test_a_tie_on_both_sets_is_never_promoted(onboarded_copy, cli):
    kept_after_retrain(onboarded_copy, cli, "improve_z: 1000000.0", "no gain beyond noise on either set")


def simulate_log(cli, root: Path) -> Path:
    """A decision log of the promoted tiny model: one short simulated shift (`simulate --policy model`)."""
    os.chdir(root)
    ran = cli("simulate", "--layout", "layouts/tiny", "--policy", "model", "--hours", "0.5", "--rate", "240",
              "--scene-seconds", "0")
    assert ran.returncode == 0, ran.stderr
    return max((root / "artifacts/tiny/logs").glob(log_pattern("simulate")))


@pytest.mark.slow
def test_a_passing_round_from_logs_promotes_with_the_sources_in_the_card(onboarded_copy, cli):
    # Lenient regression bars, any gain counts: the tiny model (about 85%) gains on its own states.
    with_retrain(onboarded_copy, "improve_z: 0.0, fine_tune_epochs: 2")
    log = simulate_log(cli, onboarded_copy)
    n = len(read_log(log)["messages"]["/decisions"])
    old = json.loads((onboarded_copy / "artifacts/tiny/promoted/card.json").read_text())
    ran = retrain_cli(cli, onboarded_copy, "--logs", str(log))
    assert ran.returncode == 0, ran.stderr
    assert "round 1: promoted" in ran.stdout, ran.stdout
    card = json.loads((onboarded_copy / "artifacts/tiny/promoted/card.json").read_text())
    rt = card["retrain"]
    assert rt["source_logs_sha256"] == {str(log): sha256_file(log)}
    assert rt["states_per_source"][str(log)]["states"] == n
    assert rt["rounds"] == 1 and rt["history"] == [1] and rt["previous_weights"] == old["weights"]
    assert card["weights"] != old["weights"]
    assert (onboarded_copy / "artifacts/tiny/promoted.prev/card.json").read_text() == json.dumps(
        old, indent=2, sort_keys=True) + "\n"
    # the audit log: gathered, selected, labelled, the histogram, before and after
    mcap = max((onboarded_copy / "artifacts/tiny/logs").glob(log_pattern("retrain")))
    msgs = read_log(mcap)["messages"]
    gather = msgs["/retrain/round-001/gather"][-1]["metrics"]
    # the states with one pending task are left out: their label teaches nothing
    selected = np.load(onboarded_copy / "artifacts/tiny/retrain/round-001/selected.npz")
    assert ((selected["pending"] >= 0).sum(1) >= 2).all()
    assert gather["gathered"] == n and gather["forced"] > 0
    assert gather["labelled"] == gather["selected"] == min(n - gather["forced"], 300)
    assert sum(gather["confidence_histogram"]) == n
    final = msgs["/retrain/round-001"][-1]["metrics"]
    assert final["promoted"] and set(final["before"]["s1"]) == {"test_accuracy", "on_policy_accuracy"}


@pytest.mark.slow
@pytest.mark.parametrize("bad", ["not-mcap", "no-decisions", "foreign", "missing"])
def test_bad_logs_get_one_clear_error_and_change_nothing(onboarded_copy, cli, bad):
    with_retrain(onboarded_copy)
    promoted = onboarded_copy / "artifacts" / "tiny" / "promoted"
    before = files_under(promoted)
    path = onboarded_copy / f"{bad}.mcap"
    if bad == "not-mcap":
        path.write_text("hello\n")
    elif bad == "no-decisions":
        path = min((onboarded_copy / "artifacts/tiny/logs").glob(log_pattern("ingest")))
    elif bad == "foreign":
        with AuditLog(onboarded_copy, "dispatch", {}) as log:
            log.log("/decisions", {"state": {"vehicle": {"x": 1.0, "y": 1.0}, "pending": ["ELSEWHERE-1"],
                                             "destinations": []}, "task": "ELSEWHERE-1", "aisle": "Z",
                                   "confidence": 0.5, "model_sha256": "", "latency_ms": 1.0}, "pipeline.Decision")
        path = log.path
    ran = retrain_cli(cli, onboarded_copy, "--logs", str(path))
    assert ran.returncode == 2
    assert ran.stderr.count("\n") == 1 and "Traceback" not in ran.stderr and str(path) in ran.stderr
    expect = {"not-mcap": "expected a decision log", "no-decisions": "no /decisions messages",
              "foreign": "unknown task ELSEWHERE-1", "missing": "not found"}[bad]
    assert expect in ran.stderr, ran.stderr
    assert files_under(promoted) == before


@pytest.mark.slow
def test_a_retrain_killed_with_sigkill_continues_and_ends_with_the_same_model(onboarded_copy, tmp_path):
    import shutil
    import torch
    from pipeline.stages import retrain
    with_retrain(onboarded_copy, "improve_z: 0.0, budget: 600, replay: 600, fine_tune_epochs: 2, rollout_hours: 0.5")
    ref = Path(shutil.copytree(onboarded_copy, tmp_path / "ref", symlinks=True))
    layout, art = onboarded_copy / "layouts/tiny", onboarded_copy / "artifacts"
    ckpt = art / "tiny/retrain/round-001/train/s1/checkpoint.pt"
    p = subprocess.Popen([sys.executable, "-m", "pipeline", "--artifacts", str(art), "retrain", str(layout)],
                         cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 600
    while not ckpt.exists() and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    os.kill(p.pid, signal.SIGKILL)                                   # a real kill, in the fine-tune's epoch 2
    p.wait()
    state = torch.load(ckpt, weights_only=True)
    assert not state["done"], "the fine-tune finished before the kill; the test needs longer epochs"
    gathered = sha256_file(art / "tiny/retrain/round-001/gathered.npz")
    resumed = retrain.run(layout, art, progress=False)["rounds"][0]
    assert sha256_file(art / "tiny/retrain/round-001/gathered.npz") == gathered     # not gathered again
    fresh = retrain.run(ref / "layouts/tiny", ref / "artifacts", progress=False)["rounds"][0]
    assert resumed["after"] == fresh["after"] and resumed["promoted"] == fresh["promoted"]
    a = torch.load(art / "tiny/retrain/round-001/model-s1.pt", weights_only=True)["model"]
    b = torch.load(ref / "artifacts/tiny/retrain/round-001/model-s1.pt", weights_only=True)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    # a finished run, rerun with the same request, starts a new round (aggregating the first's states)
    again = retrain.run(layout, art, progress=False)["rounds"][0]
    assert again["round"] == 2 and again["aggregated"] > resumed["aggregated"]


@pytest.mark.slow
def test_a_roll_out_pool_holds_the_cells_and_tasks_the_simulator_decided_on(onboarded_copy, monkeypatch):
    # rollouts reads the simulator's decision messages back as a decision log is read (positions snapped
    # to cells): each state is the one the model decided, cell for cell and task for task.
    from pipeline.artifacts import load_layout
    from pipeline.config import load_settings
    from pipeline.artifacts.policy import load_policy
    from pipeline.sim import rollout
    from pipeline.sim.run import load_plan
    layout = with_retrain(onboarded_copy)
    out = onboarded_copy / "artifacts/tiny"
    settings = load_settings(layout)
    grid = load_layout(out / "layout.npz")
    plan = load_plan(out, settings, str(layout / "tasks.yaml"))
    model = load_policy(out, grid, out / "promoted")
    seen = []
    shift = rollout.shift
    monkeypatch.setattr(rollout, "shift", lambda *a, on_decision, **k: shift(
        *a, on_decision=lambda m: (seen.append(m), on_decision(m)), **k))
    (pool,), (source,), wholes = rollout.rollouts(plan, settings, model, [7], 3, progress=False)
    assert wholes == []                                    # whole states only when asked (the attribute head)
    assert source["states"] == len(seen) == len(pool) > 0 and (pool.source == 3).all()
    w = grid.shape[1]
    assert pool.vehicle.tolist() == [m["vehicle_cell"][0] * w + m["vehicle_cell"][1] for m in seen]
    slot = {t: i for i, t in enumerate(grid.task_ids)}
    for i, m in enumerate(seen):
        pending = [s for s in pool.pending[i].tolist() if s >= 0]
        dest = [s for s in pool.dest[i].tolist() if s >= 0]
        assert pending == [slot[t] for t in m["state"]["pending"]]
        assert dest == [slot[t] for t in m["state"]["destinations"]]


def test_one_card_builder_keeps_the_promoted_card_and_adds_the_round(monkeypatch):
    # artifacts.card.model_card builds the gate's card (over layout_card) and retrain's (over the promoted
    # card): base fields kept in their order, created stamped, each scenario's entry over the base's own,
    # retrain's section last.
    import time as clock
    from pipeline.artifacts.card import model_card
    from pipeline.config import Scenario, Settings
    from dataclasses import replace
    monkeypatch.setattr(clock, "gmtime", lambda *a: clock.struct_time((2026, 1, 2, 3, 4, 5, 4, 2, 0)))
    settings = replace(Settings(), scenarios=[Scenario("s1", 4, 3), Scenario("s2", 2, 6)])
    base = {"layout": "x", "weights": {"model-s1.pt": "ab"}, "created": "old",
            "scenarios": {"s1": {"note": 1, "metrics": "old"}}}
    measured = {n: {"metrics": {"a": i}, "checks": [i], "model_config": {"c": i}, "passed": True}
                for i, n in enumerate(("s1", "s2"))}
    card = model_card(base, settings, measured, retrain={"round": 3})
    assert list(card) == ["layout", "weights", "created", "scenarios", "retrain"]
    assert card["created"] == "2026-01-02T03:04:05Z" and card["retrain"] == {"round": 3}
    assert card["scenarios"] == {
        "s1": {"note": 1, "metrics": {"a": 0}, "vehicles": 4, "pending": 3, "checks": [0], "model_config": {"c": 0}},
        "s2": {"vehicles": 2, "pending": 6, "metrics": {"a": 1}, "checks": [1], "model_config": {"c": 1}}}
    assert base["created"] == "old" and base["scenarios"]["s1"]["metrics"] == "old"      # the base is not changed


@pytest.mark.slow
def test_a_network_that_reads_attributes_learns_the_logged_states_with_them_in_its_head(onboarded_copy, cli):
    """retrain.head_epochs: the logged states with attributes reach the attribute head whole (attributed.npz, labelled
    by the extended rule) after the rest of the network's fine-tune, during which the head stays as it was; the gate
    also compares both models against the extended rule. With head_epochs 0 the head is the promoted one's, bit
    for bit."""
    import torch
    layout = onboarded_copy / "layouts/tiny"
    text = (layout / "layout.yaml").read_text().replace("train: {epochs: 2,", "train: {attributes: true, epochs: 2,")
    assert "attributes: true" in text
    (layout / "layout.yaml").write_text(text)
    os.chdir(onboarded_copy)
    assert cli("layout", "layouts/tiny").returncode == 0              # the promoted model gains the head
    with_retrain(onboarded_copy, "improve_z: 0.0, head_epochs: 1")
    ran = cli("simulate", "--layout", "layouts/tiny", "--policy", "model", "--hours", "0.5", "--rate", "240",
              "--scene-seconds", "0", "--urgent-share", "0.5", "--priority-share", "0.5")
    assert ran.returncode == 0, ran.stderr
    log = max((onboarded_copy / "artifacts/tiny/logs").glob(log_pattern("simulate")))
    before = {p.name: torch.load(p, weights_only=True)["model"] for p in (onboarded_copy / "artifacts/tiny/promoted").glob("model-*.pt")}
    ran = retrain_cli(cli, onboarded_copy, "--logs", str(log))
    assert ran.returncode == 0, ran.stderr
    assert "its attribute head alone on" in ran.stdout, ran.stdout
    rd = onboarded_copy / "artifacts/tiny/retrain/round-001"
    whole = np.load(rd / "attributed.npz")
    assert len(whole["vehicle"]) > 0 and (whole["priority"] > 0).any() and np.isfinite(whole["due_s"]).any()
    result = json.loads((rd / "result.json").read_text())
    heads = [f["head"] for f in result["fine_tune"].values()]
    assert heads and all(h["logged_states"] == len(whole["vehicle"]) and h["replayed_states"] > 0 for h in heads)
    ev = json.loads((rd / "eval.json").read_text())["scenarios"]
    assert all(e["attributes"]["states"] > 0 for e in ev.values())
    assert all("attributes_vs_promoted" in {c["check"] for c in rep["checks"]} for rep in result["checks"].values())
    for name, was in before.items():
        now = torch.load(rd / name, weights_only=True)["model"]
        assert not torch.equal(now["attribute_head.mlp.0.weight"], was["attribute_head.mlp.0.weight"])
    # head_epochs 0: only the rest of the network learns; the head is the promoted model's
    text = (layout / "layout.yaml").read_text()
    assert '"head_epochs": 1' in text
    (layout / "layout.yaml").write_text(text.replace('"head_epochs": 1', '"head_epochs": 0'))
    now_promoted = {p.name: torch.load(p, weights_only=True)["model"] for p in (onboarded_copy / "artifacts/tiny/promoted").glob("model-*.pt")}
    ran = retrain_cli(cli, onboarded_copy, "--logs", str(log))
    assert ran.returncode == 0, ran.stderr
    rd = onboarded_copy / "artifacts/tiny/retrain/round-002"
    assert not (rd / "attributed.npz").exists() and "its attribute head alone" not in ran.stdout
    for name, was in now_promoted.items():
        now = torch.load(rd / name, weights_only=True)["model"]
        head = [k for k in was if k.startswith("attribute_head.")]
        assert head and all(torch.equal(now[k], was[k]) for k in head)
        assert any(not torch.equal(now[k], was[k]) for k in was if not k.startswith("attribute_head."))
