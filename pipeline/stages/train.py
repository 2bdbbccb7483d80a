"""Stage 4, train: the highway network learns the oracle's choice from rendered states.

Reads:  artifacts/<layout>/{layout.npz, segment.npz, scenarios/<scenario>-train.npz},
        optionally a promoted model to fine-tune from
Writes: artifacts/<layout>/train/<scenario>/{checkpoint.pt, model.pt}, logs/train-*.mcap

One plain loop per scenario: render a batch, score every slot, loss, step. A checkpoint after every
epoch holds the model, optimiser, schedule, RNG and curves, so a killed run resumes where it was.
Training stops at `epochs`, when `patience` epochs in a row each lower the loss by less than a
`saturation` fraction (the paper stops when the loss saturates), or when held-out accuracy reaches
`target_accuracy`. With `augment` (the default), each epoch sees the training states with the other
vehicles' destinations moved within their aisles, which leaves the rule's choice and order as
they are. `device: cuda` trains on a GPU; the saved weights are always CPU tensors.

From a promoted model (`init_from`): what still fits is taken over (core.transfer: same-shape
layers kept, rows of slots that kept their task ids and of cells at the same place remapped, the
rest re-initialised; the counts go to stdout and to /train/adapt). On the same layout that is every
weight, and the run fine-tunes on all the training states; on a changed or another layout it trains
on the first `adapt_states` of them. Either way for at most `fine_tune_epochs`, with the same early
stops. When nothing fits (another preset), it says why and trains from scratch.

From the pretrained floor model (train.pretrained, `--init-from` a pretrain folder), a start whose held-out
accuracy here, before any step, is at least train.zero_shot_bar is kept as it is: no step (with
train.attributes, only its new head trains), `trained: false` in the model file and from there on the card.
"""
from __future__ import annotations

import sys
from pathlib import Path

import torch
from tqdm import tqdm

from ..artifacts import paths
from ..artifacts.begin import begin
from ..artifacts.checkpoint import Checkpoint
from ..artifacts.lock import layout_lock
from ..artifacts.models import save_model
from ..artifacts.npz import load_layout, load_regions, load_states
from ..artifacts.paths import need
from ..artifacts.promotion import is_pretrained, source_layout_ids
from ..artifacts.start import start_config
from ..audit import sha256_file
from ..audit.codehash import code_sha256
from ..config import LayoutError
from ..core.attrhead import HEAD_STATES, N_FEATURES, only_the_head_trains, train_head_alone
from ..core.batching import batchable
from ..core.draws import HOLDOUT_ATTRIBUTES_ROUND, attribute_labels, augmenter, fresh_states, mix_pairs
from ..core.learn import (ESTIMATE_BATCHES, accuracy, adapt, batch_size, build_net, fingerprint, layout_ids,
                          seed_text, train_scenario)
from ..core.metrics import accuracy_by_class
from ..core.model import PaperNet
from ..core.recipe import HOLDOUT_ROUND, draws_fresh, networks
from ..core.states import States, draw, frame_of


def estimate(log, layout: str, scenario: str, epochs: int, phase: str = ""):
    """The line `make layout` prints once the first batches are timed: the training time to expect (also on
    the log's /train/<scenario>/estimate); `phase` names which of fit_then_head's two fits it times."""
    def show(seconds: float, per_state_s: float, steps: int, batch: int) -> None:
        log.progress(f"/train/{scenario}/estimate", 0, seconds=seconds, ms_per_state=per_state_s * 1000,
                     batches=steps, batch=batch)
        line = (f"train {layout} {scenario}: estimated {seconds / 60:.1f} min for up to {epochs} epochs "
                f"({steps:,} batches of {batch}) at {per_state_s * 1000:.2f} ms a state, the rate of batches 2-"
                f"{ESTIMATE_BATCHES + 1} (less if the held-out target or the saturation stop ends it early; the "
                f"per-epoch held-out check and fresh draws come on top)" + (f"; {phase}" if phase else ""))
        tqdm.write(line)                # above the epoch's bar, not inside it
    return show


