"""Bench: speed figures of the data path, each against a plain baseline measured in the same run.

Reads:  layouts/paper_two_aisle/, ../shared/maps/ (optional), artifacts/paper_two_aisle/promoted/ (optional:
        the inference and simulation rows time the committed model when it is there)
Writes: nothing; prints a table and returns the figures.

Rows: labelling (vectorised oracle + STD vs one Dijkstra per state and the plain rule), rendering
(batched vs a per-state loop), ingest (the 1006x1674 Nav2 warehouse map vs paper_two_aisle) and the
paper's datasets (32,000 + 50,000 states per scenario, drawn, labelled and rendered), one decision
by the model per floor (decisions) and per way of running the network against the path it replaced
(inference: ONNX Runtime, eager, channels_last, AOTInductor with --aoti), and the peak memory of each
stage, each in its own child process (stage_memory). Times are the
best of `repeat` calls of time.perf_counter; ratios are printed, never asserted. A later row (a
model's decisions per second, say) is a function `row(bench, figures) -> dict` appended to ROWS.
`bench --serve` runs only the load test of the HTTP service (serve_load): the server in a subprocess,
concurrent clients at a target rate, p50/p99 latency, errors, and decisions logged against answered.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.sparse.csgraph import dijkstra

from ...config import Settings, load_settings
from ...core.grid import AREA, Layout, build_layout, move_graph, planning_grid
from ...core.mapio import load_map
from ...core.oracle import naive_oracle, oracle_choice, std_choice
from ...core.states import Frame, frame_of, render, sample_states, split_rng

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


def label_batch(grid: Layout, vehicle, pending, dest):
    """(oracle, std) slots of a batch: array indexing into the precomputed distance table."""
    return (oracle_choice(grid.dist, grid.task_aisle, len(grid.aisle_names), vehicle, pending, dest),
            std_choice(grid.dist, vehicle, pending))


def naive_labels(graph, grid: Layout, vehicle, pending, dest) -> np.ndarray:
    """(N,) oracle slots the naive way: one Dijkstra from the vehicle's cell per state, then the plain rule."""
    out = np.empty(len(vehicle), np.int64)
    for i in range(len(vehicle)):
        d = dijkstra(graph, directed=False, indices=vehicle[i])   # (H*W,) metres from the vehicle
        out[i] = naive_oracle(lambda cell, slot, d=d: d[grid.pick[slot]], grid.task_aisle,
                              vehicle[i], pending[i], dest[i])
    return out


def render_loop(frame: Frame, vehicle, pending, dest) -> np.ndarray:
    """(N, 5, h, w) uint8, the same as render(), one state at a time into a zero array."""
    h, w = frame.shape
    out = np.empty((len(vehicle), 5, h, w), np.uint8)
    for i in range(len(vehicle)):
        x = np.zeros((5, h * w), np.uint8)
        x[0, frame.crop_of_cell[vehicle[i]]] = 1
        x[1, frame.pick[pending[i]]] = 1
        x[2, frame.pick[dest[i]]] = 1
        x[3:] = frame.base.reshape(2, h * w)
        out[i] = x.reshape(5, h, w)
    return out


def ingest_seconds(yaml_path: Path, cell_size: float, radius: float, sources: int, repeat: int) -> dict:
    """Seconds to read a map, build its planning grid, and path-search from `sources` random drivable cells."""
    t_load, occ = best_of(lambda: load_map(yaml_path), repeat)
    t_grid, drivable = best_of(lambda: planning_grid(occ, cell_size, radius), repeat)
    cells = np.flatnonzero(drivable)
    src = np.random.default_rng(SEED).choice(cells, min(sources, len(cells)), replace=False)
    t_paths, _ = best_of(lambda: dijkstra(move_graph(drivable, cell_size), directed=False, indices=src), repeat)
    return {"load_s": t_load, "grid_s": t_grid, "paths_s": t_paths, "total_s": t_load + t_grid + t_paths,
            "pixels": occ.shape, "cells": drivable.shape, "sources": len(src)}


# ---------------------------------------------------------------- rows

@dataclass
class Bench:
    quick: bool
    settings: Settings
    grid: Layout
    frame: Frame
    repeat: int = 3
    scale: tuple[str, ...] = ("S",)        # synthetic size classes (pipeline/synth.py presets) in the floor rows
    floors: list | None = None             # (name, grid, settings) of every floor, built once (_layouts)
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


