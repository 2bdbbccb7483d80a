"""Foxglove scenes of a shift: one foxglove.SceneUpdate per fleet snapshot (vehicles, tasks, aisle occupancy).

Scene messages carry simulated time in their timestamps; their MCAP log time is the wall clock of the run
(AuditLog's), a few seconds for a whole shift.
"""
from __future__ import annotations

from .summary import PHASES, PICKING, TO_PICK
from .plan import Plan


def _colour(r, g, b, a=1.0):
    return {"r": r, "g": g, "b": b, "a": a}


PHASE_COLOURS = [_colour(0.6, 0.6, 0.6), _colour(0.12, 0.47, 0.71), _colour(0.09, 0.75, 0.81),
                 _colour(1.0, 0.5, 0.05), _colour(0.17, 0.63, 0.17),
                 _colour(0.58, 0.4, 0.74), _colour(0.74, 0.74, 0.13), _colour(0.84, 0.15, 0.16)]   # summary.PHASES


def _pose(x, y, z):
    return {"position": {"x": float(x), "y": float(y), "z": float(z)},       # metres, map frame
            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def _entity(eid: str, stamp: dict, **prims) -> dict:
    e = {"timestamp": stamp, "frame_id": "map", "id": eid, "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False,
         "metadata": [], "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "lines": [], "triangles": [],
         "texts": [], "models": []}
    e.update(prims)
    return e


def _text(x, y, z, text, colour):
    return {"pose": _pose(x, y, z), "billboard": True, "font_size": 14.0, "scale_invariant": True,
            "color": colour, "text": text}


def scene_update(plan: Plan, snap: dict, origin_ns: int = 0) -> dict:
    """foxglove.SceneUpdate of one snapshot: entity "vehicles" (a cube per vehicle, coloured by phase, with a
    label), "tasks" (a sphere per pending task, red; per assigned one, yellow), "aisles" (a flat cube over each
    aisle region, darker with more vehicles in it, and its count); timestamp = origin_ns + simulated time, so
    Foxglove replays the shift on the log's timeline."""
    grid, cs = plan.grid, plan.grid.cell_size
    ns = origin_ns + int(round(snap["t"] * 1e9))
    stamp = {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}
    size = {"x": 0.8 * cs, "y": 0.8 * cs, "z": 0.6}
    vehicles = [{"pose": _pose(x, y, 0.3), "size": size, "color": PHASE_COLOURS[p]}
                for (x, y), p in zip(snap["xy"], snap["phase"])]
    labels = [_text(x, y, 1.0, f"V{v + 1} {PHASES[p]}" + (f" {grid.task_ids[s]}" if s >= 0 else ""), PHASE_COLOURS[p])
              for v, ((x, y), p, s) in enumerate(zip(snap["xy"], snap["phase"], snap["task"]))]
    ball = {"x": 0.45 * cs, "y": 0.45 * cs, "z": 0.45 * cs}
    tasks = [{"pose": _pose(*grid.task_xy[s], 0.25), "size": ball, "color": _colour(0.85, 0.1, 0.1)}
             for s in snap["pending"]]
    tasks += [{"pose": _pose(*grid.task_xy[s], 0.25), "size": ball, "color": _colour(0.95, 0.8, 0.1)}
              for s, p in zip(snap["task"], snap["phase"]) if s >= 0 and p in (TO_PICK, PICKING)]
    aisles, counts = [], []
    for a, (x0, y0, x1, y1) in enumerate(plan.aisle_boxes):
        n = int(snap["aisle_vehicles"][a])
        aisles.append({"pose": _pose((x0 + x1) / 2, (y0 + y1) / 2, 0.01),
                       "size": {"x": x1 - x0, "y": y1 - y0, "z": 0.02},
                       "color": _colour(0.55, 0.35, 0.75, min(0.85, 0.15 + 0.2 * n))})
        counts.append(_text((x0 + x1) / 2, y1 + 0.5 * cs, 0.5, f"{grid.aisle_names[a]}: {n}", _colour(1, 1, 1)))
    return {"deletions": [], "entities": [
        _entity("aisles", stamp, cubes=aisles, texts=counts),
        _entity("tasks", stamp, spheres=tasks),
        _entity("vehicles", stamp, cubes=vehicles, texts=labels)]}

