"""The states a promoted model decides in simulated shifts, read back as decision logs are: what retrain gathers
when it is given no logs (stages/retrain.py), and its held-out on-policy states.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

from ..core.attributes import Hierarchy
from ..core.dagger import Pool, pools_from_decisions
from ..core.policy import ModelPolicy
from ..core.progress import bar as progress_bar
from .fleet import shift


def rollouts(plan, settings, model: ModelPolicy, seeds: list[int], first_source: int,
             progress: bool, whole: bool = False) -> tuple[list[Pool], list[dict], list[Pool]]:
    """(pools, sources, with `whole` the states with attributes whole) of the states the model decides in simulated
    shifts, every retrain.rollout_rates x rollout_fleets x `seeds`, as stages/retrain.py's read_logs gives a log's."""
    r = settings.retrain
    runs = [(rate, fleet, s) for rate in r.rollout_rates for fleet in r.rollout_fleets for s in seeds]
    pools, sources, wholes, rule = [], [], [], Hierarchy(plan.grid, settings)
    for rate, fleet, seed in progress_bar(runs, progress, desc="  roll-outs", unit="shift"):
        cfg = dataclasses.replace(settings.simulate, task_rate_per_hour=float(rate), vehicles=int(fleet),
                                  hours=r.rollout_hours, scene_seconds=0.0)
        got = []
        summary = shift(plan, cfg, "model", seed, model, on_decision=got.append, settings=settings)
        # read back as a decision log is (positions: their cells' centres; attributes narrowed by the rule)
        narrow, full = pools_from_decisions(Path(f"roll-out rate {rate} fleet {fleet} seed {seed}"), got, plan.grid,
                                            settings.reach, first_source + len(sources), rule, whole)
        pools.append(narrow)
        wholes += [full] if whole else []
        sources.append({"kind": "rollout", "rate": rate, "fleet": fleet, "seed": seed, "hours": r.rollout_hours,
                        "states": len(got), "pallets_per_hour": summary["pallets_per_hour"]})
    return pools, sources, wholes
