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
