"""Fleet-manager adapters: the messages of openTCS and Open-RMF in, a `POST /v1/dispatch` state out, and
the answer back as the messages that assign the chosen task to the free vehicle (docs/serve.md).

Pure functions over JSON-ready dicts; the HTTP or ROS 2 calls stay with the caller. Each schema named
below is the one read in the fleet manager's own repository; copies of them, with their licences and
upstream commits, are in tests/specs/, and tests/test_adapters.py validates every message read or
written here against them.
- openTCS kernel web API v8 (github.com/openTCS/opentcs,
  opentcs-documentation/src/docs/service-web-api-v8/): a `Vehicle` (schemas/objects-states/vehicle.yaml)
  gives the free vehicle's `pose.position`, a `Triple` {x, y, z} of integers in millimetres
  (schemas/objects-states/common.yaml; Pose.java: "in mm"); a `TransportOrderInput`
  (paths/transport-orders.yaml) is the order body, its `destinations` a list of {locationName, operation}.
  The kernel answers the creation with the `TransportOrder` it made, whose `name` is the one to use from
  then on: with `incompleteName` it appended a generated suffix to the name sent. One openTCS location
  per pallet slot, named by its tasks.yaml id.
- Open-RMF (github.com/open-rmf/rmf_api_msgs, rmf_api_msgs/schemas/): a `fleet_state` holds
  `robots` {name: robot_state}, each with a `status` and a `location` (location_2D: map, x, y, yaw; metres,
  radians); a `dispatch_task_request` is {type, request: task_request {category, description, ...}}; a
  `robot_task_request` is {type, robot, fleet, request}; each goes as JSON text in an rmf_task_msgs
  `ApiRequest` {json_msg, request_id} and is answered by an `ApiResponse` {type, json_msg, request_id}
  (github.com/open-rmf/rmf_internal_msgs) whose json_msg is a robot_task_response. The task is a
  "delivery" (github.com/open-rmf/rmf_ros2, rmf_fleet_adapter/schemas/task_description__delivery.json:
  pickup and dropoff, each a payload transfer with a `place` and a `payload`); `place.json` names a
  waypoint of the navigation graph by name or by index, and `waypoints` maps either to a slot.

What neither message carries, the adapter keeps: which slot each other vehicle is heading to (its
`destinations`), as the slot of the order it was last given until that order finished.
"""
from __future__ import annotations

import json
import math
from collections.abc import Mapping
from urllib.parse import quote

from ..config import LayoutError

# openTCS plant-model coordinates are integer millimetres; the layout's map.yaml frame is metres.
MM = 0.001


def _need(obj, key: str, where: str, expected: str):
    if not isinstance(obj, dict) or key not in obj:
        raise LayoutError(f"{where}: no {key!r}; expected {expected}")
    return obj[key]


def _number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise LayoutError(f"{where} is {value!r}; expected a number")
    return float(value)


def _millimetres(value, where: str) -> int:
    """An openTCS Triple coordinate: an integer (JSON Schema counts 3000.0 as one), in mm."""
    number = _number(value, where)
    if not number.is_integer():
        raise LayoutError(f"{where} is {value!r}; expected an integer number of millimetres (openTCS Triple)")
    return int(number)


def _text(value, where: str, expected: str) -> str:
    if not isinstance(value, str) or not value:
        raise LayoutError(f"{where} is {value!r}; expected {expected}")
    return value


# ---------------------------------------------------------------- openTCS

# TransportOrderInput and DestinationOrder (paths/transport-orders.yaml) allow these keys only
# (additionalProperties: false), each of this JSON type; "map" is an object of strings, "strings" a list of them.
ORDER_KEYS = {"incompleteName": bool, "dispensable": bool, "deadline": str, "intendedVehicle": str,
              "peripheralReservationToken": str, "wrappingSequence": str, "type": str, "destinations": list,
              "properties": "map", "dependencies": "strings"}
DESTINATION_KEYS = {"locationName": str, "operation": str, "properties": "map"}


