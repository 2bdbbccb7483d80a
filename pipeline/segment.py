"""Stage 2, segment: aisle regions from the planning grid by image processing, checked against the annotation.

Reads:  artifacts/<layout>/layout.npz
Writes: artifacts/<layout>/segment.npz (regions), artifacts/<layout>/segment.png (preview),
        artifacts/<layout>/logs/segment-*.mcap

Method. A cell is in a corridor across x when the run of drivable cells through it along its row
is at most `max_aisle_width` long (it is bounded left and right, as in a vertical aisle), and
likewise across y. Connected components of each direction's corridor cells are candidate aisles;
a candidate takes the annotated aisle of the pick cells it holds. Drivable cells outside aisles
are cross-aisle where no disk of diameter `max_aisle_width` fits around them (a morphological
opening of the free space), open floor where one does. Widths are measured through obstacles no
longer than `max_aisle_width` either way (pillars, loose boxes): they cannot be an aisle's sides,
so open floor with pillars is not an aisle. The check: every task's pick cell lies in its own
aisle's region, every annotated aisle is found, no region holds two aisles' tasks.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from skimage.morphology import disk, opening

from .ingest import AREA, Layout

BLOCKED_REGION, CROSS_AISLE, OPEN_FLOOR = -1, -2, -3   # region codes; aisles are 0..A-1


@dataclass
class Segmentation:
    regions: np.ndarray          # (H, W) int16: aisle index, or CROSS_AISLE / OPEN_FLOOR / BLOCKED_REGION
    problems: list[str]          # mismatches against the annotation, by task or aisle id
    candidates: int              # corridor components found, with or without tasks

    @property
    def ok(self) -> bool:
        return not self.problems


def run_lengths(mask: np.ndarray, axis: int) -> np.ndarray:
    """Length (cells) of the run of True along `axis` through each cell; 0 where False."""
    structure = np.zeros((3, 3), bool)
    structure[1, :] = axis == 1
    structure[:, 1] = axis == 0
    structure[1, 1] = True
    labels, _ = ndimage.label(mask, structure=structure)
    lengths = np.bincount(labels.ravel())
    lengths[0] = 0
    return lengths[labels]


def floor_span(area: np.ndarray, max_cells: float) -> np.ndarray:
    """`area` with the small obstacles (pillars, loose boxes) counted as floor: an obstacle no longer
    than `max_cells` either way cannot be the side of an aisle, which is longer than it is wide.
    Obstacles that reach the grid's edge (walls, the unknown outside) always count."""
    blocked, _ = ndimage.label(~area, structure=np.ones((3, 3), bool))
    edge = np.unique(np.concatenate([blocked[0], blocked[-1], blocked[:, 0], blocked[:, -1]]))
    small = np.zeros(blocked.max() + 1, bool)
    for label_, box in enumerate(ndimage.find_objects(blocked), 1):
        small[label_] = max(box[0].stop - box[0].start, box[1].stop - box[1].start) <= max_cells
    small[0] = False
    small[edge] = False
    return area | small[blocked]


