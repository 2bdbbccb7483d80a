"""The settings overrides each command builds from its flags (pipeline.config.flags): what load_settings
receives, caught at the merge of the overrides into layout.yaml's tree, before the command does anything
else. Pinned on the overrides the commands built before they shared one builder (issue 34)."""
from __future__ import annotations

import pytest

from conftest import PAPER_LAYOUT
from pipeline.audit import log_pattern

L = str(PAPER_LAYOUT)                  # the paper's scenarios: s1 (4 vehicles, 3 pending), s2 (4, 5)
SCENARIO_S1 = {"name": "s1", "vehicles": 4, "pending": 3}
SCENARIO_S2 = {"name": "s2", "vehicles": 4, "pending": 5}

CASES = [
    (["pretrain", "{tmp}/pre", "--floors", "3", "--epochs", "2", "--heldout", "1", "--states", "40"],
     {"pretrain": {"floors": 3, "epochs": 2, "heldout": 1, "states": 40}}),
    (["pretrain", "{tmp}/pre", "--ray", "off"], {}),
    (["propose", L, "--pitch", "1.5", "--rack-depth", "0.5", "2.5", "--roi", "0", "0", "10", "10",
      "--orientation", "auto", "--standoff", "0.2"],
     {"propose": {"slot_pitch": 1.5, "rack_depth": [0.5, 2.5], "roi": [0.0, 0.0, 10.0, 10.0],
                  "orientation": "auto", "standoff": 0.2}}),
    (["propose", L, "--orientation", "90"], {"propose": {"orientation": 90.0}}),
    (["coverage", L, "--states", "300", "--pending", "5,1", "--fleets", "8"],
     {"coverage": {"states": 300, "pending": [5, 1], "fleets": [8]}}),
    (["coverage", L, "--fleets", "2,4"], {"coverage": {"fleets": [2, 4]}}),
    (["coverage", L], {}),
    (["retrain", L, "--rounds", "2", "--select", "random", "--budget", "50"],
     {"retrain": {"rounds": 2, "select": "random", "budget": 50}}),
    (["retrain", L, "--budget", "7"], {"retrain": {"budget": 7}}),
    (["retrain", L], {}),
    (["scenarios", L], {}),
    (["scenarios", L, "--seed", "3"], {"seed": 3}),
    (["scenarios", L, "--train", "100", "--test", "50"],      # every scenario of the layout, resized
     {"scenarios": [{**SCENARIO_S1, "train": 100, "test": 50}, {**SCENARIO_S2, "train": 100, "test": 50}]}),
    (["scenarios", L, "--test", "20", "--seed", "0"],
     {"seed": 0, "scenarios": [{**SCENARIO_S1, "test": 20}, {**SCENARIO_S2, "test": 20}]}),
    (["scenarios", L, "--pending", "7", "--train", "100", "--seed", "1"],   # one scenario, named after them
     {"seed": 1, "scenarios": [{"name": "v4p7", "vehicles": 4, "pending": 7, "train": 100}]}),
    (["scenarios", L, "--vehicles", "6"], {"scenarios": [{"name": "v6p3", "vehicles": 6, "pending": 3}]}),
    (["scenarios", L, "--vehicles", "2", "--pending", "1", "--test", "9"],
     {"scenarios": [{"name": "v2p1", "vehicles": 2, "pending": 1, "test": 9}]}),
    (["serve", L, "--port", "9001", "--host", "0.0.0.0", "--rotate-seconds", "5", "--max-body-bytes", "100"],
     {"serve": {"port": 9001, "host": "0.0.0.0", "rotate_seconds": 5.0, "max_body_bytes": 100}}),
    (["serve", "--layout", L, "--check-seconds", "0"], {"serve": {"check_seconds": 0.0}}),
    (["serve", L], {}),
    # one shift: --seed is the run's seed, --seeds is not read
    (["simulate", L, "--vehicles", "6", "--hours", "0.5", "--rate", "90", "--seed", "4", "--seeds", "3",
      "--battery", "on", "--traffic-rule", "aisle_exclusive", "--scene-seconds", "0", "--priority-share", "0.2",
      "--urgent-share", "0.1", "--policy", "std"],
     {"seed": 4, "simulate": {"vehicles": 6, "hours": 0.5, "task_rate_per_hour": 90.0, "battery": True,
                              "traffic_rule": "aisle_exclusive", "scene_seconds": 0.0, "priority_share": 0.2,
                              "urgent_share": 0.1}}),
    (["simulate", L, "--seed", "4"], {"seed": 4}),
    (["simulate", L, "--battery", "off"], {"simulate": {"battery": False}}),
    (["simulate", L], {}),
    # --compare and --sweep: seeds 0..seeds-1, so --seed is not read
    (["simulate", L, "--compare", "--seeds", "3", "--seed", "4", "--hours", "0.5"],
     {"simulate": {"hours": 0.5, "seeds": 3}}),
    (["simulate", L, "--sweep", "--rate", "30", "--vehicles", "2"],
     {"simulate": {"task_rate_per_hour": 30.0, "vehicles": 2}}),
    (["simulate", L, "--compare", "--seed", "4"], {}),
]


class Stop(Exception):
    """Raised where load_settings merges the command line's overrides: the command goes no further."""


@pytest.mark.parametrize("argv, expected", CASES, ids=[" ".join(a[:1] + [x for x in a[1:] if x.startswith("--")])
                                                        for a, _ in CASES])
def test_each_command_builds_the_overrides_it_built_before(argv, expected, tmp_path, monkeypatch):
    from pipeline.__main__ import main
    from pipeline.config import load
    seen, merge = [], load.merge

    def caught(base, over):
        # the outermost merge of a load_settings call (merge recurses through this name too); the first with
        # overrides ends the command (a command that reads the layout's own settings first, as scenarios does to
        # resize them, merges nothing then); a command given no settings flag ends at its first
        seen.append(over)
        if over or not expected:
            raise Stop
        return merge(base, over)

    monkeypatch.setattr(load, "merge", caught)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(Stop):
        main(["--artifacts", str(tmp_path / "art"), *[a.format(tmp=tmp_path) for a in argv]])
    assert seen[-1] == expected
    assert not (tmp_path / "art").exists() or not any((tmp_path / "art").rglob(log_pattern()))


def test_validate_reads_its_states_flag_as_the_count_of_states(monkeypatch, tmp_path):
    # validate re-checks each promoted layout with that layout's own settings; --states replaces their count
    from pipeline.__main__ import main
    from pipeline.stages import validate
    got = []
    monkeypatch.setattr(validate, "run", lambda artifacts, states: got.append((artifacts, states)) or 0)
    assert main(["--artifacts", str(tmp_path), "validate", "--states", "7"]) == 0
    assert main(["--artifacts", str(tmp_path), "validate"]) == 0
    assert got == [(tmp_path, 7), (tmp_path, None)]
