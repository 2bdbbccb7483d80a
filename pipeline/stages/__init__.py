"""The stages of `make layout` and what each one reads, writes and is keyed on: the stage graph, declared
once. The orchestrator (onboard.py) derives from it each stage's fingerprint (the files it reads, the
settings it reads, the code it runs) and its skip rule (a stage is skipped while its fingerprint is the one
stamped and everything it writes is there); docs/pipeline.md's table is `graph_markdown()`'s output.

Paths are relative to artifacts/<layout>/, except those under `layout:` (the layout folder; `layout:image`
is the image map.yaml names). A `*` is a glob; `{s}` stands for every scenario's name. `settings` names the
top-level sections of the settings the stage reads (`*`: all of them).
"""
from __future__ import annotations

from dataclasses import dataclass

from ..artifacts.paths import (DATASET, EVAL_JSON, GATE_JSON, LAYOUT_NPZ, PRETRAINED_MODEL, PROMOTED_CARD, SEGMENT_NPZ,
                               TRAINED)

LAYOUT_FILES = ("layout:map.yaml", "layout:image", "layout:tasks.yaml", "layout:layout.yaml")
EVERY, ANY = {"s": "{s}"}, {"s": "*"}        # a file per scenario; a glob over them


@dataclass(frozen=True)
class Stage:
    name: str
    reads: tuple[str, ...]       # the files whose bytes key the stage (in this order)
    writes: tuple[str, ...]      # what it leaves for the stages after it
    settings: tuple[str, ...]    # the sections of the settings that key it


GRAPH = (
    Stage("ingest", LAYOUT_FILES, (LAYOUT_NPZ,), ("*",)),
    Stage("segment", (LAYOUT_NPZ,), (SEGMENT_NPZ,), ("max_aisle_width",)),
    Stage("scenarios", (LAYOUT_NPZ,), (DATASET.format(**EVERY, split="train"), DATASET.format(**EVERY, split="test")),
          ("scenarios", "seed")),
    # ../pretrained/model.pt: the pretrained floor model (ARTIFACTS/pretrained/) train.pretrained "auto" starts from
    Stage("train", (SEGMENT_NPZ, DATASET.format(**ANY, split="train"), PRETRAINED_MODEL), (TRAINED.format(**EVERY),),
          ("train",)),
    Stage("evaluate", (TRAINED.format(**ANY),), (EVAL_JSON.format(**EVERY),), ("gate",)),
    # the layout files too: the card records their SHA-256, and an edit that leaves layout.npz as it was
    # (a comment in tasks.yaml) must still reach the card, or `make validate` finds it stale
    Stage("gate", (TRAINED.format(**ANY), PROMOTED_CARD, *LAYOUT_FILES), (GATE_JSON,), ("gate",)),
)
STAGES = tuple(st.name for st in GRAPH)


def graph_markdown() -> str:
    """The table of docs/pipeline.md's "What make layout skips" section."""
    rows = ["| stage | keyed on the files | and the settings | writes |", "|---|---|---|---|"]
    for st in GRAPH:
        def cell(names):
            return ", ".join(f"`{p}`" for p in names)
        rows.append(f"| {st.name} | {cell(st.reads)} | {cell(st.settings)} | {cell(st.writes)} |")
    return "\n".join(rows) + "\n"
