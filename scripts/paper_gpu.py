"""The paper's own network trained to length, sized to a time budget: `make paper-gpu`.

    python scripts/paper_gpu.py --device cuda --budget-s 600 --out artifacts/paper_gpu
    python scripts/paper_gpu.py --tiny --device cpu --out /tmp/paper_gpu_tiny     # the same run, seconds long

On layouts/paper_two_aisle (ingested and segmented in memory, no artifacts needed), with the paper
preset as the train stage builds it (core.learn.model_config: gate bias -2, batch 10, the hinge over
all 64 slots, AdamW at train.paper_lr on a one-cycle schedule) and through the stage's own loop
(core.learn.train_scenario, checkpoints included):

1. measure: training steps/s (batch 10) on the chosen device for --measure-s seconds, through
   train_scenario itself on a throwaway copy of the net, and on the CPU for --cpu-measure-s; the
   test-set decisions/s likewise. Written to measure.json and printed.
2. plan: from those rates, how many epochs fit into --budget-s: scenario 2 (4 vehicles, 5 pending)
   up to the paper's 25 epochs first, then scenario 1 (3 pending) up to its 50 with the time left.
   Written to plan.json; a rerun into the same folder reuses it, so a killed run resumes from its
   checkpoints (checkpoint-s2.pt, checkpoint-s1.pt) with the same schedule.
3. train and evaluate: after every epoch, the model is tested on --eval-states fresh states (the
   paper's 50,000): accuracy with the argmax over all slots (the paper's count) and over the
   pending slots, and TISA (model, oracle, STD). If an epoch ends past the budget, training stops
   there (the checkpoint is kept) and results.json says so.

Outputs in --out: measure.json, plan.json, curves-<scenario>.json/.csv (one row per epoch),
figure5.png (training and test accuracy per epoch, as the paper's Figure 5), model-<scenario>.pt
(artifacts.save_model), results.json (final accuracy and TISA per scenario, torch version, device).
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.artifacts import Checkpoint, read_json, save_model, write_json, write_text  # noqa: E402
from pipeline.config import LayoutError, load_settings  # noqa: E402
from pipeline.core.grid import build_layout  # noqa: E402
from pipeline.core.batching import batchable  # noqa: E402
from pipeline.core.learn import build_net, fingerprint, model_config, predict, train_scenario  # noqa: E402
from pipeline.core.metrics import evaluate_model  # noqa: E402
from pipeline.core.model import n_params  # noqa: E402
from pipeline.core.segmentation import segment  # noqa: E402
from pipeline.core.states import draw, frame_of  # noqa: E402

PAPER_EPOCHS = {"s2": 25, "s1": 50}      # the paper's Table 2: 25 epochs for scenario 2, 50 for scenario 1
ORDER = ("s2", "s1")                     # scenario 2 first (the paper's Figure 5), then scenario 1
TINY = {"train_states": 100, "eval_states": 100, "holdout": 20, "epochs_s2": 1, "epochs_s1": 1,
        "measure_s": 1.0, "cpu_measure_s": 1.0}
FULL = {"train_states": None, "eval_states": None, "holdout": 1000, "epochs_s2": PAPER_EPOCHS["s2"],
        "epochs_s1": PAPER_EPOCHS["s1"], "measure_s": 10.0, "cpu_measure_s": 5.0}
RESERVE = 0.05                           # of the budget, kept for the saves after the last epoch


class OutOfTime(Exception):
    pass


class NoCheckpoint:
    """For the measuring runs: nothing to resume, nothing kept."""

    def load(self):
        return None

    def save(self, state):
        pass


def parse(argv):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--layout", type=Path, default=ROOT / "layouts" / "paper_two_aisle")
    p.add_argument("--out", type=Path, default=ROOT / "artifacts" / "paper_gpu")
    p.add_argument("--device", choices=("cuda", "cpu"), default="cuda")
    p.add_argument("--budget-s", type=float, default=600.0, help="wall-clock seconds for the whole run")
    p.add_argument("--tiny", action="store_true", help=f"a seconds-long run: {TINY}")
    p.add_argument("--train-states", type=int, help="training states per scenario (default: the scenario's 32,000)")
    p.add_argument("--eval-states", type=int, help="fresh test states per scenario and epoch (default: 50,000)")
    p.add_argument("--holdout", type=int, help="held-out states of the loop's own stop rule and curve")
    p.add_argument("--epochs-s2", type=int, help="at most this many epochs of scenario 2 (paper: 25)")
    p.add_argument("--epochs-s1", type=int, help="at most this many epochs of scenario 1 (paper: 50)")
    p.add_argument("--measure-s", type=float, help="seconds of the steps/s measurement on --device")
    p.add_argument("--cpu-measure-s", type=float, help="seconds of the same on the CPU (0: skip)")
    p.add_argument("--measure-only", action="store_true", help="measure, write measure.json, stop")
    p.add_argument("--hinge", choices=("all", "pending"), default="all",
                   help="train.paper_hinge: over all 64 slots (the paper's) or over the pending ones")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: the settings' 2)")
    p.add_argument("--stop-rule", action="store_true",
                   help="keep the train stage's early stop (loss saturation, target accuracy); default: the paper's fixed epochs")
    a = p.parse_args(argv)
    for key, v in (TINY if a.tiny else FULL).items():
        if getattr(a, key) is None:
            setattr(a, key, v)
    return a


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def device_name(device: torch.device) -> str:
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    import platform
    return f"CPU ({platform.processor() or platform.machine()}, {torch.get_num_threads()} torch threads)"


def measure(ctx, device: torch.device, seconds: float) -> dict:
    """Training steps/s and test decisions/s of the paper net on `device`, through train_scenario itself.

    A first short run (2 steps) warms the device up and gives a first rate; a second one is sized to
    take about `seconds` at that rate (at least 2 steps) and gives the figure."""
    settings, grid, frame, cfg, regions = ctx["settings"], ctx["grid"], ctx["frame"], ctx["cfg"], ctx["regions"]
    sc = next(s for s in settings.scenarios if s.name == ORDER[0])
    train = replace(settings.train, device=device.type)
    torch.manual_seed(settings.seed)
    net = build_net(grid, regions, frame, cfg)
    pool = batchable(frame, draw(grid, sc, 2000, settings.seed, "test", 7), grid)   # a stream no run trains on
    net.fit_input(pool.x)
    net.to(device)
    tiny_hold = batchable(frame, draw(grid, sc, 10, settings.seed, "test", 8), grid)
    rate, runs = None, []
    for n_steps in (2, None):
        if n_steps is None:
            n_steps = int(min(5000, max(2, rate * seconds)))
        idx = torch.arange(n_steps * 10) % len(pool)   # more states than the pool holds: repeat it
        data = pool.subset(idx)
        sync(device)
        t0 = time.perf_counter()
        h = train_scenario(net, data, tiny_hold, train, "paper", NoCheckpoint(), "measure", 1, progress=False)
        sync(device)
        wall = time.perf_counter() - t0
        rate = n_steps / h["seconds"][0]
        runs.append({"steps": n_steps, "seconds": round(h["seconds"][0], 4), "wall_s": round(wall, 4)})
    # Decisions on test states (what the per-epoch evaluation costs): batches of predict's 2048.
    n_eval = int(min(len(pool), max(16, rate * 10 * seconds / 4)))
    ev = pool.to(device)
    ev = ev.subset(slice(0, n_eval))
    predict(net, ev.subset(slice(0, 8)))       # warm-up
    sync(device)
    t0 = time.perf_counter()
    predict(net, ev)
    sync(device)
    eval_rate = n_eval / (time.perf_counter() - t0)
    return {"device": device.type, "device_name": device_name(device), "batch": 10,
            "steps_per_s": rate, "samples_per_s": rate * 10, "eval_states_per_s": eval_rate,
            "measured_steps": runs[-1]["steps"], "measured_s": runs[-1]["seconds"], "runs": runs,
            "eval_states_measured": n_eval}


def plan_epochs(a, rate: dict, left_s: float, n_train: int, n_eval: int) -> dict:
    """Epochs per scenario that fit `left_s` at the measured rates: s2 first (up to 25), then s1 (up to 50)."""
    per_epoch = (n_train // 10) / rate["steps_per_s"] + (n_eval + a.holdout) / rate["eval_states_per_s"]
    usable = left_s * (1 - RESERVE)
    want = {"s2": a.epochs_s2, "s1": a.epochs_s1}
    epochs = {}
    for name in ORDER:
        fit = int(usable // per_epoch)
        epochs[name] = max(1 if name == ORDER[0] else 0, min(want[name], fit))   # at least one epoch of s2
        usable -= epochs[name] * per_epoch
    return {"epochs": epochs, "wanted": want, "estimated_epoch_s": per_epoch,
            "estimated_total_s": per_epoch * sum(epochs.values()), "budget_left_s_at_plan": left_s}


def curves_io(out: Path, name: str, rows: list[dict]) -> None:
    write_json(out / f"curves-{name}.json", rows)
    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    write_text(out / f"curves-{name}.csv", buf.getvalue())


def figure5(out: Path, curves: dict[str, list[dict]], meta: dict) -> str | None:
    """figure5.png: training and test accuracy per epoch for each scenario trained (the paper's Figure 5)."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from pipeline.artifacts.figures import save_png
    except ImportError as exc:                         # a bare GPU image: the curves are in the JSON/CSV
        print(f"figure5.png not written: {exc}")
        return None
    names = [n for n in ORDER if curves.get(n)]
    fig, axes = plt.subplots(1, max(1, len(names)), figsize=(6 * max(1, len(names)), 4.2), squeeze=False)
    for ax, name in zip(axes[0], names):
        rows = curves[name]
        e = [r["epoch"] for r in rows]
        ax.plot(e, [r["train_acc"] for r in rows], "o-", label="training (pending slots, during the epoch)")
        ax.plot(e, [r["test_accuracy_all_slots"] for r in rows], "s-", label="test, all 64 slots (paper's count)")
        ax.plot(e, [r["test_accuracy_pending"] for r in rows], "^--", label="test, pending slots")
        ax.set_ylim(0, 1.02)
        ax.set_xlabel("epoch")
        ax.set_ylabel("accuracy")
        ax.set_title(f"{name}: {meta[name]}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    save_png(fig, out / "figure5.png")
    return "figure5.png"


def main(argv=None) -> dict:
    a = parse(argv)
    t_start = time.perf_counter()
    deadline = t_start + a.budget_s
    device = torch.device(a.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit(f"--device cuda, but this torch ({torch.__version__}) sees no CUDA GPU; use --device cpu")
    overrides = {"train": {"preset": "paper", "device": device.type, "paper_hinge": a.hinge}}
    if a.threads is not None:
        overrides["train"]["threads"] = a.threads
    if not a.stop_rule:                                 # the paper trains a fixed number of epochs
        overrides["train"].update(patience=10 ** 9, target_accuracy=1.0)   # stops only at 100% held-out
    settings = load_settings(a.layout, overrides)
    grid, _ = build_layout(a.layout, settings)          # ingest and segment, in memory
    seg = segment(grid, settings.max_aisle_width)
    if not seg.ok:
        raise LayoutError(f"{a.layout}: segmentation failed: {'; '.join(seg.problems)}")
    frame = frame_of(grid)
    cfg = model_config(settings.train, frame.shape, len(grid.task_ids))
    ctx = {"settings": settings, "grid": grid, "frame": frame, "cfg": cfg, "regions": seg.regions}
    torch.set_num_threads(settings.train.threads)
    out = a.out
    out.mkdir(parents=True, exist_ok=True)
    scen = {s.name: s for s in settings.scenarios}
    n_train = {n: a.train_states or scen[n].train for n in ORDER}
    n_eval = {n: a.eval_states or scen[n].test for n in ORDER}
    about = {"torch": torch.__version__, "cuda": torch.version.cuda, "device": device.type,
             "device_name": device_name(device), "layout": grid.name, "parameters": None,
             "model_config": cfg.to_dict(), "hinge": a.hinge, "batch": 10, "lr": settings.train.paper_lr,
             "train_states": n_train, "eval_states": n_eval, "tiny": a.tiny}

    # 1. measure (or reuse a killed run's plan, whose schedule its checkpoints follow)
    plan_key = {k: about[k] for k in ("device", "layout", "model_config", "hinge", "lr", "train_states", "eval_states")}
    plan_key.update(epochs_wanted={"s2": a.epochs_s2, "s1": a.epochs_s1}, holdout=a.holdout, stop_rule=a.stop_rule,
                    seed=settings.seed)
    plan_key = json.loads(json.dumps(plan_key))         # as plan.json holds it (tuples become lists)
    old = read_json(out / "plan.json")
    if old is not None and old.get("key") == plan_key and not a.measure_only:
        plan, rates = old, old["measure"]
        print(f"resuming the plan in {out / 'plan.json'}: epochs {plan['epochs']}")
    else:
        rates = {"device": measure(ctx, device, a.measure_s)}
        if a.cpu_measure_s > 0:
            rates["cpu"] = rates["device"] if device.type == "cpu" else measure(ctx, torch.device("cpu"), a.cpu_measure_s)
        rates["torch"], rates["cuda"] = torch.__version__, torch.version.cuda
        write_json(out / "measure.json", rates)
        for k in ("device", "cpu"):
            if k in rates:
                r = rates[k]
                print(f"measured on {r['device_name']}: {r['steps_per_s']:.2f} steps/s at batch 10 "
                      f"({r['samples_per_s']:.1f} samples/s over {r['measured_steps']} steps), "
                      f"{r['eval_states_per_s']:.0f} test decisions/s")
        if a.measure_only:
            return {"measure": rates}
        plan = plan_epochs(a, rates["device"], deadline - time.perf_counter(), n_train["s2"], n_eval["s2"])
        plan.update(key=plan_key, measure=rates)
        write_json(out / "plan.json", plan)
    print(f"plan: {plan['epochs']} epochs (wanted {plan['wanted']}), about {plan['estimated_epoch_s']:.1f} s an epoch, "
          f"{plan['estimated_total_s']:.0f} s of {a.budget_s:g} s")

    # 2. train and evaluate, scenario 2 then scenario 1
    curves, results = {}, {}
    for name in ORDER:
        epochs = plan["epochs"][name]
        if epochs < 1:
            results[name] = {"epochs_run": 0, "skipped": "no time left in the budget"}
            continue
        sc = replace(scen[name], train=n_train[name], test=n_eval[name])
        states = draw(grid, sc, sc.train, settings.seed, "train")
        train_set = batchable(frame, states, grid)
        holdout = batchable(frame, draw(grid, sc, a.holdout, settings.seed, "eval", 1), grid)
        test_states = draw(grid, sc, sc.test, settings.seed, "eval", 0)
        torch.manual_seed(settings.seed)
        net = build_net(grid, seg.regions, frame, cfg)
        net.fit_input(train_set.x)                      # the stage's input standardisation
        net.to(device)
        about["parameters"] = n_params(net)
        fp = fingerprint("paper_gpu", settings.train, cfg.to_dict(), sc, epochs, a.holdout, settings.seed)
        ckpt = Checkpoint(out / f"checkpoint-{name}.pt")
        state = ckpt.load()
        done_epochs = state["epoch"] + 1 if state is not None and state.get("fingerprint") == fp else 0
        rows = [r for r in (read_json(out / f"curves-{name}.json") or []) if r["epoch"] <= done_epochs]
        print(f"{name} (V={sc.vehicles}, P={sc.pending}): {n_params(net):,} parameters, {len(train_set)} training "
              f"states, {len(test_states)} test states, {epochs} epochs on {about['device_name']}")
        stopped = None

        def on_epoch(epoch, history, final=False, rows=rows, net=net, test_states=test_states, name=name, epochs=epochs):
            t0 = time.perf_counter()
            m = evaluate_model(net, grid, frame, test_states, settings.seed)
            rows.append({"epoch": epoch, "loss": history["loss"][-1], "train_acc": history["train_acc"][-1],
                         "holdout_acc": history["holdout_acc"][-1],
                         "test_accuracy_all_slots": m["accuracy_all_slots"], "test_accuracy_pending": m["accuracy_pending"],
                         "tisa_model": m["tisa_model"], "tisa_oracle": m["tisa_oracle"], "tisa_std": m["tisa_std"],
                         "train_s": history["seconds"][-1], "eval_s": time.perf_counter() - t0})
            curves_io(out, name, rows)
            print(f"  {name} epoch {epoch}/{epochs}: loss {history['loss'][-1]:.4f}, train acc "
                  f"{history['train_acc'][-1]:.4f}, test acc {m['accuracy_all_slots']:.4f} (all slots) "
                  f"{m['accuracy_pending']:.4f} (pending), TISA {m['tisa_model']:.3f} (oracle {m['tisa_oracle']:.3f}, "
                  f"STD {m['tisa_std']:.3f}), {history['seconds'][-1] + rows[-1]['eval_s']:.1f} s", flush=True)
            last = history["seconds"][-1] + rows[-1]["eval_s"]
            if not final and epoch < epochs and time.perf_counter() + last > deadline:
                raise OutOfTime(f"after epoch {epoch}: the next epoch (~{last:.0f} s) would end past the budget")

        t0 = time.perf_counter()
        if done_epochs and (not rows or rows[-1]["epoch"] < done_epochs):
            # killed between the checkpoint and the curves of its epoch: test the checkpoint's model now
            net.load_state_dict(state["model"])
            on_epoch(done_epochs, state["history"], final=True)
        try:
            train_scenario(net, train_set, holdout, settings.train, cfg.preset, ckpt, fp, epochs,
                           on_epoch=on_epoch, progress=False)
        except OutOfTime as exc:
            stopped = str(exc)
            print(f"  {name}: stopped {stopped}; the checkpoint resumes it")
        curves[name] = rows
        save_model(net, cfg, out / f"model-{name}.pt", {"scenario": name, "pending": sc.pending,
                                                      "vehicles": sc.vehicles, "fingerprint": fp,
                                                      "epochs": rows[-1]["epoch"]})
        last = rows[-1]
        results[name] = {"vehicles": sc.vehicles, "pending": sc.pending, "epochs_run": last["epoch"],
                         "epochs_planned": epochs, "paper_epochs": PAPER_EPOCHS[name],
                         "accuracy_all_slots": last["test_accuracy_all_slots"],
                         "accuracy_pending": last["test_accuracy_pending"], "tisa_model": last["tisa_model"],
                         "tisa_oracle": last["tisa_oracle"], "tisa_std": last["tisa_std"],
                         "final_loss": last["loss"], "seconds": time.perf_counter() - t0,
                         "stopped_by_budget": stopped, "model": f"model-{name}.pt"}
        if stopped:
            for later in ORDER[ORDER.index(name) + 1:]:
                results[later] = {"epochs_run": 0, "skipped": "budget spent"}
            break
    meta = {n: f"V={scen[n].vehicles}, P={scen[n].pending}, hinge over {a.hinge} slots" for n in ORDER}
    fig = figure5(out, curves, meta)
    summary = {**about, "budget_s": a.budget_s, "wall_s": time.perf_counter() - t_start, "plan": plan["epochs"],
               "measure": {k: {kk: v[kk] for kk in ("device_name", "steps_per_s", "samples_per_s", "eval_states_per_s")}
                           for k, v in rates.items() if isinstance(v, dict)},
               "scenarios": results, "figure": fig}
    write_json(out / "results.json", summary)
    print(f"wrote {out}: results.json, curves, {fig or 'no figure'}, models; {summary['wall_s']:.0f} s in all")
    return summary


if __name__ == "__main__":
    main()
