"""Issue 12's active-learning figure: retrain's selection by confidence against a uniform draw, at equal
label budgets, from one under-trained model (docs/retrain.md, "Confidence against random selection").

1. A copy of the layout (default layouts/paper_two_aisle) under WORK, its layout.yaml changed only so
   that the start is under-trained: `--start-states` training states per scenario, `--start-epochs`
   epochs (the layout's own network and loss). ingest, segment, scenarios and train are the stages.
2. ONE pool of on-policy states: retrain's roll-outs of the start model (retrain.rollout_rates x
   rollout_fleets x `--pool-seeds` shifts of `--hours`, the seeds retrain's round 1 gathers on), scored
   with retrain's confidence. The held-out on-policy states: roll-outs on retrain's round-1 held-out
   seeds (`--heldout-seeds` per rate and fleet).
3. For every budget, seed and method: "confidence" and "random", retrain's `select` over that pool (the
   seed draws the uniform states and the random share of the confidence selection); "random-choices",
   its uniform draw over the states with a choice only (two or more pending tasks). Then the oracle's
   labels and retrain's fine-tune from the same start: the selected states plus retrain's replay of the
   start's own training states, `retrain.fine_tune_epochs` epochs at `retrain.lr`, the batch order
   seeded by the seed alone (the same for every method). The control: the same fine-tune on the
   replay alone, per seed.
4. Each candidate on the same standard test states (the gate's stream, `--test-states` per scenario)
   and the same held-out on-policy states (all, and those with a choice). WORK/results.json holds every
   run; WORK/active_learning.png plots accuracy against the budget (mean line, each seed a dot, the
   band their range).

Each run's result is kept under WORK/runs/, so a killed experiment, rerun with the same arguments,
continues; other arguments need another WORK.
Run: python scripts/active_learning.py [--work build/active_learning] [--budgets 250,1000,4000] ...
     python scripts/active_learning.py --quick --work /tmp/al   (seconds: a tiny network and pool)
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from pipeline.artifacts import (Checkpoint, load_layout, load_model, load_regions, read_json, save_npz,  # noqa: E402
                                write_json)
from pipeline.audit import code_version  # noqa: E402
from pipeline.config import LayoutError, load_settings  # noqa: E402
from pipeline.core.learn import fingerprint, train_scenario  # noqa: E402
from pipeline.core.metrics import eval_states, evaluate_model  # noqa: E402
from pipeline.core.policy import ModelPolicy  # noqa: E402
from pipeline.core.states import frame_of  # noqa: E402
from pipeline.stages import ingest, scenarios, segment, train  # noqa: E402
from pipeline.stages.retrain import (HELDOUT_SEED, HIST_BINS, Mixed, Pool, accuracy, concat, confidences,  # noqa: E402
                                     fine_tune_config, histogram, load_pool, replay_pool, rollouts, select)

REPO = Path(__file__).resolve().parents[1]
# "random-choices": the uniform draw over the states with a choice only, to tell the two things confidence
# does apart: it never labels forced states (one pending task, no gradient), and it ranks the others
METHODS = ("confidence", "random", "random-choices")
CONTROL = "replay-only"
# --quick: a tiny network, pool and budget, for the test (tests/conftest.py's TINY_LAYOUT_YAML network)
QUICK = {"budgets": [15, 30], "seeds": [0, 1], "start_states": 300, "start_epochs": 1, "hours": 0.5,
         "pool_seeds": 1, "heldout_seeds": 1, "test_states": 100, "epochs": 1, "rates": [240.0], "fleets": [4],
         "train": {"channels": 8, "dilations": [1, 2], "holdout": 100, "batch_size": 32}}


def ints(text: str) -> list[int]:
    return [int(v) for v in text.split(",") if v.strip()]


def floats(text: str) -> list[float]:
    return [float(v) for v in text.split(",") if v.strip()]


def parse(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--layout", type=Path, default=REPO / "layouts" / "paper_two_aisle", help="layout folder to copy")
    p.add_argument("--work", type=Path, default=Path("build/active_learning"),
                   help="folder for the copy, its artifacts, the runs, results.json and the PNG")
    p.add_argument("--png", type=Path, help="also write the plot here (e.g. docs/img/active-learning.png)")
    p.add_argument("--budgets", type=ints, help="labelled states per fine-tune (default 250,1000,4000)")
    p.add_argument("--seeds", type=ints, help="seeds per budget and method (default 0,1,2)")
    p.add_argument("--start-states", type=int, help="training states per scenario of the start model (default 3000)")
    p.add_argument("--start-epochs", type=int, help="epochs of the start model (default 1)")
    p.add_argument("--hours", type=float, help="simulated hours per roll-out shift (default retrain.rollout_hours)")
    p.add_argument("--rates", type=floats, help="roll-out tasks/h (default retrain.rollout_rates)")
    p.add_argument("--fleets", type=ints, help="roll-out fleet sizes (default retrain.rollout_fleets)")
    p.add_argument("--pool-seeds", type=int, help="pool shifts per rate and fleet (default retrain.rollout_seeds)")
    p.add_argument("--heldout-seeds", type=int, help="held-out shifts per rate and fleet (default retrain.heldout_seeds)")
    p.add_argument("--test-states", type=int, help="standard test states per scenario (default gate.eval_states)")
    p.add_argument("--epochs", type=int, help="fine-tune epochs (default retrain.fine_tune_epochs)")
    p.add_argument("--lr", type=float, help="fine-tune peak rate (default retrain.lr)")
    p.add_argument("--replay", type=int, help="original training states in each fine-tune (default retrain.replay, "
                                              "at most the start's training states)")
    p.add_argument("--quick", action="store_true", help="tiny everything (seconds), for the test")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    args = p.parse_args(argv)
    base = QUICK if args.quick else {"budgets": [250, 1000, 4000], "seeds": [0, 1, 2], "start_states": 3000,
                                     "start_epochs": 1}
    for key, value in base.items():
        if key != "train" and getattr(args, key, None) is None:
            setattr(args, key, value)
    args.train_extra = base.get("train", {})
    return args


def layout_copy(args) -> Path:
    """WORK/layouts/<name>: the layout's files, its layout.yaml changed for the under-trained start."""
    from pipeline.config import load_yaml
    src = args.layout
    if not (src / "map.yaml").is_file():
        raise LayoutError(f"{src}: no map.yaml; expected a layout folder (map.yaml, its image, tasks.yaml)")
    dst = args.work / "layouts" / src.name
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(src, dst)
    raw = (load_yaml((src / "layout.yaml").read_text()) or {}) if (src / "layout.yaml").is_file() else {}
    settings = load_settings(src)
    # the scenarios stage's own test files go unused (the candidates are scored on the gate's stream): few
    raw["scenarios"] = [{**dataclasses.asdict(sc), "train": args.start_states, "test": 100} for sc in settings.scenarios]
    # one thread, as retrain's: on a shared machine intra-op threads wait for each other (retrain.threads)
    raw["train"] = {**raw.get("train", {}), **args.train_extra, "epochs": args.start_epochs,
                    "threads": settings.retrain.threads}
    raw["gate"] = {**raw.get("gate", {}), **({"eval_states": args.test_states} if args.test_states else {})}
    rt = {"rollout_hours": args.hours, "rollout_rates": args.rates, "rollout_fleets": args.fleets,
          "rollout_seeds": args.pool_seeds, "heldout_seeds": args.heldout_seeds, "fine_tune_epochs": args.epochs,
          "lr": args.lr, "replay": args.replay}
    raw["retrain"] = {**raw.get("retrain", {}), **{k: v for k, v in rt.items() if v is not None}}
    (dst / "layout.yaml").write_text("# written by scripts/active_learning.py: the start is under-trained\n"
                                     + json.dumps(raw) + "\n")           # JSON is YAML's flow style
    return dst


