"""propose: a tasks.yaml read from the map alone (core/racks.py, stages/propose.py), against synth's truth."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from pipeline.artifacts import paths
from pipeline.audit import log_pattern
from pipeline.config import LayoutError, Propose
from pipeline.core import racks, slotmatch
from pipeline.core.mapio import load_map
from pipeline import synth

from conftest import FREE, UNKNOWN, WALL, files_under, map_yaml_text, write_pgm

# tiny with every degradation synth draws: outlines with gaps (the preset's), speckle and unknown blobs on an
# open floor (wider than propose.max_aisle_width: a narrower one is an aisle, as a real one would be)
TINY = dataclasses.replace(synth.PRESETS["tiny"], speckle=0.2, unknown_patches=2, open_floor=10.0)


def truth_of(folder: Path) -> list[tuple]:
    return [(t["id"], t["aisle"], t["x"], t["y"]) for t in yaml.safe_load((folder / "tasks.yaml").read_text())["tasks"]]


def true_faces(w: synth.Warehouse) -> int:
    """Rack faces that border an aisle: two per aisle per rack block."""
    return 2 * w.aisles * (w.cross_aisles + 1)


def assert_exact(p: racks.Proposal, truth: list[tuple], pitch: float, faces: int):
    s = slotmatch.score(p.slots, truth, pitch / 2)
    assert (s.matched, s.proposed, s.true) == (len(truth), len(truth), len(truth)), s
    assert s.partition, s
    assert len(p.faces) == faces
    assert len({a for _, a, _, _ in p.slots}) == len({a for _, a, _, _ in truth})


def map_folder(tmp_path: Path, img: np.ndarray, resolution: float = 0.05) -> Path:
    folder = tmp_path / "floor"
    folder.mkdir()
    write_pgm(folder / "map.pgm", img)
    (folder / "map.yaml").write_text(map_yaml_text(resolution=resolution, free_thresh=0.196))
    return folder


# ---------------------------------------------------------------- synth floors

@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tiny_floors_with_every_degradation_are_read_exactly(tmp_path, seed):
    w = dataclasses.replace(TINY, seed=seed)
    folder = tmp_path / "tiny"
    synth.write(folder, w)
    p = racks.propose(load_map(folder / "map.yaml"), Propose(slot_pitch=w.slot_pitch))
    assert_exact(p, truth_of(folder), w.slot_pitch, true_faces(w))
    assert [a.name for a in p.aisles] == ["A1", "A2"] and len(p.racks) == w.aisles + 1
    assert p.aisles[0].centre[0] < p.aisles[1].centre[0]              # reading order: left to right


def test_cross_aisles_keep_one_aisle_per_column(tmp_path):
    """A rack column cut by cross-aisles holds one aisle, as synth's truth has it."""
    w = dataclasses.replace(TINY, slots_per_face=8, cross_aisles=1)
    synth.write(tmp_path / "f", w)
    p = racks.propose(load_map(tmp_path / "f" / "map.yaml"), Propose(slot_pitch=w.slot_pitch))
    assert_exact(p, truth_of(tmp_path / "f"), w.slot_pitch, true_faces(w))


def test_a_turned_floor_is_read_along_its_rows(tmp_path):
    """The tiny floor turned by 20 degrees: the dominant direction is found and the slots turn with it."""
    folder = tmp_path / "tiny"
    synth.write(folder, TINY)
    omap = load_map(folder / "map.yaml")
    img = cv2.imread(str(folder / "map.pgm"), cv2.IMREAD_UNCHANGED)
    h, w = img.shape
    m = cv2.getRotationMatrix2D((w / 2, h / 2), 20.0, 1.0)           # anticlockwise on screen
    m[:, 2] += [h / 2, h / 2]
    turned = cv2.warpAffine(img, m, (w + h, h + h), flags=cv2.INTER_NEAREST, borderValue=UNKNOWN)
    out = map_folder(tmp_path, turned)
    res, (ox, oy) = omap.meta.resolution, omap.meta.origin[:2]
    truth = []
    for tid, a, x, y in truth_of(folder):                            # map frame -> pixel -> turned pixel -> map frame
        u, v = (x - ox) / res, h - (y - oy) / res
        tu, tv = m @ (u, v, 1.0)
        truth.append((tid, a, tu * res, (h + h - tv) * res))
    p = racks.propose(load_map(out / "map.yaml"), Propose(slot_pitch=TINY.slot_pitch))
    assert abs(p.angle - 20.0) < 1.0
    assert_exact(p, truth, TINY.slot_pitch, true_faces(TINY))


