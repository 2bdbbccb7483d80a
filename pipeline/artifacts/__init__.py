"""The one home of every artifact: its path, how it is loaded and saved, and the model card.

Everything a run produces for a layout lives under artifacts/<layout folder name>/:
    layout.npz           planning grid, pick cells, path distances (ingest; core.distances.DistTable)
    segment.npz          aisle regions (segment)
    scenarios/<s>-{train,test}.npz   labelled states (scenarios)
    train/<s>/{checkpoint.pt, model.pt}   (train)
    eval/<s>.json        metrics with their provenance (evaluate)
    eval/chunks/<s>-<key>/<i>.npz   an unfinished evaluation's decisions, chunk by chunk (evaluate, gate)
    promoted/{model-<s>.pt, card.json}, promoted.prev/   (gate; promote --rollback swaps them)
    gate.json, stamps.json, report/, logs/, sim/

One cache lives outside them, shared by every layout and process: the networks exported for ONNX Runtime,
by content (OnnxCache; $FORKLIFT_DISPATCH_CACHE, else $XDG_CACHE_HOME or ~/.cache, /forklift-dispatch/onnx).

Every file is written to a temporary name beside it and renamed, so a reader never sees half of one.
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import time
import zipfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..config import LayoutError

CARD = "card.json"


def artifacts_of(layout_dir: Path, artifacts_root: Path) -> Path:
    """artifacts/<layout folder name>/ for a layout folder anywhere on disk."""
    return Path(artifacts_root) / Path(layout_dir).resolve().name


def need(path: Path) -> Path:
    """`path`, or a clear error naming it and what makes it."""
    if not Path(path).exists():
        raise LayoutError(f"{path}: not found; run the earlier stages first (make layout runs them all)")
    return Path(path)


# ---------------------------------------------------------------- atomic writes

def _tmp(path: Path, shared: bool = False) -> Path:
    # A folder that several processes write to at once (the ONNX cache) needs a name per process.
    return path.with_name(path.name + (f".{os.getpid()}.tmp" if shared else ".tmp"))


@contextmanager
def _atomic(path: Path, shared: bool = False):
    """Write to PATH.tmp, then rename it over PATH; on any failure (a full disk) the .tmp is removed and
    PATH is left as it was. `shared`: other processes may write PATH at the same time (the last rename wins;
    they write the same bytes)."""
    tmp = _tmp(Path(path), shared)
    try:
        yield tmp
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_bytes(path: Path, data: bytes, shared: bool = False) -> None:
    with _atomic(path, shared) as tmp:
        tmp.write_bytes(data)


def write_text(path: Path, text: str) -> None:
    write_bytes(path, text.encode())


def write_json(path: Path, obj, **kw) -> None:
    write_text(path, json.dumps(obj, indent=2, **kw) + "\n")


def read_json(path: Path) -> dict | None:
    """The JSON object in `path`, or None when it is missing or unreadable."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError):
        return None


NPZ_CHUNK = 16 * 2**20      # bytes of an array streamed into the zip at a time (no second copy of a large one)


