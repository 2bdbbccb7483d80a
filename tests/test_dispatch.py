"""Dispatch: DESIGN.md's JSONL contract for the oracle and STD policies, answers checked against the plain
rule with an independent path search, snapping of a vehicle just off the drivable floor, and bad lines
refused with their line number before anything is written."""
from __future__ import annotations

import io
import json
import shutil

import numpy as np
import pytest

from conftest import draw_paper_layout, grid_dijkstra, paper_map_with_pocket, write_pgm
from pipeline.serve import dispatch
from pipeline.config import LayoutError
from pipeline.core.grid import AREA
from pipeline.core.oracle import naive_oracle

STATES = [
    {"vehicle": {"x": 3.0, "y": 10.0}, "pending": ["T001", "T040", "T060"], "destinations": ["T002", "T003"]},
    {"vehicle": {"x": -0.1, "y": 1.8}, "pending": ["T033", "T017"], "destinations": ["T050"]},   # in the wall
    {"vehicle": {"x": 5.0, "y": 10.2}, "pending": ["T064", "T030", "T010"]},     # on the rack's face, no key
    {"vehicle": {"x": 9.0, "y": 20.0}, "pending": ["T007"], "destinations": []},
    {"vehicle": {"x": 1.8, "y": 4.2}, "pending": ["T017", "T001", "T049", "T033"],
     "destinations": ["T018", "T034", "T035"]},
]


@pytest.fixture
def art(paper, tmp_path):
    layout, artifacts = paper
    (tmp_path / "art" / layout.name).mkdir(parents=True)
    shutil.copy(artifacts / layout.name / "layout.npz", tmp_path / "art" / layout.name / "layout.npz")
    return tmp_path / "art"


def write_states(path, lines):
    path.write_text("\n".join(line if isinstance(line, str) else json.dumps(line) for line in lines) + "\n")
    return path


def expected(grid, state, policy, reach=1.3):
    """The answer by the plain rule: snap by brute force, then a path search per pending task."""
    area = grid.area_cells
    gap = np.hypot(*(grid.cell_centres(area) - [state["vehicle"]["x"], state["vehicle"]["y"]]).T)
    assert gap.min() <= reach
    cell = int(area[np.argmin(gap)])
    slot = {t: i for i, t in enumerate(grid.task_ids)}
    dist = grid_dijkstra(grid.cells == AREA, grid.cell_size, cell)
    pending = [slot[t] for t in state["pending"]]
    dest = [slot[t] for t in state.get("destinations", [])] if policy == "oracle" else []
    choice = naive_oracle(lambda c, s: dist[grid.pick[s]], grid.task_aisle, cell, pending, dest)
    others = [slot[t] for t in state.get("destinations", [])]
    aisle = grid.task_aisle[choice]
    return {"task": grid.task_ids[choice], "aisle": grid.aisle_names[aisle],
            "tisa": 1 + sum(grid.task_aisle[d] == aisle for d in others),
            "vehicle_cell": list(divmod(cell, grid.shape[1]))}


@pytest.mark.parametrize("policy", ["oracle", "std"])
def test_contract_through_the_cli(paper, paper_grid, art, tmp_path, cli, policy):
    layout, _ = paper
    states = write_states(tmp_path / "states.jsonl", STATES)
    result = cli("--artifacts", art, "dispatch", layout, "--policy", policy, "--states", states)
    assert result.returncode == 0, result.stderr
    out = [json.loads(line) for line in result.stdout.splitlines()]
    assert out == [expected(paper_grid, s, policy) for s in STATES]
    assert all({"task", "aisle"} <= set(o) for o in out)


def test_known_answers(paper, art, tmp_path):
    layout, _ = paper
    states = write_states(tmp_path / "states.jsonl", STATES)
    buf = io.StringIO()
    oracle = dispatch.run(layout, "oracle", states, art, out=buf)
    assert buf.getvalue() == "".join(json.dumps(r) + "\n" for r in oracle)
    std = dispatch.run(layout, "std", states, art, out=io.StringIO())
    # State 0: the vehicle is in A1 beside T001's row; A1 carries two destinations, so the oracle goes
    # to A2 (T040 is nearer than T060), STD takes the A1 task.
    assert (oracle[0]["task"], oracle[0]["aisle"], oracle[0]["tisa"]) == ("T040", "A2", 1)
    assert (std[0]["task"], std[0]["aisle"]) == ("T001", "A1")
    # State 1: x -0.1 is inside the wall; it snaps to the first free cell, (0.6, 1.8) = row 21, col 1.
    assert oracle[1]["vehicle_cell"] == [21, 1] and std[1]["vehicle_cell"] == [21, 1]
    # State 2: on the middle rack's face (x 4.8..7.2): snaps into A1 at x 4.2.
    assert oracle[2]["vehicle_cell"] == [14, 4]
    assert oracle[3] == std[3] and oracle[3]["task"] == "T007"
    # State 4: A1 has one destination, A2 two: the oracle stays in A1 and takes T001 at the vehicle's cell.
    assert (oracle[4]["task"], oracle[4]["tisa"]) == ("T001", 2) and std[4]["task"] == "T001"


