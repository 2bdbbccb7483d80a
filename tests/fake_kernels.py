"""Fake fleet managers that answer as their own specifications say (tests/specs/), for the adapters'
end-to-end tests: an openTCS kernel's web API v8 over HTTP (a FastAPI app, driven with TestClient) and
Open-RMF's task API on its ROS 2 topics (a message stub: ApiRequest in, ApiResponse out).

Each checks what it is sent against the spec and refuses as the spec documents (openTCS: 400, 404, 409 with
a list of strings; RMF: a robot_task_response with success false), and each checks its own answers against
the spec before giving them, so a test passing against it passes against the spec, not against the fake.
"""
from __future__ import annotations

import copy
import itertools
import json
from urllib.parse import unquote

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse, Response

from fleet_specs import opentcs_body, rmf_schema, valid

CROCKFORD = "0123456789ABCDEFGHJKMNPQRSTVWXYZ"
STAMP = "2026-12-15T06:00:00Z"


def ulid_like(n: int) -> str:
    """A 26-character Crockford base32 suffix, increasing with n (the kernel's PrefixedUlidObjectNameProvider
    appends a strictly monotonic ULID to the name sent)."""
    out = ""
    for _ in range(26):
        n, r = divmod(n, 32)
        out = CROCKFORD[r] + out
    return out


def opentcs_vehicle(name: str, x_mm: int, y_mm: int, proc_state: str = "IDLE", order: str | None = None) -> dict:
    """A whole v8 Vehicle (schemas/objects-states/vehicle.yaml: every required field), at (x, y) mm."""
    return {
        "name": name, "properties": {}, "history": {"entries": []},
        "boundingBox": {"length": 1000, "width": 1000, "height": 1000, "referenceOffset": {"x": 0, "y": 0}},
        "energyLevelThresholdSet": {"energyLevelCritical": 30, "energyLevelGood": 90,
                                    "energyLevelSufficientlyRecharged": 30, "energyLevelFullyRecharged": 90},
        "energyLevel": 100, "maxVelocity": 1000, "maxReverseVelocity": 1000, "rechargeOperation": "CHARGE",
        "loadHandlingDevices": [], "state": {"state": "IDLE", "timestamp": STAMP},
        "procState": {"state": proc_state, "timestamp": STAMP}, "integrationLevel": "TO_BE_UTILIZED",
        "paused": False, "transportOrder": order, "orderSequence": None, "acceptableOrderTypes": [
            {"name": "*", "priority": 0}], "claimedResources": [], "allocatedResources": [],
        "currentPosition": "Point-0001", "pose": {"position": {"x": x_mm, "y": y_mm, "z": 0}, "orientationAngle": 90.0},
        "envelopeKey": "", "layout": {"routeColor": {"red": 255, "green": 0, "blue": 0}}}


def opentcs_kernel(locations: set[str], vehicles: list[dict]) -> FastAPI:
    """The kernel's transport-order and vehicle calls of web API v8 under /v8; `app.state.orders` holds
    the orders made, `app.state.vehicles` the vehicles by name."""
    app = FastAPI()
    app.state.orders, app.state.vehicles = {}, {v["name"]: copy.deepcopy(v) for v in vehicles}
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
        missing = [d["locationName"] for d in body["destinations"] if d["locationName"] not in locations]
        if missing:
            return answer(path, "post", 404, [f"Could not find location '{missing[0]}'."])
        vehicle = body.get("intendedVehicle")
        if vehicle is not None and vehicle not in app.state.vehicles:
            return answer(path, "post", 404, [f"Could not find vehicle '{vehicle}'."])
        name = unquote(name) + (ulid_like(next(suffixes)) if body.get("incompleteName") else "")
        if name in app.state.orders:
            return answer(path, "post", 409, [f"Transport order '{name}' already exists."])
        order = {"name": name, "properties": body.get("properties", {}), "history": {"entries": []},
                 "type": body.get("type", "-"), "dependencies": body.get("dependencies", []),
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

    @app.post("/v8/transportOrders/{name}/immediateAssignment")
    def assign(name: str):
        path, name = "/transportOrders/{NAME}/immediateAssignment", unquote(name)
        order = app.state.orders.get(name)
        if order is None:
            return answer(path, "post", 404, [f"Could not find transport order '{name}'."])
        vehicle = app.state.vehicles.get(order["intendedVehicle"])
        if vehicle is None or order["state"] != "RAW" or vehicle["procState"]["state"] != "IDLE":
            return answer(path, "post", 400, [f"Could not assign transport order '{name}' to vehicle "
                                              f"'{order['intendedVehicle']}'."])
        order.update(state="BEING_PROCESSED", processingVehicle=vehicle["name"], currentDriveOrderIndex=0)
        vehicle.update(transportOrder=name, procState={"state": "PROCESSING_ORDER", "timestamp": STAMP})
        return answer(path, "post", 200)

    @app.get("/v8/transportOrders/{name}")
    def read(name: str):
        order = app.state.orders.get(unquote(name))
        if order is None:
            return answer("/transportOrders/{NAME}", "get", 404, [f"Could not find transport order '{name}'."])
        return answer("/transportOrders/{NAME}", "get", 200, order)

    return app


class FakeRmf:
    """Open-RMF's task API as the adapter meets it: `fleet_state` (rmf_api_msgs fleet_state) and
    `publish(api_request)`, what a node on `task_api_requests` would receive, answered with the ApiResponses
    it would publish on `task_api_responses` (an acknowledgement, then the robot_task_response)."""

    def __init__(self, fleet_state: dict):
        valid(rmf_schema("fleet_state"), fleet_state)
        self.fleet_state, self.tasks = fleet_state, {}
        self.ids = itertools.count(1)

    def publish(self, api_request: dict) -> list[dict]:
        assert set(api_request) == {"json_msg", "request_id"}, api_request     # rmf_task_msgs/ApiRequest
        rid = api_request["request_id"]
        message = json.loads(api_request["json_msg"])
        response = self._answer(message)
        valid(rmf_schema("robot_task_response"), response)
        return [{"type": 1, "json_msg": "", "request_id": rid},
                {"type": 2, "json_msg": json.dumps(response), "request_id": rid}]

    def _answer(self, message: dict) -> dict:
        errors = [e.message for e in rmf_schema("robot_task_request").iter_errors(message)]
        if not errors and message.get("type") != "robot_task_request":
            errors = [f"type is {message.get('type')!r}"]
        if not errors and message["request"]["category"] == "delivery":
            errors = [e.message for e in rmf_schema("task_description__delivery").iter_errors(
                message["request"]["description"])]
        if errors:
            return {"success": False, "errors": [{"code": 5, "category": "Invalid request format", "detail": e}
                                                  for e in errors]}
        robot = self.fleet_state["robots"].get(message["robot"])
        if message["fleet"] != self.fleet_state["name"] or robot is None:
            return {"success": False, "errors": [{"code": 4, "category": "Unknown robot",
                                                  "detail": f"{message['fleet']}/{message['robot']}"}]}
        task_id = f"{message['request']['category']}.dispatch-{next(self.ids)}"
        state = {"booking": {"id": task_id, "requester": message["request"].get("requester", "")},
                 "category": message["request"]["category"], "status": "queued",
                 "assigned_to": {"group": message["fleet"], "name": message["robot"]}}
        valid(rmf_schema("task_state"), state)
        self.tasks[task_id] = message
        robot["task_id"] = task_id
        return {"success": True, "state": state}