def labelling(b: Bench, figures: dict) -> dict:
    sc = b.scenario
    n, k = b.size("label"), b.size("naive")
    t_sample, (v, p, d) = best_of(lambda: sample_states(b.grid, sc, n, np.random.default_rng(SEED)), b.repeat)
    t_label, (oracle, _) = best_of(lambda: label_batch(b.grid, v, p, d), b.repeat)
    graph = move_graph(b.grid.cells == AREA, b.grid.cell_size)   # built once, as a layout property
    t_naive, naive = best_of(lambda: naive_labels(graph, b.grid, v[:k], p[:k], d[:k]), b.repeat)
    agree = bool(np.array_equal(naive, oracle[:k]))
    f = {"states": n, "sample_per_s": n / t_sample, "label_per_s": n / t_label,
         "naive_states": k, "naive_per_s": k / t_naive, "agree": agree}
    f["speedup"] = f["label_per_s"] / f["naive_per_s"]
    show(f"sample states (V={sc.vehicles}, P={sc.pending})", rate(n, t_sample), note=f"{n:,} states in {t_sample:.2f} s")
    show("label oracle+STD, vectorised", rate(n, t_label), f"Dijkstra/state {rate(k, t_naive)}", f["speedup"],
         f"goal {GOALS['label_per_s']:,}/s: x{f['label_per_s'] / GOALS['label_per_s']:.1f}")
    show("  naive vs vectorised oracle", f"agree: {'yes' if agree else 'no'}", note=f"on {k} states")
    return f


def rendering(b: Bench, figures: dict) -> dict:
    sc = b.scenario
    n, k = b.size("render"), b.size("loop")
    v, p, d = sample_states(b.grid, sc, n, np.random.default_rng(SEED))
    t_batch, x = best_of(lambda: render(b.frame, v, p, d), b.repeat)
    t_loop, y = best_of(lambda: render_loop(b.frame, v[:k], p[:k], d[:k]), b.repeat)
    f = {"states": n, "render_per_s": n / t_batch, "loop_states": k, "loop_per_s": k / t_loop,
         "agree": bool(np.array_equal(x[:k], y))}
    f["speedup"] = f["render_per_s"] / f["loop_per_s"]
    show(f"render {tuple(x.shape[1:])} uint8, batched", rate(n, t_batch), f"per-state loop {rate(k, t_loop)}",
         f["speedup"], f"goal {GOALS['render_per_s']:,}/s: x{f['render_per_s'] / GOALS['render_per_s']:.1f}; "
         f"same pixels: {'yes' if f['agree'] else 'no'}")
    return f


def ingest(b: Bench, figures: dict) -> dict:
    s = b.settings
    paper = ingest_seconds(PAPER / "map.yaml", s.cell_size, s.vehicle_radius, 100, b.repeat)
    base = f"paper_two_aisle {paper['total_s']:.3f} s ({s.cell_size} m)"
    if not NAV2.is_file():
        show("ingest nav2_warehouse", "skipped", base, note=f"{NAV2} not found")
        return {"paper": paper, "nav2": None}
    nav2 = ingest_seconds(NAV2, 0.5, 0.4, 100, b.repeat)
    (hp, wp), (hc, wc) = nav2["pixels"], nav2["cells"]
    show(f"ingest nav2_warehouse {wp}x{hp} px", f"{nav2['total_s']:.3f} s", base,
         nav2["total_s"] / paper["total_s"], f"load {nav2['load_s']:.3f} + grid {nav2['grid_s']:.3f} + "
         f"{nav2['sources']} Dijkstra {nav2['paths_s']:.3f} s; grid {wc}x{hc} cells of 0.5 m")
    return {"paper": paper, "nav2": nav2}


