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
exactly the states drawn here; otherwise the model is evaluated again, chunk by chunk as evaluate
does (artifacts.EvalChunks), so a killed gate resumes its measurement too.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from ..artifacts import paths
from ..artifacts.atomic import read_json, write_json
from ..artifacts.begin import begin
from ..artifacts.card import layout_card, model_card
from ..artifacts.chunks import EvalChunks
from ..artifacts.lock import layout_lock
from ..artifacts.models import load_model
from ..artifacts.npz import load_layout, load_regions
from ..artifacts.paths import need
from ..artifacts.policy import promote_exported
from ..artifacts.promotion import heal_promoted, read_card, verify_weights
from ..artifacts.provenance import provenance
from ..config import Settings
from ..core.metrics import checks, eval_states, evaluate_model, reusable, verdict
from ..core.states import frame_of


def run(layout_dir, artifacts_root=None, progress: bool = True) -> dict:
    """Gate every scenario's trained model; promote all of them together if every check passes."""
    settings, out, log = begin("gate", Path(layout_dir), Path(artifacts_root or "artifacts"))
    with log, layout_lock(out, "gate"):
        for said in heal_promoted(out):                  # a promotion killed midway: compare with a whole model
            print(f"gate: {said}", file=sys.stderr)
        grid = load_layout(paths.layout_npz(out))
        regions = load_regions(out)
        frame = frame_of(grid)
        promoted = paths.promoted_dir(out)
        incumbent_card = None
        if paths.card_json(promoted).exists():
            incumbent_card = read_card(promoted)
            verify_weights(promoted, incumbent_card)
        report, models, all_ok = {}, {}, True
        used = []                                        # the EvalChunks of what is measured again here

        def measuring(model, net):
            chunks = EvalChunks(out, sc, model, settings, next(net.parameters()).device)
            if (said := chunks.resuming()) is not None:
                log.info(said)
                if progress:
                    print(f"gate {grid.name}: {said}")
            used.append(chunks)
            return chunks

        for sc in settings.scenarios:
            path = need(paths.model_pt(out, sc.name))
            log.add_input(f"model-{sc.name}", path)
            states = None
            net, cfg, saved = load_model(path, grid, regions, frame)
            prov = provenance(out, path, settings)
            m = read_json(paths.eval_json(out, sc.name))
            if not reusable(m, prov, sc, settings):
                states = eval_states(grid, sc, settings)
                m = {"scenario": sc.name, "vehicles": sc.vehicles, "pending": sc.pending,
                     **evaluate_model(net, grid, frame, states, settings.seed, measuring(path, net)), **prov}
            elif progress:
                print(f"gate {grid.name} {sc.name}: using evaluate's metrics (same weights, same {m['states']} states)")
            inc = None
            inc_path = paths.scenario_model(promoted, sc.name)
            if incumbent_card is not None and inc_path.exists():
                inc = incumbent_card.get("scenarios", {}).get(sc.name, {}).get("metrics")
                inc_prov = dict(prov, model_sha256=incumbent_card.get("weights", {}).get(inc_path.name))
                if not reusable(inc, inc_prov, sc, settings):
                    inc = None
                    try:
                        inc_net, _, _ = load_model(inc_path, grid, regions, frame)
                        states = states if states is not None else eval_states(grid, sc, settings)
                        inc = evaluate_model(inc_net, grid, frame, states, settings.seed, measuring(inc_path, inc_net))
                    except (RuntimeError, KeyError, TypeError) as exc:   # a model for another grid or code
                        why = str(exc).strip().splitlines()[0]
                        print(f"gate {grid.name} {sc.name}: promoted model does not load here ({why}); not compared")
            result = checks(m, sc.name, settings, inc)
            ok = all(c["ok"] for c in result)
            all_ok &= ok
            report[sc.name] = {"metrics": m, "checks": result, "passed": ok,
                               "incumbent": inc, "model_config": cfg.to_dict(),
                               **({"started_from": saved["started_from"]} if saved.get("started_from") else {})}
            models[sc.name] = path
            log.log(f"/gate/{sc.name}", {"stage": "gate", "metrics": {"passed": ok, **m}}, "pipeline.Metrics")
            if progress:
                said = verdict(result)
                accuracy = "" if said.startswith("not better") else f"accuracy {m['accuracy_pending']:.4f}, "
                print(f"gate {grid.name} {sc.name}: {said} — {accuracy}TISA {m['tisa_model']:.3f} (oracle "
                      f"{m['tisa_oracle']:.3f}, STD {m['tisa_std']:.3f})")
        decision = promote_if_new(out, layout_dir, grid, settings, report, models, incumbent_card, progress) \
            if all_ok else {"promoted": False, "scenarios": report}
        log.metrics({"promoted": decision["promoted"], "same_as_promoted": decision.get("same_as_promoted", False),
                     **{k: v["passed"] for k, v in report.items()}})
        write_json(paths.gate_json(out), decision, default=str)
        for chunks in used:                              # their decisions are in gate.json now
            chunks.clear()
    return decision


