"""POST /v1/assign, the fleet call (issue 38, docs/serve.md): several vehicles at once, the free ones and those
still driving empty to a pick, and the pending tasks; one assignment per vehicle, and the reassignments, from
the fleet planner's min-cost matching (core/matching.py, the matching of the simulator's `fleet` policy), not
from the network: the network learns to decide one free vehicle at a time.

Request:  {"vehicles": [{"id": "F1", "x": 3.0, "y": 4.5},
                        {"id": "F2", "x": 9.0, "y": 1.0, "task": "T004", "held_s": 42.0}],
           "pending": ["T001", "T007"], "destinations": ["T020"], "park": true, "demand": {"T001": 3}}
          A vehicle with `task` drives empty to that task's pick (not started). Once `held_s` (seconds since its
          task last changed; default: long ago) reaches simulate.fleet_hysteresis_s it is in the matching with
          its task, which stays assigned (to whichever vehicle reaches it soonest) and is worth fleet_hysteresis_s
          to keep; before that it keeps its task. `destinations`: the picks of vehicles not in the request
          (loaded, picking), for the aisle term, as /v1/dispatch's. `park` (default simulate.fleet_park): once no
          task is left unassigned, the free vehicles left without one are sent to parking cells (core/parking.py,
          the simulator's `fleet_park`), one after the other in the request's order, each where it most lowers the
          demand-weighted path distance from the slots to the nearest of them; `demand`: a weight per task id
          (its recent arrivals, say) over the 1 every slot has.
Answer:   {"assignments": [{"vehicle": "F1", "task": "T007", "aisle": "A2", "tisa": 1, "path_m": 11.2,
                            "vehicle_cell": [row, col]}, {"vehicle": "F2", "task": null, ...}],
           "reassigned": [{"vehicle": "F2", "from": "T004", "to": null}], "unassigned": ["T009"], "latency_ms": 0.4}
          one entry per vehicle in the request's order (task null: nothing for it; with `park`, such a vehicle's
          "park": {"x", "y", "cell": [row, col]}), tisa 1 + the other vehicles heading to the aisle once
          the answer is carried out; `reassigned`: every vehicle whose task changed.
Logged:   one /assignments message (pipeline.Assignment) per request in the service's decision log.

The matching weighs path time and aisles only, so the orders' attributes and batteries are refused here
(/v1/dispatch weighs them), as the simulator refuses the matching with them.
"""
from __future__ import annotations

import time
from typing import Annotated

import numpy as np
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..core.matching import Problem, solve
from ..core.parking import placements
from .errors import pydantic_errors, refused

MAX_VEHICLES = 1024      # vehicles per request: a matching of more is refused rather than holding the service
EXPECTED = "an assignment request object {vehicles, pending, destinations}"


class FleetVehicle(BaseModel):
    model_config = ConfigDict(extra="forbid")
    id: str = Field(min_length=1, max_length=200, description="the vehicle's name, as the fleet manager has it")
    x: float = Field(strict=True, allow_inf_nan=False, description="metres, map frame")
    y: float = Field(strict=True, allow_inf_nan=False, description="metres, map frame")
    task: str | None = Field(None, description="the task it drives empty to (its pick not started), if any")
    held_s: float | None = Field(None, strict=True, ge=0, allow_inf_nan=False,
                                 description="s since its task last changed (default: long ago)")


class AssignRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    vehicles: list[FleetVehicle] = Field(min_length=1, max_length=MAX_VEHICLES)
    pending: list[str] = Field(default_factory=list, description="task ids from tasks.yaml, waiting for a vehicle")
    destinations: list[str] = Field(default_factory=list, description="picks of vehicles not in the request")
    park: bool | None = Field(None, description="send the free vehicles left without a task to parking cells "
                                                "(default simulate.fleet_park)")
    demand: dict[str, Annotated[float, Field(strict=True, ge=0, allow_inf_nan=False)]] = Field(
        default_factory=dict, description="task id -> weight of its slot in choosing parking cells (added to 1)")


