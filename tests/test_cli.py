"""End-to-end smoke test of the command line on the committed paper_two_aisle layout: ingest, segment,
scenarios at small sizes and inspect of every log, into a temporary artifacts root; the layout folder
is input only and stays as it was. That one test starts `python -m pipeline` as a user does (a fresh
interpreter for the first stage, a bad input refused without a traceback); the rest run main() in-process."""
from __future__ import annotations

import hashlib
import re

import numpy as np
import pytest

from conftest import PAPER_LAYOUT, files_under, run_cli

STAGE_TOPICS = {   # stage: topics its log must hold
    "ingest": ["/grid", "/inputs", "/metrics", "/run", "/run_end"],
    "segment": ["/inputs", "/metrics", "/preview", "/regions", "/run", "/run_end"],
    "scenarios": ["/dataset", "/inputs", "/metrics", "/run", "/run_end", "/samples/s1", "/samples/s2"],
}


@pytest.mark.slow
def test_ingest_segment_scenarios_inspect(tmp_path, cli):
    layout_before = files_under(PAPER_LAYOUT)
    art = tmp_path / "artifacts"
    steps = [("ingest", []), ("segment", []), ("scenarios", ["--train", "64", "--test", "32"])]
    for k, (stage, extra) in enumerate(steps):             # the first in a fresh interpreter, as a user runs it
        result = (run_cli if k == 0 else cli)("--artifacts", art, stage, PAPER_LAYOUT, *extra)
        assert result.returncode == 0, (stage, result.stderr)
        assert result.stdout.startswith(f"{stage} paper_two_aisle")
    assert "operating area 156 cells, 64 tasks in 2 aisles" in cli("--artifacts", art, "ingest", PAPER_LAYOUT).stdout
    out = art / "paper_two_aisle"
    produced = files_under(out)
    for name in ("layout.npz", "segment.npz", "segment.png", "scenarios/s1-train.npz", "scenarios/s1-test.npz",
                 "scenarios/s2-train.npz", "scenarios/s2-test.npz", "scenarios/s1-samples.png",
                 "scenarios/s2-samples.png"):
        assert name in produced, name
    with np.load(out / "scenarios" / "s2-test.npz") as z:
        assert z["pending"].shape == (32, 5)
    logs = sorted((n for n in produced if n.startswith("logs/")), key=lambda n: n.split("-", 1)[1])  # by time
    assert [re.match(r"logs/(\w+)-", n).group(1) for n in logs] == ["ingest", "segment", "scenarios", "ingest"]

    for name in logs[:3]:
        stage = re.match(r"logs/(\w+)-", name).group(1)
        result = cli("inspect", out / name)
        assert result.returncode == 0, result.stderr
        report = result.stdout
        assert f"file:          {out / name}" in report
        assert "state:         complete" in report
        assert re.search(rf"^stage:\s+{stage}$", report, re.M)
        assert re.search(r"^status:\s+ok \(finished ", report, re.M)
        topics = re.findall(r"^  (/\S+)\s+\d+  \S+$", report, re.M)
        assert topics == STAGE_TOPICS[stage], (stage, topics)
        if stage == "ingest":                              # every input, with its SHA-256
            for name in ("layout.yaml", "map.yaml", "tasks.yaml", "map.pgm"):
                sha = hashlib.sha256((PAPER_LAYOUT / name).read_bytes()).hexdigest()
                assert f"  {sha}  {PAPER_LAYOUT / name}" in report, name

    # A bad input through the real entry point: one 'error: ' line and exit 2, no traceback.
    missing = tmp_path / "no_such_layout"
    result = run_cli("--artifacts", art, "ingest", missing)
    assert result.returncode == 2 and result.stdout == "", result.stderr
    assert "Traceback" not in result.stderr
    (line,) = result.stderr.splitlines()
    assert line.startswith(f"error: {missing}")
    assert files_under(PAPER_LAYOUT) == layout_before          # inputs are never written


def test_inspect_of_a_refused_run_shows_the_error(tmp_path, cli):
    art = tmp_path / "artifacts"
    result = cli("--artifacts", art, "segment", PAPER_LAYOUT)     # no ingest yet: no layout.npz
    assert result.returncode == 2 and result.stderr.startswith("error: ") and "layout.npz: not found" in result.stderr
    (log,) = (art / "paper_two_aisle" / "logs").iterdir()
    report = cli("inspect", log).stdout
    assert re.search(r"^stage:\s+segment$", report, re.M)
    assert re.search(r"^status:\s+error ", report, re.M)
    assert "errors:\n  LayoutError: " in report and "layout.npz: not found" in report


def test_inspect_of_a_missing_file(tmp_path, cli):
    result = cli("inspect", tmp_path / "nothing.mcap")
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr.startswith("inspect: ") and len(result.stderr.splitlines()) == 1


def test_dispatch_simulate_serve_take_the_layout_positionally_or_as_an_option(tmp_path, cli):
    states = tmp_path / "states.jsonl"
    states.write_text('{"vehicle": {"x": 3.0, "y": 10.0}, "pending": ["T001", "T040"], "destinations": ["T002"]}\n')
    art = tmp_path / "art"
    positional = cli("--artifacts", art, "dispatch", PAPER_LAYOUT, "--policy", "oracle", "--states", states)
    option = cli("--artifacts", art, "dispatch", "--layout", PAPER_LAYOUT, "--policy", "oracle", "--states", states)
    assert positional.returncode == option.returncode == 0, positional.stderr + option.stderr
    assert positional.stdout == option.stdout and '"task": "T040"' in positional.stdout
    for command, *extra in (("dispatch", "--policy", "oracle", "--states", states), ("simulate",), ("serve",)):
        missing = cli("--artifacts", art, command, *extra)
        assert missing.returncode == 2 and missing.stdout == ""
        assert f"error: {command}: the layout folder is missing; expected `{command} LAYOUT`" in missing.stderr
        two = cli("--artifacts", art, command, PAPER_LAYOUT, "--layout", tmp_path / "other", *extra)
        assert two.returncode == 2 and "two layout folders" in two.stderr


def test_every_settings_flag_shows_the_settings_field_and_its_default(capsys):
    """A flag that sets a setting takes its help and default from the field (STYLE.md habit 11): read
    here from Settings() and the schema, so --help and docs/configuration.md cannot drift apart."""
    import pytest
    from pipeline.__main__ import COMMANDS, main
    from pipeline.config.flags import Setting
    from pipeline.config import Settings, schema
    flags = 0
    for command in COMMANDS:
        with pytest.raises(SystemExit) as exc:
            main([command.name, "--help"])
        assert exc.value.code == 0
        text = " ".join(capsys.readouterr().out.split())
        for a in (a for a in command.args if isinstance(a, Setting)):
            section, _, name = a.key.rpartition(".")            # "scenarios[i].train": the Scenario class
            node = schema()["$defs"][section.removesuffix("s[i]").capitalize()] if section else schema()
            field = node["properties"][name]
            owner = Settings().scenarios[0] if section == "scenarios[i]" else getattr(Settings(), section, Settings())
            doc, value = " ".join(field["description"].split()), getattr(owner, name)
            default = ",".join(map(str, value)) if isinstance(value, list) else str(value)
            assert f"{doc} (settings {a.key}; default {default})" in text, (command.name, a.flag)
            flags += 1
    assert flags >= 20
