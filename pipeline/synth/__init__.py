"""Synthetic warehouse layouts of any size, for pretraining, tests and benchmarks: `python -m pipeline synth OUT ...`.

Writes: OUT/map.yaml, OUT/map.pgm, OUT/tasks.yaml, OUT/layout.yaml (a complete layout folder), atomically.

The floor. `aisles` parallel aisles run along y between rack rows: an outer single-depth rack at the
left wall, double-depth racks (2 x `rack_depth`) between aisles, and a single-depth rack on the right,
against the wall or facing an `open_floor` band of that width. Cross-aisles of `cross_width` run
across the floor at the front and the back, and `cross_aisles` more cut every rack row into blocks.
Each rack face that borders an aisle holds `slots_per_face` pallet slots of `slot_pitch`, shared out
over the blocks; a slot's point lies `slot_inset` inside its rack face (a slot lies on the rack and
ingest snaps it to the aisle), and takes the id of the aisle it faces. Docks are spread along the
middle of the front cross-aisle.

The artefacts of a real SLAM map, each on a flag: unknown gray outside the wall (`unknown_border`)
and in `unknown_patches` blobs on open floor; speckle (isolated occupied or unknown pixels) on the
free floor outside the aisles and at least 2 m apart, so it never closes a passage; racks drawn as
an occupied outline `rack_outline` thick around an unknown interior, with `rack_gaps` of the outline
left free; any map origin. Seeded: the same Warehouse gives the same bytes.

What makes a floor irregular, each on a flag (pretraining draws them, pipeline/synth/draws.py): racks with
slots on one face only (`empty_faces`), aisle segments closed by a wall at one end (`closed_ends`),
free-standing boxes on the open floor with a passage kept around each (`clutter`), walls with one doorway on
the open floor (`partitions`), and the whole floor turned by quarter turns (`rotate`: with 1 or 3 the aisles
run along x).

Gray levels and thresholds are map_saver's (free 254, occupied 0, unknown 205; occupied_thresh 0.65,
free_thresh 0.196), so map_server's trinary rule reads unknown back as unknown. (The paper preset keeps
free_thresh 0.25, under which 205 reads as free: its unknown lies outside the wall, off the floor.)
"""
from __future__ import annotations

import dataclasses
import math
import os
import shutil
from pathlib import Path

import numpy as np

from ..config import LayoutError
from .geometry import Plan, Warehouse, flag_help, image_shape, origin_of, plan, settings_of, turn

def add_flags(parser) -> None:
    """The synth command's flags on an argparse parser: one per field flag_help names, its help the docstring,
    its default the field's (shown; None reaches from_flags, so a preset's value stands)."""
    defaults = Warehouse()
    for name, text in flag_help().items():
        kind = type(getattr(defaults, name))
        parser.add_argument("--" + name.replace("_", "-"), metavar="N" if kind is int else "M", type=kind,
                            help=f"{text} (default {getattr(defaults, name)})")


PRESETS = {
    # The paper's Figure 1: layouts/paper_two_aisle, byte for byte (tests/test_synth.py checks it). The
    # creator is the retired script that first drew it: map.pgm's header carries the name, and the committed
    # model's card the file's SHA-256.
    "paper_two_aisle": Warehouse(
        aisles=2, aisle_width=3.6, rack_depth=1.2, slots_per_face=16, slot_pitch=1.2, slot_inset=0.3,
        cross_width=3.6, free_thresh=0.25, cell_size=1.2, vehicle_radius=0.4, reach=1.3, max_aisle_width=9.0,
        creator="scripts/draw_paper_two_aisle.py", title="the paper's two-aisle warehouse (Figure 1)",
        layout_comment="One planning cell per pallet slot keeps the network input small (10 x 22 cells).",
        layout_extra=("# Fresh states every epoch, with every (pending count, fleet size) pair of the mixes in every epoch:\n"
                      "# the model meets 1-70 pending tasks and 2-8 vehicles, not only the paper's 4 vehicles with 3 or 5\n"
                      "# tasks. One LayerNorm over all the scorer's features (\"joint\"): with one per feature group, the model\n"
                      "# missed one more destination among 7 at 8 vehicles (docs/results.md, \"Coverage\").\n"
                      "# The network reads what orders and vehicles carry (priorities, due times, batteries: docs/attributes.md): the\n"
                      "# promoted model gained the attribute head, and only the head trained, so it decides every state without them\n"
                      "# as before.\n"
                      "train: {fresh: true, fleet_mix: [2, 3, 4, 5, 6, 7, 8], mix_per: batch, norm: joint, attributes: true}\n")),
    # The smallest narrow-aisle floor: 16 slots, about 600 cells, for smoke tests.
    "tiny": Warehouse(
        aisles=2, aisle_width=1.55, rack_depth=0.8, slots_per_face=4, slot_pitch=1.0, cross_width=1.6,
        wall=0.1, unknown_border=0.2, cell_size=0.3, vehicle_radius=0.35, rack_outline=0.1, rack_gaps=0.1,
        origin=(-2.35, 1.15)),
    # Issue 11's benchmark classes, every SLAM artefact on.
    "S": Warehouse(   # ~60,000 cells (about 60 x 60 m), 198 slots (one a 3.9 m bay) in 9 narrow aisles
        aisles=9, aisle_width=1.55, slots_per_face=11, slot_pitch=3.9, cross_width=3.6, cross_aisles=2,
        open_floor=24.0, rack_outline=0.1, rack_gaps=0.1, speckle=0.05, unknown_patches=6,
        origin=(-12.35, -7.8), docks=2),
    "M": Warehouse(   # ~120,000 cells, 1,000 slots in 20 aisles
        aisles=20, aisle_width=2.5, slots_per_face=25, slot_pitch=1.8, cross_width=3.6, cross_aisles=2,
        open_floor=20.0, rack_outline=0.1, rack_gaps=0.1, speckle=0.05, unknown_patches=8,
        origin=(-40.15, -3.3), docks=3),
    "L": Warehouse(   # ~200,000 cells, 4,000 slots in 40 narrow aisles
        aisles=40, aisle_width=1.55, slots_per_face=50, slot_pitch=1.3, cross_width=3.6, cross_aisles=1,
        rack_outline=0.1, rack_gaps=0.1, speckle=0.05, origin=(5.5, -60.25), docks=4),
}