def attribute_fields(body: dict) -> list[tuple[str, str]]:
    """The refusals of what the matching does not weigh: a pending object, a battery."""
    out, pending, vehicles = [], body.get("pending"), body.get("vehicles")
    for j, entry in enumerate(pending if isinstance(pending, list) else []):
        if isinstance(entry, dict):
            out.append((f"body.pending[{j}]", "an object with the order's attributes; expected a task id (the "
                                              "matching weighs path time and aisles only: /v1/dispatch weighs them)"))
    for i, v in enumerate(vehicles if isinstance(vehicles, list) else []):
        if isinstance(v, dict) and "battery" in v:
            out.append((f"body.vehicles[{i}].battery", "a battery; expected none (the matching weighs path time "
                                                       "and aisles only: /v1/dispatch weighs batteries)"))
    return out


def ids_checked(req: AssignRequest, slot_of: dict) -> list[tuple[str, str]]:
    """Unknown, repeated or doubly held task ids and repeated vehicle ids, each named by its field."""
    errors, seen, names = [], {}, set()
    lists = [("pending", j, t) for j, t in enumerate(req.pending)] + \
            [("destinations", j, t) for j, t in enumerate(req.destinations)] + \
            [("vehicles", i, v.task) for i, v in enumerate(req.vehicles) if v.task is not None]
    for key, j, t in lists:
        field = f"body.{key}[{j}]" + (".task" if key == "vehicles" else "")
        if t not in slot_of:
            errors.append((field, f"unknown task {t!r}; expected ids from tasks.yaml"))
        elif t in seen:
            errors.append((field, f"task {t!r} is also {seen[t]}; expected each task in one place"))
        else:
            seen[t] = field
    errors += [(f"body.demand.{t}", f"unknown task {t!r}; expected ids from tasks.yaml") for t in req.demand
               if t not in slot_of]
    for i, v in enumerate(req.vehicles):
        if v.id in names:
            errors.append((f"body.vehicles[{i}].id", f"vehicle {v.id!r} twice; expected distinct ids"))
        names.add(v.id)
    return errors


def checked(body, grid, reach: float) -> tuple[AssignRequest | None, np.ndarray | None, dict, list]:
    """(request, snapped vehicle cells, slot of each task id, errors) of a body; the errors (field, message)
    empty when it is answered."""
    slot_of = {t: i for i, t in enumerate(grid.task_ids)}
    if not isinstance(body, dict):
        return None, None, slot_of, [("body", f"found {type(body).__name__}; expected {EXPECTED}")]
    errors = attribute_fields(body)
    if errors:
        return None, None, slot_of, errors
    try:
        req = AssignRequest.model_validate(body)
    except ValidationError as exc:
        return None, None, slot_of, pydantic_errors(exc, ("body",))
    errors = ids_checked(req, slot_of)
    if errors:
        return None, None, slot_of, errors
    cells, _ = grid.snap(np.array([(v.x, v.y) for v in req.vehicles], float), reach)
    errors = [(f"body.vehicles[{i}]", f"vehicle at ({req.vehicles[i].x}, {req.vehicles[i].y}) is more than {reach} m "
                                      f"from the operating area; expected a position on the drivable floor")
              for i in np.flatnonzero(cells < 0)[:5].tolist()]
    return (None if errors else req), cells, slot_of, errors


def assign(body, grid, settings, dlog, counts, parking: tuple[np.ndarray, np.ndarray]) -> JSONResponse:
    """POST /v1/assign: the request checked, matched (and the vehicles left free parked: `parking`, the layout's
    core.parking.layout_parking), answered and logged."""
    req, cells, slot_of, errors = checked(body, grid, settings.reach)
    if errors:
        counts.refused()
        return refused(errors)
    t0 = time.perf_counter()
    answer = matched(grid, settings.simulate, req, cells, slot_of)
    if (settings.simulate.fleet_park if req.park is None else req.park) and not answer["unassigned"]:
        parked(grid, req, answer["assignments"], slot_of, parking)
    answer["latency_ms"] = round(1000 * (time.perf_counter() - t0), 3)
    dlog.write([{"request": req.model_dump(exclude_none=True), **answer, "source": "serve"}],
               "/assignments", "pipeline.Assignment")
    counts.answered(len(req.vehicles))
    return JSONResponse(answer)


