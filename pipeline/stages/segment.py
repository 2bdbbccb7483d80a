"""Stage 2, segment: aisle regions from the planning grid by image processing, checked against the annotation.

Reads:  artifacts/<layout>/layout.npz
Writes: artifacts/<layout>/segment.npz (regions), artifacts/<layout>/segment.png (preview),
        artifacts/<layout>/logs/segment-*.mcap

The method and the check against the annotation are core/segmentation.py's; this stage writes the
regions and a preview, and refuses a segmentation that does not match the annotation.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..artifacts import paths
from ..artifacts.begin import begin
from ..artifacts.figures import save_png
from ..artifacts.lock import layout_lock
from ..artifacts.npz import load_layout_of, save_regions
from ..config import LayoutError
from ..core.grid import Layout
from ..core.segmentation import AISLE_COLOURS, CROSS_AISLE, OPEN_FLOOR, Segmentation, mismatch_message, region_rgb, segment



def preview_png(grid: Layout, seg: Segmentation, path) -> np.ndarray:
    """Write the preview PNG (map, aisles in colour, tasks with their ids); returns its RGB pixels."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    h, w = grid.shape
    extent = (grid.origin[0], grid.origin[0] + w * grid.cell_size,
              grid.origin[1], grid.origin[1] + h * grid.cell_size)
    scale = 9.0 / max(h, w)
    fig, ax = plt.subplots(figsize=(max(4.0, w * scale + 1.5), max(4.0, h * scale + 1.0)), dpi=110)
    ax.imshow(region_rgb(grid, seg.regions), extent=extent, interpolation="nearest")
    colours = AISLE_COLOURS[grid.task_aisle % len(AISLE_COLOURS)] / 255.0
    ax.scatter(grid.task_xy[:, 0], grid.task_xy[:, 1], s=14, c=colours, edgecolors="black", linewidths=0.5)
    if len(grid.task_ids) <= 150:
        for tid, (x, y) in zip(grid.task_ids, grid.task_xy):
            ax.annotate(tid, (x, y), fontsize=4.5, xytext=(2, 2), textcoords="offset points")
    for a, name in enumerate(grid.aisle_names):
        sel = seg.regions == a
        if sel.any():
            r, c = np.nonzero(sel)
            xy = grid.cell_centres(np.array([int(np.median(r)) * w + int(np.median(c))]))[0]
            ax.text(xy[0], xy[1], name, fontsize=9, weight="bold", ha="center", color="black")
    status = "matches the annotation" if seg.ok else f"{len(seg.problems)} mismatches"
    ax.set_title(f"{grid.name}: {len(grid.aisle_names)} aisles, {len(grid.task_ids)} tasks, {status}", fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return save_png(fig, path)


# ---------------------------------------------------------------- stage

def run(layout_dir, artifacts_root=None) -> Segmentation:
    settings, out, log = begin("segment", Path(layout_dir), Path(artifacts_root or "artifacts"))
    with log, layout_lock(out, "segment"):
        grid = load_layout_of(out, log)
        seg = segment(grid, settings.max_aisle_width)
        rgb = preview_png(grid, seg, paths.segment_png(out))
        log.image("/preview", rgb)
        log.grid("/regions", np.ascontiguousarray((seg.regions + 3).astype(np.uint8)[::-1]), grid.cell_size,
                 tuple(grid.origin), field="region")
        for problem in seg.problems:
            log.log("/mismatch", {"message": problem, "kind": "mismatch"}, "pipeline.Error")
        counts = {name: int((seg.regions == a).sum()) for a, name in enumerate(grid.aisle_names)}
        log.metrics({"aisles_found": int(sum(v > 0 for v in counts.values())), "aisles_annotated": len(counts),
                     "aisle_cells": counts, "cross_aisle_cells": int((seg.regions == CROSS_AISLE).sum()),
                     "open_floor_cells": int((seg.regions == OPEN_FLOOR).sum()), "corridors": seg.candidates,
                     "mismatches": len(seg.problems)})
        if seg.problems:
            raise LayoutError(mismatch_message(seg, Path(layout_dir) / "tasks.yaml", paths.segment_png(out)))
        save_regions(out, seg.regions)
        print(f"segment {grid.name}: {len(counts)} aisles found as annotated "
              f"({', '.join(f'{k}: {v} cells' for k, v in counts.items())}) -> {paths.segment_png(out)}")
    return seg
