"""Dispatch decisions in arrays: a batch of states in, one chosen slot each, by a rule or by the networks.

The service, the file dispatcher and the simulator all decide through `choose`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..config.errors import LayoutError
from .attributes import Attributes, Hierarchy
from .grid import Layout
from .marks import state_marks, static_of
from .mapio import is_number
from .onestate import OneState
from .oracle import oracle_from_counts
from .attrhead import reads_attributes
from .runtime import for_batches, for_one
from .states import render, render_features

POLICIES = ("oracle", "std", "opentcs", "model")
# The baselines over states with attributes (the oracle is settings.rule.order, feasibility first): std, the
# nearest task, blind to batteries; opentcs, openTCS's dispatcher ordering its order candidates by
# DEADLINE_AT_RISK_FIRST, BY_DEADLINE, BY_INITIAL_ROUTING_COSTS, a vehicle below the reserve sent to charge
# (docs/attributes.md says what openTCS ships and why this is the fair baseline).
BASELINES = {"std": (("path",), "none"), "opentcs": (("due", "deadline", "path"), "critical")}


@dataclass
class Requests:
    vehicle: np.ndarray      # (N,) flat cell
    pending: np.ndarray      # (N, Pmax) slot indices, short rows padded with their first slot
    n_pending: np.ndarray    # (N,)
    counts: np.ndarray       # (N, A) other-vehicle destinations per aisle
    dest: list[list[int]]
    attrs: Attributes | None = None   # priorities, due times, docks, batteries; None: none given (the paper's state)


class StateError(LayoutError):
    """A refused state: `index` in its batch, `field` the key at fault (vehicle, pending[2].priority, ...)."""

    def __init__(self, index: int, field: str, message: str):
        super().__init__(message)
        self.index, self.field = index, field


PENDING_KEYS = ("id", "priority", "due_in_s", "dock")


def _pending_entry(i: int, j: int, entry, grid: Layout) -> tuple[str, int, float, int, bool]:
    """(id, priority, due_s, dock index, attributes given) of entry j of state i's pending list."""
    if isinstance(entry, str):
        return entry, 0, np.inf, -1, False
    where = f"pending[{j}]"
    if not isinstance(entry, dict):
        raise StateError(i, where, f"'{where}' is {entry!r}; expected a task id or an object {{id, priority, "
                                   f"due_in_s, dock}}")
    extra = sorted(map(str, set(entry) - set(PENDING_KEYS)))
    if extra:
        raise StateError(i, f"{where}.{extra[0]}", f"'{where}' has unknown key '{extra[0]}'; expected "
                                                   f"{', '.join(PENDING_KEYS)}")
    tid, prio, due, dock = (entry.get(k) for k in PENDING_KEYS)
    if not isinstance(tid, str):
        raise StateError(i, f"{where}.id", f"'{where}.id' is {tid!r}; expected a task id")
    if prio is None:
        prio = 0
    if type(prio) is not int or abs(prio) >= 2**31:
        raise StateError(i, f"{where}.priority", f"'{where}.priority' is {prio!r}; expected an integer class "
                                                 f"(higher first, default 0)")
    if due is not None and not is_number(due):
        raise StateError(i, f"{where}.due_in_s", f"'{where}.due_in_s' is {due!r}; expected seconds until the task "
                                                 f"must be picked (a number), or null")
    if dock is not None and dock not in grid.dock_ids:
        known = f"one of {', '.join(grid.dock_ids[:5])}" if grid.dock_ids else "none: tasks.yaml lists no docks"
        raise StateError(i, f"{where}.dock", f"'{where}.dock' is {dock!r}; expected a dock id of tasks.yaml ({known})")
    return (tid, prio, np.inf if due is None else float(due), -1 if dock is None else grid.dock_ids.index(dock),
            set(entry) != {"id"})


def _battery(i: int, v: dict, grid: Layout) -> float:
    b = v.get("battery")
    if b is None:
        return np.nan
    if not is_number(b) or not 0 <= b <= 1:
        raise StateError(i, "vehicle.battery", f"'vehicle.battery' is {b!r}; expected a state of charge from 0 to 1")
    if not grid.charger_ids:
        raise StateError(i, "vehicle.battery", "'vehicle.battery' is given but tasks.yaml lists no chargers; expected "
                                               "'chargers: [{id, x, y}]' in tasks.yaml to send a vehicle to charge")
    return float(b)


