"""The layout report: training curves, accuracy and TISA beside the paper's, the segmentation, samples.

Reads:  artifacts/<layout>/{gate.json, train/<scenario>/checkpoint.pt, segment.png, scenarios/*-samples.png},
        report/coverage.json when `python -m pipeline coverage` measured the promoted model (not run here:
        it draws and decides 32 cells of states, minutes on a large floor)
Writes: artifacts/<layout>/report/{index.md, curves.png, tisa.png, accuracy.png, segment.png, samples-*.png}
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import torch

from ..artifacts import paths
from ..artifacts.atomic import write_text
from ..artifacts.figures import save_png

# The paper's Tables 2 and 3, by (vehicles, pending).
PAPER = {(4, 3): {"accuracy": 0.940, "tisa_dnn": 1.93, "tisa_std": 2.48, "epochs": 50},
         (4, 5): {"accuracy": 0.931, "tisa_dnn": 1.80, "tisa_std": 2.48, "epochs": 25}}


def run(out: Path, layout_name: str, decision: dict | None = None, card: dict | None = None) -> Path:
    """Write report/index.md with its figures from gate.json, the checkpoints' curves and the previews.
    `decision` (gate.json) and `card` (the promoted card): as the caller has read them (make layout reads
    each file once), else read here."""
    import matplotlib
    matplotlib.use("Agg")
    paths.report_dir(out).mkdir(exist_ok=True)
    decision = json.loads(paths.gate_json(out).read_text()) if decision is None else decision
    scen = decision["scenarios"]
    histories = load_histories(out, scen)
    curves_png(histories, scen, paths.report_figure(out, "curves"))
    tisa_png(scen, layout_name, paths.report_figure(out, "tisa"))
    accuracy_png(scen, paths.report_figure(out, "accuracy"))
    for src in [paths.segment_png(out), *paths.samples_pngs(out)]:
        if src.exists():
            shutil.copyfile(src, paths.report_copy(out, src))
    lines = index_lines(decision, histories, layout_name, out) + ["", "## Coverage: accuracy by pending count x "
                                                                 "fleet size", "", coverage_section(out, card)]
    write_text(paths.report_index(out), "\n".join(lines) + "\n")
    return paths.report_index(out)


def load_histories(out: Path, scen: dict) -> dict:
    """Each scenario's training curves, from its checkpoint where there is one."""
    histories = {}
    for name in scen:
        ckpt = paths.checkpoint_pt(paths.train_dir(out, name))
        if ckpt.exists():
            histories[name] = torch.load(ckpt, weights_only=True, map_location="cpu")["history"]
    return histories


def curves_png(histories: dict, scen: dict, path: Path) -> None:
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), dpi=110)
    for name, h in histories.items():
        axes[0].plot(h["epoch"], h["loss"], marker="o", label=name)
        axes[1].plot(h["epoch"], h["train_acc"], marker=".", linestyle="--", label=f"{name} train")
        axes[1].plot(h["epoch"], h["holdout_acc"], marker="o", label=f"{name} held-out")
    axes[0].set(xlabel="epoch", ylabel="training loss", yscale="log", title="loss")
    axes[1].set(xlabel="epoch", ylabel="accuracy (pending slots)", title="accuracy")
    for name, m in scen.items():
        paper = PAPER.get((m["metrics"].get("vehicles", 4), _pending(m)))
        if paper:
            axes[1].axhline(paper["accuracy"], color="gray", linestyle=":", linewidth=1)
    axes[1].text(0.02, 0.02, "dotted: paper's test accuracy", transform=axes[1].transAxes, fontsize=7)
    for ax in axes:
        if histories:                                  # a model kept as it is has no curves (train.zero_shot_bar)
            ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    save_png(fig, path)


def tisa_png(scen: dict, layout_name: str, path: Path) -> None:
    import matplotlib.pyplot as plt
    names = list(scen)
    fig, ax = plt.subplots(figsize=(7, 3.4), dpi=110)
    kinds = [("tisa_model", "model"), ("tisa_oracle", "oracle"), ("tisa_std", "STD"), ("tisa_random", "random")]
    width = 0.14
    for k, (key, label) in enumerate(kinds):
        ax.bar(np.arange(len(names)) + k * width, [scen[n]["metrics"][key] for n in names], width, label=label)
    for i, n in enumerate(names):
        paper = PAPER.get((4, _pending(scen[n])))
        if paper:
            ax.bar(i + 4 * width, paper["tisa_dnn"], width, color="black", alpha=0.5,
                   label="paper DNN" if i == 0 else None)
            ax.bar(i + 5 * width, paper["tisa_std"], width, color="black", alpha=0.25,
                   label="paper STD" if i == 0 else None)
    ax.set_xticks(np.arange(len(names)) + 2.5 * width, [f"{n} (P={_pending(scen[n])})" for n in names])
    ax.set(ylabel="TISA (vehicles in the chosen aisle)", title=f"{layout_name}: traffic in the selected aisle")
    ax.legend(fontsize=7, ncol=3)
    ax.grid(axis="y", alpha=0.3)
    save_png(fig, path)


