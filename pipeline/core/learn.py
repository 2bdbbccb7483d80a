"""Learning the oracle's choice: the network a setting asks for, each epoch's training states (fresh draws
and the mixes, augmented destinations), the loss, and the one plain training loop (the labelled states
and their batch order: core.batching).

One loop per scenario: render a batch, score every slot, loss, step. A checkpoint after every
epoch holds the model, optimiser, schedule, RNG and curves, so a killed run resumes where it was.
Training stops at `epochs`, when `patience` epochs in a row each lower the loss by less than a
`saturation` fraction (the paper stops when the loss saturates), or when held-out accuracy reaches
`target_accuracy`. With `augment` (the default), each epoch sees the training states with the other
vehicles' destinations moved within their aisles, which leaves the rule's choice and order as
they are.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from dataclasses import replace

import numpy as np
import torch

from ..config import Train
from .batching import Batchable, batches
from .grid import Layout
from .losses import distance_loss, hinge_loss, masked_ce, pending_hinge, ranked_ce
from .model import GATE_BIAS, ModelConfig, build, region_inputs, tied_axes
from .pathfeat import crop_table
from .progress import bar as progress_bar
from .states import Frame
from .threads import Threads
from .transfer import Transfer, frame_cell_ids, transfer


# `train.stride: 0` picks the smallest stride whose blocks number at most this many: one decision then
# costs about the same on any floor (docs/experiments.md: how it was set).
AUTO_TRUNK_CELLS = 400
MAX_STRIDE = 4
# The floor preset runs its trunk once per batch, not once per state, so it affords more blocks; its
# stride grows with the floor so that the trunk's cost per batch stays about the same on any floor.
AUTO_FLOOR_BLOCKS = 1000
MAX_FLOOR_STRIDE = 16
# `train.preset: auto` without a pretrained start takes the fast preset while its vehicle-to-slot layer
# (cells x slots weights) stays small, and the floor preset beyond: that layer is what grows with the floor
# and the slots. paper_two_aisle (14,080) and Isaac (94,080) are under it; Nav2 (296,296) is over, where the
# floor preset did better (docs/results-history.md). With a pretrained start every floor takes the floor
# preset (artifacts/start.py's auto_preset).
FAST_MAX_CELL_SLOTS = 200_000


def resolve_preset(train: Train, floor: tuple[int, int], n_slots: int) -> str:
    """train.preset, or for "auto" the fast preset on floors whose (h * w) x slots is at most FAST_MAX_CELL_SLOTS
    (artifacts/start.py's auto_preset takes the floor preset there instead when a pretrained start is at hand)."""
    if train.preset != "auto":
        return train.preset
    return "fast" if floor[0] * floor[1] * n_slots <= FAST_MAX_CELL_SLOTS else "floor"


def trunk_stride(train: Train, floor: tuple[int, int], preset: str = "fast") -> int:
    """train.stride, or for 0 the smallest stride that leaves at most AUTO_TRUNK_CELLS blocks of the floor (h, w)
    (AUTO_FLOOR_BLOCKS for the floor preset)."""
    if train.stride:
        return train.stride
    h, w = floor
    budget, top = (AUTO_FLOOR_BLOCKS, MAX_FLOOR_STRIDE) if preset == "floor" else (AUTO_TRUNK_CELLS, MAX_STRIDE)
    return next((s for s in range(1, top) if -(-h // s) * -(-w // s) <= budget), top)


def model_config(train: Train, floor: tuple[int, int], n_slots: int) -> ModelConfig:
    """The network `train` asks for on a floor of (h, w) cells (the operating area's bounding box) with n_slots slots."""
    preset = resolve_preset(train, floor, n_slots)
    return ModelConfig(preset=preset, channels=train.channels, dilations=tuple(train.dilations), norm=train.norm,
                       stride=trunk_stride(train, floor, preset), gate_bias=GATE_BIAS[preset],
                       head=train.head, aisle_counts=train.aisle_counts,
                       distance_head=preset == "floor" and train.distance_aux > 0,
                       path_distance=preset == "floor" and train.path_distance,
                       attributes=train.attributes and preset != "paper")


def batch_size(cfg: Train, preset: str) -> int:
    """States per training batch: the paper's 10 for the paper preset, floor_batch_size for the floor one."""
    return {"paper": 10, "floor": cfg.floor_batch_size}.get(preset, cfg.batch_size)


def build_net(grid: Layout, regions: np.ndarray, frame: Frame, cfg: ModelConfig) -> torch.nn.Module:
    """The network `cfg` asks for on the layout `grid` (with path_distance, reading the layout's path table)."""
    slot_region, masks = region_inputs(regions, frame, grid.task_aisle)
    return build(cfg, frame, slot_region, masks, crop_table(grid.dist, frame.crop_of_cell) if cfg.path_distance else None)


def layout_ids(grid: Layout, frame: Frame) -> dict:
    """What a model file records of the layout it was trained on, so that a model for a changed or
    another layout can take over its slot and cell rows (adapt): the task ids, and where its frame lies."""
    return {"task_ids": list(grid.task_ids), "frame": {
        "origin": [float(v) for v in grid.origin], "cell_size": float(grid.cell_size),
        "grid_rows": int(grid.cells.shape[0]), "rows": [int(frame.rows.start), int(frame.rows.stop)],
        "cols": [int(frame.cols.start), int(frame.cols.stop)]}}


def cell_ids(ids: dict) -> list:
    """The frame cells' ids (core.transfer.frame_cell_ids) from a layout_ids record."""
    return frame_cell_ids(**ids["frame"])


def adapt(net: torch.nn.Module, source_state: dict, source_ids: dict | None, grid: Layout, frame: Frame) -> Transfer:
    """Load into `net` (built for `grid`) what still fits of a model trained on another layout (or on this
    one before it changed): core.transfer's rules, with slots matched by task id and cells by place.
    Without `source_ids` only what is not tied to slots or cells can be kept."""
    own = layout_ids(grid, frame)
    slots = (source_ids["task_ids"], own["task_ids"]) if source_ids else ([], own["task_ids"])
    cells = (cell_ids(source_ids), cell_ids(own)) if source_ids else None
    result = transfer(source_state, net.state_dict(), {n for n, _ in net.named_buffers()}, tied_axes(net),
                      slots, cells)
    net.load_state_dict(result.state)
    return result


# Rendered input values per chunk in `predict`: a chunk of (B, 5, h, w) float32 stays near 128 MB on
# any floor (2,048 states of paper_two_aisle's 22 x 10, about 100 of a 60,000-cell floor).
PREDICT_VALUES = 2 ** 25


@torch.no_grad()
def predict(net, data: Batchable, batch: int | None = None, progress: str | None = None
            ) -> tuple[torch.Tensor, torch.Tensor]:
    """(pending-only argmax, all-slot argmax) for every state, on the data's device; `progress`: the label
    of a bar with an ETA (stderr)."""
    net.eval()
    h, w = data.frame.shape
    batch = batch or max(1, min(2048, PREDICT_VALUES // (5 * h * w)))
    masked, full = [], []
    for i in progress_bar(range(0, len(data), batch), progress is not None, desc=progress, leave=False,
                              unit="batch"):
        s = data.scores(net, slice(i, i + batch))                  # (B, S)
        full.append(s.argmax(1))
        masked.append(s.masked_fill(~data.mask[i:i + batch], float("-inf")).argmax(1))
    return torch.cat(masked), torch.cat(full)


def accuracy(net, data) -> float:
    """The share of `data`'s states on which `net` takes the oracle's task (nan without states)."""
    return float((predict(net, data)[0] == data.y).float().mean()) if len(data) else float("nan")


def loss_fn(preset: str, cfg: Train, scores, y, mask, order, ties=None):
    """The preset's loss; `ties` (Batchable.ties) is read by the ranked loss with train.ties "any"."""
    if preset == "paper":
        return hinge_loss(scores, y, scores.shape[1]) if cfg.paper_hinge == "all" else pending_hinge(scores, order)
    if cfg.loss == "first":
        return masked_ce(scores, y, mask)
    return ranked_ce(scores, order, mask, cfg.rank_depth, ties if cfg.ties == "any" else None)


def distance_weight(net, cfg: Train, data: Batchable) -> float:
    """train.distance_aux where it applies: a net with the distance head and data with its targets; else 0."""
    return cfg.distance_aux if getattr(net, "distance", None) is not None and data.dist is not None else 0.0


def batch_loss(net, data: Batchable, idx, preset: str, cfg: Train, aux: float = 0.0):
    """(loss, scores (B, S), the distance head's loss or None) of the states `idx`: the ranking loss, plus
    `aux` x the distance head's loss when aux > 0 (distance_weight)."""
    mask, y = data.mask[idx], data.y[idx]
    ties = None if data.ties is None else data.ties[idx]                 # Batchable and retrain's Mixed carry them
    if aux:
        scores, pred, target = data.scores_distances(net, idx)          # + predicted and true distances (B, P)
        d_loss = distance_loss(pred, target)
        return loss_fn(preset, cfg, scores, y, mask, data.order[idx], ties) + aux * d_loss, scores, d_loss
    scores = data.scores(net, idx)                                       # (B, S) from (B, 5, h, w) states
    return loss_fn(preset, cfg, scores, y, mask, data.order[idx], ties), scores, None


def order_seed(fp: str) -> int:
    """The batch-order generator's seed of a run with fingerprint `fp`."""
    return int(hashlib.sha256(fp.encode()).hexdigest()[:8], 16)


def fingerprint(*parts) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:16]


# Train settings added after models were promoted, with their defaults: left out of the seed text while
# at the default, so that adding a setting does not change an existing run's batch order (and figures).
SEED_TEXT_SINCE = {"fresh": False, "floor_batch_size": 256, "floor_epochs": 60,
                   "pending_mix": [3, 5, 10, 20, 40, 70], "fleet_mix": [], "rank_depth": 0, "mix_per": "epoch",
                   "adapt_states": 8000, "aisle_counts": False, "distance_aux": 0.0, "head": 64,
                   "ties": "slot", "threads_from_load": True, "pretrained": "auto", "pretrained_epochs": 15,
                   "pretrained_states": 32000, "attributes": False,
                   "path_distance": False, "zero_shot_bar": 0.995}


def seed_text(train: Train, preset: str) -> str:
    """The train settings as they enter a run's fingerprint (its batch-order seed): the dataclass repr
    with the preset as resolved for the floor ("auto" -> the one it takes), without the settings of
    SEED_TEXT_SINCE that are at their defaults."""
    train = dataclasses.replace(train, preset=preset)
    if preset != "floor":                       # the distance head and the path input are the floor preset's only
        train = dataclasses.replace(train, distance_aux=SEED_TEXT_SINCE["distance_aux"], path_distance=False)
    shown = [f"{f.name}={getattr(train, f.name)!r}" for f in dataclasses.fields(train)
             if not (f.name in SEED_TEXT_SINCE and getattr(train, f.name) == SEED_TEXT_SINCE[f.name])]
    return f"{type(train).__name__}({', '.join(shown)})"


ESTIMATE_BATCHES = 10    # batches timed for the training estimate, after one warm-up batch


def optimiser(net, cfg: Train, preset: str, epochs: int, steps_per_epoch: int):
    """(AdamW, its one-cycle schedule over every step of the run): the paper preset at its own rate."""
    lr = cfg.paper_lr if preset == "paper" else cfg.lr
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=max(1, epochs * steps_per_epoch),
                                                pct_start=min(0.3, 0.3 / max(1, epochs)))  # warm up for ~0.3 epoch
    return opt, sched


def resume(ckpt, fp: str, code: str, net, opt, sched, gen: torch.Generator, history: dict, progress: bool
           ) -> tuple[dict, int, bool]:
    """(history, first epoch to run, done): from `ckpt` when its fingerprint and code match, loading the
    model, optimiser, schedule and batch-order generator; else the fresh history from epoch 0."""
    state = ckpt.load()
    if state is None or state.get("fingerprint") != fp or state.get("code", "") != code:
        return history, 0, False
    net.load_state_dict(state["model"])
    opt.load_state_dict(state["optimizer"])
    sched.load_state_dict(state["schedule"])
    gen.set_state(state["generator"])
    if progress:
        print(f"  resuming from {ckpt} after epoch {state['epoch'] + 1}")
    return state["history"], state["epoch"] + 1, bool(state.get("done"))


def save_state(ckpt, fp: str, code: str, net, opt, sched, gen: torch.Generator, history: dict, epoch: int,
               done: bool) -> None:
    """The checkpoint after `epoch`: what resume() loads to go on from the next one."""
    ckpt.save({"fingerprint": fp, "code": code, "model": net.state_dict(), "optimizer": opt.state_dict(),
               "schedule": sched.state_dict(), "generator": gen.get_state(), "history": history,
               "epoch": epoch, "done": done})


def epoch_states(train_set, epoch: int, fresh, augment):
    """Epoch `epoch`'s training states: `fresh(epoch)` past epoch 0 (epoch 0's draw is the train_set given),
    with `augment(epoch)`'s destinations."""
    if fresh is not None and epoch > 0:
        train_set = fresh(epoch)
    if augment is not None:
        train_set = replace(train_set, dest=augment(epoch))
    return train_set


class Estimate:
    """Times batches 1..ESTIMATE_BATCHES of the first epoch run (after a warm-up batch) and tells
    `on_estimate(seconds, per_state_s, steps, batch)` once what the `steps` of the run would take at that rate."""

    def __init__(self, on_estimate, steps: int, batch: int):
        self.on_estimate, self.steps, self.batch, self.t = on_estimate, steps, batch, 0.0

    def at(self, step: int, t0: float) -> None:
        if step == 1:
            self.t = time.perf_counter()
        elif step == ESTIMATE_BATCHES + 1:
            per_batch = (time.perf_counter() - self.t) / ESTIMATE_BATCHES
            self.on_estimate(per_batch * (self.steps - step) + (time.perf_counter() - t0), per_batch / self.batch,
                             self.steps, self.batch)


def train_step(net, opt, sched, data: Batchable, idx, preset: str, cfg: Train, aux: float):
    """One optimiser step on the states `idx`: (loss, scores (B, S), the distance head's loss or None)."""
    loss, scores, d_loss = batch_loss(net, data, idx, preset, cfg, aux)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    sched.step()
    return loss, scores, d_loss


def record(history: dict, epoch: int, loss: float, train_acc: float, holdout_acc: float, seconds: float,
           distance_loss: float | None) -> None:
    """Append an epoch to the curves (`distance_loss`: only with the distance head)."""
    for key, v in (("epoch", epoch), ("loss", loss), ("train_acc", train_acc), ("holdout_acc", holdout_acc),
                   ("seconds", seconds)):
        history[key].append(v)
    if distance_loss is not None:
        history["distance_loss"].append(distance_loss)


def report(history: dict) -> None:
    """The last epoch's line on stdout."""
    h = {k: v[-1] for k, v in history.items()}
    print(f"  epoch {h['epoch']}: loss {h['loss']:.4f}, train acc {h['train_acc']:.4f}, "
          f"held-out acc {h['holdout_acc']:.4f}"
          + (f", distance loss {h['distance_loss']:.5f}" if "distance_loss" in h else "")
          + f" ({h['seconds']:.0f} s)")


def stop_now(history: dict, cfg: Train, hold: float, epoch: int, epochs: int, fresh, target_stop: bool) -> bool:
    """The stop rules after epoch `epoch`: the last epoch, held-out accuracy at target_accuracy, or the loss
    saturated (`patience` epochs in a row each lower it by less than a `saturation` fraction)."""
    losses = history["loss"]
    flat = [losses[i - 1] - losses[i] < cfg.saturation * losses[i - 1] for i in range(1, len(losses))]
    # On fresh states every epoch the loss keeps falling slowly while accuracy still climbs: the
    # saturation rule (made for epochs over the same states) would stop such a run early.
    saturated = fresh is None and len(flat) >= cfg.patience and all(flat[-cfg.patience:])
    return (target_stop and hold >= cfg.target_accuracy) or saturated or epoch + 1 == epochs


def epoch_batches(net, opt, sched, parts: list, schedule: list, bar, preset: str, cfg: Train, aux: float,
                  threads, timing: tuple, on_batch=None) -> tuple[float, int, int, float]:
    """One epoch's optimiser steps over `schedule` ((part, batch indices) pairs, shown by `bar`): (summed
    loss, correct choices, states seen, summed distance loss). `timing`: (the Estimate told of each step or
    None, the epoch's start); `on_batch(step, mean loss, accuracy)` every 50th step."""
    device = next(net.parameters()).device
    estimate, t0 = timing
    net.train()
    total, correct, seen, dist_total = 0.0, 0, 0, 0.0
    for step in bar:
        if estimate is not None:
            estimate.at(step, t0)
        threads.tick()
        part, idx = schedule[step]
        data, idx = parts[part], idx.to(device)
        mask, y = data.mask[idx], data.y[idx]                     # (B, S), (B,)
        loss, scores, d_loss = train_step(net, opt, sched, data, idx, preset, cfg, aux)
        if d_loss is not None:
            dist_total += d_loss.item() * len(y)
        total += loss.item() * len(y)
        correct += (scores.detach().masked_fill(~mask, float("-inf")).argmax(1) == y).sum().item()
        seen += len(y)
        if step % 50 == 0:
            bar.set_postfix(loss=f"{total / seen:.4f}", acc=f"{correct / seen:.3f}")
            if on_batch:
                on_batch(step, total / seen, correct / seen)
    return total, correct, seen, dist_total


def train_scenario(net, train_set: Batchable, holdout: Batchable, cfg: Train, preset: str, ckpt,
                   fp: str, epochs: int, on_epoch=None, on_batch=None, progress: bool = True,
                   augment=None, fresh=None, target_stop: bool = True, on_estimate=None, code: str = "",
                   cycle: int = 0, on_cycle=None, on_threads=None) -> dict:
    """The training loop. Resumes from `ckpt` (load() -> dict or None, save(dict): artifacts.Checkpoint)
    when its fingerprint and `code` (a hash of the training code: a checkpoint that other code wrote is
    another run, though it seeds the same batch order) match; returns the curves.

    `augment(epoch)`, when given, returns the training states' destinations (N, V-1) for that epoch;
    `fresh(epoch)`, when given, returns that epoch's training states (a new draw each epoch from the
    second on; `train_set` is epoch 0's). `target_stop=False` leaves out the target_accuracy stop: for
    epochs drawn from a mix of pending counts and fleets, which the scenario's own held-out states do
    not represent (a model that has learnt the scenario's states may not yet have learnt the mix's).
    `on_estimate(seconds, per_state_s, steps, batch)`, when given, is called once, after the first
    ESTIMATE_BATCHES batches past a warm-up one: the seconds the epochs left would take at the rate measured
    over them (an upper bound where a stop rule ends training early). `on_cycle(seconds_left, epochs_done)`,
    when given with `cycle` > 0, is called once, after the first `cycle` epochs past epoch 0 (one cycle of
    the pending and fleet mixes, whose epochs cost more with more pending tasks), with what the epochs
    left would take at those epochs' mean time: the estimate above is timed on the scenario's own states.
    `on_threads(threads, others)`, when given, is told of every change of the thread count (core.threads)."""
    threads = Threads(cfg.threads, cfg.threads_from_load, on_change=on_threads)
    device = next(net.parameters()).device                  # labels move there once; images are rendered per batch
    train_set, holdout = train_set.to(device), holdout.to(device)
    batch = batch_size(cfg, preset)
    steps_per_epoch = len(train_set) // batch
    opt, sched = optimiser(net, cfg, preset, epochs, steps_per_epoch)
    # train.distance_aux: the distance head's loss beside the ranking loss, where the net has the head
    aux = distance_weight(net, cfg, train_set[0] if isinstance(train_set, list) else train_set)
    history = {"epoch": [], "loss": [], "train_acc": [], "holdout_acc": [], "seconds": [],
               **({"distance_loss": []} if aux else {})}
    gen = torch.Generator().manual_seed(order_seed(fp))          # batch order
    history, start, done = resume(ckpt, fp, code, net, opt, sched, gen, history, progress)
    if done:
        return history
    for epoch in range(start, epochs):
        t0 = time.perf_counter()
        train_set = epoch_states(train_set, epoch, fresh, augment)
        parts = [p.to(device) for p in (train_set if isinstance(train_set, list) else [train_set])]  # a mix: one per pair
        schedule = batches(parts, batch, steps_per_epoch, gen)
        estimate = Estimate(on_estimate, (epochs - start) * steps_per_epoch, batch) if on_estimate and epoch == start else None
        bar = progress_bar(range(len(schedule)), progress, desc=f"  epoch {epoch + 1}/{epochs}", leave=False,
                           unit="batch")
        total, correct, seen, dist_total = epoch_batches(
            net, opt, sched, parts, schedule, bar, preset, cfg, aux, threads, (estimate, t0),
            (lambda step, *figures: on_batch(epoch * steps_per_epoch + step, *figures)) if on_batch else None)
        # end of epoch: held-out accuracy, the curves, the stop rules, the checkpoint, the callbacks
        hold = (predict(net, holdout)[0] == holdout.y).float().mean().item()
        record(history, epoch + 1, total / seen, correct / seen, hold, time.perf_counter() - t0,
               dist_total / seen if aux else None)
        done = stop_now(history, cfg, hold, epoch, epochs, fresh, target_stop)
        save_state(ckpt, fp, code, net, opt, sched, gen, history, epoch, done)
        if on_epoch:
            on_epoch(epoch + 1, history)
        if on_cycle is not None and cycle > 0 and epoch == cycle and start <= cycle and not done:
            on_cycle(float(np.mean(history["seconds"][-cycle:])) * (epochs - epoch - 1), epoch + 1)
        if progress:
            report(history)
        if done:
            break
    return history
