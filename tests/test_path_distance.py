"""ModelConfig.path_distance / train.path_distance: the floor preset's scorer reads the path from the vehicle to
each pending slot, from the layout's own distance table (core/pathfeat.py)."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from pipeline import artifacts
from pipeline.artifacts.models import load_model, save_model
from pipeline.config import load_settings
from pipeline.core.batching import batchable
from pipeline.core.distances import DistTable
from pipeline.core.grid import build_layout
from pipeline.core.learn import accuracy, build_net, model_config, seed_text, train_scenario
from pipeline.core.pathfeat import PATH_METRES, PathTerms, crop_table
from pipeline.core.segmentation import segment
from pipeline.core.states import draw, frame_of, render

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def floor():
    """The paper floor (22 x 10 cells, 64 slots, 0.4 m cells) with a tiny floor-preset network's settings."""
    from conftest import paper_floor
    return paper_floor(floor_batch_size=32, head=32, path_distance=True, threads_from_load=False)


def net_for(floor, **changes):
    _, grid, frame, regions, train = floor
    torch.manual_seed(0)
    return build_net(grid, regions, frame, model_config(replace(train, **changes), frame.shape, len(grid.task_ids)))


def test_off_leaves_configs_and_seeds_as_before(floor):
    _, grid, frame, _, train = floor
    off = replace(train, path_distance=False)
    assert "path_distance" not in model_config(off, frame.shape, len(grid.task_ids)).to_dict()   # model files as before
    assert net_for(floor, path_distance=False).path is None
    assert seed_text(off, "floor") != seed_text(train, "floor")                                  # on: a run of its own
    assert seed_text(replace(train, preset="fast"), "fast") == seed_text(replace(off, preset="fast"), "fast")
    assert not model_config(replace(train, preset="fast"), frame.shape, len(grid.task_ids)).path_distance
    assert model_config(train, frame.shape, len(grid.task_ids)).to_dict()["path_distance"] is True


def test_the_terms_are_the_layouts_metres_and_flag_the_rules_choice(floor):
    s, grid, frame, _, _ = floor
    net = net_for(floor)
    states = draw(grid, s.scenarios[1], 400, 0, "eval", 5)
    data = batchable(frame, states, grid)
    _, vehicle, mask, dest = data.marks(slice(None))
    slots = torch.from_numpy(states.pending)
    want = np.asarray(grid.dist)[states.pending, states.vehicle[:, None]]           # (N, P) metres
    got = net.path.metres(vehicle, slots).numpy()
    np.testing.assert_allclose(got, want, rtol=2e-7)                                # the oracle's numbers, to a last bit
    assert np.array_equal(np.argsort(got, 1, kind="stable"), np.argsort(want, 1, kind="stable"))   # order and ties
    assert np.array_equal(got[:, :, None] == got[:, None, :], want[:, :, None] == want[:, None, :])
    counts = torch.zeros(len(states), len(grid.aisle_names)).index_add_(1, torch.from_numpy(grid.task_aisle), dest)
    cnt = counts.gather(1, torch.from_numpy(grid.task_aisle)[slots])
    near = cnt == cnt.min(1, keepdim=True).values
    terms = net.path(vehicle, slots, torch.ones_like(near), near)                   # (N, P, 3)
    np.testing.assert_allclose(terms[..., 0].numpy(), want / PATH_METRES, rtol=1e-6)
    assert float(terms[..., 1][near].min()) == 0.0
    flagged = terms[..., 2] > 0
    single = flagged.sum(1) == 1                                                    # no exact tie of the rule
    assert single.float().mean() > 0.8
    chosen = slots[single][flagged[single]]
    assert torch.equal(chosen, data.y[single])                                      # the flag is the rule's choice


def test_the_scores_read_the_distance_and_forward_agrees_with_training(floor):
    s, grid, frame, _, _ = floor
    net = net_for(floor).eval()
    states = draw(grid, s.scenarios[1], 32, 0, "eval", 6)
    data = batchable(frame, states, grid)
    x = torch.from_numpy(render(frame, states.vehicle, states.pending, states.dest)).float()
    with torch.no_grad():
        marks = data.scores(net, slice(None))
        assert torch.allclose(net(x), marks, atol=1e-5)                             # inference == training's path
        net.path.codes.copy_(net.path.codes.int().div(2, rounding_mode="floor"))     # half the paths
        changed = data.scores(net, slice(None))
    assert not torch.allclose(marks.masked_select(data.mask), changed.masked_select(data.mask))
    no_path = net_for(floor, path_distance=False).eval()
    assert no_path.score[0].in_features == net.score[0].in_features - 3


