"""Rack rows, their faces, the aisles between them and pallet slots along every face, from an occupancy map.

Pure: an `OccupancyMap` (core/mapio.py) and the `propose` settings in, a `Proposal` out (racks, faces,
aisles, slots, and what the reading was unsure of). stages/propose.py writes it as a tasks.yaml.

The method, in the frame of the rack rows (the map turned by the dominant direction, when it is not 0):
1. masks: `solid` is every pixel that is not free (unknown too), less specks (components under
   SPECK_M2), plus everything outside the region of interest; `body` is `solid` less clutter (under
   CLUTTER_M2: unknown blobs, pillars, boxes) and less the unknown that reaches the image's edge (the
   outside of the building); `marks` is the clutter and specks, the small marks uprights may be. A pillar
   in front of a face blocks its slots; a speck does not.
2. racks: core/rackshapes.py's one rule reads blocks, gapped outlines around a free or unknown inside, and
   rows of uprights alike as rack; of that, what runs MIN_RACK along the rows and lies between rack_depth's
   min and max across them is a rack row (a wall is thinner, an office block deeper). Rows are read 0.7-3.0
   m deep first, and the depth range, when not given, is inferred from them, as is the end margin. A face
   is the median edge of a row's pixels, so gapped outlines and legs do not move it.
3. faces: from each face, the free run across the rows to the next solid pixel, per pixel along the
   face; where it is between min_aisle_width and max_aisle_width the face opens onto an aisle.
4. aisles: faces whose corridors cover the same band across the rows are one aisle, also over a
   cross-aisle (a corridor gap along the rows of at most max_aisle_width), as a rack column's blocks.
5. slots: round((face - 2 end_margin) / slot_pitch) slots centred on each face, `standoff` from it.
Without a region of interest given, a corridor with rack faces on one side only is left out unless it is
like the aisles between racks (leave_out_outer); what was left out comes back in the Proposal, drawn.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from ..config import LayoutError, Propose
from .mapio import OccupancyMap
from .rackframe import MIN_RACK, Frame, dominant_angle, free_reach, turn
from .rackshapes import CLUTTER_M2, infer_depth, infer_end_margin, pitch_hint, rack_material, rack_rows

SPECK_M2 = 0.05         # square metres: smaller than this (speckle) does not even block an aisle; a pillar does
GAP_FILL = 0.3          # metres: an aisle interrupted along a face for less than this (a leg) goes on
MIN_FACE = 1.0          # metres: a piece of face shorter than this is a fragment, not a face
DEPTH_BOUNDS = (0.7, 3.0)   # metres: the widest range of rack depths read (rack_depth, given or inferred, within it)
OUTER_SLACK = 0.5       # metres: a corridor on a rack's outer side up to this wider than the widest aisle is an aisle
SLACK = 0.45            # metres past a face's median edge that legs and bumps may reach


@dataclass(frozen=True)
class Rack:
    name: str
    corners: np.ndarray      # (4, 2) metres, map frame: the rack row's rectangle
    depth: float             # metres across the row
    length: float            # metres along the row


@dataclass(frozen=True)
class Face:
    rack: str
    aisle: str
    ends: np.ndarray         # (2, 2) metres, map frame: the face's two ends
    width: float             # metres: the aisle's narrowest free width in front of it
    slots: int


@dataclass(frozen=True)
class Aisle:
    name: str
    faces: int
    slots: int
    width: float             # metres, the narrowest
    centre: tuple[float, float]


@dataclass(frozen=True)
class Proposal:
    racks: list[Rack]
    faces: list[Face]
    aisles: list[Aisle]
    slots: list[tuple[str, str, float, float]]     # (id, aisle, x, y), metres, map frame
    warnings: list[str]
    angle: float                                   # degrees: direction of the rack rows in the map frame
    inferred: dict = field(default_factory=dict)   # option -> (value, "inferred" or "given"), as the report prints them
    left_out: list = field(default_factory=list)   # (what, (4, 2) corners, metres, map frame): read and left out
    pitch_hint: tuple = (None, False)              # (metres, regular): the uprights' spacing, None when none seen


# ---------------------------------------------------------------- masks

def masks(omap: OccupancyMap, roi: list[float] | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(free, solid, body, marks), each (H, W) bool: free floor; what blocks an aisle (specks left out); what
    may be a rack (clutter and the outside left out too); the small marks that may be uprights (clutter and
    specks, the outside left out). See the module's step 1."""
    data, res = omap.data, omap.meta.resolution
    free = (data >= 0) & (data < 50)                  # trinary 0; scale mode's values below the middle
    unknown = data < 0
    labels, _ = ndimage.label(unknown)
    edge = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    outside = np.isin(labels, edge[edge > 0])
    solid = ~free
    labels, n = ndimage.label(solid, structure=np.ones((3, 3)))
    area = np.bincount(labels.ravel(), minlength=n + 1) * res ** 2            # square metres
    clutter = (area < CLUTTER_M2)[labels] & solid
    solid &= ~(area < SPECK_M2)[labels]
    if roi is not None:
        h, _ = data.shape
        ox, oy = omap.meta.origin[:2]
        c0, c1 = (roi[0] - ox) / res, (roi[2] - ox) / res
        r0, r1 = h - (roi[3] - oy) / res, h - (roi[1] - oy) / res
        rr, cc = np.ogrid[:data.shape[0], :data.shape[1]]
        inside = (cc + 0.5 >= c0) & (cc + 0.5 <= c1) & (rr + 0.5 >= r0) & (rr + 0.5 <= r1)
        solid |= ~inside
        outside |= ~inside
    return free & ~solid, solid, solid & ~outside & ~clutter, clutter & ~outside


