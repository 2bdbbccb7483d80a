"""The settings, from the bottom of the package up: the base error and the YAML reader (errors.py,
yamlio.py: nothing of the package below them), the words for a schema node (schema_words.py), the value
types (types.py), the typed sections (settings.py, and the fleet's in fleet.py) and their loading from
layout.yaml and the command line (load.py, flags.py).

`from pipeline.config import Settings, load_settings, LayoutError` reads them all from here.
"""
from __future__ import annotations

from .errors import LayoutError
from .fleet import LEVELS, Battery, Mix, Rule
from .load import load_settings, merge, properties, schema
from .settings import (Coverage, Gate, Pretrain, Propose, Retrain, Scenario, Serve, Settings, Simulate, Train,
                       Validate)
from .types import (Corner, Flag, Fraction, NonNegativeFloat, NonNegativeInt, Norm, PositiveFloat, PositiveInt, Preset,
                    Stride, Text, TrafficRule)
from .yamlio import read_yaml

__all__ = ["LEVELS", "Battery", "Corner", "Coverage", "Flag", "Fraction", "Gate", "LayoutError", "Mix", "NonNegativeFloat",
           "NonNegativeInt", "Norm", "PositiveFloat", "PositiveInt", "Preset", "Pretrain", "Propose", "Retrain", "Rule", "Scenario", "Serve",
           "Settings", "Simulate", "Stride", "Text", "TrafficRule", "Train", "Validate", "load_settings", "merge",
           "properties", "read_yaml", "schema"]
