"""Fake fleet managers that answer as their own specifications say (tests/specs/), for the adapters'
end-to-end tests: an openTCS kernel's web API v8 over HTTP (a FastAPI app, driven with TestClient) and
Open-RMF's task API on its ROS 2 topics (a message stub: ApiRequest in, ApiResponse out).

Each checks what it is sent against the spec and refuses as the spec documents (openTCS: 400, 404, 409 with
a list of strings; RMF: a robot_task_response with success false), and each checks its own answers against
the spec before giving them, so a test passing against it passes against the spec, not against the fake.
Where the spec is silent or the real program answers otherwise, each follows the program's source, named
beside each rule: the openTCS kernel makes an order RAW, its dispatcher makes it DISPATCHABLE, and only a
DISPATCHABLE one is assigned (a veto is answered 500, which the spec documents for no call).
"""
from __future__ import annotations

import copy
import itertools
import json
from urllib.parse import unquote

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse, Response

from fleet_specs import opentcs_body, opentcs_component, rmf_schema, valid

CROCKFORD = "0123456789ABCDEFGHJKMNPQRSTVWXYZ"
STAMP = "2026-12-15T06:00:00Z"
VEHICLE = opentcs_component("schemas/objects-states/vehicle.yaml", "Vehicle")


def ulid_like(n: int) -> str:
    """A 26-character Crockford base32 suffix, increasing with n (the kernel's PrefixedUlidObjectNameProvider
    appends a strictly monotonic ULID to the name sent)."""
    out = ""
    for _ in range(26):
        n, r = divmod(n, 32)
        out = CROCKFORD[r] + out
    return out


def opentcs_vehicle(name: str, x_mm: int, y_mm: int, proc_state: str = "IDLE", order: str | None = None, *,
                    state: str = "IDLE", **changes) -> dict:
    """A whole v8 Vehicle (schemas/objects-states/vehicle.yaml: every required field), at (x, y) mm, with
    `changes` to its top-level fields (integrationLevel="TO_BE_RESPECTED", energyLevel=10, paused=True...)."""
    vehicle = {
        "name": name, "properties": {}, "history": {"entries": []},
        "boundingBox": {"length": 1000, "width": 1000, "height": 1000, "referenceOffset": {"x": 0, "y": 0}},
        "energyLevelThresholdSet": {"energyLevelCritical": 30, "energyLevelGood": 90,
                                    "energyLevelSufficientlyRecharged": 30, "energyLevelFullyRecharged": 90},
        "energyLevel": 100, "maxVelocity": 1000, "maxReverseVelocity": 1000, "rechargeOperation": "CHARGE",
        "loadHandlingDevices": [], "state": {"state": state, "timestamp": STAMP},
        "procState": {"state": proc_state, "timestamp": STAMP}, "integrationLevel": "TO_BE_UTILIZED",
        "paused": False, "transportOrder": order, "orderSequence": None, "acceptableOrderTypes": [
            {"name": "*", "priority": 0}], "claimedResources": [], "allocatedResources": [],
        "currentPosition": "Point-0001", "pose": {"position": {"x": x_mm, "y": y_mm, "z": 0}, "orientationAngle": 90.0},
        "envelopeKey": "", "layout": {"routeColor": {"red": 255, "green": 0, "blue": 0}}}
    return {**vehicle, **changes}


# ---------------------------------------------------------------- the openTCS kernel's rules
# Read in github.com/openTCS/opentcs at 8a7c09b5 (the vendored spec's snapshot); paths under
# opentcs-strategies-default/src/main/java/org/opentcs/strategies/basic/dispatching/ unless named whole.

TYPE_ANY = "*"           # opentcs-api-base/.../data/order/OrderConstants.java: TYPE_ANY; a created order's type
TYPE_NONE = "-"          # defaults to TYPE_NONE (servicewebapi/v8/TransportOrderHandler.java, createOrder)
OP_NOP = "NOP"           # DriveOrder.Destination.OP_NOP, allowed at every location (TransportOrderPoolManager.java)
OP_POINT = ("MOVE", "PARK")   # DriveOrder.Destination.OP_MOVE, OP_PARK: a point's only (isValidOperationOnPoint)