def matched(grid, sim, req: AssignRequest, cells: np.ndarray, slot_of: dict) -> dict:
    """The answer's assignments, reassignments and unassigned tasks: core.matching.solve over the free vehicles
    and the drivers whose hold is over (simulate.speed_empty, fleet_aisle_s, fleet_hysteresis_s)."""
    vs = req.vehicles
    held = [i for i, v in enumerate(vs) if v.task is not None]
    drivers = [i for i in held if vs[i].held_s is None or vs[i].held_s >= sim.fleet_hysteresis_s]
    kept = [i for i in held if i not in drivers]                     # within the hysteresis: keep their task
    rows = [i for i, v in enumerate(vs) if v.task is None] + drivers
    tasks = [slot_of[t] for t in req.pending] + [slot_of[vs[i].task] for i in drivers]
    dest = [slot_of[t] for t in req.destinations]
    heading = dest + [slot_of[vs[i].task] for i in kept]
    problem = Problem(cells=cells[rows].astype(np.int64), rest_m=np.zeros(len(rows)), drivers=len(drivers),
                      slots=np.array(tasks, np.int64), ready_s=np.zeros(len(tasks)),
                      heading=np.array(heading, np.int64))
    got = {rows[r]: tasks[c] for r, c in solve(grid, problem, sim.speed_empty, sim.fleet_aisle_s,
                                               sim.fleet_hysteresis_s).items()} if tasks else {}
    got.update({i: slot_of[vs[i].task] for i in kept})
    aisle, w = grid.task_aisle, grid.shape[1]
    going = np.bincount(aisle[np.array(list(got.values()) + dest, np.int64)], minlength=len(grid.aisle_names))
    given = sorted(got)                                          # the path metres of every assignment, at once
    path = dict(zip(given, grid.dist[np.array([got[i] for i in given], np.int64), cells[given]].tolist()))
    out = []
    for i, v in enumerate(vs):
        entry = {"vehicle": v.id, "task": None}
        if i in got:
            s, metres = got[i], path[i]
            entry = {"vehicle": v.id, "task": grid.task_ids[s], "aisle": grid.aisle_names[aisle[s]],
                     "tisa": int(going[aisle[s]]), "path_m": round(metres, 3) if np.isfinite(metres) else None}
        out.append({**entry, "vehicle_cell": [int(cells[i] // w), int(cells[i] % w)]})
    taken = {grid.task_ids[s] for s in got.values()}
    return {"assignments": out,
            "reassigned": [{"vehicle": vs[i].id, "from": vs[i].task, "to": out[i]["task"]}
                           for i in drivers if out[i]["task"] != vs[i].task],
            "unassigned": [t for t in req.pending if t not in taken]}


def parked(grid, req: AssignRequest, out: list[dict], slot_of: dict, parking: tuple[np.ndarray, np.ndarray]) -> None:
    """Give each entry of `out` without a task a parking cell (core.parking.placements, in the request's order)."""
    free = [i for i, e in enumerate(out) if e["task"] is None]
    if not free:
        return
    cand, d_cand = parking
    weights = np.ones(len(grid.task_ids))
    for t, weight in req.demand.items():
        weights[slot_of[t]] += weight
    cells = cand[placements(weights, np.full(len(weights), np.inf), d_cand, len(free))]
    width = grid.shape[1]
    for i, cell, (x, y) in zip(free, cells.tolist(), grid.cell_centres(cells).tolist()):
        out[i]["park"] = {"x": round(x, 3), "y": round(y, 3), "cell": [cell // width, cell % width]}
