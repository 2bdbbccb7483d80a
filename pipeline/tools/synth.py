"""Synthetic warehouse layouts of any size, for tests and benchmarks: `python -m pipeline synth OUT ...`.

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

Gray levels and thresholds are map_saver's (free 254, occupied 0, unknown 205; occupied_thresh 0.65,
free_thresh 0.196), so map_server's trinary rule reads unknown back as unknown. (The paper preset keeps
free_thresh 0.25, under which 205 reads as free: its unknown lies outside the wall, off the floor.)
"""
from __future__ import annotations

import dataclasses
import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..config import LayoutError

FREE, WALL, UNKNOWN = 254, 0, 205            # map_saver's gray levels
SPECKLE_CLEARANCE = 1.2                      # metres from any non-free pixel a speckle keeps
SPECKLE_SPACING = 2.0                        # metres between two speckles (never two across a passage)
PATCH_CLEARANCE = 2.0                        # metres an unknown patch keeps from anything not free, beyond its radius
DOCK_CLEARANCE = 1.5                         # metres around a dock kept free of noise


@dataclass(frozen=True)
class Warehouse:
    """Every knob of a synthetic floor. Lengths in metres. A field with a docstring is a flag of
    `python -m pipeline synth` (its name with dashes; the docstring is its help: flag_help)."""
    aisles: int = 4
    """parallel aisles, each between two rack rows (required without --preset)"""
    aisle_width: float = 3.0
    """free width between two rack faces, m (at least 2 x vehicle radius + 2 cells + 2 pixels)"""
    rack_depth: float = 1.2
    """depth of one pallet row, m; racks between aisles are two deep"""
    slots_per_face: int = 10
    """pallet slots along each rack face that borders an aisle, over all rack blocks"""
    slot_pitch: float = 1.2
    """rack face length per slot along the aisle, m"""
    slot_inset: float = 0.1         # metres a slot's point lies inside its rack face
    cross_width: float = 3.6
    """width of every cross-aisle (front, back, mid-rack), m"""
    cross_aisles: int = 0
    """mid-rack cross-aisles cutting every rack row (front and back cross-aisles are always there)"""
    open_floor: float = 0.0
    """width of an open floor band right of the racks, m (0: none)"""
    wall: float = 0.2
    """outer wall thickness, m"""
    unknown_border: float = 1.0
    """unknown space outside the wall, m"""
    resolution: float = 0.05
    """map resolution, m per pixel"""
    origin: tuple | None = None     # map frame x, y of the image's lower-left corner; None: the floor starts at (0, 0)
    rack_outline: float = 0.0
    """draw racks as an occupied outline this thick around unknown, m (0: solid racks)"""
    rack_gaps: float = 0.0
    """fraction of each rack outline left free, in gaps of 0.1-0.3 m (needs --rack-outline)"""
    speckle: float = 0.0
    """isolated occupied/unknown pixels per square metre of free floor outside the aisles, 2 m apart at least"""
    unknown_patches: int = 0
    """unknown blobs (0.3-0.9 m) on wide free floor"""
    docks: int = 1
    """drop-off points along the front cross-aisle"""
    seed: int = 0
    """seed of the artefacts' placement: same flags, same bytes"""
    # map_saver's thresholds: unknown gray 205 (p = 0.196) is neither free nor occupied
    free_thresh: float = 0.196
    # Settings the floor needs, written to layout.yaml
    cell_size: float = 0.25
    """planning cell written to layout.yaml, m"""
    vehicle_radius: float = 0.4
    """vehicle radius written to layout.yaml, m"""
    reach: float | None = None      # None: far enough for a slot to reach its aisle's first drivable cell
    max_aisle_width: float | None = None   # None: a little wider than the aisles and cross-aisles
    # Text of the files (the paper preset reproduces scripts/draw_paper_two_aisle.py's)
    creator: str = "python -m pipeline synth"
    title: str = "a synthetic warehouse"
    layout_comment: str = ""
    layout_extra: str = ""          # more layout.yaml lines, verbatim (the paper preset's training settings)


def flag_help() -> dict[str, str]:
    """{field: its docstring} of Warehouse's fields that have one (the synth command's flags), in order:
    read from the class's source, as pydantic reads attribute docstrings."""
    import ast
    import inspect
    body = ast.parse(inspect.getsource(Warehouse)).body[0].body
    return {a.target.id: b.value.value for a, b in zip(body, body[1:])
            if isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant)}