def requests_of(states: list, grid: Layout, reach: float) -> tuple[Requests, np.ndarray]:
    """(Requests, (N, 2) vehicle positions as given) of a batch of contract states; StateError on the
    first bad one. Requests.attrs is None unless some state gives a pending object or a battery."""
    slot_of = {tid: i for i, tid in enumerate(grid.task_ids)}
    xy, pend, dests, extras, batteries, given = [], [], [], [], [], False
    for i, state in enumerate(states):
        if not isinstance(state, dict):
            raise StateError(i, "", f"found {type(state).__name__}; expected an object with vehicle, pending, destinations")
        v = state.get("vehicle")
        if not (isinstance(v, dict) and all(is_number(v.get(k)) for k in ("x", "y"))):   # finite, fits a float
            raise StateError(i, "vehicle", f"'vehicle' is {v!r}; expected {{\"x\": metres, \"y\": metres}}")
        batteries.append(_battery(i, v, grid))
        raw = state.get("pending")
        if not isinstance(raw, list):
            raise StateError(i, "pending", f"'pending' is {raw!r}; expected a list of task ids or {{id, priority, "
                                           f"due_in_s, dock}} objects")
        entries = [_pending_entry(i, j, e, grid) for j, e in enumerate(raw)]
        given = given or any(e[4] for e in entries) or not np.isnan(batteries[-1])
        extras.append([e[1:4] for e in entries])
        lists = {}
        for key, ids in (("pending", [e[0] for e in entries]), ("destinations", state.get("destinations", []))):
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
    attrs = None
    if given:
        padded = [e + [e[0]] * (width - len(e)) for e in extras]
        attrs = Attributes(np.array([[t[0] for t in e] for e in padded], np.int64),
                           np.array([[t[1] for t in e] for e in padded], np.float64),
                           np.array([[t[2] for t in e] for e in padded], np.int64), np.array(batteries, np.float64))
    return Requests(cells, pending, np.array([len(p) for p in pend]), counts, dests, attrs), np.array(xy, float)


