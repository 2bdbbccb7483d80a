"""Coverage (`python -m pipeline coverage LAYOUT`): how a model does across the states a fleet meets, by pending count x fleet size.

Reads:  artifacts/<layout>/{layout.npz, segment.npz, promoted/} (or the model given with --model)
Writes: artifacts/<layout>/report/{coverage.md, coverage.png, coverage.json}, logs/coverage-*.mcap

The paper's two scenarios fix 4 vehicles and 3 or 5 pending tasks; a saturated fleet's free vehicle
chooses among dozens. Per cell (vehicles V, pending P; P capped at the slots the V-1 other vehicles
leave free), `states` fresh states from the "coverage" seed stream, which no training, test or
held-out set draws: accuracy against the oracle (pending-slot argmax, the decision dispatch makes), the
same with exact ties of the rule counted as agreement, and TISA of the model and of the oracle. A
promoted folder's networks answer the states as dispatch does: each state goes to the scenario whose
pending count is nearest its own.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..artifacts import paths
from ..artifacts.atomic import write_json, write_text
from ..artifacts.begin import begin
from ..artifacts.figures import save_png
from ..artifacts.lock import layout_lock
from ..artifacts.models import load_model
from ..artifacts.npz import load_layout_of, load_regions
from ..artifacts.policy import ensure_derived, load_policy
from ..audit import sha256_file
from ..config import LayoutError, Scenario
from ..core.attributes import CLASSES
from ..core.metrics import accuracy_by_class, coverage_cells, coverage_states, evaluate_model
from ..core.policy import ModelPolicy
from ..core.progress import bar as progress_bar
from ..core.states import frame_of

GOAL = 0.995     # issue 12's bar: this accuracy at every pending count and fleet size


def axes(rows: list[dict]) -> tuple[list[int], list[int], dict]:
    """(fleet sizes, pending counts asked, (fleet, pending) -> row) of a coverage run's cells."""
    fleets = sorted({r["vehicles"] for r in rows})
    pending = sorted({r["pending_asked"] for r in rows})
    return fleets, pending, {(r["vehicles"], r["pending_asked"]): r for r in rows}


def table(rows: list[dict], goal: float = GOAL, key: str = "accuracy_pending") -> str:
    """Markdown: one row per fleet size, one column per pending count asked, the figure `key` of each cell;
    a cell drawn at fewer pending tasks (the free slots) names its count; cells below `goal` in bold."""
    fleets, pending, cell = axes(rows)
    lines = ["| vehicles \\ pending | " + " | ".join(map(str, pending)) + " | worst |",
             "|---|" + "---|" * (len(pending) + 1)]
    for v in fleets:
        out = []
        for p in pending:
            r = cell.get((v, p))
            if r is None:
                out.append("")
                continue
            if r.get(key) is None:                       # no state of an attribute class in the cell
                out.append("-")
                continue
            text = f"{100 * r[key]:.2f}%" + (f" (P={r['pending']})" if r["pending"] != p else "")
            out.append(f"**{text}**" if r[key] < goal else text)
        known = [cell[(v, p)][key] for p in pending if cell.get((v, p), {}).get(key) is not None]
        lines.append(f"| {v} | " + " | ".join(out) + (f" | {100 * min(known):.2f}% |" if known else " | - |"))
    return "\n".join(lines)


def tisa_table(rows: list[dict]) -> str:
    """Markdown: the model's TISA minus the oracle's per cell (0: as few vehicles in the chosen aisles as the rule)."""
    fleets, pending, cell = axes(rows)
    lines = ["| vehicles \\ pending | " + " | ".join(map(str, pending)) + " |", "|---|" + "---|" * len(pending)]
    for v in fleets:
        lines.append(f"| {v} | " + " | ".join(
            f"{cell[(v, p)]['tisa_model'] - cell[(v, p)]['tisa_oracle']:+.4f}" if (v, p) in cell else ""
            for p in pending) + " |")
    return "\n".join(lines)