def thread_notice(log, layout: str, scenario: str, most: int, progress: bool):
    """What training says when it changes its thread count (core.threads): on /train/<scenario>/threads, and a
    line above the epoch's bar; redirected to a file or a pipe, only the first change (on a busy machine
    they come several an epoch, and the audit log has them all)."""
    count = iter(range(1 << 62))
    terminal = sys.stdout.isatty()

    def show(threads: int, others: float) -> None:
        k = next(count)
        log.progress(f"/train/{scenario}/threads", k, threads=threads, others_cores=others)
        if progress and (terminal or k == 0):
            more = "" if terminal else f"; further changes on the audit log's /train/{scenario}/threads"
            tqdm.write(f"train {layout} {scenario}: {threads} of {most} threads (other processes hold "
                       f"{others:.1f} cores){more}")
    return show


def re_estimate(log, layout: str, scenario: str, epochs: int):
    """The line printed after one full cycle of the pending and fleet mixes: the time left at those
    epochs' own rate (also on the log's /train/<scenario>/estimate)."""
    def show(seconds: float, done: int) -> None:
        log.progress(f"/train/{scenario}/estimate", done, seconds=seconds)
        tqdm.write(f"train {layout} {scenario}: after {done} of {epochs} epochs (one cycle of the pending and "
                   f"fleet mixes), about {seconds / 60:.1f} min left at their mean epoch time")
    return show


def run(layout_dir, artifacts_root=None, init_from: Path | None = None, progress: bool = True,
        source_ids: dict | None = None) -> dict:
    """Train one model per scenario; returns {scenario: history}. `source_ids`: the init model's layout
    ids (core.learn.layout_ids) when the caller read them before they could change (make layout)."""
    settings, out, log = begin("train", Path(layout_dir), Path(artifacts_root or "artifacts"),
                               extra_config={"init_from": str(init_from) if init_from else None})
    results, sizes, zero_shot = {}, {}, {}
    with log, layout_lock(out, "train"):
        device = train_device(Path(layout_dir), settings)
        for path in (paths.layout_npz(out), paths.segment_npz(out)):
            log.add_input(path.name, path)
        grid, regions = load_layout(paths.layout_npz(out)), load_regions(out)
        frame = frame_of(grid)
        ids = layout_ids(grid, frame)                     # saved with the model: what a later adapt maps from
        cfg, init_from = start_config(settings.train, grid, frame, out, init_from, progress)
        fresh = draws_fresh(settings.train, cfg.preset)         # a new draw every epoch (the floor preset always)
        # train.distance_aux: the distance head's targets, over the floor's largest finite path distance (metres)
        dist_scale = grid.dist.largest() if cfg.distance_head else None
        # train.attributes: the states carry attributes (settings.mix), labelled by the extended rule
        labels = attribute_labels(grid, settings, settings.seed) if cfg.attributes else None
        nets = networks(settings)                         # train.share: one network serves every scenario
        trained_on = {other.name: sc.name for sc, served in nets for other in served}
        for sc, served in nets:
            data_path = paths.dataset(out, sc.name, "train")
            log.add_input(data_path.name, data_path)
            states = load_states(need(data_path))
            holdout = held_out(grid, frame, sc, settings, labels)
            torch.manual_seed(settings.seed)              # the same weights at the start of every run
            net = build_net(grid, regions, frame, cfg)
            train_set = batchable(frame, states, grid, dist_scale, labels and labels(states, sc, "train_attributes", 0))
            if isinstance(net, PaperNet):                 # its input standardisation, fitted on this layout's states
                net.fit_input(train_set.x)
            epochs = settings.train.floor_epochs if cfg.preset == "floor" else settings.train.epochs
            init, epochs, states, train_set, head_after = adapted_start(
                log, net, cfg, grid, frame, sc, settings, init_from, source_ids, epochs, states, train_set, dist_scale,
                progress, labels)
            if init is not None:     # a start without the head (its output still zero) is scored on the floor alone
                zero_shot[sc.name] = zero_shot_accuracy(log, net, held_out(grid, frame, sc, settings) if head_after
                                                        else holdout, f"{grid.name} {sc.name}", progress,
                                                        " without attributes" if head_after else "")
            as_is = kept_as_is(settings.train, init_from, zero_shot.get(sc.name), f"{grid.name} {sc.name}", head_after, progress)
            if fresh:
                check_mix_batches(Path(layout_dir), settings.train, cfg.preset, len(states), init is not None)
            net.to(device)
            sc_dir = paths.train_dir(out, sc.name)
            sc_dir.mkdir(parents=True, exist_ok=True)
            fp = fingerprint(sha256_file(data_path), seed_text(settings.train, cfg.preset), cfg.to_dict(), sc,
                             sha256_file(init) if init is not None else None)
            if progress and not (as_is and not head_after):
                print(headline(grid.name, sc, cfg, net, frame, len(train_set), epochs, settings.train, fresh, dist_scale))
            fits = (lambda *a: fit_then_head(*a, head_after)) if head_after else fit_unless_kept
            history = fits(log, net, sc, cfg, settings, grid, frame, states, train_set, holdout, sc_dir, fp, epochs,
                           dist_scale, progress, labels, as_is)
            started = {"path": str(init), "sha256": sha256_file(init),      # and how it did here before any step
                       "zero_shot_holdout_acc": zero_shot[sc.name], "trained": bool(history["epoch"]),
                       **({"floor_fine_tuned": not as_is} if head_after else {})} if init is not None else None
            for name in save_trained(out, net, cfg, sc, served, fp, ids, started):
                results[name], sizes[name] = history, len(train_set)
        log.metrics(summary(results, sizes, trained_on, zero_shot))
    return results


