"""Retrain: the promoted model keeps learning from the states it meets itself (DAgger, the oracle the teacher).

Reads:  artifacts/<layout>/{layout.npz, segment.npz, promoted/}, decision logs (`--logs`, MCAP
        /decisions) or none (then the simulator rolls the promoted model out)
Writes: artifacts/<layout>/retrain/round-<k>/{gathered.npz, attributed.npz, selected.npz, heldout.npz,
        train/<s>/{checkpoint.pt, head-checkpoint.pt}, model-<s>.pt, eval.json, result.json}, retrain/run.json,
        promoted/ (when the candidate passes), logs/retrain-*.mcap

One round: gather states (the logged decisions' states, or the promoted model's roll-out shifts over
`retrain.rollout_rates` x `rollout_fleets`); score them with the promoted model and keep the `budget`
least confident (softmax margin of the two best pending tasks) plus a `random_share`, or a uniform
draw (`select: random`), both among the states with a choice (a state with one pending task carries
no gradient, so labelling it is wasted); label them with the oracle; fine-tune the promoted weights
on every round's selected states so far plus `replay` of the original training states (a network that
reads attributes: its attribute head then alone, `head_epochs`, on the logged states with attributes,
whole, labelled by the extended rule, plus as many replayed ones with attributes drawn); evaluate on the
standard test states (reading attributes, also on states with them, against the extended rule) and on
held-out on-policy states (roll-outs of the promoted model on other seeds); gate: every
bar of the gate stage, no regression beyond noise on either set, and a gain beyond `improve_z` paired
standard errors on at least one (a tie on both is never promoted); promote.

Each step's output is a file of its round, written atomically, so a killed run, rerun with the same
arguments, continues at the first missing step (the fine-tune from its per-epoch checkpoint).
"""
from __future__ import annotations

import dataclasses
import json
import shutil
import time
from pathlib import Path

import numpy as np
import torch

from ..artifacts import paths
from ..artifacts.atomic import read_json, write_json
from ..artifacts.begin import begin
from ..artifacts.card import model_card
from ..artifacts.checkpoint import Checkpoint
from ..artifacts.lock import layout_lock
from ..artifacts.models import load_model, save_model
from ..artifacts.npz import load_layout, load_regions, save_npz
from ..artifacts.policy import ensure_derived, load_policy, promote_exported
from ..artifacts.promotion import read_card, verify_weights
from ..artifacts.provenance import provenance
from ..audit import decision_logs, read_log, sha256_file
from ..audit.codehash import code_sha256
from ..config import LayoutError
from ..core.attrhead import HEAD_STATES, only_the_head_trains, reads_attributes, train_head_alone
from ..core.attributes import Hierarchy
from ..core.dagger import (HIST_BINS, Mixed, Pool, concat, confidences, decide, fine_tune_config, head_selection,
                           head_sets, histogram, oracle_labels, pools_from_decisions, replay_pool, selection, with_choice)
from ..core.learn import accuracy, fingerprint, seed_text, train_scenario
from ..core.metrics import accuracy_by_class, eval_states, evaluate_model, promoted_metrics
from ..core.policy import ModelPolicy
from ..sim.rollout import rollouts
from ..core.recipe import draws_fresh, gather_seeds, heldout_seeds, networks
from ..core.states import frame_of


# ---------------------------------------------------------------- gathering

