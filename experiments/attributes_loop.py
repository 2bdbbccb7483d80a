"""The closed loop of docs/attributes.md: the extended rule (oracle), the openTCS baseline (opentcs) and
nearest-task (std), paired by seed, with urgent orders and batteries, at two fleet sizes per layout.

Each layout is copied under WORK with one charger at each dock (tasks.yaml's docks; a layout without docks
gets one at the simulator's default dock), ingested and segmented under WORK/artifacts. The task rate is
`--share` of the fleet's free-flow capacity (experiments/traffic_grid.py's capacity_per_hour). Orders: 20%
urgent, due 300-900 s after arrival; 20% priority class 1. Batteries start uniform in `--battery-start`
and charge to `--charge-to`, `--per-charger` vehicles at a charger at a time.

Two more policies stand for the paper's rule on the same shifts (`--policies`):
  paper   the oracle with `rule.order: [traffic, path]`: the paper's levels alone, under the same orders and
          batteries. Feasibility is not a level of rule.order, so it still charges before a task it cannot
          finish: the extended rule less its due and priority levels.
  plain   the oracle on the same arrivals with the orders and the batteries off: the paper's rule on the
          paper's shifts (no due times, no classes, no charging).
  noprio  the oracle with `rule.order: [due, traffic, path]`: openTCS's ordering's levels with the aisle traffic
          in place of its earliest-due level, and no priority class (openTCS orders carry none), to tell the
          traffic term's share of the difference from the class level's.
  deadline  the oracle with `rule.order: [due, deadline, priority, traffic, path]`: every task with a due time
          by it, as openTCS's BY_DEADLINE, before the class level (for backlogs, where "at risk" comes too late).

Usage:
  python experiments/attributes_loop.py run WORK OUT.jsonl LAYOUT_DIR... [--fleets 8 16] [--seeds 10]
                                        [--hours 4] [--share 0.8] [--model PROMOTED] [--charge-resume SOC]
                                        [--policies std oracle opentcs]
                                                                      one line per shift; a rerun skips done ones;
                                                                      --model: the promoted networks of the (one)
                                                                      layout given decide too, as policy "model"
  python experiments/attributes_loop.py report OUT.jsonl MD [--charge-to 0.9]
                                                                      the level and paired tables (markdown);
                                                                      "pallets/h, recharged" counts the time the
                                                                      fleet then needs to charge back to
                                                                      --charge-to (recharged() says how)
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import time
from pathlib import Path

import numpy as np

from pipeline.config import load_settings
from pipeline.sim.fleet import shift
from pipeline.sim.run import load_plan
from pipeline.sim.stats import cell
from pipeline.stages import ingest, segment

POLICIES = ("std", "oracle", "opentcs")
SHOWN_POLICIES = POLICIES + ("paper", "plain", "noprio", "deadline", "model")
PAIRS = (("oracle", "std"), ("oracle", "opentcs"), ("oracle", "paper"), ("oracle", "plain"), ("noprio", "opentcs"), ("deadline", "opentcs"),
         ("model", "oracle"), ("model", "paper"))
SEEDS_FROM = 100
SHOWN = (("pallets_per_hour", "pallets/h", "{:.1f}"), ("pallets_per_hour_recharged", "pallets/h, recharged", "{:.1f}"),
         ("wait_mean_s", "mean wait s", "{:.1f}"),
         ("late_share", "late share", "{:.2%}"), ("late_share_high", "late share, class 1", "{:.2%}"),
         ("wait_mean_high_s", "class-1 wait s", "{:.1f}"), ("stranded", "stranded", "{:.2f}"),
         ("charging_share", "charging share", "{:.2%}"), ("traffic_share", "traffic share", "{:.2%}"))


def with_chargers(layout: Path, work: Path) -> Path:
    """A copy of `layout` under `work` whose tasks.yaml lists a charger at each dock, ingested and segmented."""
    import yaml
    from pipeline.core.attributes import Hierarchy
    out = work / layout.name
    if out.exists():
        shutil.rmtree(out)
    shutil.copytree(layout, out, ignore=shutil.ignore_patterns("*.mcap"))
    doc = yaml.safe_load((out / "tasks.yaml").read_text())
    if not doc.get("chargers"):
        docks = doc.get("docks") or []
        if not docks:
            from pipeline.core.grid import build_layout
            settings = load_settings(out)
            grid = build_layout(out, settings)[0]
            x, y = grid.cell_centres(Hierarchy(grid, settings).dock_cells)[0]
            docks = [{"id": "D", "x": float(x), "y": float(y)}]
        doc["chargers"] = [{"id": f"C{i + 1}", "x": d["x"], "y": d["y"]} for i, d in enumerate(docks)]
        (out / "tasks.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    ingest.run(out, work / "artifacts")
    segment.run(out, work / "artifacts")
    return out


def capacity_per_hour(plan, cfg) -> float:
    d = plan.dock_field[plan.grid.pick]
    cycle = np.mean(d / cfg.speed_empty + d / cfg.speed_loaded) + cfg.pick_seconds + cfg.drop_seconds
    return cfg.vehicles * 3600.0 / float(cycle)


def policy_setup(name: str, cfg, settings):
    """(the simulator's policy, its Simulate, its Settings) for one of SHOWN_POLICIES."""
    if name == "paper":
        return "oracle", cfg, dataclasses.replace(settings, rule=dataclasses.replace(settings.rule,
                                                                                      order=["traffic", "path"]))
    if name == "noprio":
        return "oracle", cfg, dataclasses.replace(settings, rule=dataclasses.replace(settings.rule,
                                                                                      order=["due", "traffic", "path"]))
    if name == "deadline":
        return "oracle", cfg, dataclasses.replace(settings, rule=dataclasses.replace(
            settings.rule, order=["due", "deadline", "priority", "traffic", "path"]))
    if name == "plain":
        return "oracle", dataclasses.replace(cfg, urgent_share=0.0, priority_share=0.0, battery=False), settings
    return name, cfg, settings


def run(args) -> None:
    work, out = Path(args.work), Path(args.out)
    done = set()
    if out.is_file():
        done = {tuple(json.loads(line)["key"]) for line in out.read_text().splitlines() if line.strip()}
    for layout in map(Path, args.layouts):
        folder = with_chargers(layout, work)
        settings = load_settings(folder)
        plan = load_plan(work / "artifacts" / folder.name, settings, str(folder / "tasks.yaml"))
        model = None
        if args.model:                      # the card names the layout and its slots; chargers do not change them
            from pipeline.artifacts.policy import load_policy
            model = load_policy(work / "artifacts" / folder.name, plan.grid, Path(args.model))
        base = dataclasses.replace(settings.simulate, hours=args.hours, scene_seconds=0.0, urgent_share=0.2,
                                   priority_share=0.2, battery=True, battery_start=list(args.battery_start),
                                   charge_to=args.charge_to, vehicles_per_charger=args.per_charger,
                                   charge_resume=args.charge_resume)
        for vehicles in args.fleets:
            cfg = dataclasses.replace(base, vehicles=vehicles)
            cfg = dataclasses.replace(cfg, task_rate_per_hour=round(args.share * capacity_per_hour(plan, cfg), 1))
            for seed in range(SEEDS_FROM, SEEDS_FROM + args.seeds):
                for policy in tuple(args.policies) + (("model",) if model is not None else ()):
                    key = [folder.name, vehicles, seed, policy]
                    if tuple(key) in done:
                        continue
                    cpu = time.process_time()
                    name, c, s = policy_setup(policy, cfg, settings)
                    summary = shift(plan, c, name, seed, model=model, settings=s)
                    summary["cpu_s"] = round(time.process_time() - cpu, 3)
                    with out.open("a") as f:
                        f.write(json.dumps({"key": key, "summary": summary}) + "\n")
                    print(*key, summary["pallets_per_hour"], summary["late_share"], summary["stranded"],
                          summary["cpu_s"], flush=True)


def recharged(s: dict, charge_to: float, charge_per_s: float) -> float | None:
    """pallets/h over the shift plus the time its vehicles then need to charge back to `charge_to` (from their mean
    state of charge at the end, in vehicle time, chargers free): a policy that ends a shift with emptier batteries
    moved pallets on charge it still owes the next one. None without batteries."""
    if s.get("battery_end_mean") is None:
        return None
    owed_h = max(0.0, charge_to - s["battery_end_mean"]) / charge_per_s / 3600.0
    return s["pallets_per_hour"] * s["hours"] / (s["hours"] + owed_h)


def report(args) -> None:
    rows = [json.loads(line) for line in Path(args.out).read_text().splitlines() if line.strip()]
    rate = load_settings(Path(args.out).parent).battery.charge_per_s      # the layouts' default battery
    groups: dict = {}
    for r in rows:
        layout, vehicles, seed, policy = r["key"]
        r["summary"]["pallets_per_hour_recharged"] = recharged(r["summary"], args.charge_to, rate)
        groups.setdefault((layout, vehicles), {}).setdefault(policy, {})[seed] = r["summary"]
    lines = []
    for (layout, vehicles), by in sorted(groups.items()):
        any_run = next(iter(next(iter(by.values())).values()))
        lines += [f"### {layout}, {vehicles} vehicles, {any_run['task_rate_per_hour']:g} tasks/h, "
                  f"{any_run['hours']:g} h, {len(by.get('oracle', {}))} seeds", "",
                  "| policy | " + " | ".join(t for _, t, _ in SHOWN) + " |", "|---|" + "---:|" * len(SHOWN)]
        for policy in (p for p in SHOWN_POLICIES if p in by):
            runs = list(by.get(policy, {}).values())
            lines.append(f"| {policy} | " + " | ".join(cell([s.get(k) for s in runs], f) for k, _, f in SHOWN) + " |")
        for a, base in PAIRS:
            seeds = sorted(set(by.get(a, {})) & set(by.get(base, {})))
            if not seeds:
                continue
            diffs = [cell([_minus(by[a][s].get(k), by[base][s].get(k)) for s in seeds], f, signed=True)
                     for k, _, f in SHOWN]
            lines.append(f"| {a} - {base}, paired | " + " | ".join(diffs) + " |")
        lines.append("")
    Path(args.md).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def _minus(a, b):
    return None if a is None or b is None else a - b


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("work")
    r.add_argument("out")
    r.add_argument("layouts", nargs="+")
    r.add_argument("--fleets", type=int, nargs="+", default=[8, 16])
    r.add_argument("--seeds", type=int, default=10)
    r.add_argument("--hours", type=float, default=4.0)
    r.add_argument("--share", type=float, default=0.8)
    r.add_argument("--battery-start", type=float, nargs=2, default=[0.4, 0.8])
    r.add_argument("--charge-to", type=float, default=0.9)
    r.add_argument("--charge-resume", type=float, help="simulate.charge_resume (default none: charge to --charge-to)")
    r.add_argument("--model", help="a promoted folder of the layout given: its networks decide too")
    r.add_argument("--per-charger", type=int, default=2)
    r.add_argument("--policies", nargs="*", default=list(POLICIES), choices=SHOWN_POLICIES[:-1],
                   help="the rules run (model comes with --model; none: the model alone)")
    q = sub.add_parser("report")
    q.add_argument("out")
    q.add_argument("md")
    q.add_argument("--charge-to", type=float, default=0.9, help="the runs' --charge-to (pallets/h, recharged)")
    args = p.parse_args()
    run(args) if args.cmd == "run" else report(args)


if __name__ == "__main__":
    main()