# ---------------------------------------------------------------- racks and faces, rows along v (image down)

def face_pieces(reach: np.ndarray, v0: int, v1: int, res: float, cfg: Propose) -> list[tuple[int, int, float]]:
    """Pieces of one face that open onto an aisle: (v0, v1, narrowest width in metres) each, from the free
    reach in front of it per row (`reach`: (v1 - v0,) pixels)."""
    ok = (reach * res >= cfg.min_aisle_width) & (reach * res <= cfg.max_aisle_width)
    ok = ndimage.binary_closing(np.pad(ok, 1), np.ones(max(1, int(GAP_FILL / res))))[1:-1] | ok
    labels, _ = ndimage.label(ok)
    out = []
    for sl in ndimage.find_objects(labels):
        a, b = sl[0].start, sl[0].stop
        if (b - a) * res >= MIN_FACE:
            inside = reach[a:b][(reach[a:b] * res >= cfg.min_aisle_width)]
            out.append((v0 + a, v0 + b, float(np.percentile(inside, 5) * res)))
    return out


@dataclass
class _Piece:
    """A face piece in the frame of its orientation: u across the rows, v along them (pixels)."""
    orient: int              # 0: rows down the turned image, 1: rows along it (read transposed)
    rack: int
    face_u: float
    side: int                # -1: the aisle lies towards smaller u, +1: larger
    v0: int
    v1: int
    width: float             # metres, narrowest
    band: tuple[float, float] = (0.0, 0.0)   # the corridor across the rows, pixels
    aisle: int = -1


def read_faces(solid: np.ndarray, rows: list, res: float, cfg: Propose, orient: int):
    """Face pieces of one orientation's rack rows (arrays already transposed for orient 1), and notes on faces
    with too little free space in front of them."""
    left, right = free_reach(solid)
    slack = int(round(SLACK / res))
    pieces, notes = [], []
    w = solid.shape[1]
    for k, (v0, v1, ul, ur, _) in enumerate(rows):
        for side, u_face in ((-1, ul), (+1, ur)):
            col = int(round(u_face)) - 1 - slack if side < 0 else int(round(u_face)) + slack
            if not 0 <= col < w:
                continue
            reach = (left if side < 0 else right)[v0:v1, col]
            reach = np.where(reach > 0, reach + slack, 0)                 # (v1 - v0,) pixels
            found = face_pieces(reach, v0, v1, res, cfg)
            if not found:
                typical = float(np.median(reach)) * res
                if 0.2 < typical < cfg.min_aisle_width:
                    notes.append((orient, k, side, typical))
            for a, b, width in found:
                span = float(np.median(reach[a - v0:b - v0]))
                band = (u_face - span, u_face) if side < 0 else (u_face, u_face + span)
                pieces.append(_Piece(orient, k, u_face, side, a, b, width, band))
    return pieces, notes


def group_aisles(pieces: list[_Piece], res: float, cfg: Propose) -> int:
    """Give each piece its aisle (pieces whose corridors share a band, along a gap of at most
    max_aisle_width); returns the number of aisles."""
    parent = list(range(len(pieces)))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    gap = cfg.max_aisle_width / res
    for i, p in enumerate(pieces):
        for j in range(i):
            q = pieces[j]
            if p.orient != q.orient:
                continue
            inter = min(p.band[1], q.band[1]) - max(p.band[0], q.band[0])
            union = max(p.band[1], q.band[1]) - min(p.band[0], q.band[0])
            if inter > 0.5 * union and max(p.v0, q.v0) - min(p.v1, q.v1) <= gap:
                parent[root(i)] = root(j)
    roots = sorted({root(i) for i in range(len(pieces))})
    for i, p in enumerate(pieces):
        p.aisle = roots.index(root(i))
    return len(roots)


