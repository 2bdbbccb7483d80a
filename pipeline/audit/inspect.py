"""`python -m pipeline inspect`: what an MCAP audit log holds, finished or not, and a summary of the
decisions it records (count, confidence, latency, agreement with the oracle on a given layout).

A module of its own, not part of audit/__init__.py, which every stage imports to write its log: the
stages do not import the decision policy through it (make layout's skip logic hashes what a stage imports).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import yaml

from . import read_log, recover


def flatten(d: dict, prefix: str = "") -> dict:
    """{"a": {"b": 1}} -> {"a.b": 1}, so nested metrics print one per line."""
    flat = {}
    for k, v in d.items():
        if isinstance(v, dict):
            flat.update(flatten(v, f"{prefix}{k}."))
        else:
            flat[f"{prefix}{k}"] = v
    return flat


def confidence_histogram(confidence, bins: int = 10, width: int = 40) -> list[str]:
    """Text histogram of confidences in [0, 1]: one line per bin, `[lo, hi)` (the last closed), count, bar."""
    counts = np.histogram(np.clip(np.asarray(confidence, float), 0, 1), bins=bins, range=(0.0, 1.0))[0]
    top = max(int(counts.max()), 1)
    return [f"  [{i / bins:.1f}, {(i + 1) / bins:.1f}{']' if i == bins - 1 else ')'} {int(n):7}  "
            f"{'#' * round(width * n / top)}" for i, n in enumerate(counts)]


def oracle_agreement(decisions: list[dict], grid, settings) -> dict:
    """How often the logged choices (a task, or a charger) equal the oracle's on the logged states, recomputed
    on `grid` with the layout's settings (the rule's hierarchy for states with attributes); states the layout
    cannot read (other task ids, a vehicle off its floor) are counted apart."""
    from ..core.attributes import Hierarchy
    from ..core.policy import StateError, choose, decided, requests_of
    reach = settings.reach
    states = [d["state"] for d in decisions]
    keep = list(range(len(states)))
    try:
        req, _ = requests_of(states, grid, reach)
    except StateError:                                   # find the readable ones one by one
        keep = []
        for i, st in enumerate(states):
            try:
                requests_of([st], grid, reach)
                keep.append(i)
            except StateError:
                pass
        if not keep:
            return {"compared": 0, "agree": 0, "unreadable": len(states)}
        req, _ = requests_of([states[i] for i in keep], grid, reach)
    oracle = decided(grid, req, choose(grid, req, "oracle", rule=Hierarchy(grid, settings)))
    agree = sum(all(decisions[i].get(k) == v for k, v in o.items() if k in ("task", "charge"))
                for o, i in zip(oracle, keep))
    return {"compared": len(keep), "agree": int(agree), "unreadable": len(states) - len(keep)}


def format_decisions(decisions: list[dict], agreement: dict | None = None) -> list[str]:
    """inspect's /decisions block: count, confidence histogram, latency, agreement with the oracle."""
    conf = np.array([d["confidence"] for d in decisions], float)
    lat = np.array([d["latency_ms"] for d in decisions], float)
    shas = sorted({d.get("model_sha256", "") for d in decisions})
    lines = [f"decisions:     {len(decisions)} (confidence mean {conf.mean():.3f}, latency median "
             f"{np.median(lat):.3f} ms, p99 {np.percentile(lat, 99):.3f} ms)",
             "  weights:     " + ", ".join(s[:12] for s in shas), "  confidence (softmax margin of the two best):"]
    lines += confidence_histogram(conf)
    if agreement is not None:
        n = agreement["compared"]
        share = f"{agreement['agree'] / n:.2%}" if n else "n/a"
        lines.append(f"  oracle agreement: {agreement['agree']} / {n} ({share})"
                     + (f"; {agreement['unreadable']} states unreadable on this layout" if agreement["unreadable"] else ""))
    return lines


def format_inspect(summary: dict, path) -> str:
    """The report of `python -m pipeline inspect`, from what read_log returned."""
    meta, msgs = summary["metadata"], summary["messages"]
    run = meta.get("run", {})
    state = "complete" if summary["complete"] else f"unfinished: {summary['error']}"
    lines = [f"file:          {path}", f"state:         {state}"]
    for key in ("stage", "started", "code_version", "seed", "argv"):
        lines.append(f"{key.replace('_', ' ') + ':':15}{run.get(key, '?')}")
    config = json.loads(meta["config"]["json"]) if "config" in meta else "?"
    lines += ["config:"] + ["  " + s for s in yaml.safe_dump(config, sort_keys=True).splitlines()]
    lines.append("inputs (sha256, path):")
    lines += [f"  {sha:64}  {p}" for p, sha in meta.get("inputs", {}).items()]
    lines += [f"  {m['sha256']:64}  {m['path']}  ({m['name']}, found later)" for m in msgs.get("/inputs", [])]
    lines.append("topics (messages, schema):")
    lines += [f"  {t:28} {n:7}  {summary['schemas'][t]}" for t, n in sorted(summary["topics"].items())]
    lines.append("metrics:")
    final = msgs["/metrics"][-1]["metrics"] if msgs.get("/metrics") else {}
    lines += [f"  {k}: {v}" for k, v in flatten(final).items()] or ["  (none)"]
    if msgs.get("/run_end"):
        end = msgs["/run_end"][-1]
        lines.append(f"status:        {end['status']} (finished {end['finished']}, {end['duration_s']} s)")
    else:
        lines.append("status:        unfinished (no /run_end)")
    if msgs.get("/error"):
        lines += ["errors:"] + [f"  {e['kind']}: {e['message']}" for e in msgs["/error"]]
    if msgs.get("/decisions"):
        lines += format_decisions(msgs["/decisions"], summary.get("agreement"))
    return "\n".join(lines)


def _or_say(command: str, path, read):
    """read()'s result, or None after one line on stderr: an OSError with the file it names (else path),
    a ValueError as it is (read_log's and recover's messages start with the path)."""
    try:
        return read()
    except OSError as e:
        print(f"{command}: {e.filename or path}: {e.strerror or e}", file=sys.stderr)
    except ValueError as e:
        print(f"{command}: {e}", file=sys.stderr)
    return None


def inspect_main(path, grid=None, settings=None) -> int:
    """`python -m pipeline inspect FILE.mcap [--layout DIR]`: print the report (with a layout's grid, the
    logged decisions' agreement with the oracle, recomputed); 2 with one line on stderr if unreadable."""
    summary = _or_say("inspect", path, lambda: read_log(Path(path)))
    if summary is None:
        return 2
    if grid is not None and summary["messages"].get("/decisions"):
        summary["agreement"] = oracle_agreement(summary["messages"]["/decisions"], grid, settings)
    print(format_inspect(summary, path))
    return 0


def recover_main(src, dst) -> int:
    """`python -m pipeline inspect --recover IN OUT`: a finished, indexed copy of what an unfinished log
    holds (audit.recover); 2 with one line on stderr when IN is missing or not MCAP, or OUT exists."""
    done = _or_say("inspect --recover", src, lambda: recover(Path(src), Path(dst)))
    if done is None:
        return 2
    state = "complete" if done["complete"] else f"unfinished: {done['error']}"
    print(f"recovered {done['messages']} messages of {src} ({state}) into {dst}")
    return 0
