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

from pathlib import Path

import numpy as np

from ..artifacts import paths
from ..artifacts.begin import begin
from ..artifacts.figures import save_png
from ..artifacts.lock import layout_lock
from ..artifacts.npz import load_layout_of, save_npz
from ..audit import sha256_file
from ..config import LayoutError
from ..core.grid import Layout
from ..core.oracle import tisa
from ..core.states import Frame, States, draw, frame_of, render, to_rgb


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
    return save_png(fig, path)


# ---------------------------------------------------------------- stage

def run(layout_dir, artifacts_root=None, overrides: dict | None = None) -> dict:
    """Draw, label and save the train and test states of every scenario; returns their SHA-256 by file."""
    settings, out, log = begin("scenarios", Path(layout_dir), Path(artifacts_root or "artifacts"), overrides)
    hashes = {}
    with log, layout_lock(out, "scenarios"):
        grid = load_layout_of(out, log)
        need = max(s.pending + s.others for s in settings.scenarios)
        if len(grid.task_ids) < need:
            raise LayoutError(f"{Path(layout_dir) / 'tasks.yaml'}: {len(grid.task_ids)} task slots; expected at "
                              f"least {need}, the distinct slots one state needs (pending + other vehicles' "
                              f"destinations)")
        frame = frame_of(grid)
        paths.scenarios_dir(out).mkdir(parents=True, exist_ok=True)
        n_aisles = len(grid.aisle_names)
        for sc in settings.scenarios:
            for split, n in (("train", sc.train), ("test", sc.test)):
                states = draw(grid, sc, n, settings.seed, split, progress=f"  {sc.name} {split}")
                path = paths.dataset(out, sc.name, split)
                save_npz(path, states.arrays())
                hashes[path.name] = sha256_file(path)
                m = {"scenario": sc.name, "split": split, "states": n, "sha256": hashes[path.name],
                     "tisa_oracle": float(tisa(grid.task_aisle, n_aisles, states.oracle, states.dest).mean()),
                     "tisa_std": float(tisa(grid.task_aisle, n_aisles, states.std, states.dest).mean()),
                     "oracle_equals_std": float((states.oracle == states.std).mean())}
                log.log("/dataset", {"stage": "scenarios", "metrics": m}, "pipeline.Metrics")
                print(f"scenarios {grid.name} {sc.name} (V={sc.vehicles}, P={sc.pending}) {split}: {n} states, "
                      f"TISA oracle {m['tisa_oracle']:.3f} / STD {m['tisa_std']:.3f}, sha256 {hashes[path.name][:12]}")
            rgb = samples_png(grid, frame, states, paths.samples_png(out, sc.name),
                              f"{grid.name} {sc.name}: {sc.vehicles} vehicles, {sc.pending} pending")
            log.image(f"/samples/{sc.name}", rgb)
        log.metrics({"datasets": hashes, "input_shape": [5, *frame.shape]})
    return hashes
