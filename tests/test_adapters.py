"""The openTCS and Open-RMF adapters: their messages, shaped as their own schemas are (cited in
pipeline/serve/adapters.py), become states the service accepts, and the answer becomes their assignment."""
from __future__ import annotations

import pytest

from pipeline.config import LayoutError, load_settings
from pipeline.core.policy import requests_of
from pipeline.serve import adapters
from conftest import PAPER_LAYOUT

# An openTCS v8 Vehicle (trimmed: the fields the adapter reads and a few beside them), as GET /v8/vehicles
# answers it: pose.position in integer millimetres.
VEHICLE = {"name": "Vehicle-0002", "procState": {"state": "IDLE", "timestamp": "2026-12-15T06:00:00Z"},
           "integrationLevel": "TO_BE_UTILIZED", "currentPosition": "Point-0007", "transportOrder": None,
           "pose": {"position": {"x": 3000, "y": 10000, "z": 0}, "orientationAngle": 90.0}}


def order(slot: str) -> dict:
    """A TransportOrderInput (paths/transport-orders.yaml): pick at the slot's location, drop at a dock."""
    return {"incompleteName": True, "destinations": [{"locationName": slot, "operation": "Load cargo"},
                                                      {"locationName": "D1", "operation": "Unload cargo"}]}


def rmf_request(slot: str) -> dict:
    """A dispatch_task_request for a delivery (task_description__delivery.json) from the slot to a dock."""
    return {"type": "dispatch_task_request",
            "request": {"category": "delivery", "unix_millis_earliest_start_time": 0, "requester": "wms",
                        "description": {"pickup": {"place": slot, "handler": "rack",
                                                   "payload": [{"sku": "pallet", "quantity": 1}]},
                                        "dropoff": {"place": "D1", "handler": "dock",
                                                    "payload": [{"sku": "pallet", "quantity": 1}]}}}}


FLEET = {"name": "forklifts", "robots": {
    "forklift_1": {"name": "forklift_1", "status": "idle", "task_id": "", "battery": 0.8,
                   "location": {"map": "L1", "x": 3.0, "y": 10.0, "yaw": 1.57}},
    "forklift_2": {"name": "forklift_2", "status": "working", "task_id": "delivery-7", "battery": 0.6,
                   "location": {"map": "L1", "x": 9.0, "y": 4.0, "yaw": 0.0}}}}


def accepted(state, paper_grid):
    """The state passes the service's own check (core.policy.requests_of, as POST /v1/dispatch runs it)."""
    req, xy = requests_of([state], paper_grid, load_settings(PAPER_LAYOUT).reach)
    return len(xy) == 1


def test_an_opentcs_vehicle_and_its_pending_orders_become_a_dispatch_state(paper_grid):
    heading = {"Vehicle-0001": "T002", "Vehicle-0002": "T063", "Vehicle-0003": "T033"}   # its own old order is not counted
    state = adapters.from_opentcs(VEHICLE, [order("T001"), order("T040"), order("T060")], heading)
    assert state == {"vehicle": {"x": 3.0, "y": 10.0}, "pending": ["T001", "T040", "T060"],
                     "destinations": ["T002", "T033"]}
    assert accepted(state, paper_grid)
    calls = adapters.to_opentcs("PICK-T040-0001", order("T040"), "Vehicle-0002")
    assert [(m, p) for m, p, _ in calls] == [("POST", "/transportOrders/PICK-T040-0001"),
                                            ("POST", "/transportOrders/PICK-T040-0001/immediateAssignment")]
    assert calls[0][2]["intendedVehicle"] == "Vehicle-0002" and calls[0][2]["destinations"] == order("T040")["destinations"]
    assert calls[1][2] is None


def test_an_open_rmf_robot_and_its_pending_requests_become_a_dispatch_state(paper_grid):
    requests = [rmf_request("T001"), rmf_request("T040")]
    requests[1]["request"]["description"]["pickup"]["place"] = {"waypoint": "T040", "orientation": 0.0}  # place.json's other form
    state = adapters.from_open_rmf(FLEET, "forklift_1", requests, {"forklift_2": "T033"})
    assert state == {"vehicle": {"x": 3.0, "y": 10.0}, "pending": ["T001", "T040"], "destinations": ["T033"]}
    assert accepted(state, paper_grid)
    direct = adapters.to_open_rmf(requests[1], "forklifts", "forklift_1")
    # robot_task_request.json requires type, robot, fleet, request; task_request.json category, description
    assert direct == {"type": "robot_task_request", "fleet": "forklifts", "robot": "forklift_1",
                      "request": requests[1]["request"]}


@pytest.mark.parametrize("change, says", [
    (lambda v, o: v["pose"].update(position=None), "pose.position is None"),
    (lambda v, o: v["pose"]["position"].update(x="3000"), "pose.position.x is '3000'; expected a number"),
    (lambda v, o: o[0].update(destinations=[]), "orders[0].destinations is []"),
    (lambda v, o: o[0]["destinations"][0].pop("locationName"), "orders[0].destinations[0]: no 'locationName'"),
])
def test_bad_opentcs_messages_are_refused_naming_the_field(change, says):
    import copy
    vehicle, orders = copy.deepcopy(VEHICLE), [order("T001")]
    change(vehicle, orders)
    with pytest.raises(LayoutError) as exc:
        adapters.from_opentcs(vehicle, orders, {})
    assert says in str(exc.value)


@pytest.mark.parametrize("change, says", [
    (lambda r: r["request"].update(category="clean"), "requests[0].request.category is 'clean'; expected \"delivery\""),
    (lambda r: r["request"]["description"]["pickup"].update(place=3), "expected a waypoint name"),
    (lambda r: r["request"]["description"].pop("pickup"), "requests[0].request.description: no 'pickup'"),
])
def test_bad_open_rmf_messages_are_refused_naming_the_field(change, says):
    request = rmf_request("T001")
    change(request)
    with pytest.raises(LayoutError) as exc:
        adapters.from_open_rmf(FLEET, "forklift_1", [request], {})
    assert says in str(exc.value)
    with pytest.raises(LayoutError, match="fleet_state.robots: no 'forklift_9'"):
        adapters.from_open_rmf(FLEET, "forklift_9", [rmf_request("T001")], {})
