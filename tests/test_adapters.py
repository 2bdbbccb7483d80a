"""The openTCS and Open-RMF adapters against the projects' own specifications (copies in tests/specs/):
every message the adapters read or write is validated against them, what the specs refuse the adapters
refuse, and one end-to-end test per adapter runs task in, decision out, assignment made, against a fake
kernel that answers as the spec says (tests/fake_kernels.py)."""
from __future__ import annotations

import copy
import dataclasses
import json
import re
import shutil
from datetime import datetime, timedelta, timezone

import numpy as np
import pytest
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import PAPER_LAYOUT, REPO
from fake_kernels import STAMP, FakeRmf, opentcs_kernel, opentcs_vehicle
from fleet_specs import opentcs_body, opentcs_component, opentcs_statuses, rmf_schema, valid
from pipeline.config import LayoutError, load_settings
from pipeline.core.policy import requests_of
from pipeline.serve import adapters

# An openTCS v8 Vehicle as GET /v8/vehicles answers it: pose.position in integer millimetres.
VEHICLE = opentcs_vehicle("Vehicle-0002", 3000, 10000)
VEHICLE_SPEC = opentcs_component("schemas/objects-states/vehicle.yaml", "Vehicle")
# The tests that take the `service` fixture (a re-ingested paper_two_aisle and its service, 15-30 s to build) on one
# xdist worker, so that `make test` builds it once, not once per worker.
SERVICE = pytest.mark.xdist_group("adapters_service")
ORDER_SPEC = opentcs_body("/transportOrders/{NAME}", "post")
CREATED_SPEC = opentcs_body("/transportOrders/{NAME}", "post", 200)


def order(slot: str) -> dict:
    """A TransportOrderInput (paths/transport-orders.yaml): pick at the slot's location, drop at a dock."""
    return {"incompleteName": True, "destinations": [{"locationName": slot, "operation": "Load cargo"},
                                                      {"locationName": "D1", "operation": "Unload cargo"}]}


def rmf_request(slot) -> dict:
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


def rmf_valid(message: dict) -> bool:
    """RMF takes `message` as a pending delivery: dispatch_task_request.json, and the delivery description
    (task_description__delivery.json), which the fleet adapter checks for the category."""
    if not rmf_schema("dispatch_task_request").is_valid(message):
        return False
    request = message["request"]
    return request["category"] != "delivery" or rmf_schema("task_description__delivery").is_valid(request["description"])


def with_charger(grid):
    """paper_two_aisle's grid with the charger C1 that the end-to-end service's tasks.yaml lists."""
    return dataclasses.replace(grid, charger_ids=["C1"], charger_xy=np.array([[0.6, 1.8]]))


def accepted(state, paper_grid):
    """The state passes the service's own check (core.policy.requests_of, as POST /v1/dispatch runs it), on
    the layout with a charger (a state with a battery needs one)."""
    req, xy = requests_of([state], with_charger(paper_grid), load_settings(PAPER_LAYOUT).reach)
    return len(xy) == 1


def test_the_fixtures_are_what_the_specs_describe():
    valid(VEHICLE_SPEC, VEHICLE)
    valid(ORDER_SPEC, order("T001"))
    valid(rmf_schema("fleet_state"), FLEET)
    assert rmf_valid(rmf_request("T001")) and rmf_valid(rmf_request(7))
    assert rmf_valid(rmf_request({"waypoint": "T040", "orientation": 0.0}))


def test_an_opentcs_vehicle_and_its_pending_orders_become_a_dispatch_state(paper_grid):
    heading = {"Vehicle-0001": "T002", "Vehicle-0002": "T063", "Vehicle-0003": "T033"}   # its own old order is not counted
    state = adapters.from_opentcs(VEHICLE, [order("T001"), order("T040"), order("T060")], heading)
    assert state == {"vehicle": {"x": 3.0, "y": 10.0, "battery": 1.0},      # energyLevel 100 (%)
                     "pending": [{"id": t, "dock": "D1"} for t in ("T001", "T040", "T060")],
                     "destinations": ["T002", "T033"]}
    pick_only = {"destinations": order("T001")["destinations"][:1]}
    assert adapters.from_opentcs(VEHICLE, [pick_only], {})["pending"] == ["T001"]     # no attribute: the plain id
    assert accepted(state, paper_grid)
    method, path, body = adapters.to_opentcs("PICK-T040-", order("T040"), VEHICLE)
    assert (method, path) == ("POST", "/transportOrders/PICK-T040-")
    assert body["intendedVehicle"] == "Vehicle-0002" and body["destinations"] == order("T040")["destinations"]
    valid(ORDER_SPEC, body)
    assert adapters.to_opentcs("Storage 01/a", order("T040"), VEHICLE)[1] == "/transportOrders/Storage%2001%2Fa"


def created(name="PICK-T040-01KF3Z6Q9V8Y7W6X5T4S3R2Q1P", state="RAW", vehicle="Vehicle-0002", processing=None):
    """A TransportOrder as the kernel answers it (the fields opentcs_assignment reads; the whole one in the
    end-to-end tests)."""
    return {"name": name, "intendedVehicle": vehicle, "state": state, "processingVehicle": processing}


def test_the_opentcs_assignment_follows_the_order_from_raw_to_being_processed():
    # The kernel completes the name (incompleteName): every path names the order it answered with.
    name = "PICK-T040-01KF3Z6Q9V8Y7W6X5T4S3R2Q1P"
    assert adapters.opentcs_assignment(created(), "Vehicle-0002") == ("POST", "/transportOrders/dispatcher/trigger", None)
    assert adapters.opentcs_assignment(created(state="DISPATCHABLE"), "Vehicle-0002", after="trigger") == (
        "POST", f"/transportOrders/{name}/immediateAssignment", None)
    for after in ("trigger", "immediateAssignment"):
        assert adapters.opentcs_assignment(created(state="BEING_PROCESSED", processing="Vehicle-0002"),
                                           "Vehicle-0002", after=after) is None
    for order_, after, says in [
            (created(vehicle="Vehicle-0001"), None, "intendedVehicle is 'Vehicle-0001'; expected 'Vehicle-0002'"),
            (created(), "trigger", "state is 'RAW' after trigger"),
            (created(state="ACTIVE"), "trigger", "unfinished dependencies"),
            (created(state="DISPATCHABLE"), "immediateAssignment", "the kernel did not assign it now"),
            (created(state="BEING_PROCESSED", processing="Vehicle-0001"), "trigger", "vehicle 'Vehicle-0001' processes it"),
            (created(state="UNROUTABLE"), "trigger", "state is 'UNROUTABLE'"),
            (created(), "assign", "after is 'assign'")]:
        with pytest.raises(LayoutError, match=re.escape(says)):
            adapters.opentcs_assignment(order_, "Vehicle-0002", after=after)


@pytest.mark.parametrize("change, says", [
    (dict(procState={"state": "PROCESSING_ORDER", "timestamp": STAMP}, transportOrder="X"),
     "procState is 'PROCESSING_ORDER'; expected IDLE (the kernel refuses to assign it an order: VEHICLE_PROCESSING_STATE_INVALID"),
    (dict(state={"state": "ERROR", "timestamp": STAMP}), "state is 'ERROR'; expected IDLE or CHARGING"),
    (dict(integrationLevel="TO_BE_RESPECTED"), "integrationLevel is 'TO_BE_RESPECTED'; expected TO_BE_UTILIZED"),
    (dict(currentPosition=None), "currentPosition is None; expected a point's name"),
    (dict(orderSequence="Seq-1"), "orderSequence is 'Seq-1'; expected null"),
])
def test_a_vehicle_the_kernel_would_not_assign_is_refused_naming_the_veto(change, says):
    vehicle = {**copy.deepcopy(VEHICLE), **change}
    valid(VEHICLE_SPEC, vehicle)
    for call in (lambda: adapters.from_opentcs(vehicle, [order("T001")], {}),
                 lambda: adapters.to_opentcs("PICK-", order("T001"), vehicle)):
        with pytest.raises(LayoutError) as exc:
            call()
        assert says in str(exc.value)


def test_an_order_the_kernel_would_leave_unassigned_is_refused_before_it_is_made():
    typed = {**order("T001"), "type": "Park"}
    picky = {**VEHICLE, "acceptableOrderTypes": [{"name": "Transport", "priority": 0}]}
    with pytest.raises(LayoutError, match=r"order.type is 'Park'; expected one of vehicle Vehicle-0002's acceptableOrderTypes \['Transport'\]"):
        adapters.to_opentcs("PICK-", typed, picky)
    with pytest.raises(LayoutError, match=r"order.type is '-'"):          # no type: the kernel's "-"
        adapters.to_opentcs("PICK-", order("T001"), picky)
    with pytest.raises(LayoutError, match="energyLevel is 30 \\(critical\\); expected an order whose first operation is its rechargeOperation 'CHARGE', not 'Load cargo'"):
        adapters.to_opentcs("PICK-", order("T001"), {**VEHICLE, "energyLevel": 30})
    with pytest.raises(LayoutError, match="wrappingSequence is 'Seq-1'; expected none"):
        adapters.to_opentcs("PICK-", {**order("T001"), "wrappingSequence": "Seq-1"}, VEHICLE)


