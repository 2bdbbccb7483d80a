"""The floor preset (no weight per slot or per cell) and the settings that seed a run."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch

from pipeline.config import Train, load_settings
from pipeline.core.learn import fingerprint, model_config, resolve_preset, seed_text, trunk_stride
from pipeline.core.model import FloorNet, ModelConfig, n_params

REPO = Path(__file__).resolve().parents[1]


def test_the_default_run_keeps_its_batch_order_seed():
    # The promoted paper_two_aisle model was trained with this fingerprint (its layout.yaml's mixes since
    # 8a7bf6e, and norm: joint since 71fd893, which moved it): a new setting at its default, or the "auto"
    # preset resolving to "fast", must not move it (it seeds the batch order). tests/test_config.py pins the
    # same floor with the default training settings.
    # Since 2dad9cf the layout also asks for the attribute head, whose run started from that model: the base
    # run is the layout's settings without it, and the head's run has a fingerprint of its own.
    s = load_settings(REPO / "layouts" / "paper_two_aisle")
    assert s.train.attributes
    base = replace(s.train, attributes=False)
    cfg = model_config(base, (10, 22), 64)
    assert cfg.preset == "fast"                                            # "auto" on this floor
    assert fingerprint("x", seed_text(base, cfg.preset), cfg.to_dict(), s.scenarios[1], None) == "194077e8d0dd9921"
    assert seed_text(base, "fast") != seed_text(replace(base, rank_depth=2), "fast")   # a set new setting enters
    head = model_config(s.train, (10, 22), 64)
    assert head.attributes and fingerprint("x", seed_text(s.train, "fast"), head.to_dict(), s.scenarios[1],
                                           None) == "b34547b6faf17d7c"


def test_auto_takes_the_floor_preset_where_the_fast_one_would_grow_with_cells_x_slots():
    auto = Train(preset="auto")
    assert resolve_preset(auto, (22, 10), 64) == "fast"
    assert resolve_preset(auto, (225, 251), 200) == "floor"
    assert resolve_preset(Train(preset="fast"), (225, 251), 200) == "fast"   # a set preset is kept
    assert trunk_stride(auto, (225, 251), "floor") > trunk_stride(auto, (74, 44), "floor")


def floor_net(h, w, n_slots, n_aisles, stride=1):
    rng = np.random.default_rng(0)
    pick = rng.choice(h * w, n_slots, replace=False)
    aisle = np.arange(n_slots) % n_aisles
    cfg = ModelConfig(preset="floor", channels=8, dilations=(1, 2), head=16, stride=stride)
    torch.manual_seed(0)
    return FloorNet(pick, aisle, (h, w), cfg), SimpleNamespace(pick=pick, aisle=aisle)


def state(h, w, pick, pending, dest, vehicle):
    x = torch.zeros(1, 5, h * w)
    x[0, 0, vehicle] = 1
    x[0, 1, pick[pending]] = 1
    x[0, 2, pick[dest]] = 1
    x[0, 4] = 1
    return x.reshape(1, 5, h, w)


def test_the_floor_net_has_no_weight_per_slot_or_cell():
    small, _ = floor_net(10, 12, 20, 2)
    large, _ = floor_net(60, 70, 400, 9)
    assert n_params(small) == n_params(large)


def test_the_floor_net_scores_the_pending_slots_only_and_counts_destinations():
    net, f = floor_net(10, 12, 20, 2)
    x = state(10, 12, f.pick, [1, 4, 7], [0, 2], 5)
    s = net(x)
    assert s.shape == (1, 20)
    pending = torch.zeros(20, dtype=torch.bool)
    pending[[1, 4, 7]] = True
    assert (s[0, ~pending] == -1e4).all() and (s[0, pending] > -1e4).all()
    s.sum().backward()                                            # the trunk learns through the gathers
    assert net.stem.weight.grad.abs().sum() > 0
    # Moving a destination to another slot of the same aisle changes no aisle count.
    same_aisle = state(10, 12, f.pick, [1, 4, 7], [0, 12], 5)     # slot 12 is in aisle 0, as slot 2
    with torch.no_grad():
        a, b = net(x), net(same_aisle)
    assert torch.allclose(a, b)


def test_the_floor_is_computed_once_in_inference_and_matches_training_mode():
    net, f = floor_net(12, 14, 30, 3, stride=2)
    xs = torch.cat([state(12, 14, f.pick, [1, 2, 9], [3], v) for v in (0, 40, 90)])
    net.eval()
    with torch.no_grad():
        batch = net(xs)
        one_by_one = torch.cat([net(xs[i:i + 1]) for i in range(3)])   # the cached floor features
    assert net._floor is not None
    assert torch.allclose(batch, one_by_one, atol=1e-5)


def test_the_floor_net_reads_the_same_marks_from_the_images_and_from_the_states():
    # Training and evaluation take the floor preset's inputs straight from the states; dispatch renders
    # them. The two must give the same scores.
    from pipeline.core.batching import batchable
    from pipeline.core.learn import build_net
    from pipeline.core.grid import build_layout
    from pipeline.core.segmentation import segment
    from pipeline.core.states import draw, frame_of
    s = load_settings(REPO / "layouts" / "paper_two_aisle")
    grid, _ = build_layout(REPO / "layouts" / "paper_two_aisle", s)
    frame = frame_of(grid)
    regions = segment(grid, s.max_aisle_width).regions
    cfg = replace(model_config(replace(s.train, preset="floor"), frame.shape, len(grid.task_ids)), channels=8)
    torch.manual_seed(0)
    net = build_net(grid, regions, frame, cfg)
    data = batchable(frame, draw(grid, s.scenarios[1], 64, 0, "eval", 3), grid)
    net.train()
    assert torch.equal(data.scores(net, slice(None)), net(data.x.float()))
    net.eval()
    with torch.no_grad():
        assert torch.equal(data.scores(net, slice(None)), net(data.x.float()))


def test_a_floor_net_decides_single_states_with_any_pending_count():
    # ModelPolicy traces single-state networks; the floor preset's scored slots follow the pending count,
    # so it must not be traced on one count and then used for another.
    from pipeline.core.policy import ModelPolicy
    net, f = floor_net(10, 12, 20, 2)
    net.eval()
    policy = ModelPolicy({3: net}, frame=None)
    for pending in ([1, 4, 7], [1, 2, 4, 7, 9, 11, 15]):
        x = state(10, 12, f.pick, pending, [0], 5)
        chosen = policy.net(3, x)
        with torch.no_grad():
            s, eager = chosen(x), net(x)
        # the network that decides scores the pending slots as the eager one does, whatever count it first saw
        assert torch.allclose(s[0, pending], eager[0, pending], atol=1e-5), (s[0, pending], eager[0, pending])
        assert s[0, pending].argmax() == eager[0, pending].argmax()


def test_fresh_epochs_cycle_through_the_pending_mix():
    from pipeline.core.grid import build_layout
    from pipeline.core.draws import fresh_states
    from pipeline.core.states import frame_of
    s = load_settings(REPO / "layouts" / "paper_two_aisle")
    grid, _ = build_layout(REPO / "layouts" / "paper_two_aisle", s)
    sc = s.scenarios[1]                                         # 4 vehicles, 5 pending
    fresh = fresh_states(grid, frame_of(grid), sc, 50, 0, [3, 20, 70])
    assert [fresh(e).pending.shape[1] for e in range(5)] == [5, 3, 20, 61, 3]   # 70 capped at 64 - 3 slots
    assert all(len(fresh(e).order[0]) == fresh(e).pending.shape[1] for e in (1, 2))


def test_fresh_epochs_see_every_pair_of_the_pending_and_fleet_mixes():
    from itertools import product

    from pipeline.core.draws import mix_of
    for pending, fleets in (([3, 5, 10, 20, 40, 70], [2, 4, 6, 8]),         # 6 and 4 counts: gcd 2
                            ([3, 5, 10, 20, 40, 70], [2, 3, 4, 5, 6, 7, 8]),  # 6 and 7: paper_two_aisle's
                            ([3, 5], [2, 4, 6, 8])):                          # 2 and 4: one divides the other
        seen = [mix_of(e, pending, fleets) for e in range(1, 1 + len(pending) * len(fleets))]
        assert sorted(seen) == sorted(product(pending, fleets)), (pending, fleets)   # each pair once
    assert [mix_of(e, [], [2, 4, 6, 8])[1] for e in range(1, 5)] == [2, 4, 6, 8]     # a fleet mix alone: all of it
    assert mix_of(1, [], [2, 4]) == (None, 2) and mix_of(2, [3, 5, 10], []) == (5, None)


def test_fresh_epochs_draw_the_fleet_mix_capped_at_the_slots():
    from pipeline.core.grid import build_layout
    from pipeline.core.draws import fresh_states
    from pipeline.core.states import frame_of
    s = load_settings(REPO / "layouts" / "paper_two_aisle")
    grid, _ = build_layout(REPO / "layouts" / "paper_two_aisle", s)
    sc = s.scenarios[1]                                         # 4 vehicles, 5 pending, 64 slots
    fresh = fresh_states(grid, frame_of(grid), sc, 50, 0, [3, 70], [2, 8])
    shapes = [(fresh(e).pending.shape[1], fresh(e).dest.shape[1]) for e in range(5)]
    # epoch 0: the scenario's own; then (3, 2), (70, 8), (3, 8), (70, 2) vehicles; 70 capped at the free slots
    assert shapes == [(5, 3), (3, 1), (57, 7), (3, 7), (63, 1)]
    e2 = fresh(2)
    assert (e2.mask.sum(1) == 57).all() and len(np.unique(np.c_[e2.pending.numpy(), e2.dest.numpy()][0])) == 64


def test_per_batch_mixes_draw_every_pair_in_every_epoch():
    from pipeline.core.grid import build_layout
    from pipeline.core.batching import batches
    from pipeline.core.draws import fresh_states
    from pipeline.core.states import frame_of
    s = load_settings(REPO / "layouts" / "paper_two_aisle")
    grid, _ = build_layout(REPO / "layouts" / "paper_two_aisle", s)
    parts = fresh_states(grid, frame_of(grid), s.scenarios[1], 80, 0, [3, 70], [2, 8], per="batch")(1)
    assert sorted((p.pending.shape[1], p.dest.shape[1]) for p in parts) == [(3, 1), (3, 7), (57, 7), (63, 1)]
    assert sum(len(p) for p in parts) == 80
    assert len({p.vehicle[:5].numpy().tobytes() for p in parts}) == 4      # a stream of its own per pair
    schedule = batches(parts, 8, 10, torch.Generator().manual_seed(0))
    assert len(schedule) == 8 and sorted(j for j, _ in schedule) == [0, 0, 1, 1, 2, 2, 3, 3]   # 2 full batches each
    assert len(batches(parts, 8, 6, torch.Generator().manual_seed(0))) == 6                    # at most `steps`
    assert all(len(idx) == 8 and int(idx.max()) < 20 for _, idx in schedule)