def assignment_veto(order: dict, vehicle: dict | None) -> str | None:
    """TransportOrderAssignmentChecker.checkTransportOrderAssignment, in its order: the veto that refuses
    an immediate assignment, or None (the order reservation pool, empty here, is left out)."""
    if order["state"] != "DISPATCHABLE":
        return "TRANSPORT_ORDER_STATE_INVALID"
    if order["wrappingSequence"] is not None:
        return "TRANSPORT_ORDER_PART_OF_ORDER_SEQUENCE"
    if vehicle is None:
        return "TRANSPORT_ORDER_INTENDED_VEHICLE_NOT_SET"
    if vehicle["procState"]["state"] != "IDLE":
        return "VEHICLE_PROCESSING_STATE_INVALID"
    if vehicle["state"]["state"] not in ("IDLE", "CHARGING"):
        return "VEHICLE_STATE_INVALID"
    if vehicle["integrationLevel"] != "TO_BE_UTILIZED":
        return "VEHICLE_INTEGRATION_LEVEL_INVALID"
    if vehicle["currentPosition"] is None:
        return "VEHICLE_CURRENT_POSITION_UNKNOWN"
    if vehicle["orderSequence"] is not None:
        return "VEHICLE_PROCESSING_ORDER_SEQUENCE"
    return None


def energy_critical(vehicle: dict) -> bool:
    """opentcs-api-base/.../data/model/Vehicle.java, isEnergyLevelCritical: at or below the threshold."""
    return vehicle["energyLevel"] <= vehicle["energyLevelThresholdSet"]["energyLevelCritical"]


def takes(vehicle: dict, order: dict) -> bool:
    """phase/assignment/OrderAssigner.java: vehicleCanTakeOrder (a vehicle at critical energy takes only an
    order whose first destination's operation is its recharge operation) and orderAssignableToVehicle
    (intended for it, or for none; its type, or "*", among the vehicle's acceptable order types)."""
    first_operation = order["driveOrders"][0]["destination"]["operation"]
    types = {t["name"] for t in vehicle["acceptableOrderTypes"]}
    return ((not energy_critical(vehicle) or first_operation == vehicle["rechargeOperation"])
            and order["intendedVehicle"] in (None, vehicle["name"])
            and (order["type"] in types or TYPE_ANY in types))


def available_for_any_order(vehicle: dict, orders: dict, reserved: dict) -> bool:
    """selection/vehicles/IsAvailableForAnyOrder.java: utilized, position known, not paused, no order reserved
    for it, IDLE or CHARGING with no order (and then recharged to energyLevelFullyRecharged: the default
    keepRechargingUntilFullyCharged = true) or processing a dispensable order, in no order sequence."""
    charged = vehicle["energyLevel"] >= vehicle["energyLevelThresholdSet"]["energyLevelFullyRecharged"]
    idle = vehicle["procState"]["state"] == "IDLE" and (
        vehicle["state"]["state"] == "IDLE" or (vehicle["state"]["state"] == "CHARGING" and charged))
    dispensable = (vehicle["procState"]["state"] == "PROCESSING_ORDER"
                   and orders.get(vehicle["transportOrder"], {}).get("dispensable", False))
    return (vehicle["integrationLevel"] == "TO_BE_UTILIZED" and vehicle["currentPosition"] is not None
            and not vehicle["paused"] and vehicle["name"] not in reserved.values() and (idle or dispensable)
            and vehicle["orderSequence"] is None)