NOW = datetime(2026, 12, 15, 6, 0, tzinfo=timezone.utc)


def test_opentcs_deadline_order_type_priority_dock_and_energy_become_the_states_attributes():
    """The deadline less `now` is the due time; the priority of the order's type among the vehicle's
    acceptableOrderTypes (lower first) the priority class (higher first, from the least preferred type:
    0); the second destination the dock; energyLevel (%) the battery (0-1)."""
    vehicle = {**VEHICLE, "energyLevel": 40,
               "acceptableOrderTypes": [{"name": "Transport", "priority": 0}, {"name": "*", "priority": 2}]}
    orders = [{**order("T001"), "type": "Transport", "deadline": "2026-12-15T06:04:00Z"},
              {**order("T040"), "deadline": "2026-12-15T05:59:00.250+00:00"},               # past: late
              {"type": "Transport", "destinations": [{"locationName": "T060", "operation": "Load cargo"}]},
              {**order("T002"), "dispensable": True, "deadline": "2026-12-15T07:00:00+01:00"}]
    valid(VEHICLE_SPEC, vehicle)
    for o in orders:
        valid(ORDER_SPEC, o)
    state = adapters.from_opentcs(vehicle, orders, {}, now=NOW)
    assert state["vehicle"] == {"x": 3.0, "y": 10.0, "battery": 0.4}
    assert state["pending"] == [{"id": "T001", "priority": 2, "due_in_s": 240.0, "dock": "D1"},
                                {"id": "T040", "due_in_s": -59.75, "dock": "D1"},
                                {"id": "T060", "priority": 2},
                                {"id": "T002", "due_in_s": 0.0, "dock": "D1"}]      # 07:00+01:00 is 06:00 UTC


@pytest.mark.parametrize("change, now, says", [
    (lambda v, o: o[0].update(deadline="tomorrow"), NOW,
     "orders[0].deadline is 'tomorrow'; expected an ISO 8601 date-time with its time zone"),
    (lambda v, o: o[0].update(deadline="2026-12-15T06:04:00"), NOW, "orders[0].deadline is '2026-12-15T06:04:00'; expected"),
    (lambda v, o: o[0].update(deadline="2026-12-15T06:04:00Z"), None, "orders[0].deadline is set and now is None"),
    (lambda v, o: o[0].update(deadline="2026-12-15T06:04:00Z"), datetime(2026, 12, 15, 6), "and now is datetime"),
    (lambda v, o: o[0].update(type="Park"), NOW, "orders[0].type is 'Park'; expected one of vehicle Vehicle-0002's acceptableOrderTypes ['Transport']"),
    (lambda v, o: v.update(energyLevel=101), NOW, "vehicle Vehicle-0002.energyLevel is 101; expected an integer percentage 0-100"),
    (lambda v, o: v.update(energyLevel=40.5), NOW, "energyLevel is 40.5; expected an integer percentage"),
    (lambda v, o: v.update(acceptableOrderTypes=[{"name": "Transport", "priority": "high"}]), NOW,
     "acceptableOrderTypes[0] is {'name': 'Transport', 'priority': 'high'}; expected {name: a string, priority: an integer}"),
])
def test_bad_opentcs_decision_attributes_are_refused_naming_the_field(change, now, says):
    vehicle = {**copy.deepcopy(VEHICLE), "acceptableOrderTypes": [{"name": "Transport", "priority": 0}]}
    orders = [{**order("T001"), "type": "Transport"}]
    change(vehicle, orders)
    with pytest.raises(LayoutError) as exc:
        adapters.from_opentcs(vehicle, orders, {}, now=now)
    assert says in str(exc.value) and "\n" not in str(exc.value)
    assert adapters.opentcs_accepts(VEHICLE, {**order("T001"), "type": "Park"})       # "*" takes any type
    assert not adapters.opentcs_accepts({**VEHICLE, "acceptableOrderTypes": []}, order("T001"))


def test_a_charge_answer_is_a_recharge_order_as_the_kernel_makes_its_own(paper_grid):
    """RechargeIdleVehiclesPhase's recharge order: the charger's location with the vehicle's recharge
    operation, type "Charge", dispensable unless the energy is critical; the names from the configuration."""
    charge = {"charge": "C1", "vehicle_cell": [14, 3]}
    names = adapters.OpenTcsNames(chargers={"C1": "Charger-01"})
    for energy, dispensable in ((60, True), (30, False)):                # 30: at energyLevelCritical
        vehicle = {**VEHICLE, "energyLevel": energy}
        method, path, body = adapters.opentcs_call(charge, [order("T001")], vehicle, names)
        assert (method, path) == ("POST", "/transportOrders/Recharge-")
        assert body == {"incompleteName": True, "intendedVehicle": "Vehicle-0002", "type": "Charge",
                        "dispensable": dispensable, "destinations": [{"locationName": "Charger-01", "operation": "CHARGE"}]}
        valid(ORDER_SPEC, body)
        with TestClient(opentcs_kernel({**plant(["T001"]), "Charger-01": {"CHARGE"}}, [vehicle])) as tcs:
            created = tcs.request(method, "/v8" + path, json=body)
            assert created.status_code == 200, created.text
            final, calls = assigned(tcs, created.json(), "Vehicle-0002")
            assert calls == ["trigger"] and final["type"] == "Charge"
            assert final["driveOrders"][0]["destination"] == {"destination": "Charger-01", "operation": "CHARGE", "properties": {}}
    # A charger not named in the configuration is the location of its own id; the operation may be set too.
    body = adapters.opentcs_call(charge, [], VEHICLE, adapters.OpenTcsNames(recharge_operation="Charge battery"))[2]
    assert body["destinations"] == [{"locationName": "C1", "operation": "Charge battery"}]
    with pytest.raises(LayoutError, match="energyLevel is 30 \\(critical\\); expected an order whose first operation is its rechargeOperation 'CHARGE', not 'Charge battery'"):
        adapters.opentcs_call(charge, [], {**VEHICLE, "energyLevel": 30}, adapters.OpenTcsNames(recharge_operation="Charge battery"))
    with pytest.raises(LayoutError, match="recharge order.type is 'Charge'; expected one of vehicle Vehicle-0002's acceptableOrderTypes \\['Transport'\\]"):
        adapters.opentcs_call(charge, [], {**VEHICLE, "acceptableOrderTypes": [{"name": "Transport", "priority": 0}]})


def test_at_critical_energy_the_kernel_takes_a_recharge_and_leaves_a_pickup(paper_grid):
    """OrderAssigner.vehicleCanTakeOrder: the adapter refuses the pickup before making it; made all the same,
    the kernel's dispatcher leaves it and its immediate assignment answers 200 without assigning it."""
    low = opentcs_vehicle("Vehicle-0002", 3000, 10000, energyLevel=20)
    state = adapters.from_opentcs(low, [order("T001")], {})
    assert state["vehicle"]["battery"] == 0.2                 # the service is asked all the same: it may answer charge
    with pytest.raises(LayoutError, match="energyLevel is 20 \\(critical\\)"):
        adapters.opentcs_call({"task": "T001"}, [order("T001")], low)
    with TestClient(opentcs_kernel(plant(["T001"]), [low])) as tcs:
        made = tcs.post("/v8/transportOrders/PICK-T001-", json={**order("T001"), "intendedVehicle": "Vehicle-0002"}).json()
        with pytest.raises(LayoutError, match="still|did not assign it now"):
            assigned(tcs, made, "Vehicle-0002")
        assert tcs.get(f"/v8/transportOrders/{made['name']}").json()["state"] == "DISPATCHABLE"
        method, path, body = adapters.opentcs_call({"charge": "C1"}, [order("T001")], low)
        final, calls = assigned(tcs, tcs.request(method, "/v8" + path, json=body).json(), "Vehicle-0002")
        assert final["state"] == "BEING_PROCESSED" and final["type"] == "Charge"


