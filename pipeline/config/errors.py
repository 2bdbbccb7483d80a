"""The base error of the package: bad input, said in one line. It imports nothing, so every room may raise it."""
from __future__ import annotations


class LayoutError(Exception):
    """Bad input. The message names the file, the key or task, what was found and what was expected."""


class SettingRefused(ValueError):
    """A settings validator's refusal in its own words ('expected [low, high] with low <= high'): for a value
    of the right type that the schema's words cannot say is wrong (the error line quotes it)."""
