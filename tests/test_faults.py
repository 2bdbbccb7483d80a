"""What survives what: two runs at once, a killed run, a kept model (docs/faults.md)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import pytest

from conftest import PAPER_LAYOUT, REPO
from pipeline.artifacts import LOCK, layout_lock
from pipeline.config import LayoutError
from pipeline.onboard import outcome

HOLD = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from pipeline.artifacts import layout_lock
    with layout_lock(Path(sys.argv[1]), "a test holder"):
        print("held", flush=True)
        time.sleep(60)
""")


def holder(out):
    """A real process holding the layout's lock until killed."""
    p = subprocess.Popen([sys.executable, "-c", HOLD, str(out)], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "held"
    return p


def test_a_second_run_on_a_layout_stops_at_once_naming_the_lock_and_its_holder(tmp_path, cli):
    art = tmp_path / "artifacts"
    out = art / PAPER_LAYOUT.name
    p = holder(out)
    try:
        # every stage that writes the layout's artifacts, and make layout around them
        for stage in ("layout", "ingest", "segment", "scenarios", "train", "evaluate", "gate", "retrain", "coverage",
                      "simulate", "propose"):
            ran = cli("--artifacts", art, stage, PAPER_LAYOUT)
            assert ran.returncode == 2, (stage, ran.stderr)
            assert str(out / LOCK) in ran.stderr and f"process {p.pid}" in ran.stderr and "a test holder" in ran.stderr
            assert "Traceback" not in ran.stderr and len(ran.stderr.strip().splitlines()) == 1
        assert sorted(f.name for f in out.iterdir()) == [LOCK, "lock.json", "logs"]   # nothing ran: only the logs
        assert len(list((out / "logs").iterdir())) == 10               # of the 10 refused stages, each saying why
    finally:
        p.kill()
        p.wait()


def test_a_stage_run_inside_make_layout_takes_the_lock_it_holds(tmp_path):
    # the lock is the process's (re-entrant), so make layout's stages run under it, and no other process's run
    from pipeline.stages import ingest
    out = tmp_path / "artifacts" / PAPER_LAYOUT.name
    with layout_lock(out, "make layout"):
        ingest.run(PAPER_LAYOUT, tmp_path / "artifacts", progress=False)
    assert (out / "layout.npz").is_file()
    p = holder(out)
    try:
        with pytest.raises(LayoutError, match=f"being processed by process {p.pid}"):
            ingest.run(PAPER_LAYOUT, tmp_path / "artifacts", progress=False)
    finally:
        p.kill()
        p.wait()


def test_a_rebuild_of_the_derived_files_takes_the_lock_and_a_complete_layout_needs_none(tmp_path):
    # ensure_derived (dispatch, serve, retrain, coverage on a fresh clone) writes layout.npz and segment.npz:
    # while another process holds the layout, it refuses to write them; once they are there it reads them
    # without the lock, so dispatches beside a running stage are not refused.
    import shutil

    from pipeline.artifacts.policy import ensure_derived
    from pipeline.config import load_settings
    out = tmp_path / "artifacts" / PAPER_LAYOUT.name
    shutil.copytree(REPO / "artifacts" / PAPER_LAYOUT.name / "promoted", out / "promoted")
    settings = load_settings(PAPER_LAYOUT)
    p = holder(out)
    try:
        with pytest.raises(LayoutError, match=f"being processed by process {p.pid}"):
            ensure_derived(PAPER_LAYOUT, out, settings)
        assert not (out / "layout.npz").exists() and not (out / "segment.npz").exists()
    finally:
        p.kill()
        p.wait()
    assert ensure_derived(PAPER_LAYOUT, out, settings) == ["layout.npz", "segment.npz"]
    p = holder(out)
    try:
        assert ensure_derived(PAPER_LAYOUT, out, settings) == []
    finally:
        p.kill()
        p.wait()


def test_a_lock_left_by_a_killed_process_is_taken_over(tmp_path):
    out = tmp_path / "artifacts" / "x"
    p = holder(out)
    with pytest.raises(LayoutError, match="being processed"):
        with layout_lock(out, "second"):
            pass
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    with layout_lock(out, "after the kill"):
        with layout_lock(out, "re-entered by the same process"):     # make layout holds it while gate runs
            pass


def decision(promoted, failed=()):
    checks = [{"check": c, "ok": c not in failed, "value": 0.99966, "bar": ">= 0.9997", "limit": 0.999681,
               "promoted": 0.9999, "z": 2.0} for c in
              ("accuracy", "tisa_vs_oracle", "tisa_vs_std", "accuracy_vs_promoted", "tisa_vs_promoted")]
    return {"promoted": promoted, "scenarios": {"s1": {"checks": checks}}}


def test_keeping_an_equally_good_promoted_model_is_a_normal_outcome():
    assert outcome(decision(True)) == (0, "promoted")
    kept = decision(False, ["accuracy_vs_promoted"])
    assert outcome(kept)[0] == 0 and outcome(kept)[1] == (
        "kept the promoted model: the new one is not better than it beyond the noise of the comparison (s1: "
        "accuracy 0.99966 against its 0.99990 less 2 standard errors, 0.99968)")
    assert outcome(kept, strict=True)[0] == 1
    below = decision(False, ["accuracy", "accuracy_vs_promoted"])
    assert outcome(below) == (1, "NOT promoted: the new model fails accuracy")


@pytest.mark.slow
def test_a_training_run_killed_with_sigkill_resumes_and_ends_with_the_same_weights(tmp_path, capsys):
    import shutil
    import time

    import torch

    from conftest import draw_paper_layout
    from pipeline.stages import ingest, scenarios, segment, train
    layout = tmp_path / "killed"
    draw_paper_layout(layout)
    with open(layout / "layout.yaml", "a") as f:
        f.write("scenarios:\n  - {name: s1, vehicles: 4, pending: 3, train: 1200, test: 100}\n"   # epochs of ~2 s
                "train: {epochs: 3, holdout: 200, batch_size: 32, channels: 8, dilations: [1, 2], threads: 1,"
                " target_accuracy: 1.0, saturation: 0.0}\n")
    art, ref = tmp_path / "art", tmp_path / "ref"
    for stage in (ingest, segment, scenarios):
        stage.run(layout, art)
    shutil.copytree(art, ref)
    train.run(layout, ref, progress=False)                               # the run nobody kills
    ckpt = art / layout.name / "train/s1/checkpoint.pt"
    p = subprocess.Popen([sys.executable, "-m", "pipeline", "--artifacts", str(art), "train", str(layout)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 600
    while not ckpt.exists() and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    os.kill(p.pid, signal.SIGKILL)                                       # a real kill, mid-epoch 2
    p.wait()
    state = torch.load(ckpt, weights_only=True)
    assert not state["done"], "the run finished before the kill; the test needs longer epochs"
    capsys.readouterr()
    train.run(layout, art, progress=True)
    assert f"resuming from {ckpt} after epoch {state['epoch'] + 1}" in capsys.readouterr().out
    resumed = torch.load(art / layout.name / "train/s1/model.pt", weights_only=True)["model"]
    fresh = torch.load(ref / layout.name / "train/s1/model.pt", weights_only=True)["model"]
    assert all(torch.equal(resumed[k], fresh[k]) for k in fresh)


# ---------------------------------------------------------------- promotion and rollback, killed at each step

PROMOTE_STEPS = ["copied model-s1.pt", "copied model-s2.pt", "built", "prev discarded", "moved aside", "renamed"]
ROLLBACK_STEPS = ["swap aside", "prev restored"]

STOP_AT = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from pipeline import artifacts
    from pipeline.artifacts import promotion

    out, what, stop = Path(sys.argv[1]), sys.argv[2], sys.argv[3]

    def reached(step):
        if step == stop:
            print(step, flush=True)
            time.sleep(60)                           # killed here by the test
    promotion._reached = reached
    if what == "promote":
        with artifacts.layout_lock(out, "a test promotion"):
            promotion.promote(out, {"s1": out / "new-s1.pt", "s2": out / "new-s2.pt"}, {"name": "new"})
    else:
        promotion.rollback(out)
    print("done", flush=True)
""")


def promoted_layout(out, names=("prev", "old")):
    """out/promoted.prev/ holding model `names[0]` and out/promoted/ holding `names[1]`, both promoted
    for real (two scenarios each, so a mix of two models would show), and the files of model "new" beside."""
    from pipeline.artifacts.promotion import promote
    out.mkdir(parents=True)
    for name in (*names, "new"):
        for s in ("s1", "s2"):
            (out / f"{name}-{s}.pt").write_bytes(f"weights of {name} {s}\n".encode() * 1000)
    for name in names:
        promote(out, {s: out / f"{name}-{s}.pt" for s in ("s1", "s2")}, {"name": name})


def whole_model(folder) -> str:
    """The name of the one model `folder` holds whole: its card verifies and every weights file is that model's."""
    from pipeline.artifacts.promotion import read_card, verify_weights
    card = read_card(folder)
    verify_weights(folder, card)
    assert sorted(card["weights"]) == ["model-s1.pt", "model-s2.pt"], card
    for s in ("s1", "s2"):
        assert (folder / f"model-{s}.pt").read_bytes() == f"weights of {card['name']} {s}\n".encode() * 1000, folder
    return card["name"]


def kill_at(out, what, step):
    p = subprocess.Popen([sys.executable, "-c", STOP_AT, str(out), what, step], cwd=REPO,  # this checkout's pipeline
                         stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == step
    finally:
        os.kill(p.pid, signal.SIGKILL)
        p.wait()


def settled(out) -> tuple[str, str | None]:
    """After a read (settle_promoted, as load_policy does): (promoted model, promoted.prev model or None)."""
    from pipeline.artifacts.promotion import settle_promoted
    settle_promoted(out)
    assert sorted(p.name for p in out.iterdir() if p.name.startswith("promoted")) in (
        ["promoted"], ["promoted", "promoted.prev"]), sorted(out.iterdir())   # no half-built or half-deleted folder
    prev = out / "promoted.prev"
    return whole_model(out / "promoted"), whole_model(prev) if prev.exists() else None


@pytest.mark.parametrize("step", PROMOTE_STEPS)
def test_a_promotion_killed_at_any_step_leaves_the_old_or_the_new_model_whole(tmp_path, step, cli):
    out = tmp_path / "artifacts" / "lay"
    promoted_layout(out)
    kill_at(out, "promote", step)
    if step == "moved aside":
        assert not (out / "promoted").exists()                          # the moment a crash would strand
    now, before = settled(out)
    assert (now, before) == (("new", "old") if step == "renamed" else ("old", None) if step == "moved aside"
                             else ("old", "prev" if step != "prev discarded" else None)), step
    ran = cli("--artifacts", tmp_path / "artifacts", "promote", "--rollback", tmp_path / "lay")
    if before is None:                                                   # the killed run had discarded it
        assert ran.returncode == 2 and "promoted.prev: not found" in ran.stderr, ran.stderr
    else:
        assert ran.returncode == 0, ran.stderr
        assert settled(out) == (before, now)


@pytest.mark.parametrize("step", ROLLBACK_STEPS)
def test_a_rollback_killed_at_any_step_leaves_one_model_whole(tmp_path, step, cli):
    out = tmp_path / "artifacts" / "lay"
    promoted_layout(out)
    kill_at(out, "rollback", step)
    assert settled(out) == (("old", "prev") if step == "swap aside" else ("prev", "old"))


def test_rollback_swaps_back_and_forth_and_refuses_what_it_cannot_restore(tmp_path, cli):
    art, layout = tmp_path / "artifacts", tmp_path / "lay"
    out = art / "lay"
    rollback = ("--artifacts", art, "promote", "--rollback", layout)
    promoted_layout(out)
    ran = cli(*rollback)
    assert ran.returncode == 0 and "promoted" in ran.stdout, ran.stderr
    assert settled(out) == ("prev", "old")
    assert cli(*rollback).returncode == 0 and settled(out) == ("old", "prev")   # a second rollback undoes the first
    (out / "promoted.prev" / "model-s2.pt").write_bytes(b"damaged")
    ran = cli(*rollback)
    assert ran.returncode == 2 and "SHA-256" in ran.stderr and "model-s2.pt" in ran.stderr, ran.stderr
    assert whole_model(out / "promoted") == "old"                      # nothing moved
    import shutil
    shutil.rmtree(out / "promoted.prev")
    ran = cli(*rollback)
    assert ran.returncode == 2 and f"{out / 'promoted.prev'}: not found" in ran.stderr, ran.stderr
    assert len(ran.stderr.strip().splitlines()) == 1 and "Traceback" not in ran.stderr
    ran = cli("--artifacts", art, "promote", layout)
    assert ran.returncode == 2 and "expected --rollback" in ran.stderr


def test_a_promotion_after_one_killed_midway_restores_promoted_first(tmp_path, capsys):
    from pipeline.artifacts import layout_lock
    from pipeline.artifacts.promotion import promote
    out = tmp_path / "lay"
    promoted_layout(out)
    kill_at(out, "promote", "moved aside")
    with layout_lock(out, "test"):
        promote(out, {s: out / f"new-{s}.pt" for s in ("s1", "s2")}, {"name": "new"})
    assert "missing after a promotion was stopped" in capsys.readouterr().err
    assert settled(out) == ("new", "old")


# ---------------------------------------------------------------- evaluate and simulation sweeps, killed and resumed

def kill_when(cmd, ready, what: str):
    """Run `python -m pipeline CMD...` as a real process, poll until ready() holds, then SIGKILL it."""
    import time
    p = subprocess.Popen([sys.executable, "-m", "pipeline", *map(str, cmd)], cwd=REPO,   # this checkout's pipeline
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    try:
        while not ready() and p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert p.poll() is None, f"{what} ended before the kill: {p.stderr.read()}"
        assert ready(), f"{what} made no progress in 300 s"
    finally:
        os.kill(p.pid, signal.SIGKILL)
        p.wait()


def newest_log(out, stage):
    from pipeline.audit import log_pattern, read_log
    return read_log(sorted((out / "logs").glob(log_pattern(stage)))[-1])


def killed_after_a_chunk(root, stage, name: str, states: int):
    """The tiny layout at `states` evaluation states: `stage` run to the end on a copy of the artifacts
    (the reference), then as a real process killed with SIGKILL once it has written its first chunk.
    (layout, artifacts, out, reference root, chunks folder, chunks the killed run left)."""
    import shutil
    layout, art = root / "layouts" / "tiny", root / "artifacts"
    yaml = layout / "layout.yaml"
    yaml.write_text(yaml.read_text().replace("eval_states: 200", f"eval_states: {states}"))
    out, ref = art / "tiny", root / "ref"
    shutil.copytree(art, ref)
    stage.run(layout, ref, progress=False)                              # the run nobody kills
    chunks = out / "eval" / "chunks"
    kill_when(["--artifacts", art, name, layout], lambda: len(list(chunks.glob("s1-*/*.npz"))) >= 1, name)
    return layout, art, out, ref, chunks, len(list(chunks.glob("s1-*/*.npz")))


@pytest.mark.slow
def test_an_evaluation_killed_with_sigkill_resumes_from_its_chunks_and_gives_the_same_results(onboarded_copy, capsys):
    import json

    from pipeline.core.metrics import EVAL_CHUNK
    from pipeline.stages import evaluate
    # enough chunks for the kill to land mid-way
    layout, art, out, ref, chunks, done = killed_after_a_chunk(onboarded_copy, evaluate, "evaluate", 5 * EVAL_CHUNK)
    assert 1 <= done < 5, done
    assert json.loads((out / "eval" / "s1.json").read_text())["states"] == 200   # the killed run wrote no result
    capsys.readouterr()
    evaluate.run(layout, art, progress=True)
    assert f"resuming s1 from {done} chunks already evaluated in {chunks}" in capsys.readouterr().out
    assert (json.loads((out / "eval" / "s1.json").read_text())
            == json.loads((ref / "tiny" / "eval" / "s1.json").read_text()))
    assert not chunks.exists()                                           # folded into the results
    log = newest_log(out, "evaluate")
    assert any(f"resuming s1 from {done} chunks" in m["message"] for m in log["messages"]["/log"])
    assert [m["reused"] for m in log["messages"]["/eval/s1/chunks"]] == [1] * done + [0] * (5 - done)


@pytest.mark.slow
def test_a_gate_killed_while_it_measures_again_resumes_from_its_chunks(onboarded_copy, capsys):
    import json

    from pipeline.core.metrics import EVAL_CHUNK
    from pipeline.stages import gate
    # evaluate's 200-state metrics no longer do: both models are measured again
    layout, art, out, ref, chunks, done = killed_after_a_chunk(onboarded_copy, gate, "gate", 3 * EVAL_CHUNK)
    assert 1 <= done < 6, done
    capsys.readouterr()
    gate.run(layout, art, progress=True)
    assert "gate tiny: resuming s1 from" in capsys.readouterr().out
    assert json.loads((out / "gate.json").read_text()) == json.loads((ref / "tiny" / "gate.json").read_text())
    assert not list(chunks.glob("*/*.npz"))                              # folded into gate.json


def test_evaluation_chunks_are_keyed_by_everything_that_decides_them(tmp_path):
    from dataclasses import replace

    import numpy as np

    from pipeline.artifacts import EvalChunks
    from pipeline.config import Settings
    out = tmp_path / "lay"
    out.mkdir()
    for name in ("layout.npz", "segment.npz", "a.pt", "b.pt"):
        (out / name).write_bytes(name.encode())
    settings = Settings()
    sc = settings.scenarios[0]
    chosen = np.arange(4)
    EvalChunks(out, sc, out / "a.pt", settings).put(0, chosen, chosen[::-1])
    again = EvalChunks(out, sc, out / "a.pt", settings)
    assert again.done() == 1 and [list(a) for a in again.get(0)] == [[0, 1, 2, 3], [3, 2, 1, 0]]
    others = [EvalChunks(out, sc, out / "b.pt", settings),                                  # another model
              EvalChunks(out, settings.scenarios[1], out / "a.pt", settings),               # another scenario
              EvalChunks(out, sc, out / "a.pt", replace(settings, seed=1)),                 # another seed
              EvalChunks(out, sc, out / "a.pt", replace(settings, gate=replace(settings.gate, eval_states=7))),
              EvalChunks(out, sc, out / "a.pt", settings, device="cuda:0")]
    (out / "segment.npz").write_bytes(b"other regions")
    others.append(EvalChunks(out, sc, out / "a.pt", settings))
    assert len({c.dir for c in others + [again]}) == len(others) + 1
    assert all(c.done() == 0 and c.get(0) is None for c in others)
    (again.dir / "0.npz").write_bytes(b"cut short")                      # not whole: measured again
    assert again.get(0) is None


def sim_layout(tmp_path):
    """paper_two_aisle, ingested and segmented, with a sweep of 2 rates x 1 fleet: (layout, artifacts, out)."""
    from conftest import draw_paper_layout
    from pipeline.stages import ingest, segment
    layout = draw_paper_layout(tmp_path / "swept")
    with open(layout / "layout.yaml", "a") as f:
        f.write("simulate: {sweep_rates: [60, 120], sweep_fleets: [2]}\n")
    art = tmp_path / "art"
    for stage in (ingest, segment):
        stage.run(layout, art)
    return layout, art, art / layout.name


@pytest.mark.slow
def test_a_simulation_sweep_killed_with_sigkill_resumes_from_its_finished_shifts(tmp_path, cli):
    import shutil
    layout, art, out = sim_layout(tmp_path)
    ref = tmp_path / "ref"
    shutil.copytree(art, ref)
    sweep = ("simulate", "--layout", layout, "--ray", "off", "--sweep", "--seeds", "4", "--hours", "0.5")   # 2 x 2 policies x 4 = 16 shifts
    assert cli("--artifacts", ref, *sweep).returncode == 0                # the run nobody kills
    shifts = out / "sim" / "shifts"
    kill_when(["--artifacts", art, *sweep], lambda: len(list(shifts.glob("*.json"))) >= 2, "simulate --sweep")
    done = len(list(shifts.glob("*.json")))
    assert 2 <= done < 16 and not (out / "sim" / "sweep.md").exists(), done   # the table comes only at the end
    ran = cli("--artifacts", art, *sweep)
    assert ran.returncode == 0, ran.stderr
    said = f"resumed: {done} of 16 shifts taken from {shifts} (finished by an earlier run)"
    assert said in ran.stdout
    assert (out / "sim" / "sweep.md").read_text() == (ref / layout.name / "sim" / "sweep.md").read_text()
    log = newest_log(out, "simulate")
    assert said in [m["message"] for m in log["messages"]["/log"]]
    assert sum(m["reused"] for m in log["messages"]["/sweep"]) == done


@pytest.mark.slow
def test_compare_takes_finished_shifts_and_reruns_what_changed(tmp_path, cli):
    layout, art, out = sim_layout(tmp_path)
    compare = ("--artifacts", art, "simulate", "--layout", layout, "--ray", "off", "--compare", "--seeds", "1", "--hours", "0.05")
    assert "resumed" not in cli(*compare).stdout
    first = (out / "sim" / "compare.md").read_text()
    again = cli(*compare)
    assert "resumed: 4 of 4 shifts" in again.stdout                     # std, oracle, opentcs, random x 1 seed
    assert (out / "sim" / "compare.md").read_text() == first
    longer = cli(*compare[:-1], "0.1")                                   # another shift length: nothing to take
    assert longer.returncode == 0 and "resumed" not in longer.stdout
    more = cli(*compare[:-3], "2", "--hours", "0.05")                   # a second seed: the first is taken
    assert "resumed: 4 of 8 shifts" in more.stdout
