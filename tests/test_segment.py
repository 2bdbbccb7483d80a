"""Stage 2, segment: the paper layout splits into exactly its two aisles with cross-aisles between them;
an annotated aisle that the map does not have, or two tasks with swapped labels, are reported by name."""
from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pytest

from conftest import draw_paper_layout, files_under, tasks_yaml_text
from pipeline.audit import read_log
from pipeline.core.segmentation import BLOCKED_REGION, CROSS_AISLE, OPEN_FLOOR, floor_span, segment


def paper_regions() -> np.ndarray:
    """The expected (24, 12) regions of paper_two_aisle at 1.2 m cells (synth's paper_two_aisle preset):
    a wall ring, cross-aisles of 3 cells at both ends, A1 in columns 2-4 and A2 in 7-9 between racks."""
    r = np.full((24, 12), BLOCKED_REGION)
    r[1:4, 1:11] = CROSS_AISLE
    r[20:23, 1:11] = CROSS_AISLE
    r[4:20, 2:5] = 0
    r[4:20, 7:10] = 1
    return r


def test_paper_layout_has_exactly_its_two_aisles(paper_grid):
    seg = segment(paper_grid, max_aisle_width=9.0)
    assert seg.ok and seg.problems == []
    assert np.array_equal(seg.regions, paper_regions())
    assert not (seg.regions == OPEN_FLOOR).any()        # a 9 m disk fits nowhere in a 12 m x 3.6 m cross-aisle
    assert np.array_equal(seg.regions.ravel()[paper_grid.pick], paper_grid.task_aisle)


def test_segment_stage_writes_regions_preview_and_log(paper):
    layout, artifacts = paper
    out = artifacts / layout.name
    with np.load(out / "segment.npz") as z:
        assert np.array_equal(z["regions"], paper_regions())
    assert (out / "segment.png").stat().st_size > 1000
    (log_name,) = [name for name in files_under(out) if name.startswith("logs/segment-")]
    log = read_log(out / log_name)
    assert log["complete"] and log["messages"]["/run_end"][-1]["status"] == "ok"
    assert log["schemas"]["/regions"] == "foxglove.Grid" and log["schemas"]["/preview"] == "foxglove.CompressedImage"
    metrics = log["messages"]["/metrics"][-1]["metrics"]
    assert metrics["aisles_found"] == 2 and metrics["mismatches"] == 0
    assert metrics["aisle_cells"] == {"A1": 48, "A2": 48} and metrics["cross_aisle_cells"] == 60


def test_pillars_are_measured_through():
    """A 1-cell pillar in a 12 x 12 room is floor for width purposes; a rack 8 cells long is not."""
    area = np.ones((12, 12), bool)
    area[0], area[-1], area[:, 0], area[:, -1] = False, False, False, False
    area[5, 5] = False                                   # pillar
    area[2:10, 8] = False                                # rack, 8 cells long
    span = floor_span(area, max_cells=6)
    assert span[5, 5] and not span[2:10, 8].any() and not span[0].any()
    filled = np.zeros((12, 12), bool)
    filled[5, 5] = True
    assert np.array_equal(span & ~area, filled)


def test_swapped_labels_are_reported_by_task(paper_grid):
    aisle = paper_grid.task_aisle.copy()
    aisle[[0, 32]] = aisle[[32, 0]]                      # T001 (A1) <-> T033 (A2)
    seg = segment(dataclasses.replace(paper_grid, task_aisle=aisle), max_aisle_width=9.0)
    assert len(seg.problems) == 2
    assert seg.problems[0].startswith("task T001:") and seg.problems[0].endswith("lies in A1; expected aisle A2")
    assert seg.problems[1].startswith("task T033:") and seg.problems[1].endswith("lies in A2; expected aisle A1")


