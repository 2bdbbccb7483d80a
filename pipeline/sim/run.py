"""Simulate: a closed-loop fleet simulation of one shift, to see whether traffic-aware dispatch moves more pallets.

Reads:  artifacts/<layout>/layout.npz (grid, pick cells, path fields, docks), artifacts/<layout>/segment.npz
        (aisle regions), artifacts/<layout>/promoted/ (only for --policy model), layouts/<name>/layout.yaml
Writes: artifacts/<layout>/sim/<policy>-seed<S>.json (summary; also printed), logs/simulate-*.mcap
        (foxglove.SceneUpdate on /scene every `scene_seconds` of simulated time, the grid on /grid, pallets per
        hour on /progress, the summary on /metrics, with --policy model every decision on /decisions);
        with --compare sim/compare.{md,png}, with --sweep sim/sweep.md (both written at the end); during
        --compare and --sweep each finished shift's summary in sim/shifts/<policy>-seed<S>-<key>.json

A killed --compare or --sweep resumes: a shift whose summary is in sim/shifts/ under the same key (a
SHA-256 over everything that decides it: layout.npz, segment.npz, the simulate settings of that shift, the
rule and battery sections, the policy, the seed, the model's weights and the simulator's code) is taken from
there, not run again;
the tables come out the same, and the log's /log says how many shifts were taken.

The three command-line modes over the simulator's parts: plan.py (the layout as arrays), fleet.py (the shift),
orders.py (orders and batteries in it), summary.py (its figures), stats.py (tables and plot over seeds),
scene.py (Foxglove scenes).

Commands (layout.yaml `simulate: {traffic_rule: no_passing, ...}` sets any field of config.Simulate):
  python -m pipeline simulate --layout DIR [--policy std|oracle|opentcs|model|random] [--vehicles 4] [--hours 8]
                              [--rate 60] [--seed 0] [--traffic-rule slowdown|no_passing|aisle_exclusive|none]
                              [--scene-seconds 10] [--urgent-share 0] [--priority-share 0] [--battery on|off]
  python -m pipeline simulate --layout DIR --compare [--seeds 10]   std, oracle, opentcs, model (if promoted),
                                                                    random
  python -m pipeline simulate --layout DIR --sweep [--seeds 10]     std vs oracle, sweep_rates x sweep_fleets
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np

from ..artifacts import paths
from ..artifacts.atomic import read_json, write_json, write_text
from ..artifacts.lock import layout_lock
from ..artifacts.npz import load_layout, load_regions
from ..artifacts.policy import checked_card, load_policy
from ..audit import sha256_file
from ..audit.codehash import code_sha256
from ..config import LayoutError, Settings
from .fleet import POLICIES, shift
from .plan import Plan, plan_of
from .scene import scene_update
from .stats import (METRICS, OPTIONAL, columns, compare_png, compare_table, mean_ci, paired_table, relative_diff,
                    sweep_table)


def load_plan(art: Path, settings: Settings, where: str) -> Plan:
    """The plan of the layout in `art` (layout.npz, segment.npz); `where` names the tasks file in errors."""
    return plan_at(art, where, settings.reach, settings.simulate.default_dock)


def plan_at(art, where: str, reach: float, dock) -> Plan:
    return plan_of(load_layout(paths.layout_npz(art)), load_regions(Path(art)), reach, dock, where)


def load_promoted(art: Path, plan: Plan, log=None):
    """The promoted model of `art` as a policy for the loop, or an error saying how to promote one."""
    promoted = paths.promoted_dir(art)
    if not paths.card_json(promoted).is_file():
        raise LayoutError(f"{promoted}: no promoted model for layout {plan.grid.name}; expected one from "
                          f"`python -m pipeline layout LAYOUT_DIR` (train, evaluate, gate) before --policy model")
    return load_policy(art, plan.grid, promoted, log)


# Settings that do not change what one shift does: how many seeds, and which conditions a sweep runs.
NOT_OF_A_SHIFT = ("seeds", "sweep_rates", "sweep_fleets")


class Shifts:
    """The shifts of --compare and --sweep: those an earlier run finished are taken from their summary files
    under sim/shifts/ (`reused` counts them), the others run as tasks (`cluster.fan_out`: on Ray with `--ray
    auto` or an address, one after the other with `--ray off`), each writing its file as it ends, so that a
    killed run, or a task whose worker died, loses no finished shift."""

    def __init__(self, art: Path, settings: Settings, plan: Plan, where: str, ray: str = "off"):
        self.art, self.dir, self.plan, self.ray = Path(art), paths.sim_shifts(art), plan, ray
        self.settings = settings                 # their rule, battery and reach decide a shift too (fleet.shift)
        self.base = {"layout_npz_sha256": sha256_file(paths.layout_npz(art)),
                     "segment_npz_sha256": sha256_file(paths.segment_npz(art)), "reach": settings.reach,
                     "rule": dataclasses.asdict(settings.rule), "battery": dataclasses.asdict(settings.battery),
                     "code_sha256": code_sha256("pipeline.sim.fleet", "pipeline.sim.plan", "pipeline.artifacts.policy")}
        # a worker's plan_at, and what the plan is of: a worker keeps one plan per (folder, its files' contents)
        self.load = (str(art), where, settings.reach, settings.simulate.default_dock, self.base["layout_npz_sha256"],
                     self.base["segment_npz_sha256"])
        self.reused = self.total = 0
        self.taken: list[bool] = []          # of the last run_all's jobs: taken from a file (not run)

    def file(self, cfg, policy: str, seed: int, weights: dict | None = None) -> tuple[Path, str, dict]:
        """(summary file, key, what the key is over) of the shift (cfg, policy, seed); `weights`: the model's
        (ModelPolicy.weights_sha256)."""
        simulate = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in NOT_OF_A_SHIFT}
        weights = weights if policy == "model" else None
        parts = {**self.base, "simulate": simulate, "policy": policy, "seed": seed, "model_sha256": weights}
        key = hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:16]
        return paths.sim_shift(self.art, policy, seed, key), key, parts

    def run_all(self, jobs: list[tuple], model=None, weights: dict | None = None) -> list[dict]:
        """The summaries of every (cfg, policy, seed) of `jobs`, in that order. `model`: the promoted policy
        loaded here (--ray off), else `weights`, its weights' SHA-256s (the workers load it)."""
        from ..cluster import fan_out
        weights = model.weights_sha256 if model is not None else weights
        files = [self.file(cfg, policy, seed, weights) for cfg, policy, seed in jobs]
        out: list[dict | None] = []
        for path, key, _ in files:
            kept = read_json(path)
            ok = kept is not None and kept.get("key") == key and isinstance(kept.get("summary"), dict)
            out.append(kept["summary"] if ok else None)
        self.taken = [o is not None for o in out]
        self.total += len(jobs)
        self.reused += sum(self.taken)
        todo = [k for k, o in enumerate(out) if o is None]
        if todo:
            self.dir.mkdir(parents=True, exist_ok=True)                # artifacts' writers make no folders
            work = [(self.load, weights, jobs[k], str(files[k][0]), files[k][1], files[k][2], self.settings)
                    for k in todo]
            names = [f"{jobs[k][1]}-seed{jobs[k][2]}" for k in todo]
            LOADED.clear()
            LOADED[self.load] = (self.plan, model)      # for the shifts run here (--ray off): no reload
            try:
                done = fan_out(one_shift, work, names, self.ray, "shifts")
            finally:
                LOADED.clear()                          # this process keeps no plan past its command
            for k, d in zip(todo, done):
                if d.error is not None:
                    raise LayoutError(f"simulate: shift {d.name} failed: {d.error}")    # one line, as in process
                out[k] = d.value
        return out

    def said(self) -> str | None:
        """The sentence a resumed run logs (None: every shift was run here)."""
        if not self.reused:
            return None
        return f"resumed: {self.reused} of {self.total} shifts taken from {self.dir} (finished by an earlier run)"


