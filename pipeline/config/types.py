"""The value types of the settings and the configuration every section shares (settings.py, fleet.py)."""
from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BeforeValidator, ConfigDict, Field, Strict

# Value types. Strict: a YAML `true` is not the number 1 and "3" is not 3; an int is a float.
PositiveInt = Annotated[int, Strict(), Field(gt=0)]
NonNegativeInt = Annotated[int, Strict(), Field(ge=0)]
PositiveFloat = Annotated[float, Strict(), Field(gt=0)]
NonNegativeFloat = Annotated[float, Strict(), Field(ge=0)]
Fraction = Annotated[float, Strict(), Field(ge=0, le=1)]
Text = Annotated[str, Strict()]
Flag = Annotated[bool, Strict()]


def _exactly_int(v):
    """Literal[0, 1, ...] alone would take 1.0 or true for 1."""
    if type(v) is not int:
        raise ValueError("expected an integer")
    return v


Preset = Literal["fast", "floor", "auto", "paper"]
Norm = Literal["group", "joint"]
Stride = Annotated[Literal[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16], BeforeValidator(_exactly_int)]
TrafficRule = Literal["slowdown", "no_passing", "aisle_exclusive", "none"]
Corner = Literal["lower-left", "lower-right", "upper-left", "upper-right"]

# Unknown keys are errors; the docstring under each field is its description in the reference.
SECTION = ConfigDict(extra="forbid", use_attribute_docstrings=True)