def say(args, text: str) -> None:
    if not args.quiet:
        print(text, flush=True)


def evaluate(net, grid, frame, tests: dict, heldout: Mixed, choices: Mixed, seed: int) -> dict:
    """Pending-slot accuracy by evaluation set: each scenario's standard test states, the held-out on-policy
    states, and those of them with a choice (two or more pending tasks)."""
    out = {f"test {name}": evaluate_model(net, grid, frame, states, seed)["accuracy_pending"]
           for name, states in tests.items()}
    return {**out, "on-policy": accuracy(net, heldout), "on-policy, a choice": accuracy(net, choices)}


def choose(how: str, conf: np.ndarray, forced: np.ndarray, budget: int, random_share: float,
           rng: np.random.Generator) -> np.ndarray:
    """Pool indices to label: retrain's select over the whole pool ("confidence", "random"), or its uniform
    draw over the states with a choice only ("random-choices": what random gives once the forced states,
    which carry no gradient, are dropped)."""
    if how == "random-choices":
        keep = np.flatnonzero(~forced)
        return keep[select(conf[keep], budget, "random", random_share, rng)]
    return select(conf, budget, how, random_share, rng)


def main(argv=None) -> int:
    args = parse(argv)
    t_all = time.perf_counter()
    args.work.mkdir(parents=True, exist_ok=True)
    # the pool and the runs kept under WORK belong to one request: a rerun of it continues, another is refused
    request = {k: (str(v) if isinstance(v, Path) else v) for k, v in sorted(vars(args).items())
               if k not in ("quiet", "png", "work")}
    kept = read_json(args.work / "request.json")
    if kept is not None and kept != request:
        changed = sorted(k for k in set(kept) | set(request) if kept.get(k) != request.get(k))
        raise LayoutError(f"{args.work / 'request.json'}: {args.work} holds an experiment with other arguments "
                          f"({', '.join(changed)} differ); expected the same ones to continue it, or another --work")
    write_json(args.work / "request.json", request)
    layout = layout_copy(args)
    art_root = args.work / "artifacts"
    out = art_root / layout.name
    settings = load_settings(layout)
    if not settings.train.share:
        raise LayoutError(f"{layout / 'layout.yaml'}: train.share is false; expected true (one network for every "
                          f"scenario), the one case this experiment fine-tunes")
    r = settings.retrain
    progress = not args.quiet

    # 1. the under-trained start, through the stages
    ingest.run(layout, art_root, progress=False)
    segment.run(layout, art_root)
    scenarios.run(layout, art_root)
    history = train.run(layout, art_root, progress=progress)
    torch.set_num_threads(r.threads)
    grid = load_layout(out / "layout.npz")
    regions, frame = load_regions(out), frame_of(grid)
    shared = max(settings.scenarios, key=lambda sc: sc.pending)
    start_path = out / "train" / shared.name / "model.pt"
    start_net, start_cfg, _ = load_model(start_path, grid, regions, frame)
    model = ModelPolicy({sc.pending: start_net for sc in settings.scenarios}, frame)

    # 2. one pool, one held-out set, the standard test states
    from pipeline.sim.run import load_plan
    plan = load_plan(out, settings, str(layout / "tasks.yaml"))
    if not (args.work / "pool.npz").is_file():
        t0 = time.perf_counter()
        pools, sources = rollouts(plan, settings, model, [1000 + i for i in range(r.rollout_seeds)], 0, progress)
        held, _ = rollouts(plan, settings, model, [HELDOUT_SEED + 1000 + i for i in range(r.heldout_seeds)], 0, progress)
        pool = concat(pools)
        save_npz(args.work / "heldout.npz", concat(held).arrays())
        write_json(args.work / "sources.json", {"sources": sources, "seconds": round(time.perf_counter() - t0, 1)})
        save_npz(args.work / "pool.npz", {**pool.arrays(), "confidence": confidences(model, grid, pool)})   # last: marks done
    with np.load(args.work / "pool.npz", allow_pickle=False) as z:
        pool, conf = Pool(z["vehicle"], z["pending"], z["dest"], z["source"]), z["confidence"]
    held = load_pool(args.work / "heldout.npz")
    heldout = Mixed(grid, frame, held)
    choices = Mixed(grid, frame, held.take(np.flatnonzero((held.pending >= 0).sum(1) >= 2)))
    tests = {sc.name: eval_states(grid, sc, settings) for sc in settings.scenarios}
    forced = (pool.pending >= 0).sum(1) == 1                      # one pending task: the choice is forced
    start = evaluate(start_net, grid, frame, tests, heldout, choices, settings.seed)
    say(args, f"start: {shared.name} network, {args.start_states} states x {len(history[shared.name]['epoch'])} "
              f"epoch(s): " + ", ".join(f"{k} {v:.4f}" for k, v in start.items())
              + f"; pool {len(pool)} states ({int(forced.sum())} forced), held-out {len(heldout)} ({len(choices)} "
              f"with a choice)")
    if (~forced).sum() <= max(args.budgets):
        raise LayoutError(f"the pool holds {int((~forced).sum())} states with a choice; expected more than the largest "
                          f"budget {max(args.budgets)} (more --hours or --pool-seeds, or smaller --budgets)")

    # 3-4. every budget x seed x method from the same start
    replay = replay_pool(grid, shared, settings, 1)
    tcfg = fine_tune_config(settings)
    depth = max(sc.pending for sc in settings.scenarios)

    def run(how: str, budget: int, seed: int) -> dict:
        """One fine-tune from the start (its result kept under WORK/runs/), evaluated on every set."""
        rd = args.work / "runs" / f"{how}-{budget}-seed{seed}"
        done = read_json(rd / "result.json")
        if done is None:
            t0 = time.perf_counter()
            chosen = (np.zeros(0, np.int64) if how == CONTROL else
                      choose(how, conf, forced, budget, r.random_share, np.random.default_rng([seed, budget, 7])))
            data = Mixed(grid, frame, concat([pool.take(chosen), replay]), depth=depth)
            net, cfg, _ = load_model(start_path, grid, regions, frame)
            rd.mkdir(parents=True, exist_ok=True)
            # the per-epoch curve on the held-out states with a choice (the forced ones only cost time)
            h = train_scenario(net, data, choices, tcfg, cfg.preset, Checkpoint(rd / "checkpoint.pt"),
                               fingerprint("active-learning", seed), r.fine_tune_epochs, progress=False)
            done = {"method": how, "budget": budget, "seed": seed, "labelled": len(chosen),
                    "labelled_forced": int(forced[chosen].sum()),
                    "labelled_confidence_mean": float(conf[chosen].mean()) if len(chosen) else None,
                    "labelled_pending_mean": float((pool.pending[chosen] >= 0).sum(1).mean()) if len(chosen) else None,
                    "train_states": len(data), "epochs": len(h["epoch"]), "final_loss": h["loss"][-1],
                    "accuracy": evaluate(net, grid, frame, tests, heldout, choices, settings.seed),
                    "seconds": round(time.perf_counter() - t0, 1)}
            write_json(rd / "result.json", done)
            (rd / "checkpoint.pt").unlink(missing_ok=True)            # the result is what is kept
        say(args, f"{how:14s} budget {budget:5d} seed {seed}: "
                  + ", ".join(f"{k} {v:.4f}" for k, v in done["accuracy"].items()) + f" ({done['seconds']:.0f} s)")
        return done

    runs = [run(how, budget, seed) for budget in args.budgets for seed in args.seeds for how in METHODS]
    # the control: the same fine-tune on the replay alone, no label bought (what the budget's states add to)
    control = [run(CONTROL, 0, seed) for seed in args.seeds]

    results = {
        "commit": code_version(), "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "command": " ".join(["python", "scripts/active_learning.py", *(argv if argv is not None else sys.argv[1:])]),
        # relative to the checkout when it is in it: the results name no machine's folders
        "layout": str(args.layout.resolve().relative_to(REPO) if args.layout.resolve().is_relative_to(REPO)
                      else args.layout), "budgets": args.budgets, "seeds": args.seeds, "methods": list(METHODS),
        "start": {"model": str(start_path), "train_states": args.start_states, "preset": start_cfg.preset,
                  "epochs": len(history[shared.name]["epoch"]), "accuracy": start},
        "pool": {"states": len(pool), "forced": int(forced.sum()), "confidence_mean": float(conf.mean()),
                 "confidence_bins": [i / HIST_BINS for i in range(HIST_BINS + 1)], "confidence_histogram": histogram(conf),
                 **read_json(args.work / "sources.json")},
        "heldout": {"states": len(heldout), "with_a_choice": len(choices)},
        "test_states": {name: len(s) for name, s in tests.items()},
        "fine_tune": {"epochs": r.fine_tune_epochs, "lr": r.lr, "replay": len(replay), "random_share": r.random_share,
                      "batch_size": tcfg.batch_size, "threads": r.threads},
        "runs": runs, "control": control, "summary": summary(runs, args.budgets), "seconds": round(time.perf_counter() - t_all, 1)}
    write_json(args.work / "results.json", results)
    plot(results, args.work / "active_learning.png")
    if args.png:
        plot(results, args.png)
    say(args, table(results))
    return 0