# Shifts.load -> (plan, model): the one layout a process has loaded for its shifts. A Ray worker runs many
# shifts of one layout; it loads the plan and the promoted model at its first and keeps them for the next.
LOADED: dict[tuple, tuple] = {}


def one_shift(load: tuple, weights: dict | None, job: tuple, path: str, key: str, parts: dict,
              settings: Settings | None = None) -> dict:
    """One shift of a Shifts.run_all, in whichever process runs it: its summary, written to `path`."""
    cfg, policy, seed = job
    plan, model = LOADED.get(load, (None, None))
    if plan is None:
        LOADED.clear()
        plan = plan_at(*load[:4])
        LOADED[load] = (plan, None)
    if policy == "model" and (model is None or model.weights_sha256 != weights):
        model = load_promoted(Path(load[0]), plan)
        if model.weights_sha256 != weights:
            raise LayoutError(f"{paths.promoted_dir(load[0])}: the promoted model changed during the run; "
                              "expected the one it started with (run it again)")
        LOADED[load] = (plan, model)
    summary = shift(plan, cfg, policy, seed, model if policy == "model" else None, settings=settings)
    write_json(Path(path), {"key": key, "determined_by": parts, "summary": summary})
    return summary


def _summary_line(s: dict) -> str:
    return (f"{s['policy']:>7} seed {s['seed']:>3}: {s['pallets_per_hour']:.1f} pallets/h, wait "
            f"{s['wait_mean_s'] or 0:.0f} s (p95 {s['wait_p95_s'] or 0:.0f}), TISA {s['tisa_mean'] or 0:.2f}, "
            f"traffic {s['traffic_lost_s']:.0f} s ({s['traffic_share']:.1%} of the fleet's time), {s['distance_m']:.0f} m, "
            f"{s['wall_s']:.2f} s")


