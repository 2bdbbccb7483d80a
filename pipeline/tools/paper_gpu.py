"""The paper's own network trained to length, sized to a time budget: `make paper-gpu`.

    python -m pipeline.tools.paper_gpu --device cuda --budget-s 600 --out artifacts/paper_gpu
    python -m pipeline.tools.paper_gpu --tiny --device cpu --out /tmp/paper_gpu_tiny     # the same run, seconds long

Run from the repository root (make paper-gpu does), where Python finds the package without an install.

On layouts/paper_two_aisle (ingested and segmented in memory by artifacts.derived, no artifacts
needed), with the paper preset as the train stage builds it (core.learn.model_config: gate bias -2,
batch 10, the hinge over all 64 slots, AdamW at train.paper_lr on a one-cycle schedule) and through
the stage's own loop (core.learn.train_scenario, checkpoints included):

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
import time
from dataclasses import dataclass, replace
from pathlib import Path

import torch

from ..artifacts import paths
from ..artifacts.atomic import read_json, write_json, write_text
from ..artifacts.checkpoint import Checkpoint
from ..artifacts.derived import grid_and_regions
from ..artifacts.models import save_model
from ..config import Scenario, Settings, load_settings
from ..core.batching import batchable
from ..core.learn import build_net, fingerprint, model_config, predict, train_scenario
from ..core.metrics import evaluate_model
from ..core.model import n_params
from ..core.states import draw, frame_of

ROOT = Path(__file__).resolve().parents[2]      # the repository: the defaults of --layout and --out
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


@dataclass
class Run:
    """What every phase of a run reads: its arguments, device and deadline, and the layout built in memory."""
    a: argparse.Namespace
    device: torch.device
    deadline: float                      # time.perf_counter() seconds
    settings: Settings                   # the layout's, with the paper preset on the device
    grid: object                         # core.grid.Layout
    regions: object                      # (H, W) aisle regions
    frame: object                        # core.states.Frame
    cfg: object                          # core.model.ModelConfig
    scenarios: dict[str, Scenario]       # by name, with --train-states / --eval-states as their train / test


def parse(argv):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--layout", type=Path, default=ROOT / "layouts" / "paper_two_aisle")
    p.add_argument("--out", type=Path, default=paths.paper_gpu_dir(ROOT / "artifacts"))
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


def paper_settings(a, device: torch.device) -> Settings:
    """The layout's settings with the paper preset on `device`, trained for fixed epochs unless --stop-rule."""
    overrides = {"train": {"preset": "paper", "device": device.type, "paper_hinge": a.hinge}}
    if a.threads is not None:
        overrides["train"]["threads"] = a.threads
    if not a.stop_rule:                                 # the paper trains a fixed number of epochs
        overrides["train"].update(patience=10 ** 9, target_accuracy=1.0)   # stops only at 100% held-out
    return load_settings(a.layout, overrides)


def prepare(a, device: torch.device, deadline: float) -> Run:
    """The run's settings, and the layout ingested and segmented in memory, with the paper net's config."""
    settings = paper_settings(a, device)
    grid, regions = grid_and_regions(a.layout, settings)
    frame = frame_of(grid)
    cfg = model_config(settings.train, frame.shape, len(grid.task_ids))
    scenarios = {s.name: replace(s, train=a.train_states or s.train, test=a.eval_states or s.test)
                 for s in settings.scenarios if s.name in ORDER}
    return Run(a, device, deadline, settings, grid, regions, frame, cfg, scenarios)


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def device_name(device: torch.device) -> str:
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    import platform
    return f"CPU ({platform.processor() or platform.machine()}, {torch.get_num_threads()} torch threads)"


def about_run(run: Run) -> dict:
    """What results.json says the run was (its "parameters" filled in once a net is built)."""
    a, settings = run.a, run.settings
    return {"torch": torch.__version__, "cuda": torch.version.cuda, "device": run.device.type,
            "device_name": device_name(run.device), "layout": run.grid.name, "parameters": None,
            "model_config": run.cfg.to_dict(), "hinge": a.hinge, "batch": 10, "lr": settings.train.paper_lr,
            "train_states": {n: run.scenarios[n].train for n in ORDER},
            "eval_states": {n: run.scenarios[n].test for n in ORDER}, "tiny": a.tiny}


