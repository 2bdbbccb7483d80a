"""`make layout` (pipeline.onboard.run) on a tiny layout: a first run runs every stage, a second one
none, and after a change exactly the stages whose inputs changed: a layout file reruns everything
from ingest on; an edit of a module a stage imports reruns that stage (and nothing its unchanged
outputs feed). The first run is the session's `onboarded` fixture; each test changes its own copy."""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import REPO
from pipeline import onboard
from pipeline.artifacts import layout_fingerprint
from pipeline.audit import codehash, log_pattern

pytestmark = pytest.mark.slow          # the session's `onboarded` fixture trains the tiny model


def stages_in(printed: str) -> tuple[list[str], list[str]]:
    """(stages run, stages skipped as up to date), in the order onboard printed them."""
    ran = re.findall(r"^\[(\w+)\]$", printed, re.M)
    skipped = re.findall(r"^\[(\w+)\] up to date, skipped$", printed, re.M)
    return ran, skipped


def run_in(root: Path, monkeypatch, capsys) -> tuple[int, str]:
    """`make layout LAYOUT=layouts/tiny` in the repository-like root: (return code, what it printed)."""
    monkeypatch.chdir(root)
    capsys.readouterr()
    code = onboard.run(Path("layouts/tiny"), Path("artifacts"))
    return code, capsys.readouterr().out


def test_a_first_run_runs_every_stage_and_writes_the_stamps_and_the_report(onboarded):
    root, printed, code = onboarded
    assert code == 0, printed
    assert stages_in(printed) == (list(onboard.STAGES), [])
    out = root / "artifacts" / "tiny"
    assert sorted(json.loads((out / "stamps.json").read_text())) == sorted(onboard.STAGES)
    assert (out / "report" / "index.md").is_file() and (out / "promoted" / "card.json").is_file()
    assert f"[report] {Path('artifacts/tiny/report/index.md')}" in printed
    assert re.search(r"^layout tiny: promoted in \d+ s \(ingest \d+ s, ", printed, re.M)


def test_a_second_run_skips_every_stage(onboarded_copy, monkeypatch, capsys):
    stamps = (onboarded_copy / "artifacts/tiny/stamps.json").read_bytes()
    code, printed = run_in(onboarded_copy, monkeypatch, capsys)
    assert code == 0, printed
    assert stages_in(printed) == ([], list(onboard.STAGES))
    assert (onboarded_copy / "artifacts/tiny/stamps.json").read_bytes() == stamps
    assert "layout tiny: promoted in" in printed          # the report is rebuilt from what is there


def test_a_run_reads_each_input_file_once_going_down_the_layers(onboarded_copy, monkeypatch, capsys):
    """Issue 34 (STYLE.md, habit 13), in the run that skips every stage: each of the layout's input files and
    the promoted card is opened once (the settings and map.yaml parsed from the bytes that are hashed, ingest's
    and the gate's fingerprints sharing the hashes, the card read once for the adapt check, the gate and the
    report), and in the layers' order: the settings, map.yaml, the other layout files, then the artifacts."""
    import builtins
    import io
    import os
    from pipeline.artifacts.provenance import layout_input_files
    layout, out = onboarded_copy / "layouts/tiny", onboarded_copy / "artifacts/tiny"
    inputs = [*layout_input_files(layout).values(), out / "promoted/card.json"]
    assert [f.name for f in inputs] == ["map.yaml", "tasks.yaml", "map.pgm", "layout.yaml", "card.json"]
    opened = []
    real_open = builtins.open

    def counting_open(file, mode="r", *args, **kwargs):
        if isinstance(file, (str, os.PathLike)) and "r" in mode:
            opened.append(Path(file).resolve())
        return real_open(file, mode, *args, **kwargs)
    with monkeypatch.context() as patched:
        patched.setattr(builtins, "open", counting_open)
        patched.setattr(io, "open", counting_open)              # pathlib's read_bytes and read_text open through it
        code, printed = run_in(onboarded_copy, monkeypatch, capsys)
    assert code == 0, printed
    assert stages_in(printed) == ([], list(onboard.STAGES))
    assert {f.name: opened.count(f.resolve()) for f in inputs} == {f.name: 1 for f in inputs}
    order = [opened.index(f.resolve()) for f in (layout / "layout.yaml", layout / "map.yaml", layout / "tasks.yaml",
                                                 layout / "map.pgm", out / "stamps.json", out / "promoted/card.json")]
    assert order == sorted(order)


