"""Stage 1, ingest: the planning grid, snapping, path distances, the saved layout, and every bad input
refused through the command line with one line naming the file, the key or task and what was expected,
leaving the artifacts untouched apart from the refused attempt's audit log."""
from __future__ import annotations

import math
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from conftest import (FREE, PAPER_LAYOUT, WALL, artifacts_under, draw_paper_layout, grid_dijkstra,
                      paper_map_with_pocket, paper_tasks, tasks_yaml_text, write_layout, write_pgm)
from pipeline.audit import read_log
from pipeline.config import Settings
from pipeline.artifacts import load_layout, save_layout
from pipeline.core.distances import move_graph
from pipeline.core.grid import AREA, build_layout, planning_grid
from pipeline.core.mapio import load_map


# ---------------------------------------------------------------- the planning grid

def test_draw_script_reproduces_the_committed_layout(tmp_path):
    draw_paper_layout(tmp_path / "paper_two_aisle", training=True)
    for name in ("map.pgm", "map.yaml", "tasks.yaml", "layout.yaml"):
        assert (tmp_path / "paper_two_aisle" / name).read_bytes() == (PAPER_LAYOUT / name).read_bytes(), name


def test_inflation_by_the_vehicle_radius(tmp_path):
    """A one-pixel pillar in a 15 x 15 px room, cells of one pixel: a cell is drivable when its
    centre is more than the radius from every blocked pixel (and from the image's edge)."""
    img = np.full((15, 15), FREE, np.uint8)
    img[7, 7] = WALL
    layout = write_layout(tmp_path / "room", img, [], resolution=0.1)
    occ = load_map(layout / "map.yaml")
    grid = planning_grid(occ, cell_size=0.1, vehicle_radius=0.25)
    # Blocked: within 2.5 px of the pillar (21 pixels) or within 2 px of the edge; 11 x 11 - 21 = 100 left.
    assert int(grid.sum()) == 100
    assert not grid[7, 9] and grid[7, 10]            # 2 px (0.2 m) and 3 px (0.3 m) from the pillar
    assert not grid[9, 8] and grid[9, 9]             # sqrt(5) px = 0.224 m and sqrt(8) px = 0.283 m
    assert not grid[1, 5] and grid[2, 5]             # the image's edge counts as blocked
    assert planning_grid(occ, 0.1, 0.0).sum() == 15 * 15 - 1


def test_a_wall_thinner_than_a_cell_never_leaks(tmp_path):
    """A one-pixel wall splits a room; with 4-pixel cells no cell that holds a wall pixel is drivable."""
    img = np.full((16, 16), FREE, np.uint8)
    img[:, 9] = WALL
    occ = load_map(write_layout(tmp_path / "room", img, [], resolution=0.05) / "map.yaml")
    grid = planning_grid(occ, cell_size=0.2, vehicle_radius=0.0)
    assert grid.tolist() == [[True, True, False, True]] * 4
    img[:, 9] = 180                                 # p 0.29: unknown, which blocks as occupied does
    occ = load_map(write_layout(tmp_path / "room2", img, [], resolution=0.05) / "map.yaml")
    assert planning_grid(occ, 0.2, 0.0).tolist() == [[True, True, False, True]] * 4


def test_diagonal_moves_do_not_cut_corners():
    area = np.array([[True, False],
                     [True, True]])
    d = dijkstra(move_graph(area, 1.0), directed=False, indices=0)
    assert d[3] == 2.0                              # around the corner, not sqrt(2) across it
    open_area = np.ones((2, 2), bool)
    assert math.isclose(dijkstra(move_graph(open_area, 0.5), directed=False, indices=0)[3], 0.5 * math.sqrt(2))


def test_paper_layout_grid(paper_grid):
    g = paper_grid
    assert g.shape == (24, 12) and g.cell_size == 1.2
    assert g.origin.tolist() == [-1.2, -1.2]
    assert int((g.cells == AREA).sum()) == 156 and int((g.cells > 0).sum()) == 156
    assert g.aisle_names == ["A1", "A2"]
    assert g.task_aisle.tolist() == [0] * 32 + [1] * 32
    assert g.map_shape == (576, 288) and g.resolution == 0.05
    # Every slot snaps to the aisle cell in front of its rack face, at its own y.
    centres = g.cell_centres(g.pick)
    face = {0.9: 1.8, 5.1: 4.2, 6.9: 7.8, 11.1: 10.2}
    assert np.allclose(centres[:, 0], [face[x] for x in g.task_xy[:, 0]])
    assert np.allclose(centres[:, 1], g.task_xy[:, 1])
    assert len(set(g.pick.tolist())) == 64


