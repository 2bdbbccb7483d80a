"""The simulation rows: seconds per 8-hour shift of 4 vehicles on paper_two_aisle (default settings, seed 0),
the oracle against the promoted model when artifacts/paper_two_aisle/promoted has one (shift_seconds); and a
busy shift (8 vehicles, 240 tasks/h) under aisle_exclusive against no_passing, the same seed (rule_seconds).
"""
from __future__ import annotations

import math
from pathlib import Path

from ...artifacts import paths
from ...config import load_settings
from ...core.grid import build_layout
from .common import PAPER, ROOT, Bench, show


def shift_seconds(artifacts_root: Path | None = None, repeat: int = 1) -> dict:
    """Seconds per 8-hour shift with 4 vehicles (paper_two_aisle, default settings, seed 0) for the oracle and,
    if a promoted model exists in ARTIFACTS/paper_two_aisle/promoted, the model; needs no artifacts for the
    oracle (ingest and segment run in memory)."""
    import dataclasses

    from ...config import LayoutError
    from ...core.segmentation import segment
    from ...sim.fleet import shift
    from ...sim.plan import plan_of
    from ...sim.run import load_promoted
    settings = load_settings(PAPER)
    grid = build_layout(PAPER, settings)[0]
    plan = plan_of(grid, segment(grid, settings.max_aisle_width).regions, settings.reach)
    cfg = dataclasses.replace(settings.simulate, hours=8.0, vehicles=4, scene_seconds=0.0)
    out = {}
    art = paths.artifacts_of(PAPER, artifacts_root or ROOT / "artifacts")
    policies = [("oracle", None)]
    if paths.promoted_card(art).is_file():
        try:
            from ...artifacts.policy import ensure_derived
            ensure_derived(PAPER, art, settings)      # a fresh clone has the model, not layout.npz / segment.npz
            policies.append(("model", load_promoted(art, plan)))
        except LayoutError as exc:
            out["model_error"] = str(exc)
    for name, model in policies:
        best, summary = math.inf, None
        for _ in range(max(1, repeat)):                                       # best of `repeat` shifts
            summary = shift(plan, cfg, name, 0, model)
            best = min(best, summary["wall_s"])
        out[f"{name}_s_per_shift"] = best
        out[f"{name}_dispatches"] = summary["dispatches"]
    return {**out, **rule_seconds(plan, dataclasses.replace(cfg, vehicles=8, task_rate_per_hour=240.0), repeat)}


# The rules whose cost is set side by side: aisle_exclusive's goal is at most 1.5x no_passing's time.
RULES = ("no_passing", "aisle_exclusive")


def rule_seconds(plan, cfg, repeat: int = 1) -> dict:
    """Seconds per shift (best of `repeat`) of the oracle under each of RULES, the same seed (the same arrivals):
    busy enough that vehicles wait for each other under both."""
    import dataclasses

    from ...sim.fleet import shift
    out = {}
    for rule in RULES:
        ruled = dataclasses.replace(cfg, traffic_rule=rule)
        out[f"{rule}_s_per_shift"] = min(shift(plan, ruled, "oracle", 0)["wall_s"] for _ in range(max(1, repeat)))
    return out


def simulation(b: Bench, figures: dict) -> dict:
    """An 8-hour shift of 4 vehicles, oracle vs the promoted model (when one is)."""
    f = shift_seconds()
    model = f.get("model_s_per_shift")
    show("simulate 8 h, 4 vehicles, oracle", f"{f['oracle_s_per_shift']:.2f} s",
         f"model {model:.2f} s" if model else "model: none promoted", (model / f["oracle_s_per_shift"]) if model else None,
         f"{f.get('oracle_dispatches', '?')} dispatches; goal oracle <= 10 s, model <= 2x")
    slow, fast = f["aisle_exclusive_s_per_shift"], f["no_passing_s_per_shift"]
    show("simulate aisle_exclusive, 8 veh", f"{slow:.2f} s", f"no_passing {fast:.2f} s", slow / fast,
         "8 h, 240 tasks/h, the oracle, seed 0; goal <= 1.5x")
    return f
