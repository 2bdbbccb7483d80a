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
"""
from __future__ import annotations

import hashlib
import json
import time
import zlib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from .config import LayoutError, Train
from .ingest import Layout
from .model import ModelConfig, PaperNet, build, hinge_loss, masked_ce, pending_hinge, ranked_ce, region_inputs
from .oracle import oracle_order
from .scenarios import Frame, States, draw, relocate_destinations, render


@dataclass
class Batchable:
    x: torch.Tensor          # (N, 5, h, w) uint8 rendered states
    mask: torch.Tensor       # (N, S) bool, True at pending slots
    y: torch.Tensor          # (N,) oracle slot
    order: torch.Tensor      # (N, P) the pending slots in the oracle's order (order[:, 0] == y)

    def __len__(self) -> int:
        return len(self.y)

    def to(self, device) -> "Batchable":
        return Batchable(self.x.to(device), self.mask.to(device), self.y.to(device), self.order.to(device))


def batchable(frame: Frame, states: States, grid: Layout) -> Batchable:
    x = torch.from_numpy(render(frame, states.vehicle, states.pending, states.dest))
    mask = torch.zeros(len(states), len(grid.task_ids), dtype=torch.bool)
    mask[torch.arange(len(states))[:, None], torch.from_numpy(states.pending)] = True
    order = oracle_order(grid.dist, grid.task_aisle, len(grid.aisle_names), states.vehicle, states.pending, states.dest)
    return Batchable(x, mask, torch.from_numpy(states.oracle.astype(np.int64)), torch.from_numpy(order.astype(np.int64)))


def load_states(path: Path) -> States:
    with np.load(path, allow_pickle=False) as z:
        return States(z["vehicle"], z["pending"], z["dest"], z["oracle"], z["std"])


def augmenter(grid: Layout, frame: Frame, states: States, seed: int, name: str):
    """epoch -> the training states rendered with their destinations relocated (seeded per epoch)."""
    def augment(epoch: int) -> torch.Tensor:
        rng = np.random.default_rng([seed, zlib.crc32(name.encode()), epoch])
        dest = relocate_destinations(grid.task_aisle, states.pending, states.dest, rng)
        return torch.from_numpy(render(frame, states.vehicle, states.pending, dest))
    return augment


# `train.stride: 0` picks the smallest stride whose blocks number at most this many: one decision then
# costs about the same on any floor. Set from three floors (Isaac's 49 x 32 at stride 2 is 400 blocks).
AUTO_TRUNK_CELLS = 400
MAX_STRIDE = 4


def trunk_stride(train: Train, floor: tuple[int, int]) -> int:
    """train.stride, or for 0 the smallest stride that leaves at most AUTO_TRUNK_CELLS blocks of the floor (h, w)."""
    if train.stride:
        return train.stride
    h, w = floor
    return next((s for s in range(1, MAX_STRIDE) if -(-h // s) * -(-w // s) <= AUTO_TRUNK_CELLS), MAX_STRIDE)


def model_config(train: Train, floor: tuple[int, int]) -> ModelConfig:
    """The network `train` asks for on a floor of (h, w) cells (the operating area's bounding box)."""
    return ModelConfig(preset=train.preset, channels=train.channels, dilations=tuple(train.dilations), norm=train.norm,
                       stride=trunk_stride(train, floor))


def build_net(grid: Layout, regions: np.ndarray, frame: Frame, cfg: ModelConfig) -> torch.nn.Module:
    slot_region, masks = region_inputs(regions, frame, grid.task_aisle)
    return build(cfg, frame, slot_region, masks)


@torch.no_grad()
def predict(net, data: Batchable, batch: int = 2048) -> tuple[torch.Tensor, torch.Tensor]:
    """(pending-only argmax, all-slot argmax) for every state, on the data's device."""
    net.eval()
    masked, full = [], []
    for i in range(0, len(data), batch):
        s = net(data.x[i:i + batch].float())                      # (B, S)
        full.append(s.argmax(1))
        masked.append(s.masked_fill(~data.mask[i:i + batch], float("-inf")).argmax(1))
    return torch.cat(masked), torch.cat(full)


def loss_fn(preset: str, cfg: Train, scores, y, mask, order):
    if preset == "paper":
        return hinge_loss(scores, y, scores.shape[1]) if cfg.paper_hinge == "all" else pending_hinge(scores, order)
    return ranked_ce(scores, order, mask) if cfg.loss == "ranked" else masked_ce(scores, y, mask)


def fingerprint(*parts) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:16]


