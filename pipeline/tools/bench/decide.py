"""The rows of one dispatch decision, timed as median milliseconds over interleaved rounds (medians_ms).

decisions: on each floor (floor_layouts), the model on dispatch's path (render, the network through ONNX
  Runtime, the best pending slot) against the oracle's table look-up and a per-state Dijkstra search;
  beside them the same decision on the path it replaced (todays_path; for a floor network reading the path
  distance, the same network without that input, as the floor preset was before) and on the eager network.
inference: on paper_two_aisle, each way of running the network (ONNX Runtime, eager, channels_last,
  AOTInductor with --aoti) against today's path in the same run, for the promoted fast model (skipped
  when artifacts/ lacks it) and an untrained floor-preset model; every way's scores are checked
  against the eager network's on the states timed.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from ...core.distances import move_graph
from ...core.grid import AREA
from ...core.states import frame_of, render, sample_states
from .common import ROOT, SEED, Bench, floor_layouts, layout_config, medians_ms, show
from .data import label_batch, naive_labels


def decisions(b: Bench, figures: dict) -> dict:
    """One dispatch decision on one core, model (dispatch's path: render, the network through ONNX Runtime,
    best pending slot) vs the oracle, as the floor grows; beside it the same decision on the path it
    replaced (todays_path) and on the eager network. Each floor's model is built as `make layout` trains it
    (layout_config: the pretrained floor model's config where it starts from it; `train.stride` auto)."""
    import torch
    from ...core.learn import build_net
    from ...core.segmentation import segment
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    f = {}
    try:
        for name, grid, settings in floor_layouts(b):
            frame = frame_of(grid)
            seg = segment(grid, settings.max_aisle_width)
            cfg = layout_config(grid, settings, frame)
            net = build_net(grid, seg.regions, frame, cfg).eval()
            # the floor preset before issue 36 read no path distance: the same network without that input
            unread = (build_net(grid, seg.regions, frame, dataclasses.replace(cfg, path_distance=False)).eval()
                      if cfg.path_distance else None)
            graph = move_graph(grid.cells == AREA, grid.cell_size)
            rows = {}
            for p in (3,) if b.quick else (3, 5, 10, 20):
                rows[p] = decision_timings(b, grid, frame, net, cfg, graph, p, unread)
            f[name] = {**rows, "stride": cfg.stride}
            show_decisions(name, frame, cfg, rows)
    finally:
        torch.set_num_threads(threads)
    return f


def decision_timings(b: Bench, grid, frame, net, cfg, graph, p: int, unread=None) -> dict:
    """Median ms of one decision with `p` pending tasks: the model on dispatch's path, on the path it replaced
    (a fast net: todays_path; a floor net with the path input: `unread`, the same network without it), eager, the
    oracle and the naive search, on the same 64 sampled states."""
    import torch
    from ...core.policy import ModelPolicy, Requests
    sc = type(b.scenario)(f"p{p}", 4, p, 1, 1)
    v, pend, d = sample_states(grid, sc, 64, np.random.default_rng(SEED))

    policy = ModelPolicy({p: net}, frame)          # dispatch's path: one state at a time, ONNX Runtime
    before = ModelPolicy({p: net if unread is None else unread}, frame)    # the path it replaced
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

    return medians_ms({"model_ms": model_once, "today_ms": today_once, "eager_ms": eager_once,
                       "oracle_ms": oracle_once, "naive_ms": naive_once}, 5 if b.quick else 300)


def show_decisions(name: str, frame, cfg, rows: dict) -> None:
    h, w = frame.shape
    for p, r in rows.items():
        show(f"decide {name[:14]} {w}x{h}{f'/{cfg.stride}' if cfg.stride > 1 else ''}, P={p}",
             f"{r['model_ms']:.2f} ms",
             f"oracle {r['oracle_ms']:.3f} ms, search {r['naive_ms']:.2f} ms",
             r["model_ms"] / r["oracle_ms"],
             f"before {r['today_ms']:.2f} ms (this / before {r['model_ms'] / r['today_ms']:.2f}), eager {r['eager_ms']:.2f} ms"
             + ("; model median, 1 core; goal <= 2 ms" if p == 3 else ""))



def candidate_ways(b: Bench, name: str, net, xs: list) -> dict:
    """The ways of running `net` for one state (name -> callable), the decision path's first and today's
    among them, each checked against the eager network's scores on the states `xs`."""
    import copy

    import torch

    from ...artifacts.onnx_cache import OnnxCache
    from ...core.runtime import for_one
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
    return ways


def median_decisions(ways: dict, net, grid, frame, sc, states: tuple, n: int) -> dict:
    """Median ms of one decision (ModelPolicy.choose, batch 1) with each of `ways` as the network, over
    `n` decisions on the 64 sampled `states` (vehicle, pending, destinations)."""
    return medians_ms({way: one_decision(net, fn, grid, frame, sc, states) for way, fn in ways.items()}, n)


def one_decision(net, fn, grid, frame, sc, states: tuple):
    """A callable that makes the next decision (ModelPolicy.choose, batch 1) of `net`, run as `fn`, on the 64
    sampled `states` in turn."""
    from ...core.policy import ModelPolicy, Requests
    v, pend, d = states
    i = [0]
    policy = ModelPolicy({sc.pending: net}, frame)
    policy.for_one[sc.pending] = fn

    def run():
        i[0] = (i[0] + 1) % 64
        j = slice(i[0], i[0] + 1)
        req = Requests(v[j], pend[j], np.array([sc.pending]), np.zeros((1, len(grid.aisle_names)), np.int64),
                       [list(d[i[0]])])
        return int(policy.choose(grid, req)[0])
    return run


def pretrained_start(b: Bench, figures: dict) -> dict:
    """One decision on dispatch's path (render, the network as ModelPolicy runs it, the best pending slot), batch 1,
    1 thread, on paper_two_aisle: the pretrained floor model at this floor (what `preset: auto` takes on a small
    floor when it is there) against the promoted fast model (what such a floor trained before; both from
    artifacts/, the row skipped when either is absent), interleaved (medians_ms). Issue 36's decision-time goal."""
    import torch

    from ...artifacts import paths
    from ...artifacts.models import load_model
    from ...artifacts.onnx_cache import OnnxCache
    from ...core.learn import adapt, build_net
    from ...core.pretrain import pretrained_config
    from ...core.runtime import for_one
    from ...core.segmentation import segment
    grid, frame, sc = b.grid, b.frame, b.scenario
    promoted = paths.scenario_model(paths.promoted_dir(ROOT / "artifacts" / grid.name), sc.name)
    start = paths.pretrained_model(paths.pretrained_dir(ROOT / "artifacts"))
    missing = [path for path in (promoted, start) if not path.is_file()]
    if missing:
        show("decide pretrained floor model", "skipped", note=f"{missing[0]} not found")
        return {}
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        regions = segment(grid, b.settings.max_aisle_width).regions
        saved = torch.load(start, weights_only=True)
        net = build_net(grid, regions, frame, pretrained_config(saved["model_config"], b.settings.train, frame))
        adapt(net, saved["model"], None, grid, frame)
        nets = {"fast": load_model(promoted, grid, regions, frame)[0], "pretrained": net.eval()}
        states = sample_states(grid, sc, 64, np.random.default_rng(SEED))
        v, pend, d = states
        xs = [torch.from_numpy(render(frame, v[i:i + 1], pend[i:i + 1], d[i:i + 1])).float() for i in range(64)]
        n = 10 if b.quick else 1000
        ms = medians_ms({k: one_decision(m, for_one(m, as_the_policy_renders(m, frame, pend, xs)[0], OnnxCache()),
                                         grid, frame, sc, states) for k, m in nets.items()}, n)
    finally:
        torch.set_num_threads(threads)
    h, w = frame.shape
    show(f"decide {w}x{h}, pretrained floor model", f"{ms['pretrained']:.3f} ms", f"promoted fast {ms['fast']:.3f} ms",
         ms["fast"] / ms["pretrained"], f"P={sc.pending}, batch 1, 1 thread, median of {n}; pretrained / fast "
         f"{ms['pretrained'] / ms['fast']:.2f} (issue 36: <= 1.2)")
    return {"ms": ms, "ratio": ms["pretrained"] / ms["fast"], "n": n}


def as_the_policy_renders(net, frame, pend, xs: list) -> list:
    """The single-state inputs `xs` (1, 5, h, w) as ModelPolicy renders them for `net`: with the tasks' attribute
    features after the five channels (every task PLAIN: these states carry none) for a network that reads them."""
    import torch

    from ...core.attrhead import reads_attributes
    from ...core.attributes import PLAIN
    from ...core.states import render_features
    if not reads_attributes(net):
        return xs
    plain = np.broadcast_to(np.asarray(PLAIN, np.float32), (1, pend.shape[1], len(PLAIN)))
    return [torch.cat([x, torch.from_numpy(render_features(frame, pend[i:i + 1], plain))], 1) for i, x in enumerate(xs)]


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
    floor (timing only). Median over `n` decisions in five interleaved rounds (medians_ms). The scores
    of every candidate are checked against the eager network's on the states timed."""

    import torch

    from ...artifacts import paths
    from ...artifacts.models import load_model
    from ...core.learn import build_net, model_config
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
    promoted = paths.scenario_model(paths.promoted_dir(ROOT / "artifacts" / grid.name), sc.name)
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
            ways = candidate_ways(b, name, net, as_the_policy_renders(net, frame, pend, xs))
            ms = median_decisions(ways, net, grid, frame, sc, (v, pend, d), n)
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
