"""What the README and docs/pipeline.md tell a user to run, or point a reader to, exists: every make target,
every `python -m pipeline` command and tool module, every file and folder of the repository they name."""
from __future__ import annotations

import re

import pytest

from conftest import REPO

DOCS = ("README.md", "docs/pipeline.md")


def spans(doc: str) -> list[str]:
    """The code spans and fenced blocks of a Markdown file: where commands and paths are named."""
    text = (REPO / doc).read_text()
    fenced = re.findall(r"^```[a-z]*\n(.*?)^```", text, re.M | re.S)
    return fenced + re.findall(r"`([^`\n]+)`", re.sub(r"^```.*?^```", "", text, flags=re.M | re.S))


def make_targets() -> set[str]:
    return set(re.findall(r"^([a-z][a-z-]*):", (REPO / "Makefile").read_text(), re.M))


@pytest.mark.parametrize("doc", DOCS)
def test_every_make_target_named_exists(doc):
    named = {t for s in spans(doc) for t in re.findall(r"\bmake ([a-z][a-z-]*)", s)}
    assert named, f"{doc} names no make target: the test reads it wrong"
    assert named <= make_targets(), f"{doc} names make targets the Makefile lacks: {sorted(named - make_targets())}"


@pytest.mark.parametrize("doc", DOCS)
def test_every_command_named_exists(doc):
    from pipeline.__main__ import parser
    commands = set(next(a for a in parser()._actions if a.dest == "command").choices)
    named = {c for s in spans(doc) for c in re.findall(r"python -m pipeline ([a-z][a-z-]*)", s)}
    assert named, f"{doc} names no command: the test reads it wrong"
    assert named <= commands, f"{doc} names commands `python -m pipeline` lacks: {sorted(named - commands)}"
    modules = {m for s in spans(doc) for m in re.findall(r"python -m (pipeline\.[\w.]+)", s)}
    missing = [m for m in modules if not ((REPO / m.replace(".", "/")).with_suffix(".py").is_file()
                                          or (REPO / m.replace(".", "/") / "__main__.py").is_file())]
    assert not missing, f"{doc} runs modules that do not exist: {missing}"


# A path as the docs write one: a repository folder, then more of it. Paths under artifacts/, build/ and
# layouts/ are what runs and users write, and `core/x.py` (or the room `core/`) is short for pipeline/core/x.py.
ROOTS = ("pipeline/", "tests/", "experiments/", "scripts/", "docs/", ".ci/")
SHORT = ("core/", "stages/", "sim/", "serve/", "artifacts/", "audit/", "synth/", "cluster/", "tools/")


def named_paths(doc: str) -> set[str]:
    found = set()
    for s in spans(doc):
        for word in re.findall(r"[\w./-]+", s):
            word = word.rstrip(".,")
            if word.startswith(ROOTS):
                found.add(word)
            elif word.startswith(SHORT) and (word.endswith(".py") or word in SHORT):
                found.add("pipeline/" + word)
    for block in re.findall(r"^```\n(.*?)^```", (REPO / doc).read_text(), re.M | re.S):   # a tree of rooms
        room = None
        for line in block.splitlines():
            if m := re.match(r"(pipeline/[\w/]*)\s", line):
                room = m.group(1)
            elif room and (m := re.match(r"  ([\w/]+\.py|\w+/)\s", line)):
                found.add(room + m.group(1))
    return {p for p in found if not re.search(r"[<>{}*]|/round-|paper_two_aisle/\w", p) and "..." not in p}


@pytest.mark.parametrize("doc", DOCS)
def test_every_file_and_folder_named_exists(doc):
    named = named_paths(doc)
    assert any(p.startswith("pipeline/core/") for p in named), f"{doc}: no module path found: the test reads it wrong"
    missing = sorted(p for p in named if not (REPO / p).exists())
    assert not missing, f"{doc} names paths the repository lacks: {missing}"


def test_docs_pipeline_md_names_every_module_of_core_and_artifacts():
    """Its tree of rooms lists every module of the two rooms whose files it describes one by one."""
    named = named_paths("docs/pipeline.md")
    for room in ("core", "artifacts"):
        modules = {f"pipeline/{room}/{p.name}" for p in (REPO / "pipeline" / room).glob("*.py") if p.name != "__init__.py"}
        text = (REPO / "docs/pipeline.md").read_text()
        missing = sorted(m for m in modules if m not in named and f"({m.rsplit('/', 1)[1]})" not in text
                         and f" {m.rsplit('/', 1)[1]}" not in text)
        assert not missing, f"docs/pipeline.md's tree leaves out {missing}"


def test_the_readme_names_every_top_level_setting():
    import dataclasses

    from pipeline.config import Settings
    text = (REPO / "README.md").read_text()
    missing = [f.name for f in dataclasses.fields(Settings) if f"`{f.name}`" not in text and f"\n{f.name}:" not in text]
    assert not missing, f"README.md's layout.yaml keys leave out {missing}"
