"""The promoted folder: the model a layout dispatches with, its card, and the swaps that change it.

promote() builds promoted.tmp-*/ beside promoted/ and swaps it in by renames; rollback() swaps promoted.prev/
back. A crash at any step leaves a state heal_promoted() settles, so a reader finds one whole promoted/ (or
none, before the first promotion). read_card, verify_weights and card_layout_dir read a promoted folder back.
"""
from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path

from ..config.errors import LayoutError
from . import paths
from .lock import layout_lock
from .npz import load_layout
from .paths import PREV, PROMOTED
from .provenance import changed_inputs

# Folders beside promoted/ that only a promotion or a rollback in progress has: promoted.tmp-* is being
# built, promoted.old-* is the discarded promoted.prev/ being deleted, promoted.swap-* is the model a
# rollback moved aside. A crash can leave any of them; heal_promoted settles them.


def _reached(step: str) -> None:
    """Called between the steps of promote and rollback; does nothing. The kill tests replace it to stop a
    real process at each step (tests/test_faults.py)."""


def _rename(src: Path, dst: Path, step: str) -> None:
    """One rename of promote or rollback, then its kill point."""
    src.rename(dst)
    _reached(step)


def _leftovers(out: Path, kind: str) -> list[Path]:
    return sorted(Path(out).glob(f"{PROMOTED}.{kind}-*"))


def heal_promoted(out: Path) -> list[str]:
    """Settle what a promotion or rollback killed midway left, so that promoted/ is a whole model (the old
    one or the new one, never a mix) wherever there was one: a promoted/ missing while promoted.swap-*
    (a rollback's first step) or promoted.prev/ (a promotion's middle step) exists is renamed back; a
    rollback stopped after its second step is finished; half-built and half-deleted folders are removed.
    Returns one sentence per repair (empty: nothing to settle). Call it holding the layout's lock."""
    out = Path(out)
    final, prev = paths.promoted_dir(out), paths.prev_dir(out)
    said = []
    swaps = _leftovers(out, "swap")
    if not final.exists() and swaps:
        swaps[-1].rename(final)
        said.append(f"{final}: missing after a rollback was stopped; restored from {swaps[-1].name} (rollback undone)")
    elif not final.exists() and prev.exists():
        prev.rename(final)
        said.append(f"{final}: missing after a promotion was stopped; restored from {PREV}/ (the model before it)")
    elif final.exists() and not prev.exists() and swaps:
        swaps[-1].rename(prev)
        said.append(f"{prev}: missing after a rollback was stopped; finished the rollback ({swaps[-1].name} -> {PREV}/)")
    for path in _leftovers(out, "tmp") + _leftovers(out, "old"):
        shutil.rmtree(path)
        said.append(f"{path}: left by a stopped promotion; removed")
    return said


def settle_promoted(out: Path) -> list[str]:
    """For a reader of promoted/: heal_promoted when a stopped promotion or rollback left something to
    settle and no run holds the layout's lock (one that does is promoting, and renames promoted/ in a moment)."""
    out = Path(out)
    left = any(_leftovers(out, kind) for kind in ("tmp", "old", "swap"))
    if not left and (paths.promoted_dir(out).exists() or not paths.prev_dir(out).exists()):
        return []
    try:
        with layout_lock(out, "restore promoted/"):
            return heal_promoted(out)
    except LayoutError:
        return []


def promote(out: Path, models: dict[str, Path], card: dict) -> Path:
    """Write promoted/ atomically: build it beside as promoted.tmp-*, discard promoted.prev/ (renamed away,
    then deleted), move promoted/ to promoted.prev/, rename the new one in. Renames only, so a crash at any
    point leaves the old or the new model whole (heal_promoted, run first here, settles the rest).
    Call it holding the layout's lock."""
    from ..audit import sha256_file
    for said in heal_promoted(out):
        print(f"promote: {said}", file=sys.stderr)
    stamp = time.time_ns()
    tmp = out / f"{PROMOTED}.tmp-{stamp}"
    tmp.mkdir(parents=True)
    card = dict(card, weights={})
    for name, src in models.items():
        dst = paths.scenario_model(tmp, name)
        shutil.copyfile(src, dst)
        card["weights"][dst.name] = sha256_file(dst)
        _reached("copied " + dst.name)
    paths.card_json(tmp).write_text(json.dumps(card, indent=2, sort_keys=True) + "\n")
    _reached("built")
    final, prev, old = paths.promoted_dir(out), paths.prev_dir(out), out / f"{PROMOTED}.old-{stamp}"
    if final.exists():
        if prev.exists():
            _rename(prev, old, "prev discarded")
        _rename(final, prev, "moved aside")     # the one moment without promoted/: heal_promoted restores it
    _rename(tmp, final, "renamed")
    if old.exists():
        shutil.rmtree(old)
    return final


