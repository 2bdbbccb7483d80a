"""Path distances over the planning grid: the move graph between cells, and the table of path metres
from every pick cell to every operating-area cell that ingest computes once (core.grid.build_layout).

Vehicles move between 4-neighbours and diagonally when both side cells are drivable (no corner cutting).
The table (DistTable) is computed by Dijkstra in row blocks and kept compact: one column per
operating-area cell, not per grid cell, and uint16 counts of a power-of-two fraction of the cell (`unit`),
the finest that the path from any pick cell to any cell fits; the oracle compares these as it compared
float32 metres (tests/test_grid_table.py checks its labels are unchanged, ties included).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from .progress import bar as progress_bar

UNREACHED = np.iinfo(np.uint16).max     # DistTable code of "no path" (a cell off the operating area)
BLOCK_BYTES = 64 * 2**20                 # bytes of one float64 row block of Dijkstra output (bounds ingest's peak)


class DistTable:
    """Path metres from each pick cell to each cell, indexed like the (S, H*W) float32 array it replaces:
    `table[slot]`, `table[slots, cells]`, `table[:, cells]` give float32 metres, inf off the operating area.

    Stored as `codes` (S, A): one column per operating-area cell (`cols` maps a flat cell to its column,
    -1 off the area), uint16 multiples of `unit` metres (UNREACHED: no path), or float32 metres with
    unit 0.0 (the full tables of layout.npz files written before the compact one, read as they were)."""

    def __init__(self, codes: np.ndarray, unit: float, cols: np.ndarray):
        self.codes, self.unit, self.cols = codes, float(unit), cols

    @property
    def shape(self) -> tuple[int, int]:
        return self.codes.shape[0], len(self.cols)

    @property
    def nbytes(self) -> int:
        return self.codes.nbytes + self.cols.nbytes

    def __len__(self) -> int:
        return self.codes.shape[0]

    def __getitem__(self, key) -> np.ndarray:
        rows, cells = key if isinstance(key, tuple) else (key, slice(None))
        col = self.cols[cells]                               # -1 off the area
        raw = self.codes[rows, np.maximum(col, 0)]
        if self.unit:
            out = (raw * self.unit).astype(np.float32)       # metres
            return np.where((col < 0) | (raw == UNREACHED), np.float32(np.inf), out)
        return np.where(col < 0, np.float32(np.inf), raw)

    def metres_to(self, rows: list[int], cell: int) -> list[float]:
        """The metres table[rows, cell] gives, as Python floats (float32 values, inf off the area or unreached):
        for one state's few tasks, where indexing with Python ints costs a fraction of one fancy index."""
        col = int(self.cols[cell])
        if col < 0:
            return [math.inf] * len(rows)
        raw = self.codes[rows, col].tolist()                 # Python ints (codes), or floats (float32 metres)
        if not self.unit:
            return raw
        # float32 of the float64 product, as __getitem__ rounds it
        return [math.inf if c == UNREACHED else float(np.float32(c * self.unit)) for c in raw]

    def __array__(self, dtype=None, copy=None):
        """The full (S, H*W) float32 table (small layouts and tests only: it is what the compact form avoids)."""
        full = self[np.arange(len(self))[:, None], np.arange(len(self.cols))[None, :]]
        return full if dtype is None else full.astype(dtype)

    def largest(self) -> float:
        """The largest finite path distance in the table, metres (0.0 when there is none); read in row blocks,
        so no mask of the whole table is held."""
        top = 0.0
        for i in range(0, self.codes.shape[0], 64):
            block = self.codes[i:i + 64]
            valid = block != UNREACHED if self.unit else np.isfinite(block)
            if valid.any():
                top = max(top, float(block[valid].max()) * (self.unit or 1.0))
        return top

    @classmethod
    def empty(cls, cells: int) -> "DistTable":
        return cls(np.zeros((0, 0), np.uint16), 1.0, np.full(cells, -1, np.int32))

    @classmethod
    def from_full(cls, full: np.ndarray, area: np.ndarray) -> "DistTable":
        """A full (S, H*W) float32 table of metres (an earlier layout.npz) over the area's flat cells."""
        cols = np.full(full.shape[1], -1, np.int32)
        cols[area] = np.arange(len(area))
        return cls(np.ascontiguousarray(full[:, area], np.float32), 0.0, cols)


