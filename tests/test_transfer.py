"""core.transfer: what a network for a changed or another layout takes over from a trained one, on
hand-made state dicts (every rule, with its counts) and on real networks of two layouts."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from pipeline.core.learn import adapt, layout_ids
from pipeline.core.model import FastNet, FloorNet, ModelConfig, PaperNet, tied_axes
from pipeline.core.transfer import frame_cell_ids, index_map, transfer


def test_index_map_finds_each_new_id_among_the_old_ones_and_marks_new_ones():
    assert index_map(["T1", "T2", "T3"], ["T3", "T1", "T9"]).tolist() == [2, 0, -1]


def test_the_same_layout_keeps_every_parameter_as_it_was():
    src = {"w": torch.randn(3, 4), "emb": torch.randn(2, 5), "buf": torch.ones(2)}
    tgt = {"w": torch.zeros(3, 4), "emb": torch.zeros(2, 5), "buf": torch.zeros(2)}
    t = transfer(src, tgt, {"buf"}, {"emb": {"slot": 0}}, (["A", "B"], ["A", "B"]))
    assert t.summary() == {"kept": 22, "remapped": 0, "reinitialised": 0, "total": 22}
    assert torch.equal(t.state["w"], src["w"]) and torch.equal(t.state["emb"], src["emb"])
    assert torch.equal(t.state["buf"], tgt["buf"])           # a buffer describes the new layout: its own


def test_slot_rows_follow_their_task_ids_and_new_slots_keep_their_initial_values():
    src = {"emb": torch.arange(6.0).view(3, 2)}                        # rows of slots A, B, C
    init = torch.full((3, 2), -1.0)
    t = transfer(src, {"emb": init}, set(), {"emb": {"slot": 0}}, (["A", "B", "C"], ["C", "D", "A"]))
    assert t.state["emb"].tolist() == [[4.0, 5.0], [-1.0, -1.0], [0.0, 1.0]]
    assert (t.remapped, t.reinitialised, t.kept) == (4, 2, 0)
    assert t.tensors["emb"] == "partly remapped"
    assert torch.equal(init, torch.full((3, 2), -1.0))                  # the inputs are left as they were


def test_a_layer_over_cells_and_slots_maps_both_axes_and_needs_the_cells_to_map_at_all():
    src = {"fc": torch.arange(6.0).view(2, 3)}                         # (cells c1 c2, slots A B C)
    tgt = {"fc": torch.zeros(3, 2)}                                    # (cells c2 c3 c1, slots B A)
    t = transfer(src, tgt, set(), {"fc": {"cell": 0, "slot": 1}}, (["A", "B", "C"], ["B", "A"]),
                 (["c1", "c2"], ["c2", "c3", "c1"]))
    assert t.state["fc"].tolist() == [[4.0, 3.0], [0.0, 0.0], [1.0, 0.0]]
    assert (t.remapped, t.reinitialised) == (4, 2)
    unknown = transfer(src, tgt, set(), {"fc": {"cell": 0, "slot": 1}}, (["A", "B", "C"], ["B", "A"]), None)
    assert (unknown.remapped, unknown.reinitialised) == (0, 6) and unknown.tensors["fc"] == "reinitialised"


def test_a_changed_shape_or_a_missing_layer_is_reinitialised_and_counted():
    src = {"a": torch.ones(4, 3), "gone": torch.ones(2)}
    tgt = {"a": torch.zeros(5, 3), "new": torch.zeros(7)}
    t = transfer(src, tgt, set(), {}, ([], []))
    assert t.tensors == {"a": "reinitialised", "new": "reinitialised"}
    assert t.summary() == {"kept": 0, "remapped": 0, "reinitialised": 22, "total": 22}
    assert torch.equal(t.state["a"], tgt["a"])


def test_a_reordered_but_complete_slot_map_counts_as_remapped_not_kept():
    src = {"b": torch.tensor([1.0, 2.0])}
    t = transfer(src, {"b": torch.zeros(2)}, set(), {"b": {"slot": 0}}, (["A", "B"], ["B", "A"]))
    assert t.state["b"].tolist() == [2.0, 1.0] and t.tensors["b"] == "remapped" and t.remapped == 2


def test_frame_cells_share_an_id_where_two_frames_cover_the_same_place():
    # the same 1.2 m grid; the second frame starts one column further right and one row lower
    a = frame_cell_ids((-1.2, -1.2), 1.2, 10, (2, 4), (1, 4))     # 2 x 3 cells
    b = frame_cell_ids((-1.2, -1.2), 1.2, 10, (3, 5), (2, 5))
    assert len(a) == 6 and len(set(a)) == 6
    assert index_map(a, b).tolist() == [4, 5, -1, -1, -1, -1]       # b's top row is a's bottom row, cols 2-3
    # a grid whose origin moved by a whole cell, with the crop moved to match, names the same places
    assert frame_cell_ids((0.0, -1.2), 1.2, 10, (2, 4), (0, 3)) == a


def _frame(h, w, picks):
    return SimpleNamespace(pick=np.array(picks), base=np.zeros((2, h, w)), shape=(h, w))


def _fast(h, w, n_slots, stride=1):
    torch.manual_seed(0)
    regions = np.zeros((2, h * w), np.float32)
    regions[0, : h * w // 2] = 1
    regions[1, h * w // 2:] = 1
    return FastNet(np.arange(n_slots) % (h * w), np.arange(n_slots) % 2, regions,
                   ModelConfig(channels=4, dilations=(1, 2), stride=stride))


def test_each_network_names_its_slot_and_cell_tied_parameters_with_their_real_axes():
    fast = _fast(3, 4, 5)
    axes = tied_axes(fast)
    params = dict(fast.named_parameters())
    assert params["slot_embedding"].shape[axes["slot_embedding"]["slot"]] == 5
    assert params["vehicle_fc"].shape[axes["vehicle_fc"]["cell"]] == 12
    assert params["vehicle_fc"].shape[axes["vehicle_fc"]["slot"]] == 5
    paper = PaperNet(7, (5, 4, 3))
    (name, ax), = [(n, a) for n, a in tied_axes(paper).items() if n.endswith("weight")]
    assert dict(paper.named_parameters())[name].shape[ax["slot"]] == 7
    floor = FloorNet(np.arange(5), np.arange(5) % 2, (3, 4), ModelConfig(preset="floor", channels=4, dilations=(1,)))
    assert tied_axes(floor) == {}


def grid_of(ids, h, w, x0=0.0):
    """A stand-in for core.grid.Layout with what layout_ids reads: a 1 m grid of h x w cells."""
    return SimpleNamespace(task_ids=list(ids), origin=np.array([x0, 0.0]), cell_size=1.0, cells=np.zeros((h, w)))


def test_adapt_keeps_the_trunk_and_remaps_the_rows_of_slots_that_kept_their_ids():
    old_net, new_net = _fast(3, 4, 4), _fast(3, 5, 6)              # one column and two slots more
    with torch.no_grad():
        for p in old_net.parameters():
            p.add_(torch.randn_like(p))                            # "trained": unlike a fresh init
    old_ids = layout_ids(grid_of(["T1", "T2", "T3", "T4"], 3, 4), SimpleNamespace(rows=slice(0, 3), cols=slice(0, 4)))
    new_grid = grid_of(["T1", "T2", "T3", "T4", "T5", "T6"], 3, 5)
    fresh = {k: v.clone() for k, v in new_net.state_dict().items()}
    t = adapt(new_net, old_net.state_dict(), old_ids, new_grid, SimpleNamespace(rows=slice(0, 3), cols=slice(0, 5)))
    state = new_net.state_dict()
    assert torch.equal(state["stem.weight"], old_net.state_dict()["stem.weight"])       # kept
    assert torch.equal(state["slot_embedding"][:4], old_net.slot_embedding.detach())      # remapped by id
    assert torch.equal(state["slot_embedding"][4:], fresh["slot_embedding"][4:])          # new slots
    fc_old, fc_new = old_net.vehicle_fc.detach().view(3, 4, 4), state["vehicle_fc"].view(3, 5, 6)
    assert torch.equal(fc_new[:, :4, :4], fc_old)                   # the cells of the old frame, old slots
    assert torch.equal(state["pick"], fresh["pick"])                 # buffers: the new layout's
    n = sum(p.numel() for p in new_net.parameters())
    assert t.kept + t.remapped + t.reinitialised == n
    assert t.remapped == 4 * 8 + 12 * 4 and t.tensors["vehicle_fc"] == "partly remapped"


def test_adapt_without_the_source_layout_keeps_only_what_is_not_tied_to_slots_or_cells():
    old_net, new_net = _fast(3, 4, 4), _fast(3, 4, 4)
    t = adapt(new_net, old_net.state_dict(), None, grid_of(["T1", "T2", "T3", "T4"], 3, 4),
              SimpleNamespace(rows=slice(0, 3), cols=slice(0, 4)))
    assert t.tensors["slot_embedding"] == "reinitialised" and t.tensors["vehicle_fc"] == "reinitialised"
    assert t.tensors["stem.weight"] == "kept"


def test_a_stride_the_source_lacks_adds_layers_that_start_fresh():
    old_net, new_net = _fast(4, 4, 4), _fast(4, 4, 4, stride=2)
    ids = layout_ids(grid_of(["T1", "T2", "T3", "T4"], 4, 4), SimpleNamespace(rows=slice(0, 4), cols=slice(0, 4)))
    t = adapt(new_net, old_net.state_dict(), ids, grid_of(["T1", "T2", "T3", "T4"], 4, 4),
              SimpleNamespace(rows=slice(0, 4), cols=slice(0, 4)))
    assert t.tensors["down.weight"] == "reinitialised" and t.tensors["up.weight"] == "reinitialised"
    assert t.tensors["trunk.0.ht.weight"] == "kept" and t.tensors["vehicle_fc"] == "kept"


@pytest.mark.parametrize("bad", [torch.zeros(2, 5), torch.zeros(3)])
def test_a_slot_tied_parameter_whose_other_axis_changed_is_reinitialised(bad):
    t = transfer({"emb": bad}, {"emb": torch.ones(2, 4)}, set(), {"emb": {"slot": 0}}, (["A", "B"], ["A", "B"]))
    assert t.tensors["emb"] == "reinitialised" and torch.equal(t.state["emb"], torch.ones(2, 4))


def test_the_committed_changed_layout_is_paper_two_aisle_with_a_third_aisle(tmp_path):
    """layouts/paper_two_aisle_third_aisle: synth's paper_two_aisle preset with 3 aisles (map bytes as
    synth writes them), the 64 slots of paper_two_aisle under the same ids at the same places, 32 new."""
    import yaml

    from pipeline import synth
    from conftest import REPO
    new, old = (REPO / "layouts" / n for n in ("paper_two_aisle_third_aisle", "paper_two_aisle"))
    synth.write(tmp_path / "w", synth.from_flags("paper_two_aisle", {"aisles": 3}), force=True)
    for name in ("map.pgm", "map.yaml"):
        assert (new / name).read_bytes() == (tmp_path / "w" / name).read_bytes()
    tasks_new, tasks_old = (yaml.safe_load((d / "tasks.yaml").read_text())["tasks"] for d in (new, old))
    assert tasks_new[:64] == tasks_old and len(tasks_new) == 96
    assert {t["aisle"] for t in tasks_new[64:]} == {"A3"}