def rollback(out: Path) -> Path:
    """`promote --rollback`: promoted.prev/ becomes promoted/ again and the replaced model becomes
    promoted.prev/ (a second rollback undoes the first), after the restored folder's weights are checked
    against its card. Three renames (promoted -> promoted.swap-*, promoted.prev -> promoted, swap ->
    promoted.prev): a crash between them is settled by heal_promoted, never leaving a mix."""
    out = Path(out)
    final, prev = paths.promoted_dir(out), paths.prev_dir(out)
    with layout_lock(out, "promote --rollback"):
        for said in heal_promoted(out):
            print(f"promote --rollback: {said}", file=sys.stderr)
        if not prev.exists():
            raise LayoutError(f"{prev}: not found, so there is no earlier model to roll back to; expected the "
                              f"folder a promotion leaves (the gate keeps the replaced model there)")
        verify_weights(prev, read_card(prev))      # the model to restore is whole, before anything moves
        swap = out / f"{PROMOTED}.swap-{time.time_ns()}"
        if final.exists():
            _rename(final, swap, "swap aside")
        _rename(prev, final, "prev restored")
        if swap.exists():
            swap.rename(prev)
        return final


def read_card(promoted: Path, data: bytes | None = None) -> dict:
    """The model card of a promoted (or pretrain) folder; `data`: card.json's bytes, when the caller has
    read them already (make layout reads each file once)."""
    path = paths.card_json(promoted)
    try:
        return json.loads(path.read_text() if data is None else data.decode())
    except (OSError, json.JSONDecodeError) as exc:
        raise LayoutError(f"{path}: cannot read the model card ({exc})") from None


def verify_weights(promoted: Path, card: dict) -> None:
    """Every weights file's SHA-256 equals the card's, before anything loads it."""
    from ..audit import sha256_file
    for name, want in card.get("weights", {}).items():
        path = Path(promoted) / name
        if not path.exists():
            raise LayoutError(f"{path}: weights named by {paths.card_json(promoted)} are missing")
        got = sha256_file(path)
        if got != want:
            raise LayoutError(f"{path}: SHA-256 is {got}; the model card expects {want}")


def card_layout_dir(promoted: Path, card: dict) -> Path:
    """The card's layout folder: as written when absolute, else against the repository root the
    artifacts folder sits in (artifacts/<layout>/promoted -> ../../..), not the working directory."""
    path = Path(card["layout_dir"])
    if path.is_absolute():
        return path
    beside = Path(promoted).resolve().parents[2] / path
    return beside if beside.exists() else path



def verify_pretrained(folder: Path) -> None:
    """A LayoutError unless the pretrain folder's model.pt has the SHA-256 its card records."""
    from ..audit import sha256_file
    want, got = read_card(folder).get("model_sha256"), sha256_file(paths.pretrained_model(folder))
    if want != got:
        raise LayoutError(f"{paths.pretrained_model(folder)}: SHA-256 {got[:12]}... differs from its card's "
                          f"model_sha256 {str(want)[:12]}...; expected the file the card was written for "
                          f"(make pretrain writes both)")


def is_pretrained(folder: Path) -> bool:
    """Whether `folder` is a pretrain run's output (model.pt and a card of kind "pretrained"), not a promoted folder."""
    folder = Path(folder)
    return (paths.pretrained_model(folder).is_file() and paths.card_json(folder).is_file()
            and read_card(folder).get("kind") == "pretrained")


def source_layout_ids(promoted: Path) -> dict | None:
    """The task ids and frame (core.learn.layout_ids) of the layout a promoted model was trained on: from
    its model files, which record them; for a model saved before they did, from the layout.npz beside
    promoted/ or the card's layout folder while either still matches the card; None when none does
    (the layout changed since, and nothing recorded it)."""
    import torch

    from ..core.learn import layout_ids
    from ..core.states import frame_of
    promoted = Path(promoted)
    if is_pretrained(promoted):                 # trained on many floors, none of them this one
        return None
    for path in paths.scenario_models(promoted):
        ids = torch.load(path, weights_only=True, map_location="cpu").get("layout_ids")
        if ids:
            return ids
    card = read_card(promoted)
    npz = paths.layout_npz(promoted.parent)
    if npz.is_file():
        from ..audit import sha256_file
        if sha256_file(npz) == card.get("layout_npz_sha256"):
            grid = load_layout(npz)
            return layout_ids(grid, frame_of(grid))
    layout_dir = card_layout_dir(promoted, card)
    try:
        same = (layout_dir / "map.yaml").is_file() and not changed_inputs(layout_dir, card)
    except (OSError, LayoutError):
        same = False
    if same:
        from ..config import load_settings
        from ..core.grid import build_layout
        grid = build_layout(layout_dir, load_settings(layout_dir))[0]
        return layout_ids(grid, frame_of(grid))
    return None
