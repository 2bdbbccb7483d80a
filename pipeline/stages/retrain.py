"""Retrain: the promoted model keeps learning from the states it meets itself (DAgger, with the oracle
as a free teacher).

Reads:  artifacts/<layout>/{layout.npz, segment.npz, promoted/}, decision logs (`--logs`, MCAP
        /decisions) or none (then the simulator rolls the promoted model out)
Writes: artifacts/<layout>/retrain/round-<k>/{gathered.npz, selected.npz, heldout.npz, train/<s>/
        checkpoint.pt, model-<s>.pt, eval.json, result.json}, retrain/run.json, promoted/ (when the
        candidate passes), logs/retrain-*.mcap

One round: gather states (the logged decisions' states, or the promoted model's roll-out shifts over
`retrain.rollout_rates` x `rollout_fleets`); score them with the promoted model and keep the `budget`
least confident (softmax margin of the two best pending tasks) plus a `random_share`, or a uniform
draw (`select: random`), both among the states with a choice (a state with one pending task carries
no gradient, so labelling it is wasted); label them with the oracle; fine-tune the promoted weights
on every round's selected states so far plus `replay` of the original training states; evaluate on the standard test
states and on held-out on-policy states (roll-outs of the promoted model on other seeds); gate: every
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
from tqdm import tqdm

from ..artifacts import (CARD, Checkpoint, layout_lock, load_layout, load_model, load_regions, promote, provenance,
                         read_card, read_json, save_model, save_npz, verify_weights, write_json)
from ..audit import read_log, sha256_file
from ..audit.codehash import code_sha256
from ..config import LayoutError
from ..core.learn import Batchable, fingerprint, mix_pairs, mix_scenario, seed_text, train_scenario
from ..core.metrics import checks, eval_states, evaluate_model, paired_se, reusable
from ..core.oracle import key_groups, oracle_from_counts, rule_keys
from ..core.policy import ModelPolicy, Requests, StateError, requests_of
from ..core.states import draw, frame_of
from ..artifacts.policy import ensure_derived
from ..audit.begin import begin

HIST_BINS = 10                      # confidence histogram over [0, 1]
HELDOUT_SEED = 10_000               # held-out shifts: seeds 10,000 + 1000 * round + i; gathering: 1000 * round + i (a round
                                    # 10 later gathers on a held-out seed of an earlier round, with another model)


# ---------------------------------------------------------------- states of any size, as padded arrays

@dataclasses.dataclass
class Pool:
    """States with any number of pending tasks and destinations: rows padded with -1."""
    vehicle: np.ndarray      # (N,) flat cell
    pending: np.ndarray      # (N, Pmax) slot indices, -1 past the row's count
    dest: np.ndarray         # (N, Dmax) slot indices, -1 past the row's count
    source: np.ndarray       # (N,) index into the run's list of sources

    def __len__(self) -> int:
        return len(self.vehicle)

    def arrays(self) -> dict:
        return {"vehicle": self.vehicle, "pending": self.pending, "dest": self.dest, "source": self.source}

    def take(self, idx) -> "Pool":
        return Pool(self.vehicle[idx], self.pending[idx], self.dest[idx], self.source[idx])

    def requests(self, n_aisles: int, task_aisle: np.ndarray) -> Requests:
        """The states as core.policy.Requests (short rows padded with their first slot, as dispatch pads them)."""
        n_pend = (self.pending >= 0).sum(1)
        first = self.pending[:, :1]
        pending = np.where(self.pending >= 0, self.pending, first)
        dests = [row[row >= 0].tolist() for row in self.dest]
        return Requests(self.vehicle, pending, n_pend, self.counts(n_aisles, task_aisle), dests)

    def counts(self, n_aisles: int, task_aisle: np.ndarray) -> np.ndarray:
        """(N, A) other-vehicle destinations per aisle (the padding left out)."""
        counts = np.zeros((len(self), n_aisles), np.int64)
        rows, cols = np.nonzero(self.dest >= 0)
        np.add.at(counts, (rows, task_aisle[self.dest[rows, cols]]), 1)
        return counts


def pad(rows: list[list[int]], width: int | None = None) -> np.ndarray:
    width = max([len(r) for r in rows] + [width or 0, 1])
    out = np.full((len(rows), width), -1, np.int64)
    for i, r in enumerate(rows):
        out[i, :len(r)] = r
    return out


def concat(pools: list[Pool]) -> Pool:
    """One Pool of several, padded to the widest."""
    pools = [p for p in pools if len(p)]
    if not pools:
        return Pool(np.zeros(0, np.int64), np.full((0, 1), -1, np.int64), np.full((0, 1), -1, np.int64),
                    np.zeros(0, np.int64))
    pw, dw = max(p.pending.shape[1] for p in pools), max(p.dest.shape[1] for p in pools)

    def widen(a, w):
        return np.pad(a, ((0, 0), (0, w - a.shape[1])), constant_values=-1)
    return Pool(np.concatenate([p.vehicle for p in pools]), np.concatenate([widen(p.pending, pw) for p in pools]),
                np.concatenate([widen(p.dest, dw) for p in pools]), np.concatenate([p.source for p in pools]))


def pool_of_states(states, source: int) -> Pool:
    """A core.states.States (fixed counts) as a Pool."""
    return Pool(states.vehicle.astype(np.int64), states.pending.astype(np.int64),
                states.dest.astype(np.int64) if states.dest.shape[1] else np.full((len(states), 1), -1, np.int64),
                np.full(len(states), source, np.int64))


def load_pool(path: Path) -> Pool:
    with np.load(path, allow_pickle=False) as z:
        return Pool(z["vehicle"], z["pending"], z["dest"], z["source"])


def oracle_labels(grid, pool: Pool) -> tuple[np.ndarray, np.ndarray]:
    """((N,) the oracle's slot, (N, Pmax) its order of the pending slots, padded with its last real one:
    core.model.ranked_ce then adds a forced term (zero loss) and terms with every slot masked, which add a
    constant (log of the slots) to the loss and nothing to its gradient)."""
    req = pool.requests(len(grid.aisle_names), grid.task_aisle)
    order = np.empty_like(pool.pending)
    n_pend = req.n_pending
    for p in np.unique(n_pend):
        rows = np.flatnonzero(n_pend == p)
        rest, counts, veh = pool.pending[rows, :p], req.counts[rows], pool.vehicle[rows]
        for k in range(p):
            order[rows, k] = oracle_from_counts(grid.dist, grid.task_aisle, counts, veh, rest)
            if k + 1 < p:
                rest = rest[rest != order[rows, k:k + 1]].reshape(len(rows), p - k - 1)
        order[rows, p:] = order[rows, p - 1:p]
    return order[:, 0].copy(), order


class Mixed:
    """Labelled states of any size for core.learn.train_scenario and predict (the interface of Batchable):
    each batch is scored in two groups, states with destinations (padded by repeating the first, which
    renders the same marks) and states without, as ModelPolicy.decide does."""

    # No distance targets (Batchable.dist): a fine-tune of a floor net with the distance head trains its
    # ranking only (core.learn.distance_weight gives 0); the head is for training, decisions never read it.
    dist = None

    def __init__(self, grid, frame, pool: Pool, depth: int = 5):
        self.frame, self.pool = frame, pool
        y, order = oracle_labels(grid, pool)
        n, n_slots = len(pool), len(grid.task_ids)
        self.vehicle = torch.from_numpy(pool.vehicle)
        self.pending = torch.from_numpy(np.where(pool.pending >= 0, pool.pending, pool.pending[:, :1]))
        self.dest = torch.from_numpy(np.where(pool.dest >= 0, pool.dest, pool.dest[:, :1]))
        self.has_dest = torch.from_numpy(pool.dest[:, 0] >= 0)
        self.mask = torch.zeros(n, n_slots, dtype=torch.bool)
        self.mask[torch.arange(n)[:, None], self.pending] = True
        # The oracle's order to a depth of `depth` tasks: the ranked loss's terms are one pass each, and a
        # saturated floor's 60 pending tasks would cost 60 passes a batch for choices that never matter.
        self.y, self.order = torch.from_numpy(y), torch.from_numpy(order[:, :depth])
        # the rule's exact ties along that order, for the ranked loss with train.ties "any" (core.learn.Batchable.ties)
        counts = pool.counts(len(grid.aisle_names), grid.task_aisle)
        self.ties = torch.from_numpy(key_groups(rule_keys(grid.dist, grid.task_aisle, counts, pool.vehicle, order))[:, :depth])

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
                             self.y[rows], self.order[rows]).scores(net, slice(None))
            if out is None:
                out = part.new_empty((len(idx), part.shape[1]))
            out[sel] = part
        return out


def accuracy(net, data: Mixed) -> float:
    from ..core.learn import predict
    return float((predict(net, data)[0] == data.y).float().mean()) if len(data) else float("nan")


# ---------------------------------------------------------------- gathering

def decision_files(paths: list[Path]) -> list[Path]:
    """The MCAP files named, a folder giving every *.mcap under it (sorted); a missing path is an error."""
    files = []
    for p in paths:
        p = Path(p)
        if p.is_dir():
            found = sorted(p.rglob("*.mcap"))
            if not found:
                raise LayoutError(f"{p}: no *.mcap files; expected decision logs (MCAP with a /decisions topic)")
            files += found
        elif p.is_file():
            files.append(p)
        else:
            raise LayoutError(f"{p}: not found; expected a decision log (.mcap) or a folder of them")
    return files


def pool_from_decisions(path: Path, decisions: list[dict], grid, reach: float, source: int) -> Pool:
    """The states of logged decisions; one clear error for a state this layout cannot read."""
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
    pend = [list(r[:n]) for r, n in zip(req.pending.tolist(), req.n_pending)]
    return Pool(req.vehicle.astype(np.int64), pad(pend), pad(req.dest), np.full(len(states), source, np.int64))


def read_logs(files: list[Path], grid, reach: float, named: set) -> tuple[list[Pool], list[dict]]:
    """(pools, sources) of every log's decisions. A file named on the command line without decisions is an
    error; one found in a folder (a stage's audit log) is skipped."""
    pools, sources = [], []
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
        pools.append(pool_from_decisions(f, decisions, grid, reach, len(sources)))
        sources.append({"kind": "log", "path": str(f), "sha256": sha256_file(f), "states": len(decisions),
                        "complete": log["complete"]})
    if not pools:
        raise LayoutError(f"{', '.join(map(str, files))}: no /decisions messages in any of them; expected decision logs")
    return pools, sources


def rollouts(plan, settings, model: ModelPolicy, seeds: list[int], first_source: int,
             progress: bool) -> tuple[list[Pool], list[dict]]:
    """The states the model decides in simulated shifts: every rollout rate x fleet x seed."""
    from ..sim.fleet import run_one
    r = settings.retrain
    runs = [(rate, fleet, s) for rate in r.rollout_rates for fleet in r.rollout_fleets for s in seeds]
    pools, sources = [], []
    for rate, fleet, seed in tqdm(runs, desc="  roll-outs", disable=not progress, unit="shift"):
        cfg = dataclasses.replace(settings.simulate, task_rate_per_hour=float(rate), vehicles=int(fleet),
                                  hours=r.rollout_hours, scene_seconds=0.0)
        got = []
        summary = run_one(plan, cfg, "model", seed, model, on_decision=got.append)
        # read back as a decision log is: the messages' positions are their cells' centres
        pools.append(pool_from_decisions(Path(f"roll-out rate {rate} fleet {fleet} seed {seed}"), got, plan.grid,
                                         settings.reach, first_source + len(sources)))
        sources.append({"kind": "rollout", "rate": rate, "fleet": fleet, "seed": seed, "hours": r.rollout_hours,
                        "states": len(got), "pallets_per_hour": summary["pallets_per_hour"]})
    return pools, sources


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


def histogram(confidence: np.ndarray) -> list[int]:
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
                                           "replay", k * 4096 + j), -1)
                       for j, (p, v) in enumerate(pairs)]).take(np.arange(settings.retrain.replay))
    original = draw(grid, sc, sc.train, settings.seed, "train", 0)
    keep = np.random.default_rng([settings.seed, k, 11]).permutation(len(original))[:settings.retrain.replay]
    return pool_of_states(original, -1).take(np.sort(keep))


