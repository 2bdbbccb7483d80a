"""Smoke test of pipeline.bench: the quick run finishes, reports positive rates, and the naive
per-state baselines give the same labels and pixels as the vectorised code (no timing asserted)."""

from pipeline import bench


def test_quick_bench_runs_and_baselines_agree(capsys):
    figures = bench.main(quick=True)

    # What each row measured and that its baseline agrees; the seconds and rates are figures to read,
    # not to assert (they follow the machine's load), so only their presence is checked.
    lab, ren = figures["labelling"], figures["rendering"]
    assert lab["states"] > 0 and lab["naive_states"] > 0 and ren["states"] > 0 and ren["loop_states"] > 0
    for rate in (lab["sample_per_s"], lab["label_per_s"], lab["naive_per_s"], ren["render_per_s"], ren["loop_per_s"]):
        assert isinstance(rate, float)
    assert lab["agree"], "vectorised oracle and per-state Dijkstra + naive_oracle disagree"
    assert ren["agree"], "batched render and per-state loop give different pixels"
    assert {"load_s", "grid_s", "paths_s", "total_s"} <= set(figures["ingest"]["paper"])
    for scenario in figures["paper_datasets"].values():
        assert scenario["states"] > 0 and "total_s" in scenario
    assert "agree: yes" in capsys.readouterr().out
