"""The settings: typed defaults, one frozen dataclass per section of layout.yaml (config.load merges and
validates them).

Every knob is a field with a docstring giving its meaning and unit; docs/configuration.md is generated
from them (`python -m pipeline config-doc`). The classes are plain frozen dataclasses (code builds and
`dataclasses.replace`s them freely, and their str() is part of the training fingerprint); pydantic
validates them through the annotations and the section config below: choices, bounds, unknown keys.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Annotated, Literal

from pydantic import BeforeValidator, Field, with_config

from .fleet import Battery, Mix, Rule, Simulate
from .types import (SECTION, Flag, Fraction, NonNegativeFloat, NonNegativeInt, Norm, PositiveFloat, PositiveInt, Preset,
                    Stride, Text)


@with_config(SECTION)
@dataclass(frozen=True)
class Scenario:
    """One dispatch scenario: a fleet size and a number of pending tasks, with its own training and
    test states."""
    name: Text = "s1"
    """file and topic name of the scenario (default in layout.yaml: s1, s2, ... by position)"""
    vehicles: PositiveInt = 4
    """fleet size; the deciding vehicle plus vehicles-1 others with destinations"""
    pending: PositiveInt = 3
    """pending tasks the deciding vehicle chooses among"""
    train: PositiveInt = 32000
    """training states (the paper's 32,000)"""
    test: PositiveInt = 50000
    """test states (the paper's 50,000)"""

    @property
    def others(self) -> int:
        return self.vehicles - 1


@with_config(SECTION)
@dataclass(frozen=True)
class Train:
    """The network and its training (stages/train.py, core/learn.py, core/model.py)."""
    preset: Preset = "auto"
    """network: "fast", "floor" (large floors: no weight per slot or cell), "auto" (the default: the floor preset,
    from the pretrained floor model where train.pretrained finds one; else fast while its cells x slots layer is small,
    floor beyond: learn.FAST_MAX_CELL_SLOTS; a layout promoted with the fast preset keeps it) or "paper" (see
    pipeline/core/model.py)"""
    channels: PositiveInt = 16
    """fast: width of the highway trunk"""
    dilations: Annotated[list[PositiveInt], Field(min_length=1)] = field(default_factory=lambda: [1, 2, 4, 8, 1, 2, 4, 8])
    """fast: one highway layer each, with this dilation"""
    epochs: PositiveInt = 14
    """at most this many passes over the training states"""
    batch_size: PositiveInt = 64
    """states per batch (the fast preset); the paper preset uses the paper's 10, the floor preset floor_batch_size"""
    lr: PositiveFloat = 3e-3
    """peak learning rate of the one-cycle schedule (AdamW)"""
    paper_lr: PositiveFloat = 3e-4
    """the same for the paper preset (docs/experiments.md: higher rates did not learn)"""
    paper_hinge: Literal["all", "pending"] = "all"
    """paper preset: the hinge over "all" slots (the paper's) or the "pending" ones"""
    weight_decay: NonNegativeFloat = 1e-4
    """AdamW weight decay"""
    saturation: NonNegativeFloat = 0.02
    """the loss saturates when an epoch lowers it by less than this fraction ..."""
    patience: PositiveInt = 2
    """... this many epochs in a row: then training stops"""
    target_accuracy: Fraction = 0.999
    """... or when held-out accuracy (pending slots) reaches this (not with fresh epochs from a mix: see floor_epochs)"""
    holdout: PositiveInt = 5000
    """held-out states (fresh seed) for the stop rule and the curves"""
    threads: PositiveInt = 2
    """torch CPU threads (the most: see threads_from_load)"""
    threads_from_load: Flag = True
    """lower the training's threads, about once a second, to the cores other processes leave free (Linux:
    /proc/stat), and raise them again when the cores are free: two threads beside a busy neighbour wait for
    each other at every operation (core/threads.py). A quiet machine keeps `threads` throughout"""
    fine_tune_epochs: PositiveInt = 4
    """epochs when starting from a promoted model (of this layout, of another one, or of this one before it
    changed); such a run also stops early at target_accuracy, or when the loss saturates (patience)"""
    adapt_states: NonNegativeInt = 8000
    """labelled training states of a run adapted from a model of another layout or of this layout before
    it changed (`layout --from`, or a changed layout): the first this many of the scenario's training
    states (with fresh states: this many per epoch); 0: all of them. A fine-tune on the same layout uses all"""
    pretrained: Literal["auto", "off"] = "auto"
    """"auto": a floor-preset layout (preset "auto" included) with no model of its own to start from fine-tunes, or
    keeps (zero_shot_bar), the pretrained floor model in ARTIFACTS/pretrained/ (`make pretrain`'s output; the
    repository commits one) when it is there; "off": such a layout trains from scratch (and "auto" takes the fast
    preset on a small floor)"""
    pretrained_epochs: PositiveInt = 15
    """epochs of a run that starts from a pretrained model (train.pretrained, or `layout --from` a pretrain folder)"""
    pretrained_states: NonNegativeInt = 32000
    """fresh labelled states an epoch of such a run draws; 0: the scenario's train count"""
    zero_shot_bar: Fraction | None = 0.995
    """a pretrained start whose held-out accuracy on this layout, before any step, is at least this is kept as it
    is: no fine-tune (only its attribute head trains, when train.attributes adds one), `trained: false` on the
    card; the gate still decides. null: always fine-tune"""
    loss: Literal["ranked", "first"] = "ranked"
    """fast preset's loss: "ranked" learns the oracle's whole order of the pending tasks (Plackett-Luce,
    the rule applied again with the chosen task removed); "first" only its choice (cross-entropy)"""
    rank_depth: NonNegativeInt = 0
    """"ranked" loss: learn only the oracle's first this many choices of each state (0: all P - 1); the
    loss averages its terms, so at 70 pending tasks the decision itself is 1/69 of it with 0"""
    ties: Literal["slot", "any"] = "slot"
    """"ranked" loss, where the rule ranks tasks exactly equal (the same aisle traffic and path): "slot"
    learns the oracle's tie-break (the smaller slot index); "any" takes any of the tied tasks as right"""
    augment: Flag = True
    """relocate the other vehicles' destinations within their aisles every epoch (the rule's choice and
    order do not change: it counts destinations per aisle); the same states, seen in new arrangements"""
    share: Flag = True
    """one model for every scenario, trained on the one with the most pending tasks (the most
    comparisons per state); the others' model files hold the same weights"""
    device: Literal["cpu", "cuda"] = "cpu"
    """"cuda" trains on a GPU (needs a CUDA build of torch 2.13.0)"""
    norm: Norm = "group"
    """fast: the scorer's LayerNorm: "group" (one per feature group) or "joint" """
    aisle_counts: Flag = False
    """fast: the scorer also gets log1p of the destination and pending marks summed over each slot's aisle,
    outside the LayerNorms (which are blind to the aisle sums' scale: docs/results-history.md, "Coverage")"""
    attributes: Flag = False
    """fast and floor: the network reads each pending task's priority, due time, slack and feasibility and the
    vehicle's battery (core.attrhead), and decides states with attributes itself rather than within what the
    rule's upper levels leave; its training states carry attributes drawn as `mix` says, labelled by the
    extended rule (docs/attributes.md, "The network")"""
    stride: Stride = 0
    """fast: the highway trunk runs on blocks of stride x stride cells, 1/stride^2 of its cost per
    decision and per epoch; each cell keeps its own stem features beside its block's. 0 (auto): the
    smallest stride that leaves at most learn.AUTO_TRUNK_CELLS blocks (learn.AUTO_FLOOR_BLOCKS for the
    floor preset)"""
    fresh: Flag = False
    """every epoch after the first trains on states drawn anew from the scenario (the oracle labels them
    as they are drawn), instead of the same training states again; the floor preset always does"""
    floor_batch_size: PositiveInt = 256
    """states per batch of the floor preset: its trunk runs once per batch, so larger batches cost little more"""
    pending_mix: list[PositiveInt] = field(default_factory=lambda: [3, 5, 10, 20, 40, 70])
    """pending-task counts that the epochs of fresh states (train.fresh, the floor preset) cycle through:
    from the paper's scenarios to what a saturated fleet's free vehicle meets; empty: the scenario's
    own count every epoch"""
    fleet_mix: list[PositiveInt] = field(default_factory=list)
    """fleet sizes (vehicles, the deciding one included) that the epochs of fresh states step through
    beside pending_mix, so that every pair of the two is seen (draws.mix_of); empty: the scenario's own
    fleet every epoch"""
    mix_per: Literal["epoch", "batch"] = "epoch"
    """how the epochs of fresh states take the mixes: "epoch", one pair of pending count and fleet size
    per epoch (draws.mix_of); "batch", every pair in every epoch, each batch from one pair"""
    floor_epochs: PositiveInt = 60
    """at most this many epochs for the floor preset (instead of `epochs`): each sees fresh states, and the
    loss-saturation rule does not apply to fresh states (target_accuracy still stops a run, unless the
    epochs draw from pending_mix or fleet_mix: the scenario's held-out states do not represent those)"""
    head: PositiveInt = 64
    """fast and floor: hidden units of each of the scorer's two hidden layers (the MLP that scores a slot)"""
    distance_aux: NonNegativeFloat = 3.0
    """floor preset: weight of an auxiliary loss beside the ranking loss: a head on the scorer's hidden layer
    predicts the path distance from the deciding vehicle's cell to each pending slot (the oracle's own
    distance, over the floor's largest finite distance), smooth L1; the decision does not use the head.
    It sharpens the ranking of near-equal paths (docs/results-history.md, "The distance head"). 0: off (no head).
    Other presets ignore it"""
    path_distance: Flag = False
    """floor preset: the scorer also reads, for each pending task, the path distance from the deciding vehicle
    (from the layout's distance table, in metres over a fixed scale), its excess over the least among the tasks
    of the least-busy aisles, and whether it is that least (core/pathfeat.py); the floor features stay. Other
    presets ignore it. `pretrain` takes it too; a layout that starts from a pretrained model takes the model's"""


@with_config(SECTION)
@dataclass(frozen=True)
class Gate:
    """The bars a trained model must clear to be promoted (stages/gate.py)."""
    min_accuracy: dict[str, Fraction] = field(default_factory=lambda: {"s1": 0.940, "s2": 0.931})
    """pending-slot accuracy at least this, by scenario name (the paper's)"""
    default_min_accuracy: Fraction = 0.93
    """for scenarios not named in min_accuracy"""
    tisa_margin: NonNegativeFloat = 0.05
    """model TISA at most oracle TISA + this, and below STD's"""
    eval_states: PositiveInt = 50000
    """fresh test states per scenario (the paper's 50,000)"""
    promoted_z: NonNegativeFloat = 2.0
    """"no lower accuracy and no higher TISA than the promoted model" allow a change of at most this
    many standard errors of the two models' paired difference on the same states (bounded from their
    error counts and their TISA above the oracle's: gate.paired_se, gate.paired_tisa_se); 0: none"""


@with_config(SECTION)
@dataclass(frozen=True)
class Retrain:
    """Self-training from the deployed model's own states, DAgger-style (stages/retrain.py): gather states
    from decision logs or simulator roll-outs, label the least confident with the oracle, fine-tune, gate."""
    rounds: PositiveInt = 1
    """gather -> select -> label -> fine-tune -> gate loops per run (--rounds)"""
    budget: PositiveInt = 4000
    """states labelled and added per round (--budget)"""
    select: Literal["confidence", "random"] = "confidence"
    """"confidence": the least confident states first (plus random_share); "random": uniform (--select); either
    among the states with two or more pending tasks only"""
    random_share: Fraction = 0.1
    """with select "confidence", this fraction of the budget is drawn uniformly from the other states"""
    rollout_rates: Annotated[list[PositiveFloat], Field(min_length=1)] = field(
        default_factory=lambda: [120.0, 240.0])
    """tasks/hour of the roll-out shifts (no --logs): every rate with every fleet size"""
    rollout_fleets: Annotated[list[PositiveInt], Field(min_length=1)] = field(default_factory=lambda: [4, 8])
    """vehicles of the roll-out shifts"""
    rollout_seeds: PositiveInt = 2
    """roll-out shifts per (rate, fleet) and round; seeds differ by round and from the held-out ones"""
    rollout_hours: PositiveFloat = 8.0
    """simulated hours of each roll-out shift"""
    heldout_seeds: PositiveInt = 1
    """held-out on-policy shifts per (rate, fleet): the promoted model's states on other seeds, for the gate"""
    replay: NonNegativeInt = 16000
    """the original training states (each trained scenario's) mixed into every fine-tune"""
    fine_tune_epochs: PositiveInt = 3
    """epochs over the aggregated states per round"""
    lr: PositiveFloat = 3e-4
    """peak learning rate of the fine-tune (one-cycle, AdamW); low, so that the promoted model's accuracy
    on the standard test states is kept while it learns its own states"""
    threads: PositiveInt = 1
    """torch CPU threads of the whole run (scoring, fine-tune, evaluation): on a shared machine, intra-op
    threads wait for each other at every operation, and one thread is many times faster than two there"""
    improve_z: NonNegativeFloat = 2.0
    """the candidate must beat the promoted model by more than this many paired standard errors of accuracy
    on the test states or on the held-out on-policy states (a tie on both is never promoted); 0: any gain"""
    head_epochs: NonNegativeInt = 2
    """a network that reads attributes: passes of its attribute head alone after the fine-tune, on `budget` of the
    gathered states with attributes a round (every round's so far), whole and labelled by the extended rule, and on
    `replay` original states with attributes drawn as section mix says; the gate then also compares the two models
    against the extended rule. 0: only the rest of the network learns (from the states narrowed by the rule's upper
    levels)"""


@with_config(SECTION)
@dataclass(frozen=True)
class Coverage:
    """Accuracy and TISA by pending count x fleet size (stages/coverage.py, `python -m pipeline coverage`)."""
    states: PositiveInt = 2000
    """fresh states per cell (the coverage seed stream, which no training, test or held-out set draws)"""
    pending: Annotated[list[PositiveInt], Field(min_length=1)] = field(default_factory=lambda: [1, 2, 3, 5, 10, 20, 40, 70])
    """pending counts, from a lone task to a saturated floor's backlog; each capped at the slots that the
    fleet's other vehicles leave free"""
    fleets: Annotated[list[PositiveInt], Field(min_length=1)] = field(default_factory=lambda: [2, 4, 6, 8])
    """fleet sizes around the paper's 4 vehicles (vehicles, the deciding one included)"""
    attributes: bool = True
    """also the accuracy against the extended rule per attribute class (docs/attributes.md), on as many
    states per cell with attributes drawn as `mix` says (from a stream of their own)"""


@with_config(SECTION)
@dataclass(frozen=True)
class Validate:
    """The re-check of every promoted model, `make validate` (stages/validate.py)."""
    states: PositiveInt = 5000
    """fresh test states per scenario on which each promoted model is re-evaluated against its gate"""


@with_config(SECTION)
@dataclass(frozen=True)
class Serve:
    """The promoted model over HTTP (serve/app.py, `python -m pipeline serve`)."""
    host: Text = "127.0.0.1"
    """address to bind; 127.0.0.1: this machine only"""
    port: NonNegativeInt = 8000
    """TCP port to listen on"""
    rotate_decisions: PositiveInt = 10_000
    """start a new decision log file every this many decisions ..."""
    rotate_seconds: PositiveFloat = 3600.0
    """... or every this many seconds"""
    check_seconds: NonNegativeFloat = 1.0
    """look for a newly promoted model at most every this many seconds"""
    max_body_bytes: PositiveInt = 4 * 1024 * 1024
    """refuse (413) a request body longer than this many bytes, before reading it when its Content-Length
    says so; a full 4,096-state batch is about 0.5 MB"""
    read_timeout_seconds: PositiveFloat = 10.0
    """refuse (408) and close a request whose body has not all arrived this many seconds after it began"""


@with_config(SECTION)
@dataclass(frozen=True)
class Propose:
    """A tasks.yaml proposed from the map alone: racks, faces, aisles, slots (core/racks.py,
    `python -m pipeline propose`). Lengths in metres, map frame."""
    slot_pitch: PositiveFloat = 1.2
    """metres of rack face per pallet slot, along the aisle (synth's default; pass the building's bay)"""
    standoff: float = -0.1
    """metres from the rack face to a slot's point, positive into the aisle, negative into the rack
    (synth's slots and the hand annotations lie 0.1-0.35 m inside the rack; ingest snaps them to the aisle)"""
    end_margin: NonNegativeFloat | None = None
    """metres of each face's ends left without a slot; null: inferred from the rack rows' ends (0 where every
    row is a whole number of pitches long, the bays reaching its ends, as synth draws them; else half a pitch)"""
    rack_depth: Annotated[list[PositiveFloat], Field(min_length=2, max_length=2)] | None = None
    """[min, max] metres across a rack row (two pallet rows deep included); thinner is a wall, deeper a block;
    null: inferred from the rows the map shows (0.4-1.25 x the deepest common depth, within 0.7-3.0 m)"""
    min_aisle_width: PositiveFloat = 1.2
    """metres; free space narrower than this between a rack face and the next obstacle is not an aisle"""
    max_aisle_width: PositiveFloat = 8.5
    """metres; free space wider than this in front of a rack face is open floor, not an aisle"""
    roi: Annotated[list[float], Field(min_length=4, max_length=4)] | None = None
    """[x_min, y_min, x_max, y_max] metres, map frame: look for racks only inside (offices, docks left out);
    null: inferred from the rack rows (what lies beyond them, and a corridor on a rack's outer side wider than
    the widest aisle between two racks, left out and reported)"""
    orientation: Literal["auto"] | float = "auto"
    """direction of the rack rows, degrees from the map's x axis (only rows along it are read); "auto":
    the map's dominant direction, rows along it and across it"""


@with_config(SECTION)
@dataclass(frozen=True)
class Pretrain:
    """One floor-preset network trained on many synthetic floors (`python -m pipeline pretrain OUT`;
    the network's knobs and its training are section train's)."""
    floors: PositiveInt = 24
    """synthetic floors trained on, each drawn from `ranges` by its own seed"""
    heldout: NonNegativeInt = 4
    """more floors drawn the same way and never trained on: the zero-shot figures"""
    epochs: PositiveInt = 20
    """passes; each draws `states` fresh labelled states on every floor"""
    states: PositiveInt = 1024
    """fresh states per floor per epoch, in batches of train.floor_batch_size, each batch one
    (pending, fleet) pair of train.pending_mix x train.fleet_mix"""
    test_states: PositiveInt = 2000
    """states per held-out floor and scenario (s1: 4 vehicles, 3 pending; s2: 4 vehicles, 5 pending)"""
    ranges: dict[str, Annotated[list[float], Field(min_length=2, max_length=2)]] = field(default_factory=lambda: {
        "aisles": [2, 8], "slots_per_face": [6, 20], "slot_pitch": [1.0, 4.0], "aisle_width": [1.55, 4.0],
        "rack_depth": [0.8, 1.6], "cross_aisles": [0, 2], "open_floor": [0, 20], "cell_size": [0.25, 0.8],
        "degraded": [0, 1]})
    """synth field -> [low, high], drawn uniformly per floor (integer fields as integers; "degraded": the
    share of floors drawn with a SLAM map's gaps, speckle and unknown blobs)"""
    irregular: dict[str, Annotated[list[float], Field(min_length=2, max_length=2)]] = field(default_factory=lambda: {
        "aisle_width": [1.55, 7.5], "empty_faces": [0, 0.3], "clutter": [0, 4], "rotate": [0, 3]})
    """synth field -> [low, high] that replace or join `ranges` on the irregular floors: wider aisles, racks
    with one face of slots, boxes on the open floor, turned floors (synth's flags; closed_ends and
    partitions too)"""
    irregular_share: Annotated[float, Field(ge=0, le=1)] = 0.5
    """share of the floors (training and held out) drawn from `ranges` with `irregular` over them, each
    floor by its own seeded coin"""
    head_epochs: NonNegativeInt = 3
    """passes of the attribute head alone (docs/attributes.md), after the floor network's `epochs`, each on `states`
    fresh states a floor with attributes drawn as section mix says, labelled by the extended rule (sections rule
    and battery; each floor's chargers at its docks): a layout with train.attributes then starts from a model that
    already reads them. A rerun that only changes this keeps the floor network. 0: no head"""


def _name_by_position(raw):
    """A scenario without a name in layout.yaml is s1, s2, ... by its position."""
    if not isinstance(raw, list):
        return raw
    return [{"name": f"s{i + 1}", **s} if isinstance(s, dict) else s for i, s in enumerate(raw)]   # names: strings


@with_config(SECTION)
@dataclass(frozen=True)
class Settings:
    """The top level of layout.yaml: the planning grid, the base seed, and one section per stage."""
    cell_size: PositiveFloat | Literal["auto"] = 0.6
    """metres per planning-grid cell, or "auto": the largest multiple of the map's resolution (at most
    AUTO_CELL_MAX metres) that keeps every slot on its own cell and every annotated aisle at least two
    drivable cells wide (core/grid.py, choose_cell_size); ingest reports the choice and the reason"""
    vehicle_radius: NonNegativeFloat = 0.4
    """metres; occupied and unknown space is inflated by this"""
    reach: PositiveFloat = 1.5
    """metres; a slot snaps to the nearest drivable cell within this"""
    max_aisle_width: PositiveFloat = 9.0
    """metres; a drivable corridor at most this wide across is an aisle"""
    max_image_pixels: NonNegativeInt = 50_000_000
    """refuse map images whose header claims more pixels"""
    seed: NonNegativeInt = 0
    """base seed; each scenario and split derives its own from it"""
    scenarios: Annotated[tuple[Scenario, ...], Field(min_length=1), BeforeValidator(_name_by_position)] = field(
        default_factory=lambda: (Scenario("s1", 4, 3, 32000, 50000), Scenario("s2", 4, 5, 32000, 50000)))
    """the dispatch scenarios, each a mapping of the scenarios[i] keys below"""
    train: Train = field(default_factory=Train)
    """the network and its training (section train)"""
    gate: Gate = field(default_factory=Gate)
    """the promotion bars (section gate)"""
    rule: Rule = field(default_factory=Rule)
    """how a decision weighs the orders' priorities and due times (section rule)"""
    battery: Battery = field(default_factory=Battery)
    """the vehicles' battery model (section battery)"""
    mix: Mix = field(default_factory=Mix)
    """the attributes drawn on the states evaluate scores by attribute class (section mix)"""
    simulate: Simulate = field(default_factory=Simulate)
    """the fleet simulation (section simulate)"""
    retrain: Retrain = field(default_factory=Retrain)
    """self-training from the model's own states (section retrain)"""
    coverage: Coverage = field(default_factory=Coverage)
    """accuracy by pending count x fleet size (section coverage)"""
    validate: Validate = field(default_factory=Validate)
    """the re-check of the promoted models (section validate)"""
    serve: Serve = field(default_factory=Serve)
    """the HTTP service (section serve)"""
    propose: Propose = field(default_factory=Propose)
    """the tasks.yaml proposed from the map (section propose)"""
    pretrain: Pretrain = field(default_factory=Pretrain)
    """the floors and passes of `pretrain` (section pretrain)"""

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)
