"""The openTCS adapter for the fleet call (POST /v1/assign, docs/serve.md): the kernel's vehicles and the orders
they process in, the fleet request out, and the answer back as the kernel calls that carry it out, including the
withdrawal and re-dispatch of an order whose vehicle is still driving empty to its pickup.

Read in github.com/openTCS/opentcs (web API v8, the vendored spec): a `TransportOrder` is on its pickup's drive
while it is BEING_PROCESSED with `currentDriveOrderIndex` 0 and that drive order PRISTINE or TRAVELLING (OPERATING
is the pick itself); its `history` holds an entry `tcs:history:orderAssignedToVehicle`
(TransportOrderHistoryCodes.ORDER_ASSIGNED_TO_VEHICLE) with the time it was assigned, which is the request's
`held_s`. `POST /transportOrders/{NAME}/withdrawal` (immediate false, the default) lets the vehicle finish the
movements already sent to it; the order is WITHDRAWN until then and FAILED after (the dispatcher's
FinishWithdrawalsPhase), and a new order intended for the vehicle is assigned by a later dispatcher run, once
the vehicle is idle: not by an immediate assignment, which the kernel refuses while the vehicle still processes
the withdrawn order. A reassigned pickup is created again, as a new order with the same destinations, type,
deadline and properties, intended for the vehicle the matching chose.

Parking (the answer's `park`, with `park: true`): an order to the plant model's PARK_POSITION point nearest the
parking cell, as the kernel makes its own (AbstractParkingPhase.createParkingOrder): one destination, the point
with operation PARK (TransportOrderPoolManager.toDriveOrders allows a point only MOVE or PARK), an incomplete
name, the vehicle intended, type "Park", dispensable. A vehicle on such an order is free to the kernel
(IsAvailableForAnyOrder: processing a dispensable order), and so to the matching; an order given to it is
reserved by the dispatcher, which withdraws the parking order and assigns the new one once the vehicle is idle
(OrderAssigner.assignOrder, AssignReservedOrdersPhase).
"""
from __future__ import annotations

from datetime import datetime
from urllib.parse import quote

from ...config import LayoutError
from .common import nearest_place, need, text
from .opentcs import MM, energy_critical, millimetres, opentcs_position, opentcs_ready, opentcs_slot
from .opentcs_orders import DISPATCHER, OpenTcsNames, to_opentcs

ASSIGNED = "tcs:history:orderAssignedToVehicle"     # TransportOrderHistoryCodes.ORDER_ASSIGNED_TO_VEHICLE
ON_THE_WAY = ("PRISTINE", "TRAVELLING")              # DriveOrder states before its operation starts


def processed_order(vehicle: dict, orders: dict[str, dict], where: str) -> dict | None:
    """The TransportOrder the vehicle processes (its `transportOrder`, looked up in `orders` by name), or None."""
    name = vehicle.get("transportOrder")
    if name is None:
        return None
    order = orders.get(name)
    if not isinstance(order, dict):
        raise LayoutError(f"{where}.transportOrder is {name!r}; expected that order among the orders given "
                          f"(GET /transportOrders/{{NAME}} of each vehicle's order)")
    return order


def parking(order: dict | None, names: OpenTcsNames = OpenTcsNames()) -> bool:
    """Whether the order is a parking order (dispensable, of the parking type): its vehicle is free."""
    return order is not None and bool(order.get("dispensable")) and order.get("type") == names.park_type


def assignable_now(vehicle: dict) -> bool:
    """Whether the kernel would assign the vehicle an order now (opentcs_ready passes)."""
    try:
        opentcs_ready(vehicle)
    except LayoutError:
        return False
    return True


def park_positions(points: list[dict]) -> dict[str, tuple[float, float]]:
    """The plant model's PARK_POSITION points (GET /plantModel's `points`, v8 Points) by name: (x, y) metres of
    pose.position (integer mm); a point whose position is unknown is left out."""
    out = {}
    for i, point in enumerate(points):
        where = f"points[{i}]"
        name = text(need(point, "name", where, "the point's name"), f"{where}.name", "the point's name")
        position = (point.get("pose") or {}).get("position") if isinstance(point.get("pose"), dict) else None
        if point.get("type") != "PARK_POSITION" or not isinstance(position, dict):
            continue
        out[name] = tuple(millimetres(need(position, k, f"point {name}.pose.position", f"{k} in mm"),
                                      f"point {name}.pose.position.{k}") * MM for k in ("x", "y"))
    return out