def measure(run: Run, device: torch.device, seconds: float) -> dict:
    """Training steps/s and test decisions/s of the paper net on `device`, through train_scenario itself.

    A first short run (2 steps) warms the device up and gives a first rate; a second one is sized to
    take about `seconds` at that rate (at least 2 steps) and gives the figure."""
    settings, grid, frame = run.settings, run.grid, run.frame
    sc = next(s for s in settings.scenarios if s.name == ORDER[0])
    train = replace(settings.train, device=device.type)
    torch.manual_seed(settings.seed)
    net = build_net(grid, run.regions, frame, run.cfg)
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
    eval_rate, n_eval = decision_rate(net, pool, device, rate, seconds)
    return {"device": device.type, "device_name": device_name(device), "batch": 10,
            "steps_per_s": rate, "samples_per_s": rate * 10, "eval_states_per_s": eval_rate,
            "measured_steps": runs[-1]["steps"], "measured_s": runs[-1]["seconds"], "runs": runs,
            "eval_states_measured": n_eval}


def decision_rate(net, pool, device: torch.device, rate: float, seconds: float) -> tuple[float, int]:
    """(test decisions/s, states timed): what the per-epoch evaluation costs, in batches of predict's 2048."""
    n_eval = int(min(len(pool), max(16, rate * 10 * seconds / 4)))
    ev = pool.to(device)
    ev = ev.subset(slice(0, n_eval))
    predict(net, ev.subset(slice(0, 8)))       # warm-up
    sync(device)
    t0 = time.perf_counter()
    predict(net, ev)
    sync(device)
    return n_eval / (time.perf_counter() - t0), n_eval


def measure_rates(run: Run) -> dict:
    """measure.json: the rates on the device and on the CPU (unless --cpu-measure-s 0), printed."""
    a, device = run.a, run.device
    rates = {"device": measure(run, device, a.measure_s)}
    if a.cpu_measure_s > 0:
        rates["cpu"] = rates["device"] if device.type == "cpu" else measure(run, torch.device("cpu"), a.cpu_measure_s)
    rates["torch"], rates["cuda"] = torch.__version__, torch.version.cuda
    write_json(paths.measure_json(a.out), rates)
    for k in ("device", "cpu"):
        if k in rates:
            r = rates[k]
            print(f"measured on {r['device_name']}: {r['steps_per_s']:.2f} steps/s at batch 10 "
                  f"({r['samples_per_s']:.1f} samples/s over {r['measured_steps']} steps), "
                  f"{r['eval_states_per_s']:.0f} test decisions/s")
    return rates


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


def plan_key(run: Run, about: dict) -> dict:
    """What a plan.json must have been made for to be reused: the same net, data, schedule and seed."""
    a = run.a
    key = {k: about[k] for k in ("device", "layout", "model_config", "hinge", "lr", "train_states", "eval_states")}
    key.update(epochs_wanted={"s2": a.epochs_s2, "s1": a.epochs_s1}, holdout=a.holdout, stop_rule=a.stop_rule,
               seed=run.settings.seed)
    return json.loads(json.dumps(key))                  # as plan.json holds it (tuples become lists)


def plan_run(run: Run, about: dict) -> tuple[dict | None, dict]:
    """(plan, rates): a killed run's plan.json when it was made for this run (its checkpoints follow its
    schedule), else measured and planned afresh into measure.json and plan.json; no plan with --measure-only."""
    a = run.a
    key = plan_key(run, about)
    old = read_json(paths.plan_json(a.out))
    if old is not None and old.get("key") == key and not a.measure_only:
        print(f"resuming the plan in {paths.plan_json(a.out)}: epochs {old['epochs']}")
        return old, old["measure"]
    rates = measure_rates(run)
    if a.measure_only:
        return None, rates
    s2 = run.scenarios["s2"]
    plan = plan_epochs(a, rates["device"], run.deadline - time.perf_counter(), s2.train, s2.test)
    plan.update(key=key, measure=rates)
    write_json(paths.plan_json(a.out), plan)
    return plan, rates


def curves_io(out: Path, name: str, rows: list[dict]) -> None:
    write_json(paths.curves_json(out, name), rows)
    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    write_text(paths.curves_csv(out, name), buf.getvalue())