@pytest.mark.parametrize("answer, says", [
    ({"task": "T001", "charge": "C1"}, "answer has ['charge', 'task']; expected a \"task\" or a \"charge\" (not both)"),
    ({"aisle": "A1"}, "answer has ['aisle']"),
    ({"charge": ""}, "answer.charge is ''; expected an id from tasks.yaml `chargers`"),
    ({"task": "T999"}, "answer.task is 'T999'; expected the slot of one of the pending orders"),
])
def test_an_answer_the_adapter_cannot_send_is_refused(answer, says):
    with pytest.raises(LayoutError) as exc:
        adapters.opentcs_call(answer, [order("T001")], VEHICLE)
    assert says in str(exc.value)


def test_an_open_rmf_robot_and_its_pending_requests_become_a_dispatch_state(paper_grid):
    requests = [rmf_request("T001"), rmf_request("T040")]
    requests[1]["request"]["description"]["pickup"]["place"] = {"waypoint": "T040", "orientation": 0.0}  # place.json's other form
    state = adapters.from_open_rmf(FLEET, "forklift_1", requests, {"forklift_2": "T033"}, map_name="L1")
    assert state == {"vehicle": {"x": 3.0, "y": 10.0, "battery": 0.8},
                     "pending": [{"id": "T001", "dock": "D1"}, {"id": "T040", "dock": "D1"}], "destinations": ["T033"]}
    assert accepted(state, paper_grid)
    fleet = copy.deepcopy(FLEET)
    del fleet["robots"]["forklift_1"]["battery"]                       # robot_state.json requires none
    assert adapters.from_open_rmf(fleet, "forklift_1", requests, {}, map_name="L1")["vehicle"] == {"x": 3.0, "y": 10.0}
    direct = adapters.to_open_rmf(requests[1], "forklifts", "forklift_1")
    # robot_task_request.json requires type, robot, fleet, request; task_request.json category, description
    assert direct == {"type": "robot_task_request", "fleet": "forklifts", "robot": "forklift_1",
                      "request": requests[1]["request"]}
    valid(rmf_schema("robot_task_request"), direct)
    envelope = adapters.api_request(direct, "req-1")
    assert set(envelope) == {"json_msg", "request_id"} and json.loads(envelope["json_msg"]) == direct


def test_open_rmf_waypoints_by_name_and_by_index_go_through_the_layouts_mapping(paper_grid):
    waypoints = adapters.waypoints_of(paper_grid.task_ids)
    index = paper_grid.task_ids.index("T040")
    requests = [rmf_request("T001"), rmf_request(index), rmf_request({"waypoint": index + 1})]
    state = adapters.from_open_rmf(FLEET, "forklift_1", requests, {}, map_name="L1", waypoints=waypoints)
    assert [adapters.pending_id(e) for e in state["pending"]] == ["T001", "T040", paper_grid.task_ids[index + 1]]
    assert all(rmf_valid(r) for r in requests)
    with pytest.raises(LayoutError, match="waypoint index 3; expected a waypoint name, or a waypoint mapping"):
        adapters.from_open_rmf(FLEET, "forklift_1", [rmf_request(3)], {}, map_name="L1")
    with pytest.raises(LayoutError, match="waypoint 'Z9'; expected one of the layout's slots"):
        adapters.from_open_rmf(FLEET, "forklift_1", [rmf_request("Z9")], {}, map_name="L1", waypoints=waypoints)


@pytest.mark.parametrize("change, says", [
    (lambda v, o: v["pose"].update(position=None), "pose.position is None"),
    (lambda v, o: v["pose"]["position"].update(x="3000"), "pose.position.x is '3000'; expected a number"),
    (lambda v, o: o[0].update(destinations=[]), "orders[0].destinations is []"),
    (lambda v, o: o[0]["destinations"][0].pop("locationName"), "orders[0].destinations[0]: no 'locationName'"),
    # Triple: integer millimetres. Accepting 3000.5 silently was a bug (the issue).
    (lambda v, o: v["pose"]["position"].update(x=3000.5), "pose.position.x is 3000.5; expected an integer number of millimetres"),
    (lambda v, o: o[0]["destinations"][0].pop("operation"), "orders[0].destinations[0]: no 'operation'"),
    (lambda v, o: o[0].update(priority=1), "orders[0]: unknown key 'priority'"),
    (lambda v, o: o[0].update(properties={"a": 1}), "orders[0].properties is {'a': 1}; expected an object of strings"),
])
def test_bad_opentcs_messages_are_refused_naming_the_field(change, says):
    vehicle, orders = copy.deepcopy(VEHICLE), [order("T001")]
    change(vehicle, orders)
    with pytest.raises(LayoutError) as exc:
        adapters.from_opentcs(vehicle, orders, {})
    assert says in str(exc.value)


@pytest.mark.parametrize("change, says", [
    (lambda r: r["request"].update(category="clean"), "requests[0].request.category is 'clean'; expected \"delivery\""),
    (lambda r: r["request"]["description"]["pickup"].update(place=-3), "expected a waypoint name or index"),
    (lambda r: r["request"]["description"].pop("pickup"), "requests[0].request.description: no 'pickup'"),
    (lambda r: r["request"]["description"].pop("dropoff"), "requests[0].request.description: no 'dropoff'"),
    (lambda r: r["request"]["description"]["pickup"].pop("payload"), "description.pickup: no 'payload'"),
    (lambda r: r.update(type="robot_task_request"), "requests[0].type is 'robot_task_request'; expected \"dispatch_task_request\""),
])
def test_bad_open_rmf_messages_are_refused_naming_the_field(change, says):
    request = rmf_request("T001")
    change(request)
    with pytest.raises(LayoutError) as exc:
        adapters.from_open_rmf(FLEET, "forklift_1", [request], {}, map_name="L1")
    assert says in str(exc.value)
    with pytest.raises(LayoutError, match="fleet_state.robots: no 'forklift_9'"):
        adapters.from_open_rmf(FLEET, "forklift_9", [rmf_request("T001")], {}, map_name="L1")


def test_an_open_rmf_robot_on_another_map_or_not_idle_is_refused():
    fleet = copy.deepcopy(FLEET)
    with pytest.raises(LayoutError, match="location.map is 'L1'; expected 'B2-L1'"):
        adapters.from_open_rmf(fleet, "forklift_1", [rmf_request("T001")], {}, map_name="B2-L1")
    for status in ("error", "working", "charging", "offline"):
        fleet["robots"]["forklift_1"]["status"] = status
        valid(rmf_schema("fleet_state"), fleet)
        with pytest.raises(LayoutError, match=f"status is '{status}'; expected \"idle\""):
            adapters.from_open_rmf(fleet, "forklift_1", [rmf_request("T001")], {}, map_name="L1")


@pytest.mark.parametrize("change, says", [
    (dict(battery=1.5), "robot forklift_1.battery is 1.5; expected a state of charge from 0.0 (depleted) to 1.0"),
    (dict(battery="full"), "robot forklift_1.battery is 'full'"),
    (dict(battery=True), "robot forklift_1.battery is True"),
    (dict(task_id=7), "robot forklift_1.task_id is 7; expected a string (robot_state.json)"),
    (dict(unix_millis_time=1.5), "robot forklift_1.unix_millis_time is 1.5; expected an integer"),
    (dict(issues=[3]), "robot forklift_1.issues[0] is 3; expected an object"),
    (dict(issues=[{"category": "stuck", "detail": 4}]), "robot forklift_1.issues[0].detail is 4"),
    (dict(commission={"direct_tasks": "yes"}), "robot forklift_1.commission.direct_tasks is 'yes'; expected true or false (commission.json)"),
    (dict(mutex_groups={"locked": "m1"}), "robot forklift_1.mutex_groups.locked is 'm1'; expected a list of strings"),
    (dict(location={"map": "L1", "x": 3.0, "y": 10.0}), "robot forklift_1.location: no 'yaw'"),
    (dict(location={"map": "L1", "x": "3", "y": 10.0, "yaw": 0.0}), "robot forklift_1.location.x is '3'; expected a number (location_2D.json)"),
    (dict(status="asleep"), "robot forklift_1.status is 'asleep'; expected one of ['uninitialized'"),
    (dict(name=["forklift_1"]), "robot forklift_1.name is ['forklift_1']; expected a string"),
])
def test_the_whole_robot_state_is_checked_against_its_schema(change, says):
    fleet = copy.deepcopy(FLEET)
    fleet["robots"]["forklift_1"].update(change)
    assert not rmf_schema("fleet_state").is_valid(fleet)
    with pytest.raises(LayoutError) as exc:
        adapters.from_open_rmf(fleet, "forklift_1", [rmf_request("T001")], {}, map_name="L1")
    assert says in str(exc.value)


