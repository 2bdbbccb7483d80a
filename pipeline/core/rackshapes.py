"""What a rack is on a map, as a vehicle meets it (core/racks.py's step 2), and what the rack rows tell of the
options a user would otherwise type. Pure: masks in the frame of one orientation of the rows (rows run down
the image, v; u across them), pixels; metres only where the settings give them.

A map draws a rack one of three ways, and one rule reads all three as the same rack rows:
- a solid block (what a vehicle cannot enter, after the inflation ingest applies): kept as it is;
- an outline, gapped where the beams were not seen, around an inside that reads as free or unknown: the gaps
  are closed (along the rows up to the vehicle's width, a gap it cannot pass through; across them up to
  the vehicle's width or END_GAP, since a longer line would join a rack's short end to a wall beside it), then every hole of
  the closed mask no wider across the rows than the deepest rack is filled;
- uprights only: small marks (under CLUTTER_M2) at one u, along v at most MAX_BAY apart, MIN_UPRIGHTS or more,
  are a row of uprights; a row is joined across to the next row, wall or block when the free space between
  is narrower than min_aisle_width (too narrow to be an aisle, so the inside of a rack).
What is left is rack_rows' to read: a rack row runs at least MIN_RACK along v and is rack_depth deep across.

Inferred, each still overridden by its setting: the rack depth range (from the deepest depth that holds a
quarter of the rows' length), the end margin (0 where the rows are whole numbers of bays), and a pitch
suggestion (the median spacing of the uprights, "unsure" when it is not regular).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from .rackframe import MIN_RACK, free_reach, morph, runs

OUTLINE_GAP = 0.4       # metres: a gap along the rows up to this is bridged, however narrow the vehicle
END_GAP = 0.8           # metres: a gap across the rows (in a rack's short end) up to this is bridged: longer, and a
                        # rack would join a wall or rack beside it across a passage
CLUTTER_M2 = 1.0        # square metres: a mark smaller than this, on its own, is no rack (core/racks.py's)
UPRIGHT_SIDE = 0.3      # metres: an upright is a mark no longer than this either way
MAX_BAY = 4.5           # metres: uprights further apart along a row are not one rack's bays
MIN_UPRIGHTS = 4        # a row of uprights has at least this many (3 bays): a double rack's frame, seen across, has 3
SPACING_TOL = (0.1, 0.03)   # metres and share: an upright's spacing off its row's median by more than both is off the beat
UPRIGHT_TOL = 0.1       # metres across the row that the uprights of one face may scatter
DEPTH_SPAN = (0.4, 1.25)   # the inferred depth range, as shares of the deepest common depth (a single row beside doubles)
DEPTH_SHARE = 0.25      # the deepest depth that holds at least this share of the rows' length is the common one
WHOLE_BAYS = 1.5        # pixels: a row within this of a whole number of pitches is whole bays
REGULAR = 0.1           # uprights' spacings within this share of their median are regular


@dataclass(frozen=True)
class Uprights:
    """Rows of uprights in one orientation: (u0, u1, v0, v1) pixel boxes, and the spacings along them (pixels)."""
    rows: list
    spacings: np.ndarray


def upright_rows(marks: np.ndarray, res: float) -> Uprights:
    """Rows of uprights among the small marks (H, W) bool: see the module's third drawing."""
    labels, n = ndimage.label(marks, structure=np.ones((3, 3)))
    if not n:
        return Uprights([], np.zeros(0))
    box = np.array([(s[1].start, s[1].stop, s[0].start, s[0].stop) for s in ndimage.find_objects(labels)], float)
    area = np.bincount(labels.ravel(), minlength=n + 1)[1:]                    # pixels
    small = np.maximum(box[:, 1] - box[:, 0], box[:, 3] - box[:, 2]) <= max(1.0, UPRIGHT_SIDE / res)
    box, area = box[small], area[small]
    if not len(box):
        return Uprights([], np.zeros(0))
    uc, vc = box[:, :2].mean(1), box[:, 2:].mean(1)
    order = np.argsort(uc, kind="stable")
    breaks = np.flatnonzero(np.diff(uc[order]) > max(1.0, UPRIGHT_TOL / res)) + 1
    rows, spacings = [], []
    for column in np.split(order, breaks):
        column = column[np.argsort(vc[column], kind="stable")]
        column = column[area[column] >= 0.5 * np.median(area[column])]        # a speck in line is no upright
        gaps = np.diff(vc[column])
        for chain in np.split(column, np.flatnonzero(gaps > MAX_BAY / res) + 1):
            for part in regular_parts(chain, vc, res):
                b = box[part]
                rows.append((int(b[:, 0].min()), int(b[:, 1].max()), int(b[:, 2].min()), int(b[:, 3].max())))
                spacings.append(np.diff(vc[part]))
    return Uprights(rows, np.concatenate(spacings) if spacings else np.zeros(0))


def regular_parts(chain: np.ndarray, vc: np.ndarray, res: float) -> list[np.ndarray]:
    """The parts of a chain of marks (indices, in order along v) of MIN_UPRIGHTS or more whose spacings are the
    chain's median spacing within SPACING_TOL: a cross-aisle between two rack blocks is no bay, even where it
    is about as wide as one, and a mark off the beat (a speck in line) is no upright."""
    if len(chain) < MIN_UPRIGHTS:
        return []
    d = np.diff(vc[chain])
    m = float(np.median(d))
    off = np.abs(d - m) > max(SPACING_TOL[0] / res, SPACING_TOL[1] * m)
    out, start = [], 0
    for i in list(np.flatnonzero(off)) + [len(d)]:
        if i + 1 - start >= MIN_UPRIGHTS:
            out.append(chain[start:i + 1])
        start = i + 1
    return out


