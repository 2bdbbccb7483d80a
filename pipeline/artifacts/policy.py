"""The promoted policy as dispatch, the service, the simulator, coverage and retrain load it, and the
derived artifacts (layout.npz, segment.npz) rebuilt on demand for a committed model, never by retraining.

A module of its own, not part of artifacts/__init__.py: a stage that only reads and writes files does not
import the segmentation and the policy through it (make layout's skip logic hashes what a stage imports).
"""
from __future__ import annotations

from pathlib import Path

from ..config.errors import LayoutError
from . import paths
from .models import load_model
from .npz import load_layout, load_regions, save_layout, save_regions
from .onnx_cache import OnnxCache
from .paths import LAYOUT_NPZ, PROMOTED, SEGMENT_NPZ
from .promotion import promote, read_card, settle_promoted, verify_weights
from .provenance import changed_inputs, task_ids_sha256


def load_policy(art: Path, grid, promoted: Path, log=None):
    """The promoted networks of a layout as a core.policy.ModelPolicy, after checking the card."""
    from ..core.policy import ModelPolicy
    from ..core.states import frame_of
    card, shas = checked_card(grid, promoted)
    frame = frame_of(grid)
    regions = load_regions(art)
    nets = {}
    for name, sc in card["scenarios"].items():
        path = paths.scenario_model(promoted, name)
        if log is not None:
            log.add_input(path.name, path)
        nets[int(sc["pending"])] = load_model(path, grid, regions, frame)[0]
    return ModelPolicy(nets, frame, shas, OnnxCache())


def checked_card(grid, promoted: Path) -> tuple[dict, dict[int, str]]:
    """(card, pending count -> its weights' SHA-256: ModelPolicy.weights_sha256) of the promoted model, its
    weights checked against the card and the card against the layout; no network loaded."""
    if Path(promoted).name == PROMOTED:                 # a promotion killed midway left no promoted/
        settle_promoted(Path(promoted).parent)
    card = read_card(promoted)
    verify_weights(promoted, card)                      # SHA-256 before torch.load
    if card.get("layout") != grid.name or card.get("task_ids_sha256") != task_ids_sha256(grid.task_ids):
        raise LayoutError(f"{paths.card_json(promoted)}: model card is for layout {card.get('layout')!r} with "
                          f"other task slots; expected {grid.name!r} with the {len(grid.task_ids)} slots of its tasks.yaml")
    return card, {int(sc["pending"]): card.get("weights", {}).get(paths.model_file(name), "")
                  for name, sc in card["scenarios"].items()}


def promote_exported(art: Path, models: dict[str, Path], card: dict) -> Path:
    """promotion.promote, after putting the models' ONNX Runtime copies into the export store (export_ahead),
    so that a service swapping them in reads its exports instead of making them (seconds per network).
    Best effort: a model that cannot be exported ahead is promoted all the same (the service then exports
    it as it loads it, or runs it eagerly). Here and not in promote(): promotion.py is imported by stages
    that must not hash the policy's code."""
    import sys
    try:
        export_ahead(art, models, card)
    except Exception as exc:                  # noqa: BLE001 - a missing layout.npz, a foreign card, an exporter fault
        print(f"promote: the ONNX exports were not made ahead ({type(exc).__name__}: {exc}); the service will "
              f"make them when it loads the model", file=sys.stderr)
    return promote(art, models, card)


def export_ahead(art: Path, models: dict[str, Path], card: dict) -> None:
    """Put the ONNX Runtime copies (one-state and batch graphs) of the models into the export store
    (OnnxCache). Only the weights and the layout's frame matter to an export."""
    from ..core.policy import ModelPolicy
    from ..core.states import frame_of
    grid = load_layout(paths.layout_npz(art))
    regions, frame = load_regions(art), frame_of(grid)
    nets = {int(card["scenarios"][name]["pending"]): load_model(Path(path), grid, regions, frame)[0]
            for name, path in models.items()}
    policy = ModelPolicy(nets, frame, {}, OnnxCache())
    policy.batch_threads = 1                  # the batch graph too (serve.service.load's)
    policy.warm(grid)


def ensure_derived(layout_dir: Path, out: Path, settings, log=None) -> list[str]:
    """Rebuild what ingest and segment derive from the layout folder (layout.npz, segment.npz) when it is
    missing, as a fresh clone with a committed promoted model has it; returns the names rebuilt.
    When out/promoted/ holds a card, the layout folder must still be the one the model was trained on
    (its `layout_inputs`); a model is never retrained here. The layout lock is taken only when something is
    missing, so that dispatches and services reading a complete layout never refuse one another."""
    from .lock import layout_lock
    out, layout_dir = Path(out), Path(layout_dir)
    if not _missing(out):
        return []
    with layout_lock(out, "rebuild of layout.npz / segment.npz"):
        missing = _missing(out)                         # another run may have rebuilt them before the lock
        if missing:
            _rebuild(layout_dir, out, settings, missing)
    if log is not None:
        for name in missing:
            log.add_input(f"{name} (rebuilt)", _derived(out)[name])
    return missing


def _derived(out: Path) -> dict[str, Path]:
    return {LAYOUT_NPZ: paths.layout_npz(out), SEGMENT_NPZ: paths.segment_npz(out)}


def _missing(out: Path) -> list[str]:
    return [name for name, path in _derived(out).items() if not path.is_file()]


def _rebuild(layout_dir: Path, out: Path, settings, missing: list[str]) -> None:
    from ..core.grid import build_layout
    from .derived import checked_regions
    promoted = paths.promoted_dir(out)
    if paths.card_json(promoted).is_file():
        changed = changed_inputs(layout_dir, read_card(promoted))
        if changed:
            raise LayoutError(f"{paths.card_json(promoted)}: the model was trained on other layout inputs than "
                              f"{layout_dir} ({', '.join(changed)} differ); expected the same files to rebuild "
                              f"{', '.join(missing)} for it (run `make layout` to train for the new layout)")
    if LAYOUT_NPZ in missing:
        grid = build_layout(layout_dir, settings)[0]
        save_layout(grid, paths.layout_npz(out))
    else:
        grid = load_layout(paths.layout_npz(out))
    if SEGMENT_NPZ in missing:
        save_regions(out, checked_regions(grid, layout_dir, settings))
