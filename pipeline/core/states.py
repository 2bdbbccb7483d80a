"""Dispatch states: seeded random draws, labelled by the oracle and STD, and rendered as the network's input.

A state: the deciding vehicle's cell, uniform over the operating area; P pending tasks and the V-1
other vehicles' destinations, all distinct slots drawn uniformly. The network input renders a
state as five channels over the operating area's bounding box (one pixel per planning cell):
vehicle, pending pick cells, other destinations' pick cells, obstacles, free. Same seed, same
bytes: each dataset file's SHA-256 is logged.
"""
from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from ..config import Scenario
from .grid import AREA, Layout
from .oracle import oracle_choice, std_choice
from .progress import bar as progress_bar

CHANNELS = ("vehicle", "pending", "destinations", "obstacles", "free")
# coverage: the coverage stage's own stream; replay: retrain's draws over the training mixes; attributes:
# evaluate's states with drawn attributes (round 0 the states, round 1 their attributes); train_attributes: the
# attributes drawn on the training states of a network that reads them (the same rounds as "train")
SPLITS = {"train": 0, "test": 1, "eval": 2, "coverage": 3, "replay": 4, "attributes": 5, "train_attributes": 6}
# The paper's Figure 4 colours, one per channel (RGB).
PAPER_COLOURS = {"vehicle": (40, 90, 230), "pending": (90, 90, 90), "destinations": (190, 190, 190),
                 "obstacles": (255, 255, 255), "free": (0, 0, 0)}


@dataclass
class States:
    vehicle: np.ndarray      # (N,) flat cell in the full planning grid
    pending: np.ndarray      # (N, P) slot indices, ascending
    dest: np.ndarray         # (N, V-1) slot indices
    oracle: np.ndarray       # (N,) slot the hierarchical rule picks
    std: np.ndarray          # (N,) slot the nearest-task rule picks

    def __len__(self) -> int:
        return len(self.vehicle)

    def arrays(self) -> dict[str, np.ndarray]:
        return {"vehicle": self.vehicle, "pending": self.pending, "dest": self.dest,
                "oracle": self.oracle, "std": self.std}


def split_rng(seed: int, scenario: Scenario, split: str, round_: int = 0) -> np.random.Generator:
    """One independent stream per (seed, scenario, split, round)."""
    return np.random.default_rng([seed, zlib.crc32(scenario.name.encode()), SPLITS[split], round_])


SAMPLE_KEYS = 2**23     # random keys (float64) drawn at a time: bounds sample_states' memory on floors of many slots


