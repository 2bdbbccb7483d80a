"""The openTCS adapter: the kernel's web API v8 messages in, a dispatch state out, and the answer back as
the calls that give the chosen order to the free vehicle (docs/serve.md).

Read in github.com/openTCS/opentcs, opentcs-documentation/src/docs/service-web-api-v8/: a `Vehicle`
(schemas/objects-states/vehicle.yaml) gives the free vehicle's `pose.position`, a `Triple` {x, y, z} of
integers in millimetres (schemas/objects-states/common.yaml; Pose.java: "in mm"); a `TransportOrderInput`
(paths/transport-orders.yaml) is the order body, its `destinations` a list of {locationName, operation}.
The kernel answers the creation with the `TransportOrder` it made, whose `name` is the one to use from
then on: with `incompleteName` it appended a generated suffix to the name sent. One openTCS location
per pallet slot, named by its tasks.yaml id.
"""
from __future__ import annotations

from datetime import datetime

from ...config import LayoutError
from .common import need, number, others_heading_to, pending_entry, text

# openTCS plant-model coordinates are integer millimetres; the layout's map.yaml frame is metres.
MM = 0.001

# TransportOrderInput and DestinationOrder (paths/transport-orders.yaml) allow these keys only
# (additionalProperties: false), each of this JSON type; "map" is an object of strings, "strings" a list of them.
ORDER_KEYS = {"incompleteName": bool, "dispensable": bool, "deadline": str, "intendedVehicle": str,
              "peripheralReservationToken": str, "wrappingSequence": str, "type": str, "destinations": list,
              "properties": "map", "dependencies": "strings"}
DESTINATION_KEYS = {"locationName": str, "operation": str, "properties": "map"}


def millimetres(value, where: str) -> int:
    """An openTCS Triple coordinate: an integer (JSON Schema counts 3000.0 as one), in mm."""
    value_ = number(value, where)
    if not value_.is_integer():
        raise LayoutError(f"{where} is {value!r}; expected an integer number of millimetres (openTCS Triple)")
    return int(value_)


def fields(obj, keys: dict, where: str, what: str) -> None:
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
    dests = need(order, "destinations", where, "a list of {locationName, operation} (TransportOrderInput)")
    if not isinstance(dests, list) or not dests:
        raise LayoutError(f"{where}.destinations is {dests!r}; expected at least one {{locationName, operation}}")
    fields(order, ORDER_KEYS, where, "TransportOrderInput")
    for i, dest in enumerate(dests):
        need(dest, "locationName", f"{where}.destinations[{i}]", "the location's name (a tasks.yaml id)")
        need(dest, "operation", f"{where}.destinations[{i}]", 'the operation there ("Load cargo")')
        fields(dest, DESTINATION_KEYS, f"{where}.destinations[{i}]", "DestinationOrder")
    return dests[0]["locationName"]


# What the kernel requires of a vehicle to assign it an order now (github.com/openTCS/opentcs,
# opentcs-strategies-default/.../dispatching/TransportOrderAssignmentChecker.java), in the checker's order:
# (field, what it must be, the veto the kernel answers otherwise).
VEHICLE_RULES = (
    ("procState", "IDLE", "VEHICLE_PROCESSING_STATE_INVALID"),
    ("state", "IDLE or CHARGING", "VEHICLE_STATE_INVALID"),
    ("integrationLevel", "TO_BE_UTILIZED", "VEHICLE_INTEGRATION_LEVEL_INVALID"),
    ("currentPosition", "a point's name", "VEHICLE_CURRENT_POSITION_UNKNOWN"),
    ("orderSequence", "null", "VEHICLE_PROCESSING_ORDER_SEQUENCE"),
)
TYPE_ANY, TYPE_NONE = "*", "-"       # OrderConstants.java: any order type; a created order's type by default


def _rule_holds(vehicle: dict, key: str, where: str) -> bool:
    value = need(vehicle, key, where, "a field of the v8 Vehicle")
    if key in ("procState", "state"):
        value = need(value, "state", f"{where}.{key}", "the state")
        return value in (("IDLE",) if key == "procState" else ("IDLE", "CHARGING"))
    if key == "integrationLevel":
        return value == "TO_BE_UTILIZED"
    if key == "currentPosition":
        return isinstance(value, str) and bool(value)
    return value is None


