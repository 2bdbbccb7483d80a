"""Tests of pipeline.audit: write a log with every message kind, read it back whole and cut short,
check every message against its schema (the official Foxglove ones for foxglove.*), and inspect it."""

import base64
import hashlib
import json
import re
import struct
from pathlib import Path

import cv2
import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from pipeline import audit
from pipeline.audit import AuditLog, read_log
from pipeline.audit.inspect import format_inspect, inspect_main

# The official copies, not the project's: CI clones the repo with shared/ beside it (.ci/run).
FOXGLOVE_SCHEMAS = Path(__file__).resolve().parents[2] / "shared" / "foxglove-schemas"

# A 3x4 grid whose bottom row (row 0, y = origin) is 0 1 2 3: the caller passes rows in y order.
GRID = np.arange(12, dtype=np.uint8).reshape(3, 4)
IMAGE = np.zeros((5, 6, 3), np.uint8)
IMAGE[..., 0] = 255  # pure red, so a lost RGB -> BGR swap shows as blue
IMAGE[2, 3] = (10, 20, 30)


def write_full_log(tmp_path: Path) -> tuple[Path, dict]:
    """A finished log with every kind of message; returns its path and the input files' hashes."""
    grid_in = tmp_path / "map.pgm"
    grid_in.write_bytes(b"P5 2 2 255\n\x00\x01\x02\x03")
    tasks = tmp_path / "tasks.yaml"
    tasks.write_text("tasks: []\n")
    config = {"segment": {"min_aisle_m": 1.2, "out": tmp_path / "aisles.npz"}, "layout": "demo"}
    inputs = {"map": grid_in, "gone": tmp_path / "absent.yaml"}
    with AuditLog(tmp_path / "logs", "segment", config, inputs=inputs, seed=7) as log:
        log.add_input("tasks", tasks)
        log.grid("/grid", GRID, resolution=0.05, origin_xy=(-1.0, 2.5), field="occupancy")
        log.grid("/grid", GRID[::-1].copy(), resolution=0.05, origin_xy=(-1.0, 2.5))
        log.image("/preview", IMAGE)
        log.log("/raw", {"timestamp": {"sec": 1, "nsec": 2}, "frame_id": "map", "width": 2, "height": 1,
                         "encoding": "mono8", "step": 2, "data": b"\x00\xff"}, "foxglove.RawImage")
        log.log("/scene", {"deletions": [], "entities": []}, "foxglove.SceneUpdate")
        for step in range(3):
            log.progress("/train/progress", step, loss=np.float32(1.0 / (step + 1)), lr=1e-3)
        log.progress("/train/progress", 3, loss=float("nan"))
        log.metrics({"aisles": np.int64(4), "coverage": np.float64(0.93), "per_zone": {"a": 1, "b": [1, 2]},
                     "note": "fine"})
        log.error("aisle 3 is 0.4 m wide, expected >= 1.2 m", kind="warning")
    hashes = {"map": hashlib.sha256(grid_in.read_bytes()).hexdigest(),
              "tasks": hashlib.sha256(tasks.read_bytes()).hexdigest()}
    return log.path, hashes


@pytest.fixture
def full_log(tmp_path):
    return write_full_log(tmp_path)


def schema_for(name: str) -> dict:
    if name.startswith("foxglove."):
        official = FOXGLOVE_SCHEMAS / f"{name.removeprefix('foxglove.')}.json"
        if not FOXGLOVE_SCHEMAS.is_dir():          # a clone without ../shared: nothing official to check against
            pytest.skip(f"{FOXGLOVE_SCHEMAS} not found: CI clones the repository with ../shared beside it")
        assert official.is_file(), f"{official}: official Foxglove schema not found in {FOXGLOVE_SCHEMAS}"
        return json.loads(official.read_text())
    return json.loads((audit.SCHEMA_DIR / f"{name}.json").read_text())


def validate(message: dict, schema: dict) -> None:
    cls = jsonschema.validators.validator_for(schema, default=jsonschema.Draft202012Validator)
    cls.check_schema(schema)
    cls(schema).validate(message)