def test_forced_orientation_reads_only_rows_along_it(tmp_path):
    synth.write(tmp_path / "f", TINY)
    omap = load_map(tmp_path / "f" / "map.yaml")
    p = racks.propose(omap, Propose(slot_pitch=1.0, orientation=90.0))
    assert_exact(p, truth_of(tmp_path / "f"), 1.0, true_faces(TINY))
    with pytest.raises(LayoutError, match="no rack rows"):
        racks.propose(omap, Propose(slot_pitch=1.0, orientation=0.0))


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["S", "M"])
def test_benchmark_classes_are_read_exactly(tmp_path, preset):
    w = synth.PRESETS[preset]
    synth.write(tmp_path / preset, w)
    p = racks.propose(load_map(tmp_path / preset / "map.yaml"), Propose(slot_pitch=w.slot_pitch))
    assert_exact(p, truth_of(tmp_path / preset), w.slot_pitch, true_faces(w))


def drawings(w: synth.Warehouse, tmp_path: Path) -> dict:
    """The same floor with its racks drawn each of synth's three ways (every other degradation kept): the
    proposal of each, read as the stage reads it (the vehicle's width from the layout) with the pitch alone."""
    out = {}
    for way in ("solid", "outline", "uprights"):
        folder = tmp_path / way
        synth.write(folder, dataclasses.replace(w, racks_drawn=way))
        out[way] = racks.propose(load_map(folder / "map.yaml"), Propose(slot_pitch=w.slot_pitch),
                                 vehicle_width=2 * w.vehicle_radius), truth_of(folder)
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_one_rule_reads_the_three_drawings_of_a_floor_as_the_same_racks(tmp_path, seed):
    """Solid blocks, gapped outlines around a free inside, uprights alone: the same racks, faces, slots and
    aisles, and the options inferred alike (synth's faces are whole bays: no end margin)."""
    w = dataclasses.replace(TINY, seed=seed, rack_gaps=0.2)
    read = drawings(w, tmp_path)
    for way, (p, truth) in read.items():
        assert_exact(p, truth, w.slot_pitch, true_faces(w))
        assert p.inferred["end-margin"] == ("0.0", "inferred"), way
    ends = {way: np.array([f.ends for f in p.faces]) for way, (p, _) in read.items()}      # the faces onto aisles
    assert np.abs(ends["outline"] - ends["solid"]).max() <= 0.06
    assert np.abs(ends["uprights"] - ends["solid"]).max() <= 0.06
    assert read["uprights"][0].pitch_hint == (pytest.approx(w.slot_pitch, abs=0.05), True)
    assert read["solid"][0].pitch_hint == (None, False) and read["outline"][0].pitch_hint == (None, False)


@pytest.mark.slow
def test_synth_s_is_read_exactly_each_way_it_is_drawn(tmp_path):
    w = synth.PRESETS["S"]
    for way, (p, truth) in drawings(w, tmp_path).items():
        assert_exact(p, truth, w.slot_pitch, true_faces(w))


def test_a_cross_aisle_as_wide_as_a_bay_still_ends_a_row_of_uprights(tmp_path):
    """Uprights at a 1.0 m bay on both sides of a 1.6 m cross-aisle (tiny's): two rack blocks, not one."""
    w = dataclasses.replace(TINY, slots_per_face=8, cross_aisles=1, racks_drawn="uprights")
    synth.write(tmp_path / "f", w)
    p = racks.propose(load_map(tmp_path / "f" / "map.yaml"), Propose(slot_pitch=w.slot_pitch), vehicle_width=0.7)
    assert_exact(p, truth_of(tmp_path / "f"), w.slot_pitch, true_faces(w))
    assert len(p.racks) == 2 * (w.aisles + 1)


def test_inferred_options_are_overridden_by_the_given_ones(tmp_path):
    synth.write(tmp_path / "f", TINY)
    omap = load_map(tmp_path / "f" / "map.yaml")
    p = racks.propose(omap, Propose(slot_pitch=1.0, end_margin=0.5, rack_depth=[0.7, 1.0]))
    assert p.inferred["end-margin"] == ("0.5", "given") and p.inferred["rack-depth"] == ("0.7 1.0", "given")
    assert len(p.racks) == 2                                          # the 1.6 m double rack is deeper than 1.0
    assert all(a.slots == 3 for a in p.aisles)                         # 4 m faces less 0.5 m at each end
    inferred = racks.propose(omap, Propose(slot_pitch=1.0))
    assert inferred.inferred["rack-depth"] == ("0.7 2.1", "inferred") and len(inferred.racks) == 3


