"""Dispatch: choose a task for each given state with a rule or a model, for scripts and other systems.

Reads:  artifacts/<layout>/layout.npz (+ segment.npz and promoted/ for --policy model; the two .npz are
        rebuilt from the layout folder when missing, artifacts.policy.ensure_derived), a JSONL file of states
        (DESIGN.md's contract), one per line:
        {"vehicle": {"x": 1.0, "y": 2.0}, "pending": ["T001", "T007"], "destinations": ["T020"]}
        A pending entry may be an object with the order's attributes, the vehicle may carry its battery
        (docs/attributes.md): {"vehicle": {"x": 1.0, "y": 2.0, "battery": 0.4},
        "pending": [{"id": "T001", "priority": 1, "due_in_s": 240, "dock": "D2"}, "T007"], "destinations": []}
Writes: one JSON object per input line to standard output, in input order:
        {"task": "T007", "aisle": "A2", "tisa": 1, "vehicle_cell": [row, col]}, or for a vehicle sent to
        charge {"charge": "C1", "vehicle_cell": [row, col]}
        (--policy model adds "confidence"); with --policy model, one /decisions message per state in
        artifacts/<layout>/logs/dispatch-*.mcap.

Every line is checked before anything is written; a bad line is refused with its line number.
A vehicle position just off the drivable grid snaps to the nearest operating-area cell within reach.
core.policy.requests_of is the check and the conversion, shared with the HTTP service (serve/app.py).
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ..config import LayoutError
from ..core.grid import Layout
from ..core.attributes import Hierarchy
from ..core.policy import POLICIES, Requests, StateError, choose, decided, decision_messages, requests_of


def parse_requests(path: Path, grid: Layout, reach: float) -> Requests:
    return parse_states_file(path, grid, reach)[0]


def parse_states_file(path: Path, grid: Layout, reach: float) -> tuple[Requests, np.ndarray]:
    """requests_of over a JSONL file, its errors named by file and line number."""
    if not path.is_file():
        raise LayoutError(f"{path}: states file not found")
    try:
        text = path.read_text()
    except UnicodeDecodeError as exc:
        raise LayoutError(f"{path}: not UTF-8 text (byte {exc.start}); expected one JSON state object per line") from None
    states, numbers = [], []
    for no, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            states.append(json.loads(line))
        except json.JSONDecodeError as exc:
            raise LayoutError(f"{path}:{no}: not valid JSON ({exc.msg}); expected one state object per line") from None
        except RecursionError:
            raise LayoutError(f"{path}:{no}: JSON nested too deeply; expected one state object per line") from None
        numbers.append(no)
    if not states:
        raise LayoutError(f"{path}: no states; expected one JSON object per line")
    try:
        return requests_of(states, grid, reach)
    except StateError as exc:
        raise LayoutError(f"{path}:{numbers[exc.index]}: {exc}") from None


def answers(grid: Layout, req: Requests, chosen: np.ndarray) -> list[dict]:
    """The contract's answer per state: task, aisle, TISA (or the charger a vehicle is sent to), the snapped
    vehicle cell."""
    w = grid.shape[1]
    return [{**a, "vehicle_cell": [int(v // w), int(v % w)]} for a, v in zip(decided(grid, req, chosen), req.vehicle)]


def model_decisions(grid: Layout, req: Requests, model, xy=None, source: str = "",
                    rule: Hierarchy | None = None) -> tuple[np.ndarray, list[dict]]:
    """(chosen slots, /decisions messages) of one batch through the model (`rule`: the settings' hierarchy for
    states with attributes); latency is the batch's wall time over its states."""
    t0 = time.perf_counter()
    chosen, confidence = model.decide(grid, req, rule)
    latency_ms = 1000 * (time.perf_counter() - t0) / len(chosen)
    shas = [model.weights_sha256.get(int(p), "") for p in model.scenario_of(req.n_pending)]
    return chosen, decision_messages(grid, req, chosen, confidence, shas, latency_ms, xy, source)


def run(layout_dir: Path, policy: str, states_path: Path, artifacts_root: Path = Path("artifacts"),
        model_path: Path | None = None, out=None) -> list[dict]:
    import sys

    from ..artifacts import paths
    from ..artifacts.begin import begin
    from ..artifacts.npz import load_layout_of
    from ..artifacts.policy import ensure_derived, load_policy
    settings, art, log = begin("dispatch", layout_dir, artifacts_root,
                               extra_config={"policy": policy, "states": str(states_path)})
    with log:
        if policy not in POLICIES:
            raise LayoutError(f"--policy is {policy!r}; expected one of {', '.join(POLICIES)}")
        ensure_derived(layout_dir, art, settings, log)
        grid = load_layout_of(art, log)
        log.add_input("states", Path(states_path))
        req, xy = parse_states_file(Path(states_path), grid, settings.reach)
        rule = Hierarchy(grid, settings)
        if policy == "model":
            model = load_policy(art, grid, Path(model_path) if model_path else paths.promoted_dir(art), log)
            model.export_one = False     # a file is decided once: exporting for a lone state costs more than it saves
            chosen, messages = model_decisions(grid, req, model, xy, "dispatch", rule)
            for m in messages:
                log.log("/decisions", m, "pipeline.Decision")
        else:
            chosen, messages = choose(grid, req, policy, rule=rule), None
        results = answers(grid, req, chosen)
        if messages:
            for r, m in zip(results, messages):
                r["confidence"] = round(m["confidence"], 6)
        stream = out or sys.stdout
        stream.write("".join(json.dumps(r) + "\n" for r in results))
        tisa = [r["tisa"] for r in results if "tisa" in r]
        log.metrics({"policy": policy, "states": len(results), "mean_tisa": float(np.mean(tisa)) if tisa else None,
                     "charge": len(results) - len(tisa)})
    return results