def move_graph(area: np.ndarray, cell_size: float):
    """Sparse graph over the cells of `area` (H, W bool): 4-moves and uncut diagonals, metres."""
    h, w = area.shape
    pad = np.pad(area, 1)                          # False outside, so shifted views stay in range
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, weights = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        ok = area & pad[1 + dr:h + 1 + dr, 1 + dc:w + 1 + dc]
        if dr and dc:                              # diagonal: both side cells drivable too
            ok &= pad[1 + dr:h + 1 + dr, 1:w + 1] & pad[1:h + 1, 1 + dc:w + 1 + dc]
        rows.append(idx[ok])
        cols.append(idx[ok] + dr * w + dc)
        weights.append(np.full(ok.sum(), cell_size * (math.sqrt(2) if dr and dc else 1.0)))
    return coo_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(h * w, h * w)).tocsr()


def dist_unit(bound: float, cell_size: float) -> float:
    """The finest power-of-two fraction of a cell whose uint16 codes reach `bound` metres (below UNREACHED).
    A fraction of the cell keeps paths of straight moves exact."""
    return cell_size * 2.0 ** math.ceil(math.log2(max(bound, cell_size) / cell_size / (UNREACHED - 1)))


def path_table(area: np.ndarray, cell_size: float, pick: np.ndarray, progress: bool = False) -> DistTable:
    """Dijkstra from every pick cell over the area's move graph, in row blocks written into the uint16 table,
    so no float64 table of every row is ever held; `progress` shows a bar with an ETA (stderr)."""
    flat = np.flatnonzero(area.ravel())                      # (A,) operating-area cells, ascending
    cols = np.full(area.size, -1, np.int32)
    cols[flat] = np.arange(len(flat))
    graph = move_graph(area, cell_size)[flat][:, flat]       # over the area's cells only
    src = cols[pick]
    # A bound on every path from a pick cell: d(p, c) <= d(p, p0) + d(p0, c) (triangle inequality).
    d0 = dijkstra(graph, directed=False, indices=src[:1])[0]
    reach = np.isfinite(d0)
    unit = dist_unit(float(d0[reach].max() + d0[src][np.isfinite(d0[src])].max()), cell_size)
    codes = np.empty((len(pick), len(flat)), np.uint16)
    block = max(1, BLOCK_BYTES // (8 * max(len(flat), 1)))
    bar = progress_bar(None, progress, total=len(pick), desc="  distance table", unit="slot", leave=False)
    for i in range(0, len(pick), block):
        d = dijkstra(graph, directed=False, indices=src[i:i + block])      # (B, A) float64 metres
        np.divide(d, unit, out=d)
        np.rint(d, out=d)
        d[~np.isfinite(d)] = UNREACHED
        codes[i:i + block] = d
        bar.update(len(d))
    bar.close()
    return DistTable(codes, unit, cols)


# Grid moves (row, col): the four straight ones first, so an exact tie on a path prefers a straight move.
OFFSETS = ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1))


def neighbours(area: np.ndarray, cell_size: float) -> tuple[np.ndarray, np.ndarray]:
    """(N, 8) neighbour flat index (-1: no move) and (N, 8) move length in metres (inf: no move), N = H*W.
    The same moves as core.distances.move_graph: 4-moves, and diagonals only when both side cells are drivable."""
    h, w = area.shape
    pad = np.pad(area, 1)                                    # False outside the grid
    r, c = np.divmod(np.arange(h * w), w)
    nbr = np.full((h * w, 8), -1, np.int64)
    step = np.full((h * w, 8), np.inf)
    for k, (dr, dc) in enumerate(OFFSETS):
        ok = area & pad[1 + dr:h + 1 + dr, 1 + dc:w + 1 + dc]
        if dr and dc:                                        # no corner cutting
            ok &= pad[1 + dr:h + 1 + dr, 1:w + 1] & pad[1:h + 1, 1 + dc:w + 1 + dc]
        ok = ok.ravel()
        nbr[ok, k] = (r[ok] + dr) * w + c[ok] + dc
        step[ok, k] = cell_size * (math.sqrt(2) if dr and dc else 1.0)
    return nbr, step