def resumed(log, layout: str, shifts: Shifts) -> None:
    if (said := shifts.said()) is not None:
        log.info(said)
        print(f"simulate {layout}: {said}")


def run(layout_dir: Path, artifacts_root: Path = Path("artifacts"), policy: str = "oracle",
        overrides: dict | None = None) -> dict:
    """`simulate --policy P`: one shift, the summary printed and written to sim/<policy>-seed<S>.json.
    `overrides`: the command line's settings (config.flags.overrides: {"seed": 4, "simulate": {"hours": 1}})."""
    import sys

    from ..artifacts.begin import begin
    from ..core.grid import grid_codes
    settings, art, log = begin("simulate", Path(layout_dir), Path(artifacts_root), overrides,
                               extra_config={"policy": policy, "mode": "single"})
    with log, layout_lock(art, "simulate"):        # one run a layout folder (artifacts.lock)
        cfg = settings.simulate
        if policy not in POLICIES:
            raise LayoutError(f"--policy is {policy!r}; expected one of {', '.join(POLICIES)}")
        for path in (paths.layout_npz(art), paths.segment_npz(art)):
            log.add_input(path.name, path)
        plan = load_plan(art, settings, str(Path(layout_dir) / "tasks.yaml"))
        model = load_promoted(art, plan, log) if policy == "model" else None
        grid = plan.grid
        log.grid("/grid", grid_codes(grid), grid.cell_size, tuple(grid.origin), field="occupancy")
        summary = shift(plan, cfg, policy, settings.seed, model,
                          on_scene=lambda snap: log.log("/scene", scene_update(plan, snap, log.started_ns),
                                                        "foxglove.SceneUpdate",
                                                        log_time_ns=log.started_ns + int(snap["t"] * 1e9)),
                          on_decision=lambda m: log.log("/decisions", m, "pipeline.Decision"), settings=settings)
        out = paths.sim_summary(art, policy, settings.seed)
        out.parent.mkdir(parents=True, exist_ok=True)                 # artifacts' writers make no folders
        write_json(out, summary)
        for hour, pallets in enumerate(summary["pallets_by_hour"]):
            log.progress("/progress", hour + 1, pallets=pallets)        # pallets dropped in that simulated hour
        log.metrics(summary)
        print(json.dumps(summary, indent=2))
        print(f"simulate {grid.name}: {_summary_line(summary)} -> {out}", file=sys.stderr)
    return summary