def test_a_file_hashed_once_in_a_run_is_read_again_once_a_stage_rewrote_it(tmp_path):
    import hashlib
    import os

    from pipeline.artifacts.atomic import write_text
    from pipeline.artifacts.filehashes import FileHashes
    f, hashes = tmp_path / "layout.npz", FileHashes()
    assert hashes.sha256(f) is None and hashes.read(f) is None            # missing: the fingerprint's <missing>
    f.write_bytes(b"one")
    assert hashes.sha256(f) == hashlib.sha256(b"one").hexdigest() and hashes.read(f) == b"one"
    write_text(f, "two")                        # written as a stage writes, renamed over it: another identity
    assert hashes.read(f) == b"two"
    before = os.stat(f)
    f.write_bytes(b"3rd")                       # rewritten in place to the same size and time stamps
    os.utime(f, ns=(before.st_atime_ns, before.st_mtime_ns))
    assert hashes.read(f) == b"two"             # its identity is the one read ...
    hashes.forget([f])                          # ... so what a stage that ran writes is forgotten as well
    assert hashes.read(f) == b"3rd" and hashes.sha256(f) == hashlib.sha256(b"3rd").hexdigest()


def test_a_stage_whose_outputs_are_gone_runs_again(onboarded_copy, monkeypatch, capsys):
    # Stamps say "up to date", but train/s1/model.pt was deleted: train runs again (from its finished
    # checkpoint) instead of being skipped, and the stages after it find what they read.
    out = onboarded_copy / "artifacts/tiny"
    (out / "train/s1/model.pt").unlink()
    code, printed = run_in(onboarded_copy, monkeypatch, capsys)
    assert code == 0, printed
    assert f"[train] up to date but {Path('artifacts/tiny/train/s1/model.pt')} is missing: running it again" in printed
    assert (out / "train/s1/model.pt").is_file()


def test_a_fresh_clone_that_trains_the_same_weights_keeps_the_committed_card(onboarded_copy, monkeypatch, capsys):
    # A fresh clone has only the committed promoted/ folder. Trained again, the same seeds give the same
    # weights: the gate keeps the folder byte for byte (no new date or code version in the card, no
    # promoted.prev/), and `make layout` says so and exits 0, with STRICT=1 too.
    import shutil
    out = onboarded_copy / "artifacts/tiny"
    for child in out.iterdir():
        if child.name != "promoted":
            shutil.rmtree(child) if child.is_dir() else child.unlink()
    card = (out / "promoted/card.json").read_bytes()
    monkeypatch.chdir(onboarded_copy)
    capsys.readouterr()
    code = onboard.run(Path("layouts/tiny"), Path("artifacts"), strict=True)
    printed = capsys.readouterr().out
    assert code == 0, printed
    assert stages_in(printed)[0] == list(onboard.STAGES)
    assert (out / "promoted/card.json").read_bytes() == card
    assert not (out / "promoted.prev").exists()
    assert "layout tiny: the promoted model is the one trained (the same weights); kept it as it is" in printed
    assert "gate" in json.loads((out / "stamps.json").read_text())          # a second run skips the gate too


def test_a_card_written_before_a_setting_was_added_still_names_the_same_model():
    # A setting added to the code since the card was written, at its default, is the same training; at
    # another value, or where the card names it with another value, it is not.
    from pipeline.config import Settings
    from pipeline.stages.gate import SAME_MODEL_KEYS, same_model
    config = json.loads(json.dumps(Settings().to_dict()))
    card = {"config": config, "scenarios": {"s1": {"metrics": {"model_sha256": "w"}}}}
    models = {"s1": Path("model.pt")}

    def promoted(edit):
        old = json.loads(json.dumps({k: card.get(k) for k in SAME_MODEL_KEYS}))
        edit(old["config"])
        return {"weights": {"model-s1.pt": "w"}, **old}
    assert same_model(card, models, promoted(lambda c: None))
    older = promoted(lambda c: (c["train"].pop("head"), c.pop("retrain")))
    assert same_model(card, models, older)
    assert not same_model({**card, "config": {**config, "train": {**config["train"], "head": 128}}}, models, older)
    assert not same_model(card, models, promoted(lambda c: c["train"].update(head=128)))
    assert not same_model(card, models, promoted(lambda c: c.update(seed=7)))


