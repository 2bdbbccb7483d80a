"""Every artifact's file and folder name is spelled once, in pipeline/artifacts/paths.py (STYLE.md, habit 12):
nothing outside pipeline/artifacts/ joins such a name onto a folder or spells the file's name."""
from __future__ import annotations

import ast
import re
from pathlib import Path

from pipeline.artifacts import paths
from pipeline.audit.codehash import PKG

PATHS = PKG / "artifacts" / "paths.py"
EXTENSION = re.compile(r"\.(npz|pt|json|md|png|log|mcap)$")


def docstrings(tree: ast.AST) -> set[int]:
    """ids of the docstring nodes of a module, its classes and functions: words, not names."""
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                found.add(id(first.value))
    return found


def pattern(node: ast.JoinedStr) -> str:
    """An f-string with each placeholder as {}: f"model-{name}.pt" -> "model-{}.pt"."""
    return "".join(v.value if isinstance(v, ast.Constant) else "{}" for v in node.values)


def spelled_in_paths() -> tuple[set[str], set[str]]:
    """(the file and folder names paths.py spells, the f-string file names it builds, as patterns)."""
    tree = ast.parse(PATHS.read_text())
    docs, names, built = docstrings(tree), set(), set()
    for node in ast.walk(tree):
        if isinstance(node, ast.JoinedStr) and EXTENSION.search(pattern(node)):
            built.add(pattern(node))
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
            names |= {part for part in node.value.split("/") if re.fullmatch(r"\.?[A-Za-z][\w.-]*", part)}
    return names, built


def by_hand(source: str, where: str, names: set[str], built: set[str]) -> list[str]:
    """'file:line: what' for each artifact path that the module `source` (the file `where`) builds or names
    itself: a name of paths.py joined onto a folder, a file name of it, or one of its f-string file names."""
    tree = ast.parse(source)
    docs, found = docstrings(tree), []
    files = {n for n in names if "." in n[1:]}                # layout.npz, promoted.prev, card.json, ...
    for node in ast.walk(tree):
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div):
            right = node.right
            if isinstance(right, ast.Constant) and right.value in names:
                found.append(f"{where}:{node.lineno}: joins {right.value!r} by hand ({ast.unparse(node)})")
            elif isinstance(right, ast.JoinedStr) and pattern(right) in built:
                found.append(f"{where}:{node.lineno}: builds {pattern(right)!r} by hand ({ast.unparse(node)})")
        elif isinstance(node, ast.Constant) and id(node) not in docs and node.value in files:
            found.append(f"{where}:{node.lineno}: spells {node.value!r}")
        elif isinstance(node, ast.JoinedStr) and pattern(node) in built:
            found.append(f"{where}:{node.lineno}: spells {pattern(node)!r}")
    return found


def test_paths_spells_the_names_it_is_asked_for():
    names, built = spelled_in_paths()
    assert {"layout.npz", "segment.npz", "card.json", "gate.json", "stamps.json", "model.pt", "checkpoint.pt",
            "promoted", "promoted.prev", "eval", "train", "scenarios", "report", "logs", "sim", "pretrained",
            "paper_gpu", "measure.json", "plan.json", "results.json", "figure5.png"} <= names
    assert {"model-{}.pt", "curves-{}.json", "checkpoint-{}.pt"} <= built
    assert paths.model_pt(Path("a"), "s1") == Path("a/train/s1/model.pt")
    assert paths.dataset(Path("a"), "s1", "train") == Path("a/scenarios/s1-train.npz")


def test_no_artifact_path_is_built_outside_pipeline_artifacts():
    names, built = spelled_in_paths()
    found = [line for path in sorted(PKG.rglob("*.py")) if path.relative_to(PKG).parts[0] != "artifacts"
             for line in by_hand(path.read_text(), str(path.relative_to(PKG.parent)), names, built)]
    assert not found, "artifact paths spelled outside pipeline/artifacts/paths.py:\n" + "\n".join(found)


def test_the_check_finds_a_path_built_by_hand():
    names, built = spelled_in_paths()
    source = ('def f(out, s):\n    """layout.npz in words is fine."""\n'
              '    return out / "promoted", out / f"model-{s}.pt", ("layout.npz",)\n')
    assert sorted(by_hand(source, "bad.py", names, built)) == [
        "bad.py:3: builds 'model-{}.pt' by hand (out / f'model-{s}.pt')",
        "bad.py:3: joins 'promoted' by hand (out / 'promoted')",
        "bad.py:3: spells 'layout.npz'",
        "bad.py:3: spells 'model-{}.pt'"]