def fit_then_head(log, net, sc, cfg, settings, grid, frame, states, train_set, holdout, sc_dir: Path, fp: str,
                  epochs: int, dist_scale, progress: bool, labels, floor_as_is: bool, head_after: str = "added") -> dict:
    """fit() in two phases, for a network with the attribute head that still has to learn this floor (from scratch,
    or from a start model without the head: pretrained, another layout's): the network on the same states without
    attributes (the head adds the same score to every task of them), then the
    head alone on them with attributes for as many epochs; returns the two histories end to end.
    `floor_as_is` (a pretrained start that clears train.zero_shot_bar): the second phase only. A head that came
    with the start (the pretrained model's: head_after "kept") stays as it is through the first phase, and the
    second runs only where it does not clear train.zero_shot_bar against the extended rule (pretrained_head_clears)."""
    if floor_as_is:
        first = dict(NO_STEPS)
    else:
        if head_after == "kept":
            only_the_head_trains(net, head=False)
        plain = batchable(frame, states, grid, dist_scale)
        first = fit(log, net, sc, cfg, settings, grid, frame, states, plain, held_out(grid, frame, sc, settings),
                    sc_dir, fp, epochs, dist_scale, progress, None,
                    phase=f"phase 1 of 2, the network on states without attributes: its attribute head alone trains "
                          f"after it, for up to {epochs} epochs more (it prints its own estimate)")
    # the spread of the network's own scores: a kept head's are left out (on states without attributes it adds the
    # same score to every task), an added one's are zero
    scoring = batchable(frame, States(*(a[:HEAD_STATES] for a in states.arrays().values())), grid) \
        if head_after == "kept" else train_set
    with torch.no_grad():
        scores = scoring.scores(net, slice(0, HEAD_STATES))
    scale = train_head_alone(net, scores, scoring.pending[:HEAD_STATES])
    if head_after == "kept" and pretrained_head_clears(log, net, grid, frame, sc, settings, progress):
        return first
    if progress:
        print(f"train {grid.name} {sc.name}: the network has learned this floor; now its attribute head alone "
              f"(train.attributes), its scores in units of {scale:.0f} (the spread of the network's own)")
    second = fit(log, net, sc, cfg, settings, grid, frame, states, train_set, holdout, sc_dir, fp + " head",
                 epochs, dist_scale, progress, labels, phase="phase 2 of 2, the attribute head alone")
    return {k: first.get(k, []) + second.get(k, []) for k in {**first, **second}}


