"""Aisle regions from the planning grid by image processing, checked against the annotation.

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

from .grid import AREA, Layout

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


def mismatch_message(seg: Segmentation, tasks_yaml, preview=None, shown: int = 10) -> str:
    """The one refusal of a segmentation that does not match the annotation (segment, the rebuild of a committed
    model's segment.npz, validate): one line, as the CLI prints one line per error."""
    more = f"; ... and {len(seg.problems) - shown} more" if len(seg.problems) > shown else ""
    where = f"; preview in {preview}" if preview is not None else ""
    return (f"{tasks_yaml}: segmentation does not match the annotation ({len(seg.problems)} problems{where}): "
            f"{'; '.join(seg.problems[:shown])}{more}; expected every annotated aisle found as one region")


def region_rgb(grid: Layout, regions: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 picture of the regions: aisles in colour, cross-aisles light, open floor paler."""
    rgb = np.zeros(regions.shape + (3,), np.uint8)
    rgb[grid.cells > 0] = (90, 90, 90)              # drivable but outside the operating area
    rgb[regions == CROSS_AISLE] = (215, 215, 215)
    rgb[regions == OPEN_FLOOR] = (245, 245, 245)
    aisle = regions >= 0
    rgb[aisle] = AISLE_COLOURS[regions[aisle] % len(AISLE_COLOURS)]
    return rgb


