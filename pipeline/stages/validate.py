"""`make validate`: CI's check of every promoted model in artifacts/*/promoted/.

For each: the weights' SHA-256 equal the card's; the card's layout inputs equal the layout folder's
files now; the layout is ingested and segmented afresh (in memory, so nothing under artifacts/
changes) and the models, re-evaluated on fresh seeded states, still clear their gate. And the pretrained
floor model make layout starts from (artifacts/pretrained/, when there): its SHA-256 against its card.
"""
from __future__ import annotations

from pathlib import Path

from ..artifacts import paths
from ..artifacts.derived import grid_and_regions
from ..artifacts.models import load_model
from ..artifacts.promotion import card_layout_dir, is_pretrained, read_card, verify_pretrained, verify_weights
from ..artifacts.provenance import changed_inputs
from ..config import LayoutError, load_settings
from ..core.metrics import checks, evaluate_model
from ..core.states import draw, frame_of


def validate_one(promoted: Path, n_states: int | None = None) -> list[str]:
    """Problems found with one promoted folder (empty: valid), re-evaluated on `n_states` fresh states per
    scenario (None: the layout's validate.states)."""
    card = read_card(promoted)
    verify_weights(promoted, card)
    layout_dir = card_layout_dir(promoted, card)
    if not (layout_dir / "map.yaml").exists():
        return [f"{promoted}: the card's layout folder {layout_dir} is not here"]
    changed = changed_inputs(layout_dir, card)
    if changed:
        return [f"{promoted}: layout {layout_dir} differs from the one the model was trained on "
                f"({', '.join(changed)} changed)"]
    settings = load_settings(layout_dir)
    n_states = settings.validate.states if n_states is None else n_states
    problems = []
    grid, regions = grid_and_regions(layout_dir, settings)       # a LayoutError is run's problem line (_safe)
    frame = frame_of(grid)
    for name, sc_card in card["scenarios"].items():
        sc = next((s for s in settings.scenarios if s.name == name), None)
        if sc is None:
            problems.append(f"{promoted}: scenario {name} of the card is not in the layout's settings")
            continue
        net, _, _ = load_model(paths.scenario_model(promoted, name), grid, regions, frame)
        states = draw(grid, sc, n_states, settings.seed, "eval", 9)   # a stream no other stage uses
        m = evaluate_model(net, grid, frame, states, settings.seed)
        failed = [c for c in checks(m, name, settings) if not c["ok"]]
        print(f"validate {grid.name} {name}: accuracy {m['accuracy_pending']:.4f}, TISA {m['tisa_model']:.3f} "
              f"(oracle {m['tisa_oracle']:.3f}, STD {m['tisa_std']:.3f}) on {n_states} fresh states: "
              f"{'ok' if not failed else 'FAILED'}")
        problems += [f"{promoted}: {name}: {c['check']} is {c['value']}, bar {c['bar']}" for c in failed]
    return problems


def run(artifacts_root: Path, n_states: int | None = None) -> int:
    folders = sorted(Path(artifacts_root).glob(f"*/{paths.PROMOTED}"))
    if not folders:
        expected = paths.promoted_card(Path(artifacts_root) / "<layout>")
        raise LayoutError(f"{artifacts_root}: no promoted models (expected {expected})")
    problems = []
    for promoted in folders:
        print(f"validate {promoted}: weights checksum ok" if not (p := _safe(validate_one, promoted, n_states))
              else "\n".join(f"error: {x}" for x in p))
        problems += p
    pretrained = paths.pretrained_dir(artifacts_root)
    if is_pretrained(pretrained):                     # the floor model make layout starts from
        p = _safe(lambda folder, _: verify_pretrained(folder) or [], pretrained, None)
        print(f"validate {pretrained}: pretrained model checksum ok" if not p else "\n".join(f"error: {x}" for x in p))
        problems += p
    print(f"validate: {len(folders)} promoted layout(s), {'all valid' if not problems else f'{len(problems)} problems'}")
    return 0 if not problems else 1


def _safe(fn, promoted, n):
    try:
        return fn(promoted, n)
    except LayoutError as exc:
        return [str(exc)]
