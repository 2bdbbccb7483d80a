"""Read a ROS map_server / Nav2 occupancy map (map.yaml + the image it names) exactly as they do.

Reads: map.yaml and its image (PGM, PNG, ...; gray, RGB or RGBA). Returns an `OccupancyMap` whose
`data` holds map_server's values: 0 free, 100 occupied, -1 unknown, 1..99 in scale mode, and the
raw gray value in raw mode. Row 0 of `data` is the image's top row (largest y), as in the image.

Rules (ros-planning/navigation map_server image_loader.cpp; nav2_map_server map_io.cpp):
- `image` is relative to the YAML's folder; `mode` defaults to trinary; `negate` defaults to 0.
- gray = mean of the channels. In trinary mode an alpha channel is averaged in with the colours
  (both implementations keep that quirk); in scale mode alpha is left out and a fully transparent
  pixel (alpha 0) that falls between the thresholds is unknown, as in ROS 1 (Nav2 makes every pixel
  that is not fully opaque unknown).
- p = (255 - gray) / 255, or gray / 255 with negate. occupied if p > occupied_thresh, free if
  p < free_thresh (strict, as ROS 1 and Nav2 Humble), else unknown (trinary) or 1 + 98 * ratio (scale).
- raw mode: the value is the gray level itself (after negate); as in map_server's int8 cells,
  levels above 100 read as unknown.
"""
from __future__ import annotations

import math
import os
import struct
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..config.errors import LayoutError
from ..config.yamlio import read_yaml

MODES = ("trinary", "scale", "raw")
REQUIRED = ("image", "resolution", "origin", "occupied_thresh", "free_thresh")


@dataclass(frozen=True)
class MapMeta:
    image: Path                 # resolved image path
    resolution: float           # metres per pixel
    origin: tuple[float, float, float]  # x, y (metres), yaw (rad) of the lower-left pixel's corner
    negate: bool
    occupied_thresh: float
    free_thresh: float
    mode: str


@dataclass(frozen=True)
class OccupancyMap:
    meta: MapMeta
    data: np.ndarray            # (H, W) int16 map_server values; row 0 = top of the map

    @property
    def shape(self) -> tuple[int, int]:
        return self.data.shape


def is_number(v) -> bool:
    """A finite int or float; not a bool, and not an int too large for a float (float() would overflow)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def parse_map_yaml(path: Path, data: bytes | None = None) -> MapMeta:
    """The keys of map.yaml, checked one by one; errors name the key, found and expected. `data`: the
    file's bytes, when the caller has read them already (make layout reads each file once)."""
    if data is None and not path.is_file():
        raise LayoutError(f"{path}: map YAML not found; expected a map_server YAML with keys {', '.join(REQUIRED)}")
    doc = read_yaml(path, f"a mapping with keys {', '.join(REQUIRED)}", data)
    if not isinstance(doc, dict):
        raise LayoutError(f"{path}: expected a mapping with keys image, resolution, origin, "
                          f"occupied_thresh, free_thresh; found {type(doc).__name__}")
    for key in REQUIRED:
        if key not in doc:
            raise LayoutError(f"{path}: missing required key '{key}'; expected all of {', '.join(REQUIRED)}")

    def number(key: str) -> float:
        v = doc[key]
        if not is_number(v):
            raise LayoutError(f"{path}: '{key}' is {v!r}; expected a number")
        return float(v)

    resolution = number("resolution")
    if resolution <= 0:
        raise LayoutError(f"{path}: 'resolution' is {resolution}; expected a positive number (metres per pixel)")
    origin = doc["origin"]
    if not isinstance(origin, list) or len(origin) != 3 or not all(is_number(v) for v in origin):
        raise LayoutError(f"{path}: 'origin' is {origin!r}; expected three numbers [x, y, yaw]")
    occ, free = number("occupied_thresh"), number("free_thresh")
    for key, v in (("occupied_thresh", occ), ("free_thresh", free)):
        if not 0.0 <= v <= 1.0:
            raise LayoutError(f"{path}: '{key}' is {v}; expected a value in [0, 1]")
    if free > occ:
        raise LayoutError(f"{path}: 'free_thresh' ({free}) is above 'occupied_thresh' ({occ}); "
                          f"expected free_thresh <= occupied_thresh")
    mode = doc.get("mode", "trinary")
    if mode not in MODES:
        raise LayoutError(f"{path}: 'mode' is {mode!r}; expected one of {', '.join(MODES)}")
    negate = doc.get("negate", 0)
    if negate not in (0, 1, True, False):
        raise LayoutError(f"{path}: 'negate' is {negate!r}; expected 0 or 1")
    image = doc["image"]
    if not isinstance(image, str) or not image:
        raise LayoutError(f"{path}: 'image' is {image!r}; expected a file name")
    return MapMeta(image=(path.parent / image), resolution=resolution,
                   origin=(float(origin[0]), float(origin[1]), float(origin[2])),
                   negate=bool(negate), occupied_thresh=occ, free_thresh=free, mode=mode)