def epoch_tester(run: Run, name: str, epochs: int, net, test_states, rows: list[dict]):
    """train_scenario's on_epoch: test the net on the fresh states, add the epoch's row to the curves and write
    them; OutOfTime when the next epoch would end past the deadline (not after the `final` one)."""
    def on_epoch(epoch, history, final=False):
        t0 = time.perf_counter()
        m = evaluate_model(net, run.grid, run.frame, test_states, run.settings.seed)
        rows.append({"epoch": epoch, "loss": history["loss"][-1], "train_acc": history["train_acc"][-1],
                     "holdout_acc": history["holdout_acc"][-1],
                     "test_accuracy_all_slots": m["accuracy_all_slots"], "test_accuracy_pending": m["accuracy_pending"],
                     "tisa_model": m["tisa_model"], "tisa_oracle": m["tisa_oracle"], "tisa_std": m["tisa_std"],
                     "train_s": history["seconds"][-1], "eval_s": time.perf_counter() - t0})
        curves_io(run.a.out, name, rows)
        print(f"  {name} epoch {epoch}/{epochs}: loss {history['loss'][-1]:.4f}, train acc "
              f"{history['train_acc'][-1]:.4f}, test acc {m['accuracy_all_slots']:.4f} (all slots) "
              f"{m['accuracy_pending']:.4f} (pending), TISA {m['tisa_model']:.3f} (oracle {m['tisa_oracle']:.3f}, "
              f"STD {m['tisa_std']:.3f}), {history['seconds'][-1] + rows[-1]['eval_s']:.1f} s", flush=True)
        last = history["seconds"][-1] + rows[-1]["eval_s"]
        if not final and epoch < epochs and time.perf_counter() + last > run.deadline:
            raise OutOfTime(f"after epoch {epoch}: the next epoch (~{last:.0f} s) would end past the budget")
    return on_epoch


def resume_point(out: Path, name: str, fp: str):
    """(checkpoint, its state or None, epochs done, the curve rows of those epochs) of scenario `name`."""
    ckpt = Checkpoint(paths.paper_checkpoint(out, name))
    state = ckpt.load()
    done_epochs = state["epoch"] + 1 if state is not None and state.get("fingerprint") == fp else 0
    rows = [r for r in (read_json(paths.curves_json(out, name)) or []) if r["epoch"] <= done_epochs]
    return ckpt, state, done_epochs, rows


def paper_net(run: Run, sc: Scenario, about: dict):
    """(training set, held-out set, test states, the paper net fitted to the training set's inputs, on the device)."""
    grid, frame, seed = run.grid, run.frame, run.settings.seed
    train_set = batchable(frame, draw(grid, sc, sc.train, seed, "train"), grid)
    holdout = batchable(frame, draw(grid, sc, run.a.holdout, seed, "eval", 1), grid)
    test_states = draw(grid, sc, sc.test, seed, "eval", 0)
    torch.manual_seed(seed)
    net = build_net(grid, run.regions, frame, run.cfg)
    net.fit_input(train_set.x)                      # the stage's input standardisation
    net.to(run.device)
    about["parameters"] = n_params(net)
    return train_set, holdout, test_states, net


def run_scenario(run: Run, name: str, epochs: int, about: dict) -> tuple[list[dict], dict]:
    """(curve rows, result) of scenario `name` trained up to `epochs` epochs from its checkpoint, tested after each."""
    a, sc = run.a, run.scenarios[name]
    train_set, holdout, test_states, net = paper_net(run, sc, about)
    fp = fingerprint("paper_gpu", run.settings.train, run.cfg.to_dict(), sc, epochs, a.holdout, run.settings.seed)
    ckpt, state, done_epochs, rows = resume_point(a.out, name, fp)
    print(f"{name} (V={sc.vehicles}, P={sc.pending}): {n_params(net):,} parameters, {len(train_set)} training "
          f"states, {len(test_states)} test states, {epochs} epochs on {about['device_name']}")
    stopped = None
    on_epoch = epoch_tester(run, name, epochs, net, test_states, rows)
    t0 = time.perf_counter()
    if done_epochs and (not rows or rows[-1]["epoch"] < done_epochs):
        # killed between the checkpoint and the curves of its epoch: test the checkpoint's model now
        net.load_state_dict(state["model"])
        on_epoch(done_epochs, state["history"], final=True)
    try:
        train_scenario(net, train_set, holdout, run.settings.train, run.cfg.preset, ckpt, fp, epochs,
                       on_epoch=on_epoch, progress=False)
    except OutOfTime as exc:
        stopped = str(exc)
        print(f"  {name}: stopped {stopped}; the checkpoint resumes it")
    save_model(net, run.cfg, paths.scenario_model(a.out, name), {"scenario": name, "pending": sc.pending,
                                                                 "vehicles": sc.vehicles, "fingerprint": fp,
                                                                 "epochs": rows[-1]["epoch"]})
    last = rows[-1]
    return rows, {"vehicles": sc.vehicles, "pending": sc.pending, "epochs_run": last["epoch"],
                  "epochs_planned": epochs, "paper_epochs": PAPER_EPOCHS[name],
                  "accuracy_all_slots": last["test_accuracy_all_slots"],
                  "accuracy_pending": last["test_accuracy_pending"], "tisa_model": last["tisa_model"],
                  "tisa_oracle": last["tisa_oracle"], "tisa_std": last["tisa_std"],
                  "final_loss": last["loss"], "seconds": time.perf_counter() - t0,
                  "stopped_by_budget": stopped, "model": paths.model_file(name)}