GOOD = STATES[0]
BAD_LINES = {
    "invalid JSON": ('{"vehicle": {"x": 1.0, "y": 2.0}, "pending": ["T001"]', ["not valid JSON"]),
    "not an object": ('["T001"]', ["found list", "expected an object"]),
    "unknown task id": ({**GOOD, "pending": ["T001", "T999"]}, ["'pending'", "T999", "unknown"]),
    "unknown destination": ({**GOOD, "destinations": ["X1"]}, ["'destinations'", "X1"]),
    "empty pending": ({**GOOD, "pending": []}, ["'pending' is empty"]),
    "pending missing": ({"vehicle": GOOD["vehicle"]}, ["'pending'"]),
    "task listed twice": ({**GOOD, "pending": ["T001", "T001"]}, ["twice"]),
    "vehicle without y": ({**GOOD, "vehicle": {"x": 1.0}}, ["'vehicle'"]),
    "vehicle far off": ({**GOOD, "vehicle": {"x": 100.0, "y": 100.0}}, ["vehicle at (100.0, 100.0)", "1.3 m"]),
    "vehicle on the middle of a rack": ({**GOOD, "vehicle": {"x": 6.0, "y": 10.0}}, ["vehicle at (6.0, 10.0)"]),
}


@pytest.mark.parametrize("case", list(BAD_LINES))
def test_bad_line_is_refused_with_its_number(paper, art, tmp_path, cli, case):
    layout, _ = paper
    bad, fragments = BAD_LINES[case]
    states = write_states(tmp_path / "states.jsonl", [GOOD, "", bad, GOOD])   # the bad one is line 3
    result = cli("--artifacts", art, "dispatch", layout, "--policy", "oracle", "--states", states)
    assert result.returncode == 2
    assert result.stdout == ""
    assert "Traceback" not in result.stderr
    (line,) = result.stderr.splitlines()
    assert line.startswith(f"error: {states}:3: ")
    assert "expected" in line
    for fragment in fragments:
        assert fragment in line, (fragment, line)


def test_unknown_policy_and_missing_files(paper, art, tmp_path, cli):
    layout, _ = paper
    states = write_states(tmp_path / "states.jsonl", [GOOD])
    result = cli("--artifacts", art, "dispatch", "--layout", layout, "--policy", "nearest", "--states", states)
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr.splitlines() == ["error: --policy is 'nearest'; expected one of oracle, std, opentcs, model"]
    with pytest.raises(LayoutError, match="states file not found"):
        dispatch.run(layout, "oracle", tmp_path / "none.jsonl", art, out=io.StringIO())
    with pytest.raises(LayoutError, match="no states"):
        dispatch.run(layout, "oracle", write_states(tmp_path / "empty.jsonl", [""]), art, out=io.StringIO())
    # No layout.npz yet: it is rebuilt from the layout folder (artifacts.policy.ensure_derived), not refused.
    assert dispatch.run(layout, "oracle", states, tmp_path / "elsewhere", out=io.StringIO())[0]["task"] == "T040"
    assert (tmp_path / "elsewhere" / layout.name / "layout.npz").is_file()


def test_a_vehicle_in_a_walled_off_room_is_refused(tmp_path, cli):
    """The room's cells are drivable but outside the operating area: a vehicle there has no path to
    any task, so it is refused rather than snapped into the room."""
    layout = draw_paper_layout(tmp_path / "paper_two_aisle")
    write_pgm(layout / "map.pgm", paper_map_with_pocket())
    art = tmp_path / "art"
    assert cli("--artifacts", art, "ingest", layout).returncode == 0
    states = write_states(tmp_path / "states.jsonl", [GOOD, {**GOOD, "vehicle": {"x": 9.6, "y": 1.8}}])
    result = cli("--artifacts", art, "dispatch", "--layout", layout, "--policy", "oracle", "--states", states)
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr.startswith(f"error: {states}:2: vehicle at (9.6, 1.8) is more than 1.3 m from the "
                                    f"operating area")
