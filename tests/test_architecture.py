"""The package's layers, read from the source: arrows point one way (STYLE.md)."""
from __future__ import annotations

import ast

from pipeline.audit.codehash import PKG, closure, code_sha256, direct_imports

MODULES = sorted("pipeline." + ".".join(p.relative_to(PKG).with_suffix("").parts).removesuffix(".__init__")
                 for p in PKG.rglob("*.py"))
LAYER_OF = {m: m.split(".")[1] if m.count(".") >= 2 else "top" for m in MODULES}


def in_config(module: str) -> bool:
    """The settings' room: pipeline.config and its modules (the base error and YAML reader among them)."""
    return module == "pipeline.config" or module.startswith("pipeline.config.")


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
            bad = {d for d in direct_imports(m) if LAYER_OF.get(d) != "core" and not in_config(d)}
            assert not bad, f"{m} imports {bad}"


def test_nothing_but_the_command_line_and_the_orchestrator_imports_stages():
    allowed = {"pipeline.__main__", "pipeline.onboard"}
    for m in MODULES:
        if LAYER_OF[m] != "stages" and m not in allowed:
            bad = {d for d in direct_imports(m) if LAYER_OF.get(d) == "stages"}
            assert not bad, f"{m} imports stages {bad}"


def test_no_private_name_is_imported_across_modules():
    for path in [*PKG.rglob("*.py"), *PKG.parent.joinpath("scripts").glob("*.py"), *PKG.parent.joinpath("experiments").glob("*.py"),
                 *PKG.parent.joinpath("tests").rglob("*.py")]:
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


def test_the_top_level_is_the_architecture():
    # the rooms of the product, its developer tools, and the entry points (STYLE.md, "A layout that shows
    # the architecture"): a new module goes into one of the rooms, not beside them
    rooms = {p.name for p in PKG.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    modules = {p.name for p in PKG.glob("*.py")}
    assert rooms == {"config", "core", "stages", "sim", "serve", "artifacts", "audit", "synth", "cluster", "tools"}
    assert modules == {"__init__.py", "__main__.py", "onboard.py"}


def test_the_product_does_not_import_the_developer_tools():
    allowed = {"pipeline.__main__"}                   # `python -m pipeline bench|synth` dispatch to them
    for m in MODULES:
        if LAYER_OF[m] != "tools" and m not in allowed:
            bad = {d for d in direct_imports(m) if LAYER_OF.get(d) == "tools"}
            assert not bad, f"{m} imports developer tools {bad}"


def test_the_fan_out_knows_nothing_of_what_it_runs():
    # cluster runs plain functions handed to it (onboard.run_one, ...): it imports none of the package
    for m in MODULES:
        if LAYER_OF[m] == "cluster":
            bad = {d for d in direct_imports(m) if d.startswith("pipeline") and LAYER_OF.get(d) != "cluster"}
            assert not bad, f"{m} imports {bad}"


def test_synth_draws_floors_from_core_and_the_settings_alone():
    # stages (pretrain) and the tools draw floors with it; it knows nothing of them
    for m in MODULES:
        if LAYER_OF[m] == "synth":
            bad = {d for d in direct_imports(m) if LAYER_OF.get(d) not in {"synth", "core"} and not in_config(d)}
            assert not bad, f"{m} imports {bad}"


def test_the_simulator_and_the_service_import_no_stage_and_each_other_not():
    # sim and serve stand on core, artifacts, audit and the settings; stages may use the sim library (retrain's
    # roll-outs) but never serve (the HTTP service and the adapters are for other systems)
    for m in MODULES:
        deps = {LAYER_OF.get(d) for d in direct_imports(m)}
        if LAYER_OF[m] == "sim":
            assert not deps & {"stages", "serve", "tools"}, f"{m} imports {deps}"
        if LAYER_OF[m] == "serve":
            assert not deps & {"stages", "tools"}, f"{m} imports {deps}"
        if LAYER_OF[m] == "stages":
            assert "serve" not in deps, f"{m} imports the service"


def test_nothing_in_the_package_loads_scripts_or_experiments():
    # importlib.util.spec_from_file_location would hide such a dependency from every import graph
    for path in PKG.rglob("*.py"):
        text = path.read_text()
        assert "spec_from_file_location" not in text, path
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names] + [getattr(node, "module", None) or ""]
                assert not any(n.split(".")[0] in {"scripts", "experiments"} for n in names), path


