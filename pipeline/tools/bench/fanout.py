"""Fan-out rows, each one after the other in this process (`--ray off`, the baseline) against tasks on a local
Ray (`--ray auto`, Ray's start-up counted in), from the same artifacts, with the ratio of the wall times and
whether both give the same results:
- `layouts_fanout`: `python -m pipeline layouts` over three small synthetic layouts from empty artifacts (--quick:
  one, a smoke run of both ways) (the table's result and
  accuracy per layout: the trainings run on one thread, so they are bit-identical);
- `compare_fanout`: `simulate --compare` on the Nav2 warehouse (../shared/maps), 10 seeds of std, oracle,
  random and, when artifacts/nav2_warehouse/promoted holds one, the promoted model (the bench trains none),
  from no finished shifts (every summary but its wall seconds).
"""
from __future__ import annotations

import contextlib
import io
import shutil
import tempfile
import time
from pathlib import Path

from ...artifacts import paths
from .common import ROOT, Bench, show

# Three small floors with a short floor-preset training each (about a minute apiece on the project's 2 cores;
# --quick, the tests' smoke run, one floor of a few seconds: one scenario of 640 training and 200 test states,
# one epoch, 200 held-out and 200 gate states).
TRAIN = ("train: {preset: floor, pretrained: 'off', floor_batch_size: 64, pending_mix: [3, 5, 10], "
         "fleet_mix: [2, 4, 6], floor_epochs: %d, holdout: %d, threads: 1, threads_from_load: false}\n")
QUICK_SCENARIOS = "scenarios:\n  - {name: s1, vehicles: 4, pending: 3, train: 640, test: 200}\n"


def small_layouts(root: Path, quick: bool) -> list[Path]:
    from ... import synth
    epochs, holdout, tests, count = (1, 200, 200, 1) if quick else (8, 1000, 5000, 3)
    out = []
    for k in range(count):                               # the same tiny floor, a seed of its training each
        layout = root / f"small_{k}"
        synth.write(layout, synth.PRESETS["tiny"])
        (layout / "layout.yaml").write_text((layout / "layout.yaml").read_text() + f"seed: {k + 1}\n"
                                            + (QUICK_SCENARIOS if quick else "")
                                            + TRAIN % (epochs, holdout) + f"gate: {{eval_states: {tests}}}\n")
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
    with tempfile.TemporaryDirectory() as tmp:
        layouts = small_layouts(Path(tmp), b.quick)
        serial_s, serial = table(lambda: run_many(layouts, Path(tmp) / "off", "off"))
        shutil.rmtree(Path(tmp) / "off", ignore_errors=True)
        ray_s, on_ray = table(lambda: run_many(layouts, Path(tmp) / "on", "auto"))
    same = serial == on_ray
    show(f"layouts x{len(layouts)} on Ray (local)", f"{ray_s:.1f} s", f"in turn {serial_s:.1f} s", serial_s / ray_s,
         f"{1 if b.quick else 8} floor epochs each; tables {'identical' if same else 'DIFFER'}")
    return {"serial_s": serial_s, "ray_s": ray_s, "speedup": serial_s / ray_s, "identical": same}


def compare_fanout(b: Bench, figures: dict) -> dict:
    from ...artifacts.policy import ensure_derived
    from ...config import load_settings
    from ...sim.run import compare
    from ..real_layouts import assemble
    from .common import NAV2
    if not NAV2.is_file():
        show("compare x10 seeds on Ray (local)", "skipped", "", None, f"{NAV2} not found")
        return {}
    seeds, hours = (2, 0.25) if b.quick else (10, 8.0)
    with tempfile.TemporaryDirectory() as tmp:
        layout = assemble("nav2_warehouse", NAV2.parents[1], Path(tmp))
        art = Path(tmp) / "art"
        (art / layout.name).mkdir(parents=True)
        ensure_derived(layout, art / layout.name, load_settings(layout))      # what ingest and segment write
        promoted = paths.promoted_dir(ROOT / "artifacts" / layout.name)
        if paths.card_json(promoted).is_file():             # `make layout LAYOUT=build/layouts/nav2_warehouse`'s
            shutil.copytree(promoted, paths.promoted_dir(art / layout.name))
        results, walls = {}, {}
        for ray in ("off", "auto"):
            shutil.rmtree(paths.sim_dir(art / layout.name), ignore_errors=True)      # no shift taken from the other run
            t0 = time.perf_counter()
            with contextlib.redirect_stdout(io.StringIO()):
                runs = compare(layout, art, {"simulate": {"seeds": seeds, "hours": hours}}, ray=ray)
            walls[ray] = time.perf_counter() - t0
            results[ray] = {name: [{k: v for k, v in r.items() if k != "wall_s"} for r in rs] for name, rs in runs.items()}
    same = results["off"] == results["auto"]
    shifts = sum(len(rs) for rs in results["off"].values())
    show(f"compare x{seeds} seeds on Ray (local)", f"{walls['auto']:.1f} s", f"in turn {walls['off']:.1f} s",
         walls["off"] / walls["auto"], f"Nav2, {shifts} shifts of {hours:g} h; summaries {'identical' if same else 'DIFFER'}")
    return {"serial_s": walls["off"], "ray_s": walls["auto"], "speedup": walls["off"] / walls["auto"], "shifts": shifts,
            "identical": same}