def _fields(obj, keys: dict, where: str, what: str) -> None:
    """`obj` an object whose keys are among `keys`, each value of its type (bool is no str, nor int)."""
    if not isinstance(obj, dict):
        raise LayoutError(f"{where} is {obj!r}; expected a {what} object")
    for key, value in obj.items():
        kind = keys.get(key)
        if kind is None:
            raise LayoutError(f"{where}: unknown key {key!r}; expected one of {sorted(keys)} ({what})")
        if kind == "map":
            ok = isinstance(value, dict) and all(isinstance(v, str) for v in value.values())
        elif kind == "strings":
            ok = isinstance(value, list) and all(isinstance(v, str) for v in value)
        else:
            ok = isinstance(value, kind)
        if not ok:
            expected = {"map": "an object of strings", "strings": "a list of strings"}.get(kind, getattr(kind, "__name__", kind))
            raise LayoutError(f"{where}.{key} is {value!r}; expected {expected} ({what})")


def opentcs_slot(order: dict, where: str = "transport order") -> str:
    """The pallet slot of a TransportOrderInput: the location of its first destination (the pickup)."""
    dests = _need(order, "destinations", where, "a list of {locationName, operation} (TransportOrderInput)")
    if not isinstance(dests, list) or not dests:
        raise LayoutError(f"{where}.destinations is {dests!r}; expected at least one {{locationName, operation}}")
    _fields(order, ORDER_KEYS, where, "TransportOrderInput")
    for i, dest in enumerate(dests):
        _need(dest, "locationName", f"{where}.destinations[{i}]", "the location's name (a tasks.yaml id)")
        _need(dest, "operation", f"{where}.destinations[{i}]", 'the operation there ("Load cargo")')
        _fields(dest, DESTINATION_KEYS, f"{where}.destinations[{i}]", "DestinationOrder")
    return dests[0]["locationName"]


def from_opentcs(vehicle: dict, orders: list[dict], heading_to: dict[str, str]) -> dict:
    """The dispatch state for openTCS `vehicle` (a v8 Vehicle, procState IDLE) choosing among the pending
    TransportOrderInputs `orders`; `heading_to` maps each other vehicle's name to the slot of its order."""
    name = _text(_need(vehicle, "name", "vehicle", "the vehicle's name"), "vehicle.name", "the vehicle's name")
    pose = _need(vehicle, "pose", f"vehicle {name}", "a pose {position: {x, y, z}, orientationAngle}")
    position = pose.get("position") if isinstance(pose, dict) else None
    if not isinstance(position, dict):
        raise LayoutError(f"vehicle {name}: pose.position is {position!r}; expected {{x, y, z}} in mm "
                          f"(a vehicle whose position is unknown cannot be dispatched)")
    x, y = (_millimetres(_need(position, k, f"vehicle {name}.pose.position", f"{k} in mm"),
                         f"vehicle {name}.pose.position.{k}") for k in ("x", "y"))
    return {"vehicle": {"x": x * MM, "y": y * MM},
            "pending": [opentcs_slot(o, f"orders[{i}]") for i, o in enumerate(orders)],
            "destinations": [slot for other, slot in sorted(heading_to.items()) if other != name]}


def to_opentcs(order_name: str, order: dict, vehicle: str) -> tuple[str, str, dict]:
    """The kernel call that creates `order` for `vehicle`: (method, path under /v8, JSON body). Its answer,
    the TransportOrder made, goes to `opentcs_assignment` for the second call."""
    body = {**order, "intendedVehicle": vehicle}
    return "POST", f"/transportOrders/{quote(order_name, safe='')}", body


def opentcs_assignment(created: dict, vehicle: str) -> tuple[str, str, None]:
    """The call that assigns the order the kernel `created` (its answer to `to_opentcs`'s call) to its
    intended vehicle now, before the kernel's own dispatcher could choose another one. The path names the
    order by the name in the answer: with `incompleteName` the kernel appended a suffix to the one sent."""
    name = _text(_need(created, "name", "created transport order", "the name the kernel gave the order"),
                 "created transport order.name", "the order's name")
    intended = created.get("intendedVehicle")
    if intended != vehicle:
        raise LayoutError(f"transport order {name}: intendedVehicle is {intended!r}; expected {vehicle!r} "
                          f"(the kernel did not take the vehicle the order was created for)")
    return "POST", f"/transportOrders/{quote(name, safe='')}/immediateAssignment", None


# ---------------------------------------------------------------- Open-RMF

ROBOT_READY = "idle"          # robot_state.status of a robot that may be given a task


def waypoints_of(task_ids) -> dict:
    """The layout's own waypoint mapping: each slot by its tasks.yaml id, and by its index in tasks.yaml
    (a navigation graph drawn from the layout, one waypoint per slot in tasks.yaml order)."""
    return {**{i: t for i, t in enumerate(task_ids)}, **{t: t for t in task_ids}}


