"""Rack rows, their faces, the aisles between them and pallet slots along every face, from an occupancy map.

Pure: an `OccupancyMap` (core/mapio.py) and the `propose` settings in, a `Proposal` out (racks, faces,
aisles, slots, and what the reading was unsure of). stages/propose.py writes it as a tasks.yaml.

The method, in the frame of the rack rows (the map turned by the dominant direction, when it is not 0):
1. masks: `solid` is every pixel that is not free (unknown too), less specks (components under
   SPECK_M2), plus everything outside the region of interest; `body` is `solid` less clutter (under
   CLUTTER_M2: unknown blobs, pillars, boxes) and less the unknown that reaches the image's edge (the
   outside of the building). A pillar in front of a face blocks its slots; a speck does not.
2. racks: an opening of `body` with a line as long as MIN_RACK keeps what runs along the rows; of that,
   the runs across the rows between rack_depth's min and max are rack rows (a wall is thinner, an office
   block deeper). A face is the median edge of a row's pixels, so gapped outlines and legs do not move it.
3. faces: from each face, the free run across the rows to the next solid pixel, per pixel along the
   face; where it is between min_aisle_width and max_aisle_width the face opens onto an aisle.
4. aisles: faces whose corridors cover the same band across the rows are one aisle, also over a
   cross-aisle (a corridor gap along the rows of at most max_aisle_width), as a rack column's blocks.
5. slots: round((face - 2 end_margin) / slot_pitch) slots centred on each face, `standoff` from it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from ..config import LayoutError, Propose
from .mapio import OccupancyMap

CLUTTER_M2 = 1.0        # square metres: an obstacle smaller than this (a pillar, a box) is no rack
SPECK_M2 = 0.05         # square metres: smaller than this (speckle) does not even block an aisle; a pillar does
MIN_RACK = 2.0          # metres: a rack row is at least this long along its row
GAP_FILL = 0.3          # metres: an aisle interrupted along a face for less than this (a leg) goes on
MIN_FACE = 1.0          # metres: a piece of face shorter than this is a fragment, not a face
OUTLINE_GAP = 0.4       # metres: a gap along a rack's outline up to this is bridged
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


# ---------------------------------------------------------------- the frame of the rack rows

@dataclass(frozen=True)
class Frame:
    """Pixel (u, v) of the turned image -> map frame metres. u: column, v: row (down), edges at integers."""
    inverse: np.ndarray      # (2, 3) affine: turned pixel -> original pixel
    height: int              # rows of the original image
    resolution: float
    origin: tuple[float, float]

    def to_map(self, uv: np.ndarray) -> np.ndarray:
        uv = np.asarray(uv, float).reshape(-1, 2)
        orig = uv @ self.inverse[:, :2].T + self.inverse[:, 2]            # (N, 2) original pixels
        return np.stack([self.origin[0] + orig[:, 0] * self.resolution,
                         self.origin[1] + (self.height - orig[:, 1]) * self.resolution], 1)


def dominant_angle(body: np.ndarray, res: float) -> float:
    """Degrees in [-45, 45): the direction of the rack rows and walls, modulo 90. Each outline of `body`
    of at least MIN_RACK gets the angle of its least-area rectangle (cv2.minAreaRect: exact on a
    staircase edge, where gradients are not), weighted by its perimeter; the answer is the peak of their
    histogram in half-degree bins, refined by the weighted mean within a degree of it."""
    contours, _ = cv2.findContours(body.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    angles, weights = [], []
    for c in contours:
        length = cv2.arcLength(c, True) * res
        if length >= 2 * MIN_RACK:
            # cv2's angle is in image coordinates (rows down): the map frame's is its negative
            angles.append(-cv2.minAreaRect(c)[2] % 90.0)
            weights.append(length)
    if not angles:
        return 0.0
    a, w = np.array(angles), np.array(weights)
    hist = np.bincount(np.minimum((a / 0.5).astype(int), 179), weights=w, minlength=180)
    hist = hist + np.roll(hist, 1) + np.roll(hist, -1)                   # a peak that straddles two bins
    peak = (hist.argmax() + 0.5) * 0.5
    d = (a - peak + 45.0) % 90.0 - 45.0                                  # signed, around the peak
    near = np.abs(d) <= 1.0
    angle = peak + float(np.average(d[near], weights=w[near]))
    return float((angle + 45.0) % 90.0 - 45.0)


def turn(arrays: list[np.ndarray], angle: float, fill: list[int]) -> tuple[list[np.ndarray], np.ndarray]:
    """The arrays turned so that `angle` (map frame degrees) lies along the image's x axis, on a canvas
    that holds all of them; and the inverse affine (turned pixel -> original pixel)."""
    h, w = arrays[0].shape
    m = cv2.getRotationMatrix2D((w / 2, h / 2), -angle, 1.0)             # cv2: positive is anticlockwise on screen
    cos, sin = abs(m[0, 0]), abs(m[0, 1])
    nw, nh = int(math.ceil(h * sin + w * cos)), int(math.ceil(h * cos + w * sin))
    m[0, 2] += nw / 2 - w / 2
    m[1, 2] += nh / 2 - h / 2
    out = [cv2.warpAffine(a.astype(np.uint8), m, (nw, nh), flags=cv2.INTER_NEAREST, borderValue=v).astype(bool)
           for a, v in zip(arrays, fill)]
    return out, cv2.invertAffineTransform(m)


# ---------------------------------------------------------------- masks

def masks(omap: OccupancyMap, roi: list[float] | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(free, solid, body), each (H, W) bool: free floor; what blocks an aisle (specks left out); what may
    be a rack (clutter and the outside left out too). See the module's step 1."""
    data, res = omap.data, omap.meta.resolution
    free = (data >= 0) & (data < 50)                  # trinary 0; scale mode's values below the middle
    unknown = data < 0
    labels, _ = ndimage.label(unknown)
    edge = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    outside = np.isin(labels, edge[edge > 0])
    solid = ~free
    labels, n = ndimage.label(solid, structure=np.ones((3, 3)))
    area = np.bincount(labels.ravel(), minlength=n + 1) * res ** 2            # square metres
    solid &= ~(area < SPECK_M2)[labels]
    clutter = (area < CLUTTER_M2)[labels]
    if roi is not None:
        h, _ = data.shape
        ox, oy = omap.meta.origin[:2]
        c0, c1 = (roi[0] - ox) / res, (roi[2] - ox) / res
        r0, r1 = h - (roi[3] - oy) / res, h - (roi[1] - oy) / res
        rr, cc = np.ogrid[:data.shape[0], :data.shape[1]]
        inside = (cc + 0.5 >= c0) & (cc + 0.5 <= c1) & (rr + 0.5 >= r0) & (rr + 0.5 <= r1)
        solid |= ~inside
        outside |= ~inside
    return free & ~solid, solid, solid & ~outside & ~clutter