def test_a_comment_in_tasks_yaml_reruns_ingest_and_the_gate_only(onboarded_copy, monkeypatch, capsys):
    tasks = onboarded_copy / "layouts/tiny/tasks.yaml"
    layout_npz = (onboarded_copy / "artifacts/tiny/layout.npz").read_bytes()
    tasks.write_text("# the same slots, one comment line more\n" + tasks.read_text())
    code, printed = run_in(onboarded_copy, monkeypatch, capsys)
    assert code == 0, printed
    # ingest writes the same layout.npz (bytes), so segment, scenarios, train and evaluate are skipped;
    # the gate reruns, as it records the layout files' SHA-256 in the card
    assert (onboarded_copy / "artifacts/tiny/layout.npz").read_bytes() == layout_npz
    assert stages_in(printed) == (["ingest", "gate"], ["segment", "scenarios", "train", "evaluate"])


def test_after_make_layout_the_card_names_the_layout_as_it_is(onboarded_copy, monkeypatch, capsys):
    tasks = onboarded_copy / "layouts/tiny/tasks.yaml"
    tasks.write_text("# the same slots, one comment line more\n" + tasks.read_text())
    # layout.npz comes out the same, so only ingest and the gate (which stamps the layout files) rerun
    code, printed = run_in(onboarded_copy, monkeypatch, capsys)
    assert code == 0, printed
    card = json.loads((onboarded_copy / "artifacts/tiny/promoted/card.json").read_text())
    assert card["layout_inputs"] == layout_fingerprint(onboarded_copy / "layouts/tiny")


# The two tests that read `make layout`'s run after the last slot is dropped from tasks.yaml share that run
# (slot_fewer): `make test` sends both to one worker, which makes it once.
SLOT_FEWER = pytest.mark.xdist_group("slot_fewer")


@pytest.fixture(scope="module")
def slot_fewer(onboarded, tmp_path_factory):
    """A copy of the onboarded root with its last slot (T064) dropped from tasks.yaml, taken through `make
    layout` once: (root, what that run printed). A test that runs it again works on a copy of its own."""
    import contextlib
    import io
    import shutil
    root = Path(shutil.copytree(onboarded[0], tmp_path_factory.mktemp("slot_fewer") / "repo", symlinks=True))
    _drop_last_slot(root)
    printed = io.StringIO()
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(printed):
        mp.chdir(root)
        onboard.run(Path("layouts/tiny"), Path("artifacts"))     # promoted or not: this tiny model is a coin toss
    return root, printed.getvalue()


@SLOT_FEWER
def test_a_slot_fewer_in_tasks_yaml_reruns_every_stage(slot_fewer):
    _, printed = slot_fewer
    assert stages_in(printed) == (list(onboard.STAGES), [])
    assert "ingest tiny: " in printed and "63 tasks in 2 aisles" in printed


def test_an_edited_module_reruns_the_stages_that_import_it(onboarded_copy, monkeypatch, capsys, tmp_path):
    """The code part of a stamp is codehash.code_sha256 over the stage's imports, read from the source:
    here pipeline/core/segmentation.py is read with one comment line more, as after an edit."""
    edited_module = "pipeline.core.segmentation"
    edited = tmp_path / "segmentation.py"
    edited.write_bytes(codehash.source_of(edited_module).read_bytes() + b"\n# an edit\n")
    real_source_of = codehash.source_of
    monkeypatch.setattr(codehash, "source_of", lambda m: edited if m == edited_module else real_source_of(m))
    importing = [s for s in onboard.STAGES if edited_module in codehash.closure(f"pipeline.stages.{s}")]
    assert "segment" in importing and "ingest" not in importing and "train" not in importing
    code, printed = run_in(onboarded_copy, monkeypatch, capsys)
    assert code == 0, printed
    # segment writes the same segment.npz again (deterministic), so train and what follows stay skipped
    assert stages_in(printed) == (importing, [s for s in onboard.STAGES if s not in importing])