def read_logs(files: list[Path], grid, settings, named: set,
              whole: bool = False) -> tuple[list[Pool], list[dict], list[Pool]]:
    """(pools, sources, with `whole` the states with attributes whole: core.dagger.pools_from_decisions) of every
    log's decisions. A file named on the command line without decisions is an error; one found in a folder (a
    stage's audit log) is skipped."""
    pools, sources, wholes, reach, rule = [], [], [], settings.reach, Hierarchy(grid, settings)
    for f in files:
        try:
            log = read_log(f)
        except OSError as exc:
            raise LayoutError(f"{f}: cannot read ({exc.strerror or exc}); expected a decision log") from None
        except ValueError as exc:
            raise LayoutError(f"{exc}; expected a decision log (MCAP with a /decisions topic)") from None
        decisions = log["messages"].get("/decisions", [])
        if not decisions:
            if f in named:
                raise LayoutError(f"{f}: no /decisions messages (topics: {', '.join(sorted(log['topics'])) or 'none'}); "
                                  f"expected a log of dispatch, serve or simulate --policy model")
            continue
        narrow, full = pools_from_decisions(f, decisions, grid, reach, len(sources), rule, whole)
        pools.append(narrow)
        wholes += [full] if whole else []
        sources.append({"kind": "log", "path": str(f), "sha256": sha256_file(f), "states": len(decisions), "complete": log["complete"]})
    if not pools:
        raise LayoutError(f"{', '.join(map(str, files))}: no /decisions messages in any of them; expected decision logs")
    return pools, sources, wholes


# ---------------------------------------------------------------- the run

def run(layout_dir, artifacts_root=None, logs: list[Path] | None = None, overrides: dict | None = None,
        progress: bool = True) -> dict:
    """`retrain LAYOUT [--logs ...] [--rounds K] [--select ...] [--budget N]`; returns the rounds' results.
    `overrides`: the command line's settings (config.flags.overrides: {"retrain": {"rounds": 2}})."""
    layout_dir = Path(layout_dir)
    settings, out, log = begin("retrain", layout_dir, Path(artifacts_root or "artifacts"), overrides,
                               extra_config={"logs": [str(p) for p in logs or []]})
    threads = torch.get_num_threads()
    torch.set_num_threads(settings.retrain.threads)
    try:
        with log, layout_lock(out, "retrain"):
            return {"rounds": rounds_of(layout_dir, out, settings, logs, log, progress)}
    finally:
        torch.set_num_threads(threads)


def rounds_of(layout_dir: Path, out: Path, settings, logs, log, progress: bool) -> list[dict]:
    """The run inside its log and the layout's lock: resume or start, then every round."""
    r = settings.retrain
    promoted = paths.promoted_dir(out)
    if not paths.card_json(promoted).is_file():
        raise LayoutError(f"{promoted}: no promoted model to retrain; expected one from `make layout LAYOUT=...`")
    ensure_derived(layout_dir, out, settings, log)
    grid = load_layout(paths.layout_npz(out))
    regions = load_regions(out)
    frame = frame_of(grid)
    # never this run's own log (a --logs folder may be the layout's logs/): it grows while the run goes
    files = [f for f in decision_logs(logs) if f.resolve() != log.path.resolve()] if logs else []
    named = {Path(p) for p in logs or [] if Path(p).is_file()}
    # The request: a rerun of the same one (a killed run) continues; another starts after the kept rounds.
    request = fingerprint(r, [(str(f), sha256_file(f)) for f in files], settings.seed,
                          seed_text(settings.train, settings.train.preset), [dataclasses.asdict(s) for s in settings.scenarios])
    paths.retrain_dir(out).mkdir(parents=True, exist_ok=True)
    state = read_json(paths.retrain_run(out)) or {}
    kept = sorted(paths.round_number(p) for p in paths.rounds(out) if paths.result_json(p).is_file())
    for p in paths.rounds(out):                        # a round another request left unfinished
        if not paths.result_json(p).is_file() and not (state.get("request") == request and not state.get("done")):
            shutil.rmtree(p)
    if state.get("request") == request and not state.get("done"):
        first = state["first_round"]
        if progress:
            print(f"retrain {grid.name}: resuming the run that started at round {first}")
    else:
        first = (kept[-1] + 1) if kept else 1
        write_json(paths.retrain_run(out), {"request": request, "first_round": first, "rounds": r.rounds, "done": False})
    plan = None
    if not files:
        from ..sim.run import load_plan
        plan = load_plan(out, settings, str(layout_dir / "tasks.yaml"))
    results = [one_round(k, layout_dir, out, settings, grid, regions, frame, files, named, plan, log, progress)
               for k in range(first, first + r.rounds)]
    write_json(paths.retrain_run(out), {"request": request, "first_round": first, "rounds": r.rounds, "done": True})
    log.metrics({f"round-{res['round']:03d}": {k: v for k, v in res.items() if k not in ("checks", "gains")}
                 for res in results})                    # a mapping: inspect prints one figure per line
    return results