PRESETS = {
    # The paper's Figure 1: layouts/paper_two_aisle, byte for byte (tests/test_synth.py checks it).
    "paper_two_aisle": Warehouse(
        aisles=2, aisle_width=3.6, rack_depth=1.2, slots_per_face=16, slot_pitch=1.2, slot_inset=0.3,
        cross_width=3.6, free_thresh=0.25, cell_size=1.2, vehicle_radius=0.4, reach=1.3, max_aisle_width=9.0,
        creator="scripts/draw_paper_two_aisle.py", title="the paper's two-aisle warehouse (Figure 1)",
        layout_comment="One planning cell per pallet slot keeps the network input small (10 x 22 cells).",
        layout_extra=("# Fresh states every epoch, with every (pending count, fleet size) pair of the mixes in every epoch:\n"
                      "# the model meets 1-70 pending tasks and 2-8 vehicles, not only the paper's 4 vehicles with 3 or 5\n"
                      "# tasks. One LayerNorm over all the scorer's features (\"joint\"): with one per feature group, the model\n"
                      "# missed one more destination among 7 at 8 vehicles (docs/results.md, \"Coverage\").\n"
                      "train: {fresh: true, fleet_mix: [2, 3, 4, 5, 6, 7, 8], mix_per: batch, norm: joint}\n")),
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


# ---------------------------------------------------------------- geometry (metres, floor frame)

@dataclass(frozen=True)
class Plan:
    """The floor in the floor frame: x, y in metres from the lower-left corner inside the wall."""
    width: float
    height: float
    racks: list          # (x0, y0, x1, y1) of every rack block
    aisle_rects: list    # (x0, y0, x1, y1) of every aisle segment between two rack blocks
    slots: list          # (id, aisle id, x, y)
    docks: list          # (id, x, y)


def settings_of(w: Warehouse) -> tuple[float, float]:
    """(reach, max_aisle_width) for layout.yaml, derived where the Warehouse leaves them None."""
    cs, r = w.cell_size, w.vehicle_radius
    # A slot reaches the first drivable cell of its aisle: past the inset, the inflation and one cell
    # (plus a pixel), and half a cell along the aisle.
    reach = w.reach if w.reach is not None else \
        math.ceil(20 * (math.hypot(w.slot_inset + r + cs + w.resolution, cs / 2) + 0.05)) / 20
    widest = max(w.aisle_width, w.cross_width)
    max_aisle = w.max_aisle_width if w.max_aisle_width is not None else float(math.ceil(widest + 1.0))
    return reach, max_aisle


def check(w: Warehouse) -> None:
    """Refuse a floor the pipeline cannot use, naming the flag, what was found and what was expected."""
    def need(ok: bool, message: str):
        if not ok:
            raise LayoutError(message)

    for key in ("aisles", "slots_per_face", "docks"):
        need(getattr(w, key) >= 1, f"--{key.replace('_', '-')} is {getattr(w, key)}; expected at least 1")
    for key in ("cross_aisles", "unknown_patches"):
        need(getattr(w, key) >= 0, f"--{key.replace('_', '-')} is {getattr(w, key)}; expected at least 0")
    for key in ("aisle_width", "rack_depth", "slot_pitch", "cross_width", "resolution", "cell_size", "wall"):
        need(getattr(w, key) > 0, f"--{key.replace('_', '-')} is {getattr(w, key)} m; expected a positive length")
    for key in ("open_floor", "unknown_border", "rack_outline", "speckle", "vehicle_radius", "slot_inset"):
        need(getattr(w, key) >= 0, f"--{key.replace('_', '-')} is {getattr(w, key)}; expected at least 0")
    need(0 <= w.rack_gaps < 0.5, f"--rack-gaps is {w.rack_gaps}; expected a fraction in [0, 0.5)")
    need(w.rack_gaps == 0 or w.rack_outline > 0,
         f"--rack-gaps is {w.rack_gaps} with solid racks; expected --rack-outline > 0 (gaps are in the outline)")
    need(w.cell_size >= w.resolution, f"--cell-size {w.cell_size} m is finer than a pixel ({w.resolution} m); "
                                      f"expected at least --resolution")
    need(2 * w.rack_outline < w.rack_depth, f"--rack-outline {w.rack_outline} m leaves no rack interior; "
                                            f"expected less than half --rack-depth {w.rack_depth} m")
    need(w.slot_inset < w.rack_depth, f"slot inset {w.slot_inset} m lies beyond the rack; expected less than "
                                      f"--rack-depth {w.rack_depth} m")
    # Two drivable cells across every aisle, so the slots of its two faces snap to distinct cells:
    # a cell's centre must clear both faces by the vehicle radius, and pixels round the faces.
    narrowest = 2 * w.vehicle_radius + 2 * w.cell_size + 2 * w.resolution
    need(w.aisle_width >= narrowest - 1e-9,
         f"--aisle-width {w.aisle_width} m is too narrow for the vehicle; expected at least {narrowest:.2f} m "
         f"(2 x vehicle radius {w.vehicle_radius} m + 2 cells of {w.cell_size} m + 2 pixels of {w.resolution} m)")
    need(w.cross_width >= narrowest - 1e-9,
         f"--cross-width {w.cross_width} m is too narrow for the vehicle; expected at least {narrowest:.2f} m")
    need(w.slot_pitch >= w.cell_size - 1e-9, f"--slot-pitch {w.slot_pitch} m is shorter than a cell "
                                             f"({w.cell_size} m); expected one slot per cell at most")
    blocks = w.cross_aisles + 1
    need(w.slots_per_face >= blocks, f"--slots-per-face {w.slots_per_face} leaves a rack block empty; expected "
                                     f"at least one slot per block ({blocks} blocks with --cross-aisles {w.cross_aisles})")
    _, max_aisle = settings_of(w)
    shortest = (w.slots_per_face // blocks) * w.slot_pitch
    # segmentation counts an obstacle no longer than max_aisle_width as a pillar on open floor
    need(shortest > max_aisle, f"rack blocks of {shortest:.2f} m (--slots-per-face {w.slots_per_face} x "
                               f"--slot-pitch {w.slot_pitch} m over {blocks} blocks) are no longer than "
                               f"max_aisle_width {max_aisle} m; expected longer racks (more slots or fewer "
                               f"--cross-aisles), else segment takes them for pillars")
    need(w.aisle_width <= max_aisle, f"--aisle-width {w.aisle_width} m is wider than max_aisle_width "
                                     f"{max_aisle} m; expected at most that")


def plan(w: Warehouse) -> Plan:
    """Racks, aisle segments, slots and docks of a checked Warehouse, floor frame."""
    check(w)
    rows, aisles_x = [], []                  # x extents of the rack rows and of the aisles
    x = 0.0
    for i in range(w.aisles + 1):
        depth = w.rack_depth if i in (0, w.aisles) else 2 * w.rack_depth
        rows.append((x, x + depth))
        x += depth
        if i < w.aisles:
            aisles_x.append((x, x + w.aisle_width))
            x += w.aisle_width
    racks_right = x
    width = racks_right + w.open_floor if w.open_floor else racks_right

    blocks = w.cross_aisles + 1
    per_block = [w.slots_per_face // blocks + (b < w.slots_per_face % blocks) for b in range(blocks)]
    spans = []                               # y extents of the rack blocks
    y = w.cross_width
    for b, k in enumerate(per_block):
        spans.append((y, y + k * w.slot_pitch))
        y += k * w.slot_pitch
        if b < blocks - 1:
            y += w.cross_width
    height = y + w.cross_width

    racks = [(x0, y0, x1, y1) for x0, x1 in rows for y0, y1 in spans]
    aisle_rects = [(x0, y0, x1, y1) for x0, x1 in aisles_x for y0, y1 in spans]
    digits = max(3, len(str(2 * w.aisles * w.slots_per_face)))
    slots = []
    for a, (x0, x1) in enumerate(aisles_x):
        for sx in (x0 - w.slot_inset, x1 + w.slot_inset):   # left face, right face
            for (y0, _), k in zip(spans, per_block):
                for j in range(k):
                    slots.append((f"T{len(slots) + 1:0{digits}d}", f"A{a + 1}", sx, y0 + (j + 0.5) * w.slot_pitch))
    docks = [(f"D{i + 1}", width * (i + 0.5) / w.docks, w.cross_width / 2) for i in range(w.docks)]
    return Plan(width, height, racks, aisle_rects, slots, docks)


def pad_of(w: Warehouse) -> float:
    """Metres from the image's edge to the floor: the unknown border and the wall."""
    return w.unknown_border + w.wall


def origin_of(w: Warehouse) -> tuple[float, float]:
    pad = pad_of(w)
    return (-pad, -pad) if w.origin is None else (float(w.origin[0]), float(w.origin[1]))


def px(metres: float, resolution: float) -> int:
    return int(round(metres / resolution))


def image_shape(w: Warehouse, p: Plan) -> tuple[int, int]:
    """(H, W) pixels of the image: the floor, the wall and the unknown border."""
    pad = pad_of(w)
    return px(p.height + 2 * pad, w.resolution), px(p.width + 2 * pad, w.resolution)


# ---------------------------------------------------------------- the image

def draw(w: Warehouse, p: Plan | None = None) -> np.ndarray:
    """(H, W) uint8 map_saver image of the floor, row 0 at the top (largest y)."""
    p = p or plan(w)
    res, pad = w.resolution, pad_of(w)
    ht, wd = image_shape(w, p)
    img = np.full((ht, wd), UNKNOWN, np.uint8)
    rng = np.random.default_rng(w.seed)

    def rows_cols(x0, y0, x1, y1):           # floor-frame metres -> image slices; row 0 is the top
        return slice(ht - px(y1 + pad, res), ht - px(y0 + pad, res)), slice(px(x0 + pad, res), px(x1 + pad, res))

    def fill(x0, y0, x1, y1, value):
        img[rows_cols(x0, y0, x1, y1)] = value

    fill(-w.wall, -w.wall, p.width + w.wall, p.height + w.wall, WALL)
    fill(0, 0, p.width, p.height, FREE)
    t = w.rack_outline
    for x0, y0, x1, y1 in p.racks:
        fill(x0, y0, x1, y1, WALL)
        if t:
            fill(x0 + t, y0 + t, x1 - t, y1 - t, UNKNOWN)
    if t and w.rack_gaps:
        rack_gaps(img, p, w, rng, rows_cols)

    # Noise only on wide free floor: outside the aisles, away from racks, walls and docks.
    free = img == FREE
    clearance = cv2.distanceTransform(np.pad(free, 1).astype(np.uint8), cv2.DIST_L2,
                                      cv2.DIST_MASK_PRECISE)[1:-1, 1:-1] * res        # (H, W) metres
    keep_out = np.zeros_like(free)
    for rect in p.aisle_rects:
        keep_out[rows_cols(*rect)] = True
    for _, dx, dy in p.docks:
        keep_out[rows_cols(dx - DOCK_CLEARANCE, dy - DOCK_CLEARANCE, dx + DOCK_CLEARANCE, dy + DOCK_CLEARANCE)] = True
    if w.unknown_patches:
        unknown_patches(img, clearance, keep_out, w, rng)
    if w.speckle:
        speckle(img, clearance >= SPECKLE_CLEARANCE, keep_out, w, rng)
    return img


def rack_gaps(img, p: Plan, w: Warehouse, rng, rows_cols) -> None:
    """Free gaps in each rack's outline: about `rack_gaps` of every side's length, 0.1-0.3 m each."""
    t = w.rack_outline
    for x0, y0, x1, y1 in p.racks:
        sides = [("x", x0, x1, y0, y0 + t), ("x", x0, x1, y1 - t, y1),     # bottom, top
                 ("y", y0, y1, x0, x0 + t), ("y", y0, y1, x1 - t, x1)]     # left, right
        for axis, a0, a1, b0, b1 in sides:
            n = int(rng.poisson(w.rack_gaps * (a1 - a0) / 0.2))
            lengths = rng.uniform(0.1, 0.3, n)
            starts = rng.uniform(a0 + t, np.maximum(a0 + t, a1 - t - lengths))   # not through a corner
            for s, g in zip(starts, lengths):
                rect = (s, b0, s + g, b1) if axis == "x" else (b0, s, b1, s + g)
                r, c = rows_cols(*rect)
                img[r, c][img[r, c] == WALL] = FREE


def spaced(candidates: np.ndarray, spacing_px: float, limit: int) -> list[int]:
    """The first `limit` of (N, 2) pixel positions that keep `spacing_px` from every one kept before."""
    kept, buckets = [], {}
    for i, (r, c) in enumerate(candidates):
        br, bc = int(r // spacing_px), int(c // spacing_px)
        near = (buckets.get((br + dr, bc + dc), ()) for dr in (-1, 0, 1) for dc in (-1, 0, 1))
        if any((r - kr) ** 2 + (c - kc) ** 2 < spacing_px ** 2 for bucket in near for kr, kc in bucket):
            continue
        buckets.setdefault((br, bc), []).append((r, c))
        kept.append(i)
        if len(kept) == limit:
            break
    return kept


def speckle(img, clear: np.ndarray, keep_out: np.ndarray, w: Warehouse, rng) -> None:
    """Isolated occupied or unknown pixels, `speckle` a square metre of eligible floor, 2 m apart."""
    eligible = np.flatnonzero(clear & ~keep_out & (img == FREE))
    count = int(round(w.speckle * len(eligible) * w.resolution ** 2))
    if not count:
        return
    picks = rng.choice(eligible, size=min(len(eligible), 4 * count), replace=False)
    picks = picks[spaced(np.stack(np.divmod(picks, img.shape[1]), 1), SPECKLE_SPACING / w.resolution, count)]
    img.ravel()[picks] = np.where(rng.random(len(picks)) < 0.5, WALL, UNKNOWN)


def unknown_patches(img, clearance: np.ndarray, keep_out: np.ndarray, w: Warehouse, rng) -> None:
    """`unknown_patches` elliptic blobs of unknown on wide free floor (open floor, wide cross-aisles)."""
    res = w.resolution
    radii = rng.uniform(0.15, 0.45, (w.unknown_patches, 2))                  # metres, half-axes
    eligible = np.flatnonzero((clearance >= radii.max() + PATCH_CLEARANCE) & ~keep_out)
    if not len(eligible):
        return
    picks = rng.choice(eligible, size=min(len(eligible), 20 * w.unknown_patches), replace=False)
    picks = picks[spaced(np.stack(np.divmod(picks, img.shape[1]), 1), 3 * PATCH_CLEARANCE / res, w.unknown_patches)]
    for flat, (ax, ay), angle in zip(picks, radii, rng.uniform(0, 180, len(picks))):
        r, c = divmod(int(flat), img.shape[1])
        cv2.ellipse(img, (c, r), (max(1, px(ax, res)), max(1, px(ay, res))), float(angle), 0, 360, UNKNOWN, -1)


# ---------------------------------------------------------------- the files

def num(v: float) -> str:
    """A coordinate as YAML writes it: millimetres at most, shortest repr."""
    v = round(v, 3)
    return str(v + 0.0)                      # + 0.0 turns -0.0 into 0.0


def files(w: Warehouse) -> dict[str, bytes]:
    """name -> bytes of the four files of the layout folder."""
    p = plan(w)
    img = draw(w, p)
    h, wd = img.shape
    pad = pad_of(w)
    ox, oy = origin_of(w)
    dx, dy = ox + pad, oy + pad              # floor frame -> map frame
    pgm = f"P5\n# CREATOR: {w.creator} {w.resolution:.3f} m/pix\n{wd} {h}\n255\n".encode() + img.tobytes()
    map_yaml = (f"image: map.pgm\nmode: trinary\nresolution: {w.resolution}\norigin: [{num(ox)}, {num(oy)}, 0.0]\n"
                f"negate: 0\noccupied_thresh: 0.65\nfree_thresh: {w.free_thresh}\n")
    lines = [f"# Pallet slots of {w.title}, metres in the map frame.", "tasks:"]
    lines += [f"  - {{id: {tid}, aisle: {aisle}, x: {num(x + dx)}, y: {num(y + dy)}}}" for tid, aisle, x, y in p.slots]
    lines += ["docks:"] + [f"  - {{id: {did}, x: {num(x + dx)}, y: {num(y + dy)}}}" for did, x, y in p.docks]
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
    return f"synth {out}: {describe(w, p, image_shape(w, p))}"
