"""Random floors for pretraining: one Warehouse per seed, its knobs drawn from ranges (settings pretrain.ranges,
and on a seeded share of the seeds pretrain.irregular over them).

A draw the floor cannot take (synth.geometry.check: an aisle too narrow for the vehicle at that cell, a rack
block no longer than an aisle is wide) is drawn again from the next stream of the same seed, so a seed always
gives the same floor.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..config import LayoutError
from .geometry import Warehouse, check

# What "degraded" turns on: a SLAM map's gapped rack outlines, speckle and unknown blobs (as the S-L presets)
DEGRADED = {"rack_outline": 0.1, "rack_gaps": 0.1, "speckle": 0.05, "unknown_patches": 3}
INT_FIELDS = {f.name for f in dataclasses.fields(Warehouse) if f.type in ("int", int)}
TRIES = 100


def one_draw(ranges: dict, rng: np.random.Generator, seed: int) -> Warehouse:
    def pick(name: str, low: float | None = None):
        lo, hi = ranges[name]
        lo = max(lo, low) if low is not None else lo
        if name in INT_FIELDS:
            return int(rng.integers(int(lo), int(hi) + 1))
        return round(float(rng.uniform(lo, max(lo, hi))), 2)

    w = Warehouse(seed=seed)
    cell = pick("cell_size") if "cell_size" in ranges else w.cell_size
    narrowest = 2 * w.vehicle_radius + 2 * cell + 2 * w.resolution + 0.01    # synth.check's two cells across
    knobs = {"cell_size": cell, "cross_width": round(max(w.cross_width, narrowest), 2)}
    for name in ranges:
        if name in ("cell_size", "degraded"):
            continue
        low = {"aisle_width": narrowest, "slot_pitch": 1.05 * cell}.get(name)
        knobs[name] = pick(name, low)
    if "open_floor" in knobs and knobs["open_floor"] < 8.0:   # a narrow band would be one more aisle
        knobs["open_floor"] = 0.0
    if "degraded" in ranges and rng.random() < float(np.mean(ranges["degraded"])):
        knobs.update(DEGRADED)
    return dataclasses.replace(w, **knobs)


def floor(ranges: dict, seed: int, irregular: dict | None = None, share: float = 0.0) -> Warehouse:
    """The floor of `seed`: the first of its draws that synth can lay out; with `irregular` over `ranges` when
    the seed's own coin falls under `share` (settings pretrain.irregular and irregular_share)."""
    for key, given in (("ranges", ranges), ("irregular", irregular or {})):
        unknown = set(given) - {f.name for f in dataclasses.fields(Warehouse)} - {"degraded"}
        if unknown:
            raise LayoutError(f"pretrain.{key}: {sorted(unknown)} are not synth fields; expected names of "
                              f"pipeline.synth.Warehouse's fields, or degraded")
    if irregular and np.random.default_rng([seed, 9]).random() < share:
        ranges = {**ranges, **irregular}
    last = None
    for attempt in range(TRIES):
        w = one_draw(ranges, np.random.default_rng([seed, attempt]), seed)
        try:
            check(w)
            return w
        except LayoutError as exc:
            last = exc
    raise LayoutError(f"pretrain.ranges: no floor of seed {seed} in {TRIES} draws fits ({last}); expected wider "
                      f"ranges (longer racks, wider aisles)")