def test_a_face_that_is_not_whole_bays_keeps_half_a_pitch_at_its_ends(tmp_path):
    """Racks 6.0 m long read at a 1.1 m pitch are no whole number of bays: the end margin is half a pitch, so
    round((6.0 - 1.1) / 1.1) = 4 slots a face where none would give 5; at 1.2 m they are 5 whole bays."""
    omap = load_map(map_folder(tmp_path, two_racks()) / "map.yaml")
    p = racks.propose(omap, Propose(slot_pitch=1.1))
    assert p.inferred["end-margin"] == ("0.55", "inferred")
    assert [a.slots for a in p.aisles] == [4, 8]
    assert racks.propose(omap, Propose(slot_pitch=1.2)).inferred["end-margin"] == ("0.0", "inferred")


# ---------------------------------------------------------------- hand-drawn maps

def two_racks(gap_px: int = 40) -> np.ndarray:
    """A 10 x 10 m room at 0.05 m/px with two solid 1.2 x 6 m racks, `gap_px` apart."""
    img = np.full((200, 200), FREE, np.uint8)
    img[:4], img[-4:], img[:, :4], img[:, -4:] = WALL, WALL, WALL, WALL
    img[40:160, 50:74] = WALL
    img[40:160, 74 + gap_px:98 + gap_px] = WALL
    return img


def test_two_racks_make_one_aisle_with_both_faces(tmp_path):
    omap = load_map(map_folder(tmp_path, two_racks()) / "map.yaml")
    # the outer faces have 2.3 m and 2.9 m of floor before the wall: the inferred region of interest keeps the
    # first (no more than 0.5 m wider than the 2.0 m aisle between the racks) and leaves the second out, shown
    p = racks.propose(omap, Propose(slot_pitch=1.2, standoff=0.0))
    assert [(a.name, a.faces, a.slots) for a in p.aisles] == [("A1", 1, 5), ("A2", 2, 10)]
    assert [w for w, _ in p.left_out] == ["a corridor 2.90 m wide on one side of a rack, wider than the widest "
                                          "aisle between racks (2.00 m)"]
    assert p.inferred["roi"][1] == "inferred" and p.inferred["end-margin"] == ("0.0", "inferred")
    # a region given (the whole room) is the user's: every corridor in it is read, nothing left out
    p = racks.propose(omap, Propose(slot_pitch=1.2, standoff=0.0, roi=[0.0, 0.0, 10.0, 10.0]))
    assert [(a.name, a.faces, a.slots) for a in p.aisles] == [("A1", 1, 5), ("A2", 2, 10), ("A3", 1, 5)]
    assert not p.left_out and p.inferred["roi"] == ("0.0 0.0 10.0 10.0", "given")
    p = racks.propose(omap, Propose(slot_pitch=1.2, standoff=0.0, max_aisle_width=2.2))
    assert len(p.racks) == 2 and [a.name for a in p.aisles] == ["A1"]
    assert len(p.slots) == 10                                         # 6 m / 1.2 m on each of the two faces
    xs = sorted({round(x, 2) for _, _, x, _ in p.slots})
    assert xs == [3.7, 5.7]                                           # the faces: x = 74 px and 114 px
    assert p.aisles[0].width == pytest.approx(2.0, abs=0.06)


def test_a_corridor_beside_a_rack_along_a_third_of_its_face_is_left_out_and_said(tmp_path):
    """The left rack's outer corridor (2.3 m to the wall, an aisle in the test above) blocked along 4 of its
    6 m: what is left is floor beside the rack, not an aisle; a region given reads it again."""
    img = two_racks()
    img[40:120, 4:40] = WALL
    omap = load_map(map_folder(tmp_path, img) / "map.yaml")
    p = racks.propose(omap, Propose(slot_pitch=1.2, standoff=0.0))
    assert [(a.name, a.faces, a.slots) for a in p.aisles] == [("A1", 2, 10)]
    assert "a corridor 2.30 m wide on one side of a rack, along less than half of its rack's face" in \
        [w for w, _ in p.left_out]
    p = racks.propose(omap, Propose(slot_pitch=1.2, standoff=0.0, roi=[0.0, 0.0, 10.0, 10.0]))
    assert len(p.aisles) == 3


