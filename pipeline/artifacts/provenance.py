"""What a result was measured on and a model trained on, as SHA-256s: the metrics' provenance (the gate
reuses metrics whose provenance matches), the layout's input files by role (the model card's
`layout_inputs`), and the slots a model scores."""
from __future__ import annotations

import hashlib
from pathlib import Path

from . import paths


def eval_code_sha256() -> str:
    """The code that draws the states, runs the network and computes the metrics (and all it imports)."""
    from ..audit.codehash import code_sha256
    return code_sha256("pipeline.core.metrics", "pipeline.artifacts.models", "pipeline.artifacts.npz",
                       "pipeline.artifacts.chunks")


def provenance(out: Path, model: Path, settings) -> dict:
    """What a set of metrics was measured on: the gate reuses metrics whose provenance matches."""
    from ..audit import sha256_file
    return {"model_sha256": sha256_file(model), "layout_npz_sha256": sha256_file(paths.layout_npz(out)),
            "eval_seed": settings.seed, "eval_code_sha256": eval_code_sha256()}


def layout_input_files(layout_dir: Path, image: Path | None = None) -> dict[str, Path]:
    """Every input file of a layout, by role (layout.yaml only where there is one): `image` is the image
    map.yaml names, parsed from it unless the caller has (make layout reads each file once)."""
    from ..core.mapio import parse_map_yaml
    layout_dir = Path(layout_dir)
    files = {"map.yaml": layout_dir / "map.yaml", "tasks.yaml": layout_dir / "tasks.yaml"}
    files["image"] = parse_map_yaml(files["map.yaml"]).image if image is None else image
    if (layout_dir / "layout.yaml").exists():
        files["layout.yaml"] = layout_dir / "layout.yaml"
    return files


def layout_fingerprint(layout_dir: Path) -> dict:
    """SHA-256 of every input file of a layout, by role: what a model card claims to be trained on."""
    from ..audit import sha256_file
    return {role: sha256_file(path) for role, path in layout_input_files(layout_dir).items()}


def changed_inputs(layout_dir: Path, card: dict) -> list[str]:
    """The roles of the layout's input files (layout_fingerprint) that differ from the card's `layout_inputs`,
    a file added or removed included, sorted; empty when the layout is the one the model was trained on."""
    return changed_roles(layout_fingerprint(layout_dir), card)


def changed_roles(now: dict, card: dict) -> list[str]:
    """changed_inputs of a layout_fingerprint already taken (`now`)."""
    then = card.get("layout_inputs", {})
    return sorted(k for k in set(now) | set(then) if now.get(k) != then.get(k))


def task_ids_sha256(task_ids) -> str:
    """The card's `task_ids_sha256`: the slots a model scores, in their order (a model's output i is slot i)."""
    return hashlib.sha256(",".join(task_ids).encode()).hexdigest()
