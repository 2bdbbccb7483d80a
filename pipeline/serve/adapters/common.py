"""What both adapters read the same way: a JSON field that must be there, a number, a non-empty string,
an integer as JSON Schema counts one. Each raises one LayoutError naming the field."""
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
