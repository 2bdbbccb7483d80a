"""docs/configuration.md from the settings: every section and field of layout.yaml with its type,
default and docstring (`python -m pipeline config-doc` writes it; tests/test_config.py checks the
committed file against it). Settings in, markdown out."""
from __future__ import annotations

import dataclasses
import json

from ..config import Scenario, Settings, properties, schema
from ..config.schema_words import expected


def _cell(text: str) -> str:
    return " ".join(text.split()).replace("|", "\\|")


def _table(cls, prefix: str, default) -> list[str]:
    rows = ["| key | type | default | description |", "|---|---|---|---|"]
    for f in dataclasses.fields(cls):
        prop = properties(cls)[f.name]
        value = getattr(default, f.name)
        if dataclasses.is_dataclass(value):
            continue                               # a section: its own table
        shown = json.dumps([dataclasses.asdict(v) for v in value] if f.name == "scenarios" else value)
        kind = expected(prop, schema()["$defs"]).removeprefix("a ").removeprefix("an ")
        rows.append(f"| `{prefix}{f.name}` | {_cell(kind)} | `{shown}` | {_cell(prop.get('description', ''))} |")
    return rows


def reference_markdown() -> str:
    """docs/configuration.md: every section and field of layout.yaml with its type, default and description."""
    lines = ["# Configuration reference", "",
             "<!-- Generated from pipeline/config/settings.py by `python -m pipeline config-doc`; do not edit. -->", "",
             "Settings come from the field defaults, then `layouts/<name>/layout.yaml`, then the command line",
             "(nested mappings merge key by key; a list replaces the whole list). Unknown keys are errors, and so",
             "is a value of the wrong type or out of range: the error names the file, the key path, what was",
             "found and what was expected.", "",
             "## Top level", "", _cell(Settings.__doc__), "", *_table(Settings, "", Settings()), "",
             "## scenarios", "", _cell(Scenario.__doc__), "", *_table(Scenario, "scenarios[i].", Scenario())]
    for f in dataclasses.fields(Settings):
        section = getattr(Settings(), f.name)
        if dataclasses.is_dataclass(section):
            lines += ["", f"## {f.name}", "", _cell(type(section).__doc__), "", *_table(type(section), f"{f.name}.", section)]
    return "\n".join(lines) + "\n"