def compare(layout_dir: Path, artifacts_root: Path = Path("artifacts"), overrides: dict | None = None,
            policies=("std", "oracle", "opentcs", "model", "random"), ray: str = "auto") -> dict[str, list[dict]]:
    """`simulate --compare`: every policy over seeds 0..seeds-1 (settings simulate.seeds) -> sim/compare.md,
    sim/compare.png; the shifts as tasks (`ray`: the --ray flag, cluster.fan_out). `overrides`: the command
    line's settings (config.flags.overrides)."""
    from ..artifacts.begin import begin
    settings, art, log = begin("simulate", Path(layout_dir), Path(artifacts_root), overrides,
                               extra_config={"mode": "compare", "policies": list(policies)})
    with log, layout_lock(art, "simulate"):        # one run a layout folder (artifacts.lock)
        cfg = dataclasses.replace(settings.simulate, scene_seconds=0.0)      # no scenes: figures only
        where = str(Path(layout_dir) / "tasks.yaml")
        plan = load_plan(art, settings, where)
        notes, runs = [], {}
        shifts = Shifts(art, settings, plan, where, ray)
        paths.sim_dir(art).mkdir(parents=True, exist_ok=True)         # artifacts' writers make no folders
        model = weights = None
        promoted = paths.promoted_dir(art)
        if "model" in policies and paths.card_json(promoted).is_file():
            if ray == "off":
                model = load_promoted(art, plan, log)
            else:                                # the workers load it: here only its card, checked
                weights = checked_card(plan.grid, promoted)[1]
                for f in paths.scenario_models(promoted):
                    log.add_input(f.name, f)
        elif "model" in policies:
            notes.append(f"model: skipped, no promoted model in {promoted}")
            print(f"simulate {plan.grid.name}: {notes[-1]}")
        names = [n for n in policies if n != "model" or model is not None or weights is not None]
        jobs = [(cfg, name, s) for name in names for s in range(cfg.seeds)]
        summaries = shifts.run_all(jobs, model, weights)
        for (_, name, s), summary, reused in zip(jobs, summaries, shifts.taken):
            write_json(paths.sim_summary(art, name, s), summary)
            runs.setdefault(name, []).append(summary)
            log.progress(f"/compare/{name}", s, reused=int(reused),
                         **{m: summary[m] for m, _, _ in METRICS if summary[m] is not None})
        for name in runs:
            print(f"simulate {plan.grid.name}: {name} done, {cfg.seeds} seeds, "
                  f"{np.mean([r['wall_s'] for r in runs[name]]):.2f} s per shift")
        resumed(log, plan.grid.name, shifts)
        title = (f"{plan.grid.name}: {cfg.vehicles} vehicles, {cfg.hours:g} h, {cfg.task_rate_per_hour:g} tasks/h, "
                 f"traffic {cfg.traffic_rule}{orders_words(cfg)}; mean ± 95% CI over {cfg.seeds} seeds")
        md = compare_markdown(title, runs, notes)
        write_text(paths.sim_compare_md(art), md)
        compare_png(runs, paths.sim_compare_png(art), title)
        log.metrics({"runs": {n: [{k: r[k] for k, _, _ in METRICS} for r in rs] for n, rs in runs.items()},
                     "notes": notes})
        print(md)
    return runs


ORDERS_COLUMNS = (" With orders or batteries (docs/attributes.md): the share of due tasks whose pick started after "
                  "their due time or never did, and the minutes late per late task; the same share for priority "
                  "class 1 and its mean wait; vehicles stranded with an empty battery; vehicle-seconds charging, "
                  "and their share of the fleet's time (columns no shift has a value for are left out).")


def orders_words(cfg) -> str:
    """The orders and batteries of a shift's settings, for a title ("" when all are off)."""
    lo, hi = cfg.due_window_s
    parts = ([f"{cfg.priority_share:.0%} class 1"] if cfg.priority_share else []) + (
        [f"{cfg.urgent_share:.0%} due in {lo:g}-{hi:g} s"] if cfg.urgent_share else []) + (
        [f"docks {', '.join(f'{d} {x:.0%}' for d, x in cfg.dock_shares.items())}"] if cfg.dock_shares else []) + (
        [f"batteries from {cfg.battery_start[0]:g}-{cfg.battery_start[1]:g}, charged to {cfg.charge_to:g}"
         + (f" (a task from {cfg.charge_resume:g} on)" if cfg.charge_resume is not None else "")]
        if cfg.battery else [])
    return "".join(f", {p}" for p in parts)


