"""How good a model is, and whether that is good enough: metrics on fresh states and the gate's bars.

Per scenario, on `gate.eval_states` fresh states (a seed stream no training set uses): accuracy
against the oracle with the argmax over all slots (as in the paper) and over the pending slots only,
and the same with a task that ties the oracle's exactly under the rule counted as agreement;
the errors split into wrong aisle and right aisle but wrong task; TISA of the model (pending
argmax, the decision dispatch makes), the oracle, STD and a random pending choice; and the extra
path length of the model's choices over the oracle's.

The bars, per scenario (config `gate`): pending-slot accuracy at least the paper's for that scenario;
model TISA at most the oracle's + `tisa_margin` and below STD's; and, when a model is already
promoted, no lower accuracy and no higher TISA than it on the same fresh test states beyond the
noise of that comparison (`promoted_z` standard errors of the paired difference: `paired_se`,
`paired_tisa_se`).
"""
from __future__ import annotations

import math

import numpy as np

from ..config import Coverage, Scenario, Settings
from .grid import Layout
from .batching import batchable
from .learn import predict
from .oracle import ties_oracle, tisa
from .progress import bar as progress_bar
from .states import States, draw


def metrics(grid: Layout, states: States, chosen: np.ndarray, chosen_all: np.ndarray,
            rng: np.random.Generator) -> dict:
    """Every figure of one evaluation; `chosen` is the pending-slot decision, `chosen_all` the all-slot argmax."""
    a = grid.task_aisle
    n_aisles = len(grid.aisle_names)
    n = len(states)
    random_choice = states.pending[np.arange(n), rng.integers(0, states.pending.shape[1], n)]
    wrong = chosen != states.oracle
    extra = grid.dist[chosen, states.vehicle] - grid.dist[states.oracle, states.vehicle]  # (N,) metres
    return {
        "states": int(n),
        "accuracy_all_slots": float((chosen_all == states.oracle).mean()),
        "accuracy_pending": float(1 - wrong.mean()),
        # an exact tie of the rule counted as agreement: the oracle's tie-break by slot index is a convention
        "accuracy_rule": float(ties_oracle(grid.dist, a, n_aisles, states.vehicle, states.dest, chosen,
                                           states.oracle).mean()),
        "errors_wrong_aisle": float((a[chosen] != a[states.oracle]).mean()),
        "errors_right_aisle_wrong_task": float((wrong & (a[chosen] == a[states.oracle])).mean()),
        "tisa_model": float(tisa(a, n_aisles, chosen, states.dest).mean()),
        "tisa_oracle": float(tisa(a, n_aisles, states.oracle, states.dest).mean()),
        "tisa_std": float(tisa(a, n_aisles, states.std, states.dest).mean()),
        "tisa_random": float(tisa(a, n_aisles, random_choice, states.dest).mean()),
        "extra_path_m_mean": float(extra.mean()),
        "extra_path_m_when_wrong": float(extra[wrong].mean()) if wrong.any() else 0.0,
        "chosen_is_pending": bool((states.pending == chosen[:, None]).any(1).all()),
    }


# States per chunk of an evaluation: the unit a killed evaluation resumes from. Every run cuts the
# states at the same boundaries, so a resumed run computes each chunk exactly as an uninterrupted one.
EVAL_CHUNK = 2048