def fine_tune_config(settings):
    """The train settings of a fine-tune: retrain's rate and threads, and no early stop at the held-out
    target (the on-policy states it is given are not the scenario's)."""
    r = settings.retrain
    return dataclasses.replace(settings.train, lr=r.lr, target_accuracy=1.0, threads=r.threads)


# ---------------------------------------------------------------- the gate on two sets

def on_policy_checks(cand: float, inc: float, n: int, settings) -> list[dict]:
    """No regression beyond noise on the held-out on-policy states (the gate's promoted_z)."""
    se = paired_se({"states": n, "accuracy_pending": cand}, {"states": n, "accuracy_pending": inc})
    floor = inc - settings.gate.promoted_z * se
    return [{"check": "on_policy_vs_promoted", "value": cand, "ok": cand >= floor,
             "bar": f">= {floor:.4f} (promoted {inc:.4f} - {settings.gate.promoted_z:g} SE)"}]


def gain(cand: dict, inc: dict, z: float) -> tuple[bool, float]:
    """(beats the incumbent by more than z paired SE, the margin it needed)."""
    se = paired_se(cand, inc)
    return cand["accuracy_pending"] - inc["accuracy_pending"] > z * se, z * se


# ---------------------------------------------------------------- the run

def run(layout_dir, artifacts_root=None, logs: list[Path] | None = None, rounds: int | None = None,
        select: str | None = None, budget: int | None = None, progress: bool = True) -> dict:
    """`retrain LAYOUT [--logs ...] [--rounds K] [--select ...] [--budget N]`; returns the rounds' results."""
    over = {k: v for k, v in (("rounds", rounds), ("select", select), ("budget", budget)) if v is not None}
    layout_dir = Path(layout_dir)
    settings, out, log = begin("retrain", layout_dir, Path(artifacts_root or "artifacts"),
                               {"retrain": over} if over else None,
                               extra_config={"logs": [str(p) for p in logs or []]})
    r = settings.retrain
    results = []
    threads = torch.get_num_threads()
    torch.set_num_threads(r.threads)
    try:
        with log, layout_lock(out, "retrain"):
            results = rounds_of(layout_dir, out, settings, logs, log, progress)
    finally:
        torch.set_num_threads(threads)
    return {"rounds": results}


