"""Before any layout: one floor-preset network pretrained on many synthetic floors (`python -m pipeline pretrain OUT`).

Reads:  OUT/layout.yaml (optional: sections pretrain and train), and any real layout folders given with
        --heldout (scored zero-shot, never trained on)
Writes: OUT/floors/{train,heldout}-<seed>/ (each a synth layout folder, drawn once and reused on a rerun),
        OUT/checkpoint.pt (after every epoch: a killed run resumes; OUT/head-checkpoint.pt the head's),
        OUT/model.pt (the shared weights, the attribute head's too, and their ModelConfig), OUT/card.json (the floors' seeds, the ranges, the held-out floors' accuracy,
        time, peak memory, the model's SHA-256), OUT/report.md, OUT/logs/pretrain-*.mcap.

The floors are drawn by pipeline.synth.draws from settings pretrain.ranges, built into grids and aisle
regions as ingest and segment build them, and trained on by core/pretrain.py's loop. The network reads its
coordinates in cells (ModelConfig.coords "cells") and runs its trunk on stride-free blocks ("pool"), so one
set of weights fits any floor. Then (pretrain.head_epochs) its attribute head trains alone on the same floors,
in this process (--ray labels the floors' epochs only).
"""
from __future__ import annotations

import dataclasses
import json
import resource
import shutil
import time
from pathlib import Path

import torch

from ..artifacts import paths
from ..artifacts.atomic import read_json, save_torch, write_json, write_text
from ..artifacts.checkpoint import Checkpoint
from ..artifacts.derived import grid_and_regions
from ..audit import AuditLog, sha256_file
from ..audit.codehash import code_sha256
from ..cluster import Submitted, session
from ..config import LayoutError, Pretrain, load_settings
from ..core.learn import fingerprint, seed_text
from ..core.metrics import accuracy_by_class
from ..core.model import GATE_BIAS, ModelConfig, n_params
from ..core.pretrain import (TEST_SCENARIOS, Floor, add_head, epoch_parts, floor_parts, head_parts, make_floor,
                             pretrain, shared_state)
from ..core.progress import bar as progress_bar
from ..core.states import frame_of
from ..synth import write as synth_write
from ..synth.draws import floor as drawn_floor

FLOOR_SEEDS = 10_000     # floor seeds: base seed x this + k (training), + HELDOUT_OFFSET + k (held out)
HELDOUT_OFFSET = 5_000
ATTEMPTS, RETRY_STEP = 10, 1_000_003      # a refused draw is replaced by seed + RETRY_STEP's


def grid_of(folder: Path):
    """(grid, aisle regions) of a floor's folder with its own settings, as ingest and segment build them; a
    LayoutError if segment does not find its aisles as annotated."""
    return grid_and_regions(folder, load_settings(folder))


def floor_at(root: Path, kind: str, k: int, seed: int, p: Pretrain):
    """(folder, grid, regions, seed) of OUT/floors/<kind>-<k>: drawn once from `seed` by the settings `p` (their
    ranges, with the irregular ones over them on their share of the seeds; a rerun reads the folder as it is);
    a draw that ingest or segment refuses (two slots on one cell after the SLAM artefacts, an aisle not found,
    a slot cut off) is replaced by the next stream's, so every floor is one the stages take."""
    folder = paths.floor_dir(root, f"{kind}-{k:03d}")
    for attempt in range(ATTEMPTS):
        if not paths.floor_json(folder).exists():
            used = seed + attempt * RETRY_STEP
            synth_write(folder, drawn_floor(p.ranges, used, p.irregular, p.irregular_share), force=True)
            write_json(paths.floor_json(folder), {"seed": used})
        try:
            return folder, *grid_of(folder), json.loads(paths.floor_json(folder).read_text())["seed"]
        except LayoutError as exc:
            last = exc
            shutil.rmtree(folder)
    raise LayoutError(f"pretrain: no floor for {kind}-{k:03d} in {ATTEMPTS} draws ({last}); expected wider ranges")


def network_config(train) -> ModelConfig:
    return ModelConfig(preset="floor", channels=train.channels, dilations=tuple(train.dilations), head=train.head,
                       gate_bias=GATE_BIAS["floor"], distance_head=train.distance_aux > 0, coords="cells",
                       blocks="pool", path_distance=train.path_distance)