def test_an_open_rmf_robot_not_commissioned_for_direct_tasks_is_refused():
    fleet = copy.deepcopy(FLEET)
    fleet["robots"]["forklift_1"]["commission"] = {"dispatch_tasks": True, "direct_tasks": False}
    valid(rmf_schema("fleet_state"), fleet)
    with pytest.raises(LayoutError, match="commission.direct_tasks is false; expected true .*Uncommissioned"):
        adapters.from_open_rmf(fleet, "forklift_1", [rmf_request("T001")], {}, map_name="L1")
    rmf = FakeRmf(fleet)                                            # and the fleet adapter refuses it so
    (answer,) = rmf.publish(adapters.api_request(adapters.to_open_rmf(rmf_request("T001"), "forklifts", "forklift_1"), "r1"))
    with pytest.raises(LayoutError, match="Uncommissioned"):
        adapters.read_api_response(answer, "r1")


# ---------------------------------------------------------------- what the specs refuse, the adapters refuse

json_leaves = st.one_of(st.none(), st.booleans(), st.integers(-3, 3), st.floats(allow_nan=False), st.text(max_size=4),
                        st.sampled_from([[], {}, -1, 2.5, 3.0, "T001", [{"sku": "x"}]]))


def paths_of(tree, prefix=()):
    yield prefix
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield from paths_of(v, prefix + (k,))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            yield from paths_of(v, prefix + (i,))


@st.composite
def mutated(draw, base):
    """`base` with one to three of its nodes dropped or replaced by a JSON value, or a key added."""
    message = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        paths = list(paths_of(message))[1:]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent = message
        for p in path[:-1]:
            parent = parent[p]
        how = draw(st.sampled_from(["drop", "replace", "add"]))
        if how == "drop":
            del parent[path[-1]]
        elif how == "replace":
            parent[path[-1]] = copy.deepcopy(draw(json_leaves))   # a fresh {} or []: sampled_from gives one object
        elif isinstance(parent[path[-1]], dict):
            parent[path[-1]][draw(st.sampled_from(["extra", "priority", "x"]))] = copy.deepcopy(draw(json_leaves))
    return message


PROPERTY = settings(max_examples=300, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow])


@PROPERTY
@given(message=mutated(rmf_request("T001")))
def test_a_request_rmf_refuses_the_adapter_refuses(message):
    if rmf_valid(message):
        try:
            adapters.rmf_slot(message)
        except LayoutError:
            pass                                 # the adapter may refuse more (a category, a mapped waypoint)
        return
    with pytest.raises(LayoutError):
        adapters.rmf_slot(message)


def with_priority(slot, value=1) -> dict:
    message = copy.deepcopy(rmf_request(slot))
    message["request"]["priority"] = {"type": "binary", "value": value}
    return message


@PROPERTY
@given(message=mutated(with_priority("T001")))
def test_a_priority_or_dropoff_rmf_refuses_the_adapter_refuses(message):
    """What the schemas refuse, or a priority outside the fleet adapter's binary scheme (which it takes as
    low), the adapter refuses; it may refuse more (a dropoff by index with no dock mapping)."""
    if rmf_valid(message) and ("priority" not in message["request"]
                               or rmf_schema("priority_description__binary").is_valid(message["request"]["priority"])):
        try:
            adapters.rmf_pending(message)
        except LayoutError:
            pass
        return
    with pytest.raises(LayoutError):
        adapters.rmf_pending(message)


@PROPERTY
@given(robot=mutated(FLEET["robots"]["forklift_1"]))
def test_a_robot_state_rmf_refuses_the_adapter_refuses(robot):
    fleet = {"name": "forklifts", "robots": {"forklift_1": robot}}
    if rmf_schema("fleet_state").is_valid(fleet):
        try:
            adapters.from_open_rmf(fleet, "forklift_1", [rmf_request("T001")], {}, map_name="L1")
        except LayoutError:
            pass                                 # the adapter may refuse more (not idle, no location, another map)
        return
    with pytest.raises(LayoutError):
        adapters.from_open_rmf(fleet, "forklift_1", [rmf_request("T001")], {}, map_name="L1")


@pytest.mark.slow
@PROPERTY
@given(message=mutated(order("T001")))
def test_an_order_the_opentcs_spec_refuses_the_adapter_refuses(message):
    if ORDER_SPEC.is_valid(message):
        adapters.opentcs_slot(message)
        return
    with pytest.raises(LayoutError):
        adapters.opentcs_slot(message)


@pytest.mark.slow
@PROPERTY
@given(position=mutated({"x": 3000, "y": 10000, "z": 0}))
def test_a_position_the_opentcs_spec_refuses_the_adapter_refuses(position):
    """The adapter reads x and y (not z): a Triple the spec refuses for its x or y, it refuses."""
    def vehicle(at):
        return {**VEHICLE, "pose": {"position": at, "orientationAngle": 90.0}}
    with_z = {**position, "z": 0} if isinstance(position, dict) else position
    if VEHICLE_SPEC.is_valid(vehicle(with_z)):
        adapters.from_opentcs(vehicle(position), [order("T001")], {})
        return
    with pytest.raises(LayoutError):
        adapters.from_opentcs(vehicle(position), [order("T001")], {})


# ---------------------------------------------------------------- end to end, against the fake kernels

@pytest.fixture(scope="module")
def service(tmp_path_factory):
    """The service on a fresh copy of paper_two_aisle, with a charger C1 in its lower-left corner, and its
    committed promoted model."""
    from pipeline.serve.app import create_app
    from pipeline.stages import ingest, segment
    root = tmp_path_factory.mktemp("adapters_serve")
    layout = shutil.copytree(PAPER_LAYOUT, root / "layouts" / PAPER_LAYOUT.name)
    tasks = layout / "tasks.yaml"
    tasks.write_text(tasks.read_text() + "chargers:\n  - {id: C1, x: 0.6, y: 1.8}\n")
    with open(layout / "layout.yaml", "a") as f:       # a reassignment that saves 2 s is worth it on this small floor
        f.write("simulate: {fleet_hysteresis_s: 2.0}\n")
    ingest.run(layout, root / "artifacts")     # tasks.yaml is not the one the model's card names: the service
    segment.run(layout, root / "artifacts")    # rebuilds no file for a model trained on other inputs
    shutil.copytree(REPO / "artifacts" / PAPER_LAYOUT.name / "promoted", root / "artifacts" / layout.name / "promoted")
    with TestClient(create_app(layout, root / "artifacts", log_dir=root / "logs")) as client:
        yield client


def plant(slots) -> dict[str, set[str]]:
    """The kernel's locations: each slot's (its type allows "Load cargo"), the dock D1 ("Unload cargo")
    and the charger C1 (the vehicles' recharge operation, "CHARGE")."""
    return {**{t: {"Load cargo"} for t in slots}, "D1": {"Unload cargo"}, "C1": {"CHARGE"}}


def assigned(tcs, created: dict, vehicle: str) -> tuple[dict, list[str]]:
    """Follow opentcs_assignment's calls against the kernel `tcs` from the order it `created`: the order
    at the end and the calls made."""
    order_, after, calls = created, None, []
    while (call := adapters.opentcs_assignment(order_, vehicle, after)) is not None:
        method, path, _ = call
        answer = tcs.request(method, "/v8" + path)
        assert answer.status_code == 200, answer.text
        calls.append(path.rsplit("/", 1)[1])
        after = calls[-1]
        order_ = tcs.get(f"/v8/transportOrders/{created['name']}").json()
        valid(opentcs_body("/transportOrders/{NAME}", "get", 200), order_)
    return order_, calls


@SERVICE
def test_opentcs_end_to_end_task_in_decision_out_order_assigned(service, paper_grid):
    kernel = opentcs_kernel(plant(paper_grid.task_ids),
                            [opentcs_vehicle("Vehicle-0001", 9000, 4000, "PROCESSING_ORDER", "PICK-T002-0"), VEHICLE])
    with TestClient(kernel) as tcs:
        (free,) = tcs.get("/v8/vehicles", params={"procState": "IDLE"}).json()
        valid(VEHICLE_SPEC, free)
        orders = [order("T001"), order("T040"), order("T060")]
        state = adapters.from_opentcs(free, orders, {"Vehicle-0001": "T002"})
        decision = service.post("/v1/dispatch", json=state).json()
        assert decision["task"] == "T040"
        method, path, body = adapters.opentcs_call(decision, orders, free)
        assert path == "/transportOrders/PICK-T040-"
        created = tcs.request(method, "/v8" + path, json=body)
        assert created.status_code == 200, created.text
        valid(CREATED_SPEC, created.json())
        assert created.json()["name"] != f"PICK-{decision['task']}-"           # the kernel completed the name
        assert created.json()["state"] == "RAW"
        # Naming the order by the name sent finds none, as the spec answers:
        assert tcs.post(f"/v8{path}/immediateAssignment").status_code == 404
        final, calls = assigned(tcs, created.json(), free["name"])
        assert calls == ["trigger"]                  # the dispatcher's run assigned it to its intended vehicle
        assert final["state"] == "BEING_PROCESSED" and final["processingVehicle"] == "Vehicle-0002"
        assert final["driveOrders"][0]["destination"]["destination"] == "T040"
        assert tcs.get("/v8/vehicles", params={"procState": "IDLE"}).json() == []


