"""`make layout`: a layout folder all the way to a promoted, validated dispatcher, in one command.

ingest -> segment -> scenarios -> train -> evaluate -> gate -> report. Each stage is skipped when
its inputs (files, settings, and the code of the modules it runs) are unchanged since it last
succeeded; the fingerprints live in artifacts/<layout>/stamps.json. "The modules it runs" are the
stage module and every project module it imports (codehash), read from the source.
"""
from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

from .artifacts import artifacts_of, layout_lock, write_json
from .codehash import code_sha256
from .config import LayoutError, load_settings

STAGES = ("ingest", "segment", "scenarios", "train", "evaluate", "gate")


def _hash_files(paths) -> str:
    h = hashlib.sha256()
    for p in paths:
        p = Path(p)
        h.update(str(p.name).encode())
        h.update(p.read_bytes() if p.exists() else b"<missing>")
    return h.hexdigest()


def fingerprints(layout_dir: Path, out: Path, settings) -> dict:
    """Fingerprint of every stage's inputs, computed in order (later ones read earlier outputs)."""
    from .core.mapio import parse_map_yaml
    s = settings.to_dict()

    def code(stage: str) -> str:                      # only the stage asked for is hashed
        return code_sha256(f"pipeline.stages.{stage}")
    layout_files = [layout_dir / "map.yaml", parse_map_yaml(layout_dir / "map.yaml").image,
                    layout_dir / "tasks.yaml", layout_dir / "layout.yaml"]
    return {
        "ingest": lambda: _hash_files(layout_files) + code("ingest") + json.dumps(s, sort_keys=True, default=str),
        "segment": lambda: _hash_files([out / "layout.npz"]) + code("segment") + str(s["max_aisle_width"]),
        "scenarios": lambda: _hash_files([out / "layout.npz"]) + code("scenarios") + json.dumps(
            [s["scenarios"], s["seed"]], default=str),
        "train": lambda: _hash_files([out / "segment.npz", *sorted((out / "scenarios").glob("*-train.npz"))])
        + code("train") + json.dumps(s["train"], sort_keys=True),
        "evaluate": lambda: _hash_files(sorted((out / "train").glob("*/model.pt"))) + code("evaluate")
        + json.dumps(s["gate"], sort_keys=True),
        # the layout files too: the card records their SHA-256, and an edit that leaves layout.npz as it
        # was (a comment in tasks.yaml) must still reach the card, or `make validate` finds it stale
        "gate": lambda: _hash_files([*sorted((out / "train").glob("*/model.pt")), out / "promoted" / "card.json",
                                     *layout_files]) + code("gate") + json.dumps(s["gate"], sort_keys=True),
    }


def outcome(decision: dict, strict: bool = False) -> tuple[int, str]:
    """(exit status, what happened) of a gate decision. Keeping an equally good promoted model (the
    candidate clears every bar of its own and fails only the comparison with the promoted model, within
    or beyond its noise) is a normal outcome: 0, or 1 with `strict`. A candidate below a bar of its own is 1."""
    if decision["promoted"]:
        return 0, "promoted"
    own = [c["check"] for sc in decision["scenarios"].values() for c in sc["checks"]
           if not c["ok"] and not c["check"].endswith("_vs_promoted")]
    if own:
        return 1, f"NOT promoted: the new model fails {', '.join(sorted(set(own)))}"
    return (1 if strict else 0), "kept the promoted model: the new one is not better than it"


def run(layout_dir: Path, artifacts_root: Path = Path("artifacts"), strict: bool = False) -> int:
    layout_dir = Path(layout_dir)
    if not layout_dir.is_dir():
        raise LayoutError(f"{layout_dir}: layout folder not found; expected a folder with map.yaml and tasks.yaml")
    out = artifacts_of(layout_dir, artifacts_root)
    with layout_lock(out, "make layout"):
        return _run(layout_dir, artifacts_root, out, strict)


def _run(layout_dir: Path, artifacts_root: Path, out: Path, strict: bool) -> int:
    from .stages import evaluate, gate, ingest, report, scenarios, segment, train
    settings = load_settings(layout_dir)
    stamps_path = out / "stamps.json"
    stamps = json.loads(stamps_path.read_text()) if stamps_path.exists() else {}
    stages = [("ingest", lambda: ingest.run(layout_dir, artifacts_root)),
              ("segment", lambda: segment.run(layout_dir, artifacts_root)),
              ("scenarios", lambda: scenarios.run(layout_dir, artifacts_root)),
              ("train", lambda: train.run(layout_dir, artifacts_root)),
              ("evaluate", lambda: evaluate.run(layout_dir, artifacts_root)),
              ("gate", lambda: gate.run(layout_dir, artifacts_root))]
    t_all = time.perf_counter()
    timings = {}
    for name, stage in stages:
        fp = fingerprints(layout_dir, out, settings)[name]()
        if stamps.get(name) == fp:
            print(f"[{name}] up to date, skipped")
            continue
        t0 = time.perf_counter()
        print(f"[{name}]")
        result = stage()
        timings[name] = time.perf_counter() - t0
        stamps[name] = fingerprints(layout_dir, out, settings)[name]()
        if name == "gate" and not result["promoted"]:
            stamps.pop(name)
        write_json(stamps_path, stamps)
    decision = json.loads((out / "gate.json").read_text())
    index = report.build(out, out.name)
    total = time.perf_counter() - t_all
    print(f"[report] {index}")
    status, what = outcome(decision, strict)
    print(f"layout {out.name}: {what} in {total:.0f} s ({', '.join(f'{k} {v:.0f} s' for k, v in timings.items())})")
    return status