def test_file_name_and_round_trip(full_log, tmp_path):
    path, hashes = full_log
    assert re.fullmatch(r"segment-\d{8}T\d{12}Z\.mcap", path.name), path.name
    log = read_log(path)
    assert log["complete"] and log["error"] is None
    assert log["topics"] == {"/run": 1, "/inputs": 1, "/grid": 2, "/preview": 1, "/raw": 1, "/scene": 1,
                             "/train/progress": 4, "/metrics": 1, "/error": 1, "/log": 1, "/run_end": 1}
    assert log["schemas"]["/grid"] == "foxglove.Grid" and log["schemas"]["/run_end"] == "pipeline.RunEnd"

    run = log["metadata"]["run"]
    assert run["stage"] == "segment" and run["seed"] == "7" and run["code_version"]
    assert run["started"].endswith("Z")
    config = json.loads(log["metadata"]["config"]["json"])
    assert config == {"layout": "demo", "segment": {"min_aisle_m": 1.2, "out": str(tmp_path / "aisles.npz")}}
    assert log["metadata"]["inputs"] == {str(tmp_path / "map.pgm"): hashes["map"],
                                         str(tmp_path / "absent.yaml"): "missing"}
    assert log["messages"]["/inputs"] == [{"name": "tasks", "path": str(tmp_path / "tasks.yaml"),
                                           "sha256": hashes["tasks"]}]
    first = log["messages"]["/run"][0]
    assert first["config"] == config and first["inputs"] == log["metadata"]["inputs"] and first["seed"] == "7"

    # numpy scalars became plain numbers, NaN became null
    progress = log["messages"]["/train/progress"]
    assert [m["step"] for m in progress] == [0, 1, 2, 3] and progress[1]["loss"] == 0.5 and progress[3]["loss"] is None
    assert log["messages"]["/metrics"][-1]["metrics"]["aisles"] == 4
    assert log["messages"]["/run_end"][-1]["status"] == "ok"
    assert log["messages"]["/log"][0]["level"] == 4


