"""The plan: what the simulator needs of a layout, as arrays built once (neighbours, next hops, aisles, docks).

Vehicles drive on the planning grid, one cell move at a time (cell_size or cell_size * sqrt 2 metres): the same
moves as ingest's move graph, diagonals only when both side cells are drivable. Each move goes to the neighbour
that lies on a shortest path to the target: the descent of the target's path field (ingest's `dist` row for a
pick cell; for the docks one multi-source Dijkstra field, so a loaded vehicle heads for the nearest dock). Docks
are tasks.yaml's `docks:`; without them, the operating-area cell nearest the map corner `default_dock`
(lower-left unless configured). Vehicles start on operating-area cells outside the aisles.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import get_args

import numpy as np
from scipy.sparse.csgraph import dijkstra

from ..config import Corner, LayoutError
from ..core.attributes import corner_cell
from ..core.distances import move_graph, neighbours
from ..core.grid import AREA, Layout, cell_aisles

CORNERS = get_args(Corner)


def next_hops(field_: np.ndarray, nbr: np.ndarray, step: np.ndarray) -> np.ndarray:
    """(N,) int64 next cell on a shortest path towards the field's zero (-1 at the target or off the area):
    the neighbour minimising move length + remaining path, for every cell at once."""
    f = np.asarray(field_, np.float64)
    cand = step + np.where(nbr >= 0, f[np.maximum(nbr, 0)], np.inf)        # (N, 8) metres via each move
    best = np.argmin(cand, axis=1)
    hop = nbr[np.arange(len(f)), best]
    return np.where(np.isfinite(f) & (f > 0) & np.isfinite(cand.min(axis=1)), hop, -1)


@dataclass
class Plan:
    """What the simulator needs of a layout, as arrays, built once per layout (see plan_of)."""
    grid: Layout
    nbr: np.ndarray                  # (N, 8) neighbour flat index, -1: no move
    step: np.ndarray                 # (N, 8) metres, inf: no move
    aisle: np.ndarray                # (N,) aisle index of each cell, -1 outside aisles
    dock_cells: np.ndarray           # (D,) flat cells
    dock_field: np.ndarray           # (N,) float64 path metres to the nearest dock
    start_cells: np.ndarray          # (M,) cells vehicles may start on: operating area, outside aisles
    dock_names: list[str]
    aisle_boxes: np.ndarray          # (A, 4) x0, y0, x1, y1 metres: bounding box of each aisle region (scenes)
    _hops: dict = field(default_factory=dict)
    _sites: list = field(default_factory=list)     # (cell, path field) of each site_target, in order asked

    @property
    def n_slots(self) -> int:
        return len(self.grid.task_ids)

    def hops(self, target: int) -> np.ndarray:
        """Next-hop row towards `target` (path_field's); cached."""
        row = self._hops.get(target)
        if row is None:
            row = self._hops[target] = next_hops(self.path_field(target), self.nbr, self.step)
        return row

    def path_field(self, target: int) -> np.ndarray:
        """(N,) path metres to task slot `target`, to the nearest dock for target == n_slots, or to the cell of
        site_target's target."""
        if target < self.n_slots:
            return self.grid.dist[target]
        return self.dock_field if target == self.n_slots else self._sites[target - self.n_slots - 1][1]

    def site_target(self, cell: int) -> int:
        """The target number of one cell a vehicle drives to (a task's named dock, a charger): n_slots + 1 + its
        place among the cells asked for; its path field is one Dijkstra, built at the first ask."""
        for k, (c, _) in enumerate(self._sites):
            if c == cell:
                return self.n_slots + 1 + k
        area = self.grid.cells == AREA
        self._sites.append((int(cell), dijkstra(move_graph(area, self.grid.cell_size), directed=False,
                                                indices=int(cell))))
        return self.n_slots + len(self._sites)


def plan_of(grid: Layout, regions: np.ndarray, reach: float, default_dock: str = "lower-left",
            where: str = "tasks.yaml") -> Plan:
    """Neighbours, aisle of each cell, dock cells and their path field. `where` names the tasks file in errors."""
    area = grid.cells == AREA
    if regions.shape != area.shape:
        raise LayoutError(f"segment.npz: regions are {regions.shape}, the grid {area.shape}; expected the same "
                          f"(run `python -m pipeline segment LAYOUT_DIR` again after ingest)")
    nbr, step = neighbours(area, grid.cell_size)
    aisle, start = cell_aisles(grid, regions)
    if len(grid.dock_ids):
        cells, _ = grid.snap(grid.dock_xy, reach)
        if (cells < 0).any():
            i = int(np.flatnonzero(cells < 0)[0])
            x, y = grid.dock_xy[i]
            raise LayoutError(f"{where}: dock {grid.dock_ids[i]} at ({x:.2f}, {y:.2f}) has no operating-area cell "
                              f"within reach {reach} m; expected a dock on the drivable floor")
        dock_cells, names = np.unique(cells), list(grid.dock_ids)
    else:
        if default_dock not in CORNERS:
            raise LayoutError(f"layout.yaml: 'simulate.default_dock' is {default_dock!r}; expected one of "
                              f"{', '.join(CORNERS)}")
        dock_cells, names = np.array([corner_cell(grid, default_dock)]), [f"default ({default_dock})"]
    dock_field = dijkstra(move_graph(area, grid.cell_size), directed=False, indices=dock_cells, min_only=True)
    boxes = np.zeros((len(grid.aisle_names), 4))
    for a in range(len(grid.aisle_names)):
        xy = grid.cell_centres(np.flatnonzero(aisle == a))
        if len(xy):
            half = grid.cell_size / 2
            boxes[a] = (*(xy.min(0) - half), *(xy.max(0) + half))
    return Plan(grid, nbr, step, aisle, dock_cells, dock_field, start, names, boxes)

