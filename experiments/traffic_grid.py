"""The grid of docs/traffic.md: the paper's rule (oracle) against nearest-task (std), paired by seed, under the
traffic rules slowdown, no_passing and aisle_exclusive, at several fleet sizes and two task rates per fleet.

The rates are shares of the fleet's free-flow capacity: V * 3600 / c tasks per hour, c the mean over slots of
one task's cycle with the vehicle starting and ending at the nearest dock (drive empty to the slot, pick, drive
loaded back, drop), at free-flow speeds and without traffic. Nearest-task dispatch from a backlog drives less
than that mean, so a fleet can move a little more than this capacity without traffic, and less with it.

Usage (each layout ingested and segmented under ART):
  python experiments/traffic_grid.py run ART OUT.jsonl LAYOUT_DIR... [--fleets 4 8 16] [--shares 0.7 0.9]
                                     [--hours 1] [--seeds 5]    one line per shift; a rerun skips the done ones
  python experiments/traffic_grid.py report OUT.jsonl MD PNG     the paired tables (markdown) and the plot
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np

from pipeline.config import load_settings
from pipeline.sim.fleet import shift
from pipeline.sim.run import load_plan
from pipeline.sim.stats import cell, mean_ci

RULES = ("slowdown", "no_passing", "aisle_exclusive")
POLICIES = ("std", "oracle")
SEEDS_FROM = 100                         # seeds SEEDS_FROM, SEEDS_FROM + 1, ...: the same for every condition
# The paired columns: the wait that counts the tasks never reached (until the end of the shift) beside the mean
# wait, because a jammed shift reaches few tasks and the mean wait of those looks short.
SHOWN = (("pallets_per_hour", "pallets/h", "{:.1f}"), ("wait_mean_s", "mean wait s", "{:.1f}"),
         ("wait_mean_all_s", "mean wait incl. unreached s", "{:.1f}"), ("traffic_share", "traffic share", "{:.2%}"))


def capacity_per_hour(plan, cfg) -> float:
    """Tasks per hour the fleet moves at free flow, each task from and back to the nearest dock (see above)."""
    d = plan.dock_field[plan.grid.pick]                                  # (S,) metres, slot to nearest dock
    cycle = np.mean(d / cfg.speed_empty + d / cfg.speed_loaded) + cfg.pick_seconds + cfg.drop_seconds   # s
    return cfg.vehicles * 3600.0 / float(cycle)


def conditions(fleets, shares, seeds):
    for vehicles in fleets:
        for share in shares:
            for rule in RULES:
                for seed in range(SEEDS_FROM, SEEDS_FROM + seeds):
                    for policy in POLICIES:
                        yield vehicles, share, rule, seed, policy


def run(args) -> None:
    out = Path(args.out)
    done = set()
    if out.is_file():
        done = {tuple(json.loads(line)["key"]) for line in out.read_text().splitlines() if line.strip()}
    for layout in map(Path, args.layouts):
        settings = load_settings(layout)
        plan = load_plan(Path(args.art) / layout.name, settings, str(layout / "tasks.yaml"))
        base = dataclasses.replace(settings.simulate, hours=args.hours, scene_seconds=0.0)
        for vehicles, share, rule, seed, policy in conditions(args.fleets, args.shares, args.seeds):
            key = [layout.name, vehicles, share, rule, seed, policy]
            if tuple(key) in done:
                continue
            cfg = dataclasses.replace(base, vehicles=vehicles, traffic_rule=rule)
            cfg = dataclasses.replace(cfg, task_rate_per_hour=round(share * capacity_per_hour(plan, cfg), 1))
            cpu = time.process_time()
            summary = shift(plan, cfg, policy, seed)
            summary["cpu_s"] = round(time.process_time() - cpu, 3)
            with out.open("a") as f:
                f.write(json.dumps({"key": key, "share": share, "summary": summary}) + "\n")
            print(*key, summary["pallets_per_hour"], summary["traffic_share"], summary["cpu_s"], flush=True)


def paired(rows: list[dict], key: str) -> list[float]:
    """oracle - std of `key`, seed by seed (the same arrivals)."""
    by = {(r["summary"]["seed"], r["summary"]["policy"]): r["summary"][key] for r in rows}
    return [by[s, "oracle"] - by[s, "std"] for s, p in by if p == "std" and (s, "oracle") in by
            and by[s, "oracle"] is not None and by[s, "std"] is not None]


def cells(lines: list[dict]) -> dict:
    """(layout, vehicles, share, rule) -> its shifts' rows."""
    out: dict = {}
    for line in lines:
        layout, vehicles, share, rule = line["key"][:4]
        out.setdefault((layout, vehicles, share, rule), []).append(line)
    return out


