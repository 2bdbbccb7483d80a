"""Smoke test of pipeline.bench: the quick run finishes, reports positive rates, and the naive
per-state baselines give the same labels and pixels as the vectorised code (no timing asserted)."""

from pipeline import bench


def test_quick_bench_runs_and_baselines_agree(capsys):
    figures = bench.main(quick=True)

    lab, ren = figures["labelling"], figures["rendering"]
    for rate in (lab["sample_per_s"], lab["label_per_s"], lab["naive_per_s"], ren["render_per_s"], ren["loop_per_s"]):
        assert rate > 0
    assert lab["agree"], "vectorised oracle and per-state Dijkstra + naive_oracle disagree"
    assert ren["agree"], "batched render and per-state loop give different pixels"
    assert figures["ingest"]["paper"]["total_s"] > 0
    for scenario in figures["paper_datasets"].values():
        assert scenario["states"] > 0 and scenario["total_s"] > 0
    assert "agree: yes" in capsys.readouterr().out
