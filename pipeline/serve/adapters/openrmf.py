"""The Open-RMF adapter's reading side: a fleet_state and pending task requests in, a dispatch state out
(docs/serve.md); the answer's way back is in `openrmf_orders`.

Read in github.com/open-rmf/rmf_api_msgs, rmf_api_msgs/schemas/: a `fleet_state` holds `robots`
{name: robot_state}, each with a `status` and a `location` (location_2D: map, x, y, yaw; metres, radians);
a `dispatch_task_request` is {type, request: task_request {category, description, ...}}; a
`robot_task_request` is {type, robot, fleet, request}; each goes as JSON text in an rmf_task_msgs
`ApiRequest` {json_msg, request_id} and is answered by an `ApiResponse` {type, json_msg, request_id}
(github.com/open-rmf/rmf_internal_msgs) whose json_msg is a robot_task_response. The task is a "delivery"
(github.com/open-rmf/rmf_ros2, rmf_fleet_adapter/schemas/task_description__delivery.json: pickup and
dropoff, each a payload transfer with a `place` and a `payload`); `place.json` names a waypoint of the
navigation graph by name or by index, and `waypoints` maps either to a slot (`docks` a dropoff's to a dock).
"""
from __future__ import annotations

from collections.abc import Mapping

from ...config import LayoutError
from .common import integral, need, number, others_heading_to, pending_entry

ROBOT_READY = "idle"          # robot_state.status of a robot that may be given a task


def waypoints_of(task_ids) -> dict:
    """The layout's own waypoint mapping: each slot by its tasks.yaml id, and by its index in tasks.yaml
    (a navigation graph drawn from the layout, one waypoint per slot in tasks.yaml order)."""
    return {**{i: t for i, t in enumerate(task_ids)}, **{t: t for t in task_ids}}


def _payload(transfer, where: str) -> None:
    """event_description__payload_transfer.json: {place, payload, handler?}, payload one component
    {sku, quantity, compartment?} or a list of them."""
    _place(need(transfer, "place", where, "a place (a waypoint name or index, or {waypoint, orientation})"),
           f"{where}.place")
    if "handler" in transfer and not isinstance(transfer["handler"], str):
        raise LayoutError(f"{where}.handler is {transfer['handler']!r}; expected a string")
    payload = need(transfer, "payload", where, "a payload {sku, quantity} or a list of them")
    for i, part in enumerate(payload if isinstance(payload, list) else [payload]):
        at = f"{where}.payload" + (f"[{i}]" if isinstance(payload, list) else "")
        if not isinstance(need(part, "sku", at, "the item's sku"), str):
            raise LayoutError(f"{at}.sku is {part['sku']!r}; expected a string")
        quantity = need(part, "quantity", at, "a quantity (an integer >= 0)")
        if isinstance(quantity, bool) or not integral(quantity) or quantity < 0:
            raise LayoutError(f"{at}.quantity is {quantity!r}; expected an integer >= 0")
        if "compartment" in part and not isinstance(part["compartment"], str):
            raise LayoutError(f"{at}.compartment is {part['compartment']!r}; expected a string")


def _place(place, where: str):
    """place.json: a waypoint (a name, or an index >= 0), or {waypoint, orientation}; the waypoint."""
    waypoint = need(place, "waypoint", where, "a waypoint") if isinstance(place, dict) else place
    if isinstance(place, dict) and "orientation" in place:
        number(place["orientation"], f"{where}.orientation")
    if integral(waypoint) and waypoint >= 0:
        return int(waypoint)
    if not isinstance(waypoint, str):
        raise LayoutError(f"{where} is {place!r}; expected a waypoint name or index (place.json)")
    return waypoint


def _waypoint(place, where: str, waypoints: Mapping | None, what: str = "slot",
              mapping: str = "a waypoint mapping that names the slot of each index (adapters.waypoints_of)") -> str:
    """The slot (or dock) of a place, through `waypoints` (None: a name is its id, an index is refused)."""
    waypoint = _place(place, where)
    if waypoints is None:
        if isinstance(waypoint, int):
            raise LayoutError(f"{where} is waypoint index {waypoint}; expected a waypoint name, or {mapping}")
        return waypoint
    if waypoint not in waypoints:
        raise LayoutError(f"{where} is waypoint {waypoint!r}; expected one of the layout's {what}s")
    return waypoints[waypoint]


