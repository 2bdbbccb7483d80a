"""The data of retrain's DAgger loop, in arrays: states of any size (Pool), the selection by confidence,
the oracle's labels, the labelled set a fine-tune learns from (Mixed, with its replay of the original
training states), and the gate on two sets. No files, no MCAP, no clock: stages/retrain.py does the I/O.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import torch

from ..config.errors import LayoutError
from .batching import Batchable
from .draws import mix_pairs, mix_scenario
from .metrics import checks, paired_se
from .oracle import ranking_from_counts
from .attributes import PLAIN, Attributes, Hierarchy, draw_attributes, with_chargers
from .policy import ModelPolicy, Requests, StateError, narrowed, requests_of
from .recipe import SCENARIO_ROUND, replay_pair_round, round_rng
from .states import draw

HIST_BINS = 10                      # confidence histogram over [0, 1]
HEAD_HELDOUT_ROUND = 1 << 16        # the head's held-out states of round k: the "attributes" stream's round this + k


# ---------------------------------------------------------------- states of any size, as padded arrays

ATTRIBUTE_ARRAYS = ("priority", "due_s", "dock", "battery")      # a Pool's attributes, as its file keeps them


@dataclasses.dataclass
class Pool:
    """States with any number of pending tasks and destinations: rows padded with -1."""
    vehicle: np.ndarray      # (N,) flat cell
    pending: np.ndarray      # (N, Pmax) slot indices, -1 past the row's count
    dest: np.ndarray         # (N, Dmax) slot indices, -1 past the row's count
    source: np.ndarray       # (N,) index into the run's list of sources
    attrs: Attributes | None = None     # aligned with `pending` (any values past a row's count); None: none

    def __len__(self) -> int:
        return len(self.vehicle)

    def arrays(self) -> dict:
        out = {"vehicle": self.vehicle, "pending": self.pending, "dest": self.dest, "source": self.source}
        if self.attrs is not None:
            out.update({k: getattr(self.attrs, k) for k in ATTRIBUTE_ARRAYS})
        return out

    @classmethod
    def load(cls, path) -> "Pool":
        """A Pool from the .npz file arrays() was saved to."""
        with np.load(path, allow_pickle=False) as z:
            return cls.of(z)

    @classmethod
    def of(cls, z) -> "Pool":
        """A Pool from an open .npz file (np.load) that holds arrays()."""
        attrs = Attributes(*(z[k] for k in ATTRIBUTE_ARRAYS)) if "priority" in z.files else None
        return cls(z["vehicle"], z["pending"], z["dest"], z["source"], attrs)

    def take(self, idx) -> "Pool":
        return Pool(self.vehicle[idx], self.pending[idx], self.dest[idx], self.source[idx],
                    None if self.attrs is None else self.attrs.take(idx))

    def requests(self, n_aisles: int, task_aisle: np.ndarray) -> Requests:
        """The states as core.policy.Requests (short rows padded with their first slot, as dispatch pads them, and
        their attributes with the first task's)."""
        n_pend = (self.pending >= 0).sum(1)
        real = self.pending >= 0
        pending = np.where(real, self.pending, self.pending[:, :1])
        dests = [row[row >= 0].tolist() for row in self.dest]
        attrs = None
        if self.attrs is not None:
            a = self.attrs
            attrs = Attributes(*(np.where(real, v, v[:, :1]) for v in (a.priority, a.due_s, a.dock)), a.battery)
        return Requests(self.vehicle, pending, n_pend, self.counts(n_aisles, task_aisle), dests, attrs)

    def counts(self, n_aisles: int, task_aisle: np.ndarray) -> np.ndarray:
        """(N, A) other-vehicle destinations per aisle (the padding left out)."""
        counts = np.zeros((len(self), n_aisles), np.int64)
        rows, cols = np.nonzero(self.dest >= 0)
        np.add.at(counts, (rows, task_aisle[self.dest[rows, cols]]), 1)
        return counts


def pad(rows: list[list[int]], width: int | None = None) -> np.ndarray:
    """(N, W) the rows padded with -1, W the longest row (at least `width` and 1)."""
    width = max([len(r) for r in rows] + [width or 0, 1])
    out = np.full((len(rows), width), -1, np.int64)
    for i, r in enumerate(rows):
        out[i, :len(r)] = r
    return out


def concat(pools: list[Pool]) -> Pool:
    """One Pool of several, padded to the widest; with attributes when every one of them has them."""
    pools = [p for p in pools if len(p)]
    if not pools:
        return Pool(np.zeros(0, np.int64), np.full((0, 1), -1, np.int64), np.full((0, 1), -1, np.int64),
                    np.zeros(0, np.int64))
    pw, dw = max(p.pending.shape[1] for p in pools), max(p.dest.shape[1] for p in pools)

    def widen(a, w, fill=-1):
        return np.pad(a, ((0, 0), (0, w - a.shape[1])), constant_values=fill)
    attrs = None
    if all(p.attrs is not None for p in pools):
        attrs = Attributes(*(np.concatenate([widen(getattr(p.attrs, k), pw, fill) for p in pools])
                             for k, fill in (("priority", 0), ("due_s", np.inf), ("dock", -1))),
                           np.concatenate([p.attrs.battery for p in pools]))
    return Pool(np.concatenate([p.vehicle for p in pools]), np.concatenate([widen(p.pending, pw) for p in pools]),
                np.concatenate([widen(p.dest, dw) for p in pools]), np.concatenate([p.source for p in pools]), attrs)


def pool_of_states(states, source: int) -> Pool:
    """A core.states.States (fixed counts) as a Pool."""
    return Pool(states.vehicle.astype(np.int64), states.pending.astype(np.int64),
                states.dest.astype(np.int64) if states.dest.shape[1] else np.full((len(states), 1), -1, np.int64),
                np.full(len(states), source, np.int64))


def pools_from_decisions(path, decisions: list[dict], grid, reach: float, source: int, rule=None,
                         whole: bool = False) -> tuple[Pool, Pool | None]:
    """The states of logged decisions (pipeline.Decision messages), read once: (the states as the networks decided
    them, with `whole` the states with attributes whole, else None); one clear error, naming `path` (the log, or
    the roll-out the messages came from), for a state this layout cannot read. A state with attributes is kept as
    the networks decided it: its pending tasks narrowed by the rule's upper levels (`rule`, a
    core.attributes.Hierarchy, default the default settings'), where the paper's rule, the label, is the extended
    rule's choice; a charge decision, which no network made, is left out. The whole states (for the attribute
    head) keep all their pending tasks and their attributes, the same rows as the narrowed ones; none when no
    state has attributes."""
    states = []
    for i, d in enumerate(decisions):
        if not isinstance(d, dict) or "state" not in d:
            raise LayoutError(f"{path}: /decisions message {i} has no 'state'; expected pipeline.Decision messages")
        states.append(d["state"])
    try:
        req, _ = requests_of(states, grid, reach)
    except StateError as exc:
        raise LayoutError(f"{path}: /decisions message {exc.index}, {exc} (layout {grid.name}); expected "
                          f"decisions made on this layout") from None
    if req.attrs is None:
        return pool_of_requests(req, source), (concat([]) if whole else None)
    keep, charge = (rule or Hierarchy(grid)).candidates(req)
    rows = np.flatnonzero(charge < 0)
    full = None
    if whole:
        full = pool_of_requests(Requests(req.vehicle[rows], req.pending[rows], req.n_pending[rows], req.counts[rows],
                                         [req.dest[i] for i in rows]), source)
        w, a = full.pending.shape[1], req.attrs.take(rows)
        full.attrs = Attributes(a.priority[:, :w], a.due_s[:, :w], a.dock[:, :w], a.battery)
    return pool_of_requests(narrowed(req, rows, keep), source), full


def pool_of_requests(req: Requests, source: int) -> Pool:
    """core.policy.Requests (short rows padded with their first slot) as a Pool (padded with -1), without attributes."""
    pend = pad([list(r[:n]) for r, n in zip(req.pending.tolist(), req.n_pending)])
    return Pool(req.vehicle.astype(np.int64), pend, pad(req.dest), np.full(len(pend), source, np.int64))


# ---------------------------------------------------------------- labels

def oracle_ranks(grid, pool: Pool) -> tuple[np.ndarray, np.ndarray]:
    """((N, Pmax) the oracle's order of each state's pending slots, (N, Pmax) its tie groups), both padded
    past a row's count with its last real entry: core.oracle's one sort, once per pending count."""
    counts = pool.counts(len(grid.aisle_names), grid.task_aisle)
    n_pend = (pool.pending >= 0).sum(1)
    order, groups = np.empty_like(pool.pending), np.empty_like(pool.pending)
    for p in np.unique(n_pend):
        rows = np.flatnonzero(n_pend == p)
        order[rows, :p], groups[rows, :p] = ranking_from_counts(grid.dist, grid.task_aisle, counts[rows],
                                                                pool.vehicle[rows], pool.pending[rows, :p])
        order[rows, p:], groups[rows, p:] = order[rows, p - 1:p], groups[rows, p - 1:p]
    return order, groups


def extended_ranks(grid, pool: Pool, rule: Hierarchy) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """oracle_ranks' (order, tie groups) by the extended rule (Hierarchy.ranking) of a Pool with attributes, and
    (N, Pmax, F) each pending task's features (Hierarchy.features), all padded past a row's count with its last
    real entry (the features with its first task's, as its padded slots repeat the first)."""
    req = pool.requests(len(grid.aisle_names), grid.task_aisle)
    order, groups = np.empty_like(pool.pending), np.empty_like(pool.pending)
    features = np.empty((*pool.pending.shape, len(PLAIN)), np.float32)
    for p in np.unique(req.n_pending):
        rows = np.flatnonzero(req.n_pending == p)
        cols = np.broadcast_to(np.arange(p), (len(rows), p))
        sub = Requests(req.vehicle[rows], req.pending[rows, :p], req.n_pending[rows], req.counts[rows], [],
                       req.attrs.take(rows, cols))
        order[rows, :p], groups[rows, :p] = rule.ranking(sub)
        features[rows, :p] = rule.features(sub)
        order[rows, p:], groups[rows, p:] = order[rows, p - 1:p], groups[rows, p - 1:p]
        features[rows, p:] = features[rows, :1]
    return order, groups, features


def oracle_labels(grid, pool: Pool) -> tuple[np.ndarray, np.ndarray]:
    """((N,) the oracle's slot, (N, Pmax) its order of the pending slots, padded with its last real one:
    core.losses.ranked_ce then adds a forced term (zero loss) and terms with every slot masked, which add a
    constant (log of the slots) to the loss and nothing to its gradient)."""
    order = oracle_ranks(grid, pool)[0]
    return order[:, 0].copy(), order


class Mixed:
    """Labelled states of any size for core.learn.train_scenario and predict (the interface of Batchable):
    each batch is scored in two groups, states with destinations (padded by repeating the first, which
    renders the same marks) and states without, as ModelPolicy.decide does."""

    # No distance targets (Batchable.dist): a fine-tune of a floor net with the distance head trains its
    # ranking only (core.learn.distance_weight gives 0); the head is for training, decisions never read it.
    dist = None

    def __init__(self, grid, frame, pool: Pool, depth: int = 5, rule: Hierarchy | None = None):
        self.frame, self.pool = frame, pool
        # with `rule` (a Pool with attributes, for the attribute head): the extended rule's order and the features
        self.features = None
        if rule is None:
            order, groups = oracle_ranks(grid, pool)
        else:
            order, groups, features = extended_ranks(grid, pool, rule)
            self.features = torch.from_numpy(features)
        n, n_slots = len(pool), len(grid.task_ids)
        self.vehicle = torch.from_numpy(pool.vehicle)
        self.pending = torch.from_numpy(np.where(pool.pending >= 0, pool.pending, pool.pending[:, :1]))
        self.dest = torch.from_numpy(np.where(pool.dest >= 0, pool.dest, pool.dest[:, :1]))
        self.has_dest = torch.from_numpy(pool.dest[:, 0] >= 0)
        self.mask = torch.zeros(n, n_slots, dtype=torch.bool)
        self.mask[torch.arange(n)[:, None], self.pending] = True
        # The oracle's order to a depth of `depth` tasks: the ranked loss's terms are one pass each, and a
        # saturated floor's 60 pending tasks would cost 60 passes a batch for choices that never matter.
        self.y, self.order = torch.from_numpy(order[:, 0].copy()), torch.from_numpy(order[:, :depth])
        # the rule's exact ties along that order, for the ranked loss with train.ties "any" (core.batching.Batchable.ties)
        self.ties = torch.from_numpy(groups[:, :depth])

    def __len__(self) -> int:
        return len(self.y)

    def to(self, device) -> "Mixed":
        if torch.device(device).type != "cpu":
            raise LayoutError("retrain: fine-tunes on the CPU only; expected train.device: cpu")
        return self

    def scores(self, net, idx) -> torch.Tensor:
        """(B, S) the network's scores of the states `idx` (indices or a slice)."""
        idx = torch.arange(len(self))[idx] if isinstance(idx, slice) else idx
        out = None
        for with_dest in (True, False):
            sel = self.has_dest[idx] == with_dest
            rows = idx[sel]
            if not len(rows):
                continue
            dest = self.dest[rows] if with_dest else self.dest[rows, :0]
            part = Batchable(self.frame, self.vehicle[rows], self.pending[rows], dest, self.mask[rows],
                             self.y[rows], self.order[rows],
                             features=None if self.features is None else self.features[rows]).scores(net, slice(None))
            if out is None:
                out = part.new_empty((len(idx), part.shape[1]))
            out[sel] = part
        return out


# ---------------------------------------------------------------- selection

def confidences(model: ModelPolicy, grid, pool: Pool, chunk: int = 4096) -> np.ndarray:
    """(N,) the model's confidence (softmax margin of its two best pending tasks) on each state."""
    out = np.empty(len(pool))
    for lo in range(0, len(pool), chunk):
        part = pool.take(slice(lo, lo + chunk))
        out[lo:lo + chunk] = model.decide(grid, part.requests(len(grid.aisle_names), grid.task_aisle))[1]
    return out


def select(confidence: np.ndarray, budget: int, how: str, random_share: float, rng: np.random.Generator) -> np.ndarray:
    """Indices of the states to label: the `budget` least confident (a `random_share` of the budget drawn
    uniformly from the rest instead), or `budget` uniform ones; every state when there are fewer."""
    n = len(confidence)
    if n <= budget:
        return np.arange(n)
    if how == "random":
        return np.sort(rng.choice(n, budget, replace=False))
    n_rand = int(round(budget * random_share))
    ranked = np.argsort(confidence, kind="stable")              # least confident first
    low = ranked[:budget - n_rand]
    rest = ranked[budget - n_rand:]
    return np.sort(np.concatenate([low, rng.choice(rest, n_rand, replace=False)]))


def with_choice(pool: Pool) -> np.ndarray:
    """Indices of the states with two or more pending tasks: the only ones whose label teaches anything
    (with one, the choice is forced and both losses are zero)."""
    return np.flatnonzero((pool.pending >= 0).sum(1) >= 2)


def selection(gathered: Pool, conf: np.ndarray, r, seed: int, k: int) -> np.ndarray:
    """Indices into `gathered` of round `k`'s states to label (retrain settings `r`): select among the
    states with a choice, its random part from the round's "select" stream."""
    choosable = with_choice(gathered)
    return choosable[select(conf[choosable], r.budget, r.select, r.random_share, round_rng(seed, k, "select"))]


def histogram(confidence: np.ndarray) -> list[int]:
    """Counts of `confidence` in HIST_BINS equal bins over [0, 1]."""
    return np.histogram(np.clip(confidence, 0, 1), bins=HIST_BINS, range=(0.0, 1.0))[0].tolist()


# ---------------------------------------------------------------- the fine-tune's inputs

def replay_pool(grid, sc, settings, k: int, over_mixes: bool = False) -> Pool:
    """`retrain.replay` of scenario `sc`'s original training states (the scenarios stage's seed stream,
    drawn again), a different subset each round `k`; source -1.

    `over_mixes` (training drew fresh states from train.pending_mix / fleet_mix, as the floor preset does):
    the replay is drawn instead over every pair of the mixes, an equal share each, from the "replay" stream
    (round k), so that the fine-tune keeps seeing the crowded states training taught, not only the
    scenario's own count."""
    pairs = mix_pairs(settings.train.pending_mix, settings.train.fleet_mix)
    if over_mixes and pairs != [(None, None)]:
        n = -(-settings.retrain.replay // len(pairs))
        return concat([pool_of_states(draw(grid, mix_scenario(sc, len(grid.task_ids), p, v), n, settings.seed,
                                           "replay", replay_pair_round(k, j)), -1)
                       for j, (p, v) in enumerate(pairs)]).take(np.arange(settings.retrain.replay))
    original = draw(grid, sc, sc.train, settings.seed, "train", SCENARIO_ROUND)
    keep = round_rng(settings.seed, k, "replay").permutation(len(original))[:settings.retrain.replay]
    return pool_of_states(original, -1).take(np.sort(keep))


def head_rule(grid, settings) -> Hierarchy:
    """The extended rule the attribute head learns (as train labels it: on a layout without chargers, its docks
    stand in for them)."""
    return Hierarchy(with_chargers(grid, Hierarchy(grid, settings)), settings)


def head_selection(pool: Pool, settings, k: int) -> Pool:
    """The logged states with attributes that round `k`'s attribute head learns: `retrain.budget` of them drawn
    uniformly (they are labelled by the rule at no cost; the confidence of a choice the upper levels made is no
    measure of the head's errors)."""
    rng = round_rng(settings.seed, k, "head")
    return pool.take(np.sort(rng.permutation(len(pool))[:settings.retrain.budget]))


def with_drawn_attributes(pool: Pool, grid, settings, k: int, stream: str) -> Pool:
    """`pool`'s states with attributes drawn onto them as settings.mix says (round `k`'s `stream`)."""
    attrs = draw_attributes(round_rng(settings.seed, k, stream), len(pool), pool.pending.shape[1], settings.mix,
                            len(grid.dock_ids))
    return dataclasses.replace(pool, attrs=attrs)


def head_sets(grid, frame, logged: Pool, sc, settings, k: int, over_mixes: bool) -> tuple[Mixed, Mixed]:
    """(training set, held-out set) of round `k`'s attribute head: the logged states with attributes `logged` (every
    round's selection so far) and a replay of the original training states with attributes drawn onto them, labelled
    by the extended rule's whole order; held out, train.holdout fresh states of the scenario with their own draws."""
    rule, replay = head_rule(grid, settings), replay_pool(grid, sc, settings, k, over_mixes)
    train = concat([logged, with_drawn_attributes(replay, grid, settings, k, "head_replay")])
    held = pool_of_states(draw(grid, sc, settings.train.holdout, settings.seed, "attributes",
                               HEAD_HELDOUT_ROUND + k), -1)
    depth = max(s.pending for s in settings.scenarios)
    return (Mixed(grid, frame, train, depth, rule),
            Mixed(grid, frame, with_drawn_attributes(held, grid, settings, k, "head_heldout"), depth, rule))


def fine_tune_config(settings):
    """The train settings of a fine-tune: retrain's rate and threads, and no early stop at the held-out
    target (the on-policy states it is given are not the scenario's)."""
    r = settings.retrain
    return dataclasses.replace(settings.train, lr=r.lr, target_accuracy=1.0, threads=r.threads)


# ---------------------------------------------------------------- the gate on two sets

def on_policy_checks(cand: float, inc: float, n: int, settings, check: str = "on_policy_vs_promoted") -> list[dict]:
    """No regression beyond noise on the held-out on-policy states (the gate's promoted_z), or on another set of
    `n` states both models decided (`check` names it)."""
    se = paired_se({"states": n, "accuracy_pending": cand}, {"states": n, "accuracy_pending": inc})
    floor = inc - settings.gate.promoted_z * se
    return [{"check": check, "value": cand, "ok": cand >= floor,
             "bar": f">= {floor:.4f} (promoted {inc:.4f} - {settings.gate.promoted_z:g} SE)"}]


def gain(cand: dict, inc: dict, z: float) -> tuple[bool, float]:
    """(beats the incumbent by more than z paired SE, the margin it needed)."""
    se = paired_se(cand, inc)
    return cand["accuracy_pending"] - inc["accuracy_pending"] > z * se, z * se


def scenario_gate(sc, e: dict, settings) -> tuple[list[dict], list[dict]]:
    """(checks, gains) of one scenario's evaluation `e` (retrain's eval.json entry): every bar of the gate
    stage plus no on-policy regression; the gain on the on-policy set (when it has states), then the test set."""
    m, inc, op = e["test"], e["incumbent"], e["on_policy"]
    z, result, gains = settings.retrain.improve_z, checks(m, sc.name, settings, inc), []
    if op["states"]:
        result += on_policy_checks(op["accuracy"], op["incumbent_accuracy"], op["states"], settings)
    if e.get("attributes"):          # a network that reads attributes: against the extended rule, as evaluate scores it
        a = e["attributes"]
        result += on_policy_checks(a["accuracy"], a["incumbent_accuracy"], a["states"], settings,
                                   "attributes_vs_promoted")
        g, need = gain({"states": op["states"], "accuracy_pending": op["accuracy"]},
                       {"states": op["states"], "accuracy_pending": op["incumbent_accuracy"]}, z)
        gains.append({"scenario": sc.name, "set": "on_policy", "gain": op["accuracy"] - op["incumbent_accuracy"],
                      "needed": need, "ok": g})
    g, need = gain(m, inc, z)
    gains.append({"scenario": sc.name, "set": "test", "gain": m["accuracy_pending"] - inc["accuracy_pending"],
                  "needed": need, "ok": g})
    return result, gains


def decide(ev: dict, settings) -> dict:
    """The gate on two sets, from a round's evaluation `ev`: promoted when every scenario passes its checks
    and one set gains beyond `improve_z` paired SE somewhere (a tie on both is never promoted). Returns
    {promoted, outcome, checks (per scenario), gains, before, after}."""
    report, all_ok, gains = {}, True, []
    for sc in settings.scenarios:
        result, got = scenario_gate(sc, ev["scenarios"][sc.name], settings)
        gains += got
        ok = all(c["ok"] for c in result)
        all_ok &= ok
        report[sc.name] = {"checks": result, "passed": ok}
    promote_it = all_ok and any(g["ok"] for g in gains)
    before = {sc: {"test_accuracy": e["incumbent"]["accuracy_pending"], "on_policy_accuracy": e["on_policy"]["incumbent_accuracy"]}
              for sc, e in ev["scenarios"].items()}
    after = {sc: {"test_accuracy": e["test"]["accuracy_pending"], "on_policy_accuracy": e["on_policy"]["accuracy"]}
             for sc, e in ev["scenarios"].items()}
    why = ("promoted" if promote_it else "kept: " + ("no gain beyond noise on either set (a tie is not promoted)"
                                                     if all_ok else "a check failed: " + ", ".join(
        f"{n} {c['check']}" for n, rep in report.items() for c in rep["checks"] if not c["ok"])))
    return {"promoted": promote_it, "outcome": why, "checks": report, "gains": gains, "before": before, "after": after}
