"""One floor-preset network trained on many floors at once: the loop of `python -m pipeline pretrain`.

Every floor gets its own FloorNet (its pick cells, aisles, coordinates and stride are buffers of that floor)
and all of them share one set of weights (SHARED: the stem, the trunk, the stride-free blocks, the norms,
the scorer, the distance head), so a batch of any floor steps the same parameters. Each epoch draws fresh
labelled states on every floor, a batch per (pending, fleet) pair drawn at random, and shuffles the batches
of all floors together. Held-out floors (never trained on) are scored every epoch: their accuracy is the
model's zero-shot accuracy on a floor it has not seen. A checkpoint after every epoch resumes a killed run.

Then, with pretrain.head_epochs, the same loop trains the attribute head alone (core.attrhead; add_head): one
set of its layers over every floor, each floor's scores in units of the spread of that floor's own, on states
with attributes drawn as section mix says and labelled by the extended rule (core.draws.attribute_labels), as a
layout's second phase trains it (stages/train.py). The rest of the network stays as the floors left it.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
import torch

from ..config import Scenario, Train
from .batching import Batchable, batchable, batches
from .grid import Layout
from .attrhead import AttributeHead, only_the_head_trains
from .draws import attribute_labels, mix_pairs, mix_scenario
from .learn import (accuracy, batch_size, build_net, distance_weight, optimiser, order_seed, resume, train_step,
                    trunk_stride)
from .model import ModelConfig
from .progress import bar as progress_bar
from .states import Frame, draw, frame_of
from .threads import Threads

SHARED = ("stem", "trunk", "down", "up", "norms", "score", "distance", "attribute_head")
# the scenarios every floor's zero-shot accuracy is reported on: the paper's 4 vehicles, 3 and 5 pending
TEST_SCENARIOS = (Scenario("s1", 4, 3, 1, 1), Scenario("s2", 4, 5, 1, 1))
TEST_ROUND = 1 << 20                  # the held-out floors' test states: a round no training draw reaches
HEAD_EPOCHS_FROM = 1 << 12            # the head's epoch e draws floor_parts' epoch this + e: past every floor epoch's


@dataclass
class Floor:
    """One floor ready to label and score: its grid, frame, net (the shared weights) and seed."""
    name: str
    grid: Layout
    frame: Frame
    net: torch.nn.Module
    seed: int
    dist_scale: float | None = None
    labels: object = None            # core.draws.attribute_labels of the floor, once the net has the head (add_head)


def floor_config(cfg: ModelConfig, train: Train, frame: Frame) -> ModelConfig:
    """The pretrained network's config on one floor: the stride that floor's size asks for (learn.trunk_stride)."""
    return dataclasses.replace(cfg, stride=trunk_stride(train, frame.shape, "floor"))


def make_floor(name: str, grid: Layout, regions: np.ndarray, cfg: ModelConfig, train: Train, seed: int,
               master: torch.nn.Module | None = None) -> Floor:
    """A Floor whose net carries `master`'s weights (the very modules, not copies); the first floor's net
    is the master itself."""
    frame = frame_of(grid)
    net = build_net(grid, regions, frame, floor_config(cfg, train, frame))
    if master is not None:
        for part in SHARED:
            setattr(net, part, getattr(master, part))
    return Floor(name, grid, frame, net, seed, grid.dist.largest() if cfg.distance_head else None)


def floor_parts(grid: Layout, frame: Frame, seed: int, dist_scale: float | None, train: Train, states: int,
                epoch: int, labels=None) -> list[Batchable]:
    """One floor's labelled training states of `epoch`: `states` fresh states, a batch per (pending, fleet)
    pair drawn from the mixes by the floor's seed and the epoch (a function of its arguments alone, so any
    process labels the same states). `labels` (core.draws.attribute_labels): with attributes, by the extended rule."""
    pairs, batch = mix_pairs(train.pending_mix, train.fleet_mix), batch_size(train, "floor")
    rng = np.random.default_rng([seed, epoch, 7])
    out = []
    for j in range(max(1, states // batch)):
        p, v = pairs[int(rng.integers(len(pairs)))]
        sc = mix_scenario(TEST_SCENARIOS[1], len(grid.task_ids), p, v)
        drawn = draw(grid, sc, batch, seed, "train", epoch * 4096 + j)
        extra = labels and labels(drawn, sc, "train_attributes", epoch * 4096 + j)
        out.append(batchable(frame, drawn, grid, dist_scale, extra))
    return out


def epoch_parts(floors: list[Floor], train: Train, states: int, epoch: int) -> list[list[Batchable]]:
    """Every floor's floor_parts of `epoch`, labelled in this process."""
    return [floor_parts(f.grid, f.frame, f.seed, f.dist_scale, train, states, epoch) for f in floors]


def head_parts(floors: list[Floor], train: Train, states: int, epoch: int) -> list[list[Batchable]]:
    """Every floor's states of the head's epoch `epoch`, with attributes: floor_parts' draws past the floors' epochs."""
    return [floor_parts(f.grid, f.frame, f.seed, None, train, states, HEAD_EPOCHS_FROM + epoch, f.labels)
            for f in floors]


def test_sets(floors: list[Floor], n: int) -> dict[str, dict[str, Batchable]]:
    """floor -> scenario -> its n fixed test states (the same every epoch), with attributes once the floor's net
    has the head (Floor.labels)."""
    def one(f: Floor, sc: Scenario) -> Batchable:
        states = draw(f.grid, dataclasses.replace(sc, pending=min(sc.pending, len(f.grid.task_ids) - sc.vehicles + 1)),
                      n, f.seed, "test", TEST_ROUND)
        return batchable(f.frame, states, f.grid, None, f.labels and f.labels(states, sc, "attributes", TEST_ROUND))
    return {f.name: {sc.name: one(f, sc) for sc in TEST_SCENARIOS} for f in floors}