def test_swapped_labels_through_the_cli(tmp_path, cli):
    layout = draw_paper_layout(tmp_path / "paper_two_aisle")
    text = (layout / "tasks.yaml").read_text()
    text = text.replace("{id: T001, aisle: A1,", "{id: T001, aisle: A2,").replace("{id: T033, aisle: A2,",
                                                                                   "{id: T033, aisle: A1,")
    (layout / "tasks.yaml").write_text(text)
    artifacts = tmp_path / "artifacts"
    assert cli("--artifacts", artifacts, "ingest", layout).returncode == 0
    result = cli("--artifacts", artifacts, "segment", layout)
    assert result.returncode == 2 and result.stdout == "" and "Traceback" not in result.stderr
    (line,) = result.stderr.splitlines()
    assert line.startswith(f"error: {layout / 'tasks.yaml'}: segmentation does not match the annotation (2 problems")
    assert "task T001" in line and "expected aisle A2" in line and "task T033" in line and "expected aisle A1" in line
    assert not (artifacts / layout.name / "segment.npz").exists()
    (log_name,) = [n for n in files_under(artifacts / layout.name) if n.startswith("logs/segment-")]
    log = read_log(artifacts / layout.name / log_name)
    assert [m["message"].split(":")[0] for m in log["messages"]["/mismatch"]] == ["task T001", "task T033"]
    assert log["messages"]["/run_end"][-1]["status"] == "error"


# Pillars of nav2_depot's open floor (centres measured from depot.pgm, metres): 3 rows of 6.
DEPOT_PILLARS_X = (16.65, 17.8, 20.5, 21.68, 24.25, 25.45)
DEPOT_PILLARS_Y = (13.05, 10.45, 7.88)


def test_an_aisle_that_the_map_does_not_have(shared_maps, tmp_path, cli):
    """Slots around the pillars of nav2_depot's open floor, annotated as one aisle A1: ingest accepts
    them (each has a pick cell), segment finds no aisle there and says so."""
    layout = tmp_path / "depot_pillars"
    layout.mkdir()
    shutil.copy(shared_maps / "nav2_depot" / "depot.pgm", layout / "depot.pgm")
    shutil.copy(shared_maps / "nav2_depot" / "depot.yaml", layout / "map.yaml")
    xy = [(x, round(y + dy, 2)) for x in DEPOT_PILLARS_X for y in DEPOT_PILLARS_Y for dy in (0.6, -0.6)]
    tasks = [{"id": f"T{i + 1:03d}", "aisle": "A1", "x": x, "y": y} for i, (x, y) in enumerate(xy)]
    (layout / "tasks.yaml").write_text(tasks_yaml_text(tasks))
    (layout / "layout.yaml").write_text("cell_size: 0.5\n")
    artifacts = tmp_path / "artifacts"
    ingest = cli("--artifacts", artifacts, "ingest", layout)
    assert ingest.returncode == 0, ingest.stderr
    assert "36 tasks in 1 aisles" in ingest.stdout
    result = cli("--artifacts", artifacts, "segment", layout)
    assert result.returncode == 2 and result.stdout == "" and "Traceback" not in result.stderr
    (line,) = result.stderr.splitlines()
    assert line.startswith(f"error: {layout / 'tasks.yaml'}: segmentation does not match the annotation (37 problems")
    assert "aisle A1: not found" in line
    assert "task T001: pick cell" in line and "lies in open floor; expected aisle A1" in line
    assert not (artifacts / layout.name / "segment.npz").exists()


@pytest.mark.parametrize("width, found", [(9.0, True), (3.0, False)])
def test_max_aisle_width_decides_what_is_an_aisle(paper_grid, width, found):
    # The aisles are 3 cells (3.6 m) across: a 3 m limit finds none of them.
    seg = segment(paper_grid, max_aisle_width=width)
    assert seg.ok is found
    if not found:
        assert seg.problems[:2] == [f"aisle A1: not found as a corridor in the map (no region holds its tasks "
                                    f"within max_aisle_width {width} m)",
                                    f"aisle A2: not found as a corridor in the map (no region holds its tasks "
                                    f"within max_aisle_width {width} m)"]
        assert len(seg.problems) == 2 + 64