def _pnm_header(raw: bytes) -> tuple[str, int, int, int, int]:
    """(magic, width, height, maxval, header length) of a PGM/PPM, skipping '#' comments."""
    tokens, i = [], 2
    while len(tokens) < 3 and i < len(raw):
        c = raw[i:i + 1]
        if c == b"#":
            while i < len(raw) and raw[i:i + 1] not in (b"\n", b"\r"):
                i += 1
        elif c.isspace():
            i += 1
        else:
            j = i
            while j < len(raw) and not raw[j:j + 1].isspace() and raw[j:j + 1] != b"#":
                j += 1
            tokens.append(raw[i:j])
            i = j
    if len(tokens) < 3 or not all(t.isdigit() for t in tokens):
        raise ValueError("header is incomplete")
    return raw[:2].decode(), int(tokens[0]), int(tokens[1]), int(tokens[2]), i + 1


def _check_image_bytes(path: Path, raw: bytes, max_pixels: int) -> None:
    """Refuse empty, truncated or oversized images before decoding them."""
    if not raw:
        raise LayoutError(f"{path}: image file is empty (0 bytes); expected a PGM or PNG image")
    width = height = None
    if raw[:2] in (b"P5", b"P6", b"P2", b"P3"):
        try:
            magic, width, height, maxval, start = _pnm_header(raw)
        except ValueError:
            raise LayoutError(f"{path}: PNM header is incomplete; expected 'P5 width height maxval'") from None
        if magic in ("P5", "P6"):
            need = width * height * (3 if magic == "P6" else 1) * (2 if maxval > 255 else 1)
            if width * height <= max_pixels and len(raw) - start < need:
                raise LayoutError(f"{path}: image is truncated: header says {width}x{height}, file has "
                                  f"{len(raw) - start} bytes of pixels; expected {need}")
    elif raw[:8] == b"\x89PNG\r\n\x1a\n":
        if len(raw) < 24:
            raise LayoutError(f"{path}: PNG is truncated inside its header ({len(raw)} bytes); "
                              f"expected at least 24 (signature and IHDR)")
        width, height = struct.unpack(">II", raw[16:24])
        if width * height <= max_pixels and b"IEND" not in raw[-12:]:
            raise LayoutError(f"{path}: PNG is truncated (no IEND chunk at the end of the file); "
                              f"expected a complete PNG")
    if width is not None and width * height > max_pixels:
        raise LayoutError(f"{path}: image header claims {width}x{height} = {width * height} pixels; "
                          f"expected at most max_image_pixels = {max_pixels}")
    if width == 0 or height == 0:
        raise LayoutError(f"{path}: image header claims {width}x{height} pixels; expected a non-empty image")


def _imdecode(raw: bytes) -> tuple[np.ndarray | None, str]:
    """cv2.imdecode, and what its codecs said on stderr as one line of text (libpng writes there directly,
    OpenCV's logger too): kept off the terminal, so a refusal stays one line and can quote it."""
    log = cv2.utils.logging
    previous = log.getLogLevel()
    log.setLogLevel(log.LOG_LEVEL_SILENT)
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as said:
        os.dup2(said.fileno(), 2)
        try:
            img = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_UNCHANGED)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            log.setLogLevel(previous)
        said.seek(0)
        text = " ".join(said.read().decode(errors="replace").split())
    return img, text[:200]


def decode_image(path: Path, max_pixels: int) -> np.ndarray:
    """(H, W) or (H, W, C) uint8 array in the file's channel order converted to RGB(A)."""
    if not path.is_file():
        raise LayoutError(f"{path}: image named by the map YAML not found; expected a PGM or PNG file there "
                          f"('image' is relative to the YAML's folder)")
    raw = path.read_bytes()
    _check_image_bytes(path, raw, max_pixels)
    img, said = _imdecode(raw)
    if img is None or img.size == 0:
        raise LayoutError(f"{path}: could not decode the image{f' ({said})' if said else ''}; "
                          f"expected a PGM or PNG file")
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    elif img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGBA)
    return img


def occupancy_values(img: np.ndarray, meta: MapMeta) -> np.ndarray:
    """map_server's cell values for an image; see the module docstring for the rules."""
    img = img.astype(np.float64)
    has_alpha = img.ndim == 3 and img.shape[2] in (2, 4)
    if img.ndim == 2:
        gray, alpha = img, np.full(img.shape, 255.0)
    else:
        colours = img if (meta.mode == "trinary" or not has_alpha) else img[..., :-1]
        gray = colours.mean(axis=2)
        alpha = img[..., -1] if has_alpha else np.full(gray.shape, 255.0)
    if meta.negate:
        gray = 255.0 - gray
    if meta.mode == "raw":
        value = gray.astype(np.int16)
        value[value > 100] = -1
        return value
    p = (255.0 - gray) / 255.0
    value = np.full(p.shape, -1, np.int16)
    if meta.mode == "scale":
        ratio = (p - meta.free_thresh) / max(meta.occupied_thresh - meta.free_thresh, 1e-12)
        between = alpha >= 1.0   # map_server: only a fully transparent pixel stays unknown
        value[between] = (1 + 98 * ratio[between]).astype(np.int16)
    value[p > meta.occupied_thresh] = 100
    value[p < meta.free_thresh] = 0
    return value


def load_map(yaml_path: Path, max_pixels: int = 50_000_000) -> OccupancyMap:
    meta = parse_map_yaml(yaml_path)
    return OccupancyMap(meta, occupancy_values(decode_image(meta.image, max_pixels), meta))
