"""The grid of docs/fleet.md (issue 38, part 1): the fleet planners (pipeline/sim/planner.py) against the paper's
rule (oracle) and nearest-task (std), paired by seed, on several floors, fleet sizes, two task rates per fleet and
the traffic rules slowdown and no_passing.

Planners (a base policy and simulate settings; every other setting the layout's defaults):
  std       nearest task, one free vehicle at a time
  rule      the paper's rule (oracle), one free vehicle at a time: the reference of every Δ
  batch     the free vehicles of a moment matched jointly (path time + the rule's aisle term)
  reassign  batch, and tasks of vehicles still driving empty matched again when a task arrives or a vehicle
            becomes free (hysteresis 30 s)
  park      the rule, and a free vehicle with nothing pending drives to a parking cell
  fleet     reassign + park
  bound     fleet, seeing arrivals LOOKAHEAD_S early (clairvoyant; not deployable)
  net       the layout's promoted network, one free vehicle at a time (as `simulate --policy model`)
  student   fleet with the matching's costs read from the promoted network (core/netcosts.py)

The rates are shares of the fleet's free-flow capacity, as in experiments/traffic_grid.py (capacity_per_hour).

Usage (each layout ingested and segmented under ART):
  python experiments/fleet_grid.py run ART OUT.jsonl LAYOUT_DIR... [--fleets 4 8 16 32] [--shares 0.7 0.9]
          [--rules slowdown no_passing] [--hours 0.5] [--seeds 10] [--seeds-per-fleet 3 3 2 1]
          [--planners std rule ...] [--planners-32 std rule fleet bound] [--first-seed 100]
          one line per shift; a rerun skips the shifts done
  python experiments/fleet_grid.py report OUT.jsonl MD PNG [JSON]   the paired tables, the plot, the cells as JSON
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from traffic_grid import capacity_per_hour  # noqa: E402  (the same capacity as the traffic grid)

from pipeline.config import load_settings  # noqa: E402
from pipeline.sim.fleet import shift  # noqa: E402
from pipeline.sim.run import load_plan, load_promoted  # noqa: E402
from pipeline.sim.stats import mean_ci  # noqa: E402

LOOKAHEAD_S = 300.0
PLANNERS = {   # name -> (base policy, simulate overrides)
    "std": ("std", {}),
    "rule": ("oracle", {}),
    "batch": ("oracle", {"fleet_batch": True}),
    "reassign": ("oracle", {"fleet_reassign": True}),
    "park": ("oracle", {"fleet_park": True}),
    "fleet": ("oracle", {"fleet_reassign": True, "fleet_park": True}),
    "bound": ("oracle", {"fleet_reassign": True, "fleet_park": True, "fleet_lookahead_s": LOOKAHEAD_S}),
    "net": ("model", {}),
    "student": ("model", {"fleet_reassign": True, "fleet_park": True}),
}
SEEDS_FROM = 100
# (summary key, label, relative: Δ in % of the rule's value, else in the key's units, format)
SHOWN = (("pallets_per_hour", "pallets/h", True), ("wait_mean_s", "mean wait", True),
         ("wait_p95_s", "p95 wait", True), ("traffic_share", "traffic share (points)", False),
         ("distance_m", "distance driven", True))
THRESHOLD = {"pallets_per_hour": 2.0, "wait_mean_s": -15.0}   # % of the rule's: issue 38's bar for part 2


def run(args) -> None:
    """Fleet sizes outermost, so that a run cut short has every floor at the sizes it reached."""
    out = Path(args.out)
    done = set()
    if out.is_file():
        done = {tuple(json.loads(line)["key"]) for line in out.read_text().splitlines() if line.strip()}
    plans = {}
    for layout in map(Path, args.layouts):
        settings = load_settings(layout)
        plans[layout] = (load_plan(Path(args.art) / layout.name, settings, str(layout / "tasks.yaml")),
                         dataclasses.replace(settings.simulate, hours=args.hours, scene_seconds=0.0))
    seeds_of = dict(zip(args.fleets, args.seeds_per_fleet or [args.seeds] * len(args.fleets)))
    for vehicles in args.fleets:
        names = args.planners_32 if vehicles >= 32 and args.planners_32 else args.planners
        for layout, (plan, base) in plans.items():
            for share in args.shares:
                for rule in args.rules:
                    for seed in range(args.first_seed, args.first_seed + seeds_of[vehicles]):
                        for name in names:
                            key = [layout.name, vehicles, share, rule, seed, name]
                            if tuple(key) not in done:
                                one(out, key, plan, base, share, models(Path(args.art), layout, plan) if
                                    PLANNERS[name][0] == "model" else None)


MODELS: dict = {}


def models(art: Path, layout: Path, plan):
    """The promoted network of `layout` under `art` (loaded once), for the planners that decide by it."""
    if layout not in MODELS:
        MODELS[layout] = load_promoted(art / layout.name, plan)
    return MODELS[layout]


def one(out: Path, key: list, plan, base, share: float, model=None) -> None:
    """One shift of the grid, appended to `out` as a line."""
    _, vehicles, _, rule, seed, name = key
    policy, extra = PLANNERS[name]
    cfg = dataclasses.replace(base, vehicles=vehicles, traffic_rule=rule, **extra)
    cfg = dataclasses.replace(cfg, task_rate_per_hour=round(share * capacity_per_hour(plan, cfg), 1))
    cpu = time.process_time()
    summary = shift(plan, cfg, policy, seed, model)
    summary["cpu_s"] = round(time.process_time() - cpu, 3)
    summary["planner"] = name
    with out.open("a") as f:
        f.write(json.dumps({"key": key, "share": share, "summary": summary}) + "\n")
    print(*key, summary["pallets_per_hour"], summary["wait_mean_s"], summary["cpu_s"], flush=True)


def cells(lines: list[dict]) -> dict:
    """(layout, vehicles, share, rule) -> planner -> seed -> summary."""
    out: dict = {}
    for line in lines:
        layout, vehicles, share, rule, seed, name = line["key"]
        out.setdefault((layout, vehicles, share, rule), {}).setdefault(name, {})[seed] = line["summary"]
    return out


def paired(runs: dict, name: str, key: str, relative: bool) -> list[float]:
    """planner - rule of `key`, seed by seed (the same arrivals), in % of the rule's value if `relative`."""
    ref, mine = runs.get("rule", {}), runs.get(name, {})
    out = []
    for seed in sorted(set(ref) & set(mine)):
        a, b = ref[seed][key], mine[seed][key]
        if a is None or b is None or (relative and a == 0):
            continue
        out.append(100.0 * (b - a) / a if relative else (100.0 * (b - a) if key == "traffic_share" else b - a))
    return out