def slots_of(p: _Piece, res: float, cfg: Propose) -> np.ndarray:
    """(n, 2) slot points (u across, v along), pixels in the piece's orientation frame."""
    length = (p.v1 - p.v0) * res
    n = int(round((length - 2 * cfg.end_margin) / cfg.slot_pitch))
    if n < 1:
        return np.zeros((0, 2))
    mid = (p.v0 + p.v1) / 2
    along = mid + (np.arange(n) - (n - 1) / 2) * cfg.slot_pitch / res
    across = np.full(n, p.face_u + p.side * cfg.standoff / res)
    return np.stack([across, along], 1)


def to_turned(uv: np.ndarray, orient: int) -> np.ndarray:
    """Orientation frame (u across, v along) -> turned image (u column, v row)."""
    uv = np.asarray(uv, float).reshape(-1, 2)
    return uv if orient == 0 else uv[:, ::-1]


# ---------------------------------------------------------------- the proposal

def propose(omap: OccupancyMap, cfg: Propose, source: str = "the map", vehicle_width: float = 0.0) -> Proposal:
    """Racks, faces, aisles and slots of the map, with the options it inferred; a LayoutError naming `source`
    when it shows no racks."""
    res = omap.meta.resolution
    free, solid, body, marks = masks(omap, cfg.roi)
    if cfg.orientation == "auto":
        angle = dominant_angle(body, res)
        orients = (0, 1)
    else:
        angle, orients = float(cfg.orientation), (1,)   # rows along the given direction: along the turned x axis
    if abs(angle) < 0.25:
        angle, inverse = 0.0, np.array([[1.0, 0, 0], [0, 1.0, 0]])
    else:
        (solid, body, marks), inverse = turn([solid, body, marks], angle, [1, 0, 0])
    frame = Frame(inverse, omap.data.shape[0], res, tuple(omap.meta.origin[:2]))

    views = []                                       # per orientation: (orient, solid with the racks, rows, uprights)
    for o in orients:
        s, b, m = (solid, body, marks) if o == 0 else (solid.T, body.T, marks.T)
        material, ups = rack_material(b, m, res, (cfg.rack_depth or DEPTH_BOUNDS)[1], cfg.min_aisle_width,
                                      vehicle_width)
        views.append((o, s | material, rack_rows(material, res, tuple(cfg.rack_depth or DEPTH_BOUNDS)), ups))
    cfg, inferred = resolve(cfg, [r for v in views for r in v[2]], res)
    lo, hi = cfg.rack_depth
    racks, pieces, notes, dropped = [], [], [], []
    for o, s, rows, _ in views:
        kept = [r for r in rows if lo <= (r[3] - r[2]) * res <= hi]
        dropped += [(o, r) for r in rows if not lo <= (r[3] - r[2]) * res <= hi]
        p, n = read_faces(s, kept, res, cfg, o)
        for x in p:                                  # rack indices over both orientations
            x.rack += len(racks)
        notes += [(o, k + len(racks), sd, t) for o, k, sd, t in n]
        racks += [(o, *x) for x in kept]
        pieces += p
    if not racks:
        raise LayoutError(nothing_read(source, views, res, cfg))
    if not pieces:
        raise LayoutError(
            f"{source}: found {len(racks)} rack rows but no face that opens onto an aisle; expected free space "
            f"{cfg.min_aisle_width}-{cfg.max_aisle_width} m wide (--min-aisle-width, --max-aisle-width) "
            f"in front of at least one rack face, over at least {MIN_FACE} m")
    left_out = [(f"a row {(r[3] - r[2]) * res:.2f} m deep, outside the rack depth {lo}-{hi} m",
                 frame.to_map(to_turned([(r[2], r[0]), (r[3], r[0]), (r[3], r[1]), (r[2], r[1])], o)))
                for o, r in dropped]
    if inferred.get("roi", ("", ""))[1] == "inferred":
        pieces, outer = leave_out_outer(pieces, racks, res, cfg)
        left_out += [(what, frame.to_map(to_turned(c, o))) for what, c, o in outer]
    p = assemble(racks, pieces, notes, frame, angle, res, cfg, vehicle_width)
    major = int(np.argmax([sum(r[2] - r[1] for r in racks if r[0] == o) for o in (0, 1)]))
    spacing = np.concatenate([v[3].spacings for v in views if v[0] == major] or [np.zeros(0)])
    roi = p.slots and [float(f) for f in region_of(p)]
    if roi and inferred["roi"][1] == "inferred":
        inferred["roi"] = (" ".join(f"{v:.2f}" for v in roi), "inferred")
    return dataclasses.replace(p, inferred=inferred, left_out=left_out, pitch_hint=pitch_hint(spacing, res))