def train_scenario(net, train_set: Batchable, holdout: Batchable, cfg: Train, preset: str, ckpt: Path,
                   fp: str, epochs: int, on_epoch=None, on_batch=None, progress: bool = True,
                   augment=None) -> dict:
    """The training loop. Resumes from `ckpt` when its fingerprint matches; returns the curves.

    `augment(epoch)`, when given, returns the rendered training states (N, 5, h, w) for that epoch."""
    torch.set_num_threads(cfg.threads)
    device = next(net.parameters()).device                  # the states move there once, batches index them there
    train_set, holdout = train_set.to(device), holdout.to(device)
    batch = 10 if preset == "paper" else cfg.batch_size
    steps_per_epoch = len(train_set) // batch
    lr = cfg.paper_lr if preset == "paper" else cfg.lr
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=max(1, epochs * steps_per_epoch),
                                                pct_start=min(0.3, 0.3 / max(1, epochs)))  # warm up for ~0.3 epoch
    history = {"epoch": [], "loss": [], "train_acc": [], "holdout_acc": [], "seconds": []}
    start = 0
    gen = torch.Generator().manual_seed(int(hashlib.sha256(fp.encode()).hexdigest()[:8], 16))  # batch order
    if ckpt.exists():
        state = torch.load(ckpt, weights_only=True, map_location="cpu")   # the RNG state must stay on the CPU
        if state.get("fingerprint") == fp:
            net.load_state_dict(state["model"])
            opt.load_state_dict(state["optimizer"])
            sched.load_state_dict(state["schedule"])
            gen.set_state(state["generator"])
            history, start = state["history"], state["epoch"] + 1
            if progress:
                print(f"  resuming from {ckpt} after epoch {state['epoch'] + 1}")
            if state.get("done"):
                return history
    for epoch in range(start, epochs):
        t0 = time.perf_counter()
        net.train()
        if augment is not None:
            train_set = replace(train_set, x=augment(epoch).to(device))
        order = torch.randperm(len(train_set), generator=gen)
        total, correct, seen = 0.0, 0, 0
        bar = tqdm(range(steps_per_epoch), desc=f"  epoch {epoch + 1}/{epochs}", disable=not progress,
                   leave=False, unit="batch", mininterval=1.0)
        for step in bar:
            idx = order[step * batch:(step + 1) * batch].to(device)
            x, mask, y = train_set.x[idx].float(), train_set.mask[idx], train_set.y[idx]  # (B, 5, h, w), (B, S), (B,)
            scores = net(x)                                           # (B, S)
            loss = loss_fn(preset, cfg, scores, y, mask, train_set.order[idx])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            total += loss.item() * len(y)
            correct += (scores.detach().masked_fill(~mask, float("-inf")).argmax(1) == y).sum().item()
            seen += len(y)
            if step % 50 == 0:
                bar.set_postfix(loss=f"{total / seen:.4f}", acc=f"{correct / seen:.3f}")
                if on_batch:
                    on_batch(epoch * steps_per_epoch + step, total / seen, correct / seen)
        hold = (predict(net, holdout)[0] == holdout.y).float().mean().item()
        for key, v in (("epoch", epoch + 1), ("loss", total / seen), ("train_acc", correct / seen),
                       ("holdout_acc", hold), ("seconds", time.perf_counter() - t0)):
            history[key].append(v)
        losses = history["loss"]
        flat = [losses[i - 1] - losses[i] < cfg.saturation * losses[i - 1] for i in range(1, len(losses))]
        saturated = len(flat) >= cfg.patience and all(flat[-cfg.patience:])
        done = hold >= cfg.target_accuracy or saturated or epoch + 1 == epochs
        tmp = ckpt.with_name(ckpt.name + ".tmp")
        torch.save({"fingerprint": fp, "model": net.state_dict(), "optimizer": opt.state_dict(),
                    "schedule": sched.state_dict(), "generator": gen.get_state(), "history": history,
                    "epoch": epoch, "done": done}, tmp)
        tmp.replace(ckpt)
        if on_epoch:
            on_epoch(epoch + 1, history)
        if progress:
            print(f"  epoch {epoch + 1}: loss {total / seen:.4f}, train acc {correct / seen:.4f}, "
                  f"held-out acc {hold:.4f} ({history['seconds'][-1]:.0f} s)")
        if done:
            break
    return history


def save_model(net, cfg: ModelConfig, path: Path, extra: dict) -> None:
    """Weights and what is needed to rebuild the network; loadable with torch.load(weights_only=True)."""
    tmp = path.with_name(path.name + ".tmp")
    weights = {k: v.cpu() for k, v in net.state_dict().items()}       # loadable on a machine without a GPU
    torch.save({"model": weights, "model_config": cfg.to_dict(), **extra}, tmp)
    tmp.replace(path)


def load_model(path: Path, grid: Layout, regions: np.ndarray, frame: Frame):
    state = torch.load(path, weights_only=True, map_location="cpu")
    raw = dict(state["model_config"])
    raw["dilations"] = tuple(raw["dilations"])
    if "group_norm" in raw:                       # models saved with the earlier boolean `group_norm`
        raw["norm"] = "group" if raw.pop("group_norm") else "joint"
    cfg = ModelConfig(**raw)
    net = build_net(grid, regions, frame, cfg)
    net.load_state_dict(state["model"])
    net.eval()
    return net, cfg, state