def segment(grid: Layout, max_aisle_width: float) -> Segmentation:
    area = grid.cells == AREA
    max_cells = max_aisle_width / grid.cell_size
    span = floor_span(area, max_cells)          # widths are measured through pillars and loose boxes
    regions = np.full(area.shape, BLOCKED_REGION, np.int16)
    # Cross-aisle vs open floor: where a disk as wide as the widest aisle fits, the floor is open.
    open_floor = opening(span, disk(max(1, int(round(max_cells / 2))))) & area
    regions[area] = np.where(open_floor[area], OPEN_FLOOR, CROSS_AISLE)

    n_aisles = len(grid.aisle_names)
    pick_r, pick_c = np.divmod(grid.pick, area.shape[1])
    votes = {}                                  # aisle index -> list of (component size, mask)
    candidates = 0
    for axis in (1, 0):                         # runs along rows (vertical aisles), then columns
        corridor = area & (run_lengths(span, axis) <= max_cells)
        labels, n = ndimage.label(corridor)
        candidates += n
        pick_label = labels[pick_r, pick_c]
        for comp in np.unique(pick_label[pick_label > 0]):
            held = np.bincount(grid.task_aisle[pick_label == comp], minlength=n_aisles)
            aisle = int(held.argmax())
            votes.setdefault(aisle, []).append((int(held[aisle]), labels == comp))
    # Paint the components with fewer of their aisle's tasks first so the main one wins overlaps.
    for aisle, comps in sorted(((a, c) for a, cs in votes.items() for c in cs), key=lambda t: t[1][0]):
        regions[comps[1]] = aisle

    problems = []                               # aisles first: a missing aisle explains its tasks
    for a, name in enumerate(grid.aisle_names):
        if not (regions == a).any():
            problems.append(f"aisle {name}: not found as a corridor in the map (no region holds its tasks "
                            f"within max_aisle_width {max_aisle_width} m)")
    found = regions[pick_r, pick_c]
    kind = {CROSS_AISLE: "cross-aisle", OPEN_FLOOR: "open floor", BLOCKED_REGION: "blocked"}
    for i, tid in enumerate(grid.task_ids):
        want = grid.task_aisle[i]
        if found[i] != want:
            where = grid.aisle_names[found[i]] if found[i] >= 0 else kind[int(found[i])]
            problems.append(f"task {tid}: pick cell ({pick_r[i]}, {pick_c[i]}) lies in {where}; "
                            f"expected aisle {grid.aisle_names[want]}")
    return Segmentation(regions, problems, candidates)


# ---------------------------------------------------------------- preview

AISLE_COLOURS = np.array([[228, 26, 28], [55, 126, 184], [77, 175, 74], [152, 78, 163], [255, 127, 0],
                          [166, 86, 40], [247, 129, 191], [0, 170, 170], [200, 200, 0], [120, 120, 255]])


def region_rgb(grid: Layout, regions: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 picture of the regions: aisles in colour, cross-aisles light, open floor paler."""
    rgb = np.zeros(regions.shape + (3,), np.uint8)
    rgb[grid.cells > 0] = (90, 90, 90)              # drivable but outside the operating area
    rgb[regions == CROSS_AISLE] = (215, 215, 215)
    rgb[regions == OPEN_FLOOR] = (245, 245, 245)
    aisle = regions >= 0
    rgb[aisle] = AISLE_COLOURS[regions[aisle] % len(AISLE_COLOURS)]
    return rgb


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
    from .figures import save_png
    return save_png(fig, path)


# ---------------------------------------------------------------- stage

def run(layout_dir, artifacts_root=None) -> Segmentation:
    from pathlib import Path

    from .config import LayoutError
    from .ingest import load_layout, save_npz
    from .stage import begin
    settings, out, log = begin("segment", Path(layout_dir), Path(artifacts_root or "artifacts"))
    with log:
        log.add_input("layout.npz", out / "layout.npz")
        grid = load_layout(out / "layout.npz")
        seg = segment(grid, settings.max_aisle_width)
        rgb = preview_png(grid, seg, out / "segment.png")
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
            shown = "; ".join(seg.problems[:10])    # one line: the CLI prints one line per error
            more = f"; ... and {len(seg.problems) - 10} more" if len(seg.problems) > 10 else ""
            raise LayoutError(f"{Path(layout_dir) / 'tasks.yaml'}: segmentation does not match the annotation "
                              f"({len(seg.problems)} problems; preview in {out / 'segment.png'}): {shown}{more}")
        save_npz(out / "segment.npz", {"regions": seg.regions})
        print(f"segment {grid.name}: {len(counts)} aisles found as annotated "
              f"({', '.join(f'{k}: {v} cells' for k, v in counts.items())}) -> {out / 'segment.png'}")
    return seg
