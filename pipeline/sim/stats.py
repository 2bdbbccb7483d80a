"""Statistics over seeds: mean ± 95% CI (Student t), the compare and sweep tables in markdown, the compare plot.

Runs of one seed under every policy share their arrival times (fleet.py), so differences between policies are
paired by seed: the paired tables give the mean difference and its CI, which is the answer; the level tables
give each policy's own figures beside it.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

METRICS = (   # (summary key, column title, format)
    ("pallets_per_hour", "pallets/h", "{:.2f}"),
    ("wait_mean_s", "mean wait s", "{:.1f}"),
    ("wait_p95_s", "p95 wait s", "{:.1f}"),
    ("tisa_mean", "TISA", "{:.3f}"),
    ("traffic_lost_s", "traffic lost s", "{:.0f}"),
    ("traffic_share", "traffic share", "{:.2%}"),              # of vehicles x shift seconds
    ("mouth_wait_mean_s", "mouth wait s", "{:.1f}"),          # aisle_exclusive only (n/a under the others)
    ("mouth_wait_p95_s", "p95 mouth wait s", "{:.1f}"),
    ("distance_m", "distance m", "{:.0f}"),
    ("pending_at_dispatch", "pending at dispatch", "{:.2f}"),   # 1.00: never a choice to make
    # Orders and batteries (summary.py); a table shows these only when some shift has them (the settings on).
    ("late_share", "late", "{:.1%}"),                          # of the due tasks judged
    ("late_mean_min", "min late", "{:.1f}"),                   # per late task
    ("late_share_high", "late class 1", "{:.1%}"),
    ("wait_mean_high_s", "wait class 1 s", "{:.1f}"),
    ("stranded", "stranded", "{:.2f}"),                        # vehicles
    ("charging_s", "charging s", "{:.0f}"),                    # vehicle-seconds on a charger
    ("charging_share", "charging share", "{:.2%}"),            # of vehicles x shift seconds
)
OPTIONAL = {"late_share", "late_mean_min", "late_share_high", "wait_mean_high_s", "stranded", "charging_s",
            "charging_share"}


def columns(runs: dict[str, list[dict]]) -> tuple:
    """METRICS less the optional ones no shift of `runs` has a value for (orders or batteries off)."""
    return tuple(m for m in METRICS if m[0] not in OPTIONAL
                 or any(r.get(m[0]) is not None for rows in runs.values() for r in rows))


def mean_ci(values) -> tuple[float, float]:
    """(mean, half-width of the 95% confidence interval, Student t with n-1 degrees of freedom); nan if n < 2."""
    from scipy.stats import t as student
    x = np.array([v for v in values if v is not None], float)
    if len(x) == 0:
        return math.nan, math.nan
    if len(x) < 2:
        return float(x.mean()), math.nan
    return float(x.mean()), float(student.ppf(0.975, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x)))


def cell(values, fmt: str, signed: bool = False) -> str:
    """"mean ± half-width" of the 95% CI; the mean with its sign for differences."""
    m, h = mean_ci(values)
    if not math.isfinite(m):
        return "n/a"
    shown = ("{:+" + fmt[2:]).format(m) if signed else fmt.format(m)
    return shown + ("" if not math.isfinite(h) else " ± " + fmt.format(h))


def compare_table(runs: dict[str, list[dict]]) -> str:
    """Markdown: one row per policy, mean ± 95% CI over seeds of each METRICS column (columns)."""
    shown = columns(runs)
    lines = ["| policy | seeds | " + " | ".join(t for _, t, _ in shown) + " |",
             "|---|---:|" + "---:|" * len(shown)]
    for name, rows in runs.items():
        cells = [cell([r[k] for r in rows], f) for k, _, f in shown]
        lines.append(f"| {name} | {len(rows)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def paired_table(runs: dict[str, list[dict]], base: str = "std", names=None) -> str:
    """Markdown: each policy (or those of `names`) minus `base`, seed by seed (same arrivals), mean ± 95% CI
    of the difference."""
    if base not in runs:
        return ""
    shown = columns(runs)
    lines = [f"| policy − {base} | pairs | " + " | ".join(t for _, t, _ in shown) + " |",
             "|---|---:|" + "---:|" * len(shown)]
    for name in runs:
        if name == base or (names is not None and name not in names):
            continue
        pairs = paired(runs, name, base)
        diffs = {k: [a[k] - b[k] for a, b in pairs if a[k] is not None and b[k] is not None] for k, _, _ in shown}
        lines.append(f"| {name} | {len(pairs)} | " + " | ".join(
            cell(diffs[k], f, signed=True) for k, _, f in shown) + " |")
    return "\n".join(lines)


def paired(runs: dict[str, list[dict]], name: str, base: str) -> list[tuple[dict, dict]]:
    """(name's run, base's run) for every seed both ran: the same arrivals."""
    by_seed = {r["seed"]: r for r in runs[base]}
    return [(r, by_seed[r["seed"]]) for r in runs[name] if r["seed"] in by_seed]


def relative_diff(runs: dict[str, list[dict]], name: str, base: str, key: str) -> tuple[float, float]:
    """(mean, 95% CI half-width) over the seeds both ran of (name - base) / base of `key`, in percent."""
    return mean_ci([100.0 * (a[key] - b[key]) / b[key] for a, b in paired(runs, name, base) if b[key]])


def compare_png(runs: dict[str, list[dict]], path: Path, title: str) -> None:
    """Bar plot per metric, one bar per policy, error bars the 95% CI; written to a temp name, then renamed."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    cols, shown = 4, columns(runs)
    rows = math.ceil(len(shown) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.9 * rows + 0.4), dpi=110, squeeze=False)
    axes = axes.ravel()
    for ax in axes[len(shown):]:
        ax.axis("off")
    names = list(runs)
    colours = {"std": "#7f7f7f", "oracle": "#1f77b4", "opentcs": "#ff7f0e", "model": "#2ca02c", "random": "#d62728"}
    for ax, (key, label, _) in zip(axes, shown):
        stats = [mean_ci([r[key] for r in runs[n]]) for n in names]
        means = [s[0] for s in stats]
        errs = [s[1] if math.isfinite(s[1]) else 0.0 for s in stats]
        ax.bar(names, means, yerr=errs, capsize=4, color=[colours.get(n, "#9467bd") for n in names])
        ax.set_title(label, fontsize=9)
        ax.tick_params(labelsize=8)
    fig.suptitle(title, fontsize=9)
    from ..artifacts.figures import save_png
    save_png(fig, path)


