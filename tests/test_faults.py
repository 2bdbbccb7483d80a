"""What survives what: two runs at once, a killed run, a kept model (docs/faults.md)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import pytest

from conftest import PAPER_LAYOUT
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
        for stage in ("layout", "gate", "train"):
            ran = cli("--artifacts", art, stage, PAPER_LAYOUT)
            assert ran.returncode == 2, (stage, ran.stderr)
            assert str(out / LOCK) in ran.stderr and f"process {p.pid}" in ran.stderr and "a test holder" in ran.stderr
            assert "Traceback" not in ran.stderr and len(ran.stderr.strip().splitlines()) == 1
        assert not (out / "layout.npz").exists()                       # nothing ran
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
    checks = [{"check": c, "ok": c not in failed} for c in
              ("accuracy", "tisa_vs_oracle", "tisa_vs_std", "accuracy_vs_promoted", "tisa_vs_promoted")]
    return {"promoted": promoted, "scenarios": {"s1": {"checks": checks}}}


def test_keeping_an_equally_good_promoted_model_is_a_normal_outcome():
    assert outcome(decision(True)) == (0, "promoted")
    kept = decision(False, ["accuracy_vs_promoted"])
    assert outcome(kept)[0] == 0 and "kept the promoted model" in outcome(kept)[1]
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
        f.write("scenarios:\n  - {name: s1, vehicles: 4, pending: 3, train: 4800, test: 100}\n"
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