@SERVICE
def test_opentcs_fleet_end_to_end_a_reassignment_withdraws_and_redispatches(service, paper_grid):
    """POST /v1/assign through the openTCS adapter: Vehicle-0001 stands free at T001's pick, Vehicle-0002 drives
    empty to T001 from T060's (assigned 120 s ago), Vehicle-0003 picks at T040; T059 is pending. The matching
    (fleet_hysteresis_s 2 s in this layout) gives T001 to Vehicle-0001 and T059 to Vehicle-0002; the adapter's
    calls withdraw Vehicle-0002's order, create T001's again for Vehicle-0001 and T059's for Vehicle-0002, and
    one dispatcher run (which first ends the withdrawal) assigns both, as the kernel's rules say."""
    fleet = [opentcs_vehicle("Vehicle-0001", 1800, 4200), opentcs_vehicle("Vehicle-0002", 10200, 17400),
             opentcs_vehicle("Vehicle-0003", 7800, 12600)]
    kernel = opentcs_kernel(plant(paper_grid.task_ids), fleet)
    with TestClient(kernel) as tcs:
        for vehicle, slot in ((fleet[1], "T001"), (fleet[2], "T040")):
            method, path, body = adapters.to_opentcs(f"PICK-{slot}-", order(slot), vehicle)
            assigned(tcs, tcs.request(method, "/v8" + path, json=body).json(), vehicle["name"])
        picking = kernel.state.orders[kernel.state.vehicles["Vehicle-0003"]["transportOrder"]]
        picking["driveOrders"][0]["state"] = "OPERATING"                  # Vehicle-0003 has reached its pick
        vehicles = tcs.get("/v8/vehicles").json()
        processed = {v["transportOrder"]: tcs.get(f"/v8/transportOrders/{v['transportOrder']}").json()
                     for v in vehicles if v["transportOrder"]}
        for o in processed.values():
            valid(opentcs_body("/transportOrders/{NAME}", "get", 200), o)
        pending = [order("T059")]
        request = adapters.from_opentcs_fleet(vehicles, pending, processed, now=NOW + timedelta(seconds=120))
        assert [(v["id"], v.get("task"), v.get("held_s")) for v in request["vehicles"]] == [
            ("Vehicle-0001", None, None), ("Vehicle-0002", "T001", 120.0)]
        assert request["pending"] == ["T059"] and request["destinations"] == ["T040"]
        answer = service.post("/v1/assign", json=request).json()
        assert [a["task"] for a in answer["assignments"]] == ["T001", "T059"], answer
        withdrawn = kernel.state.vehicles["Vehicle-0002"]["transportOrder"]
        calls = adapters.to_opentcs_fleet(answer, vehicles, pending, processed)
        assert [path for _, path, _ in calls] == [f"/transportOrders/{withdrawn}/withdrawal", "/transportOrders/PICK-T001-",
                                                  "/transportOrders/PICK-T059-", "/transportOrders/dispatcher/trigger"]
        for method, path, body in calls:
            if body is not None:
                valid(ORDER_SPEC, body)
            assert tcs.request(method, "/v8" + path, json=body).status_code == 200, path
        assert kernel.state.orders[withdrawn]["state"] == "FAILED"
        doing = {name: kernel.state.orders[v["transportOrder"]] for name, v in kernel.state.vehicles.items()}
        assert {name: (o["state"], o["driveOrders"][0]["destination"]["destination"]) for name, o in doing.items()} == {
            "Vehicle-0001": ("BEING_PROCESSED", "T001"), "Vehicle-0002": ("BEING_PROCESSED", "T059"),
            "Vehicle-0003": ("BEING_PROCESSED", "T040")}


@SERVICE
def test_opentcs_fleet_a_held_vehicle_keeps_its_order_and_nothing_is_withdrawn(service, paper_grid):
    """The same fleet with Vehicle-0002's order assigned 1 s ago (under the 2 s hysteresis): it keeps T001, the
    free vehicle takes T059, and the only calls are T059's creation and the dispatcher's run."""
    fleet = [opentcs_vehicle("Vehicle-0001", 1800, 4200), opentcs_vehicle("Vehicle-0002", 10200, 17400)]
    kernel = opentcs_kernel(plant(paper_grid.task_ids), fleet)
    with TestClient(kernel) as tcs:
        method, path, body = adapters.to_opentcs("PICK-T001-", order("T001"), fleet[1])
        assigned(tcs, tcs.request(method, "/v8" + path, json=body).json(), "Vehicle-0002")
        vehicles = tcs.get("/v8/vehicles").json()
        processed = {v["transportOrder"]: tcs.get(f"/v8/transportOrders/{v['transportOrder']}").json()
                     for v in vehicles if v["transportOrder"]}
        request = adapters.from_opentcs_fleet(vehicles, [order("T059")], processed, now=NOW + timedelta(seconds=1))
        answer = service.post("/v1/assign", json=request).json()
        assert [a["task"] for a in answer["assignments"]] == ["T059", "T001"] and answer["reassigned"] == []
        calls = adapters.to_opentcs_fleet(answer, vehicles, [order("T059")], processed)
        assert [path for _, path, _ in calls] == ["/transportOrders/PICK-T059-", "/transportOrders/dispatcher/trigger"]


POINT = opentcs_component("schemas/objects-states/point.yaml", "Point")


def point(name: str, x_mm: int, y_mm: int, kind: str = "PARK_POSITION") -> dict:
    """A whole v8 Point (schemas/objects-states/point.yaml: every required field) at (x, y) mm."""
    out = {"name": name, "properties": {}, "pose": {"position": {"x": x_mm, "y": y_mm, "z": 0}, "orientationAngle": None},
           "type": kind, "incomingPaths": [], "outgoingPaths": [], "attachedLinks": [], "occupyingVehicle": None,
           "vehicleEnvelopes": {}, "maxVehicleBoundingBox": {"length": 1000, "width": 1000, "height": 1000,
                                                             "referenceOffset": {"x": 0, "y": 0}},
           "layout": {"labelOffset": {"x": 0, "y": 0}, "layerId": 0}}
    valid(POINT, out)
    return out


@SERVICE
def test_opentcs_fleet_parks_a_free_vehicle_and_takes_one_back_from_parking(service, paper_grid):
    """Vehicle-0002 is on a parking order (dispensable) beside T059's pick, Vehicle-0001 stands free; T059 is
    pending and the request asks for parking. The matching gives T059 to the parking vehicle, which the kernel
    counts as free, and parks the other: the adapter creates T059's order for Vehicle-0002 (reserved by the
    dispatcher, which withdraws the parking order and assigns T059 once the vehicle is idle: a second run, which
    the kernel makes by itself) and a parking order to the PARK_POSITION point nearest the answer's parking cell
    (a HALT_POSITION point is never one), with operation PARK, as the kernel's own parking orders."""
    fleet = [opentcs_vehicle("Vehicle-0001", 1800, 4200), opentcs_vehicle("Vehicle-0002", 10200, 17400)]
    points = [point("Park-01", 600, 1800), point("Park-02", 9000, 22800), point("Halt-01", 4200, 12000, "HALT_POSITION")]
    parks = adapters.park_positions(points)
    assert sorted(parks) == ["Park-01", "Park-02"]
    kernel = opentcs_kernel(plant(paper_grid.task_ids), fleet, frozenset(p["name"] for p in points))
    with TestClient(kernel) as tcs:
        bad = {"incompleteName": True, "destinations": [{"locationName": "Park-02", "operation": "Load cargo"}]}
        refused = tcs.post("/v8/transportOrders/X-", json=bad)          # the kernel's rule for a point
        assert refused.status_code == 400 and "not a valid operation for point destination Park-02" in refused.text
        method, path, body = adapters.park_order(fleet[1], {"x": 9.0, "y": 22.8}, parks, set(), adapters.OpenTcsNames())
        assigned(tcs, tcs.request(method, "/v8" + path, json=body).json(), "Vehicle-0002")
        vehicles = tcs.get("/v8/vehicles").json()
        processed = {v["transportOrder"]: tcs.get(f"/v8/transportOrders/{v['transportOrder']}").json()
                     for v in vehicles if v["transportOrder"]}
        request = adapters.from_opentcs_fleet(vehicles, [order("T059")], processed, now=NOW)
        assert [(v["id"], v.get("task")) for v in request["vehicles"]] == [("Vehicle-0001", None), ("Vehicle-0002", None)]
        answer = service.post("/v1/assign", json={**request, "park": True}).json()
        assert [a["task"] for a in answer["assignments"]] == [None, "T059"] and "park" in answer["assignments"][0]
        calls = adapters.to_opentcs_fleet(answer, vehicles, [order("T059")], processed, parks=parks)
        assert [path for _, path, _ in calls] == ["/transportOrders/Park-", "/transportOrders/PICK-T059-",
                                                  "/transportOrders/dispatcher/trigger"]
        nearest = min(parks, key=lambda n: np.hypot(*np.subtract(parks[n], [answer["assignments"][0]["park"][k]
                                                                            for k in ("x", "y")])))
        assert calls[0][2]["destinations"] == [{"locationName": nearest, "operation": "PARK", "properties": {}}]
        assert calls[0][2]["dispensable"] and calls[0][2]["type"] == "Park"
        for method, path, body in calls + [adapters.DISPATCHER]:             # the kernel's own next run
            if body is not None:
                valid(ORDER_SPEC, body)
            assert tcs.request(method, "/v8" + path, json=body).status_code == 200, path
        doing = {name: kernel.state.orders[v["transportOrder"]] for name, v in kernel.state.vehicles.items()}
        assert {name: (o["state"], o["type"], o["driveOrders"][0]["destination"]["destination"])
                for name, o in doing.items()} == {"Vehicle-0001": ("BEING_PROCESSED", "Park", nearest),
                                                  "Vehicle-0002": ("BEING_PROCESSED", "-", "T059")}