def floors_of(out: Path, settings, heldout_layouts, cfg: ModelConfig, log, progress: bool = True
              ) -> tuple[list[Floor], list[Floor]]:
    p, base = settings.pretrain, settings.seed * FLOOR_SEEDS
    torch.manual_seed(settings.seed)                     # the same starting weights on every run
    train_floors: list[Floor] = []
    for k in progress_bar(range(p.floors), progress, desc="  floors", leave=False, unit="floor"):
        folder, grid, regions, seed = floor_at(out, "train", k, base + k, p)
        train_floors.append(make_floor(folder.name, grid, regions, cfg, settings.train, seed,
                                       train_floors[0].net if train_floors else None))
    heldout = []
    for k in range(p.heldout):
        folder, grid, regions, seed = floor_at(out, "heldout", k, base + HELDOUT_OFFSET + k, p)
        heldout.append(make_floor(folder.name, grid, regions, cfg, settings.train, seed, train_floors[0].net))
    for i, folder in enumerate(Path(d) for d in heldout_layouts):
        grid, regions = grid_of(folder)
        heldout.append(make_floor(folder.resolve().name, grid, regions, cfg, settings.train,
                                  base + HELDOUT_OFFSET + p.heldout + i, train_floors[0].net))
    for f in train_floors + heldout:
        log.info(f"{f.name}: {len(f.grid.task_ids)} slots in {len(f.grid.aisle_names)} aisles, frame "
                 f"{f.frame.shape[0]} x {f.frame.shape[1]} cells of {f.grid.cell_size} m, stride {f.net.stride}")
    return train_floors, heldout


class Labeller:
    """label(epoch) for the pretraining loop. In process (`--ray off`): each epoch's states labelled when the
    loop asks. On Ray: the first epoch labelled here (this process has the floors), and every next epoch's
    floors submitted as tasks (`labelled`, one a floor) as soon as one is handed over, so that the workers
    label epoch e + 1 while the loop trains epoch e."""

    def __init__(self, out: Path, floors: list[Floor], settings, on_ray: bool):
        self.out, self.floors, self.train, self.on_ray = out, floors, settings.train, on_ray
        self.states, self.epochs = settings.pretrain.states, settings.pretrain.epochs
        self.pending: dict[int, Submitted] = {}

    def submit(self, epoch: int) -> None:
        if epoch < self.epochs and epoch not in self.pending:
            work = [(str(paths.floor_dir(self.out, f.name)), f.seed, f.dist_scale is not None, self.train, self.states,
                     epoch) for f in self.floors]
            self.pending[epoch] = Submitted(labelled, work, [f.name for f in self.floors], True)

    def __call__(self, epoch: int) -> list[list]:
        if not self.on_ray or epoch not in self.pending:
            if self.on_ray:
                self.submit(epoch + 1)
            return epoch_parts(self.floors, self.train, self.states, epoch)
        done = self.pending.pop(epoch).results()
        self.submit(epoch + 1)
        failed = next((d for d in done if d.error is not None), None)
        if failed is not None:
            raise LayoutError(f"pretrain: labelling floor {failed.name} of epoch {epoch + 1} failed: {failed.error}")
        return [d.value for d in done]


# floor folder -> (grid, frame, its dist_scale): the floors a worker process has built for `labelled`
FLOORS: dict[str, tuple] = {}


def labelled(folder: str, seed: int, distance: bool, train, states: int, epoch: int) -> list:
    """One floor's floor_parts of `epoch`, in whichever process runs it (its grid built once per process from
    the floor's folder, as floors_of builds it)."""
    if folder not in FLOORS:
        grid, _ = grid_of(Path(folder))
        FLOORS[folder] = (grid, frame_of(grid), grid.dist.largest() if distance else None)
    grid, frame, scale = FLOORS[folder]
    return floor_parts(grid, frame, seed, scale, train, states, epoch)


def summary(f: Floor) -> dict:
    return {"name": f.name, "seed": f.seed, "slots": len(f.grid.task_ids), "aisles": len(f.grid.aisle_names),
            "frame": list(f.frame.shape), "cell_size": f.grid.cell_size, "stride": f.net.stride}


