"""What train and retrain both decide about a layout's training, decided once: which scenario each network
trains on and serves (train.share), whether it trains on fresh draws over the mixes, and the seed streams.

Seed streams: core.states.draw names each split ("train", "eval", "replay", ...) and takes a round within it;
the numbers below are those rounds, and the other generators' seeds, by what they draw. Their values are the
ones the code used before they had names, so every state drawn and every seed is as it was.
"""
from __future__ import annotations

import numpy as np

from ..config import Scenario

# ---------------------------------------------------------------- which networks, on which states


def networks(settings) -> list[tuple[Scenario, list[Scenario]]]:
    """(the scenario a network trains on, the scenarios it serves) per network. With train.share, one network
    trained on the scenario with most pending tasks (the first of them) serves every scenario; else each
    scenario has its own."""
    if settings.train.share:
        shared = max(settings.scenarios, key=lambda sc: sc.pending)
        return [(shared, list(settings.scenarios))]
    return [(sc, [sc]) for sc in settings.scenarios]


def draws_fresh(train, preset: str) -> bool:
    """True when training draws new states every epoch (train.fresh; the floor preset always), over
    train.pending_mix x fleet_mix: then retrain's replay is drawn over those mixes too."""
    return train.fresh or preset == "floor"


# ---------------------------------------------------------------- seed streams

SCENARIO_ROUND = 0          # the scenarios stage's states: round 0 of their split (and fresh epoch 0 of "train")
TEST_ROUND = 0              # "eval" round 0: the gate's and evaluate's test states (core.metrics.eval_states)
HOLDOUT_ROUND = 1           # "eval" round 1: train's held-out states
PAIR_ROUNDS = 4096          # rounds of a stream per epoch or retrain round when each pair of the mixes draws
                            # its own (more than any mix has pairs)


def fresh_pair_round(epoch: int, pair: int) -> int:
    """The "train" round of pair `pair`'s fresh states in epoch `epoch` >= 1 (train.mix_per "batch"): past
    every epoch-only round, which is the epoch itself."""
    return epoch * PAIR_ROUNDS + 1 + pair


def replay_pair_round(k: int, pair: int) -> int:
    """The "replay" round of pair `pair`'s replayed states in retrain round `k`."""
    return k * PAIR_ROUNDS + pair


# Simulator seeds of retrain round k: gathering roll-outs 1000 k + i, held-out roll-outs 10,000 + 1000 k + i
# (a round 10 later gathers on a held-out seed of an earlier round, with another model).
SHIFT_SEEDS_PER_ROUND = 1000
HELDOUT_SEED = 10_000


def gather_seeds(k: int, n: int) -> list[int]:
    """The `n` roll-out shifts' seeds of retrain round `k`'s gathering."""
    return [SHIFT_SEEDS_PER_ROUND * k + i for i in range(n)]


def heldout_seeds(k: int, n: int) -> list[int]:
    """The `n` roll-out shifts' seeds of retrain round `k`'s held-out on-policy states."""
    return [HELDOUT_SEED + SHIFT_SEEDS_PER_ROUND * k + i for i in range(n)]


# numpy generators of a retrain round: default_rng([seed, round, stream])
ROUND_STREAMS = {"select": 7,     # the random part of the selection (retrain.select, random_share)
                 "replay": 11,    # which of the original training states are replayed
                 "head": 13,      # which logged states with attributes the attribute head learns (retrain.head_epochs)
                 "head_replay": 17,     # the attributes drawn onto the head's replayed states
                 "head_heldout": 19}    # the head's held-out states and their attributes


def round_rng(seed: int, k: int, stream: str) -> np.random.Generator:
    """The generator of `stream` (ROUND_STREAMS) in retrain round `k`."""
    return np.random.default_rng([seed, k, ROUND_STREAMS[stream]])
