"""The settings of the fleet and its orders: how the rule weighs a state's attributes (rule), the batteries'
model (battery) and the closed-loop simulation (simulate). Sections of settings.Settings."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Literal

from pydantic import AfterValidator, Field, with_config

from .errors import SettingRefused
from .types import SECTION, Corner, Flag, Fraction, NonNegativeFloat, PositiveFloat, PositiveInt, Text, TrafficRule

Level = Literal["due", "deadline", "priority", "traffic", "path"]
LEVELS = ("due", "priority", "traffic", "path")     # the default order


def _distinct(levels: list[str]) -> list[str]:
    if len(set(levels)) < len(levels):
        raise SettingRefused("lists a level twice; expected distinct levels")
    return levels


def _ordered(span: list[float]) -> list[float]:
    if span[0] > span[1]:
        raise SettingRefused("expected [low, high] with low <= high")
    return span


def _at_most_one(shares: dict[str, float]) -> dict[str, float]:
    if sum(shares.values()) > 1 + 1e-9:
        raise SettingRefused(f"its shares sum to {sum(shares.values()):g}; expected at most 1 (the other tasks go "
                             "to the dock nearest their pick)")
    return shares


def _span(kind):
    """[low, high], low <= high, of values of type `kind`."""
    return Annotated[list[kind], Field(min_length=2, max_length=2), AfterValidator(_ordered)]


@with_config(SECTION)
@dataclass(frozen=True)
class Rule:
    """The dispatch rule's hierarchy over what an order and a vehicle carry (docs/attributes.md). A task
    the vehicle's battery cannot finish is never taken, whatever the order; among the rest, the levels
    below decide in turn, and an exact tie on all of them goes to the task listed first in tasks.yaml."""
    order: Annotated[list[Level], Field(min_length=1), AfterValidator(_distinct)] = field(
        default_factory=lambda: list(LEVELS))
    """the levels in the order they decide: "due" (tasks at risk of missing their due time first, earliest
    due first), "priority" (the highest class first), "traffic" (fewest other vehicles heading to the
    task's aisle), "path" (the nearest by path), "deadline" (every task by its due time, earliest first,
    those without last: openTCS's BY_DEADLINE); the paper's rule is [traffic, path]"""
    at_risk_s: NonNegativeFloat = 120.0
    """s; a task is at risk when its slack, due_in_s less the path time to its pick cell at
    simulate.speed_empty, is below this"""


@with_config(SECTION)
@dataclass(frozen=True)
class Mix:
    """The attributes drawn on the states that evaluate scores by attribute class (docs/attributes.md); a
    layout without chargers is scored with its docks standing in for them."""
    states: PositiveInt = 5000
    """states drawn per scenario (at most gate.eval_states)"""
    priority_share: Fraction = 0.3
    """share of tasks with a priority class above 0"""
    priority_classes: PositiveInt = 2
    """the classes above 0 drawn, 1 to this, uniformly"""
    due_share: Fraction = 0.3
    """share of tasks with a due time"""
    due_window_s: Annotated[list[float], Field(min_length=2, max_length=2)] = field(default_factory=lambda: [-60.0, 600.0])
    """s; a due time is drawn uniformly in this window"""
    battery_share: Fraction = 0.5
    """share of states whose vehicle carries a battery"""
    battery_range: Annotated[list[Fraction], Field(min_length=2, max_length=2)] = field(default_factory=lambda: [0.1, 0.13])
    """state of charge drawn uniformly in this range (near battery.reserve, where feasibility decides)"""
    battery_away_share: Fraction = 0.5
    """share of the states with a battery whose charge is drawn uniformly from the range's top to 1 instead:
    what a vehicle carries away from the reserve, so that a network reading the battery meets every level"""
    dock_share: Fraction = 0.5
    """share of tasks with a named dock (on a layout with docks)"""


@with_config(SECTION)
@dataclass(frozen=True)
class Battery:
    """The vehicles' battery, as state of charge (1 = full), for the rule's feasibility check and the
    simulator (a vehicle that states no battery is never checked)."""
    drain_per_m_empty: Fraction = 0.00005
    """state of charge used per metre driven empty"""
    drain_per_m_loaded: Fraction = 0.00008
    """state of charge used per metre driven with a pallet"""
    drain_per_lift: Fraction = 0.0005
    """state of charge used by one pick or one drop"""
    reserve: Fraction = 0.1
    """a vehicle takes a task only if, having dropped it at its dock, it can still reach the nearest
    charger with at least this state of charge; one that can take none is sent to charge"""
    charge_per_s: PositiveFloat = 0.0003
    """state of charge a charger adds per second (the simulator)"""


@with_config(SECTION)
@dataclass(frozen=True)
class Simulate:
    """Closed-loop fleet simulation (pipeline/sim/: `python -m pipeline simulate`)."""
    hours: PositiveFloat = 8.0
    """simulated shift length, hours"""
    vehicles: PositiveInt = 4
    """fleet size"""
    task_rate_per_hour: PositiveFloat = 60.0
    """Poisson arrivals of pickup tasks at random free slots, per hour"""
    speed_empty: PositiveFloat = 2.0
    """m/s, driving to a pickup"""
    speed_loaded: PositiveFloat = 1.5
    """m/s, carrying a pallet to the dock"""
    pick_seconds: NonNegativeFloat = 30.0
    """s, service time at the slot"""
    drop_seconds: NonNegativeFloat = 20.0
    """s, service time at the dock"""
    traffic_rule: TrafficRule = "slowdown"
    """"slowdown" (default): a move into an aisle cell runs at speed / (1 + slowdown_per_vehicle *
    other vehicles in that aisle); "no_passing": a vehicle waits rather than enter an aisle cell another
    one holds; "aisle_exclusive": one vehicle per aisle, the others wait at its mouth in order of arrival
    (pipeline/sim/traffic.py); "none" """
    slowdown_per_vehicle: NonNegativeFloat = 0.5
    """fraction of free-flow time added per other vehicle in the aisle"""
    no_passing_patience: NonNegativeFloat = 10.0
    """s; a vehicle blocked this long may sidestep to any free neighbour cell"""
    default_dock: Corner = "lower-left"
    """when tasks.yaml has no docks: the operating-area cell nearest this corner of the map"""
    scene_seconds: NonNegativeFloat = 10.0
    """simulated s between foxglove.SceneUpdate messages on /scene; 0: none"""
    seeds: PositiveInt = 10
    """seeds per policy in --compare and per condition in --sweep"""
    sweep_rates: Annotated[list[PositiveFloat], Field(min_length=1)] = field(
        default_factory=lambda: [30.0, 60.0, 120.0, 240.0])
    """tasks/hour in --sweep"""
    sweep_fleets: Annotated[list[PositiveInt], Field(min_length=1)] = field(default_factory=lambda: [2, 4, 8])
    """vehicles in --sweep"""
    priority_share: Fraction = 0.0
    """share of arriving tasks of priority class 1, the others class 0 (the rule's "priority" level takes
    the higher class first; docs/attributes.md); 0: every task class 0, as before"""
    urgent_share: Fraction = 0.0
    """share of arriving tasks with a due time: they must be picked within due_window_s of their arrival;
    0: no task has one, as before"""
    due_window_s: _span(NonNegativeFloat) = field(default_factory=lambda: [300.0, 900.0])
    """s from an urgent task's arrival to its due time, [low, high], drawn uniformly per task"""
    dock_shares: Annotated[dict[Text, Fraction], AfterValidator(_at_most_one)] = field(default_factory=dict)
    """drop-off docks by share: dock id of tasks.yaml -> share of arriving tasks that name it as their
    dock, summing to at most 1; the other tasks go to the dock nearest their pick (empty: all of them, as
    before)"""
    battery: Flag = False
    """simulate the vehicles' batteries (drain and charge rates, reserve: section battery); tasks.yaml
    must list chargers. false: no battery is modelled or shown to the policy, as before"""
    battery_start: _span(Fraction) = field(default_factory=lambda: [0.5, 1.0])
    """each vehicle's state of charge at the start of the shift, [low, high], drawn uniformly per vehicle"""
    charge_to: Fraction = 1.0
    """a vehicle sent to charge charges until this state of charge, then is free"""
    charge_resume: Fraction | None = None
    """a charging vehicle may leave its charger for a task once its state of charge is at least this (openTCS's
    "sufficiently recharged"): while tasks wait it is asked as a free vehicle is, and one the rule still sends to
    charge (or a battery-blind policy gives no task) keeps charging; null: it charges to charge_to"""
    vehicles_per_charger: PositiveInt = 1
    """vehicles one charger charges at a time; one that finds it full waits at it, in order of arrival"""
    fleet_batch: Flag = False
    """fleet planner (pipeline/sim/planner.py): the free vehicles of one moment are assigned jointly, a
    min-cost matching on path time plus fleet_aisle_s per other vehicle heading to the task's aisle,
    instead of one after the other by the policy (under the model policy, on the network's scores instead:
    core/netcosts.py); false: as before"""
    fleet_reassign: Flag = False
    """fleet planner: when a task arrives or a vehicle becomes free, the matching also takes the vehicles
    still driving empty to a pick and their tasks (a task may go to a vehicle that reaches it sooner; the
    one displaced is matched again); false: as before"""
    fleet_hysteresis_s: NonNegativeFloat = 30.0
    """s; a reassignment must save more than this, and a vehicle whose task changed keeps its new one
    for this long (no swapping back)"""
    fleet_aisle_s: NonNegativeFloat = 1000.0
    """s added to a match per other vehicle already heading to the task's aisle (1000: the paper's rule,
    fewest first, before any path time on these floors; 0: nearest-task matching)"""
    fleet_park: Flag = False
    """fleet planner: a free vehicle with nothing pending drives to the parking cell (outside the aisles,
    at a mouth or dock) that best covers the slots where tasks have arrived; false: it waits where it is"""
    fleet_lookahead_s: NonNegativeFloat = 0.0
    """s; the clairvoyant bound: the planner (matching and reassignment) sees the arrivals of the next
    this many seconds as pending tasks, a vehicle that reaches one early waits for it (not deployable);
    0: off"""