_METRIC = {m[0]: m for m in METRICS}
# The oracle − std columns of sweep.md: METRICS' columns (the p95s left out), with the mean wait that counts
# unreached tasks beside the mean wait, and TISA to two places (a sweep has many rows).
SWEEP_DIFFS = (
    _METRIC["pallets_per_hour"], _METRIC["wait_mean_s"],
    ("wait_mean_all_s", "mean wait incl. unreached s", "{:.1f}"),
    ("tisa_mean", "TISA", "{:.2f}"),
    _METRIC["traffic_lost_s"], _METRIC["traffic_share"], _METRIC["mouth_wait_mean_s"], _METRIC["distance_m"],
)


def paired_diffs(orc: list[dict], std: list[dict], key: str) -> list[float]:
    """orc[key] - std[key] seed by seed, over the seeds both have a value for."""
    by_seed = {r["seed"]: r for r in std}
    return [r[key] - by_seed[r["seed"]][key] for r in orc
            if r["seed"] in by_seed and r[key] is not None and by_seed[r["seed"]][key] is not None]


def sweep_table(cells: dict[tuple[float, int], dict[str, list[dict]]]) -> str:
    """Markdown, two tables per (rate, fleet): the paired oracle − std differences (the answer), then each
    policy's levels."""
    head = (["rate/h", "fleet", "seeds", "pending at dispatch", "lost arrivals (std)", "pallets/h std"]
            + [f"Δ {t}" for _, t, _ in SWEEP_DIFFS])
    diff = ["| " + " | ".join(head) + " |", "|" + "---:|" * len(head)]
    levels_head = ["rate/h", "fleet"] + [f"{t} {p}" for _, t, _ in SWEEP_DIFFS for p in ("std", "oracle")]
    levels = ["| " + " | ".join(levels_head) + " |", "|" + "---:|" * len(levels_head)]
    for (rate, fleet), runs in sorted(cells.items()):
        std, orc = runs["std"], runs["oracle"]
        diff.append("| " + " | ".join(
            [f"{rate:g}", str(fleet), str(len(orc)), cell([r["pending_at_dispatch"] for r in orc], "{:.2f}"),
             cell([r["tasks"]["lost_no_free_slot"] for r in std], "{:.0f}"),
             cell([r["pallets_per_hour"] for r in std], "{:.2f}")]
            + [cell(paired_diffs(orc, std, k), f, signed=True) for k, _, f in SWEEP_DIFFS]) + " |")
        levels.append("| " + " | ".join([f"{rate:g}", str(fleet)] + [
            cell([r[k] for r in rs], f) for k, _, f in SWEEP_DIFFS for rs in (std, orc)]) + " |")
    return "\n".join(diff) + "\n\nLevels (mean ± 95% CI):\n\n" + "\n".join(levels)