# ---------------------------------------------------------------- one round, one function per step

@dataclasses.dataclass
class Round:
    """What every step of round `k` reads: its folder, the layout, and (once loaded) the promoted model."""
    k: int
    dir: Path                       # artifacts/<layout>/retrain/round-<k>/
    out: Path                       # artifacts/<layout>/
    layout_dir: Path
    settings: object
    grid: object
    regions: np.ndarray
    frame: object
    log: object
    progress: bool
    card: dict | None = None        # the promoted model's card
    model: ModelPolicy | None = None

    @property
    def promoted(self) -> Path:
        return paths.promoted_dir(self.out)

    @property
    def topic(self) -> str:
        return f"/retrain/round-{self.k:03d}"

    @property
    def incumbent(self) -> dict:
        """The promoted weights' SHA-256 by file name."""
        return dict(sorted(self.card["weights"].items()))

    def say(self, text: str) -> None:
        if self.progress:
            print(f"retrain {self.grid.name} round {self.k}{text}")


def one_round(k: int, layout_dir: Path, out: Path, settings, grid, regions, frame, files, named, plan, log,
              progress: bool) -> dict:
    """Round k; each step's output is a file of the round, so a rerun continues at the first one missing."""
    rnd = Round(k, paths.round_dir(out, k), out, layout_dir, settings, grid, regions, frame, log, progress)
    if (done := resumed(rnd)) is not None:
        return done
    t0 = time.perf_counter()
    rnd.card = read_card(rnd.promoted)
    verify_weights(rnd.promoted, rnd.card)                  # the weights the card names, before anything loads them
    rnd.model = load_policy(rnd.out, rnd.grid, rnd.promoted)
    gathered, conf, sources = gather(rnd, files, named, plan)
    chosen = selection(gathered, conf, settings.retrain, settings.seed, k)
    selected = label(rnd, gathered, conf, chosen)
    log_gathering(rnd, gathered, conf, chosen, sources)
    heldout = heldout_states(rnd, plan)
    candidates, fine_tuned, aggregated = fine_tune(rnd, heldout)
    ev = measure(rnd, candidates, heldout)
    decision = decide(ev, settings)
    card = retrain_card(rnd, decision, ev, sources, selected, len(aggregated)) if decision["promoted"] else None
    sizes = {"gathered": len(gathered), "selected": len(chosen), "labelled": len(chosen),
             "aggregated": len(aggregated), "sources": len(sources)}
    return conclude(rnd, decision, card, candidates, sizes, fine_tuned, t0)


def resumed(rnd: Round) -> dict | None:
    """The round's result when an earlier run finished it (result.json) or decided it (decision.json, then
    promoted here if it must be); None when it is still to run."""
    if paths.result_json(rnd.dir).is_file():
        result = read_json(paths.result_json(rnd.dir))
        rnd.say(f": done before ({'promoted' if result['promoted'] else 'kept'})")
        return result
    rnd.dir.mkdir(parents=True, exist_ok=True)
    if paths.decision_json(rnd.dir).is_file():
        return finish(rnd, read_json(paths.decision_json(rnd.dir)))
    return None


