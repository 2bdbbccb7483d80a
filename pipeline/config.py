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
class Train:
    preset: str = "fast"            # network: "fast" (default), "floor" (large floors), "auto" (fast while its
                                    # cells x slots layer is small, floor beyond) or "paper" (see pipeline/core/model.py)
    channels: int = 16              # fast: width of the highway trunk
    dilations: list = field(default_factory=lambda: [1, 2, 4, 8, 1, 2, 4, 8])   # fast: one highway layer each
    epochs: int = 14                # at most this many passes over the training states
    batch_size: int = 64            # the paper preset uses the paper's 10
    lr: float = 3e-3                # peak learning rate of the one-cycle schedule (AdamW)
    paper_lr: float = 3e-4          # the same for the paper preset (at 1e-3 it sits at chance)
    paper_hinge: str = "all"        # paper preset: the hinge over "all" slots (the paper's) or the "pending" ones
    weight_decay: float = 1e-4
    saturation: float = 0.02        # the loss saturates when an epoch lowers it by less than this fraction ...
    patience: int = 2               # ... this many epochs in a row: then training stops
    target_accuracy: float = 0.999  # ... or when held-out accuracy (pending slots) reaches this
    holdout: int = 5000             # held-out states (fresh seed) for the stop rule and the curves
    threads: int = 2                # torch CPU threads
    fine_tune_epochs: int = 4       # epochs when starting from a promoted model
    # fast preset's loss: "ranked" learns the oracle's whole order of the pending tasks (Plackett-Luce,
    # the rule applied again with the chosen task removed); "first" only its choice (cross-entropy).
    loss: str = "ranked"
    # relocate the other vehicles' destinations within their aisles every epoch (the rule's choice and
    # order do not change: it counts destinations per aisle); the same states, seen in new arrangements
    augment: bool = True
    # one model for every scenario, trained on the one with the most pending tasks (the most
    # comparisons per state); the others' model files hold the same weights
    share: bool = True
    device: str = "cpu"             # "cuda" trains on a GPU (needs a CUDA build of torch 2.13.0)
    norm: str = "group"             # fast: the scorer's LayerNorm: "group" (one per feature group) or "joint"
    # fast: the highway trunk runs on blocks of stride x stride cells, 1/stride^2 of its cost per
    # decision and per epoch; each cell keeps its own stem features beside its block's. 0 (auto): the
    # smallest stride that leaves at most train.AUTO_TRUNK_CELLS blocks (1 on paper_two_aisle's
    # 22 x 10, 2 on Isaac's 49 x 32, 3 on Nav2's 74 x 44)
    stride: int = 0
    # every epoch after the first trains on states drawn anew from the scenario (the oracle labels them
    # as they are drawn), instead of the same training states again; the floor preset always does
    fresh: bool = False


@dataclass(frozen=True)
class Gate:
    min_accuracy: dict = field(default_factory=lambda: {"s1": 0.940, "s2": 0.931})  # the paper's, by scenario
    default_min_accuracy: float = 0.93   # for scenarios not named above
    tisa_margin: float = 0.05       # model TISA at most oracle TISA + this, and below STD's
    eval_states: int = 50000        # fresh test states per scenario (the paper's 50,000)
    # "no lower accuracy and no higher TISA than the promoted model" allow a change of at most this many
    # standard errors of the two models' paired difference on the same states (bounded from their error
    # counts and their TISA above the oracle's: gate.paired_se, gate.paired_tisa_se); 0: none
    promoted_z: float = 2.0


@dataclass(frozen=True)
class Simulate:
    """Closed-loop fleet simulation (pipeline/sim/)."""
    hours: float = 8.0              # simulated shift length
    vehicles: int = 4               # fleet size
    task_rate_per_hour: float = 60.0   # Poisson arrivals of pickup tasks at random free slots
    speed_empty: float = 2.0        # m/s, driving to a pickup
    speed_loaded: float = 1.5       # m/s, carrying a pallet to the dock
    pick_seconds: float = 30.0      # service time at the slot
    drop_seconds: float = 20.0      # service time at the dock
    traffic_rule: str = "slowdown"  # "slowdown" (default): a move into an aisle cell runs at speed / (1 +
                                    # slowdown_per_vehicle * other vehicles in that aisle); "no_passing": a
                                    # vehicle waits rather than enter an aisle cell another one holds; "none"
    slowdown_per_vehicle: float = 0.5   # fraction of free-flow time added per other vehicle in the aisle
    no_passing_patience: float = 10.0   # s; a vehicle blocked this long may sidestep to any free neighbour cell
    default_dock: str = "lower-left"    # when tasks.yaml has no docks: the operating-area cell nearest this
                                        # corner of the map ("lower-left", "lower-right", "upper-left", "upper-right")
    scene_seconds: float = 10.0     # simulated s between foxglove.SceneUpdate messages on /scene; 0: none
    seeds: int = 10                 # seeds per policy in --compare and per condition in --sweep
    sweep_rates: list = field(default_factory=lambda: [30.0, 60.0, 120.0, 240.0])   # tasks/hour in --sweep
    sweep_fleets: list = field(default_factory=lambda: [2, 4, 8])                   # vehicles in --sweep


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
    train: Train = field(default_factory=Train)
    gate: Gate = field(default_factory=Gate)
    simulate: Simulate = field(default_factory=Simulate)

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


CHOICES = {"train.preset": ("fast", "floor", "auto", "paper"), "train.loss": ("ranked", "first"),
           "train.norm": ("group", "joint"), "train.device": ("cpu", "cuda"),
           "train.paper_hinge": ("all", "pending"), "train.stride": tuple(range(17))}


def _section(path: Path, name: str, cls, raw):
    """A nested settings block: known keys only, each of its default's type."""
    if not isinstance(raw, dict):
        raise LayoutError(f"{path}: '{name}' is {raw!r}; expected a mapping")
    defaults = cls()
    out = {}
    for key, v in raw.items():
        if not hasattr(defaults, key):
            known = sorted(f.name for f in dataclasses.fields(cls))
            raise LayoutError(f"{path}: unknown key '{name}.{key}'; expected one of {known}")
        want = type(getattr(defaults, key))
        if want is float and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if not isinstance(v, want) or isinstance(v, bool) != (want is bool):
            raise LayoutError(f"{path}: '{name}.{key}' is {v!r}; expected {want.__name__}")
        choices = CHOICES.get(f"{name}.{key}")
        if choices and v not in choices:
            raise LayoutError(f"{path}: '{name}.{key}' is {v!r}; expected one of {list(choices)}")
        out[key] = v
    return dataclasses.replace(defaults, **out)


def load_settings(layout_dir: Path, overrides: dict | None = None) -> Settings:
    """Defaults, then layout.yaml (if present), then `overrides` (from the command line)."""
    path = layout_dir / "layout.yaml"
    raw: dict = {}
    if path.exists():
        try:
            raw = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as exc:
            raise LayoutError(f"{path}: not valid YAML ({' '.join(str(exc).split())}); expected a mapping of settings") from None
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
    for key, cls in (("train", Train), ("gate", Gate), ("simulate", Simulate)):
        if key in raw:
            values[key] = _section(path, key, cls, raw[key])
    if "scenarios" in raw:
        if not isinstance(raw["scenarios"], list) or not raw["scenarios"]:
            raise LayoutError(f"{path}: 'scenarios' is {raw['scenarios']!r}; expected a non-empty list")
        values["scenarios"] = tuple(_scenario(path, i, s) for i, s in enumerate(raw["scenarios"]))
    return Settings(**values)
