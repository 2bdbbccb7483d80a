"""The model card a promotion writes (promoted/card.json), built in one place for the gate and retrain.

A card says what the model is (its layout's inputs, layout.npz, task ids, datasets, settings: the fields
gate.same_model compares), when and from which checkout it was promoted, and per scenario the metrics
and checks it passed; promote adds the weights' SHA-256. Retrain's card is the promoted one with the
round's metrics and a `retrain` section over it.

A module of its own: the card does not change how a model is measured, so it is not part of the
evaluation code whose hash the metrics' provenance carries (provenance.eval_code_sha256).
"""
from __future__ import annotations

import time
from pathlib import Path

from ..audit import code_version, sha256_file
from . import paths
from .provenance import layout_fingerprint, task_ids_sha256


def layout_card(out: Path, layout_dir: Path, grid, settings) -> dict:
    """The card's fields that say what a model is trained and checked on, and the checkout's version."""
    return {"layout": grid.name, "layout_dir": str(layout_dir), "layout_inputs": layout_fingerprint(layout_dir),
            "layout_npz_sha256": sha256_file(paths.layout_npz(out)),
            "task_ids_sha256": task_ids_sha256(grid.task_ids),
            "datasets": {p.name: sha256_file(p) for p in paths.datasets(out)},
            "config": settings.to_dict(), "code_version": code_version()}


def model_card(base: dict, settings, measured: dict[str, dict], **fields) -> dict:
    """`base` (layout_card, or the promoted card a retrain starts from) stamped with the time now (UTC),
    every scenario's entry of `measured` ({"metrics", "checks", "model_config"}) over base's own entry,
    and `fields` (retrain's section)."""
    scenarios = {sc.name: {**base.get("scenarios", {}).get(sc.name, {}), "vehicles": sc.vehicles,
                           "pending": sc.pending, "metrics": measured[sc.name]["metrics"],
                           "checks": measured[sc.name]["checks"], "model_config": measured[sc.name]["model_config"],
                           # the model training started from (a pretrained one, another layout's), when not scratch
                           **({"started_from": measured[sc.name]["started_from"]}
                              if measured[sc.name].get("started_from") else {})}
                 for sc in settings.scenarios}
    return dict(base, created=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), scenarios=scenarios, **fields)
