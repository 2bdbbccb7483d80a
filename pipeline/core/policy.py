"""Dispatch decisions in arrays: a batch of states in, one chosen slot each, by a rule or by the networks.

The service, the file dispatcher and the simulator all decide through `choose`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..config.errors import LayoutError
from .grid import Layout
from .mapio import is_number
from .oracle import oracle_from_counts
from .runtime import for_batches, for_one
from .states import render

POLICIES = ("oracle", "std", "model")


@dataclass
class Requests:
    vehicle: np.ndarray      # (N,) flat cell
    pending: np.ndarray      # (N, Pmax) slot indices, short rows padded with their first slot
    n_pending: np.ndarray    # (N,)
    counts: np.ndarray       # (N, A) other-vehicle destinations per aisle
    dest: list[list[int]]


class StateError(LayoutError):
    """A refused state: `index` in its batch, `field` the key at fault (vehicle, pending, destinations)."""

    def __init__(self, index: int, field: str, message: str):
        super().__init__(message)
        self.index, self.field = index, field


def requests_of(states: list, grid: Layout, reach: float) -> tuple[Requests, np.ndarray]:
    """(Requests, (N, 2) vehicle positions as given) of a batch of contract states; StateError on the
    first bad one."""
    slot_of = {tid: i for i, tid in enumerate(grid.task_ids)}
    xy, pend, dests = [], [], []
    for i, state in enumerate(states):
        if not isinstance(state, dict):
            raise StateError(i, "", f"found {type(state).__name__}; expected an object with vehicle, pending, destinations")
        v = state.get("vehicle")
        if not (isinstance(v, dict) and all(is_number(v.get(k)) for k in ("x", "y"))):   # finite, fits a float
            raise StateError(i, "vehicle", f"'vehicle' is {v!r}; expected {{\"x\": metres, \"y\": metres}}")
        lists = {}
        for key in ("pending", "destinations"):
            ids = state.get(key, [] if key == "destinations" else None)
            if not isinstance(ids, list) or not all(isinstance(t, str) for t in ids):
                raise StateError(i, key, f"'{key}' is {ids!r}; expected a list of task ids")
            unknown = [t for t in ids if t not in slot_of]
            if unknown:
                raise StateError(i, key, f"'{key}' names unknown task {unknown[0]}; expected ids from tasks.yaml")
            if len(set(ids)) < len(ids):
                raise StateError(i, key, f"'{key}' lists a task twice; expected distinct ids")
            lists[key] = [slot_of[t] for t in ids]
        if not lists["pending"]:
            raise StateError(i, "pending", "'pending' is empty; expected at least one task to choose from")
        xy.append((v["x"], v["y"]))
        pend.append(lists["pending"])
        dests.append(lists["destinations"])
    if not xy:
        raise StateError(0, "", "no states; expected at least one state object")
    cells, _ = grid.snap(np.array(xy, float), reach)
    bad = np.flatnonzero(cells < 0)
    if len(bad):
        i = int(bad[0])
        raise StateError(i, "vehicle", f"vehicle at ({xy[i][0]}, {xy[i][1]}) is more than {reach} m from the "
                                       f"operating area; expected a position on the drivable floor")
    n, width = len(pend), max(len(p) for p in pend)
    pending = np.array([p + [p[0]] * (width - len(p)) for p in pend], np.int64)
    counts = np.zeros((n, len(grid.aisle_names)), np.int64)
    rows = np.repeat(np.arange(n), [len(d) for d in dests])
    np.add.at(counts, (rows, grid.task_aisle[np.concatenate(dests).astype(np.int64)] if len(rows) else []), 1)
    return Requests(cells, pending, np.array([len(p) for p in pend]), counts, dests), np.array(xy, float)


def choose(grid: Layout, req: Requests, policy: str, model=None) -> np.ndarray:
    """(N,) chosen slot per request."""
    if policy == "oracle":
        return oracle_from_counts(grid.dist, grid.task_aisle, req.counts, req.vehicle, req.pending)
    if policy == "std":
        # Nearest task; padding repeats a row's first slot, so it never changes the answer.
        return oracle_from_counts(grid.dist, grid.task_aisle, np.zeros_like(req.counts), req.vehicle, req.pending)
    if policy == "model":
        return model.choose(grid, req)
    raise LayoutError(f"--policy is {policy!r}; expected one of {', '.join(POLICIES)}")


# States per eager forward pass in a batch. Past a few dozen states the activations of one pass outgrow
# the CPU's caches and a state costs more, not less: on the 2-core project machine a 4,096-state pass took
# about 2x the time per state of 32-state passes (docs/serve.md#batches). Short passes also let the
# threads of other requests in between.
PASS_STATES = 32


class ModelPolicy:
    """The promoted networks of a layout, one per scenario; a state goes to the scenario whose number
    of pending tasks is closest to its own. The decision is the best-scoring pending slot."""

    def __init__(self, nets: dict[int, object], frame, weights_sha256: dict[int, str] | None = None,
                 onnx_store=None):
        self.nets, self.frame = nets, frame
        self.onnx_store = onnx_store           # runtime.exported's store (artifacts.OnnxCache), or None
        self.weights_sha256 = weights_sha256 or {}   # pending count -> SHA-256 of its weights file (the card's)
        self.for_one: dict[int, object] = {}   # pending count -> its net for one state (runtime.for_one)
        self.export_one = True                 # False: single states too run on the eager network
        self.batch_threads = 0                 # > 0: a batch's passes run on that many threads at once, each
        self.for_batches: dict[int, object] = {}     # on the graph with a batch axis (runtime.for_batches)
        self._pool = None

    def net(self, p: int, x):
        """The network for states nearest p pending tasks; for a single state, its ONNX Runtime copy
        (runtime.for_one, built at the first one), and with `batch_threads` for a batch its copy with a batch
        axis (runtime.for_batches). The floor preset stays eager: its number of scored slots follows the
        state's pending count, which an export would fix to the example's."""
        if hasattr(self.nets[p], "score_marks"):
            return self.nets[p]
        if len(x) > 1 and self.batch_threads:
            if p not in self.for_batches:
                self.for_batches[p] = for_batches(self.nets[p], x[:2], self.onnx_store)
            return self.for_batches[p]
        if len(x) != 1 or not self.export_one:
            return self.nets[p]
        if p not in self.for_one:
            self.for_one[p] = for_one(self.nets[p], x, self.onnx_store)
        return self.for_one[p]

    def passes(self, net, x: torch.Tensor) -> torch.Tensor:
        """(B, S) scores of `x`, PASS_STATES states a pass; with `batch_threads`, the passes run on that many
        threads at once (ONNX Runtime and torch's kernels let go of the GIL while they run)."""
        chunks = [x[i:i + PASS_STATES] for i in range(0, len(x), PASS_STATES)]
        with torch.inference_mode():
            if self.batch_threads > 1 and len(chunks) > 1:
                if self._pool is None:
                    from concurrent.futures import ThreadPoolExecutor
                    self._pool = ThreadPoolExecutor(self.batch_threads, thread_name_prefix="policy-pass")
                return torch.cat(list(self._pool.map(lambda c: _scored(net, c), chunks)))
            return torch.cat([net(c) for c in chunks])

    def scenario_of(self, n_pending: np.ndarray) -> np.ndarray:
        """(N,) the pending count of the network that decides each state (the nearest scenario)."""
        keys = np.array(sorted(self.nets))
        return keys[np.abs(keys[None, :] - np.asarray(n_pending)[:, None]).argmin(1)]

    def decide(self, grid: Layout, req: Requests) -> tuple[np.ndarray, np.ndarray]:
        """((N,) chosen slot, (N,) confidence): the best-scoring pending slot, and the softmax margin
        between the two best pending slots (1.0 when one task is pending). Pure: no clock, no log."""
        n, n_slots = len(req.vehicle), len(grid.task_ids)
        chosen = np.empty(n, np.int64)
        confidence = np.empty(n, np.float64)
        which = self.scenario_of(req.n_pending)                                   # (N,)
        has_dest = np.array([len(d) > 0 for d in req.dest])
        width = max([len(d) for d in req.dest] + [1])
        dest = np.array([d + [d[0]] * (width - len(d)) if d else [0] * width for d in req.dest], np.int64)
        for p in np.unique(which):
            for with_dest in (True, False):
                rows = np.flatnonzero((which == p) & (has_dest == with_dest))
                if not len(rows):
                    continue
                d = dest[rows] if with_dest else dest[rows, :0]
                x = torch.from_numpy(render(self.frame, req.vehicle[rows], req.pending[rows], d)).float()
                mask = torch.zeros(len(rows), n_slots, dtype=torch.bool)
                mask[torch.arange(len(rows))[:, None], torch.from_numpy(req.pending[rows])] = True
                scores = self.passes(self.net(p, x), x).masked_fill(~mask, float("-inf"))   # (B, S)
                chosen[rows] = scores.argmax(1).numpy()
                # Padding repeats a slot, and the mask is a set, so a single pending task leaves one
                # finite score: its probability is 1, the runner-up's 0, the margin 1.0.
                top = torch.softmax(scores.double(), 1).topk(min(2, n_slots), 1).values   # (B, 2)
                confidence[rows] = (top[:, 0] - (top[:, 1] if top.shape[1] > 1 else 0.0)).numpy()
        return chosen, confidence

    def choose(self, grid: Layout, req: Requests) -> np.ndarray:
        return self.decide(grid, req)[0]

    def warm(self, grid: Layout) -> None:
        """One decision per network on a state of its own pending count (and on two, with `batch_threads`),
        so that the first request does not pay for exporting its ONNX Runtime copies (`net`; taken from
        `onnx_store` when it holds them)."""
        n_aisles = len(grid.aisle_names)
        for p in self.nets:
            k = min(p, len(grid.task_ids))
            for n in (1, 2) if self.batch_threads else (1,):
                self.decide(grid, Requests(np.repeat(grid.pick[:1], n), np.tile(np.arange(k), (n, 1)),
                                           np.full(n, k), np.zeros((n, n_aisles), np.int64), [[]] * n))


def _scored(net, x: torch.Tensor) -> torch.Tensor:
    with torch.inference_mode():          # per thread: a pool's threads do not inherit the caller's mode
        return net(x)


def decision_messages(grid: Layout, req: Requests, chosen: np.ndarray, confidence: np.ndarray,
                      model_sha256: list[str], latency_ms: float, xy: np.ndarray | None = None,
                      source: str = "") -> list[dict]:
    """One `/decisions` message (schema pipeline.Decision) per state: the state in the dispatch contract,
    the chosen task and aisle, the confidence, the deciding weights' SHA-256 and the latency (ms per
    state). `xy` (N, 2) metres: the positions as asked; default the centres of the vehicles' cells."""
    xy = grid.cell_centres(req.vehicle) if xy is None else np.asarray(xy, float)
    tisa = 1 + req.counts[np.arange(len(chosen)), grid.task_aisle[chosen]]
    h, w = grid.shape
    ids = grid.task_ids
    return [{"state": {"vehicle": {"x": float(xy[i, 0]), "y": float(xy[i, 1])},
                       "pending": [ids[s] for s in req.pending[i, :req.n_pending[i]]],
                       "destinations": [ids[s] for s in req.dest[i]]},
             "task": ids[c], "aisle": grid.aisle_names[grid.task_aisle[c]], "tisa": int(tisa[i]),
             "confidence": float(confidence[i]), "model_sha256": model_sha256[i], "latency_ms": float(latency_ms),
             "vehicle_cell": [int(req.vehicle[i] // w), int(req.vehicle[i] % w)], "source": source}
            for i, c in enumerate(chosen)]