# ---------------------------------------------------------------- the files

def num(v: float) -> str:
    """A coordinate as YAML writes it: millimetres at most, shortest repr."""
    v = round(v, 3)
    return str(v + 0.0)                      # + 0.0 turns -0.0 into 0.0


def files(w: Warehouse) -> dict[str, bytes]:
    """name -> bytes of the four files of the layout folder."""
    p = plan(w)
    from .draw import draw
    img = np.ascontiguousarray(np.rot90(draw(w, p), w.rotate))
    h, wd = img.shape
    ox, oy = origin_of(w)

    def at(x, y):                            # floor frame -> map frame "x, y"
        tx, ty = turn(w, p, x, y)
        return f"x: {num(tx + ox)}, y: {num(ty + oy)}"
    pgm = f"P5\n# CREATOR: {w.creator} {w.resolution:.3f} m/pix\n{wd} {h}\n255\n".encode() + img.tobytes()
    map_yaml = (f"image: map.pgm\nmode: trinary\nresolution: {w.resolution}\norigin: [{num(ox)}, {num(oy)}, 0.0]\n"
                f"negate: 0\noccupied_thresh: 0.65\nfree_thresh: {w.free_thresh}\n")
    lines = [f"# Pallet slots of {w.title}, metres in the map frame.", "tasks:"]
    lines += [f"  - {{id: {tid}, aisle: {aisle}, {at(x, y)}}}" for tid, aisle, x, y in p.slots]
    lines += ["docks:"] + [f"  - {{id: {did}, {at(x, y)}}}" for did, x, y in p.docks]
    reach, max_aisle = settings_of(w)
    comment = w.layout_comment or f"Written by `{w.creator}` ({describe(w, p, img.shape)})."
    layout = (f"# {comment}\ncell_size: {w.cell_size}\nvehicle_radius: {w.vehicle_radius}\nreach: {reach}\n"
              f"max_aisle_width: {max_aisle}\n" + w.layout_extra)
    return {"map.yaml": map_yaml.encode(), "map.pgm": pgm, "tasks.yaml": ("\n".join(lines) + "\n").encode(),
            "layout.yaml": layout.encode()}


def cells_estimate(w: Warehouse, shape: tuple[int, int]) -> int:
    """Planning-grid cells ingest will lay over an image of `shape` pixels."""
    h, wd = shape
    return math.ceil(h * w.resolution / w.cell_size - 1e-9) * math.ceil(wd * w.resolution / w.cell_size - 1e-9)


def describe(w: Warehouse, p: Plan, shape: tuple[int, int]) -> str:
    h, wd = shape
    return (f"{wd * w.resolution:.1f} x {h * w.resolution:.1f} m, {wd} x {h} px, {len(p.slots)} slots in "
            f"{w.aisles} aisles, {w.cross_aisles} mid cross-aisles, about {cells_estimate(w, shape):,} cells "
            f"of {w.cell_size} m, seed {w.seed}")


def from_flags(preset: str | None, flags: dict) -> Warehouse:
    """A preset (or the defaults) with the flags given on the command line (None: not given) on top."""
    if preset is not None and preset not in PRESETS:
        raise LayoutError(f"--preset is {preset!r}; expected one of {sorted(PRESETS)}")
    base = PRESETS[preset] if preset else Warehouse()
    if preset is None and flags.get("aisles") is None:
        raise LayoutError("--aisles is missing; expected a number of aisles, or --preset")
    given = {k: (tuple(v) if k == "origin" else v) for k, v in flags.items() if v is not None}
    return dataclasses.replace(base, **given)


def write(out: Path, w: Warehouse, force: bool = False) -> str:
    """Write the layout folder OUT atomically (a temp folder beside it, then a rename); returns a summary.
    An existing non-empty OUT is refused unless `force`, which replaces it whole."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise LayoutError(f"{out}: exists and is not a folder; expected a new or empty folder for the layout")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise LayoutError(f"{out}: exists and is not empty; expected a new or empty folder (--force replaces it)")
    content = files(w)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp, old = out.with_name(f".{out.name}.tmp-{os.getpid()}"), out.with_name(f".{out.name}.old-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        tmp.mkdir()
        for name, data in content.items():
            (tmp / name).write_bytes(data)
        if out.exists():
            out.rename(old)
        tmp.rename(out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    shutil.rmtree(old, ignore_errors=True)
    p = plan(w)
    return f"synth {out}: {describe(w, p, image_shape(w, p, turned=True))}"
