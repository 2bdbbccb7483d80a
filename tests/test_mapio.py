"""pipeline.mapio against map_server's rules, in the style of nav2_map_server's tests: a 10x10
reference map whose expected grid is written out below, every mode, negate, the thresholds' strict
comparisons, colour images, path resolution and the world frame; then the public maps in
../shared/maps, whose expected counts are recomputed here from the raw image with Pillow."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from conftest import map_yaml_text, write_layout, write_pgm
from pipeline.config import Settings
from pipeline.core.grid import build_layout, planning_grid
from pipeline.core.mapio import load_map, occupancy_values, parse_map_yaml

FIXTURE = Path(__file__).parent / "fixtures" / "map10x10"

# The gray levels of fixtures/map10x10/map.pgm, row 0 = the top row of the file.
GRAY = np.array([
    [0,   0,   0,   0,   0,   0,   0,   0,   0,   0],
    [0, 254, 254, 254, 254, 254, 254, 254, 254, 254],
    [0, 254, 205, 205, 254, 254,  51,  50, 254, 254],
    [0, 254, 205, 205, 254, 254, 204, 206, 254, 254],
    [0, 254, 254, 254, 254, 254, 254, 254, 254, 254],
    [0, 254, 254, 254, 100, 127, 200, 254, 254, 254],
    [0, 254, 254, 254, 254, 254, 254, 254, 254, 254],
    [0, 254, 254, 254, 254, 254, 254, 254, 254, 254],
    [0, 254, 254, 254, 254, 254, 254, 254, 255, 254],
    [0, 254, 254, 254, 254, 254, 254, 254, 254,   0]], np.uint8)


def per_level(values: dict[int, int]) -> np.ndarray:
    """The occupancy each pixel of GRAY gets when a mode maps gray level -> value (every level named once)."""
    assert set(values) == set(np.unique(GRAY).tolist())
    return np.vectorize(values.__getitem__)(GRAY)


# The gray levels of GRAY, and the occupancy each mode gives them. occupied_thresh 0.65, free_thresh 0.196
# (map_saver's): p = (255 - gray) / 255; 205 -> p 0.19608, just above 0.196: unknown (map_saver's
# "unknown" gray); 206 -> free; 100, 127, 200, 204 lie between the thresholds.
LEVELS = (0, 50, 51, 100, 127, 200, 204, 205, 206, 254, 255)
TRINARY = per_level(dict(zip(LEVELS, (100, 100, 100, -1, -1, -1, -1, -1, 0, 0, 0))))
# Scale (ROS 1 image_loader): between the thresholds 1 + 98 * (p - free) / (occ - free), truncated:
# 100 -> 89, 127 -> 67, 200 -> 5, 204 -> 1, 205 -> 1.
SCALE = per_level(dict(zip(LEVELS, (100, 100, 100, 89, 67, 5, 1, 1, 0, 0, 0))))
# Raw: the gray level itself, and levels above 100 (no int8 occupancy value) are unknown.
RAW = per_level(dict(zip(LEVELS, (0, 50, 51, 100, -1, -1, -1, -1, -1, -1, -1))))
# Trinary with negate: p = gray / 255, so black is free and white occupied; 205 -> 0.804 occupied,
# 51 -> 0.2 and 50 -> 0.19608 unknown, 100 -> 0.392 and 127 -> 0.498 unknown, 200 -> 0.784 occupied.
NEGATE = per_level(dict(zip(LEVELS, (0, -1, -1, -1, -1, 100, 100, 100, 100, 100, 100))))


def fixture_copy(tmp_path: Path, **changes) -> Path:
    """The 10x10 fixture in tmp_path with some map.yaml keys changed (None removes a key)."""
    doc = yaml.safe_load((FIXTURE / "map.yaml").read_text())
    for key, value in changes.items():
        if value is None:
            doc.pop(key, None)
        else:
            doc[key] = value
    (tmp_path / "map.pgm").write_bytes((FIXTURE / "map.pgm").read_bytes())
    (tmp_path / "map.yaml").write_text(yaml.safe_dump(doc))
    return tmp_path / "map.yaml"


# ---------------------------------------------------------------- the reference map

def test_fixture_file_is_the_gray_pattern_with_a_comment_line():
    raw = (FIXTURE / "map.pgm").read_bytes()
    assert raw.splitlines()[1].startswith(b"# CREATOR")           # a '#' line inside the header
    assert np.array_equal(np.frombuffer(raw[-100:], np.uint8).reshape(10, 10), GRAY)
    assert (FIXTURE / "map.yaml").read_text().splitlines()[-1].startswith("#")   # ends with a comment


def test_trinary_reference_grid():
    occ = load_map(FIXTURE / "map.yaml")
    assert occ.meta.mode == "trinary"              # `mode` is absent from the fixture: the default
    assert occ.meta.negate is False
    assert occ.meta.resolution == 0.1
    assert occ.meta.origin == (-0.5, 2.0, 0.0)
    assert occ.meta.image == FIXTURE / "map.pgm"
    assert occ.shape == (10, 10)
    assert occ.data.tolist() == TRINARY.tolist()


@pytest.mark.parametrize("mode, expected", [("trinary", TRINARY), ("scale", SCALE), ("raw", RAW)])
def test_modes(tmp_path, mode, expected):
    occ = load_map(fixture_copy(tmp_path, mode=mode))
    assert occ.meta.mode == mode
    assert occ.data.tolist() == expected.tolist()


def test_negate(tmp_path):
    occ = load_map(fixture_copy(tmp_path, negate=1))
    assert occ.meta.negate is True
    assert occ.data.tolist() == NEGATE.tolist()


def test_raw_mode_with_negate_inverts_the_levels(tmp_path):
    # 255 - 254 = 1, 255 - 205 = 50, 255 - 0 = 255 (unknown), ...
    occ = load_map(fixture_copy(tmp_path, mode="raw", negate=1))
    assert occ.data[1, 1] == 1 and occ.data[2, 2] == 50 and occ.data[5, 4] == -1 and occ.data[0, 0] == -1
    assert occ.data[8, 8] == 0 and occ.data[2, 6] == -1 and occ.data[5, 6] == 55


def test_raw_mode_keeps_0_to_100(tmp_path):
    write_pgm(tmp_path / "map.pgm", np.array([[0, 1, 99, 100, 101, 255]], np.uint8))
    (tmp_path / "map.yaml").write_text(map_yaml_text(mode="raw"))
    assert load_map(tmp_path / "map.yaml").data.tolist() == [[0, 1, 99, 100, -1, -1]]


def test_thresholds_are_strict(tmp_path):
    # 0.8 = 204 / 255 and 0.2 = 51 / 255 exactly, so gray 51 sits on occupied_thresh, 204 on free_thresh.
    write_pgm(tmp_path / "map.pgm", np.array([[50, 51, 204, 205]], np.uint8))
    (tmp_path / "map.yaml").write_text(map_yaml_text(occupied_thresh=0.8, free_thresh=0.2))
    assert (255 - 51) / 255 == 0.8 and (255 - 204) / 255 == 0.2
    assert load_map(tmp_path / "map.yaml").data.tolist() == [[100, -1, -1, 0]]


def test_equal_thresholds_leave_only_the_exact_level_unknown(tmp_path):
    write_pgm(tmp_path / "map.pgm", np.array([[101, 102, 103]], np.uint8))   # p = 0.6039, 0.6, 0.5961
    (tmp_path / "map.yaml").write_text(map_yaml_text(occupied_thresh=0.6, free_thresh=0.6))
    assert load_map(tmp_path / "map.yaml").data.tolist() == [[100, -1, 0]]


# ---------------------------------------------------------------- colour images

def save_png(path: Path, array: np.ndarray, mode: str) -> Path:
    Image.fromarray(np.asarray(array, np.uint8), mode).save(path)
    return path


def test_gray_png_equals_the_pgm(tmp_path):
    save_png(tmp_path / "map.png", GRAY, "L")
    (tmp_path / "map.yaml").write_text(map_yaml_text(image="map.png", occupied_thresh=0.65, free_thresh=0.196))
    assert load_map(tmp_path / "map.yaml").data.tolist() == TRINARY.tolist()


def test_rgb_png_is_averaged_to_gray(tmp_path):
    # Means: (255,0,0) -> 85, p 0.667 occupied; (0,255,255) -> 170, p 0.333 unknown;
    # (254,254,254) free; (255,255,0) -> 170 unknown; (60,0,0) -> 20 occupied; (240,255,250) -> 248.3 free.
    rgb = np.array([[[255, 0, 0], [0, 255, 255], [254, 254, 254]],
                    [[255, 255, 0], [60, 0, 0], [240, 255, 250]]])
    save_png(tmp_path / "map.png", rgb, "RGB")
    (tmp_path / "map.yaml").write_text(map_yaml_text(image="map.png", free_thresh=0.196))
    assert load_map(tmp_path / "map.yaml").data.tolist() == [[100, -1, 0], [-1, 100, 0]]
    # A PGM of the (rounded) mean gray levels loads the same.
    write_pgm(tmp_path / "gray.pgm", np.array([[85, 170, 254], [170, 20, 248]]))
    (tmp_path / "gray.yaml").write_text(map_yaml_text(image="gray.pgm", free_thresh=0.196))
    assert load_map(tmp_path / "gray.yaml").data.tolist() == [[100, -1, 0], [-1, 100, 0]]


def test_rgba_png_trinary_averages_alpha_in(tmp_path):
    # map_server (ROS 1 image_loader, Nav2 map_io) average alpha with the colours in trinary mode:
    #   opaque black (0,0,0,255)   -> mean 63.75, p 0.75: unknown with occupied_thresh 0.8 (RGB black: occupied)
    #   transparent white (254,254,254,0) -> mean 190.5, p 0.253: not free with free_thresh 0.196
    #   opaque white -> free; opaque (0,0,0,100) -> mean 25, p 0.902 occupied
    rgba = np.array([[[0, 0, 0, 255], [254, 254, 254, 0], [254, 254, 254, 255], [0, 0, 0, 100]]])
    save_png(tmp_path / "map.png", rgba, "RGBA")
    (tmp_path / "map.yaml").write_text(map_yaml_text(image="map.png", occupied_thresh=0.8, free_thresh=0.196))
    assert load_map(tmp_path / "map.yaml").data.tolist() == [[-1, -1, 0, 100]]
    # Without the alpha channel the same colours give the plain answer.
    save_png(tmp_path / "map.png", rgba[..., :3], "RGB")
    assert load_map(tmp_path / "map.yaml").data.tolist() == [[100, 0, 0, 100]]


def test_rgba_png_scale_leaves_alpha_out(tmp_path):
    # Scale mode averages the colours only; a fully transparent pixel between the thresholds is
    # unknown (ROS 1 image_loader: alpha < 1.0 on the 0..255 alpha byte), a half transparent one keeps
    # its cost (Nav2 would make it unknown), one above or below the thresholds keeps its value.
    rgba = np.array([[[127, 127, 127, 255], [127, 127, 127, 0], [127, 127, 127, 128], [0, 0, 0, 0],
                      [254, 254, 254, 0]]])
    save_png(tmp_path / "map.png", rgba, "RGBA")
    (tmp_path / "map.yaml").write_text(map_yaml_text(image="map.png", mode="scale", free_thresh=0.196))
    assert load_map(tmp_path / "map.yaml").data.tolist() == [[67, -1, 67, 100, 0]]


def test_occupancy_values_of_arrays_directly():
    meta = parse_map_yaml(FIXTURE / "map.yaml")
    assert occupancy_values(GRAY, meta).tolist() == TRINARY.tolist()
    rgb = np.repeat(GRAY[:, :, None], 3, axis=2)
    assert occupancy_values(rgb, meta).tolist() == TRINARY.tolist()


# ---------------------------------------------------------------- files and frames

def test_image_path_is_relative_to_the_yaml_folder(tmp_path, monkeypatch):
    folder = tmp_path / "maps" / "site"
    (folder / "images").mkdir(parents=True)
    write_pgm(folder / "images" / "floor.pgm", GRAY, comment="CREATOR: test")
    (folder / "floor.yaml").write_text(map_yaml_text(image="images/floor.pgm", free_thresh=0.196))
    elsewhere = tmp_path / "cwd"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)                 # not the YAML's folder
    occ = load_map(folder / "floor.yaml")
    assert occ.meta.image == folder / "images" / "floor.pgm"
    assert occ.data.tolist() == TRINARY.tolist()


def test_absolute_image_path(tmp_path):
    write_pgm(tmp_path / "floor.pgm", GRAY)
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "map.yaml").write_text(map_yaml_text(image=str(tmp_path / "floor.pgm"), free_thresh=0.196))
    assert load_map(tmp_path / "sub" / "map.yaml").data.tolist() == TRINARY.tolist()


def test_comments_anywhere_in_the_pgm_header(tmp_path):
    body = GRAY.tobytes()
    (tmp_path / "map.pgm").write_bytes(b"P5\n# one\n10 # two\n10\n# three\n255\n" + body)
    (tmp_path / "map.yaml").write_text(map_yaml_text(free_thresh=0.196) + "# the end\n# really")
    assert load_map(tmp_path / "map.yaml").data.tolist() == TRINARY.tolist()


def test_row_zero_is_the_top_and_the_origin_the_lower_left(tmp_path):
    """A 0.5 m grid on a 0.1 m/px map with origin (-1, 2): the grid's origin is the map's lower-left
    corner, row 0 is the top, and a task snaps to the cell col = floor((x - ox) / cs),
    row = H - 1 - floor((y - oy) / cs)."""
    h_px, w_px, res, cs = 40, 30, 0.1, 0.5                 # 3 m x 4 m: 6 columns x 8 rows of cells
    img = np.full((h_px, w_px), 0, np.uint8)               # all wall ...
    img[20:35, 5:25] = 254                                 # ... but a room x in [-0.5, 1.5), y in [2.5, 4.0)
    xy = [(-0.2, 2.6), (1.3, 3.9), (0.3, 3.3), (0.8, 2.55), (1.2, 2.7), (-0.4, 3.9), (1.05, 3.1), (0.55, 3.7)]
    tasks = [{"id": f"T{i}", "aisle": "A1", "x": x, "y": y} for i, (x, y) in enumerate(xy)]
    layout = write_layout(tmp_path / "room", img, tasks, resolution=res, origin=(-1.0, 2.0, 0.0))
    settings = Settings(cell_size=cs, vehicle_radius=0.0, reach=0.7,
                        scenarios=Settings().scenarios[:1])           # 3 pending + 3 others <= 8 tasks
    grid, _ = build_layout(layout, settings)
    assert grid.shape == (8, 6)
    assert grid.origin.tolist() == [-1.0, 2.0]
    # The room is cell rows 4..6 (y 3.5..4.0, 3.0..3.5, 2.5..3.0) and columns 1..4 (x -0.5..1.5).
    expected = np.zeros((8, 6), bool)
    expected[4:7, 1:5] = True
    assert np.array_equal(grid.cells > 0, expected)
    assert np.allclose(grid.cell_centres(np.array([6 * 6 + 1])), [[-0.25, 2.75]])   # row 6, col 1
    assert np.allclose(grid.cell_centres(np.array([0, 47])), [[-0.75, 5.75], [1.75, 2.25]])
    for (x, y), flat in zip(grid.task_xy, grid.pick):
        row = 8 - 1 - math.floor((y - 2.0) / cs)
        col = math.floor((x + 1.0) / cs)
        assert divmod(int(flat), 6) == (row, col), (x, y)
    # Points beside the room snap to the nearest room cell within reach; one far away to none.
    flat, gap = grid.snap(np.array([[-0.9, 2.75], [1.8, 3.2], [0.5, 0.5]]), reach=0.7)
    assert divmod(int(flat[0]), 6) == (6, 1) and np.isclose(gap[0], 0.65)
    assert divmod(int(flat[1]), 6) == (5, 4) and np.isclose(gap[1], math.hypot(0.55, 0.05))
    assert flat[2] == -1 and np.isinf(gap[2])


# ---------------------------------------------------------------- the public maps

REAL_MAPS = {   # folder: (yaml, image shape (H, W), free, occupied, unknown, drivable cells at 0.6 m / 0.4 m)
    "aws_small_warehouse_002": ("map.yaml", (1504, 1536), 585573, 14173, 1710398, 440),
    "aws_small_warehouse_005": ("map.yaml", (423, 286), 93698, 3673, 23607, 452),
    "nav2_depot": ("depot.yaml", (307, 604), 179481, 5947, 0, 951),
    "isaac_carter_warehouse": ("carter_warehouse_navigation.yaml", (776, 480), 225603, 13889, 132988, 1428),
    "isaac_iw_hub_warehouse": ("iw_hub_warehouse_navigation.yaml", (814, 560), 214357, 24546, 216937, 1314),
    "nav2_warehouse": ("warehouse.yaml", (1674, 1006), 1422292, 30951, 230801, 2947),
}


def map_server_counts(yaml_path: Path) -> tuple[tuple[int, int], int, int, int]:
    """(shape, free, occupied, unknown) by the map_server formula, decoded with Pillow, not OpenCV."""
    doc = yaml.safe_load(yaml_path.read_text())
    pixels = np.asarray(Image.open(yaml_path.parent / doc["image"])).astype(np.float64)
    gray = pixels if pixels.ndim == 2 else pixels.mean(axis=2)   # trinary: every channel, alpha too
    p = gray / 255 if doc.get("negate", 0) else (255 - gray) / 255
    occupied, free = p > doc["occupied_thresh"], p < doc["free_thresh"]
    return gray.shape, int(free.sum()), int(occupied.sum()), int((~free & ~occupied).sum())


@pytest.mark.parametrize("name", sorted(REAL_MAPS))
def test_real_map_counts(shared_maps, name):
    yaml_name, shape, free, occupied, unknown, drivable = REAL_MAPS[name]
    occ = load_map(shared_maps / name / yaml_name)
    assert occ.shape == shape
    counts = (int((occ.data == 0).sum()), int((occ.data == 100).sum()), int((occ.data == -1).sum()))
    assert counts == (free, occupied, unknown)
    assert map_server_counts(shared_maps / name / yaml_name) == (shape, free, occupied, unknown)
    assert set(np.unique(occ.data).tolist()) <= {-1, 0, 100}
    grid = planning_grid(occ, 0.6, 0.4)
    assert grid.shape == (math.ceil(shape[0] * occ.meta.resolution / 0.6 - 1e-9),
                          math.ceil(shape[1] * occ.meta.resolution / 0.6 - 1e-9))
    assert int(grid.sum()) == drivable


def test_aws_005_reads_the_png_its_yaml_names(shared_maps):
    occ = load_map(shared_maps / "aws_small_warehouse_005" / "map.yaml")
    assert occ.meta.image.name == "map_rotated.png"
    assert np.asarray(Image.open(occ.meta.image)).shape == (423, 286, 3)       # RGB, anti-aliased
    # The unreferenced map.pgm beside it is 640 x 384 and would give another shape.
    assert occ.shape == (423, 286)


def test_nav2_depot_free_thresh_makes_gray_205_free(shared_maps):
    path = shared_maps / "nav2_depot" / "depot.yaml"
    gray = np.asarray(Image.open(path.parent / "depot.pgm"))
    occ = load_map(path)
    assert occ.meta.free_thresh == 0.25
    assert (gray == 205).sum() == 8894
    assert (occ.data[gray == 205] == 0).all()
    assert (occ.data == -1).sum() == 0


def test_nav2_warehouse_rack_insides_are_unknown(shared_maps):
    path = shared_maps / "nav2_warehouse" / "warehouse.yaml"
    gray = np.asarray(Image.open(path.parent / "warehouse.pgm"))
    occ = load_map(path)
    assert occ.meta.free_thresh == 0.10
    assert (occ.data[gray == 205] == -1).all() and (gray == 205).sum() == 230801
    # The middle of rack R1 (x in [-9.97, -7.93], y in [-21.95, -3.96]): world -> pixel by the README.
    x, y = -8.95, -13.0
    col = math.floor((x - occ.meta.origin[0]) / occ.meta.resolution)
    row = occ.shape[0] - 1 - math.floor((y - occ.meta.origin[1]) / occ.meta.resolution)
    assert (row, col) == (1273, 205)
    assert gray[row, col] == 205 and occ.data[row, col] == -1
    # ... and its black outline is occupied a little further out (x = -9.97 is the outer edge).
    edge_col = math.floor((-9.95 - occ.meta.origin[0]) / occ.meta.resolution)
    assert (occ.data[row, edge_col - 2:edge_col + 3] == 100).any()