# ---------------------------------------------------------------- adapting instead of starting over

def _drop_last_slot(root: Path) -> None:
    tasks = root / "layouts/tiny/tasks.yaml"
    text = tasks.read_text()
    last = next(line for line in text.splitlines() if "id: T064" in line)
    tasks.write_text(text.replace(last + "\n", ""))


def _adapt_messages(out: Path) -> list[dict]:
    from pipeline.audit import read_log
    (log,) = sorted((out / "logs").glob(log_pattern("train")))[-1:]
    return read_log(log)["messages"].get("/train/adapt", [])


@SLOT_FEWER
def test_a_changed_layout_says_so_and_adapts_from_its_promoted_model(slot_fewer, tmp_path, monkeypatch, capsys):
    import shutil
    root, printed = slot_fewer
    out = root / "artifacts/tiny"
    assert re.search(r"^\[adapt\] the layout changed since its promoted model \(tasks.yaml differ", printed, re.M)
    said = re.search(r"adapting from \S+model-s1.pt: ([\d,]+) parameters kept, ([\d,]+) remapped "
                     r"\(63 of 63 slots kept their ids\), ([\d,]+) re-initialised", printed)
    assert said, printed
    kept, remapped, reinit = (int(g.replace(",", "")) for g in said.groups())
    assert kept > 0 and remapped > 0                   # the trunk as it was; the slot and cell rows by id
    (msg,) = _adapt_messages(out)
    assert msg["metrics"]["kept"] == kept and msg["metrics"]["remapped"] == remapped
    assert msg["metrics"]["reinitialised"] == reinit and msg["metrics"]["layout_changed"] is True
    assert "up to 4 epochs" in printed                 # train.fine_tune_epochs, not train.epochs
    # the next run does not train again from the same start model, promoted or not
    _, again = run_in(Path(shutil.copytree(root, tmp_path / "repo", symlinks=True)), monkeypatch, capsys)
    assert "[train] up to date, skipped" in again


def test_a_training_setting_changed_trains_anew_instead_of_adapting(onboarded_copy, monkeypatch, capsys):
    # layout.yaml differs from the card's, but the layout (cells, slots, docks) does not: nothing to adapt
    layout = onboarded_copy / "layouts/tiny"
    settings = yaml.safe_load((layout / "layout.yaml").read_text())
    settings.setdefault("train", {})["weight_decay"] = 2e-4
    (layout / "layout.yaml").write_text(yaml.safe_dump(settings))
    _, printed = run_in(onboarded_copy, monkeypatch, capsys)
    assert "[adapt]" not in printed and "fine-tuning from" not in printed and "adapting from" not in printed
    assert "[train] up to date" not in printed         # the setting is new: it trains, from scratch


def test_the_layout_digest_follows_the_layout_not_the_file(onboarded_copy, tmp_path):
    from pipeline.artifacts import load_layout, save_layout
    from pipeline.core.grid import layout_digest
    grid = load_layout(onboarded_copy / "artifacts/tiny/layout.npz")
    before = layout_digest(grid)
    save_layout(grid, tmp_path / "again.npz")           # written again: the same layout
    assert layout_digest(load_layout(tmp_path / "again.npz")) == before
    grid.cells = grid.cells.copy()
    grid.cells.flat[np.flatnonzero(grid.cells.ravel())[0]] = 0     # one drivable cell blocked
    assert layout_digest(grid) != before


def test_layout_from_another_layout_starts_from_its_promoted_model(onboarded_copy, monkeypatch, capsys):
    import shutil
    shutil.copytree(onboarded_copy / "layouts/tiny", onboarded_copy / "layouts/other")
    (onboarded_copy / "layouts/tiny").rename(onboarded_copy / "layouts/tiny_moved")   # X is read from its artifacts
    monkeypatch.chdir(onboarded_copy)
    capsys.readouterr()
    onboard.run(Path("layouts/other"), Path("artifacts"), source="tiny")
    printed = capsys.readouterr().out
    assert "[adapt] starting from artifacts/tiny/promoted (--from tiny)" in printed
    # the same slots at the same places: every weight fits, and the slot and cell rows come over as they were
    assert re.search(r"fine-tuning from \S+: [\d,]+ parameters kept, 0 remapped \(64 of 64 slots kept "
                     r"their ids\), 0 re-initialised", printed), printed