def evaluate_model(net, grid: Layout, frame, states: States, seed: int, chunks=None, on_chunk=None,
                   progress: str | None = None) -> dict:
    """metrics() of `net`'s decisions, computed chunk by chunk (EVAL_CHUNK states); the states go to the
    net's device (train.device: cuda), the decisions come back. `chunks` (artifacts.EvalChunks: get(i) ->
    (chosen, chosen_all) or None, put(i, chosen, chosen_all)) keeps each finished chunk's decisions, so a
    killed run resumes from them; on_chunk(i, n_chunks, reused) is called after each chunk. `progress`: the label
    of a bar with an ETA over the chunks."""
    device = next(net.parameters()).device
    n = len(states)
    n_chunks = -(-n // EVAL_CHUNK)
    chosen, chosen_all = [], []
    for i in progress_bar(range(n_chunks), progress is not None, desc=progress, leave=False, unit="chunk"):
        done = chunks.get(i) if chunks is not None else None
        reused = done is not None
        if not reused:
            part = take(states, slice(i * EVAL_CHUNK, (i + 1) * EVAL_CHUNK))
            c, c_all = predict(net, batchable(frame, part, grid).to(device))
            done = (c.cpu().numpy(), c_all.cpu().numpy())
            if chunks is not None:
                chunks.put(i, *done)
        chosen.append(done[0])
        chosen_all.append(done[1])
        if on_chunk is not None:
            on_chunk(i, n_chunks, reused)
    return metrics(grid, states, np.concatenate(chosen), np.concatenate(chosen_all), np.random.default_rng(seed))


def take(states: States, rows: slice) -> States:
    return States(**{k: a[rows] for k, a in states.arrays().items()})


def eval_states(grid: Layout, scenario, settings, progress: str | None = None) -> States:
    return draw(grid, scenario, settings.gate.eval_states, settings.seed, "eval", 0, progress=progress)


def accuracy_by_class(net, grid: Layout, frame, scenario, settings, n: int | None = None) -> dict:
    """The network (deciding as ModelPolicy does) against the extended rule on `n` (default min(mix.states,
    gate.eval_states)) fresh states of `scenario` with attributes drawn as settings.mix says, per attribute
    class (core.attributes.classes): {class: {states, accuracy, network_states, network_accuracy}};
    network_*: the states where more than one task was left to the network."""
    from .attributes import Hierarchy, classes, draw_attributes, with_chargers
    from .oracle import aisle_counts
    from .policy import ModelPolicy, Requests
    from .states import split_rng
    n, p = n or min(settings.mix.states, settings.gate.eval_states), scenario.pending
    grid = with_chargers(grid, Hierarchy(grid, settings))
    rule = Hierarchy(grid, settings)
    s = draw(grid, scenario, n, settings.seed, "attributes", 0)
    attrs = draw_attributes(split_rng(settings.seed, scenario, "attributes", 1), n, p, settings.mix, len(grid.dock_ids))
    req = Requests(s.vehicle, s.pending, np.full(n, p), aisle_counts(grid.task_aisle, s.dest, len(grid.aisle_names)),
                   s.dest.tolist(), attrs)
    policy = ModelPolicy({p: net}, frame)
    policy.export_one = False
    chosen = policy.decide(grid, req, rule)[0]
    right = chosen == rule.choose(req)
    keep, charge = rule.candidates(req)
    by_net = (charge < 0) & (keep.sum(1) > 1)          # drawn states list p distinct tasks: no padding
    return {name: {"states": int(rows.sum()), "accuracy": float(right[rows].mean()) if rows.any() else None,
                   "network_states": int((rows & by_net).sum()),
                   "network_accuracy": float(right[rows & by_net].mean()) if (rows & by_net).any() else None}
            for name, rows in classes(rule, req).items()}


# The coverage grid's default axes: the settings' coverage.pending and coverage.fleets.
COVERAGE_PENDING = tuple(Coverage().pending)
COVERAGE_FLEETS = tuple(Coverage().fleets)


def coverage_cells(n_slots: int, pending=COVERAGE_PENDING, fleets=COVERAGE_FLEETS) -> list[tuple[int, int, int]]:
    """(vehicles, pending asked, pending drawn) per cell of the coverage grid: the drawn count is capped at
    the slots the other vehicles leave free (n_slots - (vehicles - 1)); fleets that leave no slot free are
    left out."""
    return [(v, p, min(p, n_slots - (v - 1))) for v in fleets if n_slots - (v - 1) >= 1 for p in pending]


def coverage_states(grid: Layout, vehicles: int, pending: int, n: int, seed: int) -> States:
    """n states of one coverage cell, from the "coverage" split: a stream no training or test set draws."""
    return draw(grid, Scenario(f"coverage-v{vehicles}p{pending}", vehicles, pending, n, n), n, seed, "coverage")


def paired_se(a: dict, b: dict) -> float:
    """Upper bound on the standard error of the accuracy difference of two models on the same N states.

    Only the states where exactly one of them is right move the difference; there are at most
    e_a + e_b of them (the two error counts), so the SE (as in McNemar's test) is at most
    sqrt(e_a + e_b) / N.
    """
    n = a["states"]
    errors = (1 - a["accuracy_pending"]) * n + (1 - b["accuracy_pending"]) * n
    return float(errors) ** 0.5 / n


def paired_tisa_se(a: dict, b: dict, vehicles: int) -> float:
    """Upper bound on the standard error of the TISA difference of two models on the same N states.

    On each state a model's TISA exceeds the oracle's (the least any pending choice can have) by an
    integer e in 0..V-1. The two models differ there by e_a - e_b, whose square is at most
    (V-1)(e_a + e_b); summed, at most (V-1)(E_a + E_b), with E = N (TISA - oracle TISA). So the SE is at
    most sqrt((V-1)(E_a + E_b)) / N: 0 when both equal the oracle's.
    """
    n = a["states"]
    excess = n * (a["tisa_model"] - a["tisa_oracle"]) + n * (b["tisa_model"] - b["tisa_oracle"])
    return math.sqrt(max(vehicles - 1, 1) * max(excess, 0.0)) / n


def checks(m: dict, scenario: str, settings: Settings, incumbent: dict | None = None) -> list[dict]:
    """Each bar with its measured value and whether it passed."""
    g = settings.gate
    need = g.min_accuracy.get(scenario, g.default_min_accuracy)
    out = [
        {"check": "accuracy", "value": m["accuracy_pending"], "bar": f">= {need}", "ok": m["accuracy_pending"] >= need},
        {"check": "tisa_vs_oracle", "value": m["tisa_model"], "bar": f"<= {m['tisa_oracle'] + g.tisa_margin:.4f}",
         "ok": m["tisa_model"] <= m["tisa_oracle"] + g.tisa_margin},
        {"check": "tisa_vs_std", "value": m["tisa_model"], "bar": f"< {m['tisa_std']:.4f}",
         "ok": m["tisa_model"] < m["tisa_std"]},
        {"check": "always_pending", "value": m["chosen_is_pending"], "bar": "true", "ok": m["chosen_is_pending"]},
    ]
    if incumbent is not None:
        floor = incumbent["accuracy_pending"] - g.promoted_z * paired_se(m, incumbent)
        ceiling = incumbent["tisa_model"] + g.promoted_z * paired_tisa_se(m, incumbent, m.get("vehicles", 1))
        # `limit` and `promoted` keep the bar's figures unrounded, for words that show what decided it
        out += [{"check": "accuracy_vs_promoted", "value": m["accuracy_pending"],
                 "bar": f">= {floor:.4f} (promoted {incumbent['accuracy_pending']:.4f} - {g.promoted_z:g} SE)",
                 "ok": m["accuracy_pending"] >= floor, "limit": floor,
                 "promoted": incumbent["accuracy_pending"], "z": g.promoted_z},
                {"check": "tisa_vs_promoted", "value": m["tisa_model"],
                 "bar": f"<= {ceiling:.5f} (promoted {incumbent['tisa_model']:.5f} + {g.promoted_z:g} SE)",
                 "ok": m["tisa_model"] <= ceiling + 1e-12, "limit": ceiling,
                 "promoted": incumbent["tisa_model"], "z": g.promoted_z}]
    return out


def digits_apart(*values: float, least: int = 4, most: int = 8) -> int:
    """The fewest decimals (at least `least`) at which `values` print as different numbers, so that a
    comparison decided in the fifth decimal does not read as 0.9997 >= 0.9997; `most` when they never do."""
    for d in range(least, most + 1):
        if len({f"{v:.{d}f}" for v in values}) == len(values):
            return d
    return most


def verdict(result: list[dict]) -> str:
    """One scenario's gate result in words. FAIL only for a bar of the model's own (accuracy, TISA, a pending
    choice); a model that clears those and is not better than the promoted one beyond the paired noise is
    said to be that, with the figures at the decimals that show the difference."""
    own = [c for c in result if not c["ok"] and not c["check"].endswith("_vs_promoted")]
    if own:
        return "FAIL: " + "; ".join(f"{c['check']} {c['value']:.{digits_apart(c['value'])}f} (bar {c['bar']})"
                                     for c in own)
    if all(c["ok"] for c in result):
        return "pass"
    return f"not better than the promoted model: {behind(result)}; kept the promoted model"


def behind(result: list[dict]) -> str:
    """The comparisons with the promoted model that a scenario's candidate lost, in words: 'accuracy 0.99966
    against its 0.99990 less 2 standard errors, 0.99968'."""
    words = {"accuracy_vs_promoted": ("accuracy", "less", 5), "tisa_vs_promoted": ("TISA", "plus", 3)}
    parts = []
    for c in result:
        if c["ok"] or c["check"] not in words:
            continue
        name, sign, least = words[c["check"]]
        if "limit" not in c:                             # a gate.json written before the bars kept their figures
            parts.append(f"{name} {c['value']} (bar {c['bar']})")
            continue
        d = digits_apart(c["value"], c["limit"], c["promoted"], least=least)
        parts.append(f"{name} {c['value']:.{d}f} against its {c['promoted']:.{d}f} {sign} {c['z']:g} standard "
                     f"errors, {c['limit']:.{d}f}")
    return "; ".join(parts)


def promoted_metrics(card: dict | None, scenario, prov: dict, weights_name: str, settings) -> dict | None:
    """The promoted model's metrics for `scenario`, from its card, when they were measured on the states the
    candidate's were (`prov`, the candidate's provenance, with the promoted weights' SHA-256 in place of its
    own: `weights_name` is their file in the card's `weights`); None: they must be measured again."""
    if card is None:
        return None
    inc = card.get("scenarios", {}).get(scenario.name, {}).get("metrics")
    inc_prov = dict(prov, model_sha256=card.get("weights", {}).get(weights_name))
    return inc if reusable(inc, inc_prov, scenario, settings) else None


def reusable(m: dict | None, prov: dict, scenario, settings) -> bool:
    """True when `m` was measured on the states `eval_states(grid, scenario, settings)` draws, by `prov`'s model."""
    return (m is not None and all(m.get(k) == v for k, v in prov.items())
            and m.get("states") == settings.gate.eval_states
            and (m.get("vehicles"), m.get("pending")) == (scenario.vehicles, scenario.pending))
