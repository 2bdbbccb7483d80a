"""Dispatch: choose a task for each given state with a rule or a model, for scripts and other systems.

Reads:  artifacts/<layout>/layout.npz, a JSONL file of states (DESIGN.md's contract), one per line:
        {"vehicle": {"x": 1.0, "y": 2.0}, "pending": ["T001", "T007"], "destinations": ["T020"]}
Writes: one JSON object per input line to standard output, in input order:
        {"task": "T007", "aisle": "A2", "tisa": 1, "vehicle_cell": [row, col]}

Every line is checked before anything is written; a bad line is refused with its line number.
A vehicle position just off the drivable grid snaps to the nearest operating-area cell within reach.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..config import LayoutError
from ..core.grid import Layout
from ..core.policy import POLICIES, Requests, choose


def parse_requests(path: Path, grid: Layout, reach: float) -> Requests:
    if not path.is_file():
        raise LayoutError(f"{path}: states file not found")
    slot_of = {tid: i for i, tid in enumerate(grid.task_ids)}
    xy, pend, dests = [], [], []
    lines = path.read_text().splitlines()
    for no, line in enumerate(lines, 1):
        if not line.strip():
            continue
        where = f"{path}:{no}"
        try:
            state = json.loads(line)
        except json.JSONDecodeError as exc:
            raise LayoutError(f"{where}: not valid JSON ({exc.msg}); expected one state object per line") from None
        if not isinstance(state, dict):
            raise LayoutError(f"{where}: found {type(state).__name__}; expected an object with vehicle, pending, destinations")
        v = state.get("vehicle")
        if not (isinstance(v, dict) and all(isinstance(v.get(k), (int, float)) and not isinstance(v.get(k), bool)
                                            for k in ("x", "y"))):
            raise LayoutError(f"{where}: 'vehicle' is {v!r}; expected {{\"x\": metres, \"y\": metres}}")
        lists = {}
        for key in ("pending", "destinations"):
            ids = state.get(key, [] if key == "destinations" else None)
            if not isinstance(ids, list) or not all(isinstance(t, str) for t in ids):
                raise LayoutError(f"{where}: '{key}' is {ids!r}; expected a list of task ids")
            unknown = [t for t in ids if t not in slot_of]
            if unknown:
                raise LayoutError(f"{where}: '{key}' names unknown task {unknown[0]}; expected ids from tasks.yaml")
            if len(set(ids)) < len(ids):
                raise LayoutError(f"{where}: '{key}' lists a task twice; expected distinct ids")
            lists[key] = [slot_of[t] for t in ids]
        if not lists["pending"]:
            raise LayoutError(f"{where}: 'pending' is empty; expected at least one task to choose from")
        xy.append((v["x"], v["y"]))
        pend.append(lists["pending"])
        dests.append(lists["destinations"])
    if not xy:
        raise LayoutError(f"{path}: no states; expected one JSON object per line")
    cells, _ = grid.snap(np.array(xy, float), reach)
    bad = np.flatnonzero(cells < 0)
    if len(bad):
        no = [i for i, line in enumerate(lines, 1) if line.strip()][bad[0]]
        raise LayoutError(f"{path}:{no}: vehicle at ({xy[bad[0]][0]}, {xy[bad[0]][1]}) is more than {reach} m "
                          f"from the operating area; expected a position on the drivable floor")
    n, width = len(pend), max(len(p) for p in pend)
    pending = np.array([p + [p[0]] * (width - len(p)) for p in pend], np.int64)
    counts = np.zeros((n, len(grid.aisle_names)), np.int64)
    rows = np.repeat(np.arange(n), [len(d) for d in dests])
    np.add.at(counts, (rows, grid.task_aisle[np.concatenate(dests).astype(np.int64)] if len(rows) else []), 1)
    return Requests(cells, pending, np.array([len(p) for p in pend]), counts, dests)


def run(layout_dir: Path, policy: str, states_path: Path, artifacts_root: Path = Path("artifacts"),
        model_path: Path | None = None, out=None) -> list[dict]:
    import sys

    from ..artifacts import load_layout, load_policy
    from ..stage import begin
    settings, art, log = begin("dispatch", layout_dir, artifacts_root,
                               extra_config={"policy": policy, "states": str(states_path)})
    with log:
        log.add_input("layout.npz", art / "layout.npz")
        log.add_input("states", Path(states_path))
        if policy not in POLICIES:
            raise LayoutError(f"--policy is {policy!r}; expected one of {', '.join(POLICIES)}")
        grid = load_layout(art / "layout.npz")
        req = parse_requests(Path(states_path), grid, settings.reach)
        model = None
        if policy == "model":
            model = load_policy(art, grid, Path(model_path) if model_path else art / "promoted", log)
        chosen = choose(grid, req, policy, model)
        tisa = 1 + req.counts[np.arange(len(chosen)), grid.task_aisle[chosen]]
        h, w = grid.shape
        results = [{"task": grid.task_ids[c], "aisle": grid.aisle_names[grid.task_aisle[c]], "tisa": int(t),
                    "vehicle_cell": [int(v // w), int(v % w)]} for c, t, v in zip(chosen, tisa, req.vehicle)]
        stream = out or sys.stdout
        stream.write("".join(json.dumps(r) + "\n" for r in results))
        log.metrics({"policy": policy, "states": len(results), "mean_tisa": float(tisa.mean())})
    return results