def opentcs_ready(vehicle: dict) -> str:
    """The vehicle's name, once it passes the kernel's checks for an assignment now; a LayoutError naming
    the field and the veto the kernel would answer otherwise (500 to immediateAssignment)."""
    name = text(need(vehicle, "name", "vehicle", "the vehicle's name"), "vehicle.name", "the vehicle's name")
    for key, expected, veto in VEHICLE_RULES:
        if not _rule_holds(vehicle, key, f"vehicle {name}"):
            found = vehicle[key].get("state") if key in ("procState", "state") else vehicle[key]
            raise LayoutError(f"vehicle {name}.{key} is {found!r}; expected {expected} (the kernel refuses to "
                              f"assign it an order: {veto}, TransportOrderAssignmentChecker)")
    return name


def energy_critical(vehicle: dict, where: str) -> bool:
    """Vehicle.java's isEnergyLevelCritical: energyLevel at or below energyLevelThresholdSet.energyLevelCritical."""
    level = need(vehicle, "energyLevel", where, "the energy level, an integer percentage")
    critical = need(need(vehicle, "energyLevelThresholdSet", where, "the energy level thresholds"),
                    "energyLevelCritical", f"{where}.energyLevelThresholdSet", "an integer percentage")
    for value, at in ((level, f"{where}.energyLevel"), (critical, f"{where}.energyLevelThresholdSet.energyLevelCritical")):
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 100:
            raise LayoutError(f"{at} is {value!r}; expected an integer percentage 0-100 (Vehicle)")
    return level <= critical


def opentcs_takes(vehicle: dict, order: dict, where: str = "transport order", now: bool = True) -> None:
    """Refuse, naming the field, an order the kernel would leave unassigned with this vehicle
    (phase/assignment/OrderAssigner.java: orderAssignableToVehicle, the order's type or "*" among the vehicle's
    acceptableOrderTypes; vehicleCanTakeOrder, at critical energy only an order whose first destination's
    operation is the vehicle's rechargeOperation), or one an immediate assignment refuses (in an order
    sequence: TRANSPORT_ORDER_PART_OF_ORDER_SEQUENCE). `now` False: the vehicle need not be ready for an
    assignment now (one whose order is being withdrawn takes it when the withdrawal ends)."""
    name = opentcs_ready(vehicle) if now else text(need(vehicle, "name", "vehicle", "the vehicle's name"),
                                                   "vehicle.name", "the vehicle's name")
    opentcs_slot(order, where)
    if order.get("wrappingSequence") is not None:
        raise LayoutError(f"{where}.wrappingSequence is {order['wrappingSequence']!r}; expected none (the kernel "
                          f"assigns no order of a sequence now: TRANSPORT_ORDER_PART_OF_ORDER_SEQUENCE)")
    kind = order.get("type", TYPE_NONE)
    types = acceptable_types(vehicle, f"vehicle {name}")
    if kind not in types and TYPE_ANY not in types:
        raise LayoutError(f"{where}.type is {kind!r}; expected one of vehicle {name}'s acceptableOrderTypes "
                          f"{sorted(types)} (the kernel gives it no other)")
    operation = order["destinations"][0]["operation"]
    recharge = text(need(vehicle, "rechargeOperation", f"vehicle {name}", "its recharge operation"),
                    f"vehicle {name}.rechargeOperation", "its recharge operation")
    if energy_critical(vehicle, f"vehicle {name}") and operation != recharge:
        raise LayoutError(f"vehicle {name}.energyLevel is {vehicle['energyLevel']} (critical); expected an order "
                          f"whose first operation is its rechargeOperation {recharge!r}, not {operation!r} "
                          f"(the kernel gives a vehicle at critical energy no other)")


def acceptable_types(vehicle: dict, where: str) -> dict[str, int]:
    """The vehicle's acceptableOrderTypes as {name: priority} (AcceptableOrderType: a lower value is a higher
    priority)."""
    listed = need(vehicle, "acceptableOrderTypes", where, "a list of {name, priority}")
    if not isinstance(listed, list):
        raise LayoutError(f"{where}.acceptableOrderTypes is {listed!r}; expected a list of {{name, priority}}")
    out = {}
    for i, entry in enumerate(listed):
        at = f"{where}.acceptableOrderTypes[{i}]"
        kind, priority = need(entry, "name", at, "the order type"), need(entry, "priority", at, "an integer")
        if not isinstance(kind, str) or isinstance(priority, bool) or not isinstance(priority, int):
            raise LayoutError(f"{at} is {entry!r}; expected {{name: a string, priority: an integer}}")
        out[kind] = priority
    return out