def paper_datasets(b: Bench, figures: dict) -> dict:
    """The paper's train + test states per scenario; baseline: the naive rates of the rows above."""
    naive_per_state = 1 / figures["labelling"]["naive_per_s"] + 1 / figures["rendering"]["loop_per_s"]
    f = {}
    for sc in b.settings.scenarios:
        sizes = {"train": sc.train // b.size("paper_divisor"), "test": sc.test // b.size("paper_divisor")}
        t = {"states": sum(sizes.values()), "sample_s": 0.0, "label_s": 0.0, "render_s": 0.0}
        for split, n in sizes.items():
            ts, (v, p, d) = best_of(lambda: sample_states(b.grid, sc, n, split_rng(b.settings.seed, sc, split)),
                                    b.repeat)
            t["sample_s"] += ts
            t["label_s"] += best_of(lambda: label_batch(b.grid, v, p, d), b.repeat)[0]
            t["render_s"] += best_of(lambda: render(b.frame, v, p, d), b.repeat)[0]
        t["total_s"] = t["sample_s"] + t["label_s"] + t["render_s"]
        naive = t["sample_s"] + t["states"] * naive_per_state
        show(f"{sc.name} (P={sc.pending}) {sizes['train']:,} + {sizes['test']:,} states", f"{t['total_s']:.3f} s",
             f"naive est. {naive:.1f} s", naive / t["total_s"],
             f"draw {t['sample_s']:.3f} + label {t['label_s']:.3f} + render {t['render_s']:.3f} s")
        f[sc.name] = t
    return f


def _layouts(b: Bench) -> list[tuple[str, Layout, Settings]]:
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


def synth_layouts(tmp: Path, classes: tuple[str, ...]) -> list[tuple[str, Layout, Settings]]:
    """The synthetic floors of issue 11's size classes (pipeline/synth.py presets), ingested in memory."""
    from ..synth import from_flags, write
    out = []
    for name in classes:
        folder = tmp / f"synth_{name}"
        write(folder, from_flags(name, {}))                # an unknown class: a LayoutError naming the presets
        settings = load_settings(folder)
        out.append((f"synth_{name}", build_layout(folder, settings)[0], settings))
    return out


def decisions(b: Bench, figures: dict) -> dict:
    """One dispatch decision on one core, model (dispatch's path: render, the network through ONNX Runtime,
    best pending slot) vs the oracle, as the floor grows; beside it the same decision on the path it
    replaced (todays_path) and on the eager network. Each floor's model is built as its settings train it
    (`train.stride` auto: larger blocks on a larger floor)."""
    import torch
    from ...core.learn import model_config
    from ...core.model import build, region_inputs
    from ...core.policy import ModelPolicy, Requests
    from ...core.segmentation import segment
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    f = {}
    try:
        for name, grid, settings in _layouts(b):
            frame = frame_of(grid)
            seg = segment(grid, settings.max_aisle_width)
            cfg = model_config(settings.train, frame.shape, len(grid.task_ids))
            net = build(cfg, frame, *region_inputs(seg.regions, frame, grid.task_aisle)).eval()
            graph = move_graph(grid.cells == AREA, grid.cell_size)
            rows = {}
            for p in (3,) if b.quick else (3, 5, 10, 20):
                sc = type(b.scenario)(f"p{p}", 4, p, 1, 1)
                v, pend, d = sample_states(grid, sc, 64, np.random.default_rng(SEED))

                policy = ModelPolicy({p: net}, frame)          # dispatch's path: one state at a time, ONNX Runtime
                before = ModelPolicy({p: net}, frame)          # the same, on the path it replaced (todays_path)
                if cfg.preset != "floor":
                    before.for_one[p] = todays_path(net, torch.from_numpy(render(frame, v[:1], pend[:1], d[:1])).float())

                def model_once(i=[0], policy=policy):
                    i[0] = (i[0] + 1) % 64
                    j = slice(i[0], i[0] + 1)
                    req = Requests(v[j], pend[j], np.array([p]), np.zeros((1, len(grid.aisle_names)), np.int64),
                                   [list(d[i[0]])])
                    return int(policy.choose(grid, req)[0])

                def today_once(i=[0]):
                    return model_once(i, before)

                def eager_once(i=[0]):                         # the same network, eager
                    i[0] = (i[0] + 1) % 64
                    x = torch.from_numpy(render(frame, v[i[0]:i[0] + 1], pend[i[0]:i[0] + 1], d[i[0]:i[0] + 1])).float()
                    with torch.inference_mode():
                        scores = net(x)[0, torch.from_numpy(pend[i[0]])]
                    return int(pend[i[0]][int(scores.argmax())])

                def oracle_once(i=[0]):
                    i[0] = (i[0] + 1) % 64
                    return label_batch(grid, v[i[0]:i[0] + 1], pend[i[0]:i[0] + 1], d[i[0]:i[0] + 1])

                def naive_once(i=[0]):
                    i[0] = (i[0] + 1) % 64
                    return naive_labels(graph, grid, v[i[0]:i[0] + 1], pend[i[0]:i[0] + 1], d[i[0]:i[0] + 1])

                rows[p] = _medians_ms({"model_ms": model_once, "today_ms": today_once, "eager_ms": eager_once,
                                       "oracle_ms": oracle_once, "naive_ms": naive_once}, 5 if b.quick else 300)
            h, w = frame.shape
            f[name] = {**rows, "stride": cfg.stride}
            for p, r in rows.items():
                show(f"decide {name[:14]} {w}x{h}{f'/{cfg.stride}' if cfg.stride > 1 else ''}, P={p}",
                     f"{r['model_ms']:.2f} ms",
                     f"oracle {r['oracle_ms']:.3f} ms, search {r['naive_ms']:.2f} ms",
                     r["model_ms"] / r["oracle_ms"],
                     f"before {r['today_ms']:.2f} ms (x{r['today_ms'] / r['model_ms']:.1f}), eager {r['eager_ms']:.2f} ms"
                     + ("; model median, 1 core; goal <= 2 ms" if p == 3 else ""))
    finally:
        torch.set_num_threads(threads)
    return f


def todays_path(net, example):
    """The single-state network as dispatch ran it up to 22cec89, kept only as the baseline of the
    decide rows: torch.jit.trace + optimize_for_inference (deprecated in torch 2.13) of the network
    whose dilated highway convs called the private torch.ops.aten.mkldnn_convolution. The trace records
    the ops that ran, so the convs are swapped for that op while it traces, and only then."""
    import torch
    import torch.nn.functional as F

    from ...core.model import HighwayConv

    def forward(self, x):
        m = self.ht
        out = (torch.ops.aten.mkldnn_convolution(x, m.weight, m.bias, m.padding, m.stride, m.dilation, m.groups)
               if m.dilation != (1, 1) else m(x))
        h, t = out.split(self.channels, 1)
        return torch.lerp(x, F.relu(h), torch.sigmoid(t))
    plain = HighwayConv.forward
    HighwayConv.forward = forward
    try:
        net.eval()
        with torch.no_grad():
            frozen = torch.jit.optimize_for_inference(torch.jit.trace(net, example))
            assert torch.allclose(frozen(example), net(example), rtol=1e-4, atol=1e-4)
    finally:
        HighwayConv.forward = plain
    return frozen


def aoti_compiled(net, example):
    """`net` for inputs of example's shape through torch.export and AOTInductor: C++ compiled into a
    package in a temporary folder, loaded back (a candidate of the inference rows, `bench --aoti`)."""
    import tempfile

    import torch
    with tempfile.TemporaryDirectory() as tmp:
        program = torch.export.export(net.eval(), (example,))
        path = torch._inductor.aoti_compile_and_package(program, package_path=str(Path(tmp) / "net.pt2"))
        compiled = torch._inductor.aoti_load_package(path)

    def run(x):
        with torch.inference_mode():
            return compiled(x)
    return run


def inference(b: Bench, figures: dict) -> dict:
    """One decision, batch 1, 1 thread, dispatch's whole path (render, network, best pending slot), for
    each way of running the network, against today's (todays_path) in the same run: paper_two_aisle's
    promoted fast model (artifacts/, skipped when absent) and an untrained floor-preset model of the same
    floor (timing only). Median over `n` decisions in five interleaved rounds (_medians_ms). The scores
    of every candidate are checked against the eager network's on the states timed."""
    import copy
    import dataclasses

    import torch

    from ...artifacts import OnnxCache, load_model
    from ...core.learn import build_net, model_config
    from ...core.policy import ModelPolicy, Requests
    from ...core.runtime import for_one
    from ...core.segmentation import segment
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    n = 10 if b.quick else 1000
    grid, frame = b.grid, b.frame
    regions = segment(grid, b.settings.max_aisle_width).regions
    sc = b.scenario
    v, pend, d = sample_states(grid, sc, 64, np.random.default_rng(SEED))
    xs = [torch.from_numpy(render(frame, v[i:i + 1], pend[i:i + 1], d[i:i + 1])).float() for i in range(64)]
    models = []
    promoted = ROOT / "artifacts" / grid.name / "promoted" / f"model-{sc.name}.pt"
    if promoted.is_file():
        models.append(("fast", load_model(promoted, grid, regions, frame)[0]))
    else:
        show("decide promoted fast model", "skipped", note=f"{promoted} not found")
    floor_cfg = model_config(dataclasses.replace(b.settings.train, preset="floor"), frame.shape, len(grid.task_ids))
    torch.manual_seed(SEED)
    models.append(("floor", build_net(grid, regions, frame, floor_cfg).eval()))
    f = {}
    try:
        for name, net in models:
            floor = hasattr(net, "score_marks")
            ways = {"onnxruntime" if not floor else "eager": for_one(net, xs[0], OnnxCache())}
            if not floor:
                ways["today (jit)"] = todays_path(net, xs[0])
                last = copy.deepcopy(net).to(memory_format=torch.channels_last)
                ways["eager"] = net
                ways["eager chlast"] = lambda x, last=last: last(x.contiguous(memory_format=torch.channels_last))
                if b.aoti:
                    ways["aotinductor"] = aoti_compiled(net, xs[0])
            else:
                ways["today (eager)"] = net                # the floor preset ran eager, and still does
            with torch.inference_mode():
                want = [net(x) for x in xs]
                for way, fn in ways.items():
                    worst = max(float((fn(x) - w).abs().max() / w.abs().max()) for x, w in zip(xs, want))
                    assert worst < 1e-4, f"{name}, {way}: scores off by {worst:.1e} of their range"

            def once(fn, i=None):
                i = i if i is not None else [0]
                policy = ModelPolicy({sc.pending: net}, frame)
                policy.for_one[sc.pending] = fn

                def run():
                    i[0] = (i[0] + 1) % 64
                    j = slice(i[0], i[0] + 1)
                    req = Requests(v[j], pend[j], np.array([sc.pending]), np.zeros((1, len(grid.aisle_names)), np.int64),
                                   [list(d[i[0]])])
                    return int(policy.choose(grid, req)[0])
                return run
            ms = _medians_ms({way: once(fn) for way, fn in ways.items()}, n)
            today = ms[next(k for k in ms if k.startswith("today"))]
            h, w = frame.shape
            for way, t in ms.items():
                show(f"decide {name} {w}x{h}, {way}", f"{t:.3f} ms", f"today's path {today:.3f} ms", today / t,
                     f"{'promoted' if not floor else 'untrained'}, P={sc.pending}, batch 1, 1 thread, median of {n}; "
                     f"ratio: today / this" + ("; the decision path" if way == next(iter(ms)) else ""))
            f[name] = {"preset": "floor" if floor else "fast", "ms": ms, "today_ms": today, "n": n}
    finally:
        torch.set_num_threads(threads)
    return f


def training(b: Bench, figures: dict) -> dict:
    """Training cost per state on each floor (forward, backward and step at the preset's batch size, as
    the train stage runs it), against paper_two_aisle's in the same run; and the network's parameters."""
    import torch
    from ...core.learn import batch_loss, batch_size, batchable, build_net, distance_weight, model_config
    from ...core.model import n_params
    from ...core.segmentation import segment
    f = {}
    base = None
    for name, grid, settings in _layouts(b):
        frame = frame_of(grid)
        cfg = model_config(settings.train, frame.shape, len(grid.task_ids))
        torch.manual_seed(0)
        net = build_net(grid, segment(grid, settings.max_aisle_width).regions, frame, cfg)
        batch = batch_size(settings.train, cfg.preset)
        sc = max(settings.scenarios, key=lambda s: s.pending)
        data = batchable(frame, label_states(grid, sc, batch * 3), grid,
                         grid.dist.largest() if cfg.distance_head else None)   # the head's targets, as train's
        aux = distance_weight(net, settings.train, data)
        opt = torch.optim.AdamW(net.parameters(), lr=1e-3)

        def step(i):
            idx = torch.arange(i * batch, (i + 1) * batch)
            loss = batch_loss(net, data, idx, cfg.preset, settings.train, aux)[0]
            opt.zero_grad()
            loss.backward()
            opt.step()
        step(0)                                                  # warm-up
        t0 = time.perf_counter()
        for i in (1, 2):
            step(i)
        per_state = (time.perf_counter() - t0) / (2 * batch) * 1000
        base = base or per_state
        f[name] = {"ms_per_state": per_state, "params": n_params(net), "preset": cfg.preset, "batch": batch}
        h, w = frame.shape
        show(f"train {name[:14]} {w}x{h}, {cfg.preset}", f"{per_state:.3f} ms/state",
             f"paper_two_aisle {base:.3f} ms/state", per_state / base,
             f"{n_params(net):,} parameters, {len(grid.task_ids)} slots, batch {batch}")
    return f


MEMORY_STAGES = ("ingest", "segment", "scenarios", "train", "evaluate")
# The bounded budget of the memory rows: one epoch (of the fast and the floor preset both) over 1,280 training
# states per scenario with 1,000 held out, and 10,000 evaluation states; the test sets keep their size.
MEMORY_BUDGET = {"scenarios": [{"train": 1280}, {"pending": 5, "train": 1280}],
                 "train": {"epochs": 1, "floor_epochs": 1, "holdout": 1000}, "gate": {"eval_states": 10000}}
MEMORY_QUICK = {"scenarios": [{"train": 1280, "test": 1000}, {"pending": 5, "train": 1280, "test": 1000}]}


# Runs argv[2:] as its own child and writes that child's peak RSS (KiB) to argv[1]. A child started from
# this process directly would count this process's memory too: exec records the peak of the memory it
# leaves (the parent's, copied by fork or shared by vfork) as the child's; this launcher's is small.
LAUNCHER = ("import resource, subprocess, sys; code = subprocess.call(sys.argv[2:]); "
            "open(sys.argv[1], 'w').write(str(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)); "
            "sys.exit(code)")


def child_peak(argv: list[str], cwd: Path, log: Path) -> tuple[int, float, float]:
    """(exit code, peak RSS in bytes, wall seconds) of one child process: its own peak (through LAUNCHER),
    not this process's nor its other children's."""
    import subprocess
    import sys
    peak_file = Path(str(log) + ".peak")
    t0 = time.perf_counter()
    with open(log, "wb") as out:
        code = subprocess.call([sys.executable, "-c", LAUNCHER, str(peak_file), *argv], cwd=cwd, stdout=out,
                               stderr=subprocess.STDOUT)
    wall = time.perf_counter() - t0
    return code, int(peak_file.read_text() or 0) * 1024, wall      # ru_maxrss: KiB on Linux


def stage_memory(b: Bench, figures: dict) -> dict:
    """Peak RSS of each stage of `make layout` (ingest, segment, scenarios, train on a bounded budget,
    evaluate), each its own `python -m pipeline STAGE` child process, on paper_two_aisle and the synthetic
    size classes; baseline: paper_two_aisle's same stage, and an interpreter that only imports the
    stages (torch and all), in the same run. --quick: paper_two_aisle's ingest, segment and scenarios only,
    with small datasets."""
    import shutil
    import sys
    import tempfile

    import yaml

    from ...config import merge
    from ..synth import from_flags, write
    f: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        code, idle, _ = child_peak([sys.executable, "-c", "import pipeline.stages.train, pipeline.stages.evaluate"],
                                   ROOT, tmp / "import.log")
        f["import_bytes"] = idle
        show("peak RSS import (no stage)", f"{idle / 1e9:.2f} GB", note="python + numpy + torch + the stages")
        floors = [("paper_two_aisle", None)] + ([] if b.quick else [(f"synth_{c}", c) for c in b.scale])
        base: dict = {}
        for name, preset in floors:
            folder = tmp / name
            if preset is None:
                shutil.copytree(PAPER, folder)
            else:
                write(folder, from_flags(preset, {}))
            over = merge(MEMORY_BUDGET, MEMORY_QUICK) if b.quick else MEMORY_BUDGET
            ly = folder / "layout.yaml"
            ly.write_text(yaml.safe_dump(merge((yaml.safe_load(ly.read_text()) if ly.exists() else None) or {}, over)))
            f[name] = {}
            for stage in MEMORY_STAGES[:3] if b.quick else MEMORY_STAGES:
                argv = [sys.executable, "-m", "pipeline", "--artifacts", str(tmp / "art"), stage, str(folder)]
                code, peak, wall = child_peak(argv, ROOT, tmp / f"{name}-{stage}.log")
                if code != 0:
                    tail = (tmp / f"{name}-{stage}.log").read_text(errors="replace").strip().splitlines()[-1:]
                    show(f"peak RSS {stage} {name[:14]}", "failed", note=f"exit {code}: {' '.join(tail)}")
                    break
                f[name][stage] = {"peak_bytes": peak, "wall_s": wall}
                base.setdefault(stage, peak)
                show(f"peak RSS {stage} {name[:14]}", f"{peak / 1e9:.2f} GB", f"paper_two_aisle {base[stage] / 1e9:.2f} GB",
                     peak / base[stage], f"{wall:.1f} s" + ("; 1 epoch of 1,280 states" if stage == "train" else ""))
    return f


def label_states(grid: Layout, scenario, n: int):
    from ...core.states import label
    return label(grid, *sample_states(grid, scenario, n, np.random.default_rng(SEED)))


def _medians_ms(fns: dict, n: int, rounds: int = 5) -> dict:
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


def shift_seconds(artifacts_root: Path | None = None, repeat: int = 1) -> dict:
    """Seconds per 8-hour shift with 4 vehicles (paper_two_aisle, default settings, seed 0) for the oracle and,
    if a promoted model exists in ARTIFACTS/paper_two_aisle/promoted, the model; needs no artifacts for the
    oracle (ingest and segment run in memory)."""
    import dataclasses

    from ...config import LayoutError
    from ...core.segmentation import segment
    from ...sim.fleet import run_one
    from ...sim.plan import plan_of
    from ...sim.run import load_promoted
    settings = load_settings(PAPER)
    grid = build_layout(PAPER, settings)[0]
    plan = plan_of(grid, segment(grid, settings.max_aisle_width).regions, settings.reach)
    cfg = dataclasses.replace(settings.simulate, hours=8.0, vehicles=4, scene_seconds=0.0)
    out = {}
    art = Path(artifacts_root or ROOT / "artifacts") / "paper_two_aisle"
    policies = [("oracle", None)]
    if (art / "promoted" / "card.json").is_file():
        try:
            from ...artifacts.policy import ensure_derived
            ensure_derived(PAPER, art, settings)      # a fresh clone has the model, not layout.npz / segment.npz
            policies.append(("model", load_promoted(art, plan)))
        except LayoutError as exc:
            out["model_error"] = str(exc)
    for name, model in policies:
        best, summary = math.inf, None
        for _ in range(max(1, repeat)):                                       # best of `repeat` shifts
            summary = run_one(plan, cfg, name, 0, model)
            best = min(best, summary["wall_s"])
        out[f"{name}_s_per_shift"] = best
        out[f"{name}_dispatches"] = summary["dispatches"]
    return out


def simulation(b: Bench, figures: dict) -> dict:
    """An 8-hour shift of 4 vehicles, oracle vs the promoted model (when one is)."""
    f = shift_seconds()
    model = f.get("model_s_per_shift")
    show("simulate 8 h, 4 vehicles, oracle", f"{f['oracle_s_per_shift']:.2f} s",
         f"model {model:.2f} s" if model else "model: none promoted", (model / f["oracle_s_per_shift"]) if model else None,
         f"{f.get('oracle_dispatches', '?')} dispatches; goal oracle <= 10 s, model <= 2x")
    return f


def contract_states(grid: Layout, settings: Settings, n: int, seed: int = SEED) -> list[dict]:
    """n states in DESIGN.md's dispatch contract, alternating the layout's scenarios."""
    out = []
    for i, sc in enumerate(settings.scenarios):
        v, pend, d = sample_states(grid, sc, (n + len(settings.scenarios) - 1 - i) // len(settings.scenarios),
                                   np.random.default_rng(seed + i))
        xy = grid.cell_centres(v)
        ids = grid.task_ids
        out += [{"vehicle": {"x": float(x), "y": float(y)}, "pending": [ids[s] for s in p],
                 "destinations": [ids[s] for s in dd]} for (x, y), p, dd in zip(xy, pend, d)]
    return out[:n]


def _free_port() -> int:
    import socket
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def serve_load(seconds: float = 60.0, rate: float = 200.0, clients: int = 8, bursts: int = 20, batch: int = 32,
               layout: Path = PAPER, promoted: Path | None = None, start_timeout: float = 180.0) -> dict:
    """Load test of `python -m pipeline serve`: a fresh copy of the layout and its promoted model in a
    temporary folder (so the derived artifacts are rebuilt as on a fresh clone, and nothing here is
    written to), the server in a subprocess on a free 127.0.0.1 port, `clients` threads with their own
    httpx client sending one state per request on a fixed schedule totalling `rate` requests/s for
    `seconds` (a late request goes at once, never skipped: the latency includes queueing), then `bursts`
    batches of `batch` states from all clients at once. Then the server is stopped (SIGINT: it closes its
    log) and its decision logs are counted. Latencies are client-side, milliseconds."""
    import shutil
    import signal
    import subprocess
    import sys
    import tempfile
    import threading

    import httpx

    from ...audit import read_log
    promoted = Path(promoted or ROOT / "artifacts" / Path(layout).name / "promoted")
    settings = load_settings(layout)
    grid = build_layout(Path(layout), settings)[0]
    with tempfile.TemporaryDirectory() as tmp:
        lay, art = Path(tmp) / "layouts" / Path(layout).name, Path(tmp) / "artifacts"
        shutil.copytree(layout, lay)
        shutil.copytree(promoted, art / lay.name / "promoted")
        logs, port = Path(tmp) / "logs", _free_port()
        url = f"http://127.0.0.1:{port}"
        server = subprocess.Popen([sys.executable, "-m", "pipeline", "--artifacts", str(art), "serve",
                                   str(lay), "--port", str(port), "--log-dir", str(logs), "--rotate-decisions", "5000"],
                                  cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            t_start = time.perf_counter()
            while True:
                if server.poll() is not None:
                    raise RuntimeError(f"serve exited with {server.returncode}: {server.stderr.read().strip()}")
                try:
                    if httpx.get(url + "/v1/health", timeout=2).status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
                if time.perf_counter() - t_start > start_timeout:
                    raise RuntimeError(f"serve did not answer {url}/v1/health within {start_timeout} s")
                time.sleep(0.2)
            start_s = time.perf_counter() - t_start
            states = contract_states(grid, settings, 1024)
            load_before = os.getloadavg()
            steady = {"lat": [], "errors": 0, "answered": 0}
            burst = {"lat": [], "errors": 0, "answered": 0}
            lock = threading.Lock()

            def record(into, latency, ok, n):
                with lock:
                    into["lat"].append(latency)
                    into["errors"] += 0 if ok else 1
                    into["answered"] += n if ok else 0

            def post(client, into, body, n):
                t = time.perf_counter()
                try:
                    r = client.post(url + "/v1/dispatch", json=body)
                    ok = r.status_code == 200 and (len(r.json()) == n if isinstance(body, list) else "task" in r.json())
                except httpx.HTTPError:
                    ok = False
                record(into, 1000 * (time.perf_counter() - t), ok, n)

            t0 = time.perf_counter() + 0.1
            period = clients / rate                                   # s between one client's requests

            def steady_client(k):
                with httpx.Client(timeout=30) as client:
                    j = 0
                    while True:
                        due = t0 + k / rate + j * period
                        if due - t0 >= seconds:
                            return
                        wait = due - time.perf_counter()
                        if wait > 0:
                            time.sleep(wait)
                        post(client, steady, states[(k + j * clients) % len(states)], 1)
                        j += 1

            def burst_client(k):
                with httpx.Client(timeout=60) as client:
                    for j in range(k, bursts, clients):
                        lo = (j * batch) % len(states)
                        post(client, burst, (states + states)[lo:lo + batch], batch)

            def drive(target) -> float:
                threads = [threading.Thread(target=target, args=(k,)) for k in range(clients)]
                t = time.perf_counter()
                for th in threads:
                    th.start()
                for th in threads:
                    th.join()
                return time.perf_counter() - t
            steady_s = drive(steady_client)
            burst_s = drive(burst_client)
            health = httpx.get(url + "/v1/health", timeout=10).json()
            load_after = os.getloadavg()
        finally:
            server.send_signal(signal.SIGINT)                         # uvicorn shuts down, the log is closed
            try:
                server.wait(timeout=60)
            except subprocess.TimeoutExpired:
                server.kill()
                server.wait()
        logged = complete = files = 0
        for f in sorted(logs.glob("*.mcap")):
            summary = read_log(f)
            files += 1
            complete += summary["complete"]
            logged += summary["topics"].get("/decisions", 0)

    def pct(lat, q):
        return round(float(np.percentile(lat, q)), 2) if lat else None
    return {"seconds": seconds, "rate": rate, "clients": clients, "server_start_s": round(start_s, 2),
            "requests": len(steady["lat"]), "achieved_rate": round(len(steady["lat"]) / steady_s, 1),
            "errors": steady["errors"] + burst["errors"], "p50_ms": pct(steady["lat"], 50), "p99_ms": pct(steady["lat"], 99),
            "burst_batches": len(burst["lat"]), "batch": batch, "burst_p50_ms": pct(burst["lat"], 50),
            "burst_p99_ms": pct(burst["lat"], 99), "burst_states_per_s": round(burst["answered"] / burst_s, 1),
            "answered": steady["answered"] + burst["answered"], "served": health.get("decisions_served"),
            "logged": logged, "log_files": files, "log_files_complete": complete,
            "load_before": [round(x, 2) for x in load_before], "load_after": [round(x, 2) for x in load_after]}


def serving(b: Bench | None = None, figures: dict | None = None, **kw) -> dict:
    """The service under load (serve_load), one row: steady-state latency, then the burst."""
    f = serve_load(**kw)
    show(f"serve {f['achieved_rate']:.0f} req/s, {f['clients']} clients",
         f"p50 {f['p50_ms']} ms", f"p99 {f['p99_ms']} ms, {f['errors']} errors", None,
         f"burst of {f['burst_batches']} x {f['batch']}: p50 {f['burst_p50_ms']} ms, {f['burst_states_per_s']} "
         f"states/s; logged {f['logged']} / answered {f['answered']}; load {f['load_before'][0]} -> {f['load_after'][0]}")
    return f


ROWS = [labelling, rendering, ingest, paper_datasets, decisions, inference, training, stage_memory, simulation]


def main(quick: bool = False, scale: tuple[str, ...] = ("S",), rows: tuple[str, ...] = (), aoti: bool = False) -> dict:
    """Every row of ROWS, or only those named in `rows` (the functions' names; a row that reads another's
    figures, paper_datasets, needs that one named too)."""
    names = [r.__name__ for r in ROWS]
    unknown = [r for r in rows if r not in names]
    if unknown:
        from ...config import LayoutError
        raise LayoutError(f"bench --rows names {unknown[0]!r}; expected some of {', '.join(names)}")
    start = time.perf_counter()
    settings = load_settings(PAPER)
    grid, _ = build_layout(PAPER, settings)
    b = Bench(quick, settings, grid, frame_of(grid), scale=tuple(scale), aoti=aoti)
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"bench{' --quick' if quick else ''}: {grid.name}, grid {grid.shape[1]}x{grid.shape[0]} cells, "
          f"{len(grid.area_cells)} in the area, {len(grid.task_ids)} slots; {cpus} CPUs (goals are for 2); "
          f"numpy {np.__version__}; best of {b.repeat}")
    print(ROW.format("row", "measured", "baseline (same run)", "ratio", "notes"))
    figures = {}
    for row in ROWS:
        if not rows or row.__name__ in rows:
            figures[row.__name__] = row(b, figures)
    figures["total_s"] = time.perf_counter() - start
    print(f"bench took {figures['total_s']:.1f} s")
    return figures