def accuracy_png(scen: dict, path: Path) -> None:
    import matplotlib.pyplot as plt
    names = list(scen)
    fig, ax = plt.subplots(figsize=(6, 3.2), dpi=110)
    ax.bar(np.arange(len(names)) - 0.2, [scen[n]["metrics"]["accuracy_pending"] for n in names], 0.2, label="model, pending slots")
    ax.bar(np.arange(len(names)), [scen[n]["metrics"]["accuracy_all_slots"] for n in names], 0.2, label="model, all slots")
    ax.bar(np.arange(len(names)) + 0.2, [PAPER.get((4, _pending(scen[n])), {}).get("accuracy", np.nan) for n in names],
           0.2, color="gray", label="paper")
    ax.set_xticks(np.arange(len(names)), names)
    ax.set(ylim=(0.85, 1.0), ylabel="test accuracy vs the oracle", title="agreement with the hierarchical rule")
    ax.legend(fontsize=7)
    ax.grid(axis="y", alpha=0.3)
    save_png(fig, path)


def index_lines(decision: dict, histories: dict, layout_name: str, out: Path) -> list[str]:
    """index.md down to its coverage section: the figures beside the paper's, the gate's checks, the pictures."""
    scen = decision["scenarios"]
    names = list(scen)
    lines = [f"# {layout_name}: dispatcher report", "",
             f"Promoted: **{'yes' if decision['promoted'] else 'kept: the same weights' if decision.get('same_as_promoted') else 'no'}**", "",
             "| scenario | V | P | accuracy (pending) | accuracy (all slots) | paper accuracy | TISA model | "
             "TISA oracle | TISA STD | TISA random | paper TISA DNN / STD | wrong aisle | right aisle, wrong task | "
             "extra path (m) | epochs | train time (s) | gate |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for n in names:
        m = scen[n]["metrics"]
        paper = PAPER.get((m.get("vehicles", 4), _pending(scen[n])), {})
        h = histories.get(n, {"epoch": [], "seconds": []})
        lines.append(
            f"| {n} | {m.get('vehicles', '')} | {_pending(scen[n])} | {m['accuracy_pending']:.4f} | "
            f"{m['accuracy_all_slots']:.4f} | {paper.get('accuracy', '')} | {m['tisa_model']:.3f} | "
            f"{m['tisa_oracle']:.3f} | {m['tisa_std']:.3f} | {m['tisa_random']:.3f} | "
            f"{paper.get('tisa_dnn', '')} / {paper.get('tisa_std', '')} | {m['errors_wrong_aisle']:.4f} | "
            f"{m['errors_right_aisle_wrong_task']:.4f} | {m['extra_path_m_mean']:.3f} | {len(h['epoch'])} | "
            f"{sum(h['seconds']):.0f} | {'pass' if scen[n]['passed'] else 'fail'} |")
    lines += ["", f"Measured on {next(iter(scen.values()))['metrics']['states']} fresh states per scenario.", ""]
    for n in names:
        start = scen[n].get("started_from") or {}
        if "zero_shot_holdout_acc" in start:
            how = "fine-tuned from" if start.get("trained", True) else "not trained (`trained: false`): kept as it is,"
            lines.append(f"- {n}: {how} `{start['path']}` (SHA-256 {start['sha256'][:12]}), zero-shot held-out "
                         f"accuracy {start['zero_shot_holdout_acc']:.4f} before any step")
    lines += ["", "## Gate checks", ""]
    for n in names:
        lines.append(f"- {n}: " + "; ".join(f"{c['check']} {_fmt(c['value'])} (bar {c['bar']}) "
                                            f"{'ok' if c['ok'] else 'FAILED'}" for c in scen[n]["checks"]))
    lines += ["", "## Training curves", "", "![curves](curves.png)", "", "## Accuracy", "", "![accuracy](accuracy.png)",
              "", "## Traffic in the selected aisle", "", "![tisa](tisa.png)", "", "## Segmentation", "",
              "![segment](segment.png)", "", "## Sample states (paper colours: vehicle blue, pending dark gray, "
              "other destinations light gray, obstacles white, free black)", ""]
    return lines + [f"![{p.name}]({p.name})" for p in paths.report_samples(out)]


def coverage_section(out: Path, card: dict | None = None) -> str:
    """A link to coverage.md when it was measured on the promoted weights (`card`'s, read here unless
    given), else how to measure it."""
    cov_json = paths.coverage_json(out)
    cov = json.loads(cov_json.read_text()) if cov_json.exists() else None
    if card is None and paths.promoted_card(out).exists():
        card = json.loads(paths.promoted_card(out).read_text())
    weights = set((card or {}).get("weights", {}).values())
    if cov and cov.get("weights_sha256") and set(cov["weights_sha256"]) <= weights:
        w = cov["worst"]
        return (f"[coverage.md](coverage.md): worst {100 * w['accuracy_pending']:.2f}% at {w['vehicles']} vehicles, "
                f"{w['pending']} pending; {cov['cells_below_goal']} of {len(cov['cells'])} cells below "
                f"{100 * cov['goal']:g}%.\n\n![coverage](coverage.png)")
    return "Not measured on the promoted model: `python -m pipeline coverage <layout folder>`."


def _pending(entry: dict) -> int:
    return int(entry["metrics"].get("pending", 0))


def _fmt(v) -> str:
    return f"{v:.4f}" if isinstance(v, float) else str(v)