def assign(order: dict, vehicle: dict, at: str = STAMP) -> None:
    """TransportOrderUtil.assignTransportOrder: the order BEING_PROCESSED by the vehicle, which is PROCESSING_ORDER,
    and its history's entry (TransportOrderHistoryCodes.ORDER_ASSIGNED_TO_VEHICLE, the vehicle's name)."""
    order.update(state="BEING_PROCESSED", processingVehicle=vehicle["name"], currentDriveOrderIndex=0)
    order["history"]["entries"].append({"timestamp": at, "eventCode": "tcs:history:orderAssignedToVehicle",
                                        "supplements": [vehicle["name"]]})
    vehicle.update(transportOrder=order["name"], procState={"state": "PROCESSING_ORDER", "timestamp": STAMP})


FINAL = ("FINISHED", "FAILED", "UNROUTABLE")     # TransportOrder.State.isFinalState


def withdraw(order: dict) -> None:
    """DispatcherService.withdrawByTransportOrder, immediate false: an order in a final state is left as it is;
    one a vehicle processes is WITHDRAWN, and stays the vehicle's until it has finished the movements already
    sent to it (finish_withdrawals); one no vehicle processes is FAILED at once (TransportOrderUtil)."""
    if order["state"] in FINAL:
        return
    order["state"] = "WITHDRAWN" if order["processingVehicle"] is not None else "FAILED"


def finish_withdrawals(orders: dict, vehicles: dict) -> None:
    """phase/FinishWithdrawalsPhase: each WITHDRAWN order's vehicle, its movements done (at once here), lets it
    go: the order and its current drive order FAILED, the vehicle IDLE with no order."""
    for order in orders.values():
        if order["state"] == "WITHDRAWN":
            order["state"] = "FAILED"
            order["driveOrders"][max(order["currentDriveOrderIndex"], 0)]["state"] = "FAILED"
            vehicles[order["processingVehicle"]].update(transportOrder=None,
                                                        procState={"state": "IDLE", "timestamp": STAMP})


def dispatch(orders: dict, vehicles: dict, reserved: dict) -> None:
    """One run of the default dispatcher (FullDispatchTask.run), the phases that touch these orders:
    FinishWithdrawalsPhase, AssignReservedOrdersPhase (an order reserved for a vehicle, `reserved` order name ->
    vehicle name, assigned once the vehicle is idle with no order), CheckNewOrdersPhase (RAW -> ACTIVE ->
    DISPATCHABLE once its dependencies are finished; every location here is routable), then
    AssignFreeOrdersPhase (each DISPATCHABLE order outside any sequence to an available vehicle that takes it,
    most urgent deadline first: the default orderPriorities BY_DEADLINE; vehicles IDLE first, then by energy
    level: the default vehiclePriorities; kernel defaults in
    opentcs-kernel/src/main/resources/.../opentcs-kernel-defaults-baseline.properties). A vehicle processing a
    dispensable order gets the order reserved and its own withdrawn (OrderAssigner.assignOrder)."""
    finish_withdrawals(orders, vehicles)
    for name, vehicle in list(reserved.items()):
        v = vehicles[vehicle]
        if v["procState"]["state"] == "IDLE" and v["transportOrder"] is None:
            assign(orders[name], v)
            del reserved[name]
    for order in orders.values():
        if order["state"] == "RAW":
            done = all(orders.get(d, {}).get("state") == "FINISHED" for d in order["dependencies"])
            order["state"] = "DISPATCHABLE" if done else "ACTIVE"
    free = [o for o in orders.values() if o["state"] == "DISPATCHABLE" and o["wrappingSequence"] is None]
    free = [o for o in free if o["name"] not in reserved]
    for order in sorted(free, key=lambda o: o["deadline"] or "~"):
        ready = [v for v in vehicles.values() if available_for_any_order(v, orders, reserved) and takes(v, order)]
        if ready:
            vehicle = min(ready, key=lambda v: (v["state"]["state"] != "IDLE", -v["energyLevel"], v["name"]))
            if vehicle["transportOrder"] is None:
                assign(order, vehicle)
            else:
                reserved[order["name"]] = vehicle["name"]
                withdraw(orders[vehicle["transportOrder"]])