def verdict(runs: dict, name: str) -> str:
    """'pallets' / 'wait' when the planner clears issue 38's bar in this cell: the paired mean at or past it and
    the 95% CI clear of zero."""
    hits = []
    for key, bar in THRESHOLD.items():
        m, h = mean_ci(paired(runs, name, key, True))
        if math.isfinite(m) and math.isfinite(h) and (m >= bar and m - h > 0 if bar > 0 else m <= bar and m + h < 0):
            hits.append("pallets" if key == "pallets_per_hour" else "wait")
    return "+".join(hits)


def fmt(m: float, h: float, unit: str = "%") -> str:
    if not math.isfinite(m):
        return "n/a"
    return f"{m:+.1f}{unit}" + (f" ± {h:.1f}" if math.isfinite(h) else "")


def level_table(grid: dict) -> str:
    head = ["layout", "fleet", "rate/h (share)", "traffic", "seeds", "pallets/h", "mean wait s", "p95 wait s",
            "traffic share", "km driven", "CPU s/shift"]
    lines = ["| " + " | ".join(head) + " |", "|---|---:|---:|---|---:|" + "---:|" * (len(head) - 5)]
    for (layout, vehicles, share, rule), runs in sorted(grid.items()):
        rows = list(runs.get("rule", {}).values())
        if not rows:
            continue

        def mc(key, scale=1.0, f="{:.1f}"):
            m, h = mean_ci([r[key] * scale for r in rows if r[key] is not None])
            return f.format(m) + ("" if not math.isfinite(h) else " ± " + f.format(h))
        cpu = np.mean([r["cpu_s"] for rs in runs.values() for r in rs.values()])
        lines.append("| " + " | ".join([layout, str(vehicles), f"{rows[0]['task_rate_per_hour']:g} ({share:.0%})", rule,
                                        str(len(rows)), mc("pallets_per_hour"), mc("wait_mean_s"), mc("wait_p95_s"),
                                        mc("traffic_share", 100, "{:.2f}") + "%", mc("distance_m", 1e-3, "{:.2f}"),
                                        f"{cpu:.1f}"]) + " |")
    return "\n".join(lines)