def save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """A .npz whose bytes depend only on the arrays (fixed zip timestamps), written atomically. Each array
    is streamed into the zip in chunks, so saving holds no copy of it; the bytes are np.save's."""
    with _atomic(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for key in sorted(arrays):
            arr = np.require(arrays[key], requirements="C")
            head = io.BytesIO()
            np.lib.format.write_array_header_1_0(head, np.lib.format.header_data_from_array_1_0(arr))
            info = zipfile.ZipInfo(key + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.file_size = len(head.getvalue()) + arr.nbytes     # tells zipfile whether it needs zip64
            raw = arr.reshape(-1).view(np.uint8)
            with zf.open(info, "w") as dest:
                dest.write(head.getvalue())
                for i in range(0, raw.size, NPZ_CHUNK):
                    dest.write(raw[i:i + NPZ_CHUNK].data)


def save_torch(obj, path: Path) -> None:
    import torch
    with _atomic(path) as tmp:
        torch.save(obj, tmp)


# ---------------------------------------------------------------- layout.npz, segment.npz, states

def save_layout(grid, path: Path) -> None:
    save_npz(path, {
        "name": np.array(grid.name), "cell_size": np.array(grid.cell_size), "origin": grid.origin,
        "cells": grid.cells, "task_ids": np.array(grid.task_ids), "aisle_names": np.array(grid.aisle_names),
        "task_aisle": grid.task_aisle, "task_xy": grid.task_xy, "pick": grid.pick,
        "dist_codes": grid.dist.codes, "dist_unit": np.array(grid.dist.unit), "dist_cols": grid.dist.cols,
        "dock_ids": np.array(grid.dock_ids, dtype=str), "dock_xy": grid.dock_xy,
        "map_shape": np.array(grid.map_shape), "resolution": np.array(grid.resolution)})


def load_layout(path: Path):
    """layout.npz as a Layout. A file written before the compact distance table (a full float32 `dist`) reads
    as it did: its metres are kept, over the operating-area cells."""
    from ..core.distances import DistTable
    from ..core.grid import AREA, Layout
    if not Path(path).is_file():
        raise LayoutError(f"{path}: not found; run `python -m pipeline ingest LAYOUT_DIR` first")
    with np.load(path, allow_pickle=False) as z:
        if "dist_codes" in z:
            dist = DistTable(z["dist_codes"], float(z["dist_unit"]), z["dist_cols"])
        else:
            dist = DistTable.from_full(z["dist"], np.flatnonzero(z["cells"].ravel() == AREA))
        return Layout(name=str(z["name"]), cell_size=float(z["cell_size"]), origin=z["origin"],
                      cells=z["cells"], task_ids=[str(t) for t in z["task_ids"]],
                      aisle_names=[str(a) for a in z["aisle_names"]], task_aisle=z["task_aisle"],
                      task_xy=z["task_xy"], pick=z["pick"], dist=dist,
                      dock_ids=[str(d) for d in z["dock_ids"]], dock_xy=z["dock_xy"].reshape(-1, 2),
                      map_shape=tuple(int(v) for v in z["map_shape"]), resolution=float(z["resolution"]))


def layout_grid(layout_dir: Path, artifacts_root: Path, settings):
    """The layout's grid: its layout.npz when there is one, else built in memory from the folder (nothing written)."""
    from ..core.grid import build_layout
    npz = artifacts_of(layout_dir, artifacts_root) / "layout.npz"
    return load_layout(npz) if npz.is_file() else build_layout(Path(layout_dir), settings)[0]


def load_regions(out: Path) -> np.ndarray:
    """The segment stage's (H, W) region map of artifacts/<layout>/."""
    with np.load(need(Path(out) / "segment.npz"), allow_pickle=False) as z:
        return z["regions"]


def load_states(path: Path):
    from ..core.states import States
    with np.load(need(path), allow_pickle=False) as z:
        return States(z["vehicle"], z["pending"], z["dest"], z["oracle"], z["std"])


# ---------------------------------------------------------------- models

def save_model(net, cfg, path: Path, extra: dict) -> None:
    """Weights and what is needed to rebuild the network; loadable with torch.load(weights_only=True)."""
    weights = {k: v.cpu() for k, v in net.state_dict().items()}       # loadable on a machine without a GPU
    save_torch({"model": weights, "model_config": cfg.to_dict(), **extra}, path)


def load_model(path: Path, grid, regions: np.ndarray, frame):
    """(network in eval mode, its ModelConfig, the saved dict) from a model file."""
    import torch

    from ..core.learn import build_net
    from ..core.model import ModelConfig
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


# ---------------------------------------------------------------- provenance of metrics

def eval_code_sha256() -> str:
    """The code that draws the states, runs the network and computes the metrics (and all it imports)."""
    from ..audit.codehash import code_sha256
    return code_sha256("pipeline.core.metrics", "pipeline.artifacts")


def provenance(out: Path, model: Path, settings) -> dict:
    """What a set of metrics was measured on: the gate reuses metrics whose provenance matches."""
    from ..audit import sha256_file
    return {"model_sha256": sha256_file(model), "layout_npz_sha256": sha256_file(Path(out) / "layout.npz"),
            "eval_seed": settings.seed, "eval_code_sha256": eval_code_sha256()}


class EvalChunks:
    """The finished chunks of one evaluation (core.metrics.evaluate_model), so that a killed evaluate or
    gate resumes from them: eval/chunks/<scenario>-<key>/<i>.npz holding that chunk's decisions (chosen,
    chosen_all), each written atomically. The key is a SHA-256 over everything that decides them (the
    model's weights, layout.npz, segment.npz, the seed, the number of states, the scenario, the device and
    the evaluation code), so a changed model, layout, setting or code never reuses another run's chunks."""

    def __init__(self, out: Path, scenario, model: Path, settings, device="cpu"):
        from ..audit import sha256_file
        parts = {**provenance(out, model, settings), "segment_npz_sha256": sha256_file(Path(out) / "segment.npz"),
                 "states": settings.gate.eval_states, "scenario": str(scenario), "device": str(device)}
        key = hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()[:16]
        self.scenario = scenario.name
        self.dir = Path(out) / "eval" / "chunks" / f"{scenario.name}-{key}"

    def done(self) -> int:
        """How many chunks earlier runs finished."""
        return len(list(self.dir.glob("*.npz"))) if self.dir.is_dir() else 0

    def resuming(self) -> str | None:
        """The sentence a resumed run logs (None: nothing to resume from)."""
        done = self.done()
        return f"resuming {self.scenario} from {done} chunks already evaluated in {self.dir}" if done else None

    def get(self, i: int):
        try:
            with np.load(self.dir / f"{i}.npz", allow_pickle=False) as z:
                return z["chosen"], z["chosen_all"]
        except (OSError, ValueError, KeyError, zipfile.BadZipFile):     # not there, or not whole: measure it again
            return None

    def put(self, i: int, chosen: np.ndarray, chosen_all: np.ndarray) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        save_npz(self.dir / f"{i}.npz", {"chosen": chosen, "chosen_all": chosen_all})

    def clear(self) -> None:
        """Once the results are written: the chunks are in them."""
        shutil.rmtree(self.dir, ignore_errors=True)

    def __str__(self) -> str:
        return str(self.dir)


# ---------------------------------------------------------------- the model card and the promoted folder

def layout_fingerprint(layout_dir: Path) -> dict:
    """SHA-256 of every input file of a layout, by role: what a model card claims to be trained on."""
    from ..audit import sha256_file
    from ..core.mapio import parse_map_yaml
    layout_dir = Path(layout_dir)
    files = {"map.yaml": layout_dir / "map.yaml", "tasks.yaml": layout_dir / "tasks.yaml"}
    files["image"] = parse_map_yaml(files["map.yaml"]).image
    if (layout_dir / "layout.yaml").exists():
        files["layout.yaml"] = layout_dir / "layout.yaml"
    return {role: sha256_file(path) for role, path in files.items()}


def changed_inputs(layout_dir: Path, card: dict) -> list[str]:
    """The roles of the layout's input files (layout_fingerprint) that differ from the card's `layout_inputs`,
    a file added or removed included, sorted; empty when the layout is the one the model was trained on."""
    now, then = layout_fingerprint(layout_dir), card.get("layout_inputs", {})
    return sorted(k for k in set(now) | set(then) if now.get(k) != then.get(k))


def task_ids_sha256(task_ids) -> str:
    """The card's `task_ids_sha256`: the slots a model scores, in their order (a model's output i is slot i)."""
    return hashlib.sha256(",".join(task_ids).encode()).hexdigest()


class OnnxCache:
    """The exported ONNX models (core.runtime.exported's `store`), one file per content key: an export takes
    seconds, and `dispatch`, `serve`, `simulate` and `retrain` each start a process that loads the same
    promoted networks. A file that cannot be read or written is skipped: the export is then made again,
    never refused."""
    KEEP = 32                                              # the newest exports kept; older ones are removed

    def __init__(self, folder: Path | None = None):
        if folder is None:
            env = os.environ.get("FORKLIFT_DISPATCH_CACHE")
            base = Path(env) if env else Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "forklift-dispatch"
            folder = base / "onnx"
        self.folder = Path(folder)

    def path(self, key: str) -> Path:
        return self.folder / f"{key}.onnx"

    def get(self, key: str) -> bytes | None:
        try:
            return self.path(key).read_bytes()
        except OSError:
            return None

    def put(self, key: str, model: bytes) -> None:
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            write_bytes(self.path(key), model, shared=True)
            kept = sorted(self.folder.glob("*.onnx"), key=lambda p: p.stat().st_mtime, reverse=True)
            for old in kept[self.KEEP:]:                   # every retrained or swapped model adds one
                old.unlink(missing_ok=True)
        except OSError:
            pass                                           # a read-only or full cache only costs the next export


class Checkpoint:
    """A training run's checkpoint file: the loop saves after every epoch and loads to resume."""

    def __init__(self, path: Path):
        self.path = Path(path)

    def load(self) -> dict | None:
        import torch
        if not self.path.exists():
            return None
        return torch.load(self.path, weights_only=True, map_location="cpu")   # the RNG state must stay on the CPU

    def save(self, state: dict) -> None:
        save_torch(state, self.path)

    def __str__(self) -> str:
        return str(self.path)


# ---------------------------------------------------------------- one run per layout

LOCK = ".lock"          # artifacts/<layout>/.lock, held (flock) by the run processing the layout
LOCK_HOLDER = "lock.json"


@contextmanager
def layout_lock(out: Path, what: str):
    """Hold artifacts/<layout>/.lock for the duration, or stop at once, naming the lock and the process
    that holds it. The lock is an OS file lock (filelock), so a process that dies drops it and the next
    run takes it over. Re-entrant within a process (make layout holds it while its gate runs)."""
    from filelock import FileLock, Timeout
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lock = FileLock(out / LOCK, timeout=0, is_singleton=True, thread_local=False)
    try:
        lock.acquire()
    except Timeout:
        holder = read_json(out / LOCK_HOLDER) or {}
        raise LayoutError(f"{out / LOCK}: layout {out.name} is being processed by process {holder.get('pid', '?')} "
                          f"({holder.get('what', '?')}, since {holder.get('since', '?')}); expected one run per "
                          f"layout at a time: wait for it, or stop that process") from None
    try:
        if lock.lock_counter == 1:
            write_json(out / LOCK_HOLDER, {"pid": os.getpid(), "what": what,
                                           "since": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
        yield
    finally:
        lock.release()
