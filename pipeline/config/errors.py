"""The base error of the package: bad input, said in one line. It imports nothing, so every room may raise it."""
from __future__ import annotations


class LayoutError(Exception):
    """Bad input. The message names the file, the key or task, what was found and what was expected."""
