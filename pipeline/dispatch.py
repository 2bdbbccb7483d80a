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
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import LayoutError
from .ingest import Layout
from .oracle import oracle_from_counts, path_micrometres

POLICIES = ("oracle", "std", "model")


@dataclass
class Requests:
    vehicle: np.ndarray      # (N,) flat cell
    pending: np.ndarray      # (N, Pmax) slot indices, short rows padded with their first slot
    n_pending: np.ndarray    # (N,)
    counts: np.ndarray       # (N, A) other-vehicle destinations per aisle
    dest: list[list[int]]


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


class ModelPolicy:
    """The promoted networks of a layout, one per scenario; a state goes to the scenario whose number
    of pending tasks is closest to its own. The decision is the best-scoring pending slot."""

    def __init__(self, nets: dict[int, object], frame):
        self.nets, self.frame = nets, frame
        self.for_one: dict[int, object] = {}   # pending count -> its net frozen for one state (model.frozen_for_one)

    def net(self, p: int, x):
        """The network for states nearest p pending tasks; for a single state, its frozen copy (built once)."""
        if len(x) != 1:
            return self.nets[p]
        if p not in self.for_one:
            from .model import frozen_for_one
            self.for_one[p] = frozen_for_one(self.nets[p], x)
        return self.for_one[p]

    @classmethod
    def load(cls, art: Path, grid: Layout, promoted: Path, log=None) -> "ModelPolicy":
        from .gate import read_card, verify_weights
        from .scenarios import frame_of
        from .train import _regions, load_model
        card = read_card(promoted)
        verify_weights(promoted, card)                      # SHA-256 before torch.load
        import hashlib
        tasks_hash = hashlib.sha256(",".join(grid.task_ids).encode()).hexdigest()
        if card.get("layout") != grid.name or card.get("task_ids_sha256") != tasks_hash:
            raise LayoutError(f"{promoted / 'card.json'}: model card is for layout {card.get('layout')!r} with "
                              f"other task slots; expected {grid.name!r} with the {len(grid.task_ids)} slots of its tasks.yaml")
        frame = frame_of(grid)
        regions = _regions(art)
        nets = {}
        for name, sc in card["scenarios"].items():
            path = promoted / f"model-{name}.pt"
            if log is not None:
                log.add_input(path.name, path)
            nets[int(sc["pending"])] = load_model(path, grid, regions, frame)[0]
        return cls(nets, frame)

    def choose(self, grid: Layout, req: Requests) -> np.ndarray:
        import torch
        from .scenarios import render
        n, n_slots = len(req.vehicle), len(grid.task_ids)
        chosen = np.empty(n, np.int64)
        keys = np.array(sorted(self.nets))
        which = keys[np.abs(keys[None, :] - req.n_pending[:, None]).argmin(1)]   # (N,) scenario's pending count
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
                net = self.net(p, x)
                with torch.inference_mode():
                    scores = net(x).masked_fill(~mask, float("-inf"))
                chosen[rows] = scores.argmax(1).numpy()
        return chosen


def run(layout_dir: Path, policy: str, states_path: Path, artifacts_root: Path = Path("artifacts"),
        model_path: Path | None = None, out=None) -> list[dict]:
    import sys

    from .ingest import load_layout
    from .stage import begin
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
            model = ModelPolicy.load(art, grid, Path(model_path) if model_path else art / "promoted", log)
        chosen = choose(grid, req, policy, model)
        tisa = 1 + req.counts[np.arange(len(chosen)), grid.task_aisle[chosen]]
        h, w = grid.shape
        results = [{"task": grid.task_ids[c], "aisle": grid.aisle_names[grid.task_aisle[c]], "tisa": int(t),
                    "vehicle_cell": [int(v // w), int(v % w)]} for c, t, v in zip(chosen, tisa, req.vehicle)]
        stream = out or sys.stdout
        stream.write("".join(json.dumps(r) + "\n" for r in results))
        log.metrics({"policy": policy, "states": len(results), "mean_tisa": float(tisa.mean())})
    return results
