"""`cell_size: auto` (core.grid.choose_cell_size): the largest multiple of the map resolution that keeps
every slot on its own cell and every aisle two drivable cells wide, reported on stdout and in the MCAP log;
and the shared-cell refusal names the cell size that would work. On the generator's tiny floor."""
from __future__ import annotations

import dataclasses
import re
from types import SimpleNamespace

import numpy as np
import pytest

from pipeline import synth
from pipeline.__main__ import main
from pipeline.audit import log_pattern, read_log
from pipeline.config import LayoutError, load_settings
from pipeline.core.grid import GridAt, build_layout, choose_cell_size, grid_at, inflate, narrow_aisle, parse_tasks
from pipeline.core.mapio import load_map
from pipeline.stages import ingest


def tiny(tmp_path, **layout):
    folder = tmp_path / "tiny"
    synth.write(folder, synth.PRESETS["tiny"])
    text = (folder / "layout.yaml").read_text()
    for key, value in layout.items():
        text = re.sub(rf"(?m)^{key}: .*$", f"{key}: {value}", text)
    (folder / "layout.yaml").write_text(text)
    return folder


def test_auto_takes_the_largest_cell_that_keeps_slots_apart_and_aisles_two_cells_wide(tmp_path):
    folder = tiny(tmp_path, cell_size="auto")
    settings = load_settings(folder)
    grid, _ = build_layout(folder, settings)
    cs, res = grid.cell_size, grid.resolution
    assert grid.cell_choice["cell_size"] == cs and len(set(grid.pick.tolist())) == len(grid.task_ids)
    assert cs > synth.PRESETS["tiny"].cell_size                      # coarser than the preset's hand-picked 0.3 m
    assert round(cs / res) * res == pytest.approx(cs)                # a multiple of the map's pixels
    occ, tasks = load_map(folder / "map.yaml", 10**8), parse_tasks(folder / "tasks.yaml")
    assert narrow_aisle(grid_at(occ, tasks, folder / "tasks.yaml", cs, settings), tasks) is None
    # one pixel coarser is refused, and the reason says by what
    coarser = round(cs + res, 6)
    with pytest.raises(LayoutError):
        grid_at(occ, tasks, folder / "tasks.yaml", coarser, settings)
    assert f"; {coarser:g} m: " in grid.cell_choice["reason"]


def test_a_one_cell_corridor_is_narrow_a_two_cell_one_is_not():
    tasks = SimpleNamespace(aisles=["A1"], ids=["T001"])
    area = np.zeros((6, 7), bool)
    area[1:5, 3] = True                                               # a corridor one cell wide
    one = GridAt(1.0, area, np.array([2 * 7 + 3]), area)
    assert narrow_aisle(one, tasks) == "aisle A1 is one drivable cell wide at task T001"
    area2 = area.copy()
    area2[1:5, 4] = True                                              # two cells wide
    assert narrow_aisle(GridAt(1.0, area2, np.array([2 * 7 + 3]), area2), tasks) is None
    pocket = area2.copy()
    pocket[2, 2] = True                                               # a one-cell pocket beside it (a rack gap)
    assert narrow_aisle(GridAt(1.0, pocket, np.array([2 * 7 + 2]), pocket), tasks) is None


def test_the_choice_is_on_stdout_and_in_the_ingest_log(tmp_path, capsys):
    folder = tiny(tmp_path, cell_size="auto")
    grid = ingest.run(folder, tmp_path / "art")
    out = capsys.readouterr().out
    assert f"ingest tiny: cell_size auto -> {grid.cell_size:g} m: the largest multiple" in out
    (log_path,) = (tmp_path / "art" / "tiny" / "logs").glob(log_pattern("ingest"))
    metrics = read_log(log_path)["messages"]["/metrics"][-1]["metrics"]
    assert metrics["cell_size"] == grid.cell_size and metrics["cell_size_auto"] == grid.cell_choice["reason"]


def test_two_slots_on_one_cell_name_the_cell_size_that_works(tmp_path, capsys):
    folder = tiny(tmp_path, cell_size="0.8", reach="2.0")
    settings = load_settings(folder)
    occ, tasks = load_map(folder / "map.yaml", 10**8), parse_tasks(folder / "tasks.yaml")
    works = choose_cell_size(occ, tasks, folder / "tasks.yaml", settings, inflate(occ, settings.vehicle_radius))[0]
    assert main(["--artifacts", str(tmp_path / "art"), "ingest", str(folder)]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "snap to the same pick cell at cell_size 0.8 m" in err[0]
    assert f"cell_size: {works.cell_size:g} would work, or set cell_size: auto" in err[0]
    # and that cell size does work
    auto = dataclasses.replace(settings, cell_size=works.cell_size)
    assert build_layout(folder, auto)[0].cell_size == works.cell_size
