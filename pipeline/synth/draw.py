"""The image of a synthetic floor (pipeline/synth): walls, racks (solid, outlines with gaps, or uprights), and a
SLAM map's unknown gray, speckle and unknown blobs, each where the Warehouse's flags ask, seeded."""
from __future__ import annotations

import cv2
import numpy as np

from .geometry import (CLUTTER_SIDES, DOCK_CLEARANCE, FREE, PATCH_CLEARANCE, SPECKLE_CLEARANCE, SPECKLE_SPACING, UNKNOWN,
               WALL, Plan, Warehouse, image_shape, outline_of, pad_of, passage, plan, px)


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
    t = outline_of(w)
    if w.racks_drawn == "uprights":
        for x0, y0, x1, y1 in upright_rects(w, p):
            fill(x0, y0, x1, y1, WALL)
    else:
        inside = FREE if w.racks_drawn == "outline" else UNKNOWN
        for x0, y0, x1, y1 in p.racks:
            fill(x0, y0, x1, y1, WALL)
            if t:
                fill(x0 + t, y0 + t, x1 - t, y1 - t, inside)
        if t and w.rack_gaps:
            rack_gaps(img, p, w, rng, rows_cols)
    for rect in p.walls:
        fill(*rect, WALL)

    # Clutter and noise only on wide free floor: outside the aisles, away from racks, walls and docks.
    keep_out = np.zeros(img.shape, bool)
    for rect in p.aisle_rects:
        keep_out[rows_cols(*rect)] = True
    for _, dx, dy in p.docks:
        keep_out[rows_cols(dx - DOCK_CLEARANCE, dy - DOCK_CLEARANCE, dx + DOCK_CLEARANCE, dy + DOCK_CLEARANCE)] = True
    if w.clutter:
        clutter(img, keep_out, w)
    clearance = clearance_of(img == FREE, res)
    if w.unknown_patches:
        unknown_patches(img, clearance, keep_out, w, rng)
    if w.speckle:
        speckle(img, clearance >= SPECKLE_CLEARANCE, keep_out, w, rng)
    return img


def clearance_of(free: np.ndarray, res: float) -> np.ndarray:
    """(H, W) metres from each pixel to the nearest one not free (the image's edge counts as not free)."""
    return cv2.distanceTransform(np.pad(free, 1).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1] * res


def clutter(img, keep_out: np.ndarray, w: Warehouse) -> None:
    """`clutter` occupied boxes per 100 m^2 of eligible floor, each side 0.4-2.5 m and turned at random, each
    centre as far from anything not free as its half-diagonal and a passage (two planning cells beyond the
    vehicle's inflation) need, and the centres spaced so that two boxes keep a passage between them: the
    floor stays connected, and the paths bend around them."""
    res, rng = w.resolution, np.random.default_rng([w.seed, 4])
    gap = passage(w, 0.2)
    lo, hi = CLUTTER_SIDES
    clearance = clearance_of(img == FREE, res)
    eligible = np.flatnonzero((clearance >= lo / 2 ** 0.5 + gap) & ~keep_out)
    count = int(round(w.clutter * len(eligible) * res ** 2 / 100))
    if not count:
        return
    picks = rng.choice(eligible, size=min(len(eligible), 20 * count), replace=False)
    picks = picks[spaced(np.stack(np.divmod(picks, img.shape[1]), 1), (2 * hi / 2 ** 0.5 + gap) / res, count)]
    for flat in picks:
        r, c = divmod(int(flat), img.shape[1])
        room = (clearance.ravel()[flat] - gap) * 2 ** 0.5          # the longest side that still fits, m
        sides = rng.uniform(lo, max(lo, min(hi, room)), 2)
        box = ((c, r), (sides[0] / res, sides[1] / res), float(rng.uniform(0, 90)))
        cv2.fillPoly(img, [np.round(cv2.boxPoints(box)).astype(np.int32)], WALL)


def upright_rects(w: Warehouse, p: Plan) -> list:
    """(x0, y0, x1, y1) of every upright, floor frame: a square `outline_of` a side at every bay boundary (every
    slot_pitch from the block's start, the ends included) on each rack row's two faces and, on a double rack,
    its back line; inside the rack's rectangle, so its edges are the rack's."""
    t, out = outline_of(w), []
    for x0, y0, x1, y1 in p.racks:
        lines = [x0, x1 - t] + ([(x0 + x1 - t) / 2] if x1 - x0 > 1.5 * w.rack_depth else [])
        bays = int(round((y1 - y0) / w.slot_pitch))
        for k in range(bays + 1):
            y = min(max(y0 + k * w.slot_pitch - t / 2, y0), y1 - t)
            out += [(x, y, x + t, y + t) for x in lines]
    return out


def rack_gaps(img, p: Plan, w: Warehouse, rng, rows_cols) -> None:
    """Free gaps in each rack's outline: about `rack_gaps` of every side's length, 0.1-0.3 m each."""
    t = outline_of(w)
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


