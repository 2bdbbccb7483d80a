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

LAYOUT_FILES = ("layout:map.yaml", "layout:image", "layout:tasks.yaml", "layout:layout.yaml")


@dataclass(frozen=True)
class Stage:
    name: str
    reads: tuple[str, ...]       # the files whose bytes key the stage (in this order)
    writes: tuple[str, ...]      # what it leaves for the stages after it
    settings: tuple[str, ...]    # the sections of the settings that key it


GRAPH = (
    Stage("ingest", LAYOUT_FILES, ("layout.npz",), ("*",)),
    Stage("segment", ("layout.npz",), ("segment.npz",), ("max_aisle_width",)),
    Stage("scenarios", ("layout.npz",), ("scenarios/{s}-train.npz", "scenarios/{s}-test.npz"), ("scenarios", "seed")),
    # ../pretrained/model.pt: the pretrained floor model (ARTIFACTS/pretrained/) train.pretrained "auto" starts from
    Stage("train", ("segment.npz", "scenarios/*-train.npz", "../pretrained/model.pt"), ("train/{s}/model.pt",), ("train",)),
    Stage("evaluate", ("train/*/model.pt",), ("eval/{s}.json",), ("gate",)),
    # the layout files too: the card records their SHA-256, and an edit that leaves layout.npz as it was
    # (a comment in tasks.yaml) must still reach the card, or `make validate` finds it stale
    Stage("gate", ("train/*/model.pt", "promoted/card.json", *LAYOUT_FILES), ("gate.json",), ("gate",)),
)
STAGES = tuple(st.name for st in GRAPH)


def graph_markdown() -> str:
    """The table of docs/pipeline.md's "What make layout skips" section."""
    rows = ["| stage | keyed on the files | and the settings | writes |", "|---|---|---|---|"]
    for st in GRAPH:
        def cell(paths):
            return ", ".join(f"`{p}`" for p in paths)
        rows.append(f"| {st.name} | {cell(st.reads)} | {cell(st.settings)} | {cell(st.writes)} |")
    return "\n".join(rows) + "\n"
