"""Fleet-manager adapters: the messages of openTCS and Open-RMF in, a `POST /v1/dispatch` state out, and
the answer back as the message that assigns the chosen task to the free vehicle (docs/serve.md).

Pure functions over JSON-ready dicts; the HTTP or ROS 2 calls stay with the caller. Each schema named
below is the one read in the fleet manager's own repository:
- openTCS kernel web API v8 (github.com/openTCS/opentcs,
  opentcs-documentation/src/docs/service-web-api-v8/): a `Vehicle` (schemas/objects-states/vehicle.yaml)
  gives the free vehicle's `pose.position` {x, y, z}, integers in millimetres (Pose.java: "in mm");
  a `TransportOrderInput` (paths/transport-orders.yaml) is the order body, its `destinations` a list of
  {locationName, operation}. One openTCS location per pallet slot, named by its tasks.yaml id.
- Open-RMF (github.com/open-rmf/rmf_api_msgs, rmf_api_msgs/schemas/): a `fleet_state` holds
  `robots` {name: robot_state}, each with `location` (location_2D: map, x, y, yaw; metres, radians);
  a `dispatch_task_request` is {type, request: task_request {category, description, ...}}; a
  `robot_task_request` is {type, robot, fleet, request}. The task is a "delivery"
  (github.com/open-rmf/rmf_ros2, rmf_fleet_adapter/schemas/task_description__delivery.json) whose
  `pickup.place` (place.json: a waypoint name, or {waypoint, orientation}) names the slot.

What neither message carries, the adapter keeps: which slot each other vehicle is heading to (its
`destinations`), as the slot of the order it was last given until that order finished.
"""
from __future__ import annotations

from ..config import LayoutError

# openTCS plant-model coordinates are integer millimetres; the layout's map.yaml frame is metres.
MM = 0.001


def _need(obj, key: str, where: str, expected: str):
    if not isinstance(obj, dict) or key not in obj:
        raise LayoutError(f"{where}: no {key!r}; expected {expected}")
    return obj[key]


def _number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise LayoutError(f"{where} is {value!r}; expected a number")
    return float(value)


# ---------------------------------------------------------------- openTCS

def opentcs_slot(order: dict, where: str = "transport order") -> str:
    """The pallet slot of a TransportOrderInput: the location of its first destination (the pickup)."""
    dests = _need(order, "destinations", where, "a list of {locationName, operation} (TransportOrderInput)")
    if not isinstance(dests, list) or not dests:
        raise LayoutError(f"{where}.destinations is {dests!r}; expected at least one {{locationName, operation}}")
    name = _need(dests[0], "locationName", f"{where}.destinations[0]", "the pickup location's name (a tasks.yaml id)")
    if not isinstance(name, str):
        raise LayoutError(f"{where}.destinations[0].locationName is {name!r}; expected a location name")
    return name


def from_opentcs(vehicle: dict, orders: list[dict], heading_to: dict[str, str]) -> dict:
    """The dispatch state for openTCS `vehicle` (a v8 Vehicle, procState IDLE) choosing among the pending
    TransportOrderInputs `orders`; `heading_to` maps each other vehicle's name to the slot of its order."""
    name = _need(vehicle, "name", "vehicle", "the vehicle's name")
    pose = _need(vehicle, "pose", f"vehicle {name}", "a pose {position: {x, y, z}, orientationAngle}")
    position = pose.get("position") if isinstance(pose, dict) else None
    if not isinstance(position, dict):
        raise LayoutError(f"vehicle {name}: pose.position is {position!r}; expected {{x, y, z}} in mm "
                          f"(a vehicle whose position is unknown cannot be dispatched)")
    x = _number(_need(position, "x", f"vehicle {name}.pose.position", "x in mm"), f"vehicle {name}.pose.position.x")
    y = _number(_need(position, "y", f"vehicle {name}.pose.position", "y in mm"), f"vehicle {name}.pose.position.y")
    return {"vehicle": {"x": x * MM, "y": y * MM},
            "pending": [opentcs_slot(o, f"orders[{i}]") for i, o in enumerate(orders)],
            "destinations": [slot for other, slot in sorted(heading_to.items()) if other != name]}


def to_opentcs(order_name: str, order: dict, vehicle: str) -> list[tuple[str, str, dict | None]]:
    """The kernel calls that give `order` to `vehicle` now: (method, path under /v8, JSON body or None).
    Creating it with `intendedVehicle` and then asking for immediateAssignment keeps the kernel's own
    dispatcher from choosing another vehicle for it."""
    body = {**order, "intendedVehicle": vehicle}
    return [("POST", f"/transportOrders/{order_name}", body),
            ("POST", f"/transportOrders/{order_name}/immediateAssignment", None)]


# ---------------------------------------------------------------- Open-RMF

def rmf_slot(message: dict, where: str = "dispatch_task_request") -> str:
    """The pallet slot of a dispatch_task_request for a delivery: the waypoint of its pickup place."""
    request = _need(message, "request", where, "a task_request")
    category = _need(request, "category", f"{where}.request", '"delivery"')
    if category != "delivery":
        raise LayoutError(f"{where}.request.category is {category!r}; expected \"delivery\" (a pickup at a slot)")
    desc = _need(request, "description", f"{where}.request", "a delivery description {pickup, dropoff}")
    pickup = _need(desc, "pickup", f"{where}.request.description", "{place, payload}")
    place = _need(pickup, "place", f"{where}.request.description.pickup", "a waypoint name")
    waypoint = place.get("waypoint") if isinstance(place, dict) else place
    if not isinstance(waypoint, str):
        raise LayoutError(f"{where}.request.description.pickup.place is {place!r}; expected a waypoint name "
                          f"(a tasks.yaml id), not a graph index")
    return waypoint


def from_open_rmf(fleet_state: dict, robot: str, requests: list[dict], heading_to: dict[str, str]) -> dict:
    """The dispatch state for `robot` of `fleet_state` (rmf_api_msgs fleet_state, the robot idle) choosing
    among the pending dispatch_task_requests `requests`; `heading_to` maps each other robot to its slot."""
    robots = _need(fleet_state, "robots", "fleet_state", "robots {name: robot_state}")
    state = _need(robots, robot, "fleet_state.robots", f"the state of robot {robot!r}")
    location = _need(state, "location", f"robot {robot}", "a location {map, x, y, yaw}")
    x = _number(_need(location, "x", f"robot {robot}.location", "x in metres"), f"robot {robot}.location.x")
    y = _number(_need(location, "y", f"robot {robot}.location", "y in metres"), f"robot {robot}.location.y")
    return {"vehicle": {"x": x, "y": y},
            "pending": [rmf_slot(r, f"requests[{i}]") for i, r in enumerate(requests)],
            "destinations": [slot for other, slot in sorted(heading_to.items()) if other != robot]}


def to_open_rmf(message: dict, fleet: str, robot: str) -> dict:
    """The chosen dispatch_task_request as a robot_task_request for `robot`, which RMF assigns to that robot
    directly, with no bidding among fleets. It goes, as JSON text, in the `json_msg` of an rmf_task_msgs ApiRequest
    on the ROS 2 topic `task_api_requests` (rmf_ros2: rmf_fleet_adapter/StandardNames.hpp)."""
    return {"type": "robot_task_request", "fleet": fleet, "robot": robot, "request": message["request"]}