def test_opentcs_fleet_refuses_an_order_it_cannot_read_and_an_answer_for_another_fleet(paper_grid):
    vehicle = opentcs_vehicle("Vehicle-0002", 3000, 10000, "PROCESSING_ORDER", "PICK-T002-0")
    with pytest.raises(LayoutError, match=r"vehicles\[0\]\.transportOrder is 'PICK-T002-0'; expected that order"):
        adapters.from_opentcs_fleet([vehicle], [], {})
    answer = {"assignments": [{"vehicle": "Vehicle-0009", "task": "T001"}], "reassigned": [], "unassigned": []}
    with pytest.raises(LayoutError, match="vehicle 'Vehicle-0009'; expected one of the vehicles given"):
        adapters.to_opentcs_fleet(answer, [VEHICLE], [order("T001")], {})


@SERVICE
def test_opentcs_end_to_end_a_low_battery_gets_a_recharge_order(service, paper_grid):
    """A vehicle at 4% with orders due soon: the service sends it to charge (it could finish none and still
    reach C1 above the reserve); the answer becomes the recharge order, which the kernel assigns to it."""
    low = {**VEHICLE, "energyLevel": 4}
    kernel = opentcs_kernel(plant(paper_grid.task_ids), [low])
    with TestClient(kernel) as tcs:
        (free,) = tcs.get("/v8/vehicles", params={"procState": "IDLE"}).json()
        orders = [{**order("T001"), "deadline": "2026-12-15T06:02:00Z"}, order("T040")]
        state = adapters.from_opentcs(free, orders, {}, now=NOW)
        assert state["vehicle"]["battery"] == 0.04 and state["pending"][0]["due_in_s"] == 120.0
        decision = service.post("/v1/dispatch", json=state).json()
        assert decision["charge"] == "C1" and "task" not in decision, decision
        method, path, body = adapters.opentcs_call(decision, orders, free)
        valid(ORDER_SPEC, body)
        created = tcs.request(method, "/v8" + path, json=body)
        assert created.status_code == 200, created.text
        final, _ = assigned(tcs, created.json(), free["name"])
        assert final["state"] == "BEING_PROCESSED" and final["processingVehicle"] == free["name"]
        assert final["driveOrders"][0]["destination"] == {**final["driveOrders"][0]["destination"],
                                                          "destination": "C1", "operation": "CHARGE"}


def test_opentcs_an_order_the_dispatcher_leaves_is_assigned_now(paper_grid):
    """A vehicle charging short of energyLevelFullyRecharged, or paused, is no candidate of the kernel's own
    dispatcher (IsAvailableForAnyOrder) but may be assigned an order now (TransportOrderAssignmentChecker)."""
    for vehicle in (opentcs_vehicle("Vehicle-0002", 3000, 10000, state="CHARGING", energyLevel=60),
                    opentcs_vehicle("Vehicle-0002", 3000, 10000, paused=True)):
        with TestClient(opentcs_kernel(plant(paper_grid.task_ids), [vehicle])) as tcs:
            method, path, body = adapters.to_opentcs("PICK-T001-", order("T001"), vehicle)
            created = tcs.request(method, "/v8" + path, json=body).json()
            final, calls = assigned(tcs, created, "Vehicle-0002")
            assert calls == ["trigger", "immediateAssignment"]
            assert final["state"] == "BEING_PROCESSED" and final["processingVehicle"] == "Vehicle-0002"


def test_opentcs_fake_kernel_assigns_as_the_kernel_does(paper_grid):
    """The kernel's rules (tests/fake_kernels.py names the openTCS source of each): an order is made RAW;
    assigning it at once is refused with a 500 (a KernelRuntimeException: the spec's 400 is never sent);
    after the dispatcher's run it is DISPATCHABLE, and a vehicle the kernel vetoes is refused by name."""
    respected = opentcs_vehicle("Vehicle-0003", 0, 0, integrationLevel="TO_BE_RESPECTED")
    with TestClient(opentcs_kernel(plant(["T001"]), [respected])) as tcs:
        made = tcs.post("/v8/transportOrders/X", json={**order("T001"), "incompleteName": False,
                                                       "intendedVehicle": "Vehicle-0003"}).json()
        assert made["state"] == "RAW"
        now = tcs.post("/v8/transportOrders/X/immediateAssignment")
        assert now.status_code == 500 and now.status_code not in opentcs_statuses(
            "/transportOrders/{NAME}/immediateAssignment", "post")
        assert now.json() == ["Could not assign transport order 'X' to vehicle 'Vehicle-0003': TRANSPORT_ORDER_STATE_INVALID"]
        assert tcs.post("/v8/transportOrders/dispatcher/trigger").status_code == 200
        assert tcs.get("/v8/transportOrders/X").json()["state"] == "DISPATCHABLE"      # not assigned: not UTILIZED
        now = tcs.post("/v8/transportOrders/X/immediateAssignment")
        assert now.status_code == 500 and now.json()[0].endswith(": VEHICLE_INTEGRATION_LEVEL_INVALID")


def test_opentcs_fake_kernel_refuses_as_the_spec_says(paper_grid):
    with TestClient(opentcs_kernel(plant(["T001"]), [VEHICLE])) as tcs:
        r = tcs.post("/v8/transportOrders/X", json={"destinations": [{"locationName": "T001"}]})
        assert r.status_code == 400 and "'operation' is a required property" in r.json()[0]
        assert tcs.post("/v8/transportOrders/X", json=order("T999")).status_code == 404
        wrong = {"destinations": [{"locationName": "T001", "operation": "Unload cargo"}]}
        r = tcs.post("/v8/transportOrders/X", json=wrong)             # TransportOrderPoolManager.toDriveOrders
        assert r.status_code == 400 and r.json() == ["Unload cargo is not a valid operation for location destination T001"]
        assert tcs.post("/v8/transportOrders/X", json={**order("T001"), "incompleteName": False}).status_code == 200
        assert tcs.post("/v8/transportOrders/X", json={**order("T001"), "incompleteName": False}).status_code == 409


@SERVICE
def test_open_rmf_end_to_end_a_low_battery_gets_its_charger(service, paper_grid):
    """A robot at 3%: the service sends it to charge; the answer becomes the ChargingAssignments that makes
    C1 its charging waypoint in the fleet adapter."""
    fleet = copy.deepcopy(FLEET)
    fleet["robots"]["forklift_1"]["battery"] = 0.03
    rmf = FakeRmf(fleet, waypoints={"C1", *paper_grid.task_ids})      # the navigation graph has the charger
    waypoints = adapters.waypoints_of(paper_grid.task_ids)
    requests = [rmf_request("T001"), rmf_request("T040")]
    state = adapters.from_open_rmf(rmf.fleet_state, "forklift_1", requests, {}, map_name="L1", waypoints=waypoints)
    assert state["vehicle"]["battery"] == 0.03
    decision = service.post("/v1/dispatch", json=state).json()
    assert decision["charge"] == "C1" and "task" not in decision, decision
    topic, message = adapters.open_rmf_call(decision, requests, rmf.fleet_state["name"], "forklift_1",
                                            waypoints=waypoints)
    assert topic == "charging_assignments"
    rmf.charging_assignments(message)
    assert rmf.chargers["forklift_1"]["waypoint"] == "C1" and not rmf.chargers["forklift_1"]["wait"]


