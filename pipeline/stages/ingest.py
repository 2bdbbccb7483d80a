"""Stage 1, ingest: a layout folder in, a planning grid with snapped tasks and path distances out.

Reads:  LAYOUT_DIR/map.yaml (+ its image), LAYOUT_DIR/tasks.yaml, LAYOUT_DIR/layout.yaml (optional)
Writes: artifacts/<layout>/layout.npz, artifacts/<layout>/logs/ingest-*.mcap

How the grid is built (cells, inflation, moves, the operating area, path distances) is
core/grid.py's; this stage reads the layout folder, writes layout.npz and logs the grid.
"""
from __future__ import annotations

from pathlib import Path

from ..artifacts import paths
from ..artifacts.begin import begin
from ..artifacts.lock import layout_lock
from ..artifacts.npz import save_layout
from ..core.grid import AREA, Layout, build_layout, grid_codes


def run(layout_dir: Path, artifacts_root: Path = Path("artifacts"), progress: bool = True) -> Layout:
    settings, out, log = begin("ingest", layout_dir, artifacts_root)
    with log, layout_lock(out, "ingest"):              # one run a layout folder (artifacts.lock)
        for name in ("map.yaml", "tasks.yaml"):
            log.add_input(name, Path(layout_dir) / name)
        grid, inputs = build_layout(Path(layout_dir), settings, progress)
        log.add_input("image", inputs[1])
        log.grid("/grid", grid_codes(grid), grid.cell_size, tuple(grid.origin), field="occupancy")
        out.mkdir(parents=True, exist_ok=True)
        save_layout(grid, paths.layout_npz(out))
        metrics = {"map_pixels": f"{grid.map_shape[1]}x{grid.map_shape[0]}", "grid_cells": f"{grid.shape[1]}x{grid.shape[0]}",
                   "drivable_cells": int((grid.cells > 0).sum()), "area_cells": int((grid.cells == AREA).sum()),
                   "tasks": len(grid.task_ids), "aisles": len(grid.aisle_names), "cell_size": grid.cell_size}
        if grid.cell_choice is not None:
            metrics["cell_size_auto"] = grid.cell_choice["reason"]
            print(f"ingest {grid.name}: cell_size auto -> {grid.cell_size:g} m: {grid.cell_choice['reason']}")
        log.metrics(metrics)
        print(f"ingest {grid.name}: map {metrics['map_pixels']} px -> grid {metrics['grid_cells']} cells of "
              f"{grid.cell_size} m, operating area {metrics['area_cells']} cells, {len(grid.task_ids)} tasks in "
              f"{len(grid.aisle_names)} aisles -> {paths.layout_npz(out)}")
    return grid