def rounds_of(layout_dir: Path, out: Path, settings, logs, log, progress: bool) -> list[dict]:
    """The run inside its log and the layout's lock: resume or start, then every round."""
    r, results = settings.retrain, []
    promoted = out / "promoted"
    if not (promoted / CARD).is_file():
        raise LayoutError(f"{promoted}: no promoted model to retrain; expected one from `make layout LAYOUT=...`")
    ensure_derived(layout_dir, out, settings, log)
    grid = load_layout(out / "layout.npz")
    regions = load_regions(out)
    frame = frame_of(grid)
    # never this run's own log (a --logs folder may be the layout's logs/): it grows while the run goes
    files = [f for f in decision_files(logs) if f.resolve() != log.path.resolve()] if logs else []
    named = {Path(p) for p in logs or [] if Path(p).is_file()}
    # The request: a rerun of the same one (a killed run) continues; another starts after the kept rounds.
    request = fingerprint(r, [(str(f), sha256_file(f)) for f in files], settings.seed,
                          seed_text(settings.train, settings.train.preset), [dataclasses.asdict(s) for s in settings.scenarios])
    root = out / "retrain"
    root.mkdir(parents=True, exist_ok=True)
    state = read_json(root / "run.json") or {}
    kept = sorted(int(p.name.split("-")[1]) for p in root.glob("round-*") if (p / "result.json").is_file())
    for p in root.glob("round-*"):                     # a round another request left unfinished
        if not (p / "result.json").is_file() and not (state.get("request") == request and not state.get("done")):
            shutil.rmtree(p)
    if state.get("request") == request and not state.get("done"):
        first = state["first_round"]
        if progress:
            print(f"retrain {grid.name}: resuming the run that started at round {first}")
    else:
        first = (kept[-1] + 1) if kept else 1
        write_json(root / "run.json", {"request": request, "first_round": first, "rounds": r.rounds, "done": False})
    plan = None
    if not files:
        from ..sim.run import load_plan
        plan = load_plan(out, settings, str(layout_dir / "tasks.yaml"))
    for k in range(first, first + r.rounds):
        result = one_round(k, layout_dir, out, settings, grid, regions, frame, files, named, plan, log, progress)
        results.append(result)
    write_json(root / "run.json", {"request": request, "first_round": first, "rounds": r.rounds, "done": True})
    log.metrics({f"round-{res['round']:03d}": {k: v for k, v in res.items() if k not in ("checks", "gains")}
                 for res in results})                    # a mapping: inspect prints one figure per line
    return results


