"""What a training run on a layout starts from, and so which network it builds: the layout's own config, or the
pretrained floor model's (ARTIFACTS/pretrained/) when the run starts from it (stages/train.py; the bench's decision
rows build the network a user gets with it).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from ..core.learn import model_config, resolve_preset
from ..core.pretrain import pretrained_config
from . import paths
from .promotion import is_pretrained, read_card, verify_pretrained


def start_config(train, grid, frame, out: Path, init_from: Path | None, progress: bool):
    """(the network's config, the start folder or None): the layout's own config, or the pretrained network's
    at this floor's stride when the run starts from it (given, or train.pretrained's default). `preset: auto`
    on a floor small enough for the fast preset takes the floor preset when it has nothing else to start from
    and the pretrained floor model is there (auto_preset), so that no layout needs a scratch run."""
    cfg = model_config(auto_preset(train, out, init_from, frame.shape, len(grid.task_ids)), frame.shape,
                       len(grid.task_ids))
    init_from = init_from or default_start(train, cfg.preset, out, grid.name, progress)
    if init_from is not None and is_pretrained(init_from):
        verify_pretrained(init_from)                           # before its first torch.load
        saved = torch.load(paths.pretrained_model(init_from), weights_only=True)
        cfg = pretrained_config(saved["model_config"], train, frame)
    return cfg, init_from


def auto_preset(train, out: Path, init_from: Path | None, floor: tuple[int, int], n_slots: int):
    """train as given, or with the floor preset where "auto" would take the fast one on this floor (learn.resolve_preset:
    (h, w) cells and n_slots) and a fast run would train from scratch: no start model given, train.pretrained
    "auto" with a pretrained floor model in ARTIFACTS/pretrained/ to start from instead, and no promoted fast model
    of this layout (a layout keeps the preset it was promoted with: its retrain is the same recipe)."""
    if (train.preset != "auto" or init_from is not None or train.pretrained != "auto"
            or resolve_preset(train, floor, n_slots) != "fast"
            or not is_pretrained(paths.pretrained_dir(Path(out).parent)) or "fast" in promoted_presets(out)):
        return train
    return dataclasses.replace(train, preset="floor")


def promoted_presets(out: Path) -> set:
    """The presets of the layout's promoted models (none when it has no promoted model)."""
    card = paths.promoted_card(out)
    scenarios = read_card(card.parent).get("scenarios", {}) if card.is_file() else {}
    return {sc.get("model_config", {}).get("preset") for sc in scenarios.values()}


def default_start(train, preset: str, out: Path, name: str, progress: bool) -> Path | None:
    """The pretrained floor model a run with nothing else to start from fine-tunes (train.pretrained
    "auto", the floor preset, ARTIFACTS/pretrained/ holding a pretrain run's output), or None: from scratch."""
    folder = paths.pretrained_dir(Path(out).parent)
    if train.pretrained != "auto" or preset != "floor":
        return None
    if not is_pretrained(folder):
        if progress:              # another --artifacts root than the repository's, or a clone without it
            print(f"train {name}: no pretrained floor model in {folder} (train.pretrained: auto); training from "
                  f"scratch (copy the repository's artifacts/pretrained/ there to start from it)")
        return None
    if progress:
        print(f"train {name}: starting from the pretrained floor model in {folder} (train.pretrained: auto; "
              f"'off' trains from scratch)")
    return folder
