"""The compact distance table (core.distances.DistTable): uint16 codes over the operating-area cells give the
oracle and STD the labels the float32 table of every cell gave, ties included; it is built in row blocks
that agree with one Dijkstra call; a layout.npz written with the earlier full float32 table still reads."""
from __future__ import annotations

import zipfile

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from pipeline import synth
from pipeline.artifacts import load_layout, save_layout, save_npz
from pipeline.config import Scenario, load_settings
from pipeline.core import distances as core_distances
from pipeline.core.distances import UNREACHED, move_graph, path_table
from pipeline.core.grid import AREA, build_layout
from pipeline.core.oracle import oracle_choice, oracle_order, path_micrometres, std_choice
from pipeline.core.states import sample_states


def float32_table(g) -> np.ndarray:
    """The table as ingest built it before the compact one: (S, H*W) float32 metres, inf off the area."""
    return dijkstra(move_graph(g.cells == AREA, g.cell_size), directed=False, indices=g.pick).astype(np.float32)


@pytest.fixture(scope="module")
def tiny_grid(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tiny") / "tiny"
    synth.write(folder, synth.PRESETS["tiny"])
    return build_layout(folder, load_settings(folder))[0]


@pytest.mark.parametrize("which", ["paper", "tiny"])
@pytest.mark.parametrize("pending,vehicles", [(3, 4), (5, 4), (8, 3)])
def test_labels_match_the_float32_table_ties_included(which, pending, vehicles, paper_grid, tiny_grid):
    g = paper_grid if which == "paper" else tiny_grid
    full = float32_table(g)
    sc = Scenario(vehicles=vehicles, pending=min(pending, len(g.task_ids) - vehicles + 1))
    vehicle, pend, dest = sample_states(g, sc, 20_000, np.random.default_rng(7))
    n_aisles = len(g.aisle_names)
    for table in (full, g.dist):
        assert table.shape == full.shape
    assert np.array_equal(std_choice(g.dist, vehicle, pend), std_choice(full, vehicle, pend))
    assert np.array_equal(oracle_choice(g.dist, g.task_aisle, n_aisles, vehicle, pend, dest),
                          oracle_choice(full, g.task_aisle, n_aisles, vehicle, pend, dest))
    assert np.array_equal(oracle_order(g.dist, g.task_aisle, n_aisles, vehicle, pend, dest),
                          oracle_order(full, g.task_aisle, n_aisles, vehicle, pend, dest))
    # The same pairs tie in both tables, and the sample holds ties (on these symmetric floors, many).
    um, um_full = path_micrometres(g.dist, vehicle, pend), path_micrometres(full, vehicle, pend)
    ties = (um[:, :, None] == um[:, None, :]).sum() - um.size
    assert ties == (um_full[:, :, None] == um_full[:, None, :]).sum() - um.size and ties > 0
    # The order of any two pending distances is the float32 table's.
    assert np.array_equal(np.sign(um[:, :, None] - um[:, None, :]), np.sign(um_full[:, :, None] - um_full[:, None, :]))


def test_the_table_reads_as_float32_metres(paper_grid):
    g, full = paper_grid, float32_table(paper_grid)
    area = g.area_cells
    assert g.dist.codes.dtype == np.uint16 and g.dist.codes.shape == (len(g.task_ids), len(area))
    assert g.dist[3].dtype == np.float32 and np.isinf(g.dist[3][g.cells.ravel() != AREA]).all()
    assert np.allclose(np.asarray(g.dist), full, rtol=0, atol=g.dist.unit / 2)
    assert np.array_equal(g.dist[:, area[:5]], np.asarray(g.dist)[:, area[:5]])
    # the unit is the finest power-of-two fraction of a cell that holds every path
    assert g.dist.codes.max() < UNREACHED and 2 * g.dist.codes.max() * g.dist.unit >= np.nanmax(full[np.isfinite(full)])


def test_row_blocks_give_the_table_of_one_call(paper_grid, monkeypatch):
    area = paper_grid.cells == AREA
    whole = path_table(area, paper_grid.cell_size, paper_grid.pick)
    monkeypatch.setattr(core_distances, "BLOCK_BYTES", 8 * int(area.sum()) * 5)   # rows of 5 sources
    blocked = path_table(area, paper_grid.cell_size, paper_grid.pick)
    assert np.array_equal(blocked.codes, whole.codes) and blocked.unit == whole.unit


def test_a_layout_npz_with_the_full_float32_table_still_reads(tmp_path, paper_grid):
    """layout.npz files written before the compact table keep their float32 metres."""
    g, full = paper_grid, float32_table(paper_grid)
    path = tmp_path / "layout.npz"
    save_layout(g, path)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files if not k.startswith("dist_")}
    save_npz(path, {**arrays, "dist": full})
    old = load_layout(path)
    assert old.dist.unit == 0.0 and np.array_equal(np.asarray(old.dist), full)
    vehicle, pend, dest = sample_states(g, Scenario(), 2000, np.random.default_rng(1))
    assert np.array_equal(oracle_choice(old.dist, g.task_aisle, 2, vehicle, pend, dest),
                          oracle_choice(full, g.task_aisle, 2, vehicle, pend, dest))
    with zipfile.ZipFile(path) as zf:
        assert "dist.npy" in zf.namelist()



def test_snap_builds_its_tree_once_and_again_for_a_grid_changed_in_place(paper_grid):
    """Layout.snap keeps the KD-tree of its cells (a service snaps every request): the same answers as before,
    a cell blocked in place moves a point on it to another cell, and a pickled grid carries no tree."""
    import dataclasses
    import pickle

    from pipeline.core.grid import BLOCKED
    grid = dataclasses.replace(paper_grid, cells=paper_grid.cells.copy())
    cell = int(grid.area_cells[7])
    xy = grid.cell_centres(np.array([cell]))
    assert grid.snap(xy, 1.3)[0][0] == cell and grid.snap(xy, 1.3)[0][0] == cell
    assert len(grid.__dict__["_snap_trees"]) == 1
    grid.cells.ravel()[cell] = BLOCKED
    moved = int(grid.snap(xy, 1.3)[0][0])
    assert moved != cell and moved in set(grid.area_cells.tolist())
    assert "_snap_trees" not in pickle.loads(pickle.dumps(grid)).__dict__