def pickup(order: dict, where: str) -> str:
    """The location of a kernel TransportOrder's first drive order (its pickup): a tasks.yaml id."""
    drives = need(order, "driveOrders", where, "its drive orders")
    if not isinstance(drives, list) or not drives:
        raise LayoutError(f"{where}.driveOrders is {drives!r}; expected at least one drive order")
    dest = need(drives[0], "destination", f"{where}.driveOrders[0]", "{destination, operation, properties}")
    return text(need(dest, "destination", f"{where}.driveOrders[0].destination", "the location's name"),
                f"{where}.driveOrders[0].destination.destination", "the location's name (a tasks.yaml id)")


def driving_empty(order: dict, where: str) -> bool:
    """Whether the order's vehicle is still on the way to its pickup (the pick not started)."""
    first = order["driveOrders"][0]
    return (order.get("state") == "BEING_PROCESSED" and order.get("currentDriveOrderIndex") == 0
            and first.get("state") in ON_THE_WAY)


def held_seconds(order: dict, now: datetime | None, where: str) -> float | None:
    """Seconds since the order was last assigned to a vehicle (its history), or None when it says nothing."""
    entries = need(need(order, "history", where, "its history"), "entries", f"{where}.history", "a list")
    stamps = [e.get("timestamp") for e in entries if isinstance(e, dict) and e.get("eventCode") == ASSIGNED]
    if not stamps or now is None:
        return None
    try:
        then = datetime.fromisoformat(stamps[-1])
    except (TypeError, ValueError):
        raise LayoutError(f"{where}.history: {ASSIGNED} at {stamps[-1]!r}; expected an ISO 8601 date-time") from None
    if then.tzinfo is None or now.tzinfo is None:
        raise LayoutError(f"{where}.history: {ASSIGNED} at {stamps[-1]!r}; expected a time zone, and now one too")
    return max(0.0, round((now - then).total_seconds(), 3))


def from_opentcs_fleet(vehicles: list[dict], pending: list[dict], orders: dict[str, dict], *,
                       now: datetime | None = None) -> dict:
    """The POST /v1/assign request of an openTCS fleet: `vehicles` (v8 Vehicles), `pending` (the
    TransportOrderInputs not yet given to the kernel, whose pickups are the tasks), `orders` (the kernel's
    TransportOrders the vehicles process, by name). A vehicle the kernel may assign an order now, not at critical
    energy (it takes recharges only: /v1/dispatch), is free; one on the way to its order's pickup drives empty
    to it (held_s from the order's history and `now`; without `now`, none: its order changed long ago); every
    other processed order's pickup is a destination.
    A vehicle neither free nor processing an order (paused, unavailable) is left out."""
    out, destinations = [], []
    for i, vehicle in enumerate(vehicles):
        where = f"vehicles[{i}]"
        name = text(need(vehicle, "name", where, "the vehicle's name"), f"{where}.name", "the vehicle's name")
        order = processed_order(vehicle, orders, where)
        if order is None or parking(order):
            if order is None and not assignable_now(vehicle):
                continue
            if not energy_critical(vehicle, f"vehicle {name}"):
                x, y = opentcs_position(vehicle, name)
                out.append({"id": name, "x": x, "y": y})
            continue
        at = f"transport order {order.get('name')}"
        slot = pickup(order, at)
        if driving_empty(order, at):
            x, y = opentcs_position(vehicle, name)
            held = held_seconds(order, now, at)
            out.append({"id": name, "x": x, "y": y, "task": slot, **({} if held is None else {"held_s": held})})
        else:
            destinations.append(slot)
    return {"vehicles": out, "pending": [opentcs_slot(o, f"pending[{i}]") for i, o in enumerate(pending)],
            "destinations": destinations}