def test_layout_from_a_layout_without_a_promoted_model_is_refused_in_one_line(onboarded_copy, monkeypatch):
    monkeypatch.chdir(onboarded_copy)
    from pipeline.config import LayoutError
    with pytest.raises(LayoutError, match=r"--from nowhere: no promoted model found .*expected a layout whose"):
        onboard.run(Path("layouts/tiny"), Path("artifacts"), source="nowhere")


def test_changed_files_names_the_files_that_differ_from_the_card(onboarded_copy):
    from pipeline.artifacts import changed_inputs              # onboard's changed_files, kept in one place
    layout = onboarded_copy / "layouts/tiny"
    card = json.loads((onboarded_copy / "artifacts/tiny/promoted/card.json").read_text())
    assert changed_inputs(layout, card) == []
    (layout / "tasks.yaml").write_text((layout / "tasks.yaml").read_text() + "# edited\n")
    assert changed_inputs(layout, card) == ["tasks.yaml"]


def test_the_docs_table_of_the_stage_graph_is_the_graph():
    from pipeline.stages import graph_markdown
    text = (REPO / "docs" / "pipeline.md").read_text()
    assert graph_markdown() in text, "docs/pipeline.md's stage table is stale: paste pipeline.stages.graph_markdown()"


def test_the_skip_rule_reads_the_graph(tmp_path):
    # every output the graph declares is one the skip rule checks, and only those
    from pipeline.stages import GRAPH
    outs = onboard.stage_outputs(tmp_path, ["s1", "s2"])
    assert list(outs) == [st.name for st in GRAPH]
    assert outs["scenarios"] == [tmp_path / "scenarios/s1-train.npz", tmp_path / "scenarios/s2-train.npz",
                                 tmp_path / "scenarios/s1-test.npz", tmp_path / "scenarios/s2-test.npz"]
    assert outs["gate"] == [tmp_path / "gate.json"]


def test_a_run_that_keeps_the_promoted_model_says_why_without_fail_and_without_redraws(onboarded_copy):
    """Issue 39: `make layout` redirected to a file, as CI and schedulers run it, where the new model clears its
    own bars but not the comparison with a better promoted one: no FAIL, no progress-bar redraws (carriage
    returns), and a last line that says what was kept and why."""
    import subprocess
    import sys
    out = onboarded_copy / "artifacts/tiny"
    card_path = out / "promoted/card.json"
    card = json.loads(card_path.read_text())
    metrics = card["scenarios"]["s1"]["metrics"]                  # the promoted model, made better than any tiny one
    metrics.update(accuracy_pending=1.0, tisa_model=metrics["tisa_oracle"])
    card_path.write_text(json.dumps(card))
    layout = onboarded_copy / "layouts/tiny"
    settings = yaml.safe_load((layout / "layout.yaml").read_text())
    settings["train"]["lr"] = 0.011                               # other weights, as good as the first run's
    (layout / "layout.yaml").write_text(yaml.safe_dump(settings))
    log = onboarded_copy / "layout.log"
    with open(log, "w") as f:
        ran = subprocess.run([sys.executable, "-m", "pipeline", "layout", "layouts/tiny"], cwd=onboarded_copy,
                             stdout=f, stderr=subprocess.STDOUT, timeout=600)
    text = log.read_text()
    assert ran.returncode == 0, text
    assert "\r" not in text and "FAIL" not in text, text
    assert re.search(r"^gate tiny s1: not better than the promoted model: accuracy 0\.\d{5,} against its 1\.0{5,} less "
                     r"2 standard errors, 0\.\d{5,}", text, re.M), text
    assert re.match(r"layout tiny: kept the promoted model: the new one is not better than it beyond the noise of the "
                    r"comparison \(s1: accuracy .* standard errors, .*\) in \d+ s", text.splitlines()[-1]), text
    assert json.loads(card_path.read_text()) == card               # kept: the promoted folder as it was
