"""Fan-out row (`layouts_fanout`): `python -m pipeline layouts` over three small synthetic layouts, one after
the other in this process (`--ray off`, the baseline) and as tasks on a local Ray (`--ray auto`, Ray's
start-up counted in), each from empty artifacts; the ratio of the wall times, and whether both runs give the
same table (result and accuracy per layout: the trainings run on one thread, so they are bit-identical).
"""
from __future__ import annotations

import contextlib
import io
import shutil
import tempfile
import time
from pathlib import Path

from .common import Bench, show

# Three small floors with a short floor-preset training each (about a minute apiece on the project's 2 cores).
TRAIN = ("train: {preset: floor, pretrained: 'off', floor_batch_size: 64, pending_mix: [3, 5, 10], "
         "fleet_mix: [2, 4, 6], floor_epochs: %d, holdout: 1000, threads: 1, threads_from_load: false}\n")


def small_layouts(root: Path, epochs: int) -> list[Path]:
    from ... import synth
    out = []
    for k in range(3):                                   # the same tiny floor, three seeds of its training
        layout = root / f"small_{k}"
        synth.write(layout, synth.PRESETS["tiny"])
        (layout / "layout.yaml").write_text((layout / "layout.yaml").read_text() + f"seed: {k + 1}\n" + (TRAIN % epochs)
                                            + "gate: {eval_states: 5000}\n")
        out.append(layout)
    return out


def table(fn) -> tuple[float, str]:
    """(wall seconds, the printed table without its time column) of fn()."""
    buf = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(buf):
        fn()
    wall = time.perf_counter() - t0
    rows = []
    for line in buf.getvalue().splitlines():
        if line.startswith("| small_"):
            layout, result, _seconds, accuracy = line.strip("|").split("|")
            rows.append(f"{layout}|{result}|{accuracy}")
    return wall, "\n".join(rows)


def layouts_fanout(b: Bench, figures: dict) -> dict:
    from ...onboard import run_many
    epochs = 2 if b.quick else 8
    with tempfile.TemporaryDirectory() as tmp:
        layouts = small_layouts(Path(tmp), epochs)
        serial_s, serial = table(lambda: run_many(layouts, Path(tmp) / "off", "off"))
        shutil.rmtree(Path(tmp) / "off", ignore_errors=True)
        ray_s, on_ray = table(lambda: run_many(layouts, Path(tmp) / "on", "auto"))
    same = serial == on_ray
    show("layouts x3 on Ray (local)", f"{ray_s:.1f} s", f"in turn {serial_s:.1f} s", serial_s / ray_s,
         f"{epochs} floor epochs each; tables {'identical' if same else 'DIFFER'}")
    return {"serial_s": serial_s, "ray_s": ray_s, "speedup": serial_s / ray_s, "identical": same}