def sample_states(grid: Layout, scenario: Scenario, n: int, rng: np.random.Generator,
                  chunk: int | None = None, progress: str | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vehicle, pending, dest) for n states, drawn in chunks of states to bound memory (by default
    SAMPLE_KEYS keys a chunk; the draw does not depend on the chunk); `progress`: a bar's label."""
    area = grid.area_cells
    n_slots, p, k = len(grid.task_ids), scenario.pending, scenario.pending + scenario.others
    chunk = chunk or max(1, min(65536, SAMPLE_KEYS // n_slots))
    vehicle = area[rng.integers(0, len(area), n)]
    slots = np.empty((n, k), np.int64)
    for lo in progress_bar(range(0, n, chunk), progress is not None, desc=progress, leave=False, unit="chunk"):
        hi = min(n, lo + chunk)
        # k distinct slots per state: the k smallest of S uniform keys, in random order.
        keys = rng.random((hi - lo, n_slots))
        part = np.argpartition(keys, k - 1, axis=1)[:, :k] if k < n_slots else np.argsort(keys, axis=1)
        slots[lo:hi] = part
    return vehicle, np.sort(slots[:, :p], axis=1), slots[:, p:]


def label(grid: Layout, vehicle, pending, dest) -> States:
    n_aisles = len(grid.aisle_names)
    return States(vehicle, pending, dest,
                  oracle_choice(grid.dist, grid.task_aisle, n_aisles, vehicle, pending, dest),
                  std_choice(grid.dist, vehicle, pending))


def draw(grid: Layout, scenario: Scenario, n: int, seed: int, split: str, round_: int = 0,
         progress: str | None = None) -> States:
    return label(grid, *sample_states(grid, scenario, n, split_rng(seed, scenario, split, round_), progress=progress))


def relocate_destinations(task_aisle: np.ndarray, pending: np.ndarray, dest: np.ndarray,
                          rng: np.random.Generator) -> np.ndarray:
    """(N, V-1) new destinations: each moved to a random slot of its own aisle, all still distinct and
    off the pending slots. The rule sees destinations only as counts per aisle, so its choice and its
    whole order are the same (a label-preserving augmentation for training)."""
    n, n_slots = len(dest), len(task_aisle)
    keys = rng.random((n, n_slots))
    keys[np.arange(n)[:, None], pending] = 1.0                # pending slots sort last in their aisle
    by_aisle = np.argsort(task_aisle[None, :] * 2.0 + keys, axis=1, kind="stable")   # (N, S) grouped by aisle
    aisle_of = task_aisle[by_aisle]
    n_aisles = int(task_aisle.max()) + 1
    start = np.searchsorted(np.sort(task_aisle), np.arange(n_aisles))                 # first position of each aisle
    rank = np.arange(n_slots)[None, :] - start[aisle_of]                             # rank within its aisle
    counts = np.zeros((n, n_aisles), np.int64)
    np.add.at(counts, (np.arange(n)[:, None], task_aisle[dest]), 1)
    take = rank < np.take_along_axis(counts, aisle_of, axis=1)
    return by_aisle[take].reshape(n, dest.shape[1])


# ---------------------------------------------------------------- rendering

@dataclass(frozen=True)
class Frame:
    """Where the network looks: the operating area's bounding box, one pixel per cell."""
    rows: slice
    cols: slice
    crop_of_cell: np.ndarray   # (H*W,) flat index within the crop, -1 outside it
    base: np.ndarray           # (2, h, w) uint8 static channels: obstacles, free
    pick: np.ndarray           # (S,) crop flat index of each task's pick cell

    @property
    def shape(self) -> tuple[int, int]:
        return self.base.shape[1:]


def frame_of(grid: Layout) -> Frame:
    area = grid.cells == AREA
    r, c = np.nonzero(area)
    rows, cols = slice(r.min(), r.max() + 1), slice(c.min(), c.max() + 1)
    h, w = rows.stop - rows.start, cols.stop - cols.start
    crop = np.full(area.shape, -1, np.int64)
    crop[rows, cols] = np.arange(h * w).reshape(h, w)
    free = area[rows, cols].astype(np.uint8)
    return Frame(rows, cols, crop.ravel(), np.stack([1 - free, free]), crop.ravel()[grid.pick])


def render(frame: Frame, vehicle, pending, dest) -> np.ndarray:
    """(N, 5, h, w) uint8 network input in CHANNELS order."""
    n = len(vehicle)
    h, w = frame.shape
    out = np.zeros((n, 5, h * w), np.uint8)
    rows = np.arange(n)
    out[rows, 0, frame.crop_of_cell[vehicle]] = 1
    out[rows[:, None], 1, frame.pick[pending]] = 1
    if dest.shape[1]:
        out[rows[:, None], 2, frame.pick[dest]] = 1
    out[:, 3:] = frame.base.reshape(1, 2, h * w)
    return out.reshape(n, 5, h, w)


def render_features(frame: Frame, pending, features) -> np.ndarray:
    """(N, F, h, w) float32: each pending task's features (N, P, F) (core.attributes.Hierarchy.features) at its
    pick cell, 0 elsewhere; a network that reads attributes takes them after render()'s five channels."""
    n, p, f = features.shape
    h, w = frame.shape
    out = np.zeros((n, f, h * w), np.float32)
    cells = frame.pick[pending]                                            # (N, P)
    out[np.arange(n)[:, None, None], np.arange(f)[None, None, :], cells[:, :, None]] = features
    return out.reshape(n, f, h, w)


def to_rgb(x: np.ndarray) -> np.ndarray:
    """(5, h, w) rendered state -> (h, w, 3) uint8 in the paper's colours (later channels lose)."""
    rgb = np.zeros(x.shape[1:] + (3,), np.uint8)
    for ch in ("obstacles", "free", "destinations", "pending", "vehicle"):
        rgb[x[CHANNELS.index(ch)] > 0] = PAPER_COLOURS[ch]
    return rgb