def gather(rnd: Round, files: list[Path], named: set, plan) -> tuple[Pool, np.ndarray, list[dict]]:
    """1. Gather: (states, (N,) the promoted model's confidence on each, their sources): the logged
    decisions' states, or the model's roll-out shifts on the round's gathering seeds. Once: gathered.npz
    and sources.json."""
    rd, r = rnd.dir, rnd.settings.retrain
    meta = read_json(paths.sources_json(rd))
    if meta is None or not paths.gathered_npz(rd).is_file():
        whole = head_learns(rnd)
        if files:
            pools, sources, wholes = read_logs(files, rnd.grid, rnd.settings, named, whole)
        else:
            pools, sources, wholes = rollouts(plan, rnd.settings, rnd.model, gather_seeds(rnd.k, r.rollout_seeds), 0,
                                              rnd.progress, whole)
        if whole:                                   # before gathered.npz: a rerun that finds that finds this too
            save_npz(paths.attributed_npz(rd), head_selection(concat(wholes), rnd.settings, rnd.k).arrays())
        gathered = concat(pools)
        conf = confidences(rnd.model, rnd.grid, gathered)
        save_npz(paths.gathered_npz(rd), {**gathered.arrays(), "confidence": conf})
        write_json(paths.sources_json(rd), {"sources": sources, "incumbent": rnd.incumbent})
        meta = read_json(paths.sources_json(rd))
    with np.load(paths.gathered_npz(rd), allow_pickle=False) as z:
        return Pool.of(z), z["confidence"], meta["sources"]


def label(rnd: Round, gathered: Pool, conf: np.ndarray, chosen: np.ndarray) -> Pool:
    """3. Label (after 2., core.dagger.selection): the selected states with the oracle's choice and the
    model's confidence on each. Once: selected.npz."""
    selected = gathered.take(chosen)
    if not paths.selected_npz(rnd.dir).is_file():
        y, _ = oracle_labels(rnd.grid, selected)
        save_npz(paths.selected_npz(rnd.dir), {**selected.arrays(), "oracle": y, "confidence": conf[chosen]})
    return selected


def log_gathering(rnd: Round, gathered: Pool, conf: np.ndarray, chosen: np.ndarray, sources: list[dict]) -> None:
    """What was gathered, selected and labelled: on the log's /retrain/round-<k>/gather and to stdout."""
    r = rnd.settings.retrain
    forced = len(gathered) - len(with_choice(gathered))           # one pending task: left out
    rnd.log.log(rnd.topic + "/gather", {"stage": "retrain", "metrics": {
        "round": rnd.k, "gathered": len(gathered), "forced": forced, "selected": len(chosen), "labelled": len(chosen),
        "select": r.select, "confidence_bins": [i / HIST_BINS for i in range(HIST_BINS + 1)],
        "confidence_histogram": histogram(conf), "selected_confidence_histogram": histogram(conf[chosen]),
        "confidence_mean": float(conf.mean()) if len(conf) else None,
        "sources": sources}}, "pipeline.Metrics")
    rnd.say(f": gathered {len(gathered)} states from {len(sources)} sources ({forced} with one pending task, "
            f"left out), selected and labelled {len(chosen)} ({r.select}); confidence mean {conf.mean():.3f}, "
            f"of the selected {conf[chosen].mean():.3f}")


def heldout_states(rnd: Round, plan) -> Mixed:
    """The held-out on-policy states: the promoted model's roll-outs on the round's held-out seeds (also
    when the round gathers from logs). Once: heldout.npz."""
    if not paths.heldout_npz(rnd.dir).is_file():
        if plan is None:
            from ..sim.run import load_plan
            plan = load_plan(rnd.out, rnd.settings, str(rnd.layout_dir / "tasks.yaml"))
        seeds = heldout_seeds(rnd.k, rnd.settings.retrain.heldout_seeds)
        pools, _, _ = rollouts(plan, rnd.settings, rnd.model, seeds, 0, rnd.progress)
        save_npz(paths.heldout_npz(rnd.dir), concat(pools).arrays())
    return Mixed(rnd.grid, rnd.frame, Pool.load(paths.heldout_npz(rnd.dir)))