def rmf_slot(message: dict, where: str = "dispatch_task_request", waypoints: Mapping | None = None) -> str:
    """The pallet slot of a dispatch_task_request for a delivery: the waypoint of its pickup place, through
    `waypoints` (a name or an index -> a tasks.yaml id; None: a name is the slot's id)."""
    kind = need(message, "type", where, '"dispatch_task_request"')
    if kind != "dispatch_task_request":
        raise LayoutError(f"{where}.type is {kind!r}; expected \"dispatch_task_request\" (a task for any robot)")
    request = need(message, "request", where, "a task_request")
    category = need(request, "category", f"{where}.request", '"delivery"')
    if category != "delivery":
        raise LayoutError(f"{where}.request.category is {category!r}; expected \"delivery\" (a pickup at a slot)")
    desc = need(request, "description", f"{where}.request", "a delivery description {pickup, dropoff}")
    for part in ("pickup", "dropoff"):
        _payload(need(desc, part, f"{where}.request.description", "{place, payload}"),
                 f"{where}.request.description.{part}")
    for key, ok, expected in (("unix_millis_earliest_start_time", integral, "an integer"),
                              ("unix_millis_request_time", integral, "an integer"),
                              ("requester", lambda v: isinstance(v, str), "a string"),
                              ("fleet_name", lambda v: isinstance(v, str), "a string"),
                              ("priority", lambda v: isinstance(v, dict), "an object"),
                              ("labels", lambda v: isinstance(v, list) and all(isinstance(s, str) for s in v),
                               "a list of strings")):
        if key in request and not ok(request[key]):
            raise LayoutError(f"{where}.request.{key} is {request[key]!r}; expected {expected} (task_request.json)")
    return _waypoint(desc["pickup"]["place"], f"{where}.request.description.pickup.place", waypoints)


def rmf_priority(request: dict, where: str) -> int:
    """The priority class of a task_request: task_request.json's `priority` is "a priority schema supported
    by a fleet", and the fleet adapter supports one, priority_description__binary.json ({type, value 0 or
    1}; github.com/open-rmf/rmf_ros2, rmf_fleet_adapter/src/rmf_fleet_adapter/agv/FleetUpdateHandle.cpp,
    convert: value > 0 is high). Its value is the class; none is 0, as the fleet's low priority. Any other
    object the fleet adapter logs and takes as low: the adapter refuses it."""
    if "priority" not in request:
        return 0
    priority = request["priority"]
    kind, value = (priority.get("type"), priority.get("value")) if isinstance(priority, dict) else (None, None)
    if not isinstance(kind, str) or not integral(value) or value not in (0, 1):
        raise LayoutError(f"{where}.priority is {priority!r}; expected {{\"type\": \"binary\", \"value\": 0 or 1}} "
                          f"(priority_description__binary.json, the fleet adapter's only priority scheme)")
    return int(value)


def rmf_pending(message: dict, where: str = "dispatch_task_request", waypoints: Mapping | None = None,
                docks: Mapping | None = None):
    """A pending entry of a dispatch_task_request: its slot (`rmf_slot`), its priority (`rmf_priority`) and its
    dock, the waypoint of its dropoff place through `docks` (a name or an index -> a tasks.yaml dock id; None:
    a name is the dock's id). A task_request carries no deadline (`unix_millis_earliest_start_time` is the
    earliest start), so no due time."""
    slot = rmf_slot(message, where, waypoints)
    request = message["request"]
    dock = _waypoint(request["description"]["dropoff"]["place"], f"{where}.request.description.dropoff.place",
                     docks, "dock", "a dock mapping that names the dock of each index")
    return pending_entry(slot, priority=rmf_priority(request, f"{where}.request"), dock=dock)


# robot_state.json: the statuses a robot may report; only an idle one is dispatched.
ROBOT_STATUSES = ("uninitialized", "offline", "shutdown", "idle", "charging", "working", "error")


def _is_text(value) -> bool:
    return isinstance(value, str)


def _texts(value) -> bool:
    return isinstance(value, list) and all(isinstance(v, str) for v in value)


def _optional(obj: dict, where: str, schema: str, checks) -> None:
    """Each (key, test, expected) of `checks` whose key `obj` has: its value passes the test."""
    for key, ok, expected in checks:
        if key in obj and not ok(obj[key]):
            raise LayoutError(f"{where}.{key} is {obj[key]!r}; expected {expected} ({schema})")


def _object(value, where: str, schema: str) -> dict:
    if not isinstance(value, dict):
        raise LayoutError(f"{where} is {value!r}; expected an object ({schema})")
    return value