def test_grid_and_image_payloads(full_log):
    log = read_log(full_log[0])
    (grid,) = log["messages"]["/grid"]  # only the last grid is kept
    assert base64.b64decode(grid["data"]) == GRID[::-1].tobytes()  # first row in data = the row at y = origin
    assert grid["column_count"] == 4 and grid["row_stride"] == 4 and grid["cell_stride"] == 1
    assert grid["pose"]["position"] == {"x": -1.0, "y": 2.5, "z": 0.0} and grid["pose"]["orientation"]["w"] == 1.0
    assert grid["cell_size"] == {"x": 0.05, "y": 0.05} and grid["fields"][0]["name"] == "value"
    (image,) = log["messages"]["/preview"]
    assert image["format"] == "png" and image["frame_id"] == "map"
    bgr = cv2.imdecode(np.frombuffer(base64.b64decode(image["data"]), np.uint8), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(bgr[:, :, ::-1], IMAGE)


def test_every_message_matches_its_schema(full_log):
    log = read_log(full_log[0])
    for topic, messages in log["messages"].items():
        schema = schema_for(log["schemas"][topic])
        for message in messages:
            validate(message, schema)
    # the project's copies of the Foxglove schemas are the official ones, unchanged
    assert sorted(FOXGLOVE_SCHEMAS.glob("*.json")), FOXGLOVE_SCHEMAS
    for official in FOXGLOVE_SCHEMAS.glob("*.json"):
        ours = audit.SCHEMA_DIR / f"foxglove.{official.name}"
        assert json.loads(ours.read_text()) == json.loads(official.read_text()), ours


def test_pipeline_schemas_reject_bad_messages():
    with pytest.raises(jsonschema.ValidationError):
        validate({"step": 1, "loss": "high"}, schema_for("pipeline.Progress"))
    with pytest.raises(jsonschema.ValidationError):
        validate({"stage": 3, "metrics": {}}, schema_for("pipeline.Metrics"))
    with pytest.raises(jsonschema.ValidationError):
        validate({"message": "m"}, schema_for("pipeline.Error"))


def test_mcap_reader_sees_summary(full_log):
    """The official reader finds the summary and indexes a finished file needs for seeking."""
    with open(full_log[0], "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary().statistics.message_count == 15
        topics = [channel.topic for _, channel, _ in reader.iter_messages()]
    assert topics[0] == "/run" and topics[-1] == "/run_end"


def test_truncated_file_reads_its_prefix(full_log, tmp_path):
    data = full_log[0].read_bytes()
    whole = read_log(full_log[0])
    header_end = 8 + 9 + struct.unpack("<Q", data[9:17])[0]  # magic, opcode + length, header body
    cut_file = tmp_path / "cut.mcap"
    previous, seen = 0, set()
    cuts = sorted({header_end, len(data) // 2, len(data) - 1, len(data) - 8, *range(8, len(data), 97)})
    for cut in cuts:
        cut_file.write_bytes(data[:cut])
        log = read_log(cut_file)
        assert not log["complete"] and log["error"], cut
        assert "state:         unfinished" in format_inspect(log, cut_file)  # reports any prefix
        for topic, messages in log["messages"].items():  # what was read is exactly what was written
            if log["schemas"][topic] not in audit.HEAVY_SCHEMAS:
                assert messages == whole["messages"][topic][:len(messages)], (cut, topic)
        total = sum(log["topics"].values())
        assert total >= previous, cut  # a longer prefix never reads fewer messages
        previous = total
        seen.add(total)
    assert len(seen) >= 10  # the cuts landed between many different messages, not all in one place
    cut_file.write_bytes(data[:header_end])
    assert read_log(cut_file)["topics"] == {}
    cut_file.write_bytes(data[:len(data) // 2])
    assert read_log(cut_file)["topics"].get("/run") == 1


def test_running_stage_is_readable(tmp_path):
    """Every message is flushed: a file still being written (or left by a killed process) reads."""
    log = AuditLog(tmp_path, "train", {"epochs": 2})
    log.progress("/train/progress", 0, loss=2.0)
    partial = read_log(log.path)
    assert not partial["complete"] and partial["topics"] == {"/run": 1, "/train/progress": 1}
    assert partial["metadata"]["run"]["seed"] == ""
    assert "unfinished (no /run_end)" in format_inspect(partial, log.path)
    log.close()
    log.close()  # a second close does nothing
    assert read_log(log.path)["complete"]


def test_exception_is_logged_and_reraised(tmp_path):
    with pytest.raises(RuntimeError, match="boom"):
        with AuditLog(tmp_path, "oracle", {}) as log:
            log.progress("/oracle/progress", 0, states=10)
            raise RuntimeError("boom")
    read = read_log(log.path)
    assert read["complete"]
    assert read["messages"]["/error"] == [{"message": "boom", "kind": "RuntimeError"}]
    assert read["messages"]["/run_end"][-1]["status"] == "error"
    assert read["messages"]["/log"][0]["message"] == "RuntimeError: boom"


def test_log_rejects_bad_use(tmp_path):
    with AuditLog(tmp_path, "gate", {}) as log:
        log.metrics({"ok": 1})
        with pytest.raises(ValueError, match="registered as pipeline.Metrics"):
            log.log("/metrics", {}, "pipeline.Error")
        with pytest.raises(ValueError, match="unknown schema"):
            log.log("/x", {}, "pipeline.Nope")
        with pytest.raises(ValueError, match="uint8"):
            log.grid("/grid", np.zeros((2, 2), np.float32), 0.05, (0.0, 0.0))
        with pytest.raises(ValueError, match="RGB"):
            log.image("/img", np.zeros((2, 2), np.uint8))
    with pytest.raises(ValueError, match="after close"):
        log.metrics({})


def test_inspect_report(full_log, capsys):
    path, hashes = full_log
    assert inspect_main(path) == 0
    out = capsys.readouterr().out
    assert "stage:         segment" in out and "state:         complete" in out and "seed:          7" in out
    assert "min_aisle_m: 1.2" in out and "layout: demo" in out  # config keys, as YAML
    assert hashes["map"] in out and hashes["tasks"] in out and "missing" in out
    assert re.search(r"/train/progress\s+4\s+pipeline.Progress", out)
    assert re.search(r"/grid\s+2\s+foxglove.Grid", out)
    assert "per_zone.a: 1" in out and "coverage: 0.93" in out  # final metrics, flattened
    assert "status:        ok" in out and "warning: aisle 3" in out


@pytest.mark.parametrize("content", [None, b"", b"hello, not an mcap\n", b"\x89MCAP"])
def test_inspect_unreadable_file(tmp_path, capsys, content):
    path = tmp_path / "bad.mcap"
    if content is not None:
        path.write_bytes(content)
    assert inspect_main(path) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"inspect: {path}: ") and err.count("\n") == 1 and "Traceback" not in err


def test_code_version_never_raises(monkeypatch):
    assert isinstance(audit.code_version(), str) and audit.code_version()

    def no_git(*args, **kwargs):
        raise FileNotFoundError("git")

    monkeypatch.setattr(audit.subprocess, "run", no_git)
    assert audit.code_version() == "unknown"


def test_sha256():
    assert audit.sha256_bytes(b"abc") == hashlib.sha256(b"abc").hexdigest()


# ---------------------------------------------------------------- inspect --recover

WRITE_AND_HANG = """
import sys, time
from pathlib import Path
from pipeline.audit import AuditLog
log = AuditLog(Path(sys.argv[1]), "train", {"epochs": 2}, seed=3)
for step in range(int(sys.argv[2])):
    log.progress("/train/progress", step, loss=1.0 / (step + 1))
print("ready", log.path, flush=True)
time.sleep(60)
"""


def assert_foxglove_opens(path: Path) -> list:
    """What Foxglove needs: mcap's reader finds the summary and reads every message through it."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None, f"{path}: no summary"
        messages = [(channel.topic, message.data) for _, channel, message in reader.iter_messages()]
    assert summary.statistics.message_count == len(messages)
    return messages


def test_recover_a_log_left_by_a_process_killed_with_sigkill(tmp_path, cli):
    import os
    import signal
    import subprocess
    import sys
    p = subprocess.Popen([sys.executable, "-c", WRITE_AND_HANG, str(tmp_path / "logs"), "40"],
                         cwd=Path(__file__).resolve().parents[1], stdout=subprocess.PIPE, text=True)
    try:
        word, path = p.stdout.readline().split()
        assert word == "ready"
    finally:
        os.kill(p.pid, signal.SIGKILL)                      # a real kill: no close(), no footer
        p.wait()
    unfinished = read_log(Path(path))
    assert not unfinished["complete"] and unfinished["topics"] == {"/run": 1, "/train/progress": 40}
    with open(path, "rb") as f:
        with pytest.raises(Exception):
            make_reader(f).get_summary()  # what Foxglove is given before the recovery: unreadable
    out = tmp_path / "recovered.mcap"
    ran = cli("inspect", "--recover", path, out)
    assert ran.returncode == 0, ran.stderr
    assert "recovered 41 messages" in ran.stdout and "unfinished" in ran.stdout
    messages = assert_foxglove_opens(out)
    assert len(messages) == sum(unfinished["topics"].values())
    recovered = read_log(out)
    assert recovered["complete"] and recovered["topics"] == unfinished["topics"]
    assert recovered["metadata"] == unfinished["metadata"] and recovered["schemas"] == unfinished["schemas"]
    assert recovered["messages"] == unfinished["messages"]
    assert [p.name for p in tmp_path.iterdir() if ".tmp-" in p.name] == []


def test_recover_a_file_cut_mid_record_keeps_its_prefix(full_log, tmp_path, cli):
    data = full_log[0].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:len(data) // 2])
    prefix = read_log(cut)
    assert not prefix["complete"] and prefix["topics"]
    out = tmp_path / "out.mcap"
    assert cli("inspect", "--recover", cut, out).returncode == 0
    messages = assert_foxglove_opens(out)
    assert len(messages) == sum(prefix["topics"].values())
    recovered = read_log(out)
    assert recovered["complete"] and recovered["topics"] == prefix["topics"]
    assert recovered["messages"] == prefix["messages"] and recovered["metadata"] == prefix["metadata"]
    whole = tmp_path / "whole.mcap"                         # a finished log copies whole
    assert cli("inspect", "--recover", full_log[0], whole).returncode == 0
    assert len(assert_foxglove_opens(whole)) == 15


@pytest.mark.parametrize("case", ["missing", "empty", "not mcap", "magic only", "out exists", "no out"])
def test_recover_refuses_bad_input(tmp_path, cli, full_log, case):
    src, out = tmp_path / "in.mcap", tmp_path / "out.mcap"
    content = {"empty": b"", "not mcap": b"hello, not an mcap\n", "magic only": audit.MAGIC}.get(case)
    if content is not None:
        src.write_bytes(content)
    if case in ("out exists", "no out"):
        src = full_log[0]
    if case == "out exists":
        out.write_bytes(b"keep me")
    args = ("inspect", "--recover", src) if case == "no out" else ("inspect", "--recover", src, out)
    ran = cli(*args)
    assert ran.returncode == 2, (case, ran.stdout, ran.stderr)
    if case == "no out":                                    # argparse's usage error, with its usage lines
        assert "--recover: expected 2 arguments" in ran.stderr and "Traceback" not in ran.stderr
        return
    assert len(ran.stderr.strip().splitlines()) == 1 and "Traceback" not in ran.stderr, ran.stderr
    named = out if case == "out exists" else src
    assert str(named) in ran.stderr, ran.stderr
    assert (out.read_bytes() == b"keep me") if case == "out exists" else not out.exists()
    assert [p.name for p in tmp_path.iterdir() if ".tmp-" in p.name] == []
