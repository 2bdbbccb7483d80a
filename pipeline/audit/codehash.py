"""Which of the project's modules a module runs, read from its imports, and one hash over their code.

`make layout` skips a stage whose inputs and code are unchanged; the gate reuses metrics measured
by the same evaluation code. Both take "the code" from here: every `pipeline` module a module
imports, at any depth and inside functions too, found by reading the source (ast), so no hand-kept
list can fall behind the imports.
"""
from __future__ import annotations

import ast
import hashlib
from functools import lru_cache
from pathlib import Path

PKG = Path(__file__).resolve().parents[1]    # pipeline/
ROOT = PKG.name          # "pipeline"


def source_of(module: str) -> Path | None:
    """The file of a `pipeline...` module (a package's __init__.py), or None outside the package."""
    parts = module.split(".")
    if parts[0] != ROOT:
        return None
    base = PKG.joinpath(*parts[1:])
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None


def _resolve(module: str, node: ast.ImportFrom) -> str:
    is_package = source_of(module) is not None and source_of(module).name == "__init__.py"
    base = module.split(".")
    base = base if is_package else base[:-1]
    if node.level > 1:
        base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def direct_imports(module: str) -> set[str]:
    """The `pipeline` modules that `module`'s source imports anywhere (top level or in a function)."""
    path = source_of(module)
    if path is None:
        return set()
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            target = _resolve(module, node) if node.level else node.module or ""
            # `from .x import y` names attributes of module x (or submodules); `from . import x` of submodules
            # alone names those modules, not the package that holds them (artifacts' `from . import paths`)
            names = [f"{target}.{a.name}" for a in node.names]
            if not all(source_of(n) is not None for n in names):
                names.append(target)
        else:
            continue
        found |= {n for n in names if source_of(n) is not None and n != module}
    return found


@lru_cache(maxsize=None)
def closure(module: str) -> tuple[str, ...]:
    """`module` and every `pipeline` module it imports, transitively, sorted."""
    seen, todo = set(), [module]
    while todo:
        m = todo.pop()
        if m in seen or source_of(m) is None:
            continue
        seen.add(m)
        todo += sorted(direct_imports(m) - seen)
    return tuple(sorted(seen))


def code_sha256(*modules: str) -> str:
    """SHA-256 over the source of `modules` and everything they import from the package."""
    h = hashlib.sha256()
    for m in sorted(set().union(*(closure(m) for m in modules))):
        h.update(m.encode() + b"\0" + source_of(m).read_bytes() + b"\0")
    return h.hexdigest()
