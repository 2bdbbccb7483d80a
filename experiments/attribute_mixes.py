"""A promoted model that reads attributes against the extended rule on drawn states, per attribute class
(core.attributes.classes), under mixes other than evaluate's: more pending tasks and vehicles than s1/s2, and
the batteries of the closed loop (experiments/attributes_loop.py: [0.4, 0.9]) instead of evaluate's near-reserve
[0.10, 0.13]. A diagnostic of docs/attributes-loop.md: the closed loop showed a model whose class-1 orders waited
three times as long as under the rule.

Usage: python experiments/attribute_mixes.py LAYOUT_DIR ARTIFACTS_DIR PROMOTED [STATES] [MIX WORD...]
  LAYOUT_DIR with chargers and ARTIFACTS_DIR ingested (attributes_loop.py's WORK/<layout>, WORK/artifacts/<layout>);
  MIX WORD: run only the mixes whose label holds one of these words.
"""
import dataclasses
import sys
from pathlib import Path

import numpy as np

from pipeline.artifacts.policy import load_policy
from pipeline.config import Scenario, load_settings
from pipeline.core.attributes import Hierarchy, classes, draw_attributes
from pipeline.core.oracle import aisle_counts
from pipeline.core.policy import Requests
from pipeline.core.states import draw, split_rng
from pipeline.sim.run import load_plan

SHAPES = ((4, 5), (8, 10), (16, 20))      # (vehicles, pending)


def mixes(mix) -> dict:
    only_priority = dict(priority_share=0.2, priority_classes=1, due_share=0.0)
    return {"evaluate's mix": mix,
            "priority only, no battery": dataclasses.replace(mix, **only_priority, battery_share=0.0),
            "priority only, batteries in [0.4, 0.8]": dataclasses.replace(mix, **only_priority, battery_share=1.0,
                                                                          battery_range=[0.4, 0.8]),
            "the loop's: 20% class 1, 20% due, batteries in [0.4, 0.9]": dataclasses.replace(
                mix, priority_share=0.2, priority_classes=1, due_share=0.2, battery_share=1.0, battery_range=[0.4, 0.9])}


def main(argv) -> None:
    layout, art, promoted = Path(argv[0]), Path(argv[1]), Path(argv[2])
    n = int(argv[3]) if len(argv) > 3 else 1000
    settings = load_settings(layout)
    grid = load_plan(art, settings, str(layout / "tasks.yaml")).grid
    policy = load_policy(art, grid, promoted)
    policy.export_one = False
    rule = Hierarchy(grid, settings)
    for label, mix in mixes(settings.mix).items():
        if argv[4:] and not any(w in label for w in argv[4:]):
            continue
        for v, p in SHAPES:
            sc = Scenario(f"mixes-v{v}p{p}", v, p, n, n)
            s = draw(grid, sc, n, 7, "attributes", 0)
            attrs = draw_attributes(split_rng(7, sc, "attributes", 1), n, p, mix, len(grid.dock_ids))
            req = Requests(s.vehicle, s.pending, np.full(n, p),
                           aisle_counts(grid.task_aisle, s.dest, len(grid.aisle_names)), s.dest.tolist(), attrs)
            right = policy.decide(grid, req, rule)[0] == rule.choose(req)
            shown = {k: f"{right[r].mean():.2%} of {int(r.sum())}" for k, r in classes(rule, req).items() if r.any()}
            print(f"{label} | V={v} P={p} | {shown}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
