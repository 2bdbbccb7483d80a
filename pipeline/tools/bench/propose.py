"""Bench rows of the propose helper (core/racks.py): a tasks.yaml read from the map against a known answer.

proposal: per floor, synth tiny / S / M / L with every degradation synth draws, each with its racks drawn each
of synth's three ways (--racks-drawn solid, outline around a free inside, uprights), and the real maps in
../shared/maps that have hand annotations in tests/annotations, as shipped and re-saved with free_thresh 0.25
(Isaac's solid rack interiors set to unknown 205 first, from the rectangles its annotation README gives; Nav2's
already are), all with the pitch alone, as a user runs it: the rack depth, end margin and region of interest
are inferred. Figures: rack faces found (synth: against the faces synth draws), slot precision and recall
within half a pitch, whether the proposed aisles partition the matched slots exactly as the truth does, and the
seconds of core.racks.propose (best of 3).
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
# name: (map file, the pitch of its annotation: tests/annotations/README.md; the rack rectangles to set to 205)
REAL = {
    "isaac_iw_hub_warehouse": ("iw_hub_warehouse_navigation.yaml", 1.0,
                               [(x0, -3.775, x1, 12.425) for x0, x1 in ((-9.775, -8.725), (-0.775, 0.275), (8.225, 9.275))]),
    "nav2_warehouse": ("warehouse.yaml", 1.1, []),
}
VEHICLE_WIDTH = 0.8     # metres: 2 x the default vehicle_radius, as the stage passes it
GOAL_SECONDS = {"synth": 10.0, "real": 5.0}


def truth(path: Path) -> list[tuple]:
    return [(t["id"], t["aisle"], t["x"], t["y"]) for t in yaml.safe_load(path.read_text())["tasks"]]


def floors(classes: tuple[str, ...], tmp: Path, drawings: tuple[str, ...]):
    """(name, map.yaml, true slots, true faces or None, Propose) per floor."""
    from ...synth import PRESETS, write
    for name in classes:
        for way in drawings:
            w = PRESETS[name]
            w = dataclasses.replace(w, speckle=w.speckle or 0.05, unknown_patches=w.unknown_patches or 2,
                                    rack_outline=w.rack_outline or 0.1, rack_gaps=w.rack_gaps or 0.1,
                                    open_floor=w.open_floor or 10.0, racks_drawn=way)   # every degradation on
            write(tmp / f"{name}-{way}", w)
            yield (f"synth {name} {way}", tmp / f"{name}-{way}" / "map.yaml", truth(tmp / f"{name}-{way}" / "tasks.yaml"),
                   2 * w.aisles * (w.cross_aisles + 1), Propose(slot_pitch=w.slot_pitch))
    for name, (file, pitch, rects) in REAL.items():
        if (MAPS / name / file).is_file():
            true = truth(ANNOTATIONS / name / "tasks.yaml")
            yield name, MAPS / name / file, true, None, Propose(slot_pitch=pitch)
            yield f"{name} free_thresh 0.25", resaved(MAPS / name / file, rects, tmp / name), true, None, \
                Propose(slot_pitch=pitch)


def resaved(map_yaml: Path, rects: list, out: Path) -> Path:
    """A copy of the map in `out` with free_thresh 0.25 (map_saver's unknown 205 then reads as free) and the
    rectangles (metres, map frame) inside 0.1 m of their edges set to 205, as a rack's unseen inside is saved."""
    import cv2
    doc = yaml.safe_load(map_yaml.read_text())
    img = cv2.imread(str(map_yaml.parent / doc["image"]), cv2.IMREAD_GRAYSCALE)
    res, (ox, oy) = doc["resolution"], doc["origin"][:2]
    h = img.shape[0]
    for x0, y0, x1, y1 in rects:
        img[h - int(round((y1 - 0.1 - oy) / res)):h - int(round((y0 + 0.1 - oy) / res)),
            int(round((x0 + 0.1 - ox) / res)):int(round((x1 - 0.1 - ox) / res))] = 205
    out.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out / "map.png"), img)
    doc.update(image="map.png", free_thresh=0.25, mode="trinary", negate=0)
    (out / "map.yaml").write_text(yaml.safe_dump(doc))
    return out / "map.yaml"


def measure(map_yaml: Path, true: list[tuple], faces: int | None, cfg: Propose, repeat: int) -> dict:
    from ...core.racks import propose
    omap = load_map(map_yaml)
    seconds, p = best_of(lambda: propose(omap, cfg, str(map_yaml), VEHICLE_WIDTH), repeat)
    s = score(p.slots, true, cfg.slot_pitch / 2)
    true_aisles = {a for _, a, _, _ in true}
    return {"seconds": seconds, "racks": len(p.racks), "faces": len(p.faces), "true_faces": faces,
            "aisles": len(p.aisles), "true_aisles": len(true_aisles), "slots": s.proposed, "true_slots": s.true,
            "precision": s.precision, "recall": s.recall, "partition": s.partition, "split": s.split,
            "merged": s.merged, "warnings": len(p.warnings),
            "inferred": {k: v for k, (v, how) in p.inferred.items() if how == "inferred"}}


def proposal(bench, figures) -> dict:
    out = {}
    classes = ("tiny",) if bench.quick else ("tiny", "S", "M", "L")
    drawings = ("default", "solid", "outline", "uprights")
    with tempfile.TemporaryDirectory() as tmp:
        for name, map_yaml, true, faces, cfg in floors(classes, Path(tmp), drawings):
            f = measure(map_yaml, true, faces, cfg, 1 if bench.quick else 3)
            out[name] = f
            found = f"{f['faces']}/{f['true_faces']} faces" if faces else f"{f['aisles']}/{f['true_aisles']} aisles"
            goal = GOAL_SECONDS["synth" if faces else "real"]
            show(f"propose {name}", f"{f['seconds']:.2f} s", f"goal <= {goal:.0f} s", None,
                 f"{found}, P {f['precision']:.1%} R {f['recall']:.1%} of {f['true_slots']} slots, partition "
                 f"{'exact' if f['partition'] else 'NOT exact'}")
    return out
