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

from urllib.parse import quote

from ...config import LayoutError
from .common import need, number, others_heading_to, text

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


def from_opentcs(vehicle: dict, orders: list[dict], heading_to: dict[str, str]) -> dict:
    """The dispatch state for openTCS `vehicle` (a v8 Vehicle, procState IDLE) choosing among the pending
    TransportOrderInputs `orders`; `heading_to` maps each other vehicle's name to the slot of its order."""
    name = text(need(vehicle, "name", "vehicle", "the vehicle's name"), "vehicle.name", "the vehicle's name")
    pose = need(vehicle, "pose", f"vehicle {name}", "a pose {position: {x, y, z}, orientationAngle}")
    position = pose.get("position") if isinstance(pose, dict) else None
    if not isinstance(position, dict):
        raise LayoutError(f"vehicle {name}: pose.position is {position!r}; expected {{x, y, z}} in mm "
                          f"(a vehicle whose position is unknown cannot be dispatched)")
    x, y = (millimetres(need(position, k, f"vehicle {name}.pose.position", f"{k} in mm"),
                        f"vehicle {name}.pose.position.{k}") for k in ("x", "y"))
    return {"vehicle": {"x": x * MM, "y": y * MM},
            "pending": [opentcs_slot(o, f"orders[{i}]") for i, o in enumerate(orders)],
            "destinations": others_heading_to(heading_to, name)}


def to_opentcs(order_name: str, order: dict, vehicle: str) -> tuple[str, str, dict]:
    """The kernel call that creates `order` for `vehicle`: (method, path under /v8, JSON body). Its answer,
    the TransportOrder made, goes to `opentcs_assignment` for the second call."""
    body = {**order, "intendedVehicle": vehicle}
    return "POST", f"/transportOrders/{quote(order_name, safe='')}", body


def opentcs_assignment(created: dict, vehicle: str) -> tuple[str, str, None]:
    """The call that assigns the order the kernel `created` (its answer to `to_opentcs`'s call) to its
    intended vehicle now, before the kernel's own dispatcher could choose another one. The path names the
    order by the name in the answer: with `incompleteName` the kernel appended a suffix to the one sent."""
    name = text(need(created, "name", "created transport order", "the name the kernel gave the order"),
                "created transport order.name", "the order's name")
    intended = created.get("intendedVehicle")
    if intended != vehicle:
        raise LayoutError(f"transport order {name}: intendedVehicle is {intended!r}; expected {vehicle!r} "
                          f"(the kernel did not take the vehicle the order was created for)")
    return "POST", f"/transportOrders/{quote(name, safe='')}/immediateAssignment", None