def resolve(cfg: Propose, rows: list, res: float) -> tuple[Propose, dict]:
    """The settings with rack_depth and end_margin filled in where they are null, from the rows read with the
    widest depth range; and option -> (value text, "inferred" or "given") for the report."""
    depth = cfg.rack_depth or list(infer_depth(rows, res, DEPTH_BOUNDS))
    fitting = [r for r in rows if depth[0] <= (r[3] - r[2]) * res <= depth[1]]
    margin = cfg.end_margin if cfg.end_margin is not None else infer_end_margin(fitting, res, cfg.slot_pitch)
    how = {True: "given", False: "inferred"}
    inferred = {"pitch": (f"{cfg.slot_pitch}", "given"),
                "end-margin": (f"{margin}", how[cfg.end_margin is not None]),
                "rack-depth": (f"{depth[0]} {depth[1]}", how[cfg.rack_depth is not None]),
                "roi": (" ".join(f"{v}" for v in cfg.roi) if cfg.roi else "the whole map", how[cfg.roi is not None])}
    return dataclasses.replace(cfg, rack_depth=list(depth), end_margin=margin), inferred


def leave_out_outer(pieces: list[_Piece], racks: list, res: float, cfg: Propose):
    """The pieces kept, and (what, (4, 2) turned corners, orient) of those left out. A corridor with rack faces
    on one side only (a wall, clutter or open floor on the other) is an aisle only when it is like the aisles
    between racks: no more than OUTER_SLACK wider than the widest of them, along at least half of its racks'
    faces, and clear (its narrowest at least half its typical width); else it is floor beside the racks."""
    n = group_aisles(pieces, res, cfg)
    of = [[p for p in pieces if p.aisle == a] for a in range(n)]
    span = [float(np.median([p.band[1] - p.band[0] for p in ps])) * res for ps in of]
    both = [w for w, ps in zip(span, of) if len({p.side for p in ps}) == 2]
    if not both:
        return pieces, []
    widest, why = max(both), {}
    for a, ps in enumerate(of):
        face = sum(racks[k][2] - racks[k][1] for k in {p.rack for p in ps})              # pixels along the racks
        if len({p.side for p in ps}) == 2:
            continue
        if span[a] > widest + OUTER_SLACK:
            why[a] = f"wider than the widest aisle between racks ({widest:.2f} m)"
        elif sum(p.v1 - p.v0 for p in ps) < 0.5 * face:
            why[a] = "along less than half of its rack's face"
        elif min(p.width for p in ps) < 0.5 * span[a]:
            why[a] = f"narrowed to {min(p.width for p in ps):.2f} m by what stands in it"
    outer = [(f"a corridor {span[p.aisle]:.2f} m wide on one side of a rack, {why[p.aisle]}",
              to_turned([(p.band[0], p.v0), (p.band[1], p.v0), (p.band[1], p.v1), (p.band[0], p.v1)], p.orient),
              p.orient) for p in pieces if p.aisle in why]
    return [p for p in pieces if p.aisle not in why], outer


def region_of(p: Proposal) -> tuple[float, float, float, float]:
    """[x_min, y_min, x_max, y_max] metres, map frame, to 0.1 m outwards: what the racks that hold a face and
    the slots span (printed as the inferred --roi; given back, every corridor inside it is read)."""
    used = {f.rack for f in p.faces}
    pts = np.concatenate([r.corners for r in p.racks if r.name in used] + [np.array([s[2:] for s in p.slots])])
    return (*np.floor(pts.min(0) * 10) / 10, *np.ceil(pts.max(0) * 10) / 10)