def summary(runs: list[dict], budgets: list[int]) -> dict:
    """method -> budget -> set -> mean, min and max over the seeds."""
    out = {}
    for how in METHODS:
        out[how] = {}
        for b in budgets:
            mine = [r["accuracy"] for r in runs if r["method"] == how and r["budget"] == b]
            out[how][str(b)] = {k: {"mean": float(np.mean(v)), "min": float(np.min(v)), "max": float(np.max(v))}
                                for k, v in ((k, [a[k] for a in mine]) for k in mine[0])}
    return out


def table(results: dict) -> str:
    """A markdown table: per budget and set, the start's and the replay-only control's accuracy (its mean over
    the seeds), each method's mean (min-max) over the seeds, and confidence minus random seed by seed."""
    s, runs = results["summary"], results["runs"]
    sets = list(results["start"]["accuracy"])
    lines = ["| budget | set | start | replay only | " + " | ".join(f"{m}: mean (min-max)" for m in METHODS)
             + " | confidence - random, by seed |", "|---|---|---|---|" + "---|" * len(METHODS) + "---|"]
    for b in results["budgets"]:
        for k in sets:
            by = {(r["method"], r["seed"]): r["accuracy"][k] for r in runs if r["budget"] == b}
            diffs = [by[("confidence", sd)] - by[("random", sd)] for sd in results["seeds"]]
            cells = [f"{s[m][str(b)][k]['mean']:.2%} ({s[m][str(b)][k]['min']:.2%}-{s[m][str(b)][k]['max']:.2%})"
                     for m in METHODS]
            ctl = np.mean([c["accuracy"][k] for c in results["control"]])
            lines.append(f"| {b:,} | {k} | {results['start']['accuracy'][k]:.2%} | {ctl:.2%} | " + " | ".join(cells) + " | "
                         + ", ".join(f"{d * 100:+.2f}" for d in diffs) + " points |")
    return "\n".join(lines)