# ---------------------------------------------------------------- stage

def run(layout_dir, artifacts_root=None, init_from: Path | None = None, progress: bool = True) -> dict:
    """Train one model per scenario; returns {scenario: history}."""
    from .audit import sha256_file
    from .ingest import load_layout
    from .scenarios import frame_of
    from .stage import begin
    settings, out, log = begin("train", Path(layout_dir), Path(artifacts_root or "artifacts"),
                               extra_config={"init_from": str(init_from) if init_from else None})
    results = {}
    with log:
        device = torch.device(settings.train.device)
        if device.type == "cuda" and not torch.cuda.is_available():
            raise LayoutError(f"{Path(layout_dir) / 'layout.yaml'}: 'train.device' is 'cuda', but this torch "
                              f"({torch.__version__}) sees no CUDA GPU; expected 'cpu' here, or a CUDA build of torch")
        log.add_input("layout.npz", out / "layout.npz")
        log.add_input("segment.npz", out / "segment.npz")
        grid = load_layout(out / "layout.npz")
        regions = _regions(out)
        frame = frame_of(grid)
        cfg = model_config(settings.train, frame.shape)
        shared = max(settings.scenarios, key=lambda sc: sc.pending) if settings.train.share else None
        others = [sc for sc in settings.scenarios if sc is not shared] if shared else []   # served by `shared`
        for sc in [shared] if shared else settings.scenarios:
            data_path = out / "scenarios" / f"{sc.name}-train.npz"
            log.add_input(data_path.name, data_path)
            states = load_states(_need(data_path))
            train_set = batchable(frame, states, grid)
            holdout = batchable(frame, draw(grid, sc, settings.train.holdout, settings.seed, "eval", 1), grid)
            torch.manual_seed(settings.seed)              # the same weights at the start of every run
            net = build_net(grid, regions, frame, cfg)
            if isinstance(net, PaperNet):                 # its input standardisation (a fine-tune loads its own)
                net.fit_input(train_set.x)
            epochs = settings.train.epochs
            init = (init_from / f"model-{sc.name}.pt") if init_from else None
            if init is not None and init.exists():
                net.load_state_dict(torch.load(init, weights_only=True, map_location="cpu")["model"])
                epochs = settings.train.fine_tune_epochs
            net.to(device)
            sc_dir = out / "train" / sc.name
            sc_dir.mkdir(parents=True, exist_ok=True)
            fp = fingerprint(sha256_file(data_path), settings.train, cfg.to_dict(), sc,
                             sha256_file(init) if init is not None and init.exists() else None)
            if progress:
                print(f"train {grid.name} {sc.name} (V={sc.vehicles}, P={sc.pending}): {cfg.preset} preset, "
                      f"{sum(p.numel() for p in net.parameters()):,} parameters, input {tuple(train_set.x.shape[1:])}, "
                      f"{len(train_set)} states, up to {epochs} epochs")
            topic = f"/train/{sc.name}"
            history = train_scenario(
                net, train_set, holdout, settings.train, cfg.preset, sc_dir / "checkpoint.pt", fp, epochs,
                on_epoch=lambda e, h, t=topic: log.progress(t, e, loss=h["loss"][-1], train_acc=h["train_acc"][-1],
                                                           holdout_acc=h["holdout_acc"][-1], seconds=h["seconds"][-1]),
                on_batch=lambda s, l, a, t=topic: log.progress(t + "/batch", s, loss=l, train_acc=a),
                progress=progress, augment=augmenter(grid, frame, states, settings.seed, sc.name)
                if settings.train.augment else None)
            for other in others:
                # The model trained on the most pending tasks serves the others (same weights, own file).
                other_dir = out / "train" / other.name
                other_dir.mkdir(parents=True, exist_ok=True)
                (other_dir / "checkpoint.pt").unlink(missing_ok=True)     # an earlier run's curves
                save_model(net, cfg, other_dir / "model.pt", {"scenario": other.name, "pending": other.pending,
                                                              "vehicles": other.vehicles, "fingerprint": fp,
                                                              "trained_on": sc.name})
                results[other.name] = history
            save_model(net, cfg, sc_dir / "model.pt", {"scenario": sc.name, "pending": sc.pending,
                                                       "vehicles": sc.vehicles, "fingerprint": fp})
            results[sc.name] = history
        log.metrics({name: {"epochs": len(h["epoch"]), "loss": h["loss"][-1], "holdout_acc": h["holdout_acc"][-1],
                            "seconds": float(sum(h["seconds"])), "trained_on": shared.name if shared else name}
                     for name, h in results.items()})
    return results


def _regions(out: Path) -> np.ndarray:
    with np.load(_need(out / "segment.npz"), allow_pickle=False) as z:
        return z["regions"]


def _need(path: Path) -> Path:
    if not path.exists():
        raise LayoutError(f"{path}: not found; run the earlier stages first (make layout runs them all)")
    return path

