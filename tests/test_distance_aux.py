"""train.distance_aux: the floor preset's auxiliary head that learns the oracle's path distances."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from pipeline import artifacts
from pipeline.core.batching import batchable
from pipeline.core.learn import build_net, model_config, seed_text, train_scenario
from pipeline.core.losses import distance_loss
from pipeline.core.states import draw

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def floor():
    """The paper floor (22 x 10 cells, 64 slots) with a tiny floor-preset network's settings; the distance
    head off, each test turns it on, and the attribute head off (the layout asks for it since the committed
    model gained one; these tests are about the distance head)."""
    from conftest import paper_floor
    return paper_floor(floor_batch_size=16)


def net_for(floor, train):
    _, grid, frame, regions, _ = floor
    torch.manual_seed(0)
    return build_net(grid, regions, frame, model_config(train, frame.shape, len(grid.task_ids)))


def test_off_with_no_head_and_the_seed_text_of_before(floor):
    s, grid, frame, _, train = floor
    assert s.train.distance_aux == 3.0                                   # on by default, for the floor preset
    fast = replace(s.train, preset="fast")
    assert seed_text(fast, "fast") == seed_text(replace(fast, distance_aux=0.0), "fast")   # the fast preset's seed
    cfg = model_config(train, frame.shape, len(grid.task_ids))
    assert not cfg.distance_head and "distance_head" not in cfg.to_dict()    # model files as before
    assert net_for(floor, train).distance is None
    assert seed_text(train, "floor") == seed_text(replace(train, distance_aux=0.0), "floor")
    on = replace(train, distance_aux=1.0)
    assert seed_text(on, "floor") != seed_text(train, "floor")
    assert model_config(on, frame.shape, len(grid.task_ids)).to_dict()["distance_head"] is True
    assert not model_config(replace(on, preset="fast"), frame.shape, len(grid.task_ids)).distance_head


def test_the_scorer_width_is_a_setting_whose_default_keeps_the_seed(floor):
    _, grid, frame, _, train = floor
    assert model_config(train, frame.shape, len(grid.task_ids)).head == 64 == train.head
    wide = replace(train, head=128)
    assert model_config(wide, frame.shape, len(grid.task_ids)).head == 128
    assert net_for(floor, wide).score[0].out_features == 128
    assert seed_text(wide, "floor") != seed_text(train, "floor") == seed_text(replace(train, head=64), "floor")


def test_the_targets_are_the_oracles_distances_over_the_floors_largest(floor):
    s, grid, frame, _, _ = floor
    full = np.asarray(grid.dist)                                   # (S, H*W) metres, inf off the area
    scale = grid.dist.largest()
    assert scale == full[np.isfinite(full)].max()
    states = draw(grid, s.scenarios[1], 40, 0, "eval", 3)
    data = batchable(frame, states, grid, scale)
    want = full[states.pending, states.vehicle[:, None]] / scale   # (N, P)
    assert data.dist.shape == states.pending.shape
    np.testing.assert_allclose(data.dist.numpy(), want, rtol=1e-6)
    assert float(data.dist.min()) >= 0 and float(data.dist.max()) <= 1
    assert data.subset(torch.arange(5)).dist.shape == (5, states.pending.shape[1])
    assert batchable(frame, states, grid).dist is None             # without a scale: no targets


@pytest.mark.slow
def test_the_head_leaves_the_scores_alone_and_learns_the_distances(floor):
    s, grid, frame, _, train = floor
    net = net_for(floor, replace(train, distance_aux=1.0))
    data = batchable(frame, draw(grid, s.scenarios[1], 64, 0, "eval", 3), grid, grid.dist.largest())
    idx = torch.arange(64)
    net.train()
    scores, pred, target = data.scores_distances(net, idx)
    assert torch.equal(scores, data.scores(net, idx))             # the decision does not read the head
    assert pred.shape == target.shape == data.pending.shape
    first = distance_loss(pred, target)
    assert torch.isfinite(first) and first > 0
    first.backward()
    assert net.score[0].weight.grad.abs().sum() > 0               # it reaches the scorer's shared hidden layer
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    for _ in range(40):
        opt.zero_grad()
        loss = distance_loss(*data.scores_distances(net, idx)[1:])
        loss.backward()
        opt.step()
    assert distance_loss(*data.scores_distances(net, idx)[1:]) < 0.5 * first


@pytest.mark.slow
def test_a_weight_changes_training_and_zero_trains_as_without_the_head(floor, tmp_path):
    s, grid, frame, _, train = floor
    scale = grid.dist.largest()
    states = draw(grid, s.scenarios[1], 64, 0, "train", 0)
    hold = batchable(frame, draw(grid, s.scenarios[1], 16, 0, "eval", 1), grid)

    def trained(cfg, head: bool, name: str):
        net = net_for(floor, replace(cfg, distance_aux=1.0) if head else cfg)
        h = train_scenario(net, batchable(frame, states, grid, scale), hold, cfg, "floor",
                           artifacts.Checkpoint(tmp_path / f"{name}.pt"), "fp", 2, progress=False)
        return h, {k: v for k, v in net.state_dict().items() if not k.startswith("distance.")}
    plain, w_plain = trained(train, False, "plain")
    zero, w_zero = trained(train, True, "zero")                    # the head built, weight 0: not trained
    aux, w_aux = trained(replace(train, distance_aux=1.0), True, "aux")
    assert "distance_loss" not in plain and "distance_loss" not in zero
    assert all(torch.equal(w_plain[k], w_zero[k]) for k in w_plain) and plain["loss"] == zero["loss"]
    assert len(aux["distance_loss"]) == 2 and all(np.isfinite(aux["distance_loss"]))
    assert any(not torch.equal(w_plain[k], w_aux[k]) for k in w_plain)


@pytest.mark.slow
def test_a_retrain_fine_tune_of_a_net_with_the_head_trains_its_ranking(floor, tmp_path):
    # retrain's states (any number of pending tasks) carry no distance targets: the fine-tune of a floor
    # net with the head (the default on large floors) trains the ranking alone, and the weights move.
    from pipeline.core.dagger import Mixed, Pool
    s, grid, frame, _, train = floor
    cfg = replace(train, distance_aux=1.0)
    states = draw(grid, s.scenarios[1], 64, 0, "train", 0)
    data = Mixed(grid, frame, Pool(states.vehicle, states.pending, states.dest, np.zeros(len(states), np.int64)))
    net = net_for(floor, cfg)
    before = {k: v.clone() for k, v in net.state_dict().items()}
    h = train_scenario(net, data, data, cfg, "floor", artifacts.Checkpoint(tmp_path / "ft.pt"), "fp", 1, progress=False)
    assert "distance_loss" not in h and np.isfinite(h["loss"]).all()
    assert any(not torch.equal(before[k], v) for k, v in net.state_dict().items() if not k.startswith("distance."))


def test_retrain_states_carry_the_same_ties_as_training_states(floor):
    # train.ties "any" in a retrain fine-tune: retrain's Mixed marks the rule's exact ties along its order
    # as core.batching.batchable does for fixed-size states (to the depth it keeps).
    from pipeline.core.batching import batchable
    from pipeline.core.dagger import Mixed, Pool
    s, grid, frame, _, _ = floor
    states = draw(grid, s.scenarios[1], 256, 0, "train", 0)
    mixed = Mixed(grid, frame, Pool(states.vehicle, states.pending, states.dest, np.zeros(len(states), np.int64)))
    fixed = batchable(frame, states, grid)
    assert torch.equal(mixed.order, fixed.order) and torch.equal(mixed.ties, fixed.ties)
    assert (fixed.ties[:, 1:] == fixed.ties[:, :-1]).any()         # the states hold ties to compare
