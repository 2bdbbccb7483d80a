"""`python -m pipeline coverage`: accuracy by pending count x fleet size of the committed paper_two_aisle
model (a fresh clone's: layout.npz and segment.npz rebuilt, never retrained), its files and its refusals."""
from __future__ import annotations

import json
import shutil

import pytest

from conftest import REPO
from pipeline.core.attributes import CLASSES
from pipeline.core.metrics import coverage_cells, coverage_states, eval_states
from pipeline.stages.coverage import table
from pipeline.stages.report import coverage_section

NAME = "paper_two_aisle"


@pytest.fixture(scope="module")
def clone(tmp_path_factory):
    root = tmp_path_factory.mktemp("clone")
    shutil.copytree(REPO / "layouts" / NAME, root / "layouts" / NAME)
    shutil.copytree(REPO / "artifacts" / NAME / "promoted", root / "artifacts" / NAME / "promoted")
    return root / "layouts" / NAME, root / "artifacts"


def test_cells_cap_the_pending_count_at_the_free_slots():
    assert coverage_cells(64, (1, 70), (2, 8)) == [(2, 1, 1), (2, 70, 63), (8, 1, 1), (8, 70, 57)]
    assert coverage_cells(4, (3,), (2, 5)) == [(2, 3, 3)]            # 5 vehicles leave none of 4 slots free


def test_coverage_states_are_a_stream_of_their_own(paper_grid):
    from pipeline.config import Scenario, Settings
    s = coverage_states(paper_grid, 4, 5, 200, 0)
    again = coverage_states(paper_grid, 4, 5, 200, 0)
    assert (s.vehicle == again.vehicle).all() and (s.pending == again.pending).all()      # seeded
    assert s.pending.shape == (200, 5) and s.dest.shape == (200, 3)
    test = eval_states(paper_grid, Scenario("s2", 4, 5, 200, 200), Settings())
    assert not (s.pending[:50] == test.pending[:50]).all(1).any()       # not the gate's test states


def test_table_marks_the_cells_below_the_goal_and_the_capped_counts():
    rows = [{"vehicles": 2, "pending_asked": 3, "pending": 3, "accuracy_pending": 0.999},
            {"vehicles": 2, "pending_asked": 70, "pending": 63, "accuracy_pending": 0.98}]
    text = table(rows)
    assert "| 2 | 99.90% | **98.00% (P=63)** | 98.00% |" in text
    rows[1]["accuracy_rule"], rows[0]["accuracy_rule"] = 0.996, 0.999
    assert "| 2 | 99.90% | 99.60% (P=63) | 99.60% |" in table(rows, key="accuracy_rule")


def test_coverage_of_the_promoted_model(clone, cli):
    layout, art = clone
    ran = cli("--artifacts", art, "coverage", layout, "--states", "300", "--pending", "1,5,70", "--fleets", "2,8")
    assert ran.returncode == 0, ran.stderr
    rep = art / NAME / "report"
    result = json.loads((rep / "coverage.json").read_text())
    cells = {(c["vehicles"], c["pending_asked"]): c for c in result["cells"]}
    assert set(cells) == {(2, 1), (2, 5), (2, 70), (8, 1), (8, 5), (8, 70)}
    assert cells[(8, 70)]["pending"] == 57 and cells[(8, 70)]["states"] == 300
    assert cells[(2, 1)]["accuracy_pending"] == 1.0                   # one pending task: no choice to get wrong
    assert all(0.5 < c["accuracy_pending"] <= 1 and c["tisa_model"] >= c["tisa_oracle"] for c in cells.values())
    assert result["worst"]["accuracy_pending"] == min(c["accuracy_pending"] for c in cells.values())
    # exact ties of the rule counted as agreement: never fewer agreements, and the same bars counted on them
    assert all(c["accuracy_pending"] <= c["accuracy_rule"] <= 1 for c in cells.values())
    assert result["cells_below_goal_rule"] == sum(c["accuracy_rule"] < 0.995 for c in cells.values())
    assert (rep / "coverage.png").stat().st_size > 0 and "| 8 |" in (rep / "coverage.md").read_text()
    assert "worst" in ran.stdout and "| vehicles \\ pending | 1 | 5 | 70 | worst |" in ran.stdout
    assert "worst" in coverage_section(art / NAME)                # the report links it: the promoted weights
    # against the extended rule, per attribute class, on 300 more states a cell (the committed model reads them)
    assert all(c["attr_states_any"] == 300 and 0.9 < c["attr_any"] <= 1 for c in cells.values())
    assert cells[(2, 1)]["attr_any"] == 1.0                          # a lone task or a charge: the rule's
    assert all(c["attr_at_risk"] is None or 0 <= c["attr_at_risk"] <= 1 for c in cells.values())
    worst = result["worst_attribute_class"]
    assert worst["accuracy"] == min(c[f"attr_{k}"] for c in cells.values() for k in CLASSES
                                    if c[f"attr_{k}"] is not None)
    assert "**low_battery**:" in (rep / "coverage.md").read_text() and "against the extended rule, worst" in ran.stdout
    model = art / NAME / "promoted" / "model-s2.pt"                   # one model file: the same network
    ran = cli("--artifacts", art, "coverage", layout, "--model", model, "--states", "300", "--pending", "5",
              "--fleets", "8")
    assert ran.returncode == 0, ran.stderr
    one = json.loads((rep / "coverage.json").read_text())["cells"]
    assert one[0]["accuracy_pending"] == cells[(8, 5)]["accuracy_pending"]
    card = json.loads((art / NAME / "promoted" / "card.json").read_text())
    assert one and set(json.loads((rep / "coverage.json").read_text())["weights_sha256"]) <= set(card["weights"].values())


@pytest.mark.parametrize("args, says", [
    (("--pending", "0,3"), "expected positive integers"),
    (("--fleets", "x"), "expected positive integers"),
    (("--states", "0"), "expected a positive number of states"),
])
def test_bad_arguments_get_one_line(clone, cli, args, says):
    layout, art = clone
    ran = cli("--artifacts", art, "coverage", layout, *args)
    assert ran.returncode == 2 and says in ran.stderr and "Traceback" not in ran.stderr


def test_the_report_does_not_show_coverage_of_other_weights(tmp_path):
    rep = tmp_path / NAME / "report"
    rep.mkdir(parents=True)
    (rep / "coverage.json").write_text(json.dumps({"weights_sha256": ["ab"], "worst": {}, "cells": [], "goal": 0.995}))
    assert coverage_section(tmp_path / NAME).startswith("Not measured on the promoted model")


def test_a_layout_without_a_model_is_refused(clone, cli, tmp_path):
    layout, _ = clone
    ran = cli("--artifacts", tmp_path / "empty", "coverage", layout)
    assert ran.returncode == 2 and "card.json" in ran.stderr and "Traceback" not in ran.stderr
