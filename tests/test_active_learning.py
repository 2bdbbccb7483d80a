"""scripts/active_learning.py in --quick mode (a tiny network, one short roll-out shift): the results hold
every method x budget x seed, equal budgets label equal numbers of states, and the plot is written."""
from __future__ import annotations

import importlib.util
import json

import pytest

from conftest import REPO, draw_paper_layout
from pipeline.config import LayoutError


def load_script():
    spec = importlib.util.spec_from_file_location("active_learning", REPO / "scripts" / "active_learning.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """(the script, its WORK folder, its results.json) of one --quick run on the drawn paper layout."""
    al = load_script()
    root = tmp_path_factory.mktemp("al")
    layout = draw_paper_layout(root / "paper_two_aisle")
    work = root / "work"
    assert al.main(["--quick", "--quiet", "--layout", str(layout), "--work", str(work)]) == 0
    return al, work, json.loads((work / "results.json").read_text()), layout


def test_every_method_budget_and_seed_is_run_and_equal_budgets_label_equal_states(quick):
    al, work, res, _ = quick
    budgets, seeds = res["budgets"], res["seeds"]
    assert len(budgets) >= 2 and len(seeds) >= 2
    got = sorted((r["method"], r["budget"], r["seed"]) for r in res["runs"])
    methods = ("confidence", "random", "random-choices")
    assert got == sorted((m, b, s) for m in methods for b in budgets for s in seeds)
    assert res["pool"]["states"] - res["pool"]["forced"] > max(budgets)
    for b in budgets:
        mine = [r for r in res["runs"] if r["budget"] == b]
        assert {r["labelled"] for r in mine} == {b}
        assert len({r["train_states"] for r in mine}) == 1            # the same replay beside them
        for s in seeds:
            conf, rand, choice = (next(r for r in mine if r["method"] == m and r["seed"] == s) for m in methods)
            assert conf["labelled_confidence_mean"] < rand["labelled_confidence_mean"]
            assert choice["labelled_forced"] == 0
    assert sorted(c["seed"] for c in res["control"]) == sorted(seeds)
    assert {c["labelled"] for c in res["control"]} == {0}
    assert {c["train_states"] for c in res["control"]} == {res["fine_tune"]["replay"]}
    assert {r["train_states"] - r["labelled"] for r in res["runs"]} == {res["fine_tune"]["replay"]}
    sets = set(res["start"]["accuracy"])
    assert {"test s1", "on-policy", "on-policy, a choice"} <= sets
    for r in res["runs"] + res["control"]:
        assert set(r["accuracy"]) == sets and all(0.0 <= v <= 1.0 for v in r["accuracy"].values())
    assert (work / "active_learning.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert set(res["summary"]) == set(methods)
    assert len(al.table(res).splitlines()) == 2 + len(budgets) * len(sets)


def test_a_rerun_continues_and_other_arguments_are_refused(quick):
    al, work, res, layout = quick
    assert al.main(["--quick", "--quiet", "--layout", str(layout), "--work", str(work)]) == 0
    again = json.loads((work / "results.json").read_text())
    assert again["runs"] == res["runs"]                                 # read back from runs/, not trained again
    with pytest.raises(LayoutError, match="budgets differ"):
        al.main(["--quick", "--quiet", "--layout", str(layout), "--work", str(work), "--budgets", "10,20"])


def test_a_folder_without_a_map_is_refused(tmp_path):
    with pytest.raises(LayoutError, match="no map.yaml"):
        load_script().main(["--quick", "--quiet", "--layout", str(tmp_path), "--work", str(tmp_path / "w")])