def report_text(card: dict) -> str:
    last = card["heldout"]
    lines = [f"# Pretrained floor model ({card['parameters']:,} parameters)", "",
             f"{len(card['floors'])} training floors, {card['epochs']} epochs ({card['train_seconds']:.0f} s of them), "
             f"this run {card['seconds']:.0f} s, peak {card['peak_rss_mb']:.0f} MB. Zero-shot accuracy on floors never trained on "
             f"({card['test_states']:,} states each):", "", "| floor | slots | frame | s1 | s2 |", "|---|---|---|---|---|"]
    lines += [f"| {f['name']} | {f['slots']} | {f['frame'][0]} x {f['frame'][1]} | {last[f['name']]['s1']:.4f} | "
              f"{last[f['name']]['s2']:.4f} |" for f in card["heldout_floors"]]
    head = card.get("attribute_head")
    if head:
        classes = list(next(iter(head["by_class"].values()), {}))
        lines += ["", f"The attribute head, {head['epochs']} epochs alone ({head['seconds']:.0f} s): on the same floors, "
                  f"states with attributes against the extended rule; by attribute class on s2's (the accuracy, the "
                  f"states):", "", "| floor | s1 | s2 | " + " | ".join(classes) + " |", "|---" * (3 + len(classes)) + "|"]
        lines += [f"| {n} | {a['s1']:.4f} | {a['s2']:.4f} | " + " | ".join(
            f"{c['accuracy']:.4f} ({c['states']:,})" if c["accuracy"] is not None else "-"
            for c in head["by_class"][n].values()) + " |" for n, a in head["heldout"].items()]
    return "\n".join(lines) + "\n"


def run(out_dir, overrides: dict | None = None, heldout_layouts=(), progress: bool = True, ray: str = "off") -> dict:
    """`pretrain OUT`; `ray`: the --ray flag (where the training floors' states are labelled, cluster.session)."""
    out = Path(out_dir)
    settings = load_settings(out, overrides)
    t_start = time.perf_counter()
    config = {"out": str(out), **settings.to_dict(), "heldout_layouts": [str(d) for d in heldout_layouts]}
    with AuditLog(paths.logs_dir(out), "pretrain", config, seed=settings.seed) as log:
        cfg = network_config(settings.train)
        floors, heldout = floors_of(out, settings, heldout_layouts, cfg, log, progress)
        p = settings.pretrain
        # the floor network's: the head's epochs do not key it (a rerun that adds the head keeps the floors' weights)
        fp = fingerprint(seed_text(settings.train, "floor"), cfg.to_dict(),
                         {k: v for k, v in dataclasses.asdict(p).items() if k != "head_epochs"},
                         [sha256_file(paths.floor_dir(out, f.name) / "tasks.yaml") for f in floors])
        if progress:
            print(f"pretrain {out}: {len(floors)} floors ({sum(len(f.grid.task_ids) for f in floors):,} slots), "
                  f"{len(heldout)} held out, {n_params(floors[0].net):,} parameters, {p.epochs} epochs of "
                  f"{p.states:,} fresh states a floor" + (f", then {p.head_epochs} of the attribute head alone"
                                                           if p.head_epochs else ""))
        history = kept_floors(out, fp, floors[0].net, progress)
        if history is None:
            with session(ray) as on_ray:
                history = pretrain(floors, heldout, settings.train, p.epochs, p.states, p.test_states,
                                   Checkpoint(paths.checkpoint_pt(out)), fp, code_sha256("pipeline.stages.pretrain"),
                                   progress, epoch_line(log, "/pretrain", progress), Labeller(out, floors, settings, on_ray))
        head = head_phase(out, settings, floors, heldout, fp, log, progress) if p.head_epochs else None
        model = paths.pretrained_model(out)
        cfg = dataclasses.replace(cfg, attributes=head is not None)
        save_torch({"model": shared_state(floors[0].net), "model_config": cfg.to_dict(), "fingerprint": fp,
                    **({"head_fingerprint": head["fingerprint"]} if head else {})}, model)
        card = {"kind": "pretrained", "model_sha256": sha256_file(model), "parameters": n_params(floors[0].net),
                "model_config": cfg.to_dict(), "ranges": p.ranges, "irregular": p.irregular,
                "irregular_share": p.irregular_share, "epochs": len(history["epoch"]),
                "states_per_floor_epoch": p.states, "test_states": p.test_states, "seconds": time.perf_counter() - t_start,
                "train_seconds": float(sum(history["seconds"])),
                "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                "floors": [summary(f) for f in floors], "heldout_floors": [summary(f) for f in heldout],
                "heldout": history["heldout"][-1] if history["heldout"] else {}, "curves": history,
                **({"attribute_head": head} if head else {})}
        write_json(paths.card_json(out), card)
        write_text(paths.pretrain_report(out), report_text(card))
        log.metrics({k: card[k] for k in ("model_sha256", "parameters", "epochs", "seconds", "peak_rss_mb", "heldout")})
        if progress:
            print(f"pretrain {out}: model.pt, card.json and report.md in {card['seconds']:.0f} s")
    return card


