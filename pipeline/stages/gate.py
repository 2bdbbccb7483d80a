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

import functools
import json
import sys
from pathlib import Path

from ..artifacts import paths
from ..artifacts.atomic import read_json, write_json
from ..artifacts.begin import begin
from ..artifacts.card import layout_card, model_card
from ..artifacts.chunks import resumed_chunks
from ..artifacts.lock import layout_lock
from ..artifacts.models import load_model
from ..artifacts.npz import load_layout, load_regions
from ..artifacts.paths import need
from ..artifacts.policy import promote_exported
from ..artifacts.promotion import heal_promoted, read_card, verify_weights
from ..artifacts.provenance import provenance
from ..config import Settings
from ..core.metrics import accuracy_by_class, checks, eval_states, evaluate_model, promoted_metrics, reusable, verdict
from ..core.states import frame_of


def run(layout_dir, artifacts_root=None, progress: bool = True) -> dict:
    """Gate every scenario's trained model; promote all of them together if every check passes."""
    settings, out, log = begin("gate", Path(layout_dir), Path(artifacts_root or "artifacts"))
    with log, layout_lock(out, "gate"):
        for said in heal_promoted(out):                  # a promotion killed midway: compare with a whole model
            print(f"gate: {said}", file=sys.stderr)
        g = Gating(out, settings, log, progress)
        report, models = {}, {}
        for sc in settings.scenarios:
            models[sc.name] = path = need(paths.model_pt(out, sc.name))
            log.add_input(f"model-{sc.name}", path)
            report[sc.name] = g.scenario(sc, path)
        all_ok = all(r["passed"] for r in report.values())
        decision = promote_if_new(out, layout_dir, g.grid, settings, report, models, g.card, progress) \
            if all_ok else {"promoted": False, "scenarios": report}
        log.metrics({"promoted": decision["promoted"], "same_as_promoted": decision.get("same_as_promoted", False),
                     **{k: v["passed"] for k, v in report.items()}})
        write_json(paths.gate_json(out), decision, default=str)
        for chunks in g.used:                            # their decisions are in gate.json now
            chunks.clear()
    return decision


class Gating:
    """One gate run's layout, the promoted model to beat (its card, checked against its weights) and the
    evaluations it measures again (their chunks, cleared once gate.json holds the decisions)."""

    def __init__(self, out: Path, settings: Settings, log, progress: bool):
        self.out, self.settings, self.log, self.progress = out, settings, log, progress
        self.grid = load_layout(paths.layout_npz(out))
        self.regions, self.frame = load_regions(out), frame_of(self.grid)
        self.promoted = paths.promoted_dir(out)
        self.card = read_card(self.promoted) if paths.card_json(self.promoted).exists() else None
        if self.card is not None:
            verify_weights(self.promoted, self.card)
        self.used = []

    def say(self, line: str) -> None:
        if self.progress:
            print(f"gate {self.grid.name}{line}")

    def measured(self, sc, model: Path, net, states):
        """evaluate_model of `net` on `states`, resuming from the chunks a killed gate left."""
        chunks = resumed_chunks(self.out, sc, model, self.settings, next(net.parameters()).device, self.log,
                                lambda said: self.say(f": {said}"))
        self.used.append(chunks)
        return evaluate_model(net, self.grid, self.frame, states, self.settings.seed, chunks)

    def scenario(self, sc, path: Path) -> dict:
        """One scenario's report: the candidate's metrics (evaluate's, when measured on these states), the
        promoted model's (its card's, likewise), the checks, and the line that says how it went."""
        grid, frame, settings = self.grid, self.frame, self.settings
        net, cfg, saved = load_model(path, grid, self.regions, frame)
        prov = provenance(self.out, path, settings)
        states = functools.cache(lambda: eval_states(grid, sc, settings))   # drawn only if measured
        m = read_json(paths.eval_json(self.out, sc.name))
        if not reusable(m, prov, sc, settings):
            m = {"scenario": sc.name, "vehicles": sc.vehicles, "pending": sc.pending,
                 **self.measured(sc, path, net, states()),
                 "by_attribute_class": accuracy_by_class(net, grid, frame, sc, settings), **prov}
        else:
            self.say(f" {sc.name}: using evaluate's metrics (same weights, same {m['states']} states)")
        inc = self.incumbent(sc, prov, states)
        result = checks(m, sc.name, settings, inc)
        ok = all(c["ok"] for c in result)
        self.log.log(f"/gate/{sc.name}", {"stage": "gate", "metrics": {"passed": ok, **m}}, "pipeline.Metrics")
        said = verdict(result)
        accuracy = "" if said.startswith("not better") else f"accuracy {m['accuracy_pending']:.4f}, "
        self.say(f" {sc.name}: {said} — {accuracy}TISA {m['tisa_model']:.3f} (oracle {m['tisa_oracle']:.3f}, "
                 f"STD {m['tisa_std']:.3f})")
        return {"metrics": m, "checks": result, "passed": ok, "incumbent": inc, "model_config": cfg.to_dict(),
                **({"started_from": saved["started_from"]} if saved.get("started_from") else {})}

    def incumbent(self, sc, prov: dict, states) -> dict | None:
        """The promoted model's metrics on this scenario's states (None: no promoted model to compare with)."""
        inc_path = paths.scenario_model(self.promoted, sc.name)
        if self.card is None or not inc_path.exists():
            return None
        inc = promoted_metrics(self.card, sc, prov, inc_path.name, self.settings)
        if inc is not None:
            return inc
        try:
            inc_net, _, _ = load_model(inc_path, self.grid, self.regions, self.frame)
            return self.measured(sc, inc_path, inc_net, states())
        except (RuntimeError, KeyError, TypeError) as exc:   # a model for another grid or code
            why = str(exc).strip().splitlines()[0]
            print(f"gate {self.grid.name} {sc.name}: promoted model does not load here ({why}); not compared")
            return None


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
