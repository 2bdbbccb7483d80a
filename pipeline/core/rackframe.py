"""The frame of the rack rows (core/racks.py): the map turned so that the rows run along an image axis, the
turned pixels back to map metres, and the run-length and morphology helpers both rack modules read masks with.
Pure: arrays in, arrays out."""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

MIN_RACK = 2.0          # metres: a rack row is at least this long along its row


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


def morph(mask: np.ndarray, op: int, kernel: np.ndarray) -> np.ndarray:
    """cv2's morphology with nothing beyond the image's edge (its default keeps what touches the edge)."""
    return cv2.morphologyEx(mask.astype(np.uint8), op, kernel, borderType=cv2.BORDER_CONSTANT,
                            borderValue=0).astype(bool)


def free_reach(solid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(left, right), each (H, W) int: free pixels from each pixel to the nearest solid one (or the edge)
    leftwards and rightwards, the pixel itself counted."""
    h, w = solid.shape
    cols = np.broadcast_to(np.arange(w), (h, w))
    last = np.maximum.accumulate(np.where(solid, cols, -1), axis=1)
    nxt = np.minimum.accumulate(np.where(solid, cols, w)[:, ::-1], axis=1)[:, ::-1]
    return cols - last, nxt - cols