def epoch_line(log, topic: str, progress: bool):
    """on_epoch of the pretraining loop: the epoch's figures on the log's `topic`, and a line of them."""
    def on_epoch(epoch: int, h: dict) -> None:
        held = h["heldout"][-1]
        log.progress(topic, epoch, loss=h["loss"][-1], train_acc=h["train_acc"][-1], seconds=h["seconds"][-1],
                     **{f"{name}/{sc}": v for name, accs in held.items() for sc, v in accs.items()})
        if progress:
            mean = sum(a["s2"] for a in held.values()) / max(1, len(held))
            print(f"  epoch {epoch}: loss {h['loss'][-1]:.4f}, train acc {h['train_acc'][-1]:.4f}, held-out "
                  f"floors s2 {mean:.4f} (" + ", ".join(f"{n} {a['s2']:.3f}" for n, a in held.items())
                  + f") ({h['seconds'][-1]:.0f} s)")
    return on_epoch


def kept_floors(out: Path, fp: str, master, progress: bool) -> dict | None:
    """The curves of an earlier run of the same floors and settings (its model.pt of fingerprint `fp` and its card),
    its floor weights loaded into `master`: a rerun that only adds or changes the attribute head keeps the floor
    network as it is (no checkpoint needed: the committed model has none); None: train it."""
    model, card = paths.pretrained_model(out), read_json(paths.card_json(out))
    if not model.is_file() or not card or "curves" not in card:
        return None
    saved = torch.load(model, weights_only=True)
    if saved.get("fingerprint") != fp:
        return None
    master.load_state_dict({k: v for k, v in saved["model"].items() if not k.startswith("attribute_head.")},
                           strict=False)
    if progress:
        print(f"pretrain {out}: the floor network of {model} has this run's floors and settings: kept as it is")
    return card["curves"]


def head_phase(out: Path, settings, floors: list[Floor], heldout: list[Floor], fp: str, log, progress: bool) -> dict:
    """The attribute head alone on every floor (core.pretrain.add_head) for pretrain.head_epochs; what the card
    says of it: its fingerprint, the floors' scales, the held-out floors' accuracy against the extended rule
    (overall, and per attribute class on s2's states)."""
    p, mix = settings.pretrain, settings.mix
    scales = add_head(floors, heldout, settings)
    hfp = fingerprint(fp, "attribute head", p.head_epochs, dataclasses.asdict(mix), dataclasses.asdict(settings.rule),
                      dataclasses.asdict(settings.battery), settings.simulate.speed_empty)
    if progress:
        print(f"pretrain {out}: the attribute head alone, {p.head_epochs} epochs; each floor's scores in units of "
              f"the spread of its own ({min(scales):.0f}-{max(scales):.0f})")
    history = pretrain(floors, heldout, settings.train, p.head_epochs, p.states, p.test_states,
                       Checkpoint(paths.head_checkpoint(out)), hfp, code_sha256("pipeline.stages.pretrain"), progress,
                       epoch_line(log, "/pretrain/head", progress),
                       lambda epoch: head_parts(floors, settings.train, p.states, epoch))
    by_class = {f.name: accuracy_by_class(f.net, f.grid, f.frame, TEST_SCENARIOS[1], settings, p.test_states)
                for f in heldout}
    return {"fingerprint": hfp, "epochs": len(history["epoch"]), "seconds": float(sum(history["seconds"])),
            "scales": {f.name: s for f, s in zip(floors + heldout, scales)},
            "heldout": history["heldout"][-1] if history["heldout"] else {}, "by_class": by_class, "curves": history}