@SERVICE
def test_open_rmf_end_to_end_task_in_decision_out_task_assigned(service, paper_grid):
    rmf = FakeRmf(copy.deepcopy(FLEET))
    waypoints = adapters.waypoints_of(paper_grid.task_ids)
    requests = [rmf_request("T001"), rmf_request(paper_grid.task_ids.index("T040"))]
    for r in requests:
        assert rmf_valid(r)
    state = adapters.from_open_rmf(rmf.fleet_state, "forklift_1", requests, {"forklift_2": "T033"},
                                   map_name="L1", waypoints=waypoints)
    decision = service.post("/v1/dispatch", json=state).json()
    topic, direct = adapters.open_rmf_call(decision, requests, rmf.fleet_state["name"], "forklift_1", waypoints=waypoints)
    assert topic == "task_api_requests"
    valid(rmf_schema("robot_task_request"), direct)
    (response,) = rmf.publish(adapters.api_request(direct, "dispatch-req-0001"))   # TYPE_RESPONDING, no acknowledgement
    assert adapters.read_api_response(response, "other-id") is None
    task = adapters.read_api_response(response, "dispatch-req-0001")
    valid(rmf_schema("task_state"), task)
    assert task["assigned_to"] == {"group": "forklifts", "name": "forklift_1"}
    assert task["booking"]["id"] == "dispatch-req-0001"                # the fleet adapter books it by the request's id
    assert rmf.fleet_state["robots"]["forklift_1"]["task_id"] == task["booking"]["id"]
    # A refusal comes back as RMF's errors.
    broken = copy.deepcopy(direct)
    del broken["request"]["description"]["dropoff"]
    (refusal,) = rmf.publish(adapters.api_request(broken, "dispatch-req-0002"))
    with pytest.raises(LayoutError, match="RMF refused the task.*dropoff"):
        adapters.read_api_response(refusal, "dispatch-req-0002")


def test_the_fake_fleet_adapter_answers_only_for_its_own_robots():
    """A request for another fleet's robot, or another robot, is answered by none of this fleet's robots (as
    the real fleet adapter: TaskManager::_handle_direct_request returns); a request the schema refuses is
    answered by every robot's TaskManager, each with error 5."""
    rmf = FakeRmf(copy.deepcopy(FLEET))
    for fleet, robot in (("tuggers", "forklift_1"), ("forklifts", "forklift_9")):
        message = adapters.to_open_rmf(rmf_request("T001"), fleet, robot)
        valid(rmf_schema("robot_task_request"), message)
        assert rmf.publish(adapters.api_request(message, "r1")) == []
    assert rmf.tasks == {}
    broken = {"type": "robot_task_request", "fleet": "forklifts", "request": rmf_request("T001")["request"]}
    answers = rmf.publish(adapters.api_request(broken, "r2"))
    assert len(answers) == len(FLEET["robots"])
    for answer in answers:
        with pytest.raises(LayoutError, match="RMF refused the task.*Invalid request format.*'robot' is a required property"):
            adapters.read_api_response(answer, "r2")
    clean = adapters.to_open_rmf({"request": {**rmf_request("T001")["request"], "category": "clean"}}, "forklifts", "forklift_1")
    with pytest.raises(LayoutError, match="does not support task category \\[clean\\]"):
        adapters.read_api_response(rmf.publish(adapters.api_request(clean, "r3"))[0], "r3")
    # An acknowledgement (the API server's, ApiResponse.TYPE_ACKNOWLEDGE) is no answer yet.
    assert adapters.read_api_response({"type": 1, "json_msg": "", "request_id": "r3"}, "r3") is None


@SERVICE
def test_open_rmf_fleet_end_to_end_a_reassignment_cancels_and_requests_again(service, paper_grid):
    """POST /v1/assign through the Open-RMF adapter: forklift_1 idle at T001's pick, forklift_2 driving empty to
    T001 from T060's (its direct task booked as dispatch-req-0001), forklift_3 picking at T040, T059 pending.
    The matching (fleet_hysteresis_s 2 s in this layout) gives T001 to forklift_1 and T059 to forklift_2; the
    adapter's messages cancel forklift_2's task (its TaskManager alone answers) and request T001 for forklift_1
    and T059 for forklift_2, which the fleet adapter books for those robots."""
    fleet = {"name": "forklifts", "robots": {
        "forklift_1": {"name": "forklift_1", "status": "idle", "location": {"map": "L1", "x": 1.8, "y": 4.2, "yaw": 0.0}},
        "forklift_2": {"name": "forklift_2", "status": "idle", "location": {"map": "L1", "x": 10.2, "y": 17.4, "yaw": 0.0}},
        "forklift_3": {"name": "forklift_3", "status": "working", "task_id": "delivery-3",
                       "location": {"map": "L1", "x": 7.8, "y": 12.6, "yaw": 0.0}}}}
    rmf = FakeRmf(fleet)
    waypoints = adapters.waypoints_of(paper_grid.task_ids)
    sent = rmf_request("T001")
    (booked,) = rmf.publish(adapters.api_request(adapters.to_open_rmf(sent, "forklifts", "forklift_2"), "dispatch-req-0001"))
    adapters.read_api_response(booked, "dispatch-req-0001")
    rmf.fleet_state["robots"]["forklift_2"]["status"] = "working"
    driving, pending = {"forklift_2": sent}, [rmf_request("T059")]
    request = adapters.from_open_rmf_fleet(rmf.fleet_state, pending, driving, {"forklift_2": "T001", "forklift_3": "T040"},
                                           map_name="L1", waypoints=waypoints)
    assert [(v["id"], v.get("task")) for v in request["vehicles"]] == [("forklift_1", None), ("forklift_2", "T001")]
    assert request["pending"] == ["T059"] and request["destinations"] == ["T040"]
    answer = service.post("/v1/assign", json=request).json()
    assert [a["task"] for a in answer["assignments"]] == ["T001", "T059"], answer
    messages = adapters.to_open_rmf_fleet(answer, pending, driving, {"forklift_2": "dispatch-req-0001"}, "forklifts",
                                          waypoints=waypoints)
    assert [(m["type"], m.get("robot")) for _, m in messages] == [
        ("cancel_task_request", None), ("robot_task_request", "forklift_1"), ("robot_task_request", "forklift_2")]
    for i, (topic, message) in enumerate(messages):
        assert topic == "task_api_requests"
        valid(rmf_schema(message["type"]), message)
        answers = rmf.publish(adapters.api_request(message, f"fleet-req-{i}"))
        assert len(answers) == 1 and json.loads(answers[0]["json_msg"])["success"] is True, answers
    robots = rmf.fleet_state["robots"]
    assert (robots["forklift_1"]["task_id"], robots["forklift_2"]["task_id"]) == ("fleet-req-1", "fleet-req-2")
    assert rmf.tasks["fleet-req-1"]["request"]["description"] == sent["request"]["description"]   # T001 requested again
    assert "dispatch-req-0001" not in rmf.tasks


@SERVICE
def test_open_rmf_fleet_a_held_robot_keeps_its_task(service, paper_grid):
    """forklift_2's task given 1 s ago (under the 2 s hysteresis): it keeps T001, nothing is cancelled."""
    fleet = {"name": "forklifts", "robots": {
        "forklift_1": {"name": "forklift_1", "status": "idle", "location": {"map": "L1", "x": 1.8, "y": 4.2, "yaw": 0.0}},
        "forklift_2": {"name": "forklift_2", "status": "working", "task_id": "dispatch-req-0001",
                       "location": {"map": "L1", "x": 10.2, "y": 17.4, "yaw": 0.0}}}}
    waypoints = adapters.waypoints_of(paper_grid.task_ids)
    driving, pending = {"forklift_2": rmf_request("T001")}, [rmf_request("T059")]
    request = adapters.from_open_rmf_fleet(fleet, pending, driving, {}, map_name="L1", waypoints=waypoints,
                                           held_s={"forklift_2": 1.0})
    answer = service.post("/v1/assign", json=request).json()
    messages = adapters.to_open_rmf_fleet(answer, pending, driving, {"forklift_2": "dispatch-req-0001"}, "forklifts",
                                          waypoints=waypoints)
    assert [(m["type"], m.get("robot")) for _, m in messages] == [("robot_task_request", "forklift_1")]
    with pytest.raises(LayoutError, match="driving names robot 'forklift_9'"):
        adapters.from_open_rmf_fleet(fleet, pending, {"forklift_9": rmf_request("T001")}, {}, map_name="L1",
                                     waypoints=waypoints)


