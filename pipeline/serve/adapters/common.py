"""What both adapters read the same way: a JSON field that must be there, a number, a non-empty string,
an integer as JSON Schema counts one; and the place a parked vehicle goes to. Each raises one LayoutError
naming the field."""
from __future__ import annotations

import math

from ...config import LayoutError


def need(obj, key: str, where: str, expected: str):
    """`obj[key]`; a LayoutError naming `where` and `key` when `obj` is no object or lacks it."""
    if not isinstance(obj, dict) or key not in obj:
        raise LayoutError(f"{where}: no {key!r}; expected {expected}")
    return obj[key]


def number(value, where: str) -> float:
    """A finite JSON number (never true or false)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise LayoutError(f"{where} is {value!r}; expected a number")
    return float(value)


def text(value, where: str, expected: str) -> str:
    """A non-empty string."""
    if not isinstance(value, str) or not value:
        raise LayoutError(f"{where} is {value!r}; expected {expected}")
    return value


def integral(value) -> bool:
    """An integer as JSON Schema counts one: 3 or 3.0, never true."""
    return not isinstance(value, bool) and (isinstance(value, int) or (isinstance(value, float) and value.is_integer()))


def others_heading_to(heading_to: dict[str, str], me: str) -> list[str]:
    """The `destinations` of a state: the slot each vehicle but `me` was last sent to, by vehicle name."""
    return [slot for other, slot in sorted(heading_to.items()) if other != me]


def pending_entry(task: str, *, priority: int = 0, due_in_s: float | None = None, dock: str | None = None):
    """One entry of a state's `pending`: the task id alone when every attribute is its default (priority 0,
    no due time, the nearest dock: the state as it always was), else {"id"} with the attributes that are not."""
    extra = {k: v for k, v in (("priority", priority), ("due_in_s", due_in_s), ("dock", dock))
             if v is not None and not (k == "priority" and v == 0)}
    return {"id": task, **extra} if extra else task


def pending_id(entry) -> str:
    """The task id of a `pending` entry, a plain id or {"id", ...}."""
    return entry["id"] if isinstance(entry, dict) else entry


def answer_choice(answer) -> tuple[str, str]:
    """("task", its id) or ("charge", the charger's id) of a dispatch answer: {"task": ...} or
    {"charge": ..., "vehicle_cell": ...} with no "task"."""
    if not isinstance(answer, dict) or ("task" in answer) == ("charge" in answer):
        keys = sorted(answer) if isinstance(answer, dict) else answer
        raise LayoutError(f"answer has {keys!r}; expected a \"task\" or a \"charge\" (not both)")
    kind = "task" if "task" in answer else "charge"
    return kind, text(answer[kind], f"answer.{kind}", "an id" + (" from tasks.yaml `chargers`" if kind == "charge" else ""))


def nearest_place(places: dict[str, tuple[float, float]], park: dict, taken: set[str], who: str, what: str) -> str:
    """The name of the place of `places` (name -> (x, y) metres) nearest an answer's `park` {x, y} that is not in
    `taken` (the places given in this answer), added to `taken`; a LayoutError when none is left."""
    free = {name: xy for name, xy in places.items() if name not in taken}
    if not free:
        raise LayoutError(f"parks: no {what} left for {who}; expected one per parked vehicle")
    name = min(free, key=lambda n: (free[n][0] - park["x"]) ** 2 + (free[n][1] - park["y"]) ** 2)
    taken.add(name)
    return name
