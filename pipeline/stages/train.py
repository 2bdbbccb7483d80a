"""Stage 4, train: the highway network learns the oracle's choice from rendered states.

Reads:  artifacts/<layout>/{layout.npz, segment.npz, scenarios/<scenario>-train.npz},
        optionally a promoted model to fine-tune from
Writes: artifacts/<layout>/train/<scenario>/{checkpoint.pt, model.pt}, logs/train-*.mcap

One plain loop per scenario: render a batch, score every slot, loss, step. A checkpoint after every
epoch holds the model, optimiser, schedule, RNG and curves, so a killed run resumes where it was.
Training stops at `epochs`, when `patience` epochs in a row each lower the loss by less than a
`saturation` fraction (the paper stops when the loss saturates), or when held-out accuracy reaches
`target_accuracy`. With `augment` (the default), each epoch sees the training states with the other
vehicles' destinations moved within their aisles, which leaves the rule's choice and order as
they are. `device: cuda` trains on a GPU; the saved weights are always CPU tensors.
"""
from __future__ import annotations

from pathlib import Path

import torch

from ..artifacts import Checkpoint, layout_lock, load_layout, load_regions, load_states, need, save_model
from ..audit import sha256_file
from ..config import LayoutError
from ..core.learn import (ESTIMATE_BATCHES, augmenter, batchable, build_net, fingerprint, fresh_states, model_config, seed_text,
                          train_scenario)
from ..core.model import PaperNet
from ..core.states import draw, frame_of
from ..stage import begin


def estimate(log, layout: str, scenario: str, epochs: int):
    """The line `make layout` prints once the first batches are timed: the training time to expect (also on
    the log's /train/<scenario>/estimate)."""
    def show(seconds: float, per_state_s: float, steps: int, batch: int) -> None:
        log.progress(f"/train/{scenario}/estimate", 0, seconds=seconds, ms_per_state=per_state_s * 1000,
                     batches=steps, batch=batch)
        line = (f"train {layout} {scenario}: estimated {seconds / 60:.1f} min for up to {epochs} epochs "
                f"({steps:,} batches of {batch}) at {per_state_s * 1000:.2f} ms a state, the rate of batches 2-"
                f"{ESTIMATE_BATCHES + 1} (less if the held-out target or the saturation stop ends it early; the "
                f"per-epoch held-out check and fresh draws come on top)")
        print(line, flush=True)
    return show


def run(layout_dir, artifacts_root=None, init_from: Path | None = None, progress: bool = True) -> dict:
    """Train one model per scenario; returns {scenario: history}."""
    settings, out, log = begin("train", Path(layout_dir), Path(artifacts_root or "artifacts"),
                               extra_config={"init_from": str(init_from) if init_from else None})
    results = {}
    with log, layout_lock(out, "train"):
        device = torch.device(settings.train.device)
        if device.type == "cuda" and not torch.cuda.is_available():
            raise LayoutError(f"{Path(layout_dir) / 'layout.yaml'}: 'train.device' is 'cuda', but this torch "
                              f"({torch.__version__}) sees no CUDA GPU; expected 'cpu' here, or a CUDA build of torch")
        log.add_input("layout.npz", out / "layout.npz")
        log.add_input("segment.npz", out / "segment.npz")
        grid = load_layout(out / "layout.npz")
        regions = load_regions(out)
        frame = frame_of(grid)
        cfg = model_config(settings.train, frame.shape, len(grid.task_ids))
        fresh = settings.train.fresh or cfg.preset == "floor"     # a new draw every epoch (the floor preset always)
        shared = max(settings.scenarios, key=lambda sc: sc.pending) if settings.train.share else None
        others = [sc for sc in settings.scenarios if sc is not shared] if shared else []   # served by `shared`
        for sc in [shared] if shared else settings.scenarios:
            data_path = out / "scenarios" / f"{sc.name}-train.npz"
            log.add_input(data_path.name, data_path)
            states = load_states(need(data_path))
            train_set = batchable(frame, states, grid)
            holdout = batchable(frame, draw(grid, sc, settings.train.holdout, settings.seed, "eval", 1), grid)
            torch.manual_seed(settings.seed)              # the same weights at the start of every run
            net = build_net(grid, regions, frame, cfg)
            if isinstance(net, PaperNet):                 # its input standardisation (a fine-tune loads its own)
                net.fit_input(train_set.x)
            epochs = settings.train.floor_epochs if cfg.preset == "floor" else settings.train.epochs
            init = (init_from / f"model-{sc.name}.pt") if init_from else None
            if init is not None and init.exists():
                net.load_state_dict(torch.load(init, weights_only=True, map_location="cpu")["model"])
                epochs = settings.train.fine_tune_epochs
            net.to(device)
            sc_dir = out / "train" / sc.name
            sc_dir.mkdir(parents=True, exist_ok=True)
            fp = fingerprint(sha256_file(data_path), seed_text(settings.train, cfg.preset), cfg.to_dict(), sc,
                             sha256_file(init) if init is not None and init.exists() else None)
            if progress:
                print(f"train {grid.name} {sc.name} (V={sc.vehicles}, P={sc.pending}): {cfg.preset} preset, "
                      f"{sum(p.numel() for p in net.parameters()):,} parameters, input {(5, *frame.shape)}, "
                      f"{len(train_set)} states, up to {epochs} epochs"
                      + (f" of fresh states (pending {settings.train.pending_mix or sc.pending}, "
                         f"vehicles {settings.train.fleet_mix or sc.vehicles})" if fresh else ""))
            topic = f"/train/{sc.name}"
            history = train_scenario(
                net, train_set, holdout, settings.train, cfg.preset, Checkpoint(sc_dir / "checkpoint.pt"), fp, epochs,
                on_epoch=lambda e, h, t=topic: log.progress(t, e, loss=h["loss"][-1], train_acc=h["train_acc"][-1],
                                                           holdout_acc=h["holdout_acc"][-1], seconds=h["seconds"][-1]),
                on_batch=lambda s, l, a, t=topic: log.progress(t + "/batch", s, loss=l, train_acc=a),
                progress=progress, augment=augmenter(grid, frame, states, settings.seed, sc.name)
                if settings.train.augment and not fresh else None,
                fresh=fresh_states(grid, frame, sc, len(states), settings.seed, settings.train.pending_mix,
                                   settings.train.fleet_mix, settings.train.mix_per) if fresh else None,
                target_stop=not (fresh and (settings.train.pending_mix or settings.train.fleet_mix)),
                on_estimate=estimate(log, grid.name, sc.name, epochs) if progress else None)
            for other in others:
                # The model trained on the most pending tasks serves the others (same weights, own file).
                other_dir = out / "train" / other.name
                other_dir.mkdir(parents=True, exist_ok=True)
                (other_dir / "checkpoint.pt").unlink(missing_ok=True)     # an earlier run's curves
                save_model(net, cfg, other_dir / "model.pt", {"scenario": other.name, "pending": other.pending,
                                                              "vehicles": other.vehicles, "fingerprint": fp,
                                                              "trained_on": sc.name})
                results[other.name] = history
            save_model(net, cfg, sc_dir / "model.pt", {"scenario": sc.name, "pending": sc.pending,
                                                       "vehicles": sc.vehicles, "fingerprint": fp})
            results[sc.name] = history
        log.metrics({name: {"epochs": len(h["epoch"]), "loss": h["loss"][-1], "holdout_acc": h["holdout_acc"][-1],
                            "seconds": float(sum(h["seconds"])), "trained_on": shared.name if shared else name}
                     for name, h in results.items()})
    return results


