"""Stage 5, evaluate: a trained model against the oracle on freshly drawn states.

Reads:  artifacts/<layout>/{layout.npz, segment.npz, train/<scenario>/model.pt}
Writes: artifacts/<layout>/eval/<scenario>.json, logs/evaluate-*.mcap

Per scenario, on `gate.eval_states` fresh states (a seed stream no training set uses): accuracy
against the oracle with the argmax over all slots (as in the paper) and over the pending slots only;
the errors split into wrong aisle and right aisle but wrong task; TISA of the model (pending
argmax, the decision dispatch makes), the oracle, STD and a random pending choice; and the extra
path length of the model's choices over the oracle's.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .ingest import Layout
from .oracle import tisa
from .scenarios import States


def metrics(grid: Layout, states: States, chosen: np.ndarray, chosen_all: np.ndarray,
            rng: np.random.Generator) -> dict:
    """Every figure of one evaluation; `chosen` is the pending-slot decision, `chosen_all` the all-slot argmax."""
    a = grid.task_aisle
    n_aisles = len(grid.aisle_names)
    n = len(states)
    random_choice = states.pending[np.arange(n), rng.integers(0, states.pending.shape[1], n)]
    wrong = chosen != states.oracle
    dist = grid.dist[:, states.vehicle]                                    # (S, N)
    extra = dist[chosen, np.arange(n)] - dist[states.oracle, np.arange(n)]  # metres
    return {
        "states": int(n),
        "accuracy_all_slots": float((chosen_all == states.oracle).mean()),
        "accuracy_pending": float(1 - wrong.mean()),
        "errors_wrong_aisle": float((a[chosen] != a[states.oracle]).mean()),
        "errors_right_aisle_wrong_task": float((wrong & (a[chosen] == a[states.oracle])).mean()),
        "tisa_model": float(tisa(a, n_aisles, chosen, states.dest).mean()),
        "tisa_oracle": float(tisa(a, n_aisles, states.oracle, states.dest).mean()),
        "tisa_std": float(tisa(a, n_aisles, states.std, states.dest).mean()),
        "tisa_random": float(tisa(a, n_aisles, random_choice, states.dest).mean()),
        "extra_path_m_mean": float(extra.mean()),
        "extra_path_m_when_wrong": float(extra[wrong].mean()) if wrong.any() else 0.0,
        "chosen_is_pending": bool((states.pending == chosen[:, None]).any(1).all()),
    }


def evaluate_model(net, grid: Layout, frame, states: States, seed: int) -> dict:
    from .train import batchable, predict
    data = batchable(frame, states, grid)
    chosen, chosen_all = predict(net, data)
    return metrics(grid, states, chosen.numpy(), chosen_all.numpy(), np.random.default_rng(seed))


def eval_states(grid: Layout, scenario, settings) -> States:
    from .scenarios import draw
    return draw(grid, scenario, settings.gate.eval_states, settings.seed, "eval", 0)


# ---------------------------------------------------------------- stage

def provenance(out: Path, model: Path, settings) -> dict:
    """What a set of metrics was measured on: the gate reuses metrics whose provenance matches."""
    from .audit import sha256_file
    return {"model_sha256": sha256_file(model), "layout_npz_sha256": sha256_file(out / "layout.npz"),
            "eval_seed": settings.seed, "eval_code_sha256": eval_code_sha256()}


def eval_code_sha256() -> str:
    """The code that draws the states, runs the network and computes the metrics."""
    import hashlib
    h = hashlib.sha256()
    for name in ("evaluate", "oracle", "scenarios", "model", "train"):
        h.update((Path(__file__).parent / f"{name}.py").read_bytes())
    return h.hexdigest()


def reusable(m: dict | None, prov: dict, scenario, settings) -> bool:
    """True when `m` was measured on the states `eval_states(grid, scenario, settings)` draws, by `prov`'s model."""
    return (m is not None and all(m.get(k) == v for k, v in prov.items())
            and m.get("states") == settings.gate.eval_states
            and (m.get("vehicles"), m.get("pending")) == (scenario.vehicles, scenario.pending))


def run(layout_dir, artifacts_root=None, progress: bool = True) -> dict:
    from .ingest import load_layout
    from .scenarios import frame_of
    from .stage import begin
    from .train import _need, _regions, load_model
    settings, out, log = begin("evaluate", Path(layout_dir), Path(artifacts_root or "artifacts"))
    results = {}
    with log:
        grid = load_layout(out / "layout.npz")
        regions = _regions(out)
        frame = frame_of(grid)
        (out / "eval").mkdir(exist_ok=True)
        for sc in settings.scenarios:
            path = _need(out / "train" / sc.name / "model.pt")
            log.add_input(f"model-{sc.name}", path)
            net, _, _ = load_model(path, grid, regions, frame)
            m = {"scenario": sc.name, "vehicles": sc.vehicles, "pending": sc.pending,
                 **evaluate_model(net, grid, frame, eval_states(grid, sc, settings), settings.seed),
                 **provenance(out, path, settings)}
            results[sc.name] = m
            log.log(f"/eval/{sc.name}", {"stage": "evaluate", "metrics": m}, "pipeline.Metrics")
            tmp = out / "eval" / f"{sc.name}.json.tmp"
            tmp.write_text(json.dumps(m, indent=2) + "\n")
            tmp.replace(out / "eval" / f"{sc.name}.json")
            if progress:
                print(f"evaluate {grid.name} {sc.name}: accuracy {m['accuracy_pending']:.4f} (pending) / "
                      f"{m['accuracy_all_slots']:.4f} (all slots) on {m['states']} states; TISA model "
                      f"{m['tisa_model']:.3f}, oracle {m['tisa_oracle']:.3f}, STD {m['tisa_std']:.3f}, "
                      f"random {m['tisa_random']:.3f}")
        log.metrics(results)
    return results
