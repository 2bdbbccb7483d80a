"""Where a free vehicle with nothing pending waits (issue 38's idle positioning, docs/fleet.md): among the cells
outside the aisles next to an aisle (mouths) and the docks, the one that most lowers the demand-weighted path
distance from the slots to the nearest free vehicle. The simulator's planner (sim/planner.py, `fleet_park`) and
the service's POST /v1/assign (serve/assign.py, `park`) both ask it.
"""
from __future__ import annotations

import numpy as np

from .distances import neighbours
from .grid import AREA, cell_aisles

PARK_CANDIDATES = 64     # parking cells considered: enough for a mouth per aisle end on the floors measured


def parking_cells(aisle: np.ndarray, nbr: np.ndarray, start_cells: np.ndarray, dock_cells: np.ndarray,
                  most: int = PARK_CANDIDATES) -> np.ndarray:
    """(C,) flat cells a free vehicle may wait on: of `start_cells` (the operating area outside the aisles) those a
    move (nbr, (N, 8), -1: none) joins to an aisle cell (aisle (N,), -1 outside), a mouth, and the docks; evenly
    thinned to `most` (in flat order)."""
    outside = np.zeros(len(aisle), bool)
    outside[start_cells] = aisle[start_cells] < 0
    touches = ((nbr >= 0) & (aisle[np.maximum(nbr, 0)] >= 0)).any(axis=1)
    cells = np.union1d(np.flatnonzero(outside & touches), dock_cells)
    if len(cells) > most:
        cells = cells[np.unique(np.linspace(0, len(cells) - 1, most).round().astype(np.int64))]
    return cells


def layout_parking(grid, regions: np.ndarray, dock_cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(parking cells (C,), (S, C) path metres from each slot to each) of a layout: its grid, its aisle regions
    (segment's, (H, W) aisle index or -1) and its dock cells, as the simulator's plan reads them."""
    aisle, start = cell_aisles(grid, regions)
    cand = parking_cells(aisle, neighbours(grid.cells == AREA, grid.cell_size)[0], start, dock_cells)
    slots = np.arange(len(grid.task_ids))
    return cand, np.asarray(grid.dist[slots[:, None], cand[None, :]], np.float64)


def best_parking(weights: np.ndarray, cover: np.ndarray, d_cand: np.ndarray) -> int:
    """Column of d_cand (S, C) metres that most lowers sum_s weights[s] * min(cover[s], d) (cover: (S,) metres
    from each slot to the nearest free vehicle already placed, inf: none)."""
    return int(np.argmin((weights[:, None] * np.minimum(cover[:, None], d_cand)).sum(axis=0)))


def placements(weights: np.ndarray, cover: np.ndarray, d_cand: np.ndarray, n: int) -> list[int]:
    """The columns of d_cand that `n` vehicles take, one after the other, each where it most lowers the weighted
    distance left by those placed before it (best_parking)."""
    out = []
    for _ in range(n):
        j = best_parking(weights, cover, d_cand)
        cover = np.minimum(cover, d_cand[:, j])
        out.append(j)
    return out
