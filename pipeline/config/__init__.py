"""The settings, from the bottom of the package up: the base error and the YAML reader (errors.py,
yamlio.py: nothing of the package below them), the words for a schema node (schema.py), the typed
sections (settings.py) and their loading from layout.yaml and the command line (load.py).

`from pipeline.config import Settings, load_settings, LayoutError` reads them all from here.
"""
from __future__ import annotations

from .errors import LayoutError
from .load import load_settings, merge, properties, schema
from .settings import (Coverage, Corner, Flag, Fraction, Gate, NonNegativeFloat, NonNegativeInt, Norm,
                       PositiveFloat, PositiveInt, Preset, Pretrain, Propose, Retrain, Scenario, Serve, Settings,
                       Simulate, Stride, Text, TrafficRule, Train, Validate)
from .yamlio import read_yaml

__all__ = ["Corner", "Coverage", "Flag", "Fraction", "Gate", "LayoutError", "NonNegativeFloat", "NonNegativeInt",
           "Norm", "PositiveFloat", "PositiveInt", "Preset", "Pretrain", "Propose", "Retrain", "Scenario", "Serve",
           "Settings", "Simulate", "Stride", "Text", "TrafficRule", "Train", "Validate", "load_settings", "merge",
           "properties", "read_yaml", "schema"]