def _payload(transfer, where: str) -> None:
    """event_description__payload_transfer.json: {place, payload, handler?}, payload one component
    {sku, quantity, compartment?} or a list of them."""
    _place(_need(transfer, "place", where, "a place (a waypoint name or index, or {waypoint, orientation})"),
           f"{where}.place")
    if "handler" in transfer and not isinstance(transfer["handler"], str):
        raise LayoutError(f"{where}.handler is {transfer['handler']!r}; expected a string")
    payload = _need(transfer, "payload", where, "a payload {sku, quantity} or a list of them")
    for i, part in enumerate(payload if isinstance(payload, list) else [payload]):
        at = f"{where}.payload" + (f"[{i}]" if isinstance(payload, list) else "")
        if not isinstance(_need(part, "sku", at, "the item's sku"), str):
            raise LayoutError(f"{at}.sku is {part['sku']!r}; expected a string")
        quantity = _need(part, "quantity", at, "a quantity (an integer >= 0)")
        if isinstance(quantity, bool) or not _integral(quantity) or quantity < 0:
            raise LayoutError(f"{at}.quantity is {quantity!r}; expected an integer >= 0")
        if "compartment" in part and not isinstance(part["compartment"], str):
            raise LayoutError(f"{at}.compartment is {part['compartment']!r}; expected a string")


def _integral(value) -> bool:
    """An integer as JSON Schema counts one: 3 or 3.0, never true."""
    return not isinstance(value, bool) and (isinstance(value, int) or (isinstance(value, float) and value.is_integer()))


def _place(place, where: str):
    """place.json: a waypoint (a name, or an index >= 0), or {waypoint, orientation}; the waypoint."""
    waypoint = _need(place, "waypoint", where, "a waypoint") if isinstance(place, dict) else place
    if isinstance(place, dict) and "orientation" in place:
        _number(place["orientation"], f"{where}.orientation")
    if _integral(waypoint) and waypoint >= 0:
        return int(waypoint)
    if not isinstance(waypoint, str):
        raise LayoutError(f"{where} is {place!r}; expected a waypoint name or index (place.json)")
    return waypoint


def _waypoint(place, where: str, waypoints: Mapping | None) -> str:
    """The slot of a pickup place, through `waypoints` (None: a name is the slot's id, an index is refused)."""
    waypoint = _place(place, where)
    if waypoints is None:
        if isinstance(waypoint, int):
            raise LayoutError(f"{where} is waypoint index {waypoint}; expected a waypoint name, or a waypoint "
                              f"mapping that names the slot of each index (adapters.waypoints_of)")
        return waypoint
    if waypoint not in waypoints:
        raise LayoutError(f"{where} is waypoint {waypoint!r}; expected one of the layout's slots")
    return waypoints[waypoint]


def rmf_slot(message: dict, where: str = "dispatch_task_request", waypoints: Mapping | None = None) -> str:
    """The pallet slot of a dispatch_task_request for a delivery: the waypoint of its pickup place, through
    `waypoints` (a name or an index -> a tasks.yaml id; None: a name is the slot's id)."""
    kind = _need(message, "type", where, '"dispatch_task_request"')
    if kind != "dispatch_task_request":
        raise LayoutError(f"{where}.type is {kind!r}; expected \"dispatch_task_request\" (a task for any robot)")
    request = _need(message, "request", where, "a task_request")
    category = _need(request, "category", f"{where}.request", '"delivery"')
    if category != "delivery":
        raise LayoutError(f"{where}.request.category is {category!r}; expected \"delivery\" (a pickup at a slot)")
    desc = _need(request, "description", f"{where}.request", "a delivery description {pickup, dropoff}")
    for part in ("pickup", "dropoff"):
        _payload(_need(desc, part, f"{where}.request.description", "{place, payload}"),
                 f"{where}.request.description.{part}")
    for key, ok, expected in (("unix_millis_earliest_start_time", _integral, "an integer"),
                              ("unix_millis_request_time", _integral, "an integer"),
                              ("requester", lambda v: isinstance(v, str), "a string"),
                              ("fleet_name", lambda v: isinstance(v, str), "a string"),
                              ("priority", lambda v: isinstance(v, dict), "an object"),
                              ("labels", lambda v: isinstance(v, list) and all(isinstance(s, str) for s in v),
                               "a list of strings")):
        if key in request and not ok(request[key]):
            raise LayoutError(f"{where}.request.{key} is {request[key]!r}; expected {expected} (task_request.json)")
    return _waypoint(desc["pickup"]["place"], f"{where}.request.description.pickup.place", waypoints)