def fine_tune(rnd: Round, heldout: Mixed) -> tuple[dict[str, Path], dict, Pool]:
    """4. Fine-tune: every round's selected states so far (aggregated) plus a replay of the original
    training states, one network per trained scenario (core.recipe.networks). Returns (candidate model
    path per scenario, what each network was fine-tuned on, the aggregated states)."""
    aggregated = concat([Pool.load(p) for p in paths.selected_files(rnd.out)])   # every round's so far, this one's too
    candidates, fine_tuned = {}, {}
    for sc, served in networks(rnd.settings):
        fine_tuned[sc.name], models = fine_tune_network(rnd, sc, served, aggregated, heldout)
        candidates.update(models)
    return candidates, fine_tuned, aggregated


def fine_tune_network(rnd: Round, sc, served: list, aggregated: Pool, heldout: Mixed) -> tuple[dict, dict]:
    """The promoted network of scenario `sc`, fine-tuned (resuming from its per-epoch checkpoint) and saved
    as the candidate of every scenario it serves: (its fine-tune's figures, {scenario: model path})."""
    settings, r, grid, frame = rnd.settings, rnd.settings.retrain, rnd.grid, rnd.frame
    inc_path = paths.scenario_model(rnd.promoted, sc.name)
    if not inc_path.is_file():
        raise LayoutError(f"{inc_path}: missing; expected a promoted model for scenario {sc.name}")
    net, cfg, _ = load_model(inc_path, grid, rnd.regions, frame)
    if settings.train.share:
        part = aggregated
    else:                                          # each network learns the states it decides
        part = aggregated.take(np.flatnonzero(rnd.model.scenario_of((aggregated.pending >= 0).sum(1)) == sc.pending))
    replay = replay_pool(grid, sc, settings, rnd.k, over_mixes=draws_fresh(settings.train, cfg.preset))
    train_set = Mixed(grid, frame, concat([part, replay]), depth=max(s.pending for s in settings.scenarios))
    tcfg = fine_tune_config(settings)
    fp = fingerprint(sha256_file(inc_path), [sha256_file(p) for p in paths.selected_files(rnd.out)],
                     seed_text(tcfg, cfg.preset), r.fine_tune_epochs, r.replay, rnd.k)
    sc_dir = paths.train_dir(rnd.dir, sc.name)
    sc_dir.mkdir(parents=True, exist_ok=True)
    rnd.say(f": fine-tune {sc.name} on {len(part)} retrain + {len(replay)} original states, "
            f"{r.fine_tune_epochs} epochs")
    t_ft = time.perf_counter()
    if reads_attributes(net):                      # the narrowed states carry no attributes: nothing for the head
        only_the_head_trains(net, head=False)
    train_scenario(net, train_set, heldout, tcfg, cfg.preset, Checkpoint(paths.checkpoint_pt(sc_dir)), fp,
                   r.fine_tune_epochs, progress=rnd.progress, code=code_sha256("pipeline.stages.retrain"),
                   on_epoch=lambda e, h, t=rnd.topic: rnd.log.progress(t + "/train", e, loss=h["loss"][-1],
                                                                      train_acc=h["train_acc"][-1],
                                                                      on_policy_acc=h["holdout_acc"][-1]))
    figures = {"retrain_states": len(part), "original_states": len(replay),
               "seconds": round(time.perf_counter() - t_ft, 1)}
    if head_learns(rnd) and reads_attributes(net):
        figures["head"] = fine_tune_head(rnd, sc, net, cfg, tcfg, fp, sc_dir)
    models = {}
    for other in served:
        models[other.name] = paths.scenario_model(rnd.dir, other.name)
        save_model(net, cfg, models[other.name], {"scenario": other.name, "pending": other.pending,
                                                  "vehicles": other.vehicles, "fingerprint": fp,
                                                  "trained_on": sc.name, "retrain_round": rnd.k})
    return figures, models


def head_learns(rnd: Round) -> bool:
    """Whether the round's fine-tune trains the promoted networks' attribute head too (retrain.head_epochs, networks
    that read attributes)."""
    return bool(rnd.settings.retrain.head_epochs) and any(reads_attributes(n) for n in rnd.model.nets.values())