def table(grid: dict) -> str:
    head = (["layout", "fleet", "rate/h (share)", "rule", "pairs", "pallets/h std"]
            + [f"Δ {t}" for _, t, _ in SHOWN] + ["traffic share std", "mouth wait std / oracle s (p95)"])
    lines = ["| " + " | ".join(head) + " |", "|---|---:|---:|---|---:|" + "---:|" * (len(head) - 5)]
    for (layout, vehicles, share, rule), rows in grid.items():
        std = [r["summary"] for r in rows if r["summary"]["policy"] == "std"]
        orc = [r["summary"] for r in rows if r["summary"]["policy"] == "oracle"]
        rate = std[0]["task_rate_per_hour"]
        mouth = " / ".join(cell([s["mouth_wait_mean_s"] for s in runs], "{:.1f}")
                           + f" ({cell([s['mouth_wait_p95_s'] for s in runs], '{:.0f}')})" for runs in (std, orc))
        lines.append("| " + " | ".join(
            [layout, str(vehicles), f"{rate:g} ({share:.0%})", rule, str(len(paired(rows, 'pallets_per_hour'))),
             cell([s["pallets_per_hour"] for s in std], "{:.1f}")]
            + [cell(paired(rows, k), f, signed=True) for k, _, f in SHOWN]
            + [cell([s["traffic_share"] for s in std], "{:.2%}"),
               mouth if rule == "aisle_exclusive" else "n/a"]) + " |")
    return "\n".join(lines)


def plot(grid: dict, path: Path) -> None:
    """One panel per (layout, metric): oracle - std with its 95% CI, a group per fleet x rate, a bar per rule."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    layouts = sorted({k[0] for k in grid})
    groups = sorted({k[1:3] for k in grid})
    fig, axes = plt.subplots(len(layouts), len(SHOWN), figsize=(4.6 * len(SHOWN), 3.3 * len(layouts)),
                             dpi=110, squeeze=False)
    colours = {"slowdown": "#7f7f7f", "no_passing": "#1f77b4", "aisle_exclusive": "#d62728"}
    width = 0.8 / len(RULES)
    for i, layout in enumerate(layouts):
        for j, (key, label, _) in enumerate(SHOWN):
            ax = axes[i, j]
            for r, rule in enumerate(RULES):
                stats = [mean_ci(paired(grid.get((layout, *g, rule), []), key)) for g in groups]
                x = np.arange(len(groups)) + (r - 1) * width
                scale = 100.0 if key == "traffic_share" else 1.0             # the share in percentage points
                ax.bar(x, [s[0] * scale for s in stats], width, color=colours[rule], label=rule,
                       yerr=[(s[1] if math.isfinite(s[1]) else 0.0) * scale for s in stats], capsize=2)
            ax.axhline(0, color="black", linewidth=0.6)
            ax.set_xticks(np.arange(len(groups)), [f"{v} veh\n{s:.0%}" for v, s in groups], fontsize=7)
            ax.set_title(f"{layout}: Δ {label}" + (" (points)" if key == "traffic_share" else "")
                         + " oracle − std", fontsize=8)
            ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    from pipeline.artifacts.figures import save_png
    save_png(fig, path)


def report(args) -> None:
    lines = [json.loads(line) for line in Path(args.out).read_text().splitlines() if line.strip()]
    grid = cells(lines)
    Path(args.md).write_text(table(grid) + "\n")
    plot(grid, Path(args.png))
    cpu = sum(line["summary"]["cpu_s"] for line in lines)
    print(f"{len(lines)} shifts, {cpu / 60:.1f} CPU minutes; table -> {args.md}, plot -> {args.png}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run")
    r.add_argument("art")
    r.add_argument("out")
    r.add_argument("layouts", nargs="+")
    r.add_argument("--fleets", type=int, nargs="+", default=[4, 8, 16])
    r.add_argument("--shares", type=float, nargs="+", default=[0.7, 0.9])
    r.add_argument("--hours", type=float, default=1.0)
    r.add_argument("--seeds", type=int, default=5)
    s = sub.add_parser("report")
    s.add_argument("out")
    s.add_argument("md")
    s.add_argument("png")
    args = p.parse_args()
    run(args) if args.command == "run" else report(args)


if __name__ == "__main__":
    main()