def rmf_robot_state(state, where: str) -> dict:
    """`state` checked whole against robot_state.json (and the location_2D.json and commission.json it
    refers to): every field it has of the type the schema says, battery a state of charge 0-1. The schema
    requires none of them; what the adapter needs (status, location) `from_open_rmf` requires."""
    _object(state, where, "robot_state.json")
    _optional(state, where, "robot_state.json", (
        ("name", _is_text, "a string"), ("status", lambda v: v in ROBOT_STATUSES, f"one of {list(ROBOT_STATUSES)}"),
        ("task_id", _is_text, "a string"), ("unix_millis_time", integral, "an integer"),
        ("battery", lambda v: not isinstance(v, bool) and isinstance(v, (int, float)) and 0 <= v <= 1,
         "a state of charge from 0.0 (depleted) to 1.0 (fully charged)"),
        ("issues", lambda v: isinstance(v, list), "a list of issues"),
        ("location", lambda v: isinstance(v, dict), "a location {map, x, y, yaw}"),
        ("commission", lambda v: isinstance(v, dict), "a commission object"),
        ("mutex_groups", lambda v: isinstance(v, dict), "an object {locked, requesting}")))
    if "location" in state:
        location = state["location"]
        for key, expected in (("map", "the map's name"), ("x", "x in metres"), ("y", "y in metres"), ("yaw", "yaw in radians")):
            need(location, key, f"{where}.location", f"{expected} (location_2D.json)")
        _optional(location, f"{where}.location", "location_2D.json", [("map", _is_text, "a string")] + [
            (k, lambda v: not isinstance(v, bool) and isinstance(v, (int, float)), "a number") for k in ("x", "y", "yaw")])
    for i, issue in enumerate(state.get("issues", [])):
        _optional(_object(issue, f"{where}.issues[{i}]", "robot_state.json issue"), f"{where}.issues[{i}]",
                  "robot_state.json issue", (("category", _is_text, "a string"),
                                             ("detail", lambda v: isinstance(v, (dict, list, str)), "an object, a list or a string")))
    _optional(state.get("commission", {}), f"{where}.commission", "commission.json",
              [(k, lambda v: isinstance(v, bool), "true or false") for k in ("dispatch_tasks", "direct_tasks", "idle_behavior")])
    _optional(state.get("mutex_groups", {}), f"{where}.mutex_groups", "robot_state.json",
              [(k, _texts, "a list of strings") for k in ("locked", "requesting")])
    return state


def robot_position(state: dict, robot: str, map_name: str) -> tuple[float, float]:
    """(x, y) metres of a checked robot_state's location, which must be on the layout's map `map_name`."""
    location = need(state, "location", f"robot {robot}", "a location {map, x, y, yaw}")
    if location["map"] != map_name:
        raise LayoutError(f"robot {robot}.location.map is {location['map']!r}; expected {map_name!r} (the layout's map)")
    x, y = (number(location[k], f"robot {robot}.location.{k}") for k in ("x", "y"))
    number(location["yaw"], f"robot {robot}.location.yaw")
    return x, y


def from_open_rmf(fleet_state: dict, robot: str, requests: list[dict], heading_to: dict[str, str], *,
                  map_name: str, waypoints: Mapping | None = None, docks: Mapping | None = None) -> dict:
    """The dispatch state for `robot` of `fleet_state` (rmf_api_msgs fleet_state; the robot's state checked
    whole, `rmf_robot_state`), idle on the layout's map `map_name` and commissioned for direct tasks,
    choosing among the pending dispatch_task_requests `requests` (`rmf_pending`; `waypoints` and `docks` as
    there); `heading_to` maps each other robot to its slot. The robot's `battery`, when it reports one, is
    the vehicle's."""
    _object(fleet_state, "fleet_state", "fleet_state.json")
    _optional(fleet_state, "fleet_state", "fleet_state.json", [("name", _is_text, "a string")])
    robots = _object(need(fleet_state, "robots", "fleet_state", "robots {name: robot_state}"),
                     "fleet_state.robots", "fleet_state.json")
    state = rmf_robot_state(need(robots, robot, "fleet_state.robots", f"the state of robot {robot!r}"), f"robot {robot}")
    status = need(state, "status", f"robot {robot}", f'a status ("{ROBOT_READY}" to be dispatched)')
    if status != ROBOT_READY:
        raise LayoutError(f"robot {robot}: status is {status!r}; expected \"{ROBOT_READY}\" (a robot that is "
                          f"working, charging, offline or in error takes no task)")
    if state.get("commission", {}).get("direct_tasks") is False:
        raise LayoutError(f"robot {robot}.commission.direct_tasks is false; expected true (the fleet adapter "
                          f"refuses it a direct task: Uncommissioned)")
    x, y = robot_position(state, robot, map_name)
    vehicle = {"x": x, "y": y, **({"battery": float(state["battery"])} if "battery" in state else {})}
    return {"vehicle": vehicle,
            "pending": [rmf_pending(r, f"requests[{i}]", waypoints, docks) for i, r in enumerate(requests)],
            "destinations": others_heading_to(heading_to, robot)}
