"""What every row of the bench shares: the paths and sizes, the timer, the Bench a row reads, the table's
line, and the floors the per-floor rows run on (paper_two_aisle, the annotated real maps, the synthetic
size classes). Reads nothing itself; floor_layouts ingests ../shared/maps and the synthetic floors in a
temporary folder when a row first asks for them.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...config import Settings, load_settings
from ...core.grid import Layout, build_layout
from ...core.states import Frame

ROOT = Path(__file__).resolve().parents[3]
PAPER = ROOT / "layouts" / "paper_two_aisle"
NAV2 = ROOT.parent / "shared" / "maps" / "nav2_warehouse" / "warehouse.yaml"
SEED = 0
# Batch sizes: (full run, --quick).
SIZES = {"label": (1_000_000, 20_000), "naive": (300, 30), "render": (100_000, 5_000),
         "loop": (2_000, 200), "paper_divisor": (1, 10)}
GOALS = {"label_per_s": 1_000_000, "render_per_s": 100_000}   # states per second, from the issue


def best_of(fn, repeat: int = 3):
    """(seconds of the fastest call, result of the last call)."""
    best = math.inf
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


@dataclass
class Bench:
    quick: bool
    settings: Settings
    grid: Layout
    frame: Frame
    repeat: int = 3
    scale: tuple[str, ...] = ("S",)        # synthetic size classes (pipeline/synth.py presets) in the floor rows
    floors: list | None = None             # (name, grid, settings) of every floor, built once (floor_layouts)
    aoti: bool = False                     # the inference rows add torch.export + AOTInductor (compiles C++: a minute)

    def size(self, key: str) -> int:
        return SIZES[key][self.quick]

    @property
    def scenario(self):
        """The paper scenario with the most pending tasks: the costlier one to label and render."""
        return max(self.settings.scenarios, key=lambda s: s.pending)


ROW = "{:<34} {:>16}  {:<32} {:>6}  {}"


def show(what: str, measured: str, baseline: str = "", ratio: float | None = None, note: str = "") -> None:
    r = "" if ratio is None else f"x{ratio:,.0f}" if ratio >= 100 else f"x{ratio:.1f}"
    print(ROW.format(what, measured, baseline, r, note).rstrip())


def rate(n: int, seconds: float) -> str:
    return f"{n / seconds:,.0f} /s"


def floor_layouts(b: Bench) -> list[tuple[str, Layout, Settings]]:
    """paper_two_aisle, then the annotated real maps (bigger floors) when ../shared/maps is here, each
    with its own settings (the model as `make layout` would train it there)."""
    import tempfile

    from .. import real_layouts as real
    if b.floors is not None:
        return b.floors
    out = [("paper_two_aisle", b.grid, b.settings)]
    b.floors = out
    maps = ROOT.parent / "shared" / "maps"
    if b.quick or not maps.is_dir():
        return out
    with tempfile.TemporaryDirectory() as tmp:
        for name in real.MAPS:
            folder = real.assemble(name, maps, Path(tmp))
            settings = load_settings(folder)
            out.append((name, build_layout(folder, settings)[0], settings))
        out += synth_layouts(Path(tmp), b.scale)
    return out


def layout_config(grid: Layout, settings: Settings, frame: Frame):
    """The network config `make layout` trains on this floor with this repository's artifacts/ (artifacts/start.py's
    start_config: the pretrained floor model's, path input included, where a run starts from artifacts/pretrained/;
    the layout's own settings' otherwise), so that the decision rows time the network a user gets."""
    from ...artifacts.start import start_config
    return start_config(settings.train, grid, frame, ROOT / "artifacts" / grid.name, None, False)[0]


def synth_layouts(tmp: Path, classes: tuple[str, ...]) -> list[tuple[str, Layout, Settings]]:
    """The synthetic floors of issue 11's size classes (pipeline/synth.py presets), ingested in memory."""
    from ...synth import from_flags, write
    out = []
    for name in classes:
        folder = tmp / f"synth_{name}"
        write(folder, from_flags(name, {}))                # an unknown class: a LayoutError naming the presets
        settings = load_settings(folder)
        out.append((f"synth_{name}", build_layout(folder, settings)[0], settings))
    return out


def medians_ms(fns: dict, n: int, rounds: int = 5) -> dict:
    """Median milliseconds of each function over n calls: `rounds` rounds, each running every function
    n / rounds times in a row (warm, as a dispatcher deciding state after state), so that a burst of load
    on the shared machine falls on every row of a comparison rather than on one."""
    times = {k: [] for k in fns}
    for fn in fns.values():
        fn()                                                    # first call: builds and warms up
    for _ in range(rounds):
        for k, fn in fns.items():
            for _ in range(max(1, n // rounds)):
                t = time.perf_counter()
                fn()
                times[k].append(time.perf_counter() - t)
    return {k: 1000 * float(np.median(v)) for k, v in times.items()}
