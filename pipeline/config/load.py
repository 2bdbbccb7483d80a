"""Loading the settings: defaults, overridden per layout by `layouts/<name>/layout.yaml`, then by the
command line. pydantic validates the one tree that `load_settings` merges from layout.yaml and the command
line against the settings' types: choices, bounds, unknown keys (a typo never silently falls back to a
default); the JSON schema it derives is also the reference's (docs/configuration.md) and --help's.
"""
from __future__ import annotations

from functools import cache
from pathlib import Path

from pydantic import TypeAdapter, ValidationError

from .errors import LayoutError
from .schema_words import error_line, resolve
from .settings import Settings
from .yamlio import read_yaml


# ---------------------------------------------------------------- the schema: errors and the reference

@cache
def _adapter() -> TypeAdapter:
    return TypeAdapter(Settings)


@cache
def schema() -> dict:
    """The settings' JSON schema (the sections in its "$defs"), field docstrings as 'description'."""
    return _adapter().json_schema()


def _resolve(node: dict) -> dict:
    return resolve(node, schema()["$defs"])


def properties(cls) -> dict:
    """The JSON-schema properties of one settings class: its fields' types, and their docstrings as
    'description' (for docs/configuration.md and the command line's --help)."""
    return _resolve(schema())["properties"] if cls is Settings else schema()["$defs"][cls.__name__]["properties"]


# ---------------------------------------------------------------- loading

def merge(base: dict, over: dict) -> dict:
    """`over` on top of `base`: mappings merge key by key, anything else (a list too) replaces."""
    out = dict(base)
    for key, v in over.items():
        out[key] = merge(out[key], v) if isinstance(v, dict) and isinstance(out.get(key), dict) else v
    return out


def load_settings(layout_dir: Path, overrides: dict | None = None, data: bytes | None = None) -> Settings:
    """Defaults, then layout.yaml (if present), then `overrides` (from the command line: a nested dict
    such as {"simulate": {"vehicles": 8}}, merged into layout.yaml's tree). `data`: layout.yaml's bytes,
    when the caller has read them already (make layout reads each file once)."""
    path = Path(layout_dir) / "layout.yaml"
    raw: dict = {}
    if data is not None or path.exists():
        raw = read_yaml(path, "a mapping of settings", data) or {}
        if not isinstance(raw, dict):
            raise LayoutError(f"{path}: expected a mapping of settings, found {type(raw).__name__}")
    tree = merge(raw, overrides or {})
    try:
        return _adapter().validate_python(tree)
    except ValidationError as exc:
        raise LayoutError(error_line(path, exc.errors()[0], tree, overrides or {}, schema())) from None
