"""YAML files to data, refusing what PyYAML lets pass silently (a key given twice), with their parse errors
in one line that names the file. Below everything else: it imports only the base error."""
from __future__ import annotations

from pathlib import Path

import yaml

from .errors import LayoutError


class _UniqueKeyLoader(yaml.SafeLoader):
    """yaml.SafeLoader that refuses a key given twice in one mapping: PyYAML keeps the last silently, so
    a second `train:` line would drop the first one's settings without a word."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if not isinstance(key, (str, int, float, bool)):
                continue                                   # an unhashable key: the base class says so
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    "while reading a mapping", node.start_mark, f"found the key {key!r} twice; expected each key once",
                    key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


def load_yaml(text: str):
    """yaml.safe_load, refusing duplicate keys (yaml.YAMLError with the line of the second one)."""
    return yaml.load(text, Loader=_UniqueKeyLoader)


def yaml_problem(exc: Exception) -> str:
    """A YAML parse error on one line ("PROBLEM at line L, column C"): the CLI prints one line."""
    mark, problem = getattr(exc, "problem_mark", None), getattr(exc, "problem", None)
    if problem and mark is not None:
        return f"{problem} at line {mark.line + 1}, column {mark.column + 1}"
    return " ".join(str(exc).split())


def read_yaml(path: Path, expected: str, data: bytes | None = None):
    """The YAML document in path (duplicate keys refused), or a LayoutError naming the file, the parse
    problem with its line, and what the file should hold (`expected`, e.g. "a mapping of settings").
    `data`: the file's bytes, when the caller has read them already (make layout reads each file once)."""
    try:
        return load_yaml(path.read_text() if data is None else data.decode())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise LayoutError(f"{path}: not valid YAML ({yaml_problem(exc)}); expected {expected}") from None
