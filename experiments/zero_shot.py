"""Zero-shot accuracy of pretrained floor models on layout folders, every model on the same test states (issue 36).

    python -m experiments.zero_shot --models artifacts/pretrained /tmp/df/pretrained --layouts DIR... [--states 2000]

Each layout folder is built with its own settings (ingest and segment, as pretrain builds a floor); each model's
network is built for that floor from the model's config (core.pretrain.pretrained_config, without an attribute
head) and carries the model's shared weights; the test states are core.pretrain.test_sets' (s1: 4 vehicles 3
pending, s2: 4 vehicles 5 pending) drawn from --seed, the same for every model. Prints one markdown table row per
layout: s1 / s2 per model, in percent.
"""
from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import torch

from pipeline.artifacts import paths
from pipeline.artifacts.derived import grid_and_regions
from pipeline.config import load_settings
from pipeline.core.pretrain import SHARED, accuracies, make_floor, pretrained_config, test_sets
from pipeline.core.states import frame_of


def floor_for(model_dir: Path, name: str, grid, regions, train, seed: int):
    saved = torch.load(paths.pretrained_model(model_dir), weights_only=True, map_location="cpu")
    cfg = pretrained_config(saved["model_config"], dataclasses.replace(train, attributes=False), frame_of(grid))
    floor = make_floor(name, grid, regions, cfg, train, seed)
    missing, unexpected = floor.net.load_state_dict(saved["model"], strict=False)
    assert not unexpected and all(k.split(".")[0] not in SHARED for k in missing), (missing, unexpected)
    return floor


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", type=Path, nargs="+", required=True)
    ap.add_argument("--layouts", type=Path, nargs="+", required=True)
    ap.add_argument("--states", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=36)
    args = ap.parse_args(argv)
    torch.set_num_threads(2)
    print("| floor | slots | " + " | ".join(f"{m} s1 / s2" for m in args.models) + " |")
    print("|---|---|" + "---|" * len(args.models))
    for folder in args.layouts:
        settings = load_settings(folder)
        grid, regions = grid_and_regions(folder, settings)
        floors = [floor_for(m, folder.name, grid, regions, settings.train, args.seed) for m in args.models]
        sets = test_sets(floors[:1], args.states)                # the same states for every model
        accs = [accuracies([f], sets)[folder.name] for f in floors]
        cells = " | ".join(f"{100 * a['s1']:.2f} / {100 * a['s2']:.2f}" for a in accs)
        print(f"| {folder.name} | {len(grid.task_ids)} | {cells} |", flush=True)


if __name__ == "__main__":
    main()