def plot(results: dict, path: Path) -> None:
    """Accuracy against the label budget, one panel per evaluation set: each method's mean (line), seeds (dots)
    and their range (band); the start model's accuracy dashed, the replay-only control's dotted (its range grey)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pipeline.figures import save_png
    budgets, runs = results["budgets"], results["runs"]
    sets = list(results["start"]["accuracy"])
    cols = 2
    rows = -(-len(sets) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.6 * rows), dpi=110, squeeze=False)
    for ax, k in zip(axes.flat, sets):
        for how, colour in zip(METHODS, ("tab:blue", "tab:orange", "tab:green")):
            by = np.array([[r["accuracy"][k] for r in runs if r["method"] == how and r["budget"] == b]
                           for b in budgets]) * 100                       # (budgets, seeds) %
            ax.fill_between(budgets, by.min(1), by.max(1), color=colour, alpha=0.15)
            ax.plot(budgets, by.mean(1), "-o", color=colour, label=how, ms=4)
            for j in range(by.shape[1]):
                ax.plot(budgets, by[:, j], ".", color=colour, alpha=0.6, ms=4)
        ax.axhline(results["start"]["accuracy"][k] * 100, color="gray", ls="--", lw=1, label="start model")
        ctl = [c["accuracy"][k] * 100 for c in results.get("control", [])]
        if ctl:
            ax.axhspan(min(ctl), max(ctl), color="black", alpha=0.08)
            ax.axhline(np.mean(ctl), color="black", ls=":", lw=1, label="replay only, no labels")
        ax.set_xscale("log")
        ax.set_xticks(budgets, [f"{b:,}" for b in budgets])
        ax.minorticks_off()
        ax.set_xlabel("labelled on-policy states (budget)")
        ax.set_ylabel("accuracy, pending slots (%)")
        ax.set_title({"on-policy": "held-out on-policy states",
                      "on-policy, a choice": "held-out on-policy states with 2+ pending"}.get(
                          k, k.replace("test", "standard test states,")), fontsize=10)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(sets):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=8)
    fig.suptitle(f"selection by confidence vs at random, {len(results['seeds'])} seeds each, from an under-trained "
                 f"model ({results['commit']})", fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_png(fig, path)


if __name__ == "__main__":
    try:
        sys.exit(main())
    except LayoutError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