def test_path_distances_match_an_independent_search(paper_grid):
    g = paper_grid
    area = g.cells == AREA
    for slot in range(len(g.task_ids)):
        expected = grid_dijkstra(area, g.cell_size, int(g.pick[slot]))
        # the table keeps uint16 multiples of its unit: within half a unit of the exact metres
        assert np.allclose(g.dist[slot], expected, rtol=0, atol=g.dist.unit / 2 + 1e-6), g.task_ids[slot]
    # Across the middle rack from T017 (A1, x 5.1, y 4.2) to T033 (A2, x 6.9, y 4.2): one cell down
    # into the bottom cross-aisle, three along it, one up (diagonals would cut the rack's corners).
    assert math.isclose(g.dist[16][g.pick[32]], 5 * 1.2, abs_tol=g.dist.unit / 2)
    assert np.isinf(g.dist[0][~area.ravel()]).all()


def test_saved_layout_is_deterministic_and_round_trips(tmp_path, paper_grid):
    save_layout(paper_grid, tmp_path / "a.npz")
    save_layout(paper_grid, tmp_path / "b.npz")
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    back = load_layout(tmp_path / "a.npz")
    assert back.task_ids == paper_grid.task_ids and back.aisle_names == paper_grid.aisle_names
    assert np.array_equal(back.dist, paper_grid.dist) and np.array_equal(back.cells, paper_grid.cells)
    assert back.dock_ids == ["D1"] and back.dock_xy.tolist() == [[6.0, 1.8]]


def test_build_layout_lists_its_inputs(tmp_path):
    layout = draw_paper_layout(tmp_path / "paper_two_aisle")
    _, inputs = build_layout(layout, Settings(cell_size=1.2, reach=1.3))
    assert [p.name for p in inputs] == ["map.yaml", "map.pgm", "tasks.yaml", "layout.yaml"]


# ---------------------------------------------------------------- bad inputs, through the CLI

def edit(name: str, old: str, new: str):
    def apply(layout: Path):
        text = (layout / name).read_text()
        assert old in text, (name, old)
        (layout / name).write_text(text.replace(old, new, 1))
    return apply


def drop_line(name: str, key: str):
    def apply(layout: Path):
        lines = (layout / name).read_text().splitlines()
        kept = [line for line in lines if not line.startswith(key + ":")]
        assert len(kept) == len(lines) - 1
        (layout / name).write_text("\n".join(kept) + "\n")
    return apply


def write(name: str, data: str | bytes):
    def apply(layout: Path):
        (layout / name).write_bytes(data if isinstance(data, bytes) else data.encode())
    return apply


def remove(name: str):
    return lambda layout: (layout / name).unlink()


def as_png(cut: int | None):
    """Re-save the map as PNG (and point map.yaml at it), optionally cut to its first `cut` bytes."""
    def apply(layout: Path):
        img = cv2.imread(str(layout / "map.pgm"), cv2.IMREAD_UNCHANGED)
        data = cv2.imencode(".png", img)[1].tobytes()
        (layout / "map.png").write_bytes(data[:cut] if cut else data)
        edit("map.yaml", "image: map.pgm", "image: map.png")(layout)
    return apply


def truncate(name: str, keep: int):
    """Keep the first `keep` bytes (all but the last -keep when negative)."""
    def apply(layout: Path):
        (layout / name).write_bytes((layout / name).read_bytes()[:keep])
    return apply


def walled_pocket(layout: Path):
    """A closed room drawn in the bottom cross-aisle, with one extra slot inside it, listed first (the
    operating area is the region holding most pick cells, not the first one's)."""
    write_pgm(layout / "map.pgm", paper_map_with_pocket())
    tasks = [{"id": "T065", "aisle": "A2", "x": 9.6, "y": 1.8}] + paper_tasks()
    (layout / "tasks.yaml").write_text(tasks_yaml_text(tasks))


def few_tasks(n: int):
    return write("tasks.yaml", tasks_yaml_text(paper_tasks()[::8][:n]))


MAP_KEYS = ("image", "resolution", "origin", "occupied_thresh", "free_thresh")