def fine_tune_head(rnd: Round, sc, net, cfg, tcfg, fp: str, sc_dir: Path) -> dict:
    """The attribute head alone, after the rest of the network's fine-tune (as train's second phase): its scale set
    to the fine-tuned network's spread, then `retrain.head_epochs` on every round's logged states with attributes
    so far and a replay with attributes drawn (core.dagger.head_sets), resuming from its own checkpoint."""
    r, t0 = rnd.settings.retrain, time.perf_counter()
    logged = concat([Pool.load(p) for p in paths.attributed_files(rnd.out)])
    train_set, held = head_sets(rnd.grid, rnd.frame, logged, sc, rnd.settings, rnd.k, draws_fresh(rnd.settings.train, cfg.preset))
    plain = Mixed(rnd.grid, rnd.frame, train_set.pool.take(slice(len(logged), len(logged) + HEAD_STATES)))
    with torch.no_grad():
        scale = train_head_alone(net, plain.scores(net, slice(None)), plain.pending)
    rnd.say(f": its attribute head alone on {len(logged)} logged states with attributes + "
            f"{len(train_set) - len(logged)} replayed, {r.head_epochs} epochs, in units of {scale:.0f}")
    history = train_scenario(net, train_set, held, tcfg, cfg.preset, Checkpoint(paths.head_checkpoint(sc_dir)),
                             fp + " head", r.head_epochs, progress=rnd.progress, code=code_sha256("pipeline.stages.retrain"))
    return {"logged_states": len(logged), "replayed_states": len(train_set) - len(logged), "scale": scale,
            "heldout_acc": history["holdout_acc"][-1], "seconds": round(time.perf_counter() - t0, 1)}


def measure(rnd: Round, candidates: dict[str, Path], heldout: Mixed) -> dict:
    """5. Measure: candidate and promoted model on the standard test states and on the held-out on-policy
    states, per scenario. Once: eval.json."""
    ev = read_json(paths.round_eval(rnd.dir))
    if ev is None:
        ev = {"scenarios": {sc.name: measure_scenario(rnd, sc, candidates[sc.name], heldout)
                            for sc in rnd.settings.scenarios}}
        write_json(paths.round_eval(rnd.dir), ev)
    return ev


def measure_scenario(rnd: Round, sc, path: Path, heldout: Mixed) -> dict:
    """One scenario's eval.json entry: the candidate's test metrics, the promoted model's (from its card when
    measured on the same states), and both accuracies on the held-out states its network decides."""
    settings, grid, frame = rnd.settings, rnd.grid, rnd.frame
    net, cfg, _ = load_model(path, grid, rnd.regions, frame)
    inc_net = load_model(paths.scenario_model(rnd.promoted, sc.name), grid, rnd.regions, frame)[0]
    prov = provenance(rnd.out, path, settings)
    states = eval_states(grid, sc, settings)
    m = {"scenario": sc.name, "vehicles": sc.vehicles, "pending": sc.pending,
         **evaluate_model(net, grid, frame, states, settings.seed), **prov}
    inc = promoted_metrics(rnd.card, sc, prov, paths.model_file(sc.name), settings)
    if inc is None:
        inc = {"scenario": sc.name, "vehicles": sc.vehicles, "pending": sc.pending,
               **evaluate_model(inc_net, grid, frame, states, settings.seed),
               **prov, "model_sha256": rnd.card["weights"].get(paths.model_file(sc.name))}
    # the held-out states go to the network that decides them (ModelPolicy: nearest pending count)
    mine = np.flatnonzero(rnd.model.scenario_of((heldout.pool.pending >= 0).sum(1)) == sc.pending)
    part = Mixed(grid, frame, heldout.pool.take(mine))
    out = {"test": m, "incumbent": inc, "model_config": cfg.to_dict(),
           "on_policy": {"states": len(part), "accuracy": accuracy(net, part),
                         "incumbent_accuracy": accuracy(inc_net, part)}}
    if reads_attributes(net) and reads_attributes(inc_net):       # against the extended rule, as evaluate scores it
        cand, was = (accuracy_by_class(n, grid, frame, sc, settings)["any"] for n in (net, inc_net))
        out["attributes"] = {"states": cand["states"], "accuracy": cand["accuracy"], "incumbent_accuracy": was["accuracy"]}
    return out


