"""The data path's rows, each against the plain way of doing the same in the same run.

labelling: sampling, then the vectorised oracle + STD labels (array indexing into the distance table)
  against one Dijkstra per state and the plain rule (naive_labels); the two must agree.
rendering: the batched render against a per-state loop into a zero array (render_loop); same pixels.
ingest: read the 1006x1674 Nav2 warehouse map, build its planning grid and path-search from 100 cells,
  against the same on paper_two_aisle (skipped when ../shared/maps is not here).
paper_datasets: the paper's train + test states per scenario, drawn, labelled and rendered, against the
  naive per-state rates of the labelling and rendering rows (so it needs them run first).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.sparse.csgraph import dijkstra

from ...core.distances import move_graph
from ...core.grid import AREA, Layout, planning_grid
from ...core.mapio import load_map
from ...core.oracle import naive_oracle, oracle_choice, std_choice
from ...core.states import Frame, render, sample_states, split_rng
from .common import GOALS, NAV2, PAPER, SEED, Bench, best_of, rate, show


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
