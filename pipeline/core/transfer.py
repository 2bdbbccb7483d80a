"""Carrying a trained network over to a changed or another layout: which weights still fit.

A pure function over two state dicts (the source model's and a freshly initialised one built for
the new layout) and the two layouts' slot ids and cell ids. For every tensor of the new network:

- a buffer (pick cells, aisle masks, input statistics) describes the new layout: the new network's own;
- a parameter that is not tied to slots or cells and has the same shape is **kept**;
- a parameter tied to slots or cells (the network names the axis: FastNet's slot embedding and its
  vehicle-cell x slot layer, the paper net's output layer) is **remapped**: the rows of slots that kept
  their task id, and of cells at the same place in the map frame, are copied to where those slots and
  cells are now;
- everything else (a new slot's row, a layer whose shape changed, a layer the source lacks) keeps the
  new network's initial values: **re-initialised**.

Counts are parameter values (tensor elements), so kept + remapped + reinitialised is the new network's
parameter count.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch


@dataclass
class Transfer:
    state: dict                      # the state dict to load into the new network
    kept: int = 0                    # parameter values copied as they were
    remapped: int = 0                # values copied through the slot-id / cell maps
    reinitialised: int = 0           # values left at the new network's initialisation
    tensors: dict = field(default_factory=dict)   # parameter name -> "kept" | "remapped" | "reinitialised" | "partly remapped"

    def summary(self) -> dict:
        return {"kept": self.kept, "remapped": self.remapped, "reinitialised": self.reinitialised,
                "total": self.kept + self.remapped + self.reinitialised}


def index_map(old_ids, new_ids) -> np.ndarray:
    """(len(new_ids),) index of each new id among old_ids, -1 where the id is new."""
    where = {k: i for i, k in enumerate(old_ids)}
    return np.array([where.get(k, -1) for k in new_ids], dtype=np.int64)


def frame_cell_ids(origin, cell_size: float, grid_rows: int, rows: tuple[int, int], cols: tuple[int, int]) -> list:
    """Ids of a network frame's cells in row-major crop order: each cell's centre in the map frame, whole
    millimetres (y, x). `origin` is the planning grid's lower-left corner (metres), row 0 its top row;
    `rows` and `cols` the crop's [start, stop) within the grid. Two layouts' cells share an id where they
    cover the same place."""
    r = np.arange(rows[0], rows[1])
    c = np.arange(cols[0], cols[1])
    x = np.rint((origin[0] + (c + 0.5) * cell_size) * 1000).astype(np.int64)              # (w,) mm
    y = np.rint((origin[1] + (grid_rows - r - 0.5) * cell_size) * 1000).astype(np.int64)  # (h,) mm
    return list(zip(np.repeat(y, len(x)).tolist(), np.tile(x, len(y)).tolist()))


def transfer(source: dict, target: dict, buffers, axes: dict, slots: tuple, cells: tuple | None = None) -> Transfer:
    """The state dict for a new network from a trained one's (see the module docstring).

    source, target: state dicts (name -> tensor) of the trained and of the freshly built network;
    buffers: the names in target that are buffers; axes: parameter name -> {"slot": axis, "cell": axis}
    for the parameters tied to slots or cells; slots: (old task ids, new task ids); cells: (old cell
    ids, new cell ids) or None when the old frame is unknown (cell-tied rows are then re-initialised)."""
    maps = {"slot": index_map(*slots)}
    if cells is not None:
        maps["cell"] = index_map(*cells)
    result = Transfer(state={})
    for name, new in target.items():
        if name in buffers:
            result.state[name] = new
            continue
        old = source.get(name)
        tied = axes.get(name, {})
        if old is None or old.dim() != new.dim():
            how, value, copied = "reinitialised", new, 0
        elif not tied:
            same = tuple(old.shape) == tuple(new.shape)
            how, value, copied = ("kept", old, new.numel()) if same else ("reinitialised", new, 0)
        else:
            how, value, copied = _remap(old, new, tied, maps)
        result.state[name] = value.clone()
        result.tensors[name] = how
        if how == "kept":
            result.kept += copied
        else:
            result.remapped += copied
            result.reinitialised += new.numel() - copied
    return result


def _remap(old: torch.Tensor, new: torch.Tensor, tied: dict, maps: dict):
    """(how, tensor, values copied) for a parameter whose axes `tied` ({"slot": a, "cell": b}) follow ids."""
    idx_new, idx_old = [], []
    for axis in range(new.dim()):
        kind = next((k for k, a in tied.items() if a == axis), None)
        if kind is None:                                   # an axis of features: must match as it is
            if old.shape[axis] != new.shape[axis]:
                return "reinitialised", new, 0
            idx_new.append(np.arange(new.shape[axis]))
            idx_old.append(np.arange(old.shape[axis]))
            continue
        m = maps.get(kind)
        if m is None or len(m) != new.shape[axis] or (m >= old.shape[axis]).any():
            return "reinitialised", new, 0                 # ids that do not describe this axis
        keep = np.flatnonzero(m >= 0)
        idx_new.append(keep)
        idx_old.append(m[keep])
    identity = tuple(old.shape) == tuple(new.shape) and all(
        len(n) == s and np.array_equal(n, o) for n, o, s in zip(idx_new, idx_old, new.shape))
    if identity:
        return "kept", old, new.numel()
    out = new.clone()
    grid_new = np.ix_(*idx_new)
    grid_old = np.ix_(*idx_old)
    out[tuple(torch.from_numpy(g) for g in grid_new)] = old[tuple(torch.from_numpy(g) for g in grid_old)]
    copied = int(np.prod([len(i) for i in idx_new]))
    how = "remapped" if copied == new.numel() else ("partly remapped" if copied else "reinitialised")
    return how, out, copied