def retrain_card(rnd: Round, decision: dict, ev: dict, sources: list[dict], selected: Pool, aggregated: int) -> dict:
    """The candidate's model card (6. decide promoted it, core.dagger.decide): the promoted card with this
    round's metrics and checks, and what the retraining learned from."""
    r, card = rnd.settings.retrain, rnd.card
    per_source = {s.get("path") or f"rollout rate {s['rate']:g} fleet {s['fleet']} seed {s['seed']}":
                  {**s, "selected": int((selected.source == sources.index(s)).sum())} for s in sources}
    history = card.get("retrain", {}).get("history", [])
    measured = {n: {"metrics": e["test"], "checks": decision["checks"][n]["checks"], "model_config": e["model_config"]}
                for n, e in ev["scenarios"].items()}
    return model_card(card, rnd.settings, measured, retrain={
        "round": rnd.k, "rounds": len(history) + 1, "history": history + [rnd.k],
        "source_logs_sha256": {s["path"]: s["sha256"] for s in sources if s["kind"] == "log"},
        "states_per_source": per_source,
        "selected_npz_sha256": {p.parent.name: sha256_file(p) for p in paths.selected_files(rnd.out)},
        "aggregated_states": aggregated, "select": r.select, "budget": r.budget,
        "replay": r.replay, "before": decision["before"], "after": decision["after"],
        "previous_weights": rnd.incumbent})


def conclude(rnd: Round, decision: dict, card: dict | None, candidates: dict[str, Path], sizes: dict,
             fine_tuned: dict, t0: float) -> dict:
    """The round's result on the log and in decision.json (with the card and the candidates), then
    finish: the promotion, then result.json. A run killed between them promotes on its rerun."""
    result = {"round": rnd.k, "promoted": decision["promoted"], "outcome": decision["outcome"], **sizes,
              "fine_tune": fine_tuned, "before": decision["before"], "after": decision["after"],
              "gains": decision["gains"], "checks": decision["checks"], "seconds": round(time.perf_counter() - t0, 1)}
    rnd.log.log(rnd.topic, {"stage": "retrain", "metrics": {k2: v for k2, v in result.items() if k2 != "checks"}},
                "pipeline.Metrics")
    write_json(paths.decision_json(rnd.dir), {"result": result, "card": card,
                                              "candidates": {n: str(p) for n, p in candidates.items()}}, default=str)
    return finish(rnd, read_json(paths.decision_json(rnd.dir)))


def finish(rnd: Round, decision: dict) -> dict:
    """Promote a round's candidate when its decision says so (unless a killed run already did), then write
    result.json, which marks the round done."""
    result = decision["result"]
    want = {paths.model_file(n): sha256_file(p) for n, p in decision["candidates"].items()}
    if result["promoted"] and read_card(rnd.promoted).get("weights") != want:
        promote_exported(rnd.out, {n: Path(p) for n, p in decision["candidates"].items()}, decision["card"])
    write_json(paths.result_json(rnd.dir), result, default=str)
    before, after = result["before"], result["after"]
    for sc in rnd.settings.scenarios:
        b, a = before[sc.name], after[sc.name]
        rnd.say(f" {sc.name}: test accuracy {b['test_accuracy']:.4f} -> {a['test_accuracy']:.4f}, "
                f"on-policy {b['on_policy_accuracy']:.4f} -> {a['on_policy_accuracy']:.4f}")
    rnd.say(f": {result['outcome']} ({result['seconds']:.0f} s)")
    return json.loads(json.dumps(result, default=str))
