"""The Open-RMF adapter for the fleet call (POST /v1/assign, docs/serve.md): a fleet_state, the pending and the
dispatched task requests in, the fleet request out, and the answer back as the task API messages that carry it
out, including the cancellation and re-request of a task whose robot is still driving empty to its pickup.

Read in github.com/open-rmf/rmf_ros2 (rmf_fleet_adapter/src/rmf_fleet_adapter/TaskManager.cpp, at the vendored
schemas' snapshot): a `cancel_task_request` {type, task_id, labels} is handled by every robot's TaskManager and
answered, with a simple success response, only by the one that holds the task, as its active task (cancelled
where it is) or in its queues (dropped); a `robot_task_request` for a robot busy with another task waits in its
direct queue. Neither a fleet_state nor a robot_state says whether a robot's task is still before its pickup
(its task_state's phases do): the integration keeps which robots drive empty to which request, as it keeps
`heading_to`, and passes them as `driving`.

Parking (the answer's `park`, with `park: true`): a robot_task_request of a composed task (category "compose",
which a fleet accepts by default: rmf_fleet_adapter/src/rmf_fleet_adapter/tasks/Compose.cpp) with one phase, a
`go_to_place` activity to the waypoint of `parks` nearest the parking cell. To RMF a parking robot is busy with
that task, so the integration keeps which robots park (`parking`: robot -> the task's booking id), as it keeps
`driving`: they are free to the matching, and a task given to one cancels its parking first.
"""
from __future__ import annotations

from collections.abc import Mapping

from ...config import LayoutError
from .common import nearest_place, need, text
from .openrmf import ROBOT_READY, rmf_robot_state, rmf_slot, robot_position
from .openrmf_orders import TASK_TOPIC, to_open_rmf

CANCEL_LABEL = "reassigned"          # the cancellation's label, for RMF's logs and dashboards
PARK_CATEGORY = "park"               # the composed parking task's category, as operators see it
UNPARK_LABEL = "parking ended"       # the label of a parking task's cancellation


def from_open_rmf_fleet(fleet_state: dict, requests: list[dict], driving: Mapping[str, dict],
                        heading_to: Mapping[str, str], *, map_name: str, waypoints: Mapping | None = None,
                        held_s: Mapping[str, float] | None = None, parking: Mapping[str, str] | None = None) -> dict:
    """The POST /v1/assign request of an Open-RMF fleet: each robot of `fleet_state` that is idle, or in
    `parking` (robot -> the booking id of the parking task it is on), and commissioned for direct tasks is free
    (its location on `map_name`); each robot in `driving` (robot -> the
    dispatch_task_request it drives empty to, its pickup not started) drives empty to that request's pickup,
    `held_s` its seconds since that task was given (default: long ago); the slots in `heading_to` of the
    other robots (loaded, picking) are the destinations; the pending `requests` are the tasks."""
    robots = need(fleet_state, "robots", "fleet_state", "robots {name: robot_state}")
    if not isinstance(robots, dict):
        raise LayoutError(f"fleet_state.robots is {robots!r}; expected an object {{name: robot_state}}")
    vehicles, inside = [], set()
    for name, state in robots.items():
        rmf_robot_state(state, f"robot {name}")
        if name in driving:
            x, y = robot_position(state, name, map_name)
            slot = rmf_slot(driving[name], f"driving[{name!r}]", waypoints)
            held = (held_s or {}).get(name)
            vehicles.append({"id": name, "x": x, "y": y, "task": slot, **({} if held is None else {"held_s": held})})
        elif ((state.get("status") == ROBOT_READY or name in (parking or {}))
              and state.get("commission", {}).get("direct_tasks") is not False):
            x, y = robot_position(state, name, map_name)
            vehicles.append({"id": name, "x": x, "y": y})
        else:
            continue
        inside.add(name)
    missing = sorted(set(driving) - set(robots))
    if missing:
        raise LayoutError(f"driving names robot {missing[0]!r}; expected a robot of fleet_state.robots")
    return {"vehicles": vehicles, "pending": [rmf_slot(r, f"requests[{i}]", waypoints) for i, r in enumerate(requests)],
            "destinations": [slot for name, slot in sorted(heading_to.items()) if name not in inside]}


def to_open_rmf_fleet(answer: dict, requests: list[dict], driving: Mapping[str, dict], task_ids: Mapping[str, str],
                      fleet: str, *, waypoints: Mapping | None = None, parks: Mapping[str, tuple] | None = None,
                      parking: Mapping[str, str] | None = None) -> list[tuple[str, dict]]:
    """(ROS 2 topic, message) pairs that carry out a POST /v1/assign `answer` for the fleet `from_open_rmf_fleet`
    read, in order: a cancel_task_request of each reassigned robot's task (`task_ids`: robot -> the booking id
    of the task it drives to), then a robot_task_request for each assignment that is not a robot keeping its
    task (a pending request, or a cancelled one requested again for its new robot; a robot in `parking` has its
    parking task cancelled first), and with `parks` (waypoint name -> (x, y) metres on the map) a parking task
    for each robot the answer parks that is not parking already. Each goes in an ApiRequest (`api_request`) on
    `task_api_requests`."""
    moved = sorted(r["vehicle"] for r in answer["reassigned"])
    out, freed = [], {}
    for robot in moved:
        request = need(driving, robot, "driving", f"the request robot {robot} drove to (it is reassigned)")
        task_id = text(need(task_ids, robot, "task_ids", f"the booking id of robot {robot}'s task"),
                       f"task_ids[{robot!r}]", "a booking id")
        freed[rmf_slot(request, f"driving[{robot!r}]", waypoints)] = request
        out.append((TASK_TOPIC, {"type": "cancel_task_request", "task_id": task_id, "labels": [CANCEL_LABEL]}))
    waiting = {rmf_slot(r, f"requests[{i}]", waypoints): r for i, r in enumerate(requests)}
    given, parked, parking = set(), set(), parking or {}
    for a in answer["assignments"]:
        task, robot = a.get("task"), a["vehicle"]
        if task is None:
            if a.get("park") and parks is not None and robot not in parking:
                out.append((TASK_TOPIC, park_request(robot, a["park"], parks, parked, fleet)))
            continue
        if robot in driving and robot not in moved:
            continue                                # it keeps the task it drives to
        if robot in parking:                        # its parking ends first
            out.append((TASK_TOPIC, {"type": "cancel_task_request", "task_id": parking[robot],
                                     "labels": [UNPARK_LABEL]}))
        source = waiting.get(task) or freed.get(task)
        if source is None:
            raise LayoutError(f"answer.assignments: task {task!r} for {robot}; expected the pickup of a pending "
                              f"or a cancelled request")
        out.append((TASK_TOPIC, to_open_rmf(source, fleet, robot)))
        given.add(task)
    lost = sorted(set(freed) - given)
    if lost:
        raise LayoutError(f"answer.assignments: no robot for {lost[0]!r}, whose task a reassignment cancels; "
                          f"expected each cancelled task's pickup assigned again")
    return out


def park_request(robot: str, park: dict, parks: Mapping[str, tuple], taken: set[str], fleet: str) -> dict:
    """The robot_task_request that parks `robot` at the waypoint of `parks` nearest the answer's `park` {x, y}
    (metres), not given to another robot in this answer (`taken`, to which it is added)."""
    phase = {"activity": {"category": "go_to_place",
                          "description": nearest_place(parks, park, taken, f"robot {robot}", "parking waypoint")}}
    return {"type": "robot_task_request", "fleet": fleet, "robot": robot,
            "request": {"category": "compose", "description": {"category": PARK_CATEGORY, "phases": [phase]}}}