def choose(grid: Layout, req: Requests, policy: str, model=None, rule: Hierarchy | None = None) -> np.ndarray:
    """(N,) chosen slot per request; with attributes, -1 - charger for a vehicle sent to charge (charger_of).
    `rule`: the settings' hierarchy for states with attributes (default: the default settings')."""
    if policy not in POLICIES:
        raise LayoutError(f"--policy is {policy!r}; expected one of {', '.join(POLICIES)}")
    if policy == "model":
        return model.choose(grid, req, rule)
    if req.attrs is not None:
        rule = rule or Hierarchy(grid)
        return rule.choose(req, *BASELINES[policy]) if policy in BASELINES else rule.choose(req)
    if policy == "oracle":
        return oracle_from_counts(grid.dist, grid.task_aisle, req.counts, req.vehicle, req.pending)
    # std, opentcs: nearest task; padding repeats a row's first slot, so it never changes the answer.
    return oracle_from_counts(grid.dist, grid.task_aisle, np.zeros_like(req.counts), req.vehicle, req.pending)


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
        self._static = None                    # the floor's static channels (core.marks), for a floor network
        self._one = None                       # core.onestate.OneState of the last rule a single state came with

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

    def decide(self, grid: Layout, req: Requests, rule: Hierarchy | None = None) -> tuple[np.ndarray, np.ndarray]:
        """((N,) chosen slot, (N,) confidence): the best-scoring pending slot, and the softmax margin
        between the two best pending slots (1.0 when one task is pending). Pure: no clock, no log.

        With attributes, the levels of the rule above the paper's (feasibility, due, priority: `rule`, default
        the default settings') narrow each state's pending tasks first and the networks decide among what is
        left, as the paper's rule would; a charge decision (-1 - charger) and a single task left need no
        network and have confidence 1.0. Networks that read attributes (core.attrhead) decide among all the
        pending tasks themselves: only the charge decisions are the rule's."""
        if req.attrs is None:
            return self._decide(grid, req)
        rule = rule or Hierarchy(grid)
        if any(reads_attributes(n) for n in self.nets.values()):
            if len(req.vehicle) == 1:                          # dispatch's one state: in Python numbers
                charge, features = self.one_state(rule).assess(req)
                if charge >= 0:
                    return np.array([-1 - charge]), np.ones(1)
                return self._decide(grid, req, rule, features)
            path = rule.path_m(req)                            # the path, feasibility and features once
            feasible = rule.feasible(req, path)
            charge = rule.charge(req, feasible)
            chosen, confidence = np.where(charge >= 0, -1 - charge, 0), np.ones(len(charge))
            rows = np.flatnonzero(charge < 0)
            if len(rows):
                features = rule.features(req, feasible, path)
                chosen[rows], confidence[rows] = self._decide(grid, req if len(rows) == len(charge) else
                                                              subset(req, rows), rule,
                                                              features if len(rows) == len(charge) else features[rows])
            return chosen, confidence
        if len(req.vehicle) == 1:                              # as above
            return self._decide_within(grid, req, *self.one_state(rule).candidates(req))
        keep, charge = rule.candidates(req)
        real = np.arange(keep.shape[1])[None, :] < req.n_pending[:, None]
        left = (keep & real).sum(1)
        chosen = np.where(charge >= 0, -1 - charge, req.pending[np.arange(len(left)), (keep & real).argmax(1)])
        confidence = np.ones(len(charge))
        rows = np.flatnonzero((charge < 0) & (left > 1))
        if len(rows) == len(left) and (left == req.n_pending).all():      # nothing narrowed: the state as it is
            return self._decide(grid, Requests(req.vehicle, req.pending, req.n_pending, req.counts, req.dest))
        if len(rows):
            chosen[rows], confidence[rows] = self._decide(grid, narrowed(req, rows, keep & real))
        return chosen, confidence

    def _decide_within(self, grid: Layout, req: Requests, keep: list[bool], charge: int) -> tuple[np.ndarray,
                                                                                                 np.ndarray]:
        """decide() on one state whose candidates (core.onestate) are `keep` and `charge`, as decide() does a batch's."""
        n = int(req.n_pending[0])
        kept = [s for s, k in zip(req.pending[0, :n].tolist(), keep[:n]) if k]
        if charge >= 0 or len(kept) == 1:
            return np.array([-1 - charge if charge >= 0 else kept[0]]), np.ones(1)
        pending = req.pending if len(kept) == n else np.array([kept])
        return self._decide(grid, Requests(req.vehicle, pending, np.array([len(kept)]), req.counts, req.dest))

    def one_state(self, rule: Hierarchy) -> OneState:
        """The hierarchy's numbers for one state (core.onestate), kept while the rule is the same."""
        if self._one is None or self._one.rule is not rule:
            self._one = OneState(rule)
        return self._one

    def _decide(self, grid: Layout, req: Requests, rule: Hierarchy | None = None,
                features: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """decide() over states left to the networks; `features` (N, P, F): their tasks' attribute features
        (Hierarchy.features), computed here for the networks that read them when not given."""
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
                # A floor network's head adds the same score to every task of a state without attributes (each
                # reads PLAIN), which orders nothing: it is left out there. An image network reads the feature
                # channels in its input, whose shape its export fixes.
                reads = reads_attributes(self.nets[p]) and (req.attrs is not None or not hasattr(self.nets[p],
                                                                                               "score_marks"))
                if reads and features is None:
                    features = (rule or Hierarchy(grid)).features(req)
                f = features[rows] if reads else None
                mask = torch.zeros(len(rows), n_slots, dtype=torch.bool)
                mask[torch.arange(len(rows))[:, None], torch.from_numpy(req.pending[rows])] = True
                scores = self.scores(p, req.vehicle[rows], req.pending[rows], d, f).masked_fill(~mask, float("-inf"))
                chosen[rows] = scores.argmax(1).numpy()
                # Padding repeats a slot, and the mask is a set, so a single pending task leaves one
                # finite score: its probability is 1, the runner-up's 0, the margin 1.0.
                top = torch.softmax(scores.double(), 1).topk(min(2, n_slots), 1).values   # (B, 2)
                confidence[rows] = (top[:, 0] - (top[:, 1] if top.shape[1] > 1 else 0.0)).numpy()
        return chosen, confidence

    def scores(self, p: int, vehicle, pending, dest, features=None) -> torch.Tensor:
        """(B, S) the scores of B states by the network for p pending tasks: `vehicle` (B,) cells, `pending`
        (B, P) and `dest` (B, D) slots, `features` (B, P, F) the tasks' attribute features for a network that
        reads them. A floor network reads the states' marks (core.marks), as training and evaluation give them;
        the others read the rendered images, with the feature channels after the five for one that reads them."""
        net = self.nets[p]
        if hasattr(net, "score_marks"):
            if self._static is None:
                self._static = static_of(self.frame)
            pend, dst = torch.from_numpy(pending), torch.from_numpy(dest)
            cells, mask, marks = state_marks(self.frame, vehicle, pend, dst)
            with torch.inference_mode():
                scores = torch.cat([net.score_marks(self._static, cells[i:i + PASS_STATES], mask[i:i + PASS_STATES],
                                                    marks[i:i + PASS_STATES]) for i in range(0, len(cells), PASS_STATES)])
            if features is None:
                return scores
            # The head's score of each pending task, added as score_marks adds it, from the tasks' features as
            # they are: no (B, S, F) tensor to scatter and gather back. numpy's products on the tasks in this
            # order may round differently from score_marks' (within about 1e-6 of scores in the hundreds). Added
            # in place through numpy (the scores are this call's own tensor): a padded slot, listed twice, gets
            # its one score once, as a buffered fancy index adds.
            head = net.attribute_head.infer(np.ascontiguousarray(features, np.float32))
            scores.numpy()[np.arange(len(pending))[:, None], pending] += head
            return scores
        x = torch.from_numpy(render(self.frame, vehicle, pending, dest)).float()
        if features is not None:
            x = torch.cat([x, torch.from_numpy(render_features(self.frame, pending, features))], 1)
        return self.passes(self.net(p, x), x)

    def choose(self, grid: Layout, req: Requests, rule: Hierarchy | None = None) -> np.ndarray:
        return self.decide(grid, req, rule)[0]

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


def subset(req: Requests, rows: np.ndarray) -> Requests:
    """The states `rows` of `req`, with their attributes."""
    return Requests(req.vehicle[rows], req.pending[rows], req.n_pending[rows], req.counts[rows],
                    [req.dest[i] for i in rows], None if req.attrs is None else req.attrs.take(rows))


def narrowed(req: Requests, rows: np.ndarray, keep: np.ndarray) -> Requests:
    """The states `rows` of `req` with only the pending tasks `keep` (N, P) marks, without attributes."""
    kept = [[int(s) for s, k in zip(req.pending[i, :req.n_pending[i]], keep[i, :req.n_pending[i]]) if k]
            for i in rows]
    width = max([len(k) for k in kept] + [1])
    return Requests(req.vehicle[rows], np.array([k + [k[0]] * (width - len(k)) for k in kept], np.int64).reshape(-1, width),
                    np.array([len(k) for k in kept]), req.counts[rows], [req.dest[i] for i in rows])


def _scored(net, x: torch.Tensor) -> torch.Tensor:
    with torch.inference_mode():          # per thread: a pool's threads do not inherit the caller's mode
        return net(x)


def state_of(grid: Layout, req: Requests, i: int, xy) -> dict:
    """State i of `req` in the dispatch contract: a pending task with attributes as an object of those given,
    the vehicle's battery when given."""
    ids, a, n = grid.task_ids, req.attrs, req.n_pending[i]
    vehicle = {"x": float(xy[0]), "y": float(xy[1])}
    pending = [ids[s] for s in req.pending[i, :n]]
    if a is not None:
        if not np.isnan(a.battery[i]):
            vehicle["battery"] = float(a.battery[i])
        for j in range(n):
            extra = {**({"priority": int(a.priority[i, j])} if a.priority[i, j] else {}),
                     **({"due_in_s": float(a.due_s[i, j])} if np.isfinite(a.due_s[i, j]) else {}),
                     **({"dock": grid.dock_ids[a.dock[i, j]]} if a.dock[i, j] >= 0 else {})}
            if extra:
                pending[j] = {"id": pending[j], **extra}
    return {"vehicle": vehicle, "pending": pending, "destinations": [ids[s] for s in req.dest[i]]}


def decided(grid: Layout, req: Requests, chosen: np.ndarray) -> list[dict]:
    """What each state was answered: {task, aisle, tisa} or {charge} (a vehicle sent to a charger)."""
    out = []
    for i, c in enumerate(chosen):
        if c < 0:
            out.append({"charge": grid.charger_ids[-1 - c]})
        else:
            out.append({"task": grid.task_ids[c], "aisle": grid.aisle_names[grid.task_aisle[c]],
                        "tisa": int(1 + req.counts[i, grid.task_aisle[c]])})
    return out


def decision_messages(grid: Layout, req: Requests, chosen: np.ndarray, confidence: np.ndarray,
                      model_sha256: list[str], latency_ms: float, xy: np.ndarray | None = None,
                      source: str = "") -> list[dict]:
    """One `/decisions` message (schema pipeline.Decision) per state: the state in the dispatch contract,
    the chosen task and aisle (or the charger), the confidence, the deciding weights' SHA-256 and the latency
    (ms per state). `xy` (N, 2) metres: the positions as asked; default the centres of the vehicles' cells."""
    xy = grid.cell_centres(req.vehicle) if xy is None else np.asarray(xy, float)
    w = grid.shape[1]
    return [{"state": state_of(grid, req, i, xy[i]), **answer,
             "confidence": float(confidence[i]), "model_sha256": model_sha256[i], "latency_ms": float(latency_ms),
             "vehicle_cell": [int(req.vehicle[i] // w), int(req.vehicle[i] % w)], "source": source}
            for i, answer in enumerate(decided(grid, req, chosen))]
