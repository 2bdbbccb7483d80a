"""pipeline.tools.paper_gpu (make paper-gpu) in-process with --tiny on the CPU: what it writes, and a rerun
that resumes from its plan and checkpoints instead of training again."""
import json

import cv2
import pytest
import torch

from pipeline.tools import paper_gpu

ARGS = ["--tiny", "--device", "cpu", "--train-states", "10", "--eval-states", "10", "--holdout", "5",
        "--measure-s", "0.5"]


@pytest.mark.slow
def test_the_tiny_run_writes_curves_figure_models_and_measurements(tmp_path, capsys):
    summary = paper_gpu.main([*ARGS, "--out", str(tmp_path)])
    out = {p.name for p in tmp_path.iterdir()}
    for name in ("measure.json", "plan.json", "results.json", "figure5.png", "curves-s2.json", "curves-s2.csv",
                 "curves-s1.json", "curves-s1.csv", "model-s2.pt", "model-s1.pt"):
        assert name in out, name
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["torch"] == torch.__version__ and results["parameters"] == 6_699_520 and results["batch"] == 10
    measure = json.loads((tmp_path / "measure.json").read_text())
    assert measure["device"]["steps_per_s"] > 0 and measure["cpu"]["steps_per_s"] > 0
    for name in ("s2", "s1"):
        curves = json.loads((tmp_path / f"curves-{name}.json").read_text())
        sc = results["scenarios"][name]
        assert len(curves) == sc["epochs_run"] == 1 and [r["epoch"] for r in curves] == [1]
        assert len((tmp_path / f"curves-{name}.csv").read_text().splitlines()) == 1 + len(curves)
        for key in ("accuracy_all_slots", "accuracy_pending"):
            assert 0 <= sc[key] <= 1
        assert all(0 <= r[k] <= 1 for r in curves for k in ("train_acc", "test_accuracy_all_slots",
                                                             "test_accuracy_pending"))
        assert 1 <= sc["tisa_oracle"] <= sc["tisa_model"] <= 4
        saved = torch.load(tmp_path / f"model-{name}.pt", weights_only=True)
        assert saved["model_config"]["gate_bias"] == -2.0 and saved["scenario"] == name
    png = cv2.imread(str(tmp_path / "figure5.png"))
    assert png is not None and png.ndim == 3 and min(png.shape[:2]) > 100
    assert summary["scenarios"] == results["scenarios"]

    capsys.readouterr()
    again = paper_gpu.main([*ARGS, "--out", str(tmp_path)])       # resumes: the plan kept, nothing trained again
    assert "resuming the plan" in capsys.readouterr().out
    assert again["scenarios"]["s2"]["epochs_run"] == 1
    assert len(json.loads((tmp_path / "curves-s2.json").read_text())) == 1
