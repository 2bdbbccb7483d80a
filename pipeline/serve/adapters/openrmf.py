"""The Open-RMF adapter: a fleet_state and pending task requests in, a dispatch state out, and the answer
back as the request that gives the chosen task to the free robot (docs/serve.md).

Read in github.com/open-rmf/rmf_api_msgs, rmf_api_msgs/schemas/: a `fleet_state` holds `robots`
{name: robot_state}, each with a `status` and a `location` (location_2D: map, x, y, yaw; metres, radians);
a `dispatch_task_request` is {type, request: task_request {category, description, ...}}; a
`robot_task_request` is {type, robot, fleet, request}; each goes as JSON text in an rmf_task_msgs
`ApiRequest` {json_msg, request_id} and is answered by an `ApiResponse` {type, json_msg, request_id}
(github.com/open-rmf/rmf_internal_msgs) whose json_msg is a robot_task_response. The task is a "delivery"
(github.com/open-rmf/rmf_ros2, rmf_fleet_adapter/schemas/task_description__delivery.json: pickup and
dropoff, each a payload transfer with a `place` and a `payload`); `place.json` names a waypoint of the
navigation graph by name or by index, and `waypoints` maps either to a slot.
"""
from __future__ import annotations

import json
from collections.abc import Mapping

from ...config import LayoutError
from .common import integral, need, number, others_heading_to, text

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


def from_open_rmf(fleet_state: dict, robot: str, requests: list[dict], heading_to: dict[str, str], *,
                  map_name: str, waypoints: Mapping | None = None) -> dict:
    """The dispatch state for `robot` of `fleet_state` (rmf_api_msgs fleet_state), idle on the layout's map
    `map_name`, choosing among the pending dispatch_task_requests `requests`; `heading_to` maps each other
    robot to its slot; `waypoints` as in `rmf_slot`."""
    robots = need(fleet_state, "robots", "fleet_state", "robots {name: robot_state}")
    state = need(robots, robot, "fleet_state.robots", f"the state of robot {robot!r}")
    status = need(state, "status", f"robot {robot}", f'a status ("{ROBOT_READY}" to be dispatched)')
    if status != ROBOT_READY:
        raise LayoutError(f"robot {robot}: status is {status!r}; expected \"{ROBOT_READY}\" (a robot that is "
                          f"working, charging, offline or in error takes no task)")
    location = need(state, "location", f"robot {robot}", "a location {map, x, y, yaw}")
    on_map = need(location, "map", f"robot {robot}.location", f"the map name {map_name!r}")
    if on_map != map_name:
        raise LayoutError(f"robot {robot}.location.map is {on_map!r}; expected {map_name!r} (the layout's map)")
    x = number(need(location, "x", f"robot {robot}.location", "x in metres"), f"robot {robot}.location.x")
    y = number(need(location, "y", f"robot {robot}.location", "y in metres"), f"robot {robot}.location.y")
    number(need(location, "yaw", f"robot {robot}.location", "yaw in radians"), f"robot {robot}.location.yaw")
    return {"vehicle": {"x": x, "y": y},
            "pending": [rmf_slot(r, f"requests[{i}]", waypoints) for i, r in enumerate(requests)],
            "destinations": others_heading_to(heading_to, robot)}


def to_open_rmf(message: dict, fleet: str, robot: str) -> dict:
    """The chosen dispatch_task_request as a robot_task_request for `robot`, which RMF assigns to that robot
    directly, with no bidding among fleets; `api_request` puts it in its envelope."""
    return {"type": "robot_task_request", "fleet": fleet, "robot": robot, "request": message["request"]}


def api_request(message: dict, request_id: str) -> dict:
    """An rmf_task_msgs ApiRequest carrying `message` as JSON text, for the ROS 2 topic `task_api_requests`
    (rmf_ros2: rmf_fleet_adapter/StandardNames.hpp). `request_id` must be unique (a UUID, say)."""
    return {"json_msg": json.dumps(message), "request_id": text(request_id, "request_id", "a unique id")}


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
        answer = json.loads(need(response, "json_msg", f"ApiResponse {request_id}", "the response as JSON text"))
    except (TypeError, ValueError):
        raise LayoutError(f"ApiResponse {request_id}: json_msg is not JSON text; expected a robot_task_response") from None
    if not isinstance(answer, dict) or answer.get("success") is not True:
        errors = answer.get("errors") if isinstance(answer, dict) else answer
        raise LayoutError(f"ApiResponse {request_id}: RMF refused the task: {json.dumps(errors)[:300]}")
    return need(answer, "state", f"ApiResponse {request_id}", "the task_state")
