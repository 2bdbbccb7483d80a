"""Smoke test of pipeline.tools.bench: the quick run finishes, reports positive rates, and the naive
per-state baselines give the same labels and pixels as the vectorised code (no timing asserted)."""

import pytest

from pipeline.tools import bench


# The quick run, row by row in tests of their own, so that `make test`'s workers share it out: the rows this
# test asserts on (paper_datasets reads the labelling and rendering rows' figures), the inference rows (the
# test after it), and each of the others (test_quick_bench_runs_each_other_row). Together: every row of ROWS.
BASELINE_ROWS = ("labelling", "rendering", "ingest", "paper_datasets", "stage_memory")
OTHER_ROWS = ("decisions", "attribute_decisions", "pretrained_start", "training", "busy_training", "simulation", "fleet_decision", "proposal", "layouts_fanout",
              "compare_fanout")


@pytest.mark.slow
def test_quick_bench_runs_and_baselines_agree(capsys):
    figures = bench.main(quick=True, rows=BASELINE_ROWS)

    # What each row measured and that its baseline agrees; the seconds and rates are figures to read,
    # not to assert against a bar (they follow the machine's load): each is a measured rate (positive,
    # finite), and each ratio printed is the quotient of the two rates it compares.
    import math
    lab, ren = figures["labelling"], figures["rendering"]
    assert lab["states"] > 0 and lab["naive_states"] > 0 and ren["states"] > 0 and ren["loop_states"] > 0
    for rate in (lab["sample_per_s"], lab["label_per_s"], lab["naive_per_s"], ren["render_per_s"], ren["loop_per_s"]):
        assert isinstance(rate, float) and 0 < rate < math.inf
    assert math.isclose(lab["speedup"], lab["label_per_s"] / lab["naive_per_s"])
    assert math.isclose(ren["speedup"], ren["render_per_s"] / ren["loop_per_s"])
    assert lab["agree"], "vectorised oracle and per-state Dijkstra + naive_oracle disagree"
    assert ren["agree"], "batched render and per-state loop give different pixels"
    assert {"load_s", "grid_s", "paths_s", "total_s"} <= set(figures["ingest"]["paper"])
    for scenario in figures["paper_datasets"].values():
        assert scenario["states"] > 0 and "total_s" in scenario
    # Peak memory per stage, each from its own child process: every stage the quick run covers ran and
    # reported its own figure.
    mem = figures["stage_memory"]
    assert set(mem["paper_two_aisle"]) == set(bench.MEMORY_STAGES[:3]) and mem["import_bytes"] > 0
    assert all(v["peak_bytes"] > 0 for v in mem["paper_two_aisle"].values())
    out = capsys.readouterr().out
    assert "agree: yes" in out and "peak RSS scenarios paper_two_aisl" in out


@pytest.mark.slow
def test_quick_bench_can_run_only_the_inference_rows(capsys):
    # The inference rows time each way of running one decision against the path it replaced; each way's
    # scores were checked against the eager network inside the row (an assertion there), so here only
    # what was timed is checked: a floor model always, the promoted fast model where artifacts/ has it.
    figures = bench.main(quick=True, rows=("inference",))
    assert set(figures) == {"inference", "total_s"}
    floor = figures["inference"]["floor"]
    assert floor["preset"] == "floor" and set(floor["ms"]) == {"eager", "today (eager)"}
    if "fast" in figures["inference"]:
        assert set(figures["inference"]["fast"]["ms"]) == {"onnxruntime", "today (jit)", "eager", "eager chlast"}
    assert "today's path" in capsys.readouterr().out


# compare_fanout starts a local Ray: on the xdist worker of tests/test_cluster.py's Ray tests, so that two Ray
# instances never share the two cores at once (beside the cluster tests it took four times its time alone).
@pytest.mark.slow
@pytest.mark.parametrize("row", [pytest.param(r, marks=pytest.mark.xdist_group("ray")) if r == "compare_fanout"
                                 else r for r in OTHER_ROWS])
def test_quick_bench_runs_each_other_row(row, capsys):
    # Each row asserts inside itself what it must (the inference and decision scores against the eager
    # network's, the ONNX copies' checks); here: the row ran, alone, and printed its line of the table.
    figures = bench.main(quick=True, rows=(row,))
    assert set(figures) == {row, "total_s"} and isinstance(figures[row], dict)
    assert "bench took" in capsys.readouterr().out


def test_the_quick_bench_tests_run_every_row_once():
    # A row added to ROWS is run by the tests above only when it is named in one of their lists.
    named = [*BASELINE_ROWS, "inference", *OTHER_ROWS]
    assert sorted(named) == sorted(r.__name__ for r in bench.ROWS) and len(set(named)) == len(named)


def test_bench_refuses_an_unknown_row():
    import pytest

    from pipeline.config import LayoutError
    with pytest.raises(LayoutError, match="'nope'.*inference"):
        bench.main(quick=True, rows=("nope",))


def test_child_peak_is_each_childs_own(tmp_path):
    """A big child then a small one, from a big parent: the small one's peak is its own, neither the
    largest child's so far (RUSAGE_CHILDREN) nor the parent's (which exec counts for a child it starts)."""
    import sys

    import numpy as np
    # Sizes kept small: first-touch page faults are slow on these virtual machines.
    hold = np.ones(160 * 2**20 // 8)                       # this process: over 160 MiB resident
    big = bench.child_peak([sys.executable, "-c", "import numpy as np; a = np.ones(100 * 2**20 // 8); print(a.sum())"],
                           tmp_path, tmp_path / "big.log")
    small = bench.child_peak([sys.executable, "-c", "pass"], tmp_path, tmp_path / "small.log")
    fail = bench.child_peak([sys.executable, "-c", "raise SystemExit(3)"], tmp_path, tmp_path / "fail.log")
    assert big[0] == 0 and small[0] == 0 and fail[0] == 3
    assert big[1] > 100 * 2**20 > small[1] > 0 and hold.sum() > 0


def test_bench_help_names_every_row(capsys):
    # `--rows` takes the row functions' names; its help is where a user finds them, so it lists all of ROWS.
    import pytest

    from pipeline.__main__ import main
    with pytest.raises(SystemExit):
        main(["bench", "--help"])
    text = " ".join(capsys.readouterr().out.split())       # argparse wraps the help over lines
    missing = [r.__name__ for r in bench.ROWS if r.__name__ not in text]
    assert not missing, f"bench --help does not name the rows {missing}"