def delta_table(grid: dict, key: str, relative: bool, names: list[str]) -> str:
    head = ["layout", "fleet", "share", "traffic"] + names + (["clears the bar"] if key == "pallets_per_hour" else [])
    lines = ["| " + " | ".join(head) + " |", "|---|---:|---:|---|" + "---:|" * len(names)
             + ("---|" if key == "pallets_per_hour" else "")]
    unit = "%" if relative else (" pt" if key == "traffic_share" else "")
    for (layout, vehicles, share, rule), runs in sorted(grid.items()):
        row = [layout, str(vehicles), f"{share:.0%}", rule]
        row += [fmt(*mean_ci(paired(runs, n, key, relative)), unit) for n in names]
        if key == "pallets_per_hour":
            row.append(", ".join(f"{n}: {v}" for n in names if (v := verdict(runs, n))) or "none")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def plot(grid: dict, names: list[str], path: Path) -> None:
    """One panel per (layout, metric): planner - rule in % with its 95% CI; a group per fleet x rate x traffic
    that the layout has."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    layouts = sorted({k[0] for k in grid})
    groups = sorted({k[1:] for k in grid})
    keys = [("pallets_per_hour", "pallets/h"), ("wait_mean_s", "mean wait")]
    fig, axes = plt.subplots(len(layouts) * len(keys), 1, figsize=(max(8.0, 0.55 * len(groups) * len(names) / 3), 2.6 * len(layouts) * len(keys)),
                             dpi=110, squeeze=False)
    width = 0.8 / len(names)
    colours = plt.get_cmap("tab10")
    for i, layout in enumerate(layouts):
        groups = sorted(k[1:] for k in grid if k[0] == layout)
        for j, (key, label) in enumerate(keys):
            ax = axes[i * len(keys) + j, 0]
            for p, name in enumerate(names):
                stats = [mean_ci(paired(grid.get((layout, *g), {}), name, key, True)) for g in groups]
                x = np.arange(len(groups)) + (p - (len(names) - 1) / 2) * width
                ax.bar(x, [s[0] if math.isfinite(s[0]) else 0.0 for s in stats], width, color=colours(p), label=name,
                       yerr=[s[1] if math.isfinite(s[1]) else 0.0 for s in stats], capsize=1.5)
            bar = THRESHOLD[key]
            ax.axhline(0, color="black", linewidth=0.6)
            ax.axhline(bar, color="red", linewidth=0.6, linestyle="--")
            ax.set_xticks(np.arange(len(groups)), [f"{v} veh {s:.0%}\n{r.replace('_', ' ')}" for v, s, r in groups],
                          fontsize=6)
            ax.set_title(f"{layout}: Δ {label} vs the rule, % (red: issue 38's bar {bar:+g}%)", fontsize=8)
            ax.tick_params(labelsize=6)
    axes[0, 0].legend(fontsize=6, ncol=len(names))
    fig.tight_layout()
    from pipeline.artifacts.figures import save_png
    save_png(fig, path)


def report(args) -> None:
    lines = [json.loads(line) for line in Path(args.out).read_text().splitlines() if line.strip()]
    grid = cells(lines)
    names = [n for n in PLANNERS if n != "rule" and any(n in runs for runs in grid.values())]
    parts = ["## The rule's figures per cell\n", level_table(grid)]
    for key, label, relative in SHOWN:
        parts += [f"\n## Δ {label} against the rule" + (" (% of the rule's)" if relative else "") + "\n",
                  delta_table(grid, key, relative, names)]
    Path(args.md).write_text("\n".join(parts) + "\n")
    plot(grid, names, Path(args.png))
    if args.json:
        out = [{"layout": k[0], "vehicles": k[1], "share": k[2], "traffic_rule": k[3],
                "rule": {key: mean_ci([r[key] for r in runs.get("rule", {}).values() if r[key] is not None])[0]
                         for key, _, _ in SHOWN},
                "delta": {n: {key: dict(zip(("mean", "ci95"), mean_ci(paired(runs, n, key, rel))))
                              for key, _, rel in SHOWN} for n in names},
                "clears_bar": {n: verdict(runs, n) for n in names}} for k, runs in sorted(grid.items())]
        Path(args.json).write_text(json.dumps(out, indent=1) + "\n")
    cpu = sum(line["summary"]["cpu_s"] for line in lines)
    print(f"{len(lines)} shifts, {cpu / 60:.1f} CPU minutes; tables -> {args.md}, plot -> {args.png}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run")
    r.add_argument("art")
    r.add_argument("out")
    r.add_argument("layouts", nargs="+")
    r.add_argument("--fleets", type=int, nargs="+", default=[4, 8, 16, 32])
    r.add_argument("--shares", type=float, nargs="+", default=[0.7, 0.9])
    r.add_argument("--rules", nargs="+", default=["slowdown", "no_passing"])
    r.add_argument("--hours", type=float, default=0.5)
    r.add_argument("--seeds", type=int, default=10)
    r.add_argument("--seeds-per-fleet", type=int, nargs="+", help="seeds for each of --fleets (default --seeds)")
    r.add_argument("--planners", nargs="+", default=[n for n, (p, _) in PLANNERS.items() if p != "model"],
                   choices=list(PLANNERS), help="default: those without a network (net and student need the "
                                                "layout's promoted model under ART)")
    r.add_argument("--first-seed", type=int, default=SEEDS_FROM, help="seeds from this one on (default %(default)s)")
    r.add_argument("--planners-32", nargs="+", choices=list(PLANNERS), help="planners at 32 vehicles or more "
                   "(default --planners)")
    s = sub.add_parser("report")
    s.add_argument("out")
    s.add_argument("md")
    s.add_argument("png")
    s.add_argument("json", nargs="?")
    args = p.parse_args()
    run(args) if args.command == "run" else report(args)


if __name__ == "__main__":
    main()
