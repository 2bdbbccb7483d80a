"""What ingest and segment derive from a layout folder (the planning grid, the aisle regions), built in memory:
nothing under artifacts/ is written. Validate, pretraining's floors, the rebuild of a committed model's
layout.npz and segment.npz (policy.ensure_derived) and the paper GPU run (tools.paper_gpu) take them from here,
so that each refuses a layout whose aisles are not found as annotated with segment's own words.

A module of its own: the evaluation code whose hash the metrics' provenance carries
(provenance.eval_code_sha256) does not include it, and a stage that only reads and writes files does not
import the grid and the segmentation through it.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..config import LayoutError
from ..core.grid import Layout, build_layout
from ..core.segmentation import mismatch_message, segment


def checked_regions(grid: Layout, layout_dir: Path, settings) -> np.ndarray:
    """The (H, W) aisle regions of `grid` as the segment stage finds them; a LayoutError in segment's words
    (core.segmentation.mismatch_message, naming the layout's tasks.yaml) if they do not match the annotation."""
    seg = segment(grid, settings.max_aisle_width)
    if seg.problems:
        raise LayoutError(mismatch_message(seg, Path(layout_dir) / "tasks.yaml"))
    return seg.regions


def grid_and_regions(layout_dir: Path, settings) -> tuple[Layout, np.ndarray]:
    """(grid, regions) of a layout folder, as ingest and segment would write them to layout.npz and segment.npz."""
    grid, _ = build_layout(Path(layout_dir), settings)
    return grid, checked_regions(grid, layout_dir, settings)