def order_input(order: dict) -> dict:
    """A kernel TransportOrder as the TransportOrderInput that creates it again: its destinations (location,
    operation, properties), type, deadline, properties and dispensability; a name completed by the kernel."""
    body = {"incompleteName": True, "type": order["type"], "dispensable": bool(order.get("dispensable", False)),
            "properties": dict(order.get("properties") or {}),
            "destinations": [{"locationName": d["destination"]["destination"], "operation": d["destination"]["operation"],
                              "properties": dict(d["destination"].get("properties") or {})}
                             for d in order["driveOrders"]]}
    return {**body, **({"deadline": order["deadline"]} if order.get("deadline") else {})}


def to_opentcs_fleet(answer: dict, vehicles: list[dict], pending: list[dict], orders: dict[str, dict],
                     names: OpenTcsNames = OpenTcsNames(),
                     parks: dict[str, tuple[float, float]] | None = None) -> list[tuple[str, str, dict | None]]:
    """The kernel calls that carry out a POST /v1/assign `answer` for the fleet `from_opentcs_fleet` read: the
    withdrawal of each reassigned vehicle's order, the creation of each assignment that is not a vehicle
    keeping its order (a pending order, or a withdrawn one created again, intended for its vehicle), with
    `parks` (park_positions) a parking order for each vehicle the answer parks that is not parking already, and
    one dispatcher run; then `opentcs_assignment` per created order, for the vehicles that were free."""
    by_name = {v.get("name"): v for v in vehicles}
    moved = {r["vehicle"] for r in answer["reassigned"]}
    held = {}                                       # pickup -> the withdrawn order that had it
    calls = []
    for name in sorted(moved):
        order = processed_order(by_name[name], orders, f"vehicle {name}")
        held[pickup(order, f"transport order {order['name']}")] = order
        calls.append(("POST", f"/transportOrders/{quote(order['name'], safe='')}/withdrawal", None))
    waiting = {opentcs_slot(o, f"pending[{i}]"): o for i, o in enumerate(pending)}
    created, parked = set(), set()
    for a in answer["assignments"]:
        task, vehicle = a.get("task"), by_name.get(a["vehicle"])
        if vehicle is None:
            raise LayoutError(f"answer.assignments: vehicle {a['vehicle']!r}; expected one of the vehicles given")
        own = processed_order(vehicle, orders, a["vehicle"])
        if task is None:
            if a.get("park") and parks is not None and not parking(own, names):
                calls.append(park_order(vehicle, a["park"], parks, parked, names))
            continue
        if a["vehicle"] not in moved and own is not None and not parking(own, names):
            continue                                # it keeps the order it drives to
        source = waiting.get(task) or (order_input(held[task]) if task in held else None)
        if source is None:
            raise LayoutError(f"answer.assignments: task {task!r} for {a['vehicle']}; expected the pickup of a "
                              f"pending or a withdrawn order")
        calls.append(to_opentcs(f"{names.pick_prefix}{task}-", source, vehicle,
                                now=a["vehicle"] not in moved and own is None))
        created.add(task)
    lost = sorted(set(held) - created)
    if lost:
        raise LayoutError(f"answer.assignments: no vehicle for {lost[0]!r}, whose order a reassignment withdraws; "
                          f"expected each withdrawn order's pickup assigned again")
    return calls + ([DISPATCHER] if created or parked else [])


def park_order(vehicle: dict, park: dict, parks: dict[str, tuple[float, float]], taken: set[str],
               names: OpenTcsNames) -> tuple[str, str, dict]:
    """The kernel call that creates a parking order for `vehicle` to the free PARK_POSITION point nearest the
    answer's `park` {x, y} (metres; `taken`: the points given in this answer, to which this one is added)."""
    point = nearest_place(parks, park, taken, f"vehicle {vehicle['name']}",
                          "PARK_POSITION point (GET /plantModel's points of type PARK_POSITION)")
    body = {"incompleteName": True, "type": names.park_type, "dispensable": True, "intendedVehicle": vehicle["name"],
            "destinations": [{"locationName": point, "operation": "PARK", "properties": {}}]}
    return "POST", f"/transportOrders/{quote(names.park_prefix, safe='')}", body