def nothing_read(source: str, views: list, res: float, cfg: Propose) -> str:
    """The one message of a map that shows no rack row: what it saw and which option would change that."""
    lo, hi = cfg.rack_depth
    rows = [(r[3] - r[2]) * res for v in views for r in v[2]]
    long = [(r[3] - r[2]) * res for o, s, _, _ in views for r in rack_rows(s, res, (0.0, 1e9))]
    uprights = sum(len(v[3].rows) for v in views)
    depths = ", ".join(f"{d:.2f}" for d in sorted(set(np.round(rows or long, 2)))[:6]) or "none"
    return (f"{source}: found no rack rows; saw {len(long)} blocks or closed outlines at least {MIN_RACK} m long "
            f"and {uprights} rows of uprights, of depths (m) {depths}; expected rows {lo}-{hi} m deep "
            f"(--rack-depth MIN MAX changes that) with aisles {cfg.min_aisle_width}-{cfg.max_aisle_width} m wide "
            f"between them (--min-aisle-width, --max-aisle-width; --roi limits the search to the racks)")


def assemble(racks, pieces, notes, frame: Frame, angle: float, res: float, cfg: Propose,
             vehicle_width: float) -> Proposal:
    """Name racks and aisles in reading order and lay the slots; see propose."""
    n_aisles = group_aisles(pieces, res, cfg)
    length = np.zeros(2)
    for p in pieces:
        length[p.orient] += p.v1 - p.v0
    major = int(length.argmax())                                  # the rows' dominant orientation reads first

    def centre(a):
        ps = [p for p in pieces if p.aisle == a]
        return (ps[0].orient != major, np.mean([sum(p.band) / 2 for p in ps]), min(p.v0 for p in ps))

    order = sorted(range(n_aisles), key=centre)
    rack_order = sorted(range(len(racks)), key=lambda k: (racks[k][0] != major, (racks[k][3] + racks[k][4]) / 2, racks[k][1]))
    rack_name = {k: f"R{i + 1}" for i, k in enumerate(rack_order)}
    aisle_name = {a: f"A{i + 1}" for i, a in enumerate(order)}
    warnings = []

    out_racks = []
    for k in rack_order:
        o, v0, v1, ul, ur, bend = racks[k]
        corners = frame.to_map(to_turned([(ul, v0), (ur, v0), (ur, v1), (ul, v1)], o))
        out_racks.append(Rack(rack_name[k], corners, (ur - ul) * res, (v1 - v0) * res))
        if bend * res > 0.25 * max((ur - ul) * res, 0.5):
            warnings.append(f"rack {rack_name[k]} bends: its edges move {2 * bend * res:.2f} m along its "
                            f"{(v1 - v0) * res:.1f} m; its faces are the median edges")
    for o, k, side, typical in notes:
        warnings.append(f"rack {rack_name[k]}'s {'first' if side < 0 else 'second'} face has {typical:.2f} m of "
                        f"free space in front of it, narrower than min_aisle_width {cfg.min_aisle_width} m: no aisle")

    faces, slots = [], []
    for a in order:
        name = aisle_name[a]
        for p in sorted((p for p in pieces if p.aisle == a), key=lambda p: (p.face_u, p.v0)):
            pts = slots_of(p, res, cfg)
            ends = frame.to_map(to_turned([(p.face_u, p.v0), (p.face_u, p.v1)], p.orient))
            faces.append(Face(rack_name[p.rack], name, ends, p.width, len(pts)))
            if not len(pts):
                warnings.append(f"rack {rack_name[p.rack]}: a face of {(p.v1 - p.v0) * res:.2f} m onto {name} is "
                                f"too short for a slot of {cfg.slot_pitch} m (end_margin {cfg.end_margin} m)")
            for x, y in frame.to_map(to_turned(pts, p.orient)):
                slots.append((name, float(x), float(y)))
    digits = max(3, len(str(len(slots))))
    slots = [(f"T{i + 1:0{digits}d}", a, x, y) for i, (a, x, y) in enumerate(slots)]

    aisles = []
    for a in order:
        name = aisle_name[a]
        fs = [f for f in faces if f.aisle == name]
        pts = np.array([(x, y) for _, s, x, y in slots if s == name]).reshape(-1, 2)
        width = min(f.width for f in fs)
        centre_xy = tuple(pts.mean(0)) if len(pts) else tuple(np.concatenate([f.ends for f in fs]).mean(0))
        aisles.append(Aisle(name, len(fs), len(pts), width, (float(centre_xy[0]), float(centre_xy[1]))))
        if width < vehicle_width:
            warnings.append(f"aisle {name} is {width:.2f} m wide at its narrowest, narrower than the vehicle "
                            f"({vehicle_width:.2f} m, 2 x vehicle_radius)")
        if not len(pts):
            warnings.append(f"aisle {name} has no slot: its faces are too short")
    return Proposal(out_racks, faces, aisles, slots, warnings, angle)