# The layers, bottom up, named as docs/pipeline.md states them (test_the_layers_are_the_ones_docs_pipeline_md_states):
# a module may import its own layer and those below it, never one above (imports inside functions count:
# direct_imports reads them). The rooms of one layer stand side by side.
LAYERS = (
    ("config's base error and YAML reader", ("pipeline", "pipeline.config.errors", "pipeline.config.yamlio",
                                             "pipeline.config.schema_words")),
    ("config", ("pipeline.config",)),
    ("core", ("pipeline.core",)),
    ("audit", ("pipeline.audit",)),
    ("artifacts", ("pipeline.artifacts",)),
    ("cluster, synth, sim and serve side by side", ("pipeline.cluster", "pipeline.synth", "pipeline.sim",
                                                    "pipeline.serve")),
    ("stages", ("pipeline.stages",)),
    ("onboard", ("pipeline.onboard",)),
    ("tools", ("pipeline.tools",)),
    ("the command line", ("pipeline.__main__",)),
)


def layer_of(module: str) -> int:
    """The index in LAYERS of the longest prefix that names `module` (pipeline.config.errors is base, not config)."""
    matches = [(len(p), i) for i, (_, prefixes) in enumerate(LAYERS) for p in prefixes
               if module == p or module.startswith(p + ".")]
    assert matches, f"{module} is in no layer of LAYERS"
    return max(matches)[1]


def test_no_module_imports_a_layer_above_its_own():
    up = [f"{m} ({LAYERS[layer_of(m)][0]}) imports {d} ({LAYERS[layer_of(d)][0]})"
          for m in MODULES for d in sorted(direct_imports(m)) if layer_of(d) > layer_of(m)]
    assert not up, "imports that point up:\n" + "\n".join(up)


def test_the_layers_are_the_ones_docs_pipeline_md_states():
    # the order the reader is told ("Imports point down, layer by layer: ...") is the order checked above
    import re
    text = " ".join((PKG.parent / "docs" / "pipeline.md").read_text().split())
    stated = re.search(r"Imports point down, layer by layer: (.*?)\. No module", text)
    assert stated, "docs/pipeline.md no longer states the layers as 'Imports point down, layer by layer: ...'"
    assert [part.strip() for part in stated.group(1).split(";")] == [name for name, _ in LAYERS]


def test_the_base_error_and_the_yaml_reader_import_nothing_above_them():
    # every room may raise LayoutError and read YAML: they stand on nothing of the package but each other
    for m in LAYERS[0][1][1:]:
        assert {d for d in direct_imports(m)} <= set(LAYERS[0][1]), f"{m} imports {direct_imports(m)}"
    assert direct_imports("pipeline.config.errors") == set()


def test_the_layer_check_sees_an_import_inside_a_function():
    assert layer_of("pipeline.config.errors") < layer_of("pipeline.config") < layer_of("pipeline.core.grid")
    assert "pipeline.artifacts.begin" in direct_imports("pipeline.sim.run")        # imported in run(), compare()
    assert layer_of("pipeline.artifacts.begin") < layer_of("pipeline.sim.run") < layer_of("pipeline.stages.retrain")




def test_no_module_over_450_lines_and_no_function_over_60():
    long = []
    for path in sorted(PKG.rglob("*.py")):
        where, text = str(path.relative_to(PKG.parent)), path.read_text()
        if text.count("\n") > 450:
            long.append(f"{where}: {text.count(chr(10))} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                if node.end_lineno - node.lineno + 1 > 60:
                    long.append(f"{where}:{node.lineno}: {node.name} is {node.end_lineno - node.lineno + 1} lines")
    assert not long, "over the limits (450 lines a module, 60 a function):\n" + "\n".join(long)