def kernel_error(status: int, message: str) -> JSONResponse:
    """An exception's answer (servicewebapi/v8/ServiceWebApi.java's exception handlers; JsonBinder.toJson of a
    Throwable: a list of its message): KernelRuntimeException and IllegalStateException give 500, which
    the spec documents for no call."""
    return JSONResponse([message], status_code=status)


def opentcs_kernel(locations: dict[str, set[str]], vehicles: list[dict], points: frozenset[str] = frozenset()) -> FastAPI:
    """The kernel's transport-order, dispatcher and vehicle calls of web API v8 under /v8. `locations` maps
    each location's name to the operations its location type allows, `points` names the plant's points;
    `app.state.orders` holds the orders made, `app.state.vehicles` the vehicles by name, `app.state.reserved`
    the dispatcher's order reservations. Orders wait in RAW for a dispatcher run, which is the
    kernel's every 10 s (defaultdispatcher.idleVehicleRedispatchingInterval = 10000) and here only
    on `POST /v8/transportOrders/dispatcher/trigger` (or the /vehicles one)."""
    app = FastAPI()
    for v in vehicles:
        valid(VEHICLE, v)
    app.state.orders, app.state.vehicles = {}, {v["name"]: copy.deepcopy(v) for v in vehicles}
    app.state.reserved = {}
    suffixes = itertools.count(1)
    order_input = opentcs_body("/transportOrders/{NAME}", "post")

    def answer(path: str, method: str, status: int, body=None):
        if body is not None:
            valid(opentcs_body(path, method, status), body)
        return JSONResponse(body, status_code=status) if body is not None else Response(status_code=status)

    @app.get("/v8/vehicles")
    def vehicles_of(procState: str | None = None):
        out = [v for v in app.state.vehicles.values() if procState in (None, v["procState"]["state"])]
        return answer("/vehicles", "get", 200, out)

    @app.get("/v8/vehicles/{name}")
    def vehicle_of(name: str):
        vehicle = app.state.vehicles.get(unquote(name))
        if vehicle is None:
            return answer("/vehicles/{NAME}", "get", 404, [f"Could not find vehicle '{unquote(name)}'."])
        return answer("/vehicles/{NAME}", "get", 200, vehicle)

    @app.post("/v8/transportOrders/{name}")
    async def create(name: str, request: Request):
        path = "/transportOrders/{NAME}"
        try:
            body = json.loads(await request.body())
        except ValueError:
            return answer(path, "post", 400, ["Could not parse JSON input."])
        errors = [e.message for e in order_input.iter_errors(body)]
        if errors:
            return answer(path, "post", 400, errors)
        missing = [d["locationName"] for d in body["destinations"] if d["locationName"] not in {*locations, *points}]
        if missing:
            return answer(path, "post", 404, [f"Could not find location '{missing[0]}'."])
        # TransportOrderPoolManager.toDriveOrders: a point takes MOVE or PARK only (isValidOperationOnPoint), a
        # location what its type allows; anything else is an IllegalArgumentException (400) with this message.
        on_point = [d for d in body["destinations"] if d["locationName"] in points and d["operation"] not in OP_POINT]
        if on_point:
            return answer(path, "post", 400, [f"{on_point[0]['operation']} is not a valid operation for point "
                                              f"destination {on_point[0]['locationName']}"])
        refused = [d for d in body["destinations"] if d["locationName"] in locations
                   and d["operation"] not in {*locations[d["locationName"]], OP_NOP}]
        if refused:
            return answer(path, "post", 400, [f"{refused[0]['operation']} is not a valid operation for location "
                                              f"destination {refused[0]['locationName']}"])
        vehicle = body.get("intendedVehicle")
        if vehicle is not None and vehicle not in app.state.vehicles:
            return answer(path, "post", 404, [f"Could not find vehicle '{vehicle}'."])
        name = unquote(name) + (ulid_like(next(suffixes)) if body.get("incompleteName") else "")
        if name in app.state.orders:
            return answer(path, "post", 409, [f"Transport order '{name}' already exists."])
        order = {"name": name, "properties": body.get("properties", {}), "history": {"entries": []},
                 "type": body.get("type", TYPE_NONE), "dependencies": body.get("dependencies", []),
                 "driveOrders": [{"name": f"{name}-{i}", "transportOrder": name, "route": None, "state": "PRISTINE",
                                  "destination": {"destination": d["locationName"], "operation": d["operation"],
                                                  "properties": d.get("properties", {})}}
                                 for i, d in enumerate(body["destinations"])],
                 "peripheralReservationToken": body.get("peripheralReservationToken"),
                 "currentDriveOrderIndex": -1, "currentRouteStepIndex": -1, "state": "RAW", "creationTime": STAMP,
                 "deadline": body.get("deadline"), "finishedTime": None, "intendedVehicle": vehicle,
                 "processingVehicle": None, "wrappingSequence": body.get("wrappingSequence"),
                 "dispensable": body.get("dispensable", False)}
        app.state.orders[name] = order
        return answer(path, "post", 200, order)

    @app.post("/v8/transportOrders/dispatcher/trigger")
    @app.post("/v8/vehicles/dispatcher/trigger")
    def trigger():
        dispatch(app.state.orders, app.state.vehicles, app.state.reserved)
        return answer("/transportOrders/dispatcher/trigger", "post", 200)

    @app.post("/v8/transportOrders/{name}/immediateAssignment")
    def assign_now(name: str):
        """TransportOrderDispatcherHandler.tryImmediateAssignment -> DefaultDispatcher.assignNow: a veto is a
        TransportOrderAssignmentException, a KernelRuntimeException: 500, not the spec's 400. With no veto,
        OrderAssigner.tryAssignments assigns the pair if the vehicle takes the order, and answers 200 either way."""
        path, name = "/transportOrders/{NAME}/immediateAssignment", unquote(name)
        order = app.state.orders.get(name)
        if order is None:
            return answer(path, "post", 404, [f"Could not find transport order '{name}'."])
        vehicle = app.state.vehicles.get(order["intendedVehicle"])
        veto = assignment_veto(order, vehicle)
        if veto is not None:
            return kernel_error(500, f"Could not assign transport order '{name}' to vehicle "
                                     f"'{order['intendedVehicle']}': {veto}")
        if takes(vehicle, order):
            assign(order, vehicle)
        return answer(path, "post", 200)

    @app.post("/v8/transportOrders/{name}/withdrawal")
    def withdrawal(name: str, immediate: bool = False):
        path, name = "/transportOrders/{NAME}/withdrawal", unquote(name)
        order = app.state.orders.get(name)
        if order is None:
            return answer(path, "post", 404, [f"Could not find transport order '{name}'."])
        withdraw(order)
        return answer(path, "post", 200)

    @app.get("/v8/transportOrders/{name}")
    def read(name: str):
        order = app.state.orders.get(unquote(name))
        if order is None:
            return answer("/transportOrders/{NAME}", "get", 404, [f"Could not find transport order '{name}'."])
        return answer("/transportOrders/{NAME}", "get", 200, order)

    return app