def opentcs_accepts(vehicle: dict, order: dict) -> bool:
    """Whether the order's type (`"-"` when it has none), or "*", is among the vehicle's acceptableOrderTypes:
    the kernel gives it no other order (OrderAssigner.orderAssignableToVehicle). Filter the pending orders
    with it before `from_opentcs`, which refuses an order the vehicle does not accept."""
    types = acceptable_types(vehicle, f"vehicle {vehicle.get('name')}")
    return order.get("type", TYPE_NONE) in types or TYPE_ANY in types


def order_priority(vehicle: dict, order: dict, where: str) -> int:
    """The pending entry's priority class (higher first) of an order for this vehicle: openTCS has no
    priority of an order's own; what it has is the priority of the order's type among the vehicle's
    acceptableOrderTypes (lower first; the type's own entry, else "*"; CandidateComparatorByOrderTypePriority),
    counted here from the vehicle's least preferred type: its largest value less the order's, so 0 for
    the least preferred (and for every order when all types rank alike)."""
    types = acceptable_types(vehicle, f"vehicle {vehicle['name']}")
    kind = order.get("type", TYPE_NONE)
    if kind not in types and TYPE_ANY not in types:
        raise LayoutError(f"{where}.type is {kind!r}; expected one of vehicle {vehicle['name']}'s "
                          f"acceptableOrderTypes {sorted(types)} (the kernel gives it no other; opentcs_accepts)")
    return max(types.values()) - types.get(kind, types.get(TYPE_ANY))


def seconds_until(deadline, now: datetime | None, where: str) -> float:
    """A TransportOrderInput's deadline (ISO 8601 with its time zone) as seconds from `now` (negative once
    passed: the contract's late task)."""
    if now is None or now.tzinfo is None:
        raise LayoutError(f"{where} is set and now is {now!r}; expected the time to count from, with its time zone")
    try:
        due = datetime.fromisoformat(deadline)
    except (TypeError, ValueError):
        due = None
    if due is None or due.tzinfo is None:
        raise LayoutError(f"{where} is {deadline!r}; expected an ISO 8601 date-time with its time zone "
                          f"(TransportOrderInput: e.g. \"2018-05-17T06:42:40.396Z\")")
    return round((due - now).total_seconds(), 3)


def opentcs_pending(vehicle: dict, order: dict, now: datetime | None, where: str):
    """A pending entry of the order: its pickup's slot; its priority (`order_priority`), due time (its
    `deadline` less `now`) and dock (its second destination's location, one per dock named by its
    tasks.yaml id) where it has them."""
    slot = opentcs_slot(order, where)
    dests = order["destinations"]
    due = seconds_until(order["deadline"], now, f"{where}.deadline") if "deadline" in order else None
    return pending_entry(slot, priority=order_priority(vehicle, order, where), due_in_s=due,
                         dock=dests[1]["locationName"] if len(dests) > 1 else None)


def opentcs_position(vehicle: dict, name: str) -> tuple[float, float]:
    """(x, y) metres of the vehicle's pose.position (integer mm); a vehicle whose position is unknown is refused."""
    pose = need(vehicle, "pose", f"vehicle {name}", "a pose {position: {x, y, z}, orientationAngle}")
    position = pose.get("position") if isinstance(pose, dict) else None
    if not isinstance(position, dict):
        raise LayoutError(f"vehicle {name}: pose.position is {position!r}; expected {{x, y, z}} in mm "
                          f"(a vehicle whose position is unknown cannot be dispatched)")
    x, y = (millimetres(need(position, k, f"vehicle {name}.pose.position", f"{k} in mm"),
                        f"vehicle {name}.pose.position.{k}") for k in ("x", "y"))
    return x * MM, y * MM


def from_opentcs(vehicle: dict, orders: list[dict], heading_to: dict[str, str], *, now: datetime | None = None) -> dict:
    """The dispatch state for openTCS `vehicle` (a v8 Vehicle the kernel may assign an order now:
    `opentcs_ready`; its `energyLevel`, a percentage, is the state's battery) choosing among the pending
    TransportOrderInputs `orders` (`opentcs_pending`; `now`, an aware datetime, counts their deadlines);
    `heading_to` maps each other vehicle's name to the slot of its order."""
    name = opentcs_ready(vehicle)
    x, y = opentcs_position(vehicle, name)
    energy_critical(vehicle, f"vehicle {name}")                  # energyLevel checked, an integer 0-100
    return {"vehicle": {"x": x, "y": y, "battery": vehicle["energyLevel"] / 100},
            "pending": [opentcs_pending(vehicle, o, now, f"orders[{i}]") for i, o in enumerate(orders)],
            "destinations": others_heading_to(heading_to, name)}