def one_round(k: int, layout_dir: Path, out: Path, settings, grid, regions, frame, files, named, plan, log,
              progress: bool) -> dict:
    r = settings.retrain
    rd = out / "retrain" / f"round-{k:03d}"
    if (rd / "result.json").is_file():
        result = read_json(rd / "result.json")
        if progress:
            print(f"retrain {grid.name} round {k}: done before ({'promoted' if result['promoted'] else 'kept'})")
        return result
    rd.mkdir(parents=True, exist_ok=True)
    if (rd / "decision.json").is_file():
        return finish(out, rd, k, read_json(rd / "decision.json"), grid, settings, progress)
    t0 = time.perf_counter()
    from ..artifacts.policy import load_policy
    promoted = out / "promoted"
    card = read_card(promoted)
    verify_weights(promoted, card)
    model = load_policy(out, grid, promoted)
    inc_sha = dict(sorted(card["weights"].items()))
    topic = f"/retrain/round-{k:03d}"

    # 1. gather
    meta = read_json(rd / "sources.json")
    if meta is None or not (rd / "gathered.npz").is_file():
        if files:
            pools, sources = read_logs(files, grid, settings.reach, named)
        else:
            pools, sources = rollouts(plan, settings, model, [1000 * k + i for i in range(r.rollout_seeds)], 0, progress)
        gathered = concat(pools)
        conf = confidences(model, grid, gathered)
        save_npz(rd / "gathered.npz", {**gathered.arrays(), "confidence": conf})
        write_json(rd / "sources.json", {"sources": sources, "incumbent": inc_sha})
        meta = read_json(rd / "sources.json")
    with np.load(rd / "gathered.npz", allow_pickle=False) as z:
        gathered, conf = Pool(z["vehicle"], z["pending"], z["dest"], z["source"]), z["confidence"]
    sources = meta["sources"]

    # 2. select and label
    rng = np.random.default_rng([settings.seed, k, 7])
    choosable = with_choice(gathered)
    chosen = choosable[select(conf[choosable], r.budget, r.select, r.random_share, rng)]
    selected = gathered.take(chosen)
    if not (rd / "selected.npz").is_file():
        y, _ = oracle_labels(grid, selected)
        save_npz(rd / "selected.npz", {**selected.arrays(), "oracle": y, "confidence": conf[chosen]})
    hist_all, hist_sel = histogram(conf), histogram(conf[chosen])
    log.log(topic + "/gather", {"stage": "retrain", "metrics": {
        "round": k, "gathered": len(gathered), "forced": len(gathered) - len(choosable),
        "selected": len(chosen), "labelled": len(chosen),
        "select": r.select, "confidence_bins": [i / HIST_BINS for i in range(HIST_BINS + 1)],
        "confidence_histogram": hist_all, "selected_confidence_histogram": hist_sel,
        "confidence_mean": float(conf.mean()) if len(conf) else None,
        "sources": sources}}, "pipeline.Metrics")
    if progress:
        print(f"retrain {grid.name} round {k}: gathered {len(gathered)} states from {len(sources)} sources "
              f"({len(gathered) - len(choosable)} with one pending task, left out), "
              f"selected and labelled {len(chosen)} ({r.select}); confidence mean {conf.mean():.3f}, "
              f"of the selected {conf[chosen].mean():.3f}")

    # 3. held-out on-policy states (the promoted model's roll-outs on other seeds; none needed from logs)
    if not (rd / "heldout.npz").is_file():
        if plan is None:
            from ..sim.run import load_plan
            plan = load_plan(out, settings, str(layout_dir / "tasks.yaml"))
        pools, _ = rollouts(plan, settings, model, [HELDOUT_SEED + 1000 * k + i for i in range(r.heldout_seeds)],
                            0, progress)
        save_npz(rd / "heldout.npz", concat(pools).arrays())
    heldout = Mixed(grid, frame, load_pool(rd / "heldout.npz"))

    # 4. aggregate and fine-tune, one network per trained scenario (train.share: the one with most pending)
    aggregated = concat([load_pool(p) for p in sorted((out / "retrain").glob("round-*/selected.npz"))])
    shared = max(settings.scenarios, key=lambda sc: sc.pending) if settings.train.share else None
    trained = [shared] if shared else list(settings.scenarios)
    candidates, fine_tuned = {}, {}
    for sc in trained:
        inc_path = promoted / f"model-{sc.name}.pt"
        if not inc_path.is_file():
            raise LayoutError(f"{inc_path}: missing; expected a promoted model for scenario {sc.name}")
        net, cfg, _ = load_model(inc_path, grid, regions, frame)
        if shared is None:                         # each network learns the states it decides
            mine = model.scenario_of((aggregated.pending >= 0).sum(1)) == sc.pending
            part = aggregated.take(np.flatnonzero(mine))
        else:
            part = aggregated
        replay = replay_pool(grid, sc, settings, k, over_mixes=settings.train.fresh or cfg.preset == "floor")
        train_set = Mixed(grid, frame, concat([part, replay]), depth=max(s.pending for s in settings.scenarios))
        tcfg = fine_tune_config(settings)
        fp = fingerprint(sha256_file(inc_path), [sha256_file(p) for p in sorted((out / "retrain").glob("round-*/selected.npz"))],
                         seed_text(tcfg, cfg.preset), r.fine_tune_epochs, r.replay, k)
        sc_dir = rd / "train" / sc.name
        sc_dir.mkdir(parents=True, exist_ok=True)
        if progress:
            print(f"retrain {grid.name} round {k}: fine-tune {sc.name} on {len(part)} retrain + {len(replay)} original "
                  f"states, {r.fine_tune_epochs} epochs")
        t_ft = time.perf_counter()
        train_scenario(net, train_set, heldout, tcfg, cfg.preset, Checkpoint(sc_dir / "checkpoint.pt"), fp,
                       r.fine_tune_epochs, progress=progress, code=code_sha256("pipeline.stages.retrain"),
                       on_epoch=lambda e, h, t=topic: log.progress(t + "/train", e, loss=h["loss"][-1],
                                                                  train_acc=h["train_acc"][-1],
                                                                  on_policy_acc=h["holdout_acc"][-1]))
        fine_tuned[sc.name] = {"retrain_states": len(part), "original_states": len(replay),
                               "seconds": round(time.perf_counter() - t_ft, 1)}
        for other in settings.scenarios if shared else [sc]:
            path = rd / f"model-{other.name}.pt"
            save_model(net, cfg, path, {"scenario": other.name, "pending": other.pending, "vehicles": other.vehicles,
                                        "fingerprint": fp, "trained_on": sc.name, "retrain_round": k})
            candidates[other.name] = path

    # 5. evaluate: the standard test states and the held-out on-policy states, candidate and promoted
    ev = read_json(rd / "eval.json")
    if ev is None:
        ev = {"scenarios": {}}
        for sc in settings.scenarios:
            path = candidates[sc.name]
            net, cfg, _ = load_model(path, grid, regions, frame)
            inc_net = load_model(promoted / f"model-{sc.name}.pt", grid, regions, frame)[0]
            prov = provenance(out, path, settings)
            states = eval_states(grid, sc, settings)
            m = {"scenario": sc.name, "vehicles": sc.vehicles, "pending": sc.pending,
                 **evaluate_model(net, grid, frame, states, settings.seed), **prov}
            inc = card.get("scenarios", {}).get(sc.name, {}).get("metrics")
            inc_prov = dict(prov, model_sha256=card["weights"].get(f"model-{sc.name}.pt"))
            if not reusable(inc, inc_prov, sc, settings):
                inc = {"scenario": sc.name, "vehicles": sc.vehicles, "pending": sc.pending,
                       **evaluate_model(inc_net, grid, frame, states, settings.seed), **inc_prov}
            # the held-out states go to the network that decides them (ModelPolicy: nearest pending count)
            mine = np.flatnonzero(model.scenario_of((heldout.pool.pending >= 0).sum(1)) == sc.pending)
            part = Mixed(grid, frame, heldout.pool.take(mine))
            ev["scenarios"][sc.name] = {"test": m, "incumbent": inc, "model_config": cfg.to_dict(),
                                        "on_policy": {"states": len(part), "accuracy": accuracy(net, part),
                                                      "incumbent_accuracy": accuracy(inc_net, part)}}
        write_json(rd / "eval.json", ev)

    # 6. gate
    report, all_ok, gains = {}, True, []
    for sc in settings.scenarios:
        e = ev["scenarios"][sc.name]
        m, inc, op = e["test"], e["incumbent"], e["on_policy"]
        result = checks(m, sc.name, settings, inc)
        if op["states"]:
            result += on_policy_checks(op["accuracy"], op["incumbent_accuracy"], op["states"], settings)
            g, need = gain({"states": op["states"], "accuracy_pending": op["accuracy"]},
                           {"states": op["states"], "accuracy_pending": op["incumbent_accuracy"]}, r.improve_z)
            gains.append({"scenario": sc.name, "set": "on_policy", "gain": op["accuracy"] - op["incumbent_accuracy"],
                          "needed": need, "ok": g})
        g, need = gain(m, inc, r.improve_z)
        gains.append({"scenario": sc.name, "set": "test", "gain": m["accuracy_pending"] - inc["accuracy_pending"],
                      "needed": need, "ok": g})
        ok = all(c["ok"] for c in result)
        all_ok &= ok
        report[sc.name] = {"checks": result, "passed": ok}
    better = any(g["ok"] for g in gains)
    promote_it = all_ok and better
    before = {sc: {"test_accuracy": e["incumbent"]["accuracy_pending"], "on_policy_accuracy": e["on_policy"]["incumbent_accuracy"]}
              for sc, e in ev["scenarios"].items()}
    after = {sc: {"test_accuracy": e["test"]["accuracy_pending"], "on_policy_accuracy": e["on_policy"]["accuracy"]}
             for sc, e in ev["scenarios"].items()}
    why = ("promoted" if promote_it else "kept: " + ("no gain beyond noise on either set (a tie is not promoted)"
                                                     if all_ok else "a check failed: " + ", ".join(
        f"{n} {c['check']}" for n, rep in report.items() for c in rep["checks"] if not c["ok"])))
    new_card = None
    if promote_it:
        sel_shas = {p.parent.name: sha256_file(p) for p in sorted((out / "retrain").glob("round-*/selected.npz"))}
        per_source = {}
        for s in sources:
            key = s.get("path") or f"rollout rate {s['rate']:g} fleet {s['fleet']} seed {s['seed']}"
            per_source[key] = {**s, "selected": int((selected.source == sources.index(s)).sum())}
        history = card.get("retrain", {}).get("history", [])
        new_card = dict(card, created=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                        scenarios={n: {**card["scenarios"].get(n, {}), "vehicles": sc.vehicles, "pending": sc.pending,
                                       "metrics": ev["scenarios"][n]["test"], "checks": report[n]["checks"],
                                       "model_config": ev["scenarios"][n]["model_config"]}
                                   for n, sc in ((s.name, s) for s in settings.scenarios)},
                        retrain={"round": k, "rounds": len(history) + 1, "history": history + [k],
                                 "source_logs_sha256": {s["path"]: s["sha256"] for s in sources if s["kind"] == "log"},
                                 "states_per_source": per_source, "selected_npz_sha256": sel_shas,
                                 "aggregated_states": len(aggregated), "select": r.select, "budget": r.budget,
                                 "replay": r.replay, "before": before, "after": after,
                                 "previous_weights": inc_sha})
    result = {"round": k, "promoted": promote_it, "outcome": why, "gathered": len(gathered), "selected": len(chosen),
              "labelled": len(chosen), "aggregated": len(aggregated), "sources": len(sources), "fine_tune": fine_tuned,
              "before": before, "after": after, "gains": gains, "checks": report,
              "seconds": round(time.perf_counter() - t0, 1)}
    log.log(topic, {"stage": "retrain", "metrics": {k2: v for k2, v in result.items() if k2 != "checks"}},
            "pipeline.Metrics")
    # The decision first, then the promotion, then result.json: a run killed between them promotes on its rerun.
    write_json(rd / "decision.json", {"result": result, "card": new_card,
                                      "candidates": {n: str(p) for n, p in candidates.items()}}, default=str)
    return finish(out, rd, k, read_json(rd / "decision.json"), grid, settings, progress)


def finish(out: Path, rd: Path, k: int, decision: dict, grid, settings, progress: bool) -> dict:
    """Promote a round's candidate when its decision says so (unless a killed run already did), then write
    result.json, which marks the round done."""
    result = decision["result"]
    want = {f"model-{n}.pt": sha256_file(p) for n, p in decision["candidates"].items()}
    if result["promoted"] and read_card(out / "promoted").get("weights") != want:
        promote(out, {n: Path(p) for n, p in decision["candidates"].items()}, decision["card"])
    write_json(rd / "result.json", result, default=str)
    before, after, why = result["before"], result["after"], result["outcome"]
    if progress:
        for sc in settings.scenarios:
            b, a = before[sc.name], after[sc.name]
            print(f"retrain {grid.name} round {k} {sc.name}: test accuracy {b['test_accuracy']:.4f} -> "
                  f"{a['test_accuracy']:.4f}, on-policy {b['on_policy_accuracy']:.4f} -> {a['on_policy_accuracy']:.4f}")
        print(f"retrain {grid.name} round {k}: {why} ({result['seconds']:.0f} s)")
    return json.loads(json.dumps(result, default=str))
