"""Bench: speed figures of the data path, each against a plain baseline measured in the same run.

Reads:  layouts/paper_two_aisle/, ../shared/maps/ (optional), artifacts/paper_two_aisle/promoted/ (optional:
        the inference and simulation rows time the committed model when it is there)
Writes: nothing; prints a table and returns the figures.

ROWS, one module per family of rows (each module's docstring says what its rows measure and against what):
  data.py      labelling (vectorised oracle + STD vs one Dijkstra per state and the plain rule), rendering
               (batched vs a per-state loop), ingest (the 1006x1674 Nav2 warehouse map vs paper_two_aisle)
               and paper_datasets (32,000 + 50,000 states per scenario, drawn, labelled and rendered)
  decide.py    decisions (one decision by the model per floor vs the oracle) and inference (per way of
               running the network, ONNX Runtime, eager, channels_last, AOTInductor with --aoti, against
               the path it replaced)
  attributes.py attribute_decisions (one decision on a state with priorities, due times, docks and a battery
               vs the same state without them, the model and the rule)
  train.py     training (cost per state per floor) and stage_memory (the peak memory of each stage, each
               in its own child process)
  busy.py      busy_training (a training run quiet and beside a busy-loop neighbour, per way of running
               torch's threads: fixed, the product's, one thread, OMP_WAIT_POLICY=PASSIVE)
  shift.py     simulation (an 8-hour shift, oracle vs the promoted model; aisle_exclusive vs no_passing)
  planner.py   fleet_decision (the fleet planner's one matching of 32 free vehicles to 200 pending tasks vs the
               rule asked vehicle by vehicle)
  propose.py   proposal (tasks.yaml read from the map: synth floors and the annotated real maps, against the truth)
  fanout.py    layouts_fanout (`layouts` over three small layouts on a local Ray vs one after the other) and
               compare_fanout (`simulate --compare`, 10 seeds on Nav2, the same way)
common.py holds what the rows share (Bench, show, best_of, the floors). Times are the best of `repeat`
calls of time.perf_counter; ratios are printed, never asserted. A later row (a model's decisions per
second, say) is a function `row(bench, figures) -> dict` in its family's module, appended to ROWS.
`bench --serve` runs only the load test of the HTTP service (load.py, serve_load): the server in a
subprocess, concurrent clients at a target rate, p50/p99 latency, errors, and decisions logged against
answered.
"""
from __future__ import annotations

import os
import time

import numpy as np

from ...config import load_settings
from ...core.grid import build_layout
from ...core.states import frame_of
from .attributes import attribute_decisions
from .busy import busy_training
from .common import GOALS, NAV2, PAPER, ROOT, ROW, SEED, SIZES, Bench, best_of, rate, show, synth_layouts
from .data import ingest, ingest_seconds, label_batch, labelling, naive_labels, paper_datasets, render_loop, rendering
from .decide import aoti_compiled, decisions, inference, pretrained_start, todays_path
from .fanout import compare_fanout, layouts_fanout
from .load import contract_states, serve_load, serving
from .propose import proposal
from .planner import fleet_decision
from .shift import rule_seconds, shift_seconds, simulation
from .train import (LAUNCHER, MEMORY_BUDGET, MEMORY_QUICK, MEMORY_STAGES, child_peak, label_states, stage_memory,
                    training)

__all__ = ["GOALS", "LAUNCHER", "MEMORY_BUDGET", "MEMORY_QUICK", "MEMORY_STAGES", "NAV2", "PAPER", "ROOT", "ROW",
           "ROWS", "SEED", "SIZES", "Bench", "aoti_compiled", "attribute_decisions", "fleet_decision", "best_of", "busy_training", "child_peak",
           "compare_fanout", "contract_states", "decisions", "inference", "ingest", "ingest_seconds", "label_batch", "label_states",
           "labelling", "layouts_fanout", "main", "naive_labels", "paper_datasets", "pretrained_start", "proposal", "rate", "render_loop", "rendering",
           "rule_seconds", "serve_load", "serving", "shift_seconds", "show", "simulation", "stage_memory",
           "synth_layouts", "todays_path", "training"]

ROWS = [labelling, rendering, ingest, paper_datasets, decisions, attribute_decisions, inference, pretrained_start,
        training, busy_training, stage_memory,
        simulation, fleet_decision, proposal, layouts_fanout, compare_fanout]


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