def promote_if_new(out: Path, layout_dir, grid, settings: Settings, report: dict, models: dict, incumbent_card,
                   progress: bool) -> dict:
    """The decision for candidates that passed every bar: promoted, unless they are the promoted model itself."""
    card = model_card(layout_card(out, layout_dir, grid, settings), settings, report)
    if same_model(card, models, incumbent_card):
        if progress:
            print(f"gate {grid.name}: the trained weights and what they were trained on are the promoted "
                  f"model's; kept {paths.promoted_dir(out)} as it is")
        return {"promoted": False, "same_as_promoted": True, "scenarios": report}
    final = promote_exported(out, models, card)
    if progress:
        print(f"gate {grid.name}: promoted -> {final}")
    return {"promoted": True, "scenarios": report}


# The card's fields that say what a model is and what it was trained and checked on; the others (when the
# card was written, from which checkout) say when it was promoted.
SAME_MODEL_KEYS = ("layout", "layout_inputs", "layout_npz_sha256", "task_ids_sha256", "datasets", "config")


def same_model(card: dict, models: dict[str, Path], incumbent: dict | None) -> bool:
    """True when the promoted model is the candidate: byte-identical weights for every scenario, trained and
    checked on the same layout files, datasets and settings. Promoting it again would only rewrite the card
    (its date and code version): a fresh clone's `make layout` that retrains the committed model to the bit
    leaves the committed folder as it is."""
    if incumbent is None or set(incumbent.get("weights", {})) != {paths.model_file(n) for n in models}:
        return False
    # each scenario's metrics carry the SHA-256 of the weights they measured (artifacts.provenance)
    if any(incumbent["weights"][paths.model_file(n)] != card["scenarios"][n]["metrics"]["model_sha256"] for n in models):
        return False
    as_read = json.loads(json.dumps({k: card.get(k) for k in SAME_MODEL_KEYS}, sort_keys=True))  # tuples -> lists
    defaults = json.loads(json.dumps(Settings().to_dict()))
    as_read["config"] = as_promoted(as_read["config"], incumbent.get("config"), defaults)
    return all(as_read[k] == incumbent.get(k) for k in SAME_MODEL_KEYS)


def as_promoted(config, promoted, defaults):
    """`config` without the settings that the promoted card's `promoted` config lacks and that are at their
    `defaults`: settings added to the code after that card was written. The model was trained without
    them, and at their defaults they leave its training as it was (the weights are compared byte for byte
    besides), so a card written before them still names the same model."""
    if not (isinstance(config, dict) and isinstance(promoted, dict) and isinstance(defaults, dict)):
        return config
    out = {}
    for key, value in config.items():
        if key not in promoted:
            if key in defaults and value == defaults[key]:
                continue
        else:
            value = as_promoted(value, promoted[key], defaults.get(key))
        out[key] = value
    return out