def run_scenarios(run: Run, plan: dict, about: dict) -> tuple[dict, dict]:
    """(curves, results) by scenario: scenario 2 then scenario 1, each for its planned epochs; once the budget
    stops one, the later ones are skipped."""
    curves, results = {}, {}
    for name in ORDER:
        epochs = plan["epochs"][name]
        if epochs < 1:
            results[name] = {"epochs_run": 0, "skipped": "no time left in the budget"}
            continue
        curves[name], results[name] = run_scenario(run, name, epochs, about)
        if results[name]["stopped_by_budget"]:
            for later in ORDER[ORDER.index(name) + 1:]:
                results[later] = {"epochs_run": 0, "skipped": "budget spent"}
            break
    return curves, results


def figure5(out: Path, curves: dict[str, list[dict]], meta: dict) -> str | None:
    """figure5.png: training and test accuracy per epoch for each scenario trained (the paper's Figure 5)."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from ..artifacts.figures import save_png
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
    save_png(fig, paths.figure5_png(out))
    return paths.FIGURE5_PNG


def write_results(run: Run, about: dict, plan: dict, rates: dict, curves: dict, results: dict, t_start: float) -> dict:
    """figure5.png and results.json; returns what results.json holds."""
    a = run.a
    meta = {n: f"V={run.scenarios[n].vehicles}, P={run.scenarios[n].pending}, hinge over {a.hinge} slots" for n in ORDER}
    fig = figure5(a.out, curves, meta)
    summary = {**about, "budget_s": a.budget_s, "wall_s": time.perf_counter() - t_start, "plan": plan["epochs"],
               "measure": {k: {kk: v[kk] for kk in ("device_name", "steps_per_s", "samples_per_s", "eval_states_per_s")}
                           for k, v in rates.items() if isinstance(v, dict)},
               "scenarios": results, "figure": fig}
    write_json(paths.results_json(a.out), summary)
    print(f"wrote {a.out}: results.json, curves, {fig or 'no figure'}, models; {summary['wall_s']:.0f} s in all")
    return summary


def main(argv=None) -> dict:
    a = parse(argv)
    t_start = time.perf_counter()
    device = torch.device(a.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit(f"--device cuda, but this torch ({torch.__version__}) sees no CUDA GPU; use --device cpu")
    run = prepare(a, device, deadline=t_start + a.budget_s)
    torch.set_num_threads(run.settings.train.threads)
    a.out.mkdir(parents=True, exist_ok=True)
    about = about_run(run)
    # 1. measure (or reuse a killed run's plan, whose schedule its checkpoints follow)
    plan, rates = plan_run(run, about)
    if plan is None:
        return {"measure": rates}
    print(f"plan: {plan['epochs']} epochs (wanted {plan['wanted']}), about {plan['estimated_epoch_s']:.1f} s an epoch, "
          f"{plan['estimated_total_s']:.0f} s of {a.budget_s:g} s")
    # 2. train and evaluate, scenario 2 then scenario 1
    curves, results = run_scenarios(run, plan, about)
    # 3. the figure and the results
    return write_results(run, about, plan, rates, curves, results, t_start)


if __name__ == "__main__":
    main()
