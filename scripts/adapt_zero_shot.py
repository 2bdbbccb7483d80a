"""Issue 12: how well a promoted model does on another layout before any training step (docs/adapt.md).

Builds the network train would build for the target layout, loads what still fits of the source model
exactly as `layout --from` does (core.learn.adapt), and prints its accuracy on the target's held-out
states (the train stage's own: train.holdout states of the scenario with the most pending tasks, the
same seed), with the transfer's counts.
Run: python scripts/adapt_zero_shot.py LAYOUT_DIR TARGET_ARTIFACTS/<layout> SOURCE_PROMOTED
(the target's ingest and segment must have run: layout.npz, segment.npz)
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from pipeline.artifacts import load_layout, load_regions, source_layout_ids  # noqa: E402
from pipeline.config import load_settings  # noqa: E402
from pipeline.core.learn import adapt, batchable, build_net, model_config, predict  # noqa: E402
from pipeline.core.states import draw, frame_of  # noqa: E402


def main(layout_dir: Path, out: Path, promoted: Path) -> int:
    settings = load_settings(layout_dir)
    grid, regions = load_layout(out / "layout.npz"), load_regions(out)
    frame = frame_of(grid)
    cfg = model_config(settings.train, frame.shape, len(grid.task_ids))
    sc = max(settings.scenarios, key=lambda s: s.pending)
    hold = batchable(frame, draw(grid, sc, settings.train.holdout, settings.seed, "eval", 1), grid)
    saved = torch.load(promoted / f"model-{sc.name}.pt", weights_only=True, map_location="cpu")
    if saved["model_config"]["preset"] != cfg.preset:
        print(f"{promoted}: the {saved['model_config']['preset']} preset; {layout_dir} takes {cfg.preset}: nothing fits")
        return 1
    torch.manual_seed(settings.seed)             # the train stage's initial weights for what does not fit
    net = build_net(grid, regions, frame, cfg)
    moved = adapt(net, saved["model"], source_layout_ids(promoted), grid, frame)
    acc = (predict(net, hold)[0] == hold.y).float().mean().item()
    print(f"{grid.name} {sc.name}: {moved.summary()}; held-out accuracy before training {acc:.4f} "
          f"({len(hold):,} states)")
    return 0


if __name__ == "__main__":
    sys.exit(main(*map(Path, sys.argv[1:4])))