# ---------------------------------------------------------------- racks and faces, rows along v (image down)

def runs(mask: np.ndarray) -> np.ndarray:
    """(H, W) int: the length of the run of True, along each row, that every True pixel lies in."""
    h, w = mask.shape
    padded = np.zeros((h, w + 2), np.int8)
    padded[:, 1:-1] = mask
    d = np.diff(padded, axis=1)
    starts, ends = np.nonzero(d == 1), np.nonzero(d == -1)          # row-major order: paired one to one
    out = np.zeros((h, w), np.int32)
    lengths = ends[1] - starts[1]
    idx = np.repeat(np.arange(len(lengths)), lengths)
    cols = np.arange(lengths.sum()) - np.repeat(np.cumsum(lengths) - lengths, lengths) + np.repeat(starts[1], lengths)
    out[np.repeat(starts[0], lengths), cols] = lengths[idx]
    return out


def free_reach(solid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(left, right), each (H, W) int: free pixels from each pixel to the nearest solid one (or the edge)
    leftwards and rightwards, the pixel itself counted."""
    h, w = solid.shape
    cols = np.broadcast_to(np.arange(w), (h, w))
    last = np.maximum.accumulate(np.where(solid, cols, -1), axis=1)
    nxt = np.minimum.accumulate(np.where(solid, cols, w)[:, ::-1], axis=1)[:, ::-1]
    return cols - last, nxt - cols


def morph(mask: np.ndarray, op: int, kernel: np.ndarray) -> np.ndarray:
    """cv2's morphology with nothing beyond the image's edge (its default keeps what touches the edge)."""
    return cv2.morphologyEx(mask.astype(np.uint8), op, kernel, borderType=cv2.BORDER_CONSTANT,
                            borderValue=0).astype(bool)


def rack_rows(body: np.ndarray, res: float, cfg: Propose) -> list[tuple[int, int, float, float, float]]:
    """Rack rows running down the image: (v0, v1, left face u, right face u, bend in pixels) each."""
    along = max(3, int(round(MIN_RACK / res)))
    bridge = np.ones((max(3, int(round(OUTLINE_GAP / res)) | 1), 1), np.uint8)
    line = np.ones((along, 1), np.uint8)
    closed = morph(body, cv2.MORPH_CLOSE, bridge)                                    # gaps in an outline, along it
    tall = morph(closed, cv2.MORPH_OPEN, line)
    width = runs(tall)
    lo, hi = cfg.rack_depth[0] / res, cfg.rack_depth[1] / res
    rack = tall & (width >= lo) & (width <= hi)
    rack = morph(rack, cv2.MORPH_OPEN, line)
    labels, n = ndimage.label(rack)
    out = []
    for k, sl in enumerate(ndimage.find_objects(labels)):
        sub = labels[sl] == k + 1
        rows = np.nonzero(sub.any(1))[0]
        left = sub[rows].argmax(1) + sl[1].start                           # first pixel of each row
        right = sl[1].start + sub.shape[1] - sub[rows][:, ::-1].argmax(1)  # one past the last
        bend = float(np.percentile(left + right, 90) - np.percentile(left + right, 10)) / 2
        out.append((sl[0].start + int(rows[0]), sl[0].start + int(rows[-1]) + 1,
                    float(np.median(left)), float(np.median(right)), bend))
    return out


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


def read_orientation(solid: np.ndarray, body: np.ndarray, res: float, cfg: Propose, orient: int):
    """Racks and face pieces of one orientation (arrays already transposed for orient 1)."""
    racks = rack_rows(body, res, cfg)
    left, right = free_reach(solid)
    slack = int(round(SLACK / res))
    pieces, notes = [], []
    w = solid.shape[1]
    for k, (v0, v1, ul, ur, _) in enumerate(racks):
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
    return racks, pieces, notes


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
    """Racks, faces, aisles and slots of the map; a LayoutError naming `source` when it shows no racks."""
    res = omap.meta.resolution
    free, solid, body = masks(omap, cfg.roi)
    if cfg.orientation == "auto":
        angle = dominant_angle(body, res)
        orients = (0, 1)
    else:
        angle, orients = float(cfg.orientation), (1,)   # rows along the given direction: along the turned x axis
    if abs(angle) < 0.25:
        angle, inverse = 0.0, np.array([[1.0, 0, 0], [0, 1.0, 0]])
    else:
        (solid, body), inverse = turn([solid, body], angle, [1, 0])
    frame = Frame(inverse, omap.data.shape[0], res, tuple(omap.meta.origin[:2]))

    racks, pieces, notes = [], [], []
    for o in orients:
        r, p, n = read_orientation(solid if o == 0 else solid.T, body if o == 0 else body.T, res, cfg, o)
        for x in p:                                  # rack indices over both orientations
            x.rack += len(racks)
        notes += [(o, k + len(racks), s, t) for o, k, s, t in n]
        racks += [(o, *x) for x in r]
        pieces += p
    if not racks:
        raise LayoutError(
            f"{source}: found no rack rows; expected rows of occupied rectangles {cfg.rack_depth[0]}-"
            f"{cfg.rack_depth[1]} m deep (propose.rack_depth) and at least {MIN_RACK} m long, with aisles between "
            f"them (an open floor or a maze of walls is not read as racks; propose.roi limits the search)")
    if not pieces:
        raise LayoutError(
            f"{source}: found {len(racks)} rack rows but no face that opens onto an aisle; expected free space "
            f"{cfg.min_aisle_width}-{cfg.max_aisle_width} m wide (propose.min_aisle_width, max_aisle_width) "
            f"in front of at least one rack face, over at least {MIN_FACE} m")
    return assemble(racks, pieces, notes, frame, angle, res, cfg, vehicle_width)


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