def compare_markdown(title: str, runs: dict[str, list[dict]], notes: list[str]) -> str:
    """sim/compare.md: every policy's figures, paired by seed, the model against the oracle, the notes."""
    table, paired = compare_table(runs), paired_table(runs)
    against = ""
    if "model" in runs and "oracle" in runs:       # how far the network is from the rule it imitates
        m, h = relative_diff(runs, "model", "oracle", "distance_m")
        against = (f"The model against the oracle it imitates, paired by seed:\n\n"
                   f"{paired_table(runs, 'oracle', ('model',))}\n\n"
                   f"The model's distance is {m:+.2f}% ± {h:.2f}% of the oracle's.\n\n")
    return (f"# Closed-loop simulation: {title}\n\n{table}\n\n"
            + (f"Paired by seed (the same arrival times for every policy):\n\n{paired}\n\n" if paired else "")
            + against
            + "".join(f"- {n}\n" for n in notes)
            + "\nColumns: pallets dropped per hour; wait from a task's arrival to a vehicle reaching its slot; "
              "TISA = 1 + other vehicles' destinations in the chosen aisle at each dispatch; vehicle-seconds lost "
              "to traffic vs free flow, and their share of the fleet's time (vehicles x shift seconds); under "
              "aisle_exclusive the mean and p95 wait at an aisle's mouth per entry (0 when it was free; n/a under "
              "the other rules); metres driven by the fleet; pending tasks a free vehicle chose among "
              "(1: no choice)." + (ORDERS_COLUMNS if any(k in OPTIONAL for k, _, _ in columns(runs)) else "") + "\n")


def sweep(layout_dir: Path, artifacts_root: Path = Path("artifacts"), overrides: dict | None = None,
          ray: str = "auto") -> dict:
    """`simulate --sweep`: std vs oracle over sweep_rates x sweep_fleets (seeds each) -> sim/sweep.md; the
    shifts as tasks (`ray`: the --ray flag). `overrides`: the command line's settings (config.flags.overrides)."""
    from ..artifacts.begin import begin
    settings, art, log = begin("simulate", Path(layout_dir), Path(artifacts_root), overrides,
                               extra_config={"mode": "sweep"})
    with log, layout_lock(art, "simulate"):        # one run a layout folder (artifacts.lock)
        base = dataclasses.replace(settings.simulate, scene_seconds=0.0)
        where = str(Path(layout_dir) / "tasks.yaml")
        plan = load_plan(art, settings, where)
        cells = {}
        shifts = Shifts(art, settings, plan, where, ray)
        conditions = [(float(rate), int(fleet)) for fleet in base.sweep_fleets for rate in base.sweep_rates]
        jobs = [(dataclasses.replace(base, task_rate_per_hour=rate, vehicles=fleet), name, s)
                for rate, fleet in conditions for name in ("std", "oracle") for s in range(base.seeds)]
        done = shifts.run_all(jobs)
        summaries = iter(zip(done, shifts.taken))
        for rate, fleet in conditions:
            runs, reused = {}, 0
            for name in ("std", "oracle"):
                for _ in range(base.seeds):
                    summary, taken = next(summaries)
                    runs.setdefault(name, []).append(summary)
                    reused += taken
            cells[(rate, fleet)] = runs
            log.progress("/sweep", len(cells), rate=rate, fleet=fleet, reused=reused,
                         **{f"{n}_pallets_per_hour": float(np.mean([r["pallets_per_hour"] for r in rs]))
                            for n, rs in runs.items()})
            print(f"simulate {plan.grid.name}: sweep rate {rate:g}/h fleet {fleet} done")
        resumed(log, plan.grid.name, shifts)
        table = sweep_table(cells)
        md = (f"# Sweep on {plan.grid.name}: std vs oracle, {base.hours:g} h shifts, traffic {base.traffic_rule}, "
              f"{base.seeds} seeds per cell\n\n{table}\n\nΔ = oracle − std, paired by seed, mean ± 95% CI "
              "(t-distribution). Wait: arrival to a vehicle reaching the slot; 'incl. unreached' also counts the "
              "tasks no vehicle reached, until the end of the shift. Traffic share: vehicle-seconds lost to "
              "traffic over vehicles x shift seconds; mouth wait: aisle_exclusive's wait at an aisle's mouth per "
              "entry (n/a under the other rules). Lost arrivals: tasks that found every slot busy.\n")
        paths.sim_dir(art).mkdir(parents=True, exist_ok=True)         # artifacts' writers make no folders
        write_text(paths.sim_sweep(art), md)
        log.metrics({"cells": [{"rate": k[0], "fleet": k[1], **{n: {m: mean_ci([r[m] for r in rs])[0]
                                                                   for m, _, _ in METRICS} for n, rs in v.items()}}
                               for k, v in sorted(cells.items())]})
        print(md)
    return cells