def test_a_narrow_gap_is_no_aisle_and_is_reported(tmp_path):
    omap = load_map(map_folder(tmp_path, two_racks(gap_px=12)) / "map.yaml")
    p = racks.propose(omap, Propose(slot_pitch=1.2, max_aisle_width=3.0))
    assert all(a.width > 1.2 for a in p.aisles)
    assert any("0.60 m of free space" in w and "min_aisle_width" in w for w in p.warnings)


def test_an_aisle_narrower_than_the_vehicle_is_reported(tmp_path):
    omap = load_map(map_folder(tmp_path, two_racks(gap_px=20)) / "map.yaml")
    p = racks.propose(omap, Propose(slot_pitch=1.2, min_aisle_width=0.8, max_aisle_width=1.5), vehicle_width=1.2)
    assert [a.name for a in p.aisles] == ["A1"]
    assert any("narrower than the vehicle" in w for w in p.warnings)


@pytest.mark.parametrize("name", ["open floor", "maze of walls", "racks outside the roi"])
def test_a_map_without_racks_is_refused_with_one_message(tmp_path, name):
    if name == "open floor":
        img = np.full((200, 200), FREE, np.uint8)
        img[:4], img[-4:], img[:, :4], img[:, -4:] = WALL, WALL, WALL, WALL
        img[90:100, 90:100] = WALL                                   # a pillar
        cfg = Propose()
    elif name == "maze of walls":
        img = np.full((200, 200), FREE, np.uint8)
        for k in range(0, 200, 30):                                  # 0.2 m walls, 1.3 m corridors
            img[k:k + 4, :] = WALL
            img[:, k:k + 4] = WALL
            img[k + 10:k + 20, k:k + 4] = FREE                       # doors
        cfg = Propose()
    else:
        img = two_racks()
        cfg = Propose(roi=[0.0, 0.0, 2.0, 10.0])                      # x < 2 m: left of both racks
    folder = map_folder(tmp_path, img)
    with pytest.raises(LayoutError) as exc:
        racks.propose(load_map(folder / "map.yaml"), cfg, str(folder / "map.yaml"))
    assert str(exc.value).startswith(f"{folder / 'map.yaml'}: found no rack rows; saw ")
    assert "rows of uprights" in str(exc.value) and "--rack-depth MIN MAX" in str(exc.value)


# ---------------------------------------------------------------- score

def test_score_matches_one_to_one_and_checks_the_partition():
    true = [("T1", "A1", 0.0, 0.0), ("T2", "A1", 0.0, 1.0), ("T3", "A2", 5.0, 0.0)]
    same = [("P1", "X", 0.1, 0.0), ("P2", "X", 0.0, 1.1), ("P3", "Y", 5.0, 0.2)]
    s = slotmatch.score(same, true, 0.5)
    assert (s.matched, s.precision, s.recall, s.partition) == (3, 1.0, 1.0, True)
    s = slotmatch.score([("P1", "X", 0.0, 0.0), ("P2", "Y", 0.0, 1.0), ("P3", "Y", 5.0, 0.0), ("P4", "Y", 9.0, 9.0)], true, 0.5)
    assert (s.matched, s.proposed, s.split, s.merged, s.partition) == (3, 4, ["A1"], ["Y"], False)
    assert slotmatch.score([("P1", "X", 0.0, 0.6)], true[:1], 0.5).matched == 0


# ---------------------------------------------------------------- the command line

def tiny_layout(tmp_path: Path) -> Path:
    synth.write(tmp_path / "tiny", TINY)
    return tmp_path / "tiny"


def test_cli_never_touches_tasks_yaml_and_writes_the_proposal_beside_it(cli, tmp_path):
    folder = tiny_layout(tmp_path)
    before = (folder / "tasks.yaml").read_bytes()
    r = cli("--artifacts", tmp_path / "art", "propose", folder, "--pitch", "1.0")
    assert r.returncode == 0, r.stderr
    assert (folder / "tasks.yaml").read_bytes() == before
    proposed = yaml.safe_load((folder / "tasks.proposed.yaml").read_text())["tasks"]
    s = slotmatch.score([(t["id"], t["aisle"], t["x"], t["y"]) for t in proposed], truth_of(folder), 0.5)
    assert s.matched == s.proposed == s.true == 16 and s.partition
    out = tmp_path / "art" / "tiny"
    assert (out / "propose" / "preview.png").stat().st_size > 0
    assert "| A1 | 2 | 8 |" in (out / "propose" / "report.md").read_text()
    assert list((out / "logs").glob(log_pattern("propose")))
    assert "2 aisles, 16 slots" in r.stdout