class FakeRmf:
    """Open-RMF's task API as one fleet adapter answers it: `fleet_state` (rmf_api_msgs fleet_state) and
    `publish(api_request)`, what its nodes would receive on `task_api_requests`, answered with the
    ApiResponses they would publish on `task_api_responses`. A fleet adapter has a TaskManager per robot,
    and each handles every request (github.com/open-rmf/rmf_ros2 at 9dedd0f7,
    rmf_fleet_adapter/src/rmf_fleet_adapter/TaskManager.cpp: _handle_request, _handle_direct_request,
    submit_direct_request): a robot_task_request its schema refuses, each answers with error 5; one for
    another fleet or another robot, none answers; the named robot's answers with a robot_task_response,
    TYPE_RESPONDING (the fleet adapter sends no TYPE_ACKNOWLEDGE). The fleet takes deliveries, and composed tasks
    (accepted by default: rmf_fleet_adapter/src/rmf_fleet_adapter/tasks/Compose.cpp) of go_to_place activities,
    whose place must be a waypoint of its navigation graph (`waypoints`; make_place_deserializer in
    agv/FleetUpdateHandle.cpp)."""

    def __init__(self, fleet_state: dict, waypoints: set[str] = frozenset()):
        valid(rmf_schema("fleet_state"), fleet_state)
        self.fleet_state, self.tasks, self.waypoints = fleet_state, {}, set(waypoints)
        self.chargers, self.unregistered, self.log = {}, {}, []

    def charging_assignments(self, message: dict) -> None:
        """What the fleet adapter does with an rmf_fleet_msgs/ChargingAssignments on `charging_assignments`
        (rmf_fleet_adapter/src/rmf_fleet_adapter/agv/FleetUpdateHandle.cpp, update_charging_assignments): one
        for another fleet it ignores; each assignment's waypoint becomes its robot's charging waypoint, with
        MODE_WAIT (1) to wait there rather than charge; a waypoint not in the navigation graph is logged as an
        error (upstream then reads the index of the waypoint it did not find: the fake leaves the robot be);
        an assignment for a robot not (yet) in the fleet is kept for when it joins."""
        assert set(message) == {"fleet_name", "assignments"} and isinstance(message["fleet_name"], str), message
        for a in message["assignments"]:                    # rmf_fleet_msgs/ChargingAssignment
            assert set(a) == {"robot_name", "waypoint_name", "mode"} and a["mode"] in (0, 1), a
            assert isinstance(a["robot_name"], str) and isinstance(a["waypoint_name"], str), a
        if message["fleet_name"] != self.fleet_state["name"]:
            return
        for a in message["assignments"]:
            if a["robot_name"] not in self.fleet_state["robots"]:
                self.unregistered[a["robot_name"]] = a
            elif a["waypoint_name"] not in self.waypoints:
                self.log.append(f"Cannot change charging waypoint for [{a['robot_name']}] to [{a['waypoint_name']}] "
                                f"because it does not exist in the graph")
            else:
                self.chargers[a["robot_name"]] = {"waypoint": a["waypoint_name"], "wait": a["mode"] == 1}

    def publish(self, api_request: dict) -> list[dict]:
        assert set(api_request) == {"json_msg", "request_id"}, api_request     # rmf_task_msgs/ApiRequest
        rid = api_request["request_id"]
        try:
            message = json.loads(api_request["json_msg"])
        except ValueError:
            return []                                  # "Error parsing json_msg", logged only
        if isinstance(message, dict) and message.get("type") == "cancel_task_request":
            return self._cancel(message, rid)
        if not isinstance(message, dict) or message.get("type") != "robot_task_request":
            return []                                  # other types are not modelled; a missing one is ignored
        errors = [e.message for e in rmf_schema("robot_task_request").iter_errors(message)]
        if errors:                                     # _validate_request_message, before the fleet's check
            answers = [self._error(5, "Invalid request format", "; ".join(errors))] * len(self.fleet_state["robots"])
        elif message["fleet"] != self.fleet_state["name"] or message["robot"] not in self.fleet_state["robots"]:
            answers = []                               # "if (fleet != _context->group()) return;", and robot
        else:
            answers = [self._submit(message, rid)]
        for a in answers:
            valid(rmf_schema("robot_task_response"), a)
        return [{"type": 2, "json_msg": json.dumps(a), "request_id": rid} for a in answers]

    def _cancel(self, message: dict, request_id: str) -> list[dict]:
        """TaskManager::_handle_cancel_request and cancel_task: a request its schema refuses is answered with
        error 5 by each robot's TaskManager; the one whose task it is (here every task is its robot's active
        task) cancels it and answers a simple success response; the others stay silent. The robot is idle
        once the cancellation ends (at once here)."""
        errors = [e.message for e in rmf_schema("cancel_task_request").iter_errors(message)]
        if errors:
            answers = [self._error(5, "Invalid request format", "; ".join(errors))] * len(self.fleet_state["robots"])
        else:
            answers = []
            for robot in self.fleet_state["robots"].values():
                if robot.get("task_id") and robot["task_id"] == message["task_id"]:
                    robot.update(task_id="", status="idle")
                    self.tasks.pop(message["task_id"], None)
                    answers.append({"success": True})
        for a in answers:
            valid(rmf_schema("cancel_task_response"), a)
        return [{"type": 2, "json_msg": json.dumps(a), "request_id": request_id} for a in answers]

    def _unknown_places(self, request: dict) -> str:
        """A composed task's first deserialization error (its activities: go_to_place only here; each place a
        waypoint name of the graph), or ""."""
        if request["category"] != "compose":
            return ""
        for phase in request["description"]["phases"]:
            activity = phase["activity"]
            if activity["category"] != "go_to_place":
                return f"activity category [{activity['category']}] is not supported by this fleet"
            if not rmf_schema("event_description__go_to_place").is_valid(activity["description"]):
                return "invalid go_to_place description"
            place = activity["description"]
            name = place if isinstance(place, str) else place.get("place", place.get("waypoint"))
            if isinstance(name, str) and name not in self.waypoints:
                return f"waypoint name for Place [{name}] cannot be found in the navigation graph"
        return ""

    @staticmethod
    def _error(code: int, category: str, detail: str) -> dict:
        return {"success": False, "errors": [{"code": code, "category": category, "detail": detail}]}

    def _submit(self, message: dict, request_id: str) -> dict:
        """TaskManager::submit_direct_request and FleetUpdateHandle::Implementation::convert
        (rmf_fleet_adapter/src/rmf_fleet_adapter/agv/FleetUpdateHandle.cpp)."""
        fleet, name, request = message["fleet"], message["robot"], message["request"]
        robot = self.fleet_state["robots"][name]
        if robot.get("commission", {}).get("direct_tasks") is False:
            return self._error(20, "Uncommissioned", f"The robot [{name}] in fleet [{fleet}] is not "
                                                     f"commissioned to perform direct tasks.")
        if request["category"] not in ("delivery", "compose"):
            return self._error(4, "Unsupported type", f"Fleet [{fleet}] does not support task category "
                                                      f"[{request['category']}]")
        schema = rmf_schema(f"task_description__{request['category']}")
        errors = [e.message for e in schema.iter_errors(request["description"])]
        if errors:
            return self._error(5, "Invalid request format", "; ".join(errors))
        unknown = self._unknown_places(request)
        if unknown:                                   # convert(): "Unable to deserialize", error 6
            return self._error(6, "Unable to deserialize", unknown)
        # The booking's id is the request's id (convert(request_id, ...)); a priority the fleet's binary
        # scheme does not validate is logged and taken as low, which is no priority in the booking.
        booking = {"id": request_id, "unix_millis_earliest_start_time": request.get("unix_millis_earliest_start_time", 0)}
        booking.update({k: request[k] for k in ("requester", "unix_millis_request_time", "labels") if k in request})
        priority = request.get("priority")
        if rmf_schema("priority_description__binary").is_valid(priority) and priority["value"] > 0:
            booking["priority"] = priority
        state = {"booking": booking, "detail": request["description"], "status": "queued",
                 "dispatch": {"status": "queued"}, "assigned_to": {"group": fleet, "name": name}}
        valid(rmf_schema("task_state"), state)
        self.tasks[request_id] = message
        robot["task_id"] = request_id            # an idle robot begins its queued direct task at once
        return {"success": True, "state": state}