def heatmap(rows: list[dict], path: Path, title: str, goal: float = GOAL) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fleets, pending, _ = axes(rows)
    acc = np.full((len(fleets), len(pending)), np.nan)
    for r in rows:
        acc[fleets.index(r["vehicles"]), pending.index(r["pending_asked"])] = r["accuracy_pending"]
    fig, ax = plt.subplots(figsize=(1.0 + 0.85 * len(pending), 1.2 + 0.5 * len(fleets)), dpi=110)
    low = min(0.95, float(np.nanmin(acc)))
    im = ax.imshow(acc, cmap="RdYlGn", vmin=low, vmax=1.0, aspect="auto")
    for i in range(len(fleets)):
        for j in range(len(pending)):
            if not np.isnan(acc[i, j]):
                ax.text(j, i, f"{100 * acc[i, j]:.2f}", ha="center", va="center", fontsize=7,
                        fontweight="bold" if acc[i, j] < goal else "normal")
    ax.set_xticks(range(len(pending)), pending)
    ax.set_yticks(range(len(fleets)), fleets)
    ax.set(xlabel="pending tasks", ylabel="vehicles", title=f"{title} (bold: below {100 * goal:g}%)")
    fig.colorbar(im, ax=ax, label="accuracy vs the oracle")
    save_png(fig, path)


def load_nets(out: Path, model: Path, grid, frame, log) -> tuple[ModelPolicy, str]:
    """The networks of a promoted folder (card checked, as dispatch loads them) or of one model file
    (train/<scenario>/model.pt), and what they are (for the report)."""
    if model.is_file():
        log.add_input(model.name, model)
        net, _, saved = load_model(model, grid, load_regions(out), frame)
        return ModelPolicy({int(saved.get("pending", 0)): net}, frame, {0: sha256_file(model)}), str(model)
    return load_policy(out, grid, model, log), str(model)


def by_class(net, grid, frame, vehicles: int, pending: int, n: int, settings) -> dict:
    """A cell's accuracy against the extended rule per attribute class (core.metrics.accuracy_by_class) on n
    states with attributes, as row keys: attr_<class> (None where no state is of the class), attr_states_<class>."""
    by = accuracy_by_class(net, grid, frame, Scenario(f"coverage-v{vehicles}p{pending}", vehicles, pending, n, n),
                           settings, n)
    return {k: v for c, r in by.items() for k, v in ((f"attr_{c}", r["accuracy"]), (f"attr_states_{c}", r["states"]))}


def summary(rows: list[dict]) -> dict:
    """The report's figures over the cells: the worst cell and how many are below GOAL, by the oracle's
    choice and with exact ties of the rule counted."""
    return {"goal": GOAL, "cells": rows, "worst": min(rows, key=lambda r: r["accuracy_pending"]),
            "cells_below_goal": sum(r["accuracy_pending"] < GOAL for r in rows),
            "worst_rule": min(rows, key=lambda r: r["accuracy_rule"]),
            "cells_below_goal_rule": sum(r["accuracy_rule"] < GOAL for r in rows)}


def write_report(out: Path, name: str, result: dict) -> tuple[str, str]:
    """report/coverage.{json,png,md} of artifacts/<layout>/; returns the accuracy and TISA tables."""
    rows, states, seed = result["cells"], result["states_per_cell"], result["seed"]
    paths.report_dir(out).mkdir(parents=True, exist_ok=True)
    write_json(paths.coverage_json(out), result)
    heatmap(rows, paths.report_figure(out, "coverage"), name)
    acc, tisa, rule = table(rows), tisa_table(rows), table(rows, key="accuracy_rule")
    write_text(paths.coverage_md(out), "\n".join([
        f"# {name}: accuracy by pending count x fleet size", "",
        f"Model: {result['model']}. {states:,} fresh states per cell (seed {seed}, the coverage stream), "
        f"against the oracle, pending-slot argmax. Bold: below {100 * GOAL:g}%.", "", acc, "",
        "The same, with a task that ties the oracle's exactly under the rule (the same aisle traffic and "
        "path to the micrometre; the oracle takes the smaller slot index) counted as agreement:", "", rule, "",
        "TISA of the model minus the oracle's:", "", tisa, "", "![coverage](coverage.png)", "",
        *class_tables(rows, states)]))
    return acc, tisa


def class_tables(rows: list[dict], states: int) -> list[str]:
    """The report's lines of the accuracy against the extended rule, one table per attribute class (none
    when coverage.attributes is off)."""
    if not any(f"attr_{CLASSES[0]}" in r for r in rows):
        return []
    out = [f"Against the extended rule (docs/attributes.md), on {states:,} more states per cell with priorities, "
           f"due times, docks and a battery drawn as the settings' `mix` says, by attribute class (-: no state of "
           f"the class in the cell):", ""]
    for c in CLASSES:
        out += [f"**{c}**:", "", table(rows, key=f"attr_{c}"), ""]
    return out


