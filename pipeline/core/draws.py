"""Each epoch's training states: fresh draws over the pending and fleet mixes, with attributes for a network
that reads them, and the other vehicles' destinations relocated within their aisles (core.learn's loop takes
them; core.pretrain and core.dagger draw over the same mixes).
"""
from __future__ import annotations

import dataclasses
import math
import zlib

import numpy as np
import torch

from .attributes import Hierarchy, draw_attributes, with_chargers
from .batching import Batchable, batchable
from .grid import Layout
from .recipe import fresh_pair_round
from .states import Frame, States, draw, relocate_destinations, split_rng


def augmenter(grid: Layout, frame: Frame, states: States, seed: int, name: str):
    """epoch -> the training states' destinations (N, V-1), relocated within their aisles (seeded per epoch)."""
    def augment(epoch: int) -> torch.Tensor:
        rng = np.random.default_rng([seed, zlib.crc32(name.encode()), epoch])
        return torch.from_numpy(relocate_destinations(grid.task_aisle, states.pending, states.dest, rng))
    return augment


def mix_of(epoch: int, pending_mix=(), fleet_mix=()) -> tuple[int | None, int | None]:
    """(pending, vehicles) of fresh epoch `epoch` >= 1 (None: the scenario's own). Both mixes step every
    epoch; a plain joint cycle (k mod lp, k mod lf) meets only lcm(lp, lf) of the lp x lf pairs (6 and 4
    values: even with even only), so the fleet sizes step once more every lcm(lp, lf) epochs, and
    len(pending_mix) x len(fleet_mix) epochs see every pair once."""
    k = epoch - 1
    lp, lf = len(pending_mix) or 1, len(fleet_mix) or 1
    p = pending_mix[k % lp] if pending_mix else None
    v = fleet_mix[(k + k // math.lcm(lp, lf)) % lf] if fleet_mix else None
    return p, v


def mix_pairs(pending_mix=(), fleet_mix=()) -> list[tuple[int | None, int | None]]:
    """The (pending, vehicles) pairs of one full cycle of the mixes (mix_of): with mix_per "batch", every
    epoch of fresh states shares its states among them, each pair its own batches."""
    return sorted({mix_of(e, pending_mix, fleet_mix) for e in
                   range(1, 1 + max(1, len(pending_mix)) * max(1, len(fleet_mix)))}, key=str)


def mix_scenario(scenario, n_slots: int, pending: int | None, vehicles: int | None):
    """`scenario` at one pair of the mixes (None: the scenario's own): the fleet at most the slots, the
    pending count at most the slots the fleet's other vehicles leave free."""
    v = min(vehicles or scenario.vehicles, n_slots)
    return dataclasses.replace(scenario, vehicles=v, pending=min(pending or scenario.pending, n_slots - (v - 1)))


def attribute_labels(grid: Layout, settings, seed: int):
    """(states, scenario, split, round) -> batchable's `attributes` for those states: the extended rule of
    `settings` (on a layout without chargers, its docks stand in for them, as evaluate scores it) and
    attributes drawn as settings.mix says, from the states' own stream of `split` ("train_attributes" for
    training states, "attributes" for held-out ones)."""
    rule = Hierarchy(with_chargers(grid, Hierarchy(grid, settings)), settings)

    def labels(states: States, scenario, split: str, round_: int) -> tuple:
        n, p = states.pending.shape
        rng = split_rng(seed, scenario, split, round_)
        return rule, draw_attributes(rng, n, p, settings.mix, len(grid.dock_ids))
    return labels


# "attributes" round of train's held-out states' attributes (evaluate draws rounds 0 and 1)
HOLDOUT_ATTRIBUTES_ROUND = 2


def fresh_states(grid: Layout, frame: Frame, scenario, n: int, seed: int, pending_mix=(), fleet_mix=(),
                 per: str = "epoch", dist_scale: float | None = None, attributes=None):
    """epoch -> a Batchable of n states drawn anew for that epoch (epoch 0: the scenarios stage's own
    training states, which are round 0 of the same stream). With `pending_mix` / `fleet_mix`, epoch
    e >= 1 draws its states with the pending count and fleet size mix_of(e) gives (the fleet at most
    the slots, the pending count at most the slots the fleet's other vehicles leave free). With
    per="batch", epoch e >= 1 is instead a list of Batchables, one per pair of the mixes, n in all:
    the loop's batches then come from every pair within each epoch (each batch from one pair). `attributes`
    (attribute_labels): the states carry attributes, drawn from the same rounds of their own stream."""
    n_slots = len(grid.task_ids)

    def labelled(sc, count: int, round_: int) -> Batchable:
        states = draw(grid, sc, count, seed, "train", round_)
        extra = attributes(states, sc, "train_attributes", round_) if attributes is not None else None
        return batchable(frame, states, grid, dist_scale, extra)

    def fresh(epoch: int):
        if epoch > 0 and (pending_mix or fleet_mix) and per == "batch":
            pairs = mix_pairs(pending_mix, fleet_mix)
            # each pair its own stream: round (epoch, pair) as one integer past any epoch-only round
            return [labelled(mix_scenario(scenario, n_slots, p, v), n // len(pairs), fresh_pair_round(epoch, j))
                    for j, (p, v) in enumerate(pairs)]
        sc = scenario
        if epoch > 0 and (pending_mix or fleet_mix):
            sc = mix_scenario(scenario, n_slots, *mix_of(epoch, pending_mix, fleet_mix))
        return labelled(sc, n, epoch)
    return fresh