@SERVICE
def test_open_rmf_fleet_parks_a_free_robot_and_takes_one_back_from_parking(service, paper_grid):
    """forklift_2 is on a parking task (a composed go_to_place, booked as park-req-0001) beside T059's pick,
    forklift_1 idle; T059 pending, parking asked for. The matching gives T059 to the parking robot and parks the
    other: the adapter's messages park forklift_1 at the waypoint nearest its parking cell, cancel forklift_2's
    parking and request T059 for it, which the fleet adapter takes (a parking waypoint not in its navigation
    graph it refuses, error 6)."""
    from pipeline.serve.adapters.openrmf_fleet import park_request
    parks = {"park_A": (0.6, 1.8), "park_B": (9.0, 22.8)}
    fleet = {"name": "forklifts", "robots": {
        "forklift_1": {"name": "forklift_1", "status": "idle", "location": {"map": "L1", "x": 1.8, "y": 4.2, "yaw": 0.0}},
        "forklift_2": {"name": "forklift_2", "status": "idle", "location": {"map": "L1", "x": 10.2, "y": 17.4, "yaw": 0.0}}}}
    waypoints = adapters.waypoints_of(paper_grid.task_ids)
    rmf = FakeRmf(fleet, waypoints={*paper_grid.task_ids, "D1", *parks})
    (booked,) = rmf.publish(adapters.api_request(park_request("forklift_2", {"x": 9.0, "y": 22.8}, parks, set(),
                                                              "forklifts"), "park-req-0001"))
    adapters.read_api_response(booked, "park-req-0001")
    rmf.fleet_state["robots"]["forklift_2"]["status"] = "working"
    pending, parking = [rmf_request("T059")], {"forklift_2": "park-req-0001"}
    request = adapters.from_open_rmf_fleet(rmf.fleet_state, pending, {}, {}, map_name="L1", waypoints=waypoints,
                                           parking=parking)
    assert [(v["id"], v.get("task")) for v in request["vehicles"]] == [("forklift_1", None), ("forklift_2", None)]
    answer = service.post("/v1/assign", json={**request, "park": True}).json()
    assert [a["task"] for a in answer["assignments"]] == [None, "T059"] and "park" in answer["assignments"][0]
    messages = adapters.to_open_rmf_fleet(answer, pending, {}, {}, "forklifts", waypoints=waypoints, parks=parks,
                                          parking=parking)
    assert [(m["type"], m.get("robot")) for _, m in messages] == [
        ("robot_task_request", "forklift_1"), ("cancel_task_request", None), ("robot_task_request", "forklift_2")]
    park = answer["assignments"][0]["park"]
    nearest = min(parks, key=lambda n: np.hypot(parks[n][0] - park["x"], parks[n][1] - park["y"]))
    for i, (_, message) in enumerate(messages):
        valid(rmf_schema(message["type"]), message)
        answers = rmf.publish(adapters.api_request(message, f"fleet-req-{i}"))
        assert len(answers) == 1 and json.loads(answers[0]["json_msg"])["success"] is True, answers
    robots = rmf.fleet_state["robots"]
    assert (robots["forklift_1"]["task_id"], robots["forklift_2"]["task_id"]) == ("fleet-req-0", "fleet-req-2")
    phases = rmf.tasks["fleet-req-0"]["request"]["description"]["phases"]
    assert phases == [{"activity": {"category": "go_to_place", "description": nearest}}]
    assert rmf.tasks["fleet-req-2"]["request"] == pending[0]["request"] and "park-req-0001" not in rmf.tasks
    unknown = park_request("forklift_1", park, {"park_Z": (0.0, 0.0)}, set(), "forklifts")
    (refused,) = rmf.publish(adapters.api_request(unknown, "fleet-req-9"))
    assert "waypoint name for Place [park_Z] cannot be found" in refused["json_msg"]


def test_an_open_rmf_priority_and_dropoff_become_the_states_attributes(paper_grid):
    """task_request's priority in the one scheme the fleet adapter takes (priority_description__binary.json:
    value 1 high, 0 low) is the class; the dropoff's waypoint, through `docks`, the dock."""
    high = copy.deepcopy(rmf_request("T001"))
    high["request"]["priority"] = {"type": "binary", "value": 1}
    low = copy.deepcopy(rmf_request("T040"))
    low["request"]["priority"] = {"type": "binary", "value": 0}
    low["request"]["description"]["dropoff"]["place"] = 64                      # the dock's index in the graph
    for r in (high, low):
        assert rmf_valid(r) and rmf_schema("priority_description__binary").is_valid(r["request"]["priority"])
    state = adapters.from_open_rmf(FLEET, "forklift_1", [high, low], {}, map_name="L1", docks={64: "D1", "D1": "D1"})
    assert state["pending"] == [{"id": "T001", "priority": 1, "dock": "D1"}, {"id": "T040", "dock": "D1"}]
    with pytest.raises(LayoutError, match="dropoff.place is waypoint index 64; expected a waypoint name, or a dock mapping"):
        adapters.from_open_rmf(FLEET, "forklift_1", [low], {}, map_name="L1")
    with pytest.raises(LayoutError, match="dropoff.place is waypoint 64; expected one of the layout's docks"):
        adapters.from_open_rmf(FLEET, "forklift_1", [low], {}, map_name="L1", docks={"D1": "D1"})
    # The fleet adapter books the priority it takes (FleetUpdateHandle.cpp, convert; TaskManager.cpp, copy_booking_data).
    rmf = FakeRmf(copy.deepcopy(FLEET))
    topic, direct = adapters.open_rmf_call({"task": "T001"}, [high, low], "forklifts", "forklift_1")
    (answer,) = rmf.publish(adapters.api_request(direct, "r1"))
    assert adapters.read_api_response(answer, "r1")["booking"]["priority"] == {"type": "binary", "value": 1}


@pytest.mark.parametrize("priority", [{"type": "binary", "value": 2}, {"value": 1}, {"type": "binary", "value": True},
                                      {"type": "binary", "value": 0.5}, {"type": 3, "value": 1}, {}, "high", 1])
def test_a_priority_outside_the_fleet_adapters_scheme_is_refused(priority):
    request = copy.deepcopy(rmf_request("T001"))
    request["request"]["priority"] = priority
    assert not rmf_schema("priority_description__binary").is_valid(priority)
    with pytest.raises(LayoutError) as exc:
        adapters.from_open_rmf(FLEET, "forklift_1", [request], {}, map_name="L1")
    assert "requests[0].request.priority is" in str(exc.value) and "\n" not in str(exc.value)


def test_a_charge_answer_is_the_robots_charging_assignment():
    """RMF's task API has no charge request (rmf_ros2 registers ChargeBattery with no deserializer): the charge
    answer makes the charger the robot's charging waypoint (rmf_fleet_msgs/ChargingAssignments, MODE_CHARGE)."""
    rmf = FakeRmf(copy.deepcopy(FLEET), waypoints={"T001", "D1", "charger_1"})
    topic, message = adapters.open_rmf_call({"charge": "C1", "vehicle_cell": [14, 3]}, [rmf_request("T001")],
                                            "forklifts", "forklift_1", chargers={"C1": "charger_1"})
    assert topic == "charging_assignments"
    assert message == {"fleet_name": "forklifts",
                       "assignments": [{"robot_name": "forklift_1", "waypoint_name": "charger_1", "mode": 0}]}
    rmf.charging_assignments(message)
    assert rmf.chargers == {"forklift_1": {"waypoint": "charger_1", "wait": False}} and rmf.log == []
    rmf.charging_assignments(adapters.to_open_rmf_charge("C1", "tuggers", "forklift_2", {"C1": "charger_1"}))
    assert "forklift_2" not in rmf.chargers                              # another fleet's: ignored
    rmf.charging_assignments(adapters.to_open_rmf_charge("C2", "forklifts", "forklift_2"))
    assert rmf.log == ["Cannot change charging waypoint for [forklift_2] to [C2] because it does not exist in the graph"]
    with pytest.raises(LayoutError, match="answer.task is 'T999'; expected the slot of one of the pending requests"):
        adapters.open_rmf_call({"task": "T999"}, [rmf_request("T001")], "forklifts", "forklift_1")
    with pytest.raises(LayoutError, match="answer has \\['charge', 'task'\\]"):
        adapters.open_rmf_call({"task": "T001", "charge": "C1"}, [rmf_request("T001")], "forklifts", "forklift_1")
