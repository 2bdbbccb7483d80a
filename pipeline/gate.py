"""Stage 6, gate / promote: a trained model replaces the promoted one only if it clears every bar.

Reads:  artifacts/<layout>/{layout.npz, segment.npz, train/<scenario>/model.pt, scenarios/*.npz},
        artifacts/<layout>/promoted/ (the model to beat, if any)
Writes: artifacts/<layout>/promoted/{model-<scenario>.pt, card.json} atomically; the previous
        promoted folder is kept as artifacts/<layout>/promoted.prev/; logs/gate-*.mcap

Bars, per scenario (config `gate`): pending-slot accuracy at least the paper's for that scenario;
model TISA at most the oracle's + `tisa_margin` and below STD's; and, when a model is already
promoted, no lower accuracy and no higher TISA than it on the same fresh test states beyond the
noise of that comparison (`promoted_z` standard errors of the paired difference: `paired_se`,
`paired_tisa_se`).

Metrics are not measured twice: the candidate's come from evaluate's eval/<scenario>.json and the
incumbent's from its model card, each used only when its provenance (weights SHA-256, layout.npz
SHA-256, seed, number of states, scenario, SHA-256 of the evaluation code) shows it was measured on
exactly the states drawn here; otherwise the model is evaluated again.
"""
from __future__ import annotations

import hashlib
import json
import math
import shutil
import time
from pathlib import Path

from .config import LayoutError, Settings

CARD = "card.json"


def paired_se(a: dict, b: dict) -> float:
    """Upper bound on the standard error of the accuracy difference of two models on the same N states.

    Only the states where exactly one of them is right move the difference; there are at most
    e_a + e_b of them (the two error counts), so the SE (as in McNemar's test) is at most
    sqrt(e_a + e_b) / N.
    """
    n = a["states"]
    errors = (1 - a["accuracy_pending"]) * n + (1 - b["accuracy_pending"]) * n
    return float(errors) ** 0.5 / n


def paired_tisa_se(a: dict, b: dict, vehicles: int) -> float:
    """Upper bound on the standard error of the TISA difference of two models on the same N states.

    On each state a model's TISA exceeds the oracle's (the least any pending choice can have) by an
    integer e in 0..V-1. The two models differ there by e_a - e_b, whose square is at most
    (V-1)(e_a + e_b); summed, at most (V-1)(E_a + E_b), with E = N (TISA - oracle TISA). So the SE is at
    most sqrt((V-1)(E_a + E_b)) / N: 0 when both equal the oracle's.
    """
    n = a["states"]
    excess = n * (a["tisa_model"] - a["tisa_oracle"]) + n * (b["tisa_model"] - b["tisa_oracle"])
    return math.sqrt(max(vehicles - 1, 1) * max(excess, 0.0)) / n


def checks(m: dict, scenario: str, settings: Settings, incumbent: dict | None = None) -> list[dict]:
    """Each bar with its measured value and whether it passed."""
    g = settings.gate
    need = g.min_accuracy.get(scenario, g.default_min_accuracy)
    out = [
        {"check": "accuracy", "value": m["accuracy_pending"], "bar": f">= {need}", "ok": m["accuracy_pending"] >= need},
        {"check": "tisa_vs_oracle", "value": m["tisa_model"], "bar": f"<= {m['tisa_oracle'] + g.tisa_margin:.4f}",
         "ok": m["tisa_model"] <= m["tisa_oracle"] + g.tisa_margin},
        {"check": "tisa_vs_std", "value": m["tisa_model"], "bar": f"< {m['tisa_std']:.4f}",
         "ok": m["tisa_model"] < m["tisa_std"]},
        {"check": "always_pending", "value": m["chosen_is_pending"], "bar": "true", "ok": m["chosen_is_pending"]},
    ]
    if incumbent is not None:
        floor = incumbent["accuracy_pending"] - g.promoted_z * paired_se(m, incumbent)
        ceiling = incumbent["tisa_model"] + g.promoted_z * paired_tisa_se(m, incumbent, m.get("vehicles", 1))
        out += [{"check": "accuracy_vs_promoted", "value": m["accuracy_pending"],
                 "bar": f">= {floor:.4f} (promoted {incumbent['accuracy_pending']:.4f} - {g.promoted_z:g} SE)",
                 "ok": m["accuracy_pending"] >= floor},
                {"check": "tisa_vs_promoted", "value": m["tisa_model"],
                 "bar": f"<= {ceiling:.5f} (promoted {incumbent['tisa_model']:.5f} + {g.promoted_z:g} SE)",
                 "ok": m["tisa_model"] <= ceiling + 1e-12}]
    return out


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def layout_fingerprint(layout_dir: Path) -> dict:
    """SHA-256 of every input file of a layout, by role: what a model card claims to be trained on."""
    from .audit import sha256_file
    from .mapio import parse_map_yaml
    layout_dir = Path(layout_dir)
    files = {"map.yaml": layout_dir / "map.yaml", "tasks.yaml": layout_dir / "tasks.yaml"}
    files["image"] = parse_map_yaml(files["map.yaml"]).image
    if (layout_dir / "layout.yaml").exists():
        files["layout.yaml"] = layout_dir / "layout.yaml"
    return {role: sha256_file(path) for role, path in files.items()}


def promote(out: Path, models: dict[str, Path], card: dict) -> Path:
    """Write promoted/ atomically: build it beside, move the old one to promoted.prev/, rename."""
    from .audit import sha256_file
    tmp = out / f"promoted.tmp-{time.time_ns()}"
    tmp.mkdir(parents=True)
    card = dict(card, weights={})
    for name, src in models.items():
        dst = tmp / f"model-{name}.pt"
        shutil.copyfile(src, dst)
        card["weights"][dst.name] = sha256_file(dst)
    (tmp / CARD).write_text(json.dumps(card, indent=2, sort_keys=True) + "\n")
    final, prev = out / "promoted", out / "promoted.prev"
    if final.exists():
        if prev.exists():
            shutil.rmtree(prev)
        final.rename(prev)
    tmp.rename(final)
    return final