def from_open_rmf(fleet_state: dict, robot: str, requests: list[dict], heading_to: dict[str, str], *,
                  map_name: str, waypoints: Mapping | None = None) -> dict:
    """The dispatch state for `robot` of `fleet_state` (rmf_api_msgs fleet_state), idle on the layout's map
    `map_name`, choosing among the pending dispatch_task_requests `requests`; `heading_to` maps each other
    robot to its slot; `waypoints` as in `rmf_slot`."""
    robots = _need(fleet_state, "robots", "fleet_state", "robots {name: robot_state}")
    state = _need(robots, robot, "fleet_state.robots", f"the state of robot {robot!r}")
    status = _need(state, "status", f"robot {robot}", f'a status ("{ROBOT_READY}" to be dispatched)')
    if status != ROBOT_READY:
        raise LayoutError(f"robot {robot}: status is {status!r}; expected \"{ROBOT_READY}\" (a robot that is "
                          f"working, charging, offline or in error takes no task)")
    location = _need(state, "location", f"robot {robot}", "a location {map, x, y, yaw}")
    on_map = _need(location, "map", f"robot {robot}.location", f"the map name {map_name!r}")
    if on_map != map_name:
        raise LayoutError(f"robot {robot}.location.map is {on_map!r}; expected {map_name!r} (the layout's map)")
    x = _number(_need(location, "x", f"robot {robot}.location", "x in metres"), f"robot {robot}.location.x")
    y = _number(_need(location, "y", f"robot {robot}.location", "y in metres"), f"robot {robot}.location.y")
    _number(_need(location, "yaw", f"robot {robot}.location", "yaw in radians"), f"robot {robot}.location.yaw")
    return {"vehicle": {"x": x, "y": y},
            "pending": [rmf_slot(r, f"requests[{i}]", waypoints) for i, r in enumerate(requests)],
            "destinations": [slot for other, slot in sorted(heading_to.items()) if other != robot]}


def to_open_rmf(message: dict, fleet: str, robot: str) -> dict:
    """The chosen dispatch_task_request as a robot_task_request for `robot`, which RMF assigns to that robot
    directly, with no bidding among fleets; `api_request` puts it in its envelope."""
    return {"type": "robot_task_request", "fleet": fleet, "robot": robot, "request": message["request"]}


def api_request(message: dict, request_id: str) -> dict:
    """An rmf_task_msgs ApiRequest carrying `message` as JSON text, for the ROS 2 topic `task_api_requests`
    (rmf_ros2: rmf_fleet_adapter/StandardNames.hpp). `request_id` must be unique (a UUID, say)."""
    return {"json_msg": json.dumps(message), "request_id": _text(request_id, "request_id", "a unique id")}


API_ACKNOWLEDGE, API_RESPONDING = 1, 2    # ApiResponse.type: TYPE_ACKNOWLEDGE, TYPE_RESPONDING


def read_api_response(response: dict, request_id: str) -> dict | None:
    """The robot_task_response of an ApiResponse from `task_api_responses` answering `request_id`: its
    task_state when RMF took the task; None for an acknowledgement or another request's answer. A refusal
    (success false) is a LayoutError with RMF's errors."""
    if not isinstance(response, dict) or response.get("request_id") != request_id:
        return None
    kind = response.get("type")
    if kind == API_ACKNOWLEDGE:
        return None
    if kind != API_RESPONDING:
        raise LayoutError(f"ApiResponse {request_id}: type is {kind!r}; expected {API_RESPONDING} (TYPE_RESPONDING)")
    try:
        answer = json.loads(_need(response, "json_msg", f"ApiResponse {request_id}", "the response as JSON text"))
    except (TypeError, ValueError):
        raise LayoutError(f"ApiResponse {request_id}: json_msg is not JSON text; expected a robot_task_response") from None
    if not isinstance(answer, dict) or answer.get("success") is not True:
        errors = answer.get("errors") if isinstance(answer, dict) else answer
        raise LayoutError(f"ApiResponse {request_id}: RMF refused the task: {json.dumps(errors)[:300]}")
    return _need(answer, "state", f"ApiResponse {request_id}", "the task_state")