def test_the_table_stays_out_of_model_files_and_a_saved_model_reads_its_layouts(floor, tmp_path):
    s, grid, frame, regions, train = floor
    net = net_for(floor).eval()
    assert not any(k.startswith("path") for k in net.state_dict())                 # neither model file nor pretrained
    cfg = model_config(train, frame.shape, len(grid.task_ids))
    save_model(net, cfg, tmp_path / "m.pt", {})
    loaded, cfg2, _ = load_model(tmp_path / "m.pt", grid, regions, frame)
    assert cfg2.path_distance and loaded.path is not None
    data = batchable(frame, draw(grid, s.scenarios[1], 16, 0, "eval", 7), grid)
    with torch.no_grad():
        assert torch.equal(loaded(data.x.float()), net(data.x.float()))
    with pytest.raises(ValueError, match="no path table"):
        PathTerms(None)


def test_a_float_table_of_an_earlier_layout_file_reads_the_same_metres(floor):
    s, grid, frame, _, _ = floor
    full = np.asarray(grid.dist)                                                     # (S, H*W) float32, inf off the area
    old = DistTable.from_full(full, np.flatnonzero(np.isfinite(full[0])))
    terms = [PathTerms(crop_table(t, frame.crop_of_cell)) for t in (grid.dist, old)]
    states = draw(grid, s.scenarios[1], 50, 0, "eval", 8)
    vehicle = torch.from_numpy(frame.crop_of_cell[states.vehicle])
    slots = torch.from_numpy(states.pending)
    torch.testing.assert_close(terms[0].metres(vehicle, slots), terms[1].metres(vehicle, slots), rtol=2e-7, atol=0)


@pytest.mark.slow
def test_a_tiny_floor_net_with_the_path_learns_the_rule(floor, tmp_path):
    s, grid, frame, _, train = floor
    sc = s.scenarios[1]                                        # 4 vehicles, 5 pending
    train = replace(train, pending_mix=[], fleet_mix=[], lr=3e-3)
    train_set = batchable(frame, draw(grid, sc, 2048, 0, "train", 0), grid)
    hold = batchable(frame, draw(grid, sc, 2000, 0, "eval", 9), grid)
    net = net_for(floor)
    before = accuracy(net, hold)
    train_scenario(net, train_set, hold, train, "floor", artifacts.Checkpoint(tmp_path / "c.pt"), "fp", 3,
                   progress=False, target_stop=False)
    assert before < 0.9 and accuracy(net, hold) >= 0.99        # the rule's answers, on states it never saw


def test_pretraining_floors_share_the_weights_and_each_reads_its_own_table(floor):
    from pipeline.core.pretrain import make_floor, pretrained_config, shared_state
    from pipeline.stages.pretrain import network_config
    s, grid, frame, regions, train = floor
    other = REPO / "layouts" / "paper_two_aisle_third_aisle"
    s2 = load_settings(other)
    grid2, _ = build_layout(other, s2)
    regions2 = segment(grid2, s2.max_aisle_width).regions
    cfg = network_config(train)
    assert cfg.path_distance and cfg.to_dict()["path_distance"] is True
    torch.manual_seed(0)
    first = make_floor("a", grid, regions, cfg, train, 1)
    second = make_floor("b", grid2, regions2, cfg, train, 2, first.net)
    assert second.net.score is first.net.score and second.net.path is not first.net.path
    assert second.net.path.codes.data_ptr() == grid2.dist.codes.ctypes.data      # the layout's table, not a copy
    saved = shared_state(first.net)
    assert not any(k.startswith("path") for k in saved)
    cfg2 = pretrained_config(cfg.to_dict(), replace(train, attributes=False), frame_of(grid2))
    fresh = build_net(grid2, regions2, frame_of(grid2), cfg2).eval()               # as a layout starts from it
    missing, unexpected = fresh.load_state_dict(saved, strict=False)
    assert not unexpected and not any(k.startswith(("score", "stem", "trunk")) for k in missing)
    data = batchable(frame_of(grid2), draw(grid2, s2.scenarios[1], 16, 0, "eval", 3), grid2)
    with torch.no_grad():
        assert torch.equal(data.scores(fresh, slice(None)), data.scores(second.net.eval(), slice(None)))
