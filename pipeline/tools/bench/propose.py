"""Bench rows of the propose helper (core/racks.py): a tasks.yaml read from the map against a known answer.

proposal: per floor, synth tiny / S / M / L with every degradation synth draws (each preset's own pitch
passed as --pitch, as a user passes the building's bay), and the real maps in ../shared/maps that have
hand annotations in tests/annotations (with the options their annotation README states: pitch, the
1.1 m kept clear at rack ends, and for Nav2 the rack depth and a region of interest that leaves out the
shelf clutter by the east wall and the top). Figures: rack faces found and invented (synth: against the
faces synth draws), slot precision and recall within half a pitch, whether the proposed aisles partition
the matched slots exactly as the truth does, and the seconds of core.racks.propose (best of 3).
"""
from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import yaml

from ...config import Propose
from ...core.mapio import load_map
from ...core.slotmatch import score
from .common import ROOT, best_of, show

MAPS = ROOT.parent / "shared" / "maps"
ANNOTATIONS = ROOT / "tests" / "annotations"
# name: (map file, the options a user of that building gives, from tests/annotations/README.md)
REAL = {
    "isaac_iw_hub_warehouse": ("iw_hub_warehouse_navigation.yaml", {"slot_pitch": 1.0, "end_margin": 0.55}),
    "nav2_warehouse": ("warehouse.yaml", {"slot_pitch": 1.1, "end_margin": 0.55, "rack_depth": [1.5, 3.0],
                                          "roi": [-15.1, -25.0, 7.5, 19.3]}),
}
GOAL_SECONDS = {"synth": 10.0, "real": 5.0}


def truth(path: Path) -> list[tuple]:
    return [(t["id"], t["aisle"], t["x"], t["y"]) for t in yaml.safe_load(path.read_text())["tasks"]]


def floors(classes: tuple[str, ...], tmp: Path):
    """(name, map.yaml, true slots, true faces or None, Propose) per floor."""
    from ...synth import PRESETS, write
    for name in classes:
        w = PRESETS[name]
        w = dataclasses.replace(w, speckle=w.speckle or 0.05, unknown_patches=w.unknown_patches or 2,
                                rack_outline=w.rack_outline or 0.1, rack_gaps=w.rack_gaps or 0.1,
                                open_floor=w.open_floor or 10.0)       # every degradation on, tiny's too
        write(tmp / name, w)
        yield (f"synth {name}", tmp / name / "map.yaml", truth(tmp / name / "tasks.yaml"),
               2 * w.aisles * (w.cross_aisles + 1), Propose(slot_pitch=w.slot_pitch))
    for name, (file, options) in REAL.items():
        if (MAPS / name / file).is_file():
            yield name, MAPS / name / file, truth(ANNOTATIONS / name / "tasks.yaml"), None, Propose(**options)


def measure(map_yaml: Path, true: list[tuple], faces: int | None, cfg: Propose, repeat: int) -> dict:
    from ...core.racks import propose
    omap = load_map(map_yaml)
    seconds, p = best_of(lambda: propose(omap, cfg, str(map_yaml)), repeat)
    s = score(p.slots, true, cfg.slot_pitch / 2)
    true_aisles = {a for _, a, _, _ in true}
    return {"seconds": seconds, "racks": len(p.racks), "faces": len(p.faces), "true_faces": faces,
            "aisles": len(p.aisles), "true_aisles": len(true_aisles), "slots": s.proposed, "true_slots": s.true,
            "precision": s.precision, "recall": s.recall, "partition": s.partition, "split": s.split,
            "merged": s.merged, "warnings": len(p.warnings)}


def proposal(bench, figures) -> dict:
    out = {}
    classes = ("tiny",) if bench.quick else ("tiny", "S", "M", "L")
    with tempfile.TemporaryDirectory() as tmp:
        for name, map_yaml, true, faces, cfg in floors(classes, Path(tmp)):
            f = measure(map_yaml, true, faces, cfg, 1 if bench.quick else 3)
            out[name] = f
            found = f"{f['faces']}/{f['true_faces']} faces" if faces else f"{f['aisles']}/{f['true_aisles']} aisles"
            goal = GOAL_SECONDS["synth" if faces else "real"]
            show(f"propose {name}", f"{f['seconds']:.2f} s", f"goal <= {goal:.0f} s", None,
                 f"{found}, P {f['precision']:.1%} R {f['recall']:.1%} of {f['true_slots']} slots, partition "
                 f"{'exact' if f['partition'] else 'NOT exact'}")
    return out
