"""Stage 3, scenarios: seeded random dispatch states, labelled by the oracle and STD, and rendered.

Reads:  artifacts/<layout>/layout.npz
Writes: artifacts/<layout>/scenarios/<scenario>-{train,test}.npz, <scenario>-samples.png,
        artifacts/<layout>/logs/scenarios-*.mcap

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

from .config import Scenario
from .ingest import AREA, Layout
from .oracle import oracle_choice, std_choice

CHANNELS = ("vehicle", "pending", "destinations", "obstacles", "free")
SPLITS = {"train": 0, "test": 1, "eval": 2}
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


def sample_states(grid: Layout, scenario: Scenario, n: int, rng: np.random.Generator,
                  chunk: int = 65536) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vehicle, pending, dest) for n states, drawn in chunks to bound memory."""
    area = grid.area_cells
    n_slots, p, k = len(grid.task_ids), scenario.pending, scenario.pending + scenario.others
    vehicle = area[rng.integers(0, len(area), n)]
    slots = np.empty((n, k), np.int64)
    for lo in range(0, n, chunk):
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


def draw(grid: Layout, scenario: Scenario, n: int, seed: int, split: str, round_: int = 0) -> States:
    return label(grid, *sample_states(grid, scenario, n, split_rng(seed, scenario, split, round_)))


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


def to_rgb(x: np.ndarray) -> np.ndarray:
    """(5, h, w) rendered state -> (h, w, 3) uint8 in the paper's colours (later channels lose)."""
    rgb = np.zeros(x.shape[1:] + (3,), np.uint8)
    for ch in ("obstacles", "free", "destinations", "pending", "vehicle"):
        rgb[x[CHANNELS.index(ch)] > 0] = PAPER_COLOURS[ch]
    return rgb


def samples_png(grid: Layout, frame: Frame, states: States, path, title: str, k: int = 4) -> np.ndarray:
    """A picture of the first k states in the paper's colours, oracle and STD choices ringed."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    k = min(k, len(states))
    x = render(frame, states.vehicle[:k], states.pending[:k], states.dest[:k])
    h, w = frame.shape
    fig, axes = plt.subplots(1, k, figsize=(2.2 * k * max(1.0, w / h), 2.2 * max(1.0, h / w) + 0.6), dpi=110)
    for i, ax in enumerate(np.atleast_1d(axes)):
        ax.imshow(to_rgb(x[i]), interpolation="nearest")
        for slot, colour, label_ in ((states.oracle[i], "lime", "oracle"), (states.std[i], "orange", "STD")):
            r, c = divmod(int(frame.pick[slot]), w)
            ax.scatter([c], [r], s=90, facecolors="none", edgecolors=colour, linewidths=1.4, label=label_)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"state {i}: oracle {grid.task_ids[states.oracle[i]]}", fontsize=7)
    np.atleast_1d(axes)[0].legend(fontsize=6, loc="lower left")
    fig.suptitle(title, fontsize=8)
    from .figures import save_png
    return save_png(fig, path)


# ---------------------------------------------------------------- stage

def run(layout_dir, artifacts_root=None, overrides: dict | None = None) -> dict:
    """Draw, label and save the train and test states of every scenario; returns their SHA-256 by file."""
    from pathlib import Path

    from .audit import sha256_file
    from .ingest import load_layout, save_npz
    from .oracle import tisa
    from .stage import begin
    settings, out, log = begin("scenarios", Path(layout_dir), Path(artifacts_root or "artifacts"), overrides)
    hashes = {}
    with log:
        log.add_input("layout.npz", out / "layout.npz")
        grid = load_layout(out / "layout.npz")
        need = max(s.pending + s.others for s in settings.scenarios)
        if len(grid.task_ids) < need:
            from .config import LayoutError
            raise LayoutError(f"{Path(layout_dir) / 'tasks.yaml'}: {len(grid.task_ids)} task slots; expected at "
                              f"least {need}, the distinct slots one state needs (pending + other vehicles' "
                              f"destinations)")
        frame = frame_of(grid)
        (out / "scenarios").mkdir(parents=True, exist_ok=True)
        n_aisles = len(grid.aisle_names)
        for sc in settings.scenarios:
            for split, n in (("train", sc.train), ("test", sc.test)):
                states = draw(grid, sc, n, settings.seed, split)
                path = out / "scenarios" / f"{sc.name}-{split}.npz"
                save_npz(path, states.arrays())
                hashes[path.name] = sha256_file(path)
                m = {"scenario": sc.name, "split": split, "states": n, "sha256": hashes[path.name],
                     "tisa_oracle": float(tisa(grid.task_aisle, n_aisles, states.oracle, states.dest).mean()),
                     "tisa_std": float(tisa(grid.task_aisle, n_aisles, states.std, states.dest).mean()),
                     "oracle_equals_std": float((states.oracle == states.std).mean())}
                log.log("/dataset", {"stage": "scenarios", "metrics": m}, "pipeline.Metrics")
                print(f"scenarios {grid.name} {sc.name} (V={sc.vehicles}, P={sc.pending}) {split}: {n} states, "
                      f"TISA oracle {m['tisa_oracle']:.3f} / STD {m['tisa_std']:.3f}, sha256 {hashes[path.name][:12]}")
            rgb = samples_png(grid, frame, states, out / "scenarios" / f"{sc.name}-samples.png",
                              f"{grid.name} {sc.name}: {sc.vehicles} vehicles, {sc.pending} pending")
            log.image(f"/samples/{sc.name}", rgb)
        log.metrics({"datasets": hashes, "input_shape": [5, *frame.shape]})
    return hashes