def pretrained_head_clears(log, net, grid, frame, sc, settings, progress: bool) -> bool:
    """Whether the pretrained model's attribute head, its scale set to this floor's spread, decides this layout's
    states with attributes as the extended rule does at train.zero_shot_bar or above (core.metrics.accuracy_by_class,
    as evaluate scores it), so that it needs no step of its own; said and logged either way."""
    bar = settings.train.zero_shot_bar
    acc = accuracy_by_class(net, grid, frame, sc, settings)["any"]["accuracy"]
    log.log("/train/zero_shot", {"stage": "train", "metrics": {"scenario": sc.name, "attribute_accuracy": acc}},
            "pipeline.Metrics")
    clears = bar is not None and acc >= bar
    if progress:
        print(f"train {grid.name} {sc.name}: the pretrained attribute head decides {acc:.4f} of the states with "
              f"attributes as the extended rule does, before any step of its own; "
              + (f"it clears train.zero_shot_bar ({bar:g}): kept as it is" if clears else "it trains alone"))
    return clears


def train_device(layout_dir: Path, settings) -> torch.device:
    """train.device, refused in one line when it is "cuda" and this torch sees no GPU."""
    device = torch.device(settings.train.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise LayoutError(f"{layout_dir / 'layout.yaml'}: 'train.device' is 'cuda', but this torch "
                          f"({torch.__version__}) sees no CUDA GPU; expected 'cpu' here, or a CUDA build of torch")
    return device


def held_out(grid, frame, sc, settings, labels=None):
    """The held-out states of the stop rule and the curves (a stream of their own); with `labels`
    (core.draws.attribute_labels), with attributes and labelled by the extended rule."""
    held = draw(grid, sc, settings.train.holdout, settings.seed, "eval", HOLDOUT_ROUND)
    return batchable(frame, held, grid, None, labels and labels(held, sc, "attributes", HOLDOUT_ATTRIBUTES_ROUND))


NO_STEPS = {"epoch": [], "loss": [], "train_acc": [], "holdout_acc": [], "seconds": []}


def fit_unless_kept(log, net, sc, cfg, settings, grid, frame, states, train_set, holdout, sc_dir: Path, fp: str,
                    epochs: int, dist_scale, progress: bool, labels, as_is: bool) -> dict:
    """fit(), or for a start kept as it is (kept_as_is) no step and no curves."""
    if as_is:
        paths.checkpoint_pt(sc_dir).unlink(missing_ok=True)      # an earlier run's curves
        return dict(NO_STEPS)
    return fit(log, net, sc, cfg, settings, grid, frame, states, train_set, holdout, sc_dir, fp, epochs, dist_scale,
               progress, labels)


def kept_as_is(train, init_from: Path | None, zero_shot: float | None, name: str, head_after: str | None,
               progress: bool) -> bool:
    """Whether the pretrained start is kept without a fine-tune (train.zero_shot_bar), said when it is."""
    keep = (init_from is not None and is_pretrained(init_from) and zero_shot is not None
            and train.zero_shot_bar is not None and zero_shot >= train.zero_shot_bar)
    if keep and progress:
        print(f"train {name}: the pretrained start clears train.zero_shot_bar ({zero_shot:.4f} >= "
              f"{train.zero_shot_bar:g}) on this layout's held-out states: kept as it is, "
              + ({"added": "only its attribute head trains", "kept": "and its attribute head too unless it does not "
                  "decide as the extended rule does"}.get(head_after) or "no training step (the gate still decides)"))
    return keep


def summary(results: dict, sizes: dict, trained_on: dict, zero_shot: dict) -> dict:
    """The log's /metrics: each scenario's epochs, last loss and held-out accuracy (a start kept as it is: none and
    its zero-shot figure), time, and what it was trained on."""
    return {name: {"epochs": len(h["epoch"]), "loss": h["loss"][-1] if h["loss"] else None,
                   "holdout_acc": h["holdout_acc"][-1] if h["holdout_acc"] else zero_shot[trained_on[name]],
                   "seconds": float(sum(h["seconds"])), "trained_on": trained_on[name],
                   "states": sizes[name],     # labelled training states (per epoch with fresh states)
                   **({"zero_shot_holdout_acc": zero_shot[trained_on[name]]} if trained_on[name] in zero_shot
                      else {})}
            for name, h in results.items()}



def fit(log, net, sc, cfg, settings, grid, frame, states, train_set, holdout, sc_dir: Path, fp: str, epochs: int,
        dist_scale, progress: bool, labels=None, phase: str = "") -> dict:
    """Train one scenario's network (core.learn.train_scenario, resuming from train/<s>/checkpoint.pt), its
    epochs, batches and estimates on the log; returns its history. `labels`: core.draws.attribute_labels, for a
    network that reads attributes; `phase`: which of fit_then_head's fits this is, for the estimate line."""
    fresh = draws_fresh(settings.train, cfg.preset)
    topic = f"/train/{sc.name}"
    return train_scenario(
        net, train_set, holdout, settings.train, cfg.preset, Checkpoint(paths.checkpoint_pt(sc_dir)), fp, epochs,
        on_epoch=lambda e, h, t=topic: log.progress(t, e, loss=h["loss"][-1], train_acc=h["train_acc"][-1],
                                                   holdout_acc=h["holdout_acc"][-1], seconds=h["seconds"][-1]),
        on_batch=lambda s, l, a, t=topic: log.progress(t + "/batch", s, loss=l, train_acc=a),
        progress=progress, code=code_sha256("pipeline.stages.train"),
        augment=augmenter(grid, frame, states, settings.seed, sc.name)
        if settings.train.augment and not fresh else None,
        fresh=fresh_states(grid, frame, sc, len(states), settings.seed, settings.train.pending_mix,
                           settings.train.fleet_mix, settings.train.mix_per, dist_scale, labels) if fresh else None,
        target_stop=not (fresh and (settings.train.pending_mix or settings.train.fleet_mix)),
        on_estimate=estimate(log, grid.name, sc.name, epochs, phase) if progress else None,
        cycle=len(mix_pairs(settings.train.pending_mix, settings.train.fleet_mix))
        if fresh and settings.train.mix_per == "epoch" and (settings.train.pending_mix or settings.train.fleet_mix)
        else 0,
        on_cycle=re_estimate(log, grid.name, sc.name, epochs) if progress else None,
        on_threads=thread_notice(log, grid.name, sc.name, settings.train.threads, progress))


def headline(name: str, sc, cfg, net, frame, n: int, epochs: int, train, fresh: bool, dist_scale) -> str:
    """What a scenario's training is about to do, in one line."""
    return (f"train {name} {sc.name} (V={sc.vehicles}, P={sc.pending}): {cfg.preset} preset, "
            f"{sum(p.numel() for p in net.parameters()):,} parameters, input {(5 + N_FEATURES * cfg.attributes, *frame.shape)}, "
            f"{n} states, up to {epochs} epochs"
            + (f" of fresh states (pending {train.pending_mix or sc.pending}, "
               f"vehicles {train.fleet_mix or sc.vehicles})" if fresh else "")
            + (f", distance head at weight {train.distance_aux:g} (distances over "
               f"{dist_scale:.1f} m)" if dist_scale else ""))


def zero_shot_accuracy(log, net, holdout, name: str, progress: bool, which: str = "") -> float:
    """The start model's held-out accuracy before any step (a pretrained or another layout's model), logged
    on /train/zero_shot and printed; `which` says which states, when not the run's own held-out ones."""
    acc = accuracy(net, holdout)
    log.log("/train/zero_shot", {"stage": "train", "metrics": {"scenario": name.split()[-1], "holdout_acc": acc}},
            "pipeline.Metrics")
    if progress:
        print(f"train {name}: zero-shot held-out accuracy {acc:.4f} ({len(holdout):,} states{which}, before any step)")
    return acc


def save_trained(out: Path, net, cfg, sc, served, fp: str, ids, started: dict | None = None) -> list[str]:
    """train/<s>/model.pt of the scenario trained on and of every other it serves (the same weights, a file
    of their own); returns their names, the others first. `started`: the model file training started
    from ({"path", "sha256"}), recorded in each file (and from there in the promoted card)."""
    names = []
    extra = {"started_from": started} if started else {}
    for other in (o for o in served if o is not sc):
        # The model trained on the most pending tasks serves the others (same weights, own file).
        other_dir = paths.train_dir(out, other.name)
        other_dir.mkdir(parents=True, exist_ok=True)
        paths.checkpoint_pt(other_dir).unlink(missing_ok=True)     # an earlier run's curves
        save_model(net, cfg, paths.model_pt(out, other.name), {"scenario": other.name, "pending": other.pending,
                                                               "vehicles": other.vehicles, "fingerprint": fp,
                                                               "trained_on": sc.name, "layout_ids": ids, **extra})
        names.append(other.name)
    save_model(net, cfg, paths.model_pt(out, sc.name), {"scenario": sc.name, "pending": sc.pending,
                                                        "vehicles": sc.vehicles, "fingerprint": fp,
                                                        "layout_ids": ids, **extra})
    return names + [sc.name]



def adapted_start(log, net, cfg, grid, frame, sc, settings, init_from: Path | None, source_ids, epochs: int,
                  states, train_set, dist_scale, progress: bool, labels=None):
    """(the start model's file or None, epochs, states, training set, whether the attribute head trains last, alone
    (fit_then_head): None, "added" (the start has none) or "kept" (the pretrained model's)) of a run: with `init_from` (a promoted
    folder) the network takes over what fits of that model (core.transfer) and fine-tunes for
    train.fine_tune_epochs, on train.adapt_states of the states when the layout changed; from a pretrain
    folder for train.pretrained_epochs on train.pretrained_states; else as given."""
    pretrained = init_from is not None and is_pretrained(init_from)     # checked against its card by run
    init = None if init_from is None else (paths.pretrained_model(init_from) if pretrained
                                           else paths.scenario_model(init_from, sc.name))
    if init is not None and not init.exists():
        print(f"train {grid.name} {sc.name}: {init} not found; training from scratch")
        init = None
    if init is None:
        return None, epochs, states, train_set, "added" if cfg.attributes else None   # from scratch: the head last too
    saved = torch.load(init, weights_only=True, map_location="cpu")
    moved = start_from(net, cfg, saved, source_ids or source_layout_ids(init_from), grid, frame, init)
    log.log("/train/adapt", {"stage": "train", "metrics": {"scenario": sc.name, **moved}}, "pipeline.Metrics")
    if progress:
        print(f"train {grid.name} {sc.name}: {moved['said']}")
    if moved["started_from"] is None:
        return None, epochs, states, train_set, "added" if cfg.attributes else None   # from scratch: the head last too
    # A start model without the head: this layout's own trains the head alone; one that still has to learn this
    # floor (pretrained, another layout's) first fine-tunes on states without attributes, then its head alone
    # (fit_then_head): trained together from such a start, the head cost the rest of the network accuracy.
    head_after = "added" if moved.get("head_added") and (pretrained or moved["layout_changed"]) else None
    if pretrained and cfg.attributes and not moved.get("head_added"):     # the pretrained model's own head
        head_after = "kept"
    if moved.get("head_added") and not head_after:
        with torch.no_grad():
            scores = train_set.scores(net, slice(0, HEAD_STATES))
        scale = train_head_alone(net, scores, train_set.pending[:HEAD_STATES])
        if progress:
            print(f"train {grid.name} {sc.name}: the start model has no attribute head (train.attributes): only the "
                  f"head trains, its scores in units of {scale:.0f} (the spread of the model's own), so the states "
                  f"without attributes are decided as before")
    t = settings.train
    n = t.pretrained_states if pretrained else t.adapt_states
    if moved["layout_changed"] and n and n < len(states):     # the labelled states it needs
        states = States(*(a[:n] for a in states.arrays().values()))
        train_set = batchable(frame, states, grid, dist_scale, labels and labels(states, sc, "train_attributes", 0))
    return init, t.pretrained_epochs if pretrained else t.fine_tune_epochs, states, train_set, head_after


def check_mix_batches(layout_dir: Path, train, preset: str, n: int, adapting: bool) -> None:
    """With mix_per "batch", each (pending, fleet) pair of the mixes gets n // pairs of an epoch's n fresh
    states and makes whole batches of them; a LayoutError before training when that is less than one
    batch, since such an epoch would have no batch at all (a floor preset's 256-state batches, 42 pairs
    and the 8,000 states an adapted run draws, for one)."""
    if train.mix_per != "batch" or not (train.pending_mix or train.fleet_mix):
        return
    pairs, batch = len(mix_pairs(train.pending_mix, train.fleet_mix)), batch_size(train, preset)
    if n // pairs >= batch:
        return
    source = "train.adapt_states (this run adapts from another model)" if adapting else "the scenario's train count"
    raise LayoutError(
        f"{layout_dir / 'layout.yaml'}: train.mix_per 'batch' shares each epoch's {n:,} fresh states among "
        f"{pairs} (pending, fleet) pairs of train.pending_mix x train.fleet_mix, {n // pairs:,} each, fewer than "
        f"one batch of {batch} ({preset} preset), so an epoch would have no batch; expected at least "
        f"{pairs * batch:,} states an epoch ({source}), fewer pairs, a smaller batch, or train.mix_per: epoch")


def start_from(net, cfg, saved: dict, source_ids: dict | None, grid, frame, path: Path) -> dict:
    """Load what fits of the saved model into `net`; what happened, for stdout and the log."""
    theirs = saved.get("model_config", {}).get("preset")
    if theirs != cfg.preset:
        return {"started_from": None, "layout_changed": True, "said": (
            f"cannot adapt from {path}: it is the {theirs} preset and this layout takes the {cfg.preset} preset "
            f"(train.preset), so no layer fits; training from scratch")}
    moved = adapt(net, saved["model"], source_ids, grid, frame)
    counts = moved.summary()
    if counts["kept"] + counts["remapped"] == 0:
        return {"started_from": None, "layout_changed": True, **counts,
                "said": f"cannot adapt from {path}: no parameter fits this layout's network; training from scratch"}
    same_slots = source_ids is not None and list(source_ids["task_ids"]) == list(grid.task_ids)
    # a head the saved model lacks (train.attributes on a model trained without it) starts fresh by design: not a
    # change of the layout
    grown = sum(p.numel() for n, p in net.named_parameters() if n.startswith("attribute_head.")
                and moved.tensors.get(n) == "reinitialised")
    changed = counts["remapped"] + counts["reinitialised"] - grown > 0 or not same_slots
    counts["head_added"] = grown > 0
    kept_slots = len(set(source_ids["task_ids"]) & set(grid.task_ids)) if source_ids else 0
    said = (f"{'adapting' if changed else 'fine-tuning'} from {path}: {counts['kept']:,} parameters kept, "
            f"{counts['remapped']:,} remapped ({kept_slots} of {len(grid.task_ids)} slots kept their ids"
            f"{'' if source_ids else '; the source layout is unknown, so no slot or cell rows were mapped'}), "
            f"{counts['reinitialised']:,} re-initialised")
    return {"started_from": str(path), "layout_changed": changed, "slots_kept": kept_slots,
            "slots": len(grid.task_ids), **counts, "tensors": moved.tensors, "said": said}