def worst_class(rows: list[dict]) -> tuple[str, dict] | None:
    """(class, cell) of the lowest accuracy against the extended rule over the classes and cells, or None."""
    known = [(c, r) for c in CLASSES for r in rows if r.get(f"attr_{c}") is not None]
    return min(known, key=lambda cr: cr[1][f"attr_{cr[0]}"]) if known else None


def run(layout_dir, artifacts_root=None, model: Path | None = None, overrides: dict | None = None,
        progress: bool = True) -> dict:
    """Accuracy and TISA of `model` (default: the layout's promoted folder) per cell; returns the report's dict.
    `overrides`: the command line's settings (config.flags.overrides: {"coverage": {"states": 300}})."""
    asked = (overrides or {}).get("coverage", {}).get("states")
    if asked is not None and asked < 1:
        raise LayoutError(f"coverage: --states is {asked}; expected a positive number of states per cell")
    settings, out, log = begin("coverage", Path(layout_dir), Path(artifacts_root or "artifacts"), overrides,
                               extra_config={"model": str(model) if model else None})
    states, pending, fleets = settings.coverage.states, settings.coverage.pending, settings.coverage.fleets
    with log, layout_lock(out, "coverage"):
        ensure_derived(Path(layout_dir), out, settings, log)       # a committed model in a fresh clone
        grid = load_layout_of(out, log)
        frame = frame_of(grid)
        policy, what = load_nets(out, Path(model) if model else paths.promoted_dir(out), grid, frame, log)
        cells = coverage_cells(len(grid.task_ids), pending, fleets)
        if not cells:
            raise LayoutError(f"coverage: no fleet of {list(fleets)} leaves a slot free among the "
                              f"{len(grid.task_ids)} slots of {grid.name}; expected smaller fleets")
        rows, done = [], {}
        bar = progress_bar(cells, progress, desc=f"coverage {grid.name}", unit="cell")
        for v, asked, p in bar:
            bar.set_postfix(V=v, P=p)
            if (v, p) not in done:                       # a capped count already measured for this fleet
                s = coverage_states(grid, v, p, states, settings.seed)
                net = policy.nets[int(policy.scenario_of(np.array([p]))[0])]
                m = evaluate_model(net, grid, frame, s, settings.seed)
                done[(v, p)] = {k: m[k] for k in ("states", "accuracy_pending", "accuracy_rule", "accuracy_all_slots",
                                                  "errors_wrong_aisle", "tisa_model", "tisa_oracle", "tisa_std")}
                if settings.coverage.attributes:
                    done[(v, p)].update(by_class(net, grid, frame, v, p, states, settings))
            row = {"vehicles": v, "pending_asked": asked, "pending": p, **done[(v, p)]}
            rows.append(row)
            log.progress("/coverage", len(rows), **{k: float(x) for k, x in row.items() if x is not None})
        result = {"layout": grid.name, "model": what, "weights_sha256": sorted(set(policy.weights_sha256.values())),
                  "states_per_cell": states, "seed": settings.seed, **summary(rows)}
        wc = worst_class(rows)
        if wc:
            result["worst_attribute_class"] = {"class": wc[0], "vehicles": wc[1]["vehicles"],
                                               "pending": wc[1]["pending"], "accuracy": wc[1][f"attr_{wc[0]}"]}
        worst = result["worst"]
        acc, tisa = write_report(out, grid.name, result)
        log.metrics({"worst_accuracy": worst["accuracy_pending"], "cells": len(rows),
                     "cells_below_goal": result["cells_below_goal"],
                     "worst_accuracy_rule": result["worst_rule"]["accuracy_rule"],
                     "cells_below_goal_rule": result["cells_below_goal_rule"]})
        if progress:
            print(f"coverage {grid.name}: {what}, {states:,} states per cell\n{acc}\n\nTISA model - oracle:\n{tisa}\n"
                  f"worst {100 * worst['accuracy_pending']:.2f}% at V={worst['vehicles']}, P={worst['pending']}; "
                  f"{result['cells_below_goal']} of {len(rows)} cells below {100 * GOAL:g}%; with exact ties of "
                  f"the rule counted, worst {100 * result['worst_rule']['accuracy_rule']:.2f}%, "
                  f"{result['cells_below_goal_rule']} below"
                  + (f"; against the extended rule, worst {100 * wc[1][f'attr_{wc[0]}']:.2f}% ({wc[0]}) at "
                     f"V={wc[1]['vehicles']}, P={wc[1]['pending']}" if wc else "") + f" -> {paths.coverage_md(out)}")
    return result