def test_cli_write_makes_a_new_layout_that_ingests(cli, tmp_path):
    folder = tiny_layout(tmp_path)
    (folder / "tasks.yaml").unlink()                                 # a map with no tasks yet
    r = cli("--artifacts", tmp_path / "art", "propose", folder, "--pitch", "1.0", "--write", tmp_path / "new")
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in (tmp_path / "new").iterdir()) == ["layout.yaml", "map.yaml", "tasks.yaml"]
    assert not (folder / "tasks.proposed.yaml").exists()
    r = cli("--artifacts", tmp_path / "art", "ingest", tmp_path / "new")
    assert r.returncode == 0, r.stderr
    assert "16 tasks in 2 aisles" in r.stdout
    r = cli("--artifacts", tmp_path / "art", "propose", folder, "--pitch", "1.0", "--write", tmp_path / "new")
    assert r.returncode == 2 and "exists and is not an empty folder" in r.stderr


def test_cli_write_from_a_bare_map_needs_no_hand_edit(cli, tmp_path):
    """A map alone (no tasks.yaml, no layout.yaml): the written layout.yaml sets what the proposal needs
    (cell_size auto: the default cell can put two slots on one cell) and the options it was made with."""
    folder = tiny_layout(tmp_path)
    (folder / "tasks.yaml").unlink()
    (folder / "layout.yaml").unlink()
    r = cli("--artifacts", tmp_path / "art", "propose", folder, "--pitch", "1.0", "--max-aisle-width", "9.5",
            "--write", tmp_path / "new")
    assert r.returncode == 0, r.stderr
    written = yaml.safe_load((tmp_path / "new" / "layout.yaml").read_text())
    assert written == {"cell_size": "auto", "max_aisle_width": 9.5,
                       "propose": {"slot_pitch": 1.0, "max_aisle_width": 9.5}}
    r = cli("--artifacts", tmp_path / "art", "ingest", tmp_path / "new")
    assert r.returncode == 0, r.stderr
    assert "cell_size auto ->" in r.stdout and "16 tasks in 2 aisles" in r.stdout


def test_cli_write_keeps_the_layouts_own_settings(cli, tmp_path):
    folder = tiny_layout(tmp_path)
    own = (folder / "layout.yaml").read_text()
    r = cli("--artifacts", tmp_path / "art", "propose", folder, "--pitch", "1.0", "--write", tmp_path / "new")
    assert r.returncode == 0, r.stderr
    text = (tmp_path / "new" / "layout.yaml").read_text()
    assert text.startswith(own.rstrip("\n"))                        # comments and keys as the user wrote them
    assert yaml.safe_load(text) == {**yaml.safe_load(own), "propose": {"slot_pitch": 1.0}}


def test_cli_refusal_writes_nothing(cli, tmp_path):
    img = np.full((200, 200), FREE, np.uint8)
    img[:4], img[-4:], img[:, :4], img[:, -4:] = WALL, WALL, WALL, WALL
    folder = map_folder(tmp_path, img)
    before = files_under(tmp_path)
    r = cli("--artifacts", tmp_path / "art", "propose", folder, "--write", tmp_path / "new")
    assert r.returncode == 2
    assert r.stderr.startswith("error: ") and r.stderr.count("\n") == 1 and "found no rack rows" in r.stderr
    after = {k: v for k, v in files_under(tmp_path).items()       # but the log and the layout lock's own files
             if "/logs/" not in k and k.rsplit("/", 1)[-1] not in (paths.LOCK, paths.LOCK_HOLDER)}
    assert after == before and not (tmp_path / "new").exists()


def test_cli_options_reach_the_settings(cli, tmp_path):
    folder = tiny_layout(tmp_path)
    r = cli("--artifacts", tmp_path / "art", "propose", folder, "--pitch", "1.0", "--roi", "-5", "-5", "1.1", "20",
            "--rack-depth", "0.5", "2.0", "--orientation", "auto")
    assert r.returncode == 0, r.stderr
    assert "1 aisles, 8 slots" in r.stdout                           # only the first aisle's two faces lie inside
    r = cli("propose", folder, "--orientation", "sideways")
    assert r.returncode == 2 and "expected auto or degrees" in r.stderr