BAD = {   # case: (break the layout, file named in the message, fragments the message must hold)
    "map.yaml missing": (remove("map.yaml"), "map.yaml", ["not found"]),
    "map.yaml unparsable": (write("map.yaml", "image: [map.pgm\nresolution: 0.05\n"), "map.yaml",
                            ["not valid YAML", "line 2"]),
    "map.yaml not a mapping": (write("map.yaml", "- image\n- map.pgm\n"), "map.yaml", ["mapping", "list"]),
    **{f"map.yaml without {key}": (drop_line("map.yaml", key), "map.yaml", [f"'{key}'"]) for key in MAP_KEYS},
    "resolution zero": (edit("map.yaml", "resolution: 0.05", "resolution: 0"), "map.yaml",
                        ["'resolution'", "positive"]),
    "resolution negative": (edit("map.yaml", "resolution: 0.05", "resolution: -0.05"), "map.yaml",
                            ["'resolution'", "-0.05", "positive"]),
    "resolution a word": (edit("map.yaml", "resolution: 0.05", "resolution: fine"), "map.yaml",
                          ["'resolution'", "'fine'", "number"]),
    "origin two numbers": (edit("map.yaml", "origin: [-1.2, -1.2, 0.0]", "origin: [-1.2, -1.2]"), "map.yaml",
                           ["'origin'", "[-1.2, -1.2]", "three numbers"]),
    "origin with a word": (edit("map.yaml", "origin: [-1.2, -1.2, 0.0]", "origin: [-1.2, west, 0.0]"),
                           "map.yaml", ["'origin'", "three numbers"]),
    "origin a number": (edit("map.yaml", "origin: [-1.2, -1.2, 0.0]", "origin: 3"), "map.yaml",
                        ["'origin'", "three numbers"]),
    "occupied_thresh above 1": (edit("map.yaml", "occupied_thresh: 0.65", "occupied_thresh: 1.5"), "map.yaml",
                                ["'occupied_thresh'", "1.5", "[0, 1]"]),
    "free_thresh below 0": (edit("map.yaml", "free_thresh: 0.25", "free_thresh: -0.1"), "map.yaml",
                            ["'free_thresh'", "-0.1", "[0, 1]"]),
    "free above occupied": (edit("map.yaml", "free_thresh: 0.25", "free_thresh: 0.7"), "map.yaml",
                            ["'free_thresh'", "0.7", "'occupied_thresh'", "0.65"]),
    "unknown mode": (edit("map.yaml", "mode: trinary", "mode: ternary"), "map.yaml",
                     ["'mode'", "'ternary'", "trinary, scale, raw"]),
    "image missing": (remove("map.pgm"), "map.pgm", ["not found"]),
    "PGM truncated": (truncate("map.pgm", -100), "map.pgm", ["truncated", "288x576"]),
    "PGM header cut": (truncate("map.pgm", 9), "map.pgm", ["header"]),
    "PNG truncated": (as_png(500), "map.png", ["truncated"]),
    "PNG cut in its header": (as_png(20), "map.png", ["truncated"]),
    "image empty": (write("map.pgm", b""), "map.pgm", ["empty"]),
    "image larger than max_image_pixels": (edit("layout.yaml", "reach: 1.3", "reach: 1.3\nmax_image_pixels: 1000"),
                                           "map.pgm", ["288x576", "max_image_pixels", "1000"]),
    "tasks.yaml missing": (remove("tasks.yaml"), "tasks.yaml", ["not found"]),
    "tasks.yaml malformed": (write("tasks.yaml", "tasks:\n  - {id: T001, aisle: A1, x: 0.9\n"), "tasks.yaml",
                             ["not valid YAML"]),
    "tasks not a list": (write("tasks.yaml", "tasks: 5\n"), "tasks.yaml", ["'tasks'", "list"]),
    "task without x": (edit("tasks.yaml", "{id: T003, aisle: A1, x: 0.9, ", "{id: T003, aisle: A1, "),
                       "tasks.yaml", ["T003", "'x'", "number"]),
    "duplicate task ids": (edit("tasks.yaml", "id: T002", "id: T001"), "tasks.yaml", ["duplicate", "T001"]),
    "task without an aisle": (edit("tasks.yaml", "{id: T002, aisle: A1, ", "{id: T002, "), "tasks.yaml",
                              ["T002", "'aisle'"]),
    "task off the map": (edit("tasks.yaml", "{id: T005, aisle: A1, x: 0.9", "{id: T005, aisle: A1, x: 40.9"),
                         "tasks.yaml", ["T005", "off the map", "40.90"]),
    "task out of reach": (edit("tasks.yaml", "{id: T005, aisle: A1, x: 0.9", "{id: T005, aisle: A1, x: 6.0"),
                          "tasks.yaml", ["T005", "reach", "1.3"]),
    "task in a walled-off pocket": (walled_pocket, "tasks.yaml", ["task T065 is not reachable", "unreachable: T065)"]),
    "fewer slots than a state needs": (few_tasks(7), "tasks.yaml", ["7 task slots", "at least 8"]),
    "a key twice in tasks.yaml": (edit("tasks.yaml", "docks:", "tasks: []\ndocks:"), "tasks.yaml",
                                  ["found the key 'tasks' twice", "line 67"]),
    "a key twice in map.yaml": (edit("map.yaml", "resolution:", "image: other.pgm\nresolution:"), "map.yaml",
                                ["found the key 'image' twice"]),
    "unknown key in layout.yaml": (edit("layout.yaml", "reach: 1.3", "reach: 1.3\ncellsize: 1.0"), "layout.yaml",
                                   ["'cellsize'", "cell_size"]),
    "layout.yaml unparsable": (write("layout.yaml", "cell_size: [1.2\nreach: 1.3\n"), "layout.yaml",
                               ["not valid YAML", "line 2"]),
    "bad value in layout.yaml": (edit("layout.yaml", "cell_size: 1.2", "cell_size: -1"), "layout.yaml",
                                 ["'cell_size'", "positive"]),
    "trunk stride not offered": (edit("layout.yaml", "reach: 1.3", "reach: 1.3\ntrain: {stride: 17}"), "layout.yaml",
                                 ["'train.stride'", "17", "[0, 1, 2, 3,"]),
}


