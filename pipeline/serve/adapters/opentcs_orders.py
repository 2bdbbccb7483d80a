"""The openTCS adapter's writing side: a dispatch answer as the kernel calls that give the free vehicle its
order, a pickup or a recharge, and the calls that follow until the kernel has assigned it (docs/serve.md).
The reading side, and the kernel's rules for a vehicle and an order, are in `opentcs`."""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from urllib.parse import quote

from ...config import LayoutError
from .common import answer_choice, need, text
from .opentcs import energy_critical, opentcs_ready, opentcs_slot, opentcs_takes


@dataclass(frozen=True)
class OpenTcsNames:
    """The names the adapter writes into the kernel's orders, from the deployment's configuration:
    - `chargers`: the plant model's location of each charger, by its tasks.yaml `chargers` id (a charger
      not named here is the location of its own id, as each slot is);
    - `recharge_operation`: the operation that recharges there; None, the vehicle's own `rechargeOperation`,
      which is what the kernel's own recharge orders use (RechargeIdleVehiclesPhase) and the only first
      operation it gives a vehicle at critical energy;
    - the name prefix and type of recharge orders (the kernel's own: "Recharge-", OrderConstants.TYPE_CHARGE
      "Charge"), the name prefix of pickup orders, completed with the slot's id and a "-", and the name prefix
      and type of parking orders (the kernel's own: "Park-", OrderConstants.TYPE_PARK "Park")."""
    chargers: Mapping[str, str] = field(default_factory=dict)
    recharge_operation: str | None = None
    recharge_prefix: str = "Recharge-"
    recharge_type: str = "Charge"
    pick_prefix: str = "PICK-"
    park_prefix: str = "Park-"
    park_type: str = "Park"


DISPATCHER = ("POST", "/transportOrders/dispatcher/trigger", None)
AFTER = (None, "trigger", "immediateAssignment")


def to_opentcs_charge(charger: str, vehicle: dict, names: OpenTcsNames = OpenTcsNames()) -> tuple[str, str, dict]:
    """The kernel call that creates a recharge order for `vehicle` at `charger` (a tasks.yaml `chargers` id),
    as the kernel makes its own (RechargeIdleVehiclesPhase.createRechargeOrder): one destination, the
    charger's location with the recharge operation; an incomplete name; the vehicle intended; the type
    "Charge"; dispensable (the kernel may withdraw it for a transport) unless the vehicle's energy is critical."""
    name = opentcs_ready(vehicle)
    where = f"vehicle {name}"
    operation = names.recharge_operation or text(need(vehicle, "rechargeOperation", where, "its recharge operation"),
                                                 f"{where}.rechargeOperation", "its recharge operation")
    location = names.chargers.get(charger, charger)
    body = {"incompleteName": True, "intendedVehicle": name, "type": names.recharge_type,
            "dispensable": not energy_critical(vehicle, where),
            "destinations": [{"locationName": location, "operation": operation}]}
    opentcs_takes(vehicle, body, "recharge order")
    return "POST", f"/transportOrders/{quote(names.recharge_prefix, safe='')}", body


def opentcs_call(answer: dict, orders: list[dict], vehicle: dict, names: OpenTcsNames = OpenTcsNames()) -> tuple[str, str, dict]:
    """The kernel call that creates what the service `answer`ed for `vehicle`: the pending order of the
    answer's task (the one whose pickup is that slot), or a recharge order at the answer's charger."""
    kind, chosen = answer_choice(answer)
    if kind == "charge":
        return to_opentcs_charge(chosen, vehicle, names)
    for i, order in enumerate(orders):
        if opentcs_slot(order, f"orders[{i}]") == chosen:
            return to_opentcs(f"{names.pick_prefix}{chosen}-", order, vehicle)
    raise LayoutError(f"answer.task is {chosen!r}; expected the slot of one of the pending orders")


def to_opentcs(order_name: str, order: dict, vehicle: dict, now: bool = True) -> tuple[str, str, dict]:
    """The kernel call that creates `order` for `vehicle` (its v8 Vehicle): (method, path under /v8, JSON
    body), once the kernel would let the vehicle take it (`opentcs_takes`; `now` False: once its withdrawn
    order ends). The kernel makes the order RAW; `opentcs_assignment` says the calls that follow."""
    opentcs_takes(vehicle, order, "order", now)
    body = {**order, "intendedVehicle": vehicle["name"]}
    return "POST", f"/transportOrders/{quote(order_name, safe='')}", body


def opentcs_assignment(order: dict, vehicle: str, after: str | None = None) -> tuple[str, str, None] | None:
    """The next call that gets `order` assigned to `vehicle`, or None once it is. `order` is the
    TransportOrder as the kernel last gave it: its answer to `to_opentcs`'s call (`after` None), then
    `GET /transportOrders/{its name}` after each call returned here (`after` "trigger" or
    "immediateAssignment"); paths name the order by the answered name (with `incompleteName` the kernel
    appended a suffix to the one sent).

    The kernel makes an order RAW and assigns only a DISPATCHABLE one, which its dispatcher makes of it on
    its next run (CheckNewOrdersPhase; every 10 s by default): so first the dispatcher's trigger, whose run
    also assigns the order to its intended vehicle when that vehicle is available (AssignFreeOrdersPhase);
    if it left the order DISPATCHABLE (the vehicle paused, or charging short of full), the immediate
    assignment, which the kernel checks as `opentcs_ready` does (DefaultDispatcher.assignNow)."""
    name = text(need(order, "name", "transport order", "the name the kernel gave the order"),
                "transport order.name", "the order's name")
    if after not in AFTER:
        raise LayoutError(f"after is {after!r}; expected one of {list(AFTER)} (the call last made)")
    intended = order.get("intendedVehicle")
    if intended != vehicle:
        raise LayoutError(f"transport order {name}: intendedVehicle is {intended!r}; expected {vehicle!r} "
                          f"(the kernel did not take the vehicle the order was created for)")
    state, processing = need(order, "state", f"transport order {name}", "its state"), order.get("processingVehicle")
    if state == "BEING_PROCESSED" and processing == vehicle:
        return None
    if state == "RAW" and after is None:
        return DISPATCHER
    if state == "DISPATCHABLE" and after != "immediateAssignment":
        return "POST", f"/transportOrders/{quote(name, safe='')}/immediateAssignment", None
    why = {"RAW": "the dispatcher's run left it RAW",
           "ACTIVE": "it waits for unfinished dependencies",
           "DISPATCHABLE": "the kernel did not assign it now (OrderAssigner: no route, or the vehicle takes "
                           "neither its type nor, at critical energy, anything but a recharge)",
           "BEING_PROCESSED": f"vehicle {processing!r} processes it"}.get(state, "it will not be processed")
    raise LayoutError(f"transport order {name}: state is {state!r} after {after or 'its creation'}; expected "
                      f"it BEING_PROCESSED by {vehicle!r} ({why})")
