"""Pipeline settings: typed defaults, overridden per layout by `layouts/<name>/layout.yaml`.

Every knob is a field with a comment giving its unit. Unknown keys in layout.yaml are errors, so a
typo never silently falls back to a default.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import yaml


class LayoutError(Exception):
    """Bad input. The message names the file, the key or task, what was found and what was expected."""


@dataclass(frozen=True)
class Scenario:
    name: str = "s1"
    vehicles: int = 4          # fleet size; the deciding vehicle plus vehicles-1 others with destinations
    pending: int = 3           # pending tasks the deciding vehicle chooses among
    train: int = 32000         # training states (the paper's 32,000)
    test: int = 50000          # test states (the paper's 50,000)

    @property
    def others(self) -> int:
        return self.vehicles - 1


@dataclass(frozen=True)
class Settings:
    cell_size: float = 0.6          # metres per planning-grid cell
    vehicle_radius: float = 0.4     # metres; occupied and unknown space is inflated by this
    reach: float = 1.5              # metres; a slot snaps to the nearest drivable cell within this
    max_aisle_width: float = 9.0    # metres; a drivable corridor at most this wide across is an aisle
    max_image_pixels: int = 50_000_000  # refuse map images whose header claims more pixels
    seed: int = 0                   # base seed; each scenario and split derives its own from it
    scenarios: tuple[Scenario, ...] = field(default_factory=lambda: (
        Scenario("s1", 4, 3, 32000, 50000),
        Scenario("s2", 4, 5, 32000, 50000),
    ))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _check_number(path: Path, key: str, value, positive: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise LayoutError(f"{path}: '{key}' is {value!r}; expected a number")
    if positive and not value > 0:
        raise LayoutError(f"{path}: '{key}' is {value}; expected a positive number")
    if not value >= 0:
        raise LayoutError(f"{path}: '{key}' is {value}; expected a number >= 0")
    return value


def _scenario(path: Path, i: int, raw) -> Scenario:
    where = f"scenarios[{i}]"
    if not isinstance(raw, dict):
        raise LayoutError(f"{path}: '{where}' is {raw!r}; expected a mapping with vehicles and pending")
    known = {f.name for f in dataclasses.fields(Scenario)}
    for key in raw:
        if key not in known:
            raise LayoutError(f"{path}: unknown key '{where}.{key}'; expected one of {sorted(known)}")
    values = {"name": str(raw.get("name", f"s{i + 1}"))}
    for key in ("vehicles", "pending", "train", "test"):
        if key in raw:
            v = raw[key]
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise LayoutError(f"{path}: '{where}.{key}' is {v!r}; expected a positive integer")
            values[key] = v
    return Scenario(**values)


def load_settings(layout_dir: Path, overrides: dict | None = None) -> Settings:
    """Defaults, then layout.yaml (if present), then `overrides` (from the command line)."""
    path = layout_dir / "layout.yaml"
    raw: dict = {}
    if path.exists():
        try:
            raw = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as exc:
            raise LayoutError(f"{path}: not valid YAML ({exc.__class__.__name__}: {exc})") from None
        if not isinstance(raw, dict):
            raise LayoutError(f"{path}: expected a mapping of settings, found {type(raw).__name__}")
    raw = {**raw, **(overrides or {})}
    known = {f.name for f in dataclasses.fields(Settings)}
    for key in raw:
        if key not in known:
            raise LayoutError(f"{path}: unknown key '{key}'; expected one of {sorted(known)}")
    values = {}
    for key in ("cell_size", "vehicle_radius", "reach", "max_aisle_width"):
        if key in raw:
            values[key] = float(_check_number(path, key, raw[key], positive=key != "vehicle_radius"))
    for key in ("max_image_pixels", "seed"):
        if key in raw:
            v = raw[key]
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise LayoutError(f"{path}: '{key}' is {v!r}; expected a non-negative integer")
            values[key] = v
    if "scenarios" in raw:
        if not isinstance(raw["scenarios"], list) or not raw["scenarios"]:
            raise LayoutError(f"{path}: 'scenarios' is {raw['scenarios']!r}; expected a non-empty list")
        values["scenarios"] = tuple(_scenario(path, i, s) for i, s in enumerate(raw["scenarios"]))
    return Settings(**values)
