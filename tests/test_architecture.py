"""The package's layers, read from the source: arrows point one way (STYLE.md)."""
from __future__ import annotations

import ast

from pipeline.codehash import PKG, closure, code_sha256, direct_imports

MODULES = sorted("pipeline." + ".".join(p.relative_to(PKG).with_suffix("").parts).removesuffix(".__init__")
                 for p in PKG.rglob("*.py"))
LAYER_OF = {m: m.split(".")[1] if m.count(".") >= 2 else "top" for m in MODULES}


def test_the_module_list_is_the_package():
    assert "pipeline.stages.train" in MODULES and "pipeline.core.model" in MODULES and "pipeline.artifacts" in MODULES


def test_no_stage_imports_another_stage():
    for m in MODULES:
        if LAYER_OF[m] == "stages":
            others = {d for d in direct_imports(m) if LAYER_OF.get(d) == "stages" and d != "pipeline.stages"}
            assert not others, f"{m} imports {others}"


def test_core_imports_only_core_and_the_settings():
    for m in MODULES:
        if LAYER_OF[m] == "core":
            bad = {d for d in direct_imports(m) if LAYER_OF.get(d) != "core" and d != "pipeline.config"}
            assert not bad, f"{m} imports {bad}"


def test_nothing_but_the_command_line_and_the_orchestrator_imports_stages():
    allowed = {"pipeline.__main__", "pipeline.onboard"}
    for m in MODULES:
        if LAYER_OF[m] != "stages" and m not in allowed:
            bad = {d for d in direct_imports(m) if LAYER_OF.get(d) == "stages"}
            assert not bad, f"{m} imports stages {bad}"


def test_no_private_name_is_imported_across_modules():
    for path in [*PKG.rglob("*.py"), *PKG.parent.joinpath("scripts").glob("*.py"), *PKG.parent.joinpath("tests").rglob("*.py")]:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.level or (node.module or "").startswith("pipeline")):
                private = [a.name for a in node.names if a.name.startswith("_") and a.name != "__version__"]
                assert not private, f"{path}: imports {private} from {node.module}"


def test_the_import_graph_has_no_cycle():
    graph = {m: direct_imports(m) for m in MODULES}
    state: dict[str, int] = {}

    def visit(m, path):
        if state.get(m) == 1:
            raise AssertionError(f"import cycle: {' -> '.join(path + [m])}")
        if state.get(m) == 2:
            return
        state[m] = 1
        for d in sorted(graph.get(m, ())):
            visit(d, path + [m])
        state[m] = 2

    for m in MODULES:
        visit(m, [])


def test_the_code_hash_follows_imports_inside_functions(tmp_path):
    # onboard's skip logic: the train stage's code includes the network, imported through core.learn.
    assert "pipeline.core.model" in closure("pipeline.stages.train")
    assert "pipeline.core.segmentation" in closure("pipeline.stages.segment")
    assert "pipeline.stages.train" not in closure("pipeline.stages.evaluate")
    assert code_sha256("pipeline.stages.ingest") != code_sha256("pipeline.stages.train")