def add_head(floors: list[Floor], heldout: list[Floor], settings) -> list[float]:
    """Give every floor's network the attribute head: one set of layers (the first floor's, `settings.seed`'s
    start) and each floor a scale of its own, the spread of that floor's own scores (AttributeHead.calibrate) on a
    batch of its states; leave only the head to train, and give each floor its labels with attributes
    (`settings`: sections mix, rule, battery). Returns the scales, training floors first."""
    torch.manual_seed(settings.seed)
    head, scales = AttributeHead(), []
    for f in floors + heldout:
        f.net.attribute_head = head if f is floors[0] else AttributeHead().sharing(head)
        f.labels = attribute_labels(f.grid, settings, f.seed)
        plain = floor_parts(f.grid, f.frame, f.seed, None, settings.train, 1, HEAD_EPOCHS_FROM - 1)[0]
        with torch.no_grad():
            scores = plain.scores(f.net.eval(), slice(None))
        scales.append(f.net.attribute_head.calibrate(scores, plain.pending))
    only_the_head_trains(floors[0].net)            # the rest of it is every floor's: frozen for all
    return scales


def accuracies(floors: list[Floor], sets: dict) -> dict[str, dict[str, float]]:
    """floor -> scenario -> accuracy (the pending slot the oracle picks) on its test states."""
    out = {}
    for f in floors:
        out[f.name] = {name: accuracy(f.net, data) for name, data in sets[f.name].items()}
        f.net.train()
    return out


def pretrain(floors: list[Floor], heldout: list[Floor], train: Train, epochs: int, states: int, test_states: int,
             ckpt, fp: str, code: str = "", progress: bool = True, on_epoch=None, label=None) -> dict:
    """Train the shared weights (floors[0].net's) for `epochs`; returns the curves, with every held-out
    floor's accuracy per epoch. Resumes from `ckpt` (artifacts.Checkpoint) when fingerprint and code match.
    `label(epoch)`: every floor's floor_parts of that epoch, from wherever they are labelled (default: here,
    epoch_parts); `label_seconds` is how long the loop waited for them."""
    label = label or (lambda epoch: epoch_parts(floors, train, states, epoch))
    master = floors[0].net
    steps = len(floors) * max(1, states // batch_size(train, "floor"))
    opt, sched = optimiser(master, train, "floor", epochs, steps)
    gen = torch.Generator().manual_seed(order_seed(fp))
    history, start, _ = resume(ckpt, fp, code, master, opt, sched, gen,
                               {"epoch": [], "loss": [], "train_acc": [], "seconds": [], "label_seconds": [],
                                "heldout": []}, progress)
    sets = test_sets(heldout, test_states)
    threads = Threads(train.threads, train.threads_from_load)
    for epoch in range(start, epochs):
        t0 = time.perf_counter()
        for f in floors:
            f.net.train()
        per_floor = label(epoch)
        parts = [part for floor in per_floor for part in floor]
        owner = [k for k, floor in enumerate(per_floor) for _ in floor]
        label_s = time.perf_counter() - t0
        schedule = batches(parts, batch_size(train, "floor"), steps, gen)
        total, correct, seen = 0.0, 0, 0
        for part, idx in progress_bar(schedule, progress, desc=f"  pretrain epoch {epoch + 1}/{epochs}",
                                      leave=False, unit="batch"):
            threads.tick()
            net, data = floors[owner[part]].net, parts[part]
            loss, scores, _ = train_step(net, opt, sched, data, idx, "floor", train, distance_weight(net, train, data))
            y = data.y[idx]
            total += loss.item() * len(y)
            correct += (scores.detach().masked_fill(~data.mask[idx], float("-inf")).argmax(1) == y).sum().item()
            seen += len(y)
        held = accuracies(heldout, sets)
        for key, v in (("epoch", epoch + 1), ("loss", total / seen), ("train_acc", correct / seen),
                       ("seconds", time.perf_counter() - t0), ("label_seconds", label_s), ("heldout", held)):
            history.setdefault(key, []).append(v)
        ckpt.save({"fingerprint": fp, "code": code, "model": master.state_dict(), "optimizer": opt.state_dict(),
                   "schedule": sched.state_dict(), "generator": gen.get_state(), "history": history, "epoch": epoch})
        if on_epoch:
            on_epoch(epoch + 1, history)
    return history


def shared_state(net: torch.nn.Module) -> dict:
    """The shared weights alone (no floor's buffers): what the pretrained model file keeps."""
    return {k: v.detach().cpu() for k, v in net.state_dict().items() if k.split(".")[0] in SHARED}


def pretrained_config(saved: dict, train: Train, frame: Frame) -> ModelConfig:
    """The network a layout fine-tunes from a pretrained model: the model's own config (its coordinates,
    blocks, widths) at the stride this floor's size asks for, with the attribute head when train.attributes
    asks for it (from the pretrained model's, when it has one: pretrain.head_epochs), and without it otherwise."""
    raw = dict(saved)
    raw["dilations"] = tuple(raw["dilations"])
    cfg = floor_config(ModelConfig(**raw), train, frame)
    return dataclasses.replace(cfg, attributes=train.attributes)
