"""The geometry of a synthetic floor (pipeline/synth), in metres in the floor frame, and its pixels: the
plan of racks, aisles, slots and docks a Warehouse asks for, checked; the gray levels and clearances the image
(draw.py) keeps."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..config import LayoutError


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
    """fraction of each rack outline left free, in gaps of 0.1-0.3 m (needs --rack-outline, or --racks-drawn outline)"""
    racks_drawn: str = "default"
    """how racks are drawn: default (solid, or with --rack-outline an outline around unknown), solid, outline (an
    outline --rack-outline thick, 0.1 m if 0, around an interior that reads as free), uprights (only the uprights,
    --rack-outline square, at every bay boundary of each rack row's faces and back line)"""
    speckle: float = 0.0
    """isolated occupied/unknown pixels per square metre of free floor outside the aisles, 2 m apart at least"""
    unknown_patches: int = 0
    """unknown blobs (0.3-0.9 m) on wide free floor"""
    docks: int = 1
    """drop-off points along the front cross-aisle"""
    empty_faces: float = 0.0
    """share of rack faces left without slots (each aisle keeps one face with slots at least)"""
    closed_ends: float = 0.0
    """share of aisle segments closed by a wall across one end, a dead end"""
    clutter: float = 0.0
    """free-standing boxes (0.4-2.5 m a side) per 100 square metres of free floor outside the aisles and
    docks, each with a passage for the vehicle all round"""
    partitions: int = 0
    """walls on the open floor band (--open-floor), each along or across it with one doorway: rooms beside the racks"""
    rotate: int = 0
    """quarter turns of the whole floor, counter-clockwise (1 or 3: the aisles run along x)"""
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
    # Text of the files (the paper preset keeps the creator of the files it reproduces byte for byte)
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


FREE, WALL, UNKNOWN = 254, 0, 205            # map_saver's gray levels
SPECKLE_CLEARANCE = 1.2                      # metres from any non-free pixel a speckle keeps
SPECKLE_SPACING = 2.0                        # metres between two speckles (never two across a passage)
PATCH_CLEARANCE = 2.0                        # metres an unknown patch keeps from anything not free, beyond its radius
DOCK_CLEARANCE = 1.5                         # metres around a dock kept free of noise
END_WALL = 0.3                               # metres: the thickness of the wall that closes an aisle's end
PARTITION = 0.2                              # metres: the thickness of a partition wall on the open floor
DOORWAY_MAX = 3.0                            # metres: the widest doorway in a partition
RACKS_DRAWN = ("default", "solid", "outline", "uprights")   # --racks-drawn's values
OUTLINE = 0.1                                # metres: the outline or upright of --racks-drawn outline/uprights by default
CLUTTER_SIDES = (0.4, 2.5)                   # metres: the shortest and longest side of a box of clutter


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
    walls: list = field(default_factory=list)   # (x0, y0, x1, y1) of the walls inside: aisle ends, partitions


def passage(w: Warehouse, slack: float) -> float:
    """Metres a free gap needs for the vehicle: its inflation on both sides, two planning cells (so the grid
    keeps drivable cells there), and `slack` metres for the pixels and cells that round it."""
    return 2 * w.vehicle_radius + 2 * w.cell_size + slack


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
    need(w.rotate in (0, 1, 2, 3), f"--rotate is {w.rotate}; expected 0, 1, 2 or 3 quarter turns")
    for key in ("empty_faces", "closed_ends"):
        need(0 <= getattr(w, key) <= 1, f"--{key.replace('_', '-')} is {getattr(w, key)}; expected a share in [0, 1]")
    need(w.clutter >= 0, f"--clutter is {w.clutter}; expected at least 0 boxes per 100 square metres")
    need(w.partitions >= 0, f"--partitions is {w.partitions}; expected at least 0")
    need(w.partitions == 0 or w.open_floor > 0, f"--partitions is {w.partitions} with no open floor; expected "
                                                f"--open-floor > 0 (the partitions stand on it)")
    need(0 <= w.rack_gaps < 0.5, f"--rack-gaps is {w.rack_gaps}; expected a fraction in [0, 0.5)")
    need(w.racks_drawn in RACKS_DRAWN, f"--racks-drawn is {w.racks_drawn!r}; expected one of {', '.join(RACKS_DRAWN)}")
    need(w.rack_gaps == 0 or w.rack_outline > 0 or w.racks_drawn == "outline",
         f"--rack-gaps is {w.rack_gaps} with solid racks; expected --rack-outline > 0 (gaps are in the outline)")
    need(w.cell_size >= w.resolution, f"--cell-size {w.cell_size} m is finer than a pixel ({w.resolution} m); "
                                      f"expected at least --resolution")
    need(2 * outline_of(w) < w.rack_depth, f"--rack-outline {w.rack_outline} m leaves no rack interior; "
                                            f"expected less than half --rack-depth {w.rack_depth} m")
    need(w.slot_inset < w.rack_depth, f"slot inset {w.slot_inset} m lies beyond the rack; expected less than "
                                      f"--rack-depth {w.rack_depth} m")
    # Two drivable cells across every aisle, so the slots of its two faces snap to distinct cells:
    # a cell's centre must clear both faces by the vehicle radius, and pixels round the faces.
    narrowest = passage(w, 2 * w.resolution)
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
    for a, ((x0, x1), faces) in enumerate(zip(aisles_x, slotted_faces(w))):
        for sx in [(x0 - w.slot_inset, x1 + w.slot_inset)[f] for f in faces]:   # left face, right face
            for (y0, _), k in zip(spans, per_block):
                for j in range(k):
                    slots.append((f"T{len(slots) + 1:0{digits}d}", f"A{a + 1}", sx, y0 + (j + 0.5) * w.slot_pitch))
    docks = [(f"D{i + 1}", width * (i + 0.5) / w.docks, w.cross_width / 2) for i in range(w.docks)]
    walls = end_walls(w, aisle_rects) + partition_walls(w, racks_right, width, height)
    return Plan(width, height, racks, aisle_rects, slots, docks, walls)


def slotted_faces(w: Warehouse) -> list[tuple[int, ...]]:
    """Per aisle, the faces that hold slots (0 left, 1 right): both, unless empty_faces drops some (seeded;
    never both of one aisle)."""
    if not w.empty_faces:
        return [(0, 1)] * w.aisles
    rng = np.random.default_rng([w.seed, 2])
    out = []
    for keep in rng.random((w.aisles, 2)) >= w.empty_faces:
        out.append(tuple(int(f) for f in np.flatnonzero(keep)) or (int(rng.integers(2)),))
    return out


def end_walls(w: Warehouse, aisle_rects: list) -> list:
    """A wall END_WALL thick across one end of `closed_ends` of the aisle segments (seeded), just outside
    the rack block, so the segment's slots stay where they were and the cross-aisle stays open."""
    if not w.closed_ends:
        return []
    rng = np.random.default_rng([w.seed, 3])
    walls = []
    for (x0, y0, x1, y1), closed, top in zip(aisle_rects, rng.random(len(aisle_rects)) < w.closed_ends,
                                             rng.random(len(aisle_rects)) < 0.5):
        if closed:
            walls.append((x0, y1, x1, y1 + END_WALL) if top else (x0, y0 - END_WALL, x1, y0))
    return walls


def outline_of(w: Warehouse) -> float:
    """Metres: the rack outline's thickness (or the upright's side) the Warehouse draws; 0 for solid racks."""
    if w.racks_drawn in ("outline", "uprights"):
        return w.rack_outline or OUTLINE
    return w.rack_outline if w.racks_drawn == "default" else 0.0


def pad_of(w: Warehouse) -> float:
    """Metres from the image's edge to the floor: the unknown border and the wall."""
    return w.unknown_border + w.wall


def origin_of(w: Warehouse) -> tuple[float, float]:
    pad = pad_of(w)
    return (-pad, -pad) if w.origin is None else (float(w.origin[0]), float(w.origin[1]))


def px(metres: float, resolution: float) -> int:
    return int(round(metres / resolution))


def partition_walls(w: Warehouse, x0: float, x1: float, height: float) -> list:
    """`partitions` walls PARTITION thick on the open floor band x0..x1 (seeded), each with one doorway wide
    enough for the vehicle: along the band (from above the front cross-aisle to the back wall, so the rooms
    open onto the front cross-aisle and the docks stay clear) or across it (between the cross-aisles). Each
    wall is two rectangles, the doorway between them."""
    if not w.partitions:
        return []
    rng = np.random.default_rng([w.seed, 5])
    gap = passage(w, 0.3)
    margin = gap + PARTITION                         # metres kept free beside the band's edges and the cross-aisles
    walls, placed = [], {"along": [], "across": []}      # where each kind stands (x or y), to keep them apart

    def apart(kind: str, at: float) -> bool:
        # two parallel walls closer than a passage would seal the strip between their offset doorways
        return all(abs(at - other) >= margin + PARTITION for other in placed[kind])

    for _ in range(w.partitions):
        door = float(rng.uniform(gap, max(gap, DOORWAY_MAX)))
        if rng.random() < 0.5 and x1 - x0 > 2 * margin:             # along the band, at a random x
            x = float(rng.uniform(x0 + margin, x1 - margin - PARTITION))
            lo, hi = w.cross_width + margin, height
            if hi - lo <= door + 1.0 or not apart("along", x):
                continue
            d = float(rng.uniform(lo, hi - door))
            walls += [(x, lo, x + PARTITION, d), (x, d + door, x + PARTITION, hi)]
            placed["along"].append(x)
        else:                                                        # across the band, at a random y
            lo, hi = w.cross_width + margin, height - w.cross_width - margin
            if hi - lo <= PARTITION or x1 - x0 <= door + 1.0:
                continue
            y = float(rng.uniform(lo, hi - PARTITION))
            if not apart("across", y):
                continue
            d = float(rng.uniform(x0, x1 - door))
            walls += [(x0, y, d, y + PARTITION), (d + door, y, x1, y + PARTITION)]
            placed["across"].append(y)
    return [r for r in walls if r[2] - r[0] > 1e-6 and r[3] - r[1] > 1e-6]


def image_shape(w: Warehouse, p: Plan, turned: bool = False) -> tuple[int, int]:
    """(H, W) pixels of the image: the floor, the wall and the unknown border (`turned`: after `rotate`)."""
    pad = pad_of(w)
    shape = px(p.height + 2 * pad, w.resolution), px(p.width + 2 * pad, w.resolution)
    return shape[::-1] if turned and w.rotate % 2 else shape


def turn(w: Warehouse, p: Plan, x: float, y: float) -> tuple[float, float]:
    """A floor-frame point in metres -> metres from the lower-left corner of the image turned by `rotate`."""
    h, wd = (n * w.resolution for n in image_shape(w, p))
    x, y = x + pad_of(w), y + pad_of(w)                       # from the unturned image's lower-left corner
    for _ in range(w.rotate):                                  # a quarter turn counter-clockwise
        x, y, h, wd = h - y, x, wd, h
    return x, y