def join_uprights(rows: list, body: np.ndarray, res: float, min_aisle_width: float) -> np.ndarray:
    """(H, W) bool: each row of uprights as a line, joined across to the next line, wall or block on either
    side where the free space between is narrower than min_aisle_width."""
    lines = np.zeros(body.shape, bool)
    for u0, u1, v0, v1 in rows:
        lines[v0:v1, u0:u1] = True
    out = lines.copy()
    left, right = free_reach(lines | body)
    narrow = min_aisle_width / res
    for u0, u1, v0, v1 in rows:
        w = body.shape[1]
        gap_r = float(np.median(right[v0:v1, u1])) if u1 < w else 0.0          # free pixels to the next anchor
        gap_l = float(np.median(left[v0:v1, u0 - 1])) if u0 > 0 else 0.0
        if 0 < gap_r < narrow and u1 + gap_r < w:
            out[v0:v1, u1:u1 + int(gap_r)] = True
        if 0 < gap_l < narrow and u0 - gap_l > 0:
            out[v0:v1, u0 - int(gap_l):u0] = True
    return out


def rack_material(body: np.ndarray, marks: np.ndarray, res: float, depth_max: float, min_aisle_width: float,
                  vehicle_width: float) -> tuple[np.ndarray, Uprights]:
    """(H, W) bool: what reads as rack, from blocks, outlines and uprights alike (the module's rule); and the
    rows of uprights seen. An outline's pieces between its gaps are small marks until the gaps are closed."""
    along = np.ones((max(3, int(round(max(vehicle_width, OUTLINE_GAP) / res)) | 1), 1), np.uint8)
    across = np.ones((1, max(3, int(round(min(END_GAP, max(vehicle_width, OUTLINE_GAP)) / res)) | 1)), np.uint8)
    closed = morph(morph(body | marks, cv2.MORPH_CLOSE, along), cv2.MORPH_CLOSE, across)
    labels, n = ndimage.label(~closed)
    if n:
        boxes = ndimage.find_objects(labels)
        edge = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
        width = np.array([0] + [s[1].stop - s[1].start for s in boxes])          # pixels across the rows
        inside = width * res <= depth_max
        inside[edge] = False
        inside[0] = False
        closed |= inside[labels]
    labels, n = ndimage.label(closed, structure=np.ones((3, 3)))
    area = np.bincount(labels.ravel(), minlength=n + 1) * res ** 2             # square metres
    big = (area >= CLUTTER_M2)[labels] & (labels > 0)
    closed = body | big                                   # a mark on its own stays clutter, a piece of outline not
    ups = upright_rows(marks & ~big, res)
    if ups.rows:
        closed |= join_uprights(ups.rows, closed, res, min_aisle_width)
    return closed, ups


def rack_rows(material: np.ndarray, res: float, depth: tuple[float, float]) -> list[tuple[int, int, float, float, float]]:
    """Rack rows running down the image: (v0, v1, left face u, right face u, bend in pixels) each: what of
    `material` runs MIN_RACK along v and lies `depth` (metres, min and max) deep across."""
    line = np.ones((max(3, int(round(MIN_RACK / res))), 1), np.uint8)
    tall = morph(material, cv2.MORPH_OPEN, line)
    width = runs(tall)
    rack = tall & (width >= depth[0] / res) & (width <= depth[1] / res)
    rack = morph(rack, cv2.MORPH_OPEN, line)
    labels, _ = ndimage.label(rack)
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


# ---------------------------------------------------------------- what the rows tell

def infer_depth(rows: list, res: float, bounds: tuple[float, float]) -> tuple[float, float]:
    """[min, max] metres of a rack row's depth: DEPTH_SPAN of the deepest depth (0.1 m bins) that holds at
    least DEPTH_SHARE of the rows' length, within `bounds` (the widest range read); `bounds` when no row."""
    if not rows:
        return bounds
    depth = np.array([(ur - ul) * res for _, _, ul, ur, _ in rows])
    length = np.array([(v1 - v0) * res for v0, v1, _, _, _ in rows])
    bins = np.round(depth / 0.1).astype(int)
    share = np.bincount(bins, weights=length) / length.sum()
    common = float(np.flatnonzero(share >= min(DEPTH_SHARE, share.max())).max()) * 0.1
    lo, hi = max(bounds[0], DEPTH_SPAN[0] * common), min(bounds[1], DEPTH_SPAN[1] * common + 0.1)
    return round(lo, 2), round(max(lo, hi), 2)


def infer_end_margin(rows: list, res: float, pitch: float) -> float:
    """Metres left at each end of a face: 0 when most of the rows' length is in rows a whole number of pitches
    long (within WHOLE_BAYS pixels: the bays reach the rack's ends), else half a pitch (the bays stop
    short of the ends, and a slot there would snap round the corner)."""
    if not rows:
        return 0.0
    length = np.array([(v1 - v0) * res for v0, v1, _, _, _ in rows])
    whole = np.abs(length - np.round(length / pitch) * pitch) <= WHOLE_BAYS * res
    return 0.0 if length[whole].sum() >= 0.5 * length.sum() else round(pitch / 2, 3)


def pitch_hint(spacings: np.ndarray, res: float) -> tuple[float | None, bool]:
    """(pitch in metres, regular): the median spacing of the uprights, and whether nine in ten of the spacings
    lie within REGULAR of it; (None, False) with fewer than MIN_UPRIGHTS spacings."""
    if len(spacings) < MIN_UPRIGHTS:
        return None, False
    m = float(np.median(spacings))
    regular = float(np.mean(np.abs(spacings - m) <= REGULAR * m)) >= 0.9
    return round(m * res, 2), regular
