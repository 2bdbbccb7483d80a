"""The synthetic warehouse generator (pipeline/synth.py): the paper's layout byte for byte, seeded bytes,
every SLAM artefact on the map, the tiny preset through the whole pipeline, and clean refusals."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from scipy import ndimage

from conftest import PAPER_LAYOUT
from pipeline import synth
from pipeline.synth import geometry as synth_geometry
from pipeline.synth import draw as synth_draw
from pipeline.__main__ import main
from pipeline.config import LayoutError
from pipeline.core.mapio import load_map

# Small enough to draw in a blink, with every artefact on: outline racks with gaps, an open floor with
# speckle and unknown patches, a mid cross-aisle and a shifted origin.
NOISY = dataclasses.replace(synth.PRESETS["tiny"], slots_per_face=8, cross_aisles=1, cross_width=2.0,
                            open_floor=10.0, speckle=0.1, unknown_patches=2, rack_gaps=0.2,
                            origin=(-7.35, 12.5), seed=3)


def test_the_paper_preset_is_layouts_paper_two_aisle_byte_for_byte():
    # A promoted model is committed against these files' SHA-256.
    for name, data in synth.files(synth.PRESETS["paper_two_aisle"]).items():
        assert data == (PAPER_LAYOUT / name).read_bytes(), name


def test_same_seed_same_bytes_other_seed_other_map():
    first, again = synth.files(NOISY), synth.files(NOISY)
    assert first == again
    other = synth.files(dataclasses.replace(NOISY, seed=4))
    assert other["map.pgm"] != first["map.pgm"] and other["tasks.yaml"] == first["tasks.yaml"]


def test_every_slam_artefact_is_on_the_map(tmp_path):
    synth.write(tmp_path / "noisy", NOISY)
    occ = load_map(tmp_path / "noisy" / "map.yaml", 10**8)
    assert occ.meta.origin[:2] == (-7.35, 12.5)
    img = synth_draw.draw(NOISY)
    assert np.array_equal(occ.data == -1, img == synth_geometry.UNKNOWN)        # map_server reads 205 as unknown
    assert np.array_equal(occ.data == 100, img == synth_geometry.WALL)
    p = synth_geometry.plan(NOISY)
    res, pad = NOISY.resolution, synth_geometry.pad_of(NOISY)
    ht = img.shape[0]

    def window(x0, y0, x1, y1):
        return img[ht - synth_geometry.px(y1 + pad, res):ht - synth_geometry.px(y0 + pad, res),
                   synth_geometry.px(x0 + pad, res):synth_geometry.px(x1 + pad, res)]

    floor = window(0, 0, p.width, p.height)
    t = NOISY.rack_outline
    # Racks: an outline around an unknown interior, with free gaps in the outline.
    for x0, y0, x1, y1 in p.racks:
        assert (window(x0 + t, y0 + t, x1 - t, y1 - t) == synth_geometry.UNKNOWN).all()
    gaps = sum(int((window(x0, y0, x1, y1) == synth_geometry.FREE).sum()) for x0, y0, x1, y1 in p.racks)
    assert gaps > 0
    # Unknown outside the wall and in patches on the open floor (beyond the rack rows).
    assert (img[0] == synth_geometry.UNKNOWN).all() and (img[:, 0] == synth_geometry.UNKNOWN).all()
    racks_right = max(x1 for _, _, x1, _ in p.racks)
    open_floor = window(racks_right + 0.5, 0.5, p.width - 0.5, p.height - 0.5)
    patches, n = ndimage.label(open_floor == synth_geometry.UNKNOWN)
    assert n >= 1 and np.bincount(patches.ravel())[1:].max() > 20
    # Speckle: single non-free pixels with free all around, none inside an aisle.
    blocked = floor != synth_geometry.FREE
    lonely = blocked & (ndimage.convolve(blocked.astype(int), np.ones((3, 3), int), mode="constant") == 1)
    assert lonely.sum() >= 3
    for rect in p.aisle_rects:
        assert (window(*rect) == synth_geometry.FREE).all()


def test_a_noisy_floor_ingests_and_segments_as_annotated(tmp_path):
    from pipeline.core.segmentation import OPEN_FLOOR
    from pipeline.stages import ingest, segment
    layout = tmp_path / "noisy"
    synth.write(layout, NOISY)
    grid = ingest.run(layout, tmp_path / "art")
    seg = segment.run(layout, tmp_path / "art")
    assert seg.ok and len(grid.task_ids) == 32 and grid.aisle_names == ["A1", "A2"]
    assert (seg.regions == OPEN_FLOOR).sum() > 100


@pytest.mark.slow
def test_the_tiny_preset_goes_through_every_stage(tmp_path, capsys):
    from pipeline.stages import evaluate, gate, ingest, scenarios, segment, train
    layout, art = tmp_path / "tiny", tmp_path / "art"
    assert main(["synth", str(layout), "--preset", "tiny"]) == 0
    assert "16 slots in 2 aisles" in capsys.readouterr().out
    with open(layout / "layout.yaml", "a") as f:
        f.write("scenarios:\n  - {name: s1, vehicles: 3, pending: 3, train: 200, test: 200}\n"
                "train: {epochs: 1, holdout: 200, batch_size: 32, channels: 4, dilations: [1, 2]}\n"
                "gate: {eval_states: 200, min_accuracy: {s1: 0.0}, tisa_margin: 5.0}\n")
    grid = ingest.run(layout, art)
    assert grid.shape[0] * grid.shape[1] < 1000
    assert segment.run(layout, art).ok
    scenarios.run(layout, art)
    train.run(layout, art, progress=False)
    evaluated = evaluate.run(layout, art, progress=False)["s1"]
    assert 0.0 <= evaluated["accuracy_pending"] <= 1.0
    decision = gate.run(layout, art, progress=False)
    assert set(decision["scenarios"]) == {"s1"}
    assert json.loads((art / "tiny" / "eval" / "s1.json").read_text())["states"] == 200


@pytest.mark.parametrize("argv, says", [
    (["--aisles", "3", "--aisle-width", "1.2"], "--aisle-width 1.2 m is too narrow for the vehicle"),
    (["--preset", "S", "--cross-aisles", "5"], "are no longer than max_aisle_width"),
    (["--aisles", "2", "--rack-gaps", "0.1"], "--rack-gaps is 0.1 with solid racks"),
    (["--preset", "XL"], "--preset is 'XL'; expected one of"),
    (["--preset", "tiny", "--rotate", "4"], "--rotate is 4; expected 0, 1, 2 or 3 quarter turns"),
    (["--preset", "tiny", "--closed-ends", "1.5"], "--closed-ends is 1.5; expected a share in [0, 1]"),
    ([], "--aisles is missing"),
])
def test_a_bad_flag_is_one_clean_error_line(tmp_path, capsys, argv, says):
    assert main(["synth", str(tmp_path / "out"), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and says in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_an_existing_folder_is_kept_unless_forced(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert main(["synth", str(out), "--preset", "tiny"]) == 2
    assert "--force" in capsys.readouterr().err and (out / "notes.txt").exists()
    assert main(["synth", str(out), "--preset", "tiny", "--seed", "5", "--force"]) == 0
    assert sorted(q.name for q in tmp_path.iterdir()) == ["out"]            # no temp folder left beside it
    assert sorted(q.name for q in out.iterdir()) == ["layout.yaml", "map.pgm", "map.yaml", "tasks.yaml"]
    assert (out / "map.pgm").read_bytes() == synth.files(dataclasses.replace(synth.PRESETS["tiny"], seed=5))["map.pgm"]


# A floor with pretraining's irregular artefacts: dead ends, racks with one face of slots, boxes on the open floor.
IRREGULAR = dataclasses.replace(synth.PRESETS["tiny"], aisles=3, slots_per_face=8, cross_aisles=1, cross_width=2.0,
                                open_floor=10.0, rack_outline=0.0, rack_gaps=0.0, closed_ends=1.0, empty_faces=1.0,
                                clutter=8.0, partitions=2, seed=5)


def slot_distances(grid) -> np.ndarray:
    return np.asarray(grid.dist)[:, grid.pick]                  # (S, S) path metres between pick cells


def test_a_turned_floor_is_the_same_floor_turned(tmp_path):
    from pipeline.stages import ingest, segment
    base = dataclasses.replace(IRREGULAR, origin=(0.0, 0.0))
    grids = []
    for k in range(4):
        w = dataclasses.replace(base, rotate=k)
        synth.write(tmp_path / f"r{k}", w)
        img = synth_draw.draw(w)
        assert np.array_equal(load_map(tmp_path / f"r{k}" / "map.yaml", 10**8).data == 100, np.rot90(img, k) == 0)
        grids.append(ingest.run(tmp_path / f"r{k}", tmp_path / "art"))
        assert segment.run(tmp_path / f"r{k}", tmp_path / "art").ok
    h, wd = (n * base.resolution for n in synth_draw.image_shape(base, synth_geometry.plan(base)))
    x, y = grids[0].task_xy.T                                  # origin (0, 0): map frame = image metres
    for k, turned in enumerate([(x, y), (h - y, x), (wd - x, h - y), (y, wd - x)]):
        assert grids[k].task_ids == grids[0].task_ids
        assert np.allclose(grids[k].task_xy, np.stack(turned, 1), atol=1e-3)
        # the same paths, up to where the planning grid's cells fall on the turned floor
        assert np.abs(slot_distances(grids[k]) - slot_distances(grids[0])).max() <= 4 * base.cell_size


def test_dead_ends_one_faced_racks_and_clutter_are_on_the_floor_and_the_stages_take_it(tmp_path):
    from pipeline.stages import ingest, segment
    p = synth_geometry.plan(IRREGULAR)
    ends = [r for r in p.walls if r[2] <= max(x1 for _, _, x1, _ in p.racks)]
    assert len(ends) == len(p.aisle_rects)                     # closed_ends 1: every segment has a dead end
    assert len(p.walls) > len(ends)                            # and partitions on the open floor
    per_aisle = {a: {x for _, b, x, _ in p.slots if b == a} for a in ("A1", "A2", "A3")}
    assert all(len(faces) == 1 for faces in per_aisle.values())   # empty_faces 1: one face each, never none
    img, res, pad = synth_draw.draw(IRREGULAR), IRREGULAR.resolution, synth_geometry.pad_of(IRREGULAR)
    ht = img.shape[0]

    def window(x0, y0, x1, y1):
        return img[ht - synth_geometry.px(y1 + pad, res):ht - synth_geometry.px(y0 + pad, res),
                   synth_geometry.px(x0 + pad, res):synth_geometry.px(x1 + pad, res)]

    for rect in p.walls:
        assert (window(*rect) == synth_geometry.WALL).all()
    for rect in p.aisle_rects:
        assert (window(*rect) == synth_geometry.FREE).all()
    racks_right = max(x1 for _, _, x1, _ in p.racks)
    boxes, n = ndimage.label(window(racks_right + 0.1, 0.1, p.width - 0.1, p.height - 0.1) == synth_geometry.WALL)
    assert n >= 2 and np.bincount(boxes.ravel())[1:].min() >= (0.4 / res) ** 2 / 2
    # The stages take it, every slot reachable, and the walls lengthen paths: a dead end's slots are
    # farther from the aisle's other end than on the open floor.
    layouts = {}
    for name, w in (("irregular", IRREGULAR), ("open", dataclasses.replace(IRREGULAR, closed_ends=0.0))):
        synth.write(tmp_path / name, w)
        layouts[name] = ingest.run(tmp_path / name, tmp_path / "art")
        assert segment.run(tmp_path / name, tmp_path / "art").ok
    closed, opened = slot_distances(layouts["irregular"]), slot_distances(layouts["open"])
    assert np.isfinite(closed).all() and (closed >= opened - 1e-3).all() and (closed > opened + 1.0).any()


# SHA-256 of the four files (sorted by name, joined) as synth drew them before --racks-drawn existed (commit ab033e3)
BEFORE_RACKS_DRAWN = {
    "tiny": "091bc84230e8a6a284b39e00e7009ffec309280593265409e62c21f5c51db97c",
    "S": "ad74da9e868c9d4a1bf76006386e4aa4573c0e2fe5b0616c28f1135277758ae1",
}


@pytest.mark.parametrize("preset", sorted(BEFORE_RACKS_DRAWN))
def test_racks_drawn_default_is_todays_output_byte_for_byte(preset):
    import hashlib
    fs = synth.files(synth.PRESETS[preset])
    assert hashlib.sha256(b"".join(fs[k] for k in sorted(fs))).hexdigest() == BEFORE_RACKS_DRAWN[preset]
    assert synth.files(dataclasses.replace(synth.PRESETS[preset], racks_drawn="default")) == fs


def test_racks_are_drawn_each_of_three_ways_with_the_same_truth():
    """solid: every rack pixel occupied; outline: occupied outline around an inside that map_server reads as
    free; uprights: occupied squares only, at every bay boundary of both faces; the slots the same each way."""
    w = dataclasses.replace(synth.PRESETS["tiny"], rack_gaps=0.0, origin=None)
    p = synth_geometry.plan(w)
    res, pad = w.resolution, synth_geometry.pad_of(w)
    x0, y0, x1, y1 = p.racks[1]                                          # the double rack between the aisles
    h = synth_geometry.image_shape(w, p)[0]
    rows = slice(h - round((y1 + pad) / res), h - round((y0 + pad) / res))
    cols = slice(round((x0 + pad) / res), round((x1 + pad) / res))
    truth = synth.files(w)["tasks.yaml"]
    drawn = {}
    for way in ("solid", "outline", "uprights"):
        v = dataclasses.replace(w, racks_drawn=way)
        assert synth.files(v)["tasks.yaml"] == truth
        drawn[way] = synth_draw.draw(v)[rows, cols]
    assert (drawn["solid"] == synth_geometry.WALL).all()
    t = round(0.1 / res)
    assert (drawn["outline"][t:-t, t:-t] == synth_geometry.FREE).all()
    assert (drawn["outline"][[0, -1]] == synth_geometry.WALL).all() and (drawn["outline"][:, [0, -1]] == synth_geometry.WALL).all()
    ups = drawn["uprights"] == synth_geometry.WALL
    labels, n = ndimage.label(ups)
    bays = round((y1 - y0) / w.slot_pitch)
    assert n == 3 * (bays + 1)                                            # two faces and the back line, ends included
    assert ups.sum() == n * t * t and ((drawn["uprights"] == synth_geometry.FREE) | ups).all()
    with pytest.raises(LayoutError, match="--racks-drawn"):
        synth_geometry.check(dataclasses.replace(w, racks_drawn="dots"))