def assert_refused(result, layout: Path, artifacts: Path, file: str, fragments: list[str]) -> str:
    """One 'error: ' line naming the file, what was wrong and what was expected; only a log written."""
    assert result.returncode == 2, result.stderr
    assert result.stdout == ""
    assert "Traceback" not in result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    line = lines[0]
    assert line.startswith("error: ")
    assert str(layout / file) in line
    assert "expected" in line, line
    for fragment in fragments:
        assert fragment in line, (fragment, line)
    produced = artifacts_under(artifacts / layout.name)
    assert len(produced) == 1, sorted(produced)
    (log_name,) = produced
    assert re.fullmatch(r"logs/ingest-\d{8}T\d{12}Z\.mcap", log_name)
    log = read_log(artifacts / layout.name / log_name)
    assert log["complete"]
    assert [m["message"] for m in log["messages"]["/error"]] == [line[len("error: "):]]
    assert log["messages"]["/error"][0]["kind"] == "LayoutError"
    assert log["messages"]["/run_end"][-1]["status"] == "error"
    assert "/metrics" not in log["messages"]
    return line


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_is_refused(tmp_path, cli, case):
    breaker, file, fragments = BAD[case]
    layout = draw_paper_layout(tmp_path / "paper_two_aisle")
    breaker(layout)
    artifacts = tmp_path / "artifacts"
    result = cli("--artifacts", artifacts, "ingest", layout)
    assert_refused(result, layout, artifacts, file, fragments)


def test_a_refused_run_leaves_earlier_artifacts_untouched(tmp_path, cli):
    layout = draw_paper_layout(tmp_path / "paper_two_aisle")
    artifacts = tmp_path / "artifacts"
    assert cli("--artifacts", artifacts, "ingest", layout).returncode == 0
    before = artifacts_under(artifacts / layout.name)
    assert "layout.npz" in before
    edit("tasks.yaml", "id: T002", "id: T001")(layout)
    result = cli("--artifacts", artifacts, "ingest", layout)
    assert result.returncode == 2 and "duplicate task id T001" in result.stderr
    after = artifacts_under(artifacts / layout.name)
    new = sorted(set(after) - set(before))
    assert len(new) == 1 and new[0].startswith("logs/ingest-")
    assert {k: v for k, v in after.items() if k not in new} == before


def test_eight_slots_are_enough_for_the_default_scenarios(tmp_path, cli):
    # The default scenarios need max(pending + vehicles - 1) = max(3 + 3, 5 + 3) = 8 distinct slots.
    assert max(s.pending + s.vehicles - 1 for s in Settings().scenarios) == 8
    layout = draw_paper_layout(tmp_path / "paper_two_aisle")
    few_tasks(8)(layout)
    result = cli("--artifacts", tmp_path / "artifacts", "ingest", layout)
    assert result.returncode == 0, result.stderr
    assert "8 tasks in 2 aisles" in result.stdout
