"""The Open-RMF adapter's writing side: a dispatch answer as what the fleet adapter takes for the free robot,
a direct task request for a task (in its ApiRequest envelope) or a charging assignment for a charge, and
the reading of RMF's answer (docs/serve.md). The reading side is in `openrmf`.

A charge: Open-RMF's task API has no category a request can name to send a robot to charge. The fleet
adapter (github.com/open-rmf/rmf_ros2 at 9dedd0f7) registers its ChargeBattery task for activation only
(rmf_fleet_adapter/src/rmf_fleet_adapter/agv/FleetUpdateHandle.cpp: tasks::add_charge_battery, with no
deserializer, where add_delivery, add_patrol, add_clean and add_compose have one), and plans it by itself:
when a robot's battery would fall below the fleet's recharge threshold, or as the idle behaviour of a fleet
whose finishing request is "charge". What it takes from outside is which charger a robot uses: an rmf_fleet_msgs
ChargingAssignments on the topic `charging_assignments` (StandardNames.hpp; as rmf_charging_schedule sends
it), which sets the robot's charging waypoint (update_charging_assignments); a ChargeBattery under way, the
idle one included, heads there at once (tasks/ChargeBattery.cpp, observe_charging_change).
"""
from __future__ import annotations

import json
from collections.abc import Mapping

from ...config import LayoutError
from .common import answer_choice, need, text
from .openrmf import rmf_slot

TASK_TOPIC, CHARGING_TOPIC = "task_api_requests", "charging_assignments"     # rmf_fleet_adapter/StandardNames.hpp
MODE_CHARGE, MODE_WAIT = 0, 1              # rmf_fleet_msgs/ChargingAssignment: charge there, or only wait there


def to_open_rmf_charge(charger: str, fleet: str, robot: str, chargers: Mapping | None = None) -> dict:
    """The rmf_fleet_msgs/ChargingAssignments that makes `charger` (a tasks.yaml `chargers` id) the charging
    waypoint of `robot` of `fleet`: {fleet_name, assignments: [{robot_name, waypoint_name, mode}]}, mode
    MODE_CHARGE. `chargers` maps a charger id to its waypoint's name (None, or an id not in it: the
    waypoint is named by the id)."""
    waypoint = (chargers or {}).get(charger, charger)
    for value, where in ((fleet, "fleet"), (robot, "robot"), (waypoint, f"the waypoint of charger {charger!r}")):
        text(value, where, "a name")
    return {"fleet_name": fleet, "assignments": [{"robot_name": robot, "waypoint_name": waypoint, "mode": MODE_CHARGE}]}


def open_rmf_call(answer: dict, requests: list[dict], fleet: str, robot: str, *, waypoints: Mapping | None = None,
                  chargers: Mapping | None = None) -> tuple[str, dict]:
    """(ROS 2 topic, message) for what the service `answer`ed for `robot` of `fleet`: the robot_task_request of
    the pending dispatch_task_request whose pickup is the answer's task (`waypoints` as in `rmf_slot`), for
    `task_api_requests` in an ApiRequest (`api_request`); or the ChargingAssignments of the answer's charger
    (`to_open_rmf_charge`) for `charging_assignments`."""
    kind, chosen = answer_choice(answer)
    if kind == "charge":
        return CHARGING_TOPIC, to_open_rmf_charge(chosen, fleet, robot, chargers)
    for i, message in enumerate(requests):
        if rmf_slot(message, f"requests[{i}]", waypoints) == chosen:
            return TASK_TOPIC, to_open_rmf(message, fleet, robot)
    raise LayoutError(f"answer.task is {chosen!r}; expected the slot of one of the pending requests")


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