def read_card(promoted: Path) -> dict:
    path = promoted / CARD
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise LayoutError(f"{path}: cannot read the model card ({exc})") from None


def verify_weights(promoted: Path, card: dict) -> None:
    """Every weights file's SHA-256 equals the card's, before anything loads it."""
    from .audit import sha256_file
    for name, want in card.get("weights", {}).items():
        path = promoted / name
        if not path.exists():
            raise LayoutError(f"{path}: weights named by {promoted / CARD} are missing")
        got = sha256_file(path)
        if got != want:
            raise LayoutError(f"{path}: SHA-256 is {got}; the model card expects {want}")


# ---------------------------------------------------------------- stage

def run(layout_dir, artifacts_root=None, progress: bool = True) -> dict:
    """Gate every scenario's trained model; promote all of them together if every check passes."""
    from .audit import code_version, sha256_file
    from .evaluate import eval_states, evaluate_model, provenance, reusable
    from .ingest import load_layout
    from .scenarios import frame_of
    from .stage import begin
    from .train import _need, _regions, load_model
    settings, out, log = begin("gate", Path(layout_dir), Path(artifacts_root or "artifacts"))
    with log:
        grid = load_layout(out / "layout.npz")
        regions = _regions(out)
        frame = frame_of(grid)
        promoted = out / "promoted"
        incumbent_card = None
        if (promoted / CARD).exists():
            incumbent_card = read_card(promoted)
            verify_weights(promoted, incumbent_card)
        report, models, all_ok = {}, {}, True
        for sc in settings.scenarios:
            path = _need(out / "train" / sc.name / "model.pt")
            log.add_input(f"model-{sc.name}", path)
            states = None
            net, cfg, _ = load_model(path, grid, regions, frame)
            prov = provenance(out, path, settings)
            m = _read_json(out / "eval" / f"{sc.name}.json")
            if not reusable(m, prov, sc, settings):
                states = eval_states(grid, sc, settings)
                m = {"scenario": sc.name, "vehicles": sc.vehicles, "pending": sc.pending,
                     **evaluate_model(net, grid, frame, states, settings.seed), **prov}
            elif progress:
                print(f"gate {grid.name} {sc.name}: using evaluate's metrics (same weights, same {m['states']} states)")
            inc = None
            inc_path = promoted / f"model-{sc.name}.pt"
            if incumbent_card is not None and inc_path.exists():
                inc = incumbent_card.get("scenarios", {}).get(sc.name, {}).get("metrics")
                inc_prov = dict(prov, model_sha256=incumbent_card.get("weights", {}).get(inc_path.name))
                if not reusable(inc, inc_prov, sc, settings):
                    inc = None
                    try:
                        inc_net, _, _ = load_model(inc_path, grid, regions, frame)
                        states = states if states is not None else eval_states(grid, sc, settings)
                        inc = evaluate_model(inc_net, grid, frame, states, settings.seed)
                    except (RuntimeError, KeyError, TypeError) as exc:   # a model for another grid or code
                        why = str(exc).strip().splitlines()[0]
                        print(f"gate {grid.name} {sc.name}: promoted model does not load here ({why}); not compared")
            result = checks(m, sc.name, settings, inc)
            ok = all(c["ok"] for c in result)
            all_ok &= ok
            report[sc.name] = {"metrics": m, "checks": result, "passed": ok,
                               "incumbent": inc, "model_config": cfg.to_dict()}
            models[sc.name] = path
            log.log(f"/gate/{sc.name}", {"stage": "gate", "metrics": {"passed": ok, **m}}, "pipeline.Metrics")
            if progress:
                failed = [f"{c['check']} {c['value']:.4f} (bar {c['bar']})" for c in result if not c["ok"]]
                print(f"gate {grid.name} {sc.name}: {'pass' if ok else 'FAIL: ' + '; '.join(failed)} — accuracy "
                      f"{m['accuracy_pending']:.4f}, TISA {m['tisa_model']:.3f} (oracle {m['tisa_oracle']:.3f}, "
                      f"STD {m['tisa_std']:.3f})")
        decision = {"promoted": all_ok, "scenarios": report}
        if all_ok:
            datasets = {p.name: sha256_file(p) for p in sorted((out / "scenarios").glob("*.npz"))}
            card = {"layout": grid.name, "layout_dir": str(layout_dir), "layout_inputs": layout_fingerprint(layout_dir),
                    "layout_npz_sha256": sha256_file(out / "layout.npz"), "task_ids_sha256":
                    hashlib.sha256(",".join(grid.task_ids).encode()).hexdigest(),
                    "datasets": datasets, "config": settings.to_dict(), "code_version": code_version(),
                    "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                    "scenarios": {k: {"vehicles": s.vehicles, "pending": s.pending, "metrics": report[k]["metrics"],
                                      "checks": report[k]["checks"], "model_config": report[k]["model_config"]}
                                  for k, s in ((s.name, s) for s in settings.scenarios)}}
            final = promote(out, models, card)
            if progress:
                print(f"gate {grid.name}: promoted -> {final}")
        log.metrics({"promoted": all_ok, **{k: v["passed"] for k, v in report.items()}})
        tmp = out / "gate.json.tmp"
        tmp.write_text(json.dumps(decision, indent=2, default=str) + "\n")
        tmp.replace(out / "gate.json")
    return decision
