"""The .npz codecs: deterministic bytes (save_npz), layout.npz to a Layout and back, segment.npz's regions,
a scenario's labelled states."""
from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np

from ..config.errors import LayoutError
from . import paths
from .atomic import atomic

NPZ_CHUNK = 16 * 2**20      # bytes of an array streamed into the zip at a time (no second copy of a large one)


def save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """A .npz whose bytes depend only on the arrays (fixed zip timestamps), written atomically. Each array
    is streamed into the zip in chunks, so saving holds no copy of it; the bytes are np.save's."""
    with atomic(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for key in sorted(arrays):
            arr = np.require(arrays[key], requirements="C")
            head = io.BytesIO()
            np.lib.format.write_array_header_1_0(head, np.lib.format.header_data_from_array_1_0(arr))
            info = zipfile.ZipInfo(key + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.file_size = len(head.getvalue()) + arr.nbytes     # tells zipfile whether it needs zip64
            raw = arr.reshape(-1).view(np.uint8)
            with zf.open(info, "w") as dest:
                dest.write(head.getvalue())
                for i in range(0, raw.size, NPZ_CHUNK):
                    dest.write(raw[i:i + NPZ_CHUNK].data)


def save_layout(grid, path: Path) -> None:
    chargers = {"charger_ids": np.array(grid.charger_ids, dtype=str), "charger_xy": grid.charger_xy} if grid.charger_ids else {}
    save_npz(path, {**chargers,
        "name": np.array(grid.name), "cell_size": np.array(grid.cell_size), "origin": grid.origin,
        "cells": grid.cells, "task_ids": np.array(grid.task_ids), "aisle_names": np.array(grid.aisle_names),
        "task_aisle": grid.task_aisle, "task_xy": grid.task_xy, "pick": grid.pick,
        "dist_codes": grid.dist.codes, "dist_unit": np.array(grid.dist.unit), "dist_cols": grid.dist.cols,
        "dock_ids": np.array(grid.dock_ids, dtype=str), "dock_xy": grid.dock_xy,
        "map_shape": np.array(grid.map_shape), "resolution": np.array(grid.resolution)})


def load_layout(path: Path):
    """layout.npz as a Layout. A file written before the compact distance table (a full float32 `dist`) reads
    as it did: its metres are kept, over the operating-area cells."""
    from ..core.distances import DistTable
    from ..core.grid import AREA, Layout
    if not Path(path).is_file():
        raise LayoutError(f"{path}: not found; run `python -m pipeline ingest LAYOUT_DIR` first")
    with np.load(path, allow_pickle=False) as z:
        if "dist_codes" in z:
            dist = DistTable(z["dist_codes"], float(z["dist_unit"]), z["dist_cols"])
        else:
            dist = DistTable.from_full(z["dist"], np.flatnonzero(z["cells"].ravel() == AREA))
        return Layout(name=str(z["name"]), cell_size=float(z["cell_size"]), origin=z["origin"],
                      cells=z["cells"], task_ids=[str(t) for t in z["task_ids"]],
                      aisle_names=[str(a) for a in z["aisle_names"]], task_aisle=z["task_aisle"],
                      task_xy=z["task_xy"], pick=z["pick"], dist=dist,
                      dock_ids=[str(d) for d in z["dock_ids"]], dock_xy=z["dock_xy"].reshape(-1, 2),
                      map_shape=tuple(int(v) for v in z["map_shape"]), resolution=float(z["resolution"]),
                      **({"charger_ids": [str(c) for c in z["charger_ids"]], "charger_xy": z["charger_xy"].reshape(-1, 2)}
                         if "charger_ids" in z else {}))


def load_layout_of(out: Path, log=None):
    """The Layout of artifacts/<layout>/ (its layout.npz), recorded as an input of `log` when given."""
    npz = paths.layout_npz(out)
    if log is not None:
        log.add_input(npz.name, npz)
    return load_layout(npz)


def layout_grid(layout_dir: Path, artifacts_root: Path, settings):
    """The layout's grid: its layout.npz when there is one, else built in memory from the folder (nothing written)."""
    from ..core.grid import build_layout
    npz = paths.layout_npz(paths.artifacts_of(layout_dir, artifacts_root))
    return load_layout(npz) if npz.is_file() else build_layout(Path(layout_dir), settings)[0]


def save_regions(out: Path, regions: np.ndarray) -> None:
    """The segment stage's (H, W) region map, as artifacts/<layout>/segment.npz."""
    save_npz(paths.segment_npz(out), {"regions": regions})


def load_regions(out: Path) -> np.ndarray:
    """The segment stage's (H, W) region map of artifacts/<layout>/."""
    with np.load(paths.need(paths.segment_npz(out)), allow_pickle=False) as z:
        return z["regions"]


def load_states(path: Path):
    from ..core.states import States
    with np.load(paths.need(path), allow_pickle=False) as z:
        return States(z["vehicle"], z["pending"], z["dest"], z["oracle"], z["std"])
