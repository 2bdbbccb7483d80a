"""A JSON-schema node in words ('a positive integer', "one of ['fast', 'paper']"): what the settings'
errors say was expected and what docs/configuration.md lists as each key's type. Schema in, words out;
`defs` is the schema's "$defs" (where the settings' sections live)."""
from __future__ import annotations

import dataclasses
import re

from .errors import SettingRefused


def resolve(node: dict, defs: dict) -> dict:
    """A schema node with its $ref followed."""
    while "$ref" in node:
        node = defs[node["$ref"].rsplit("/", 1)[1]]
    return node


def expected(node: dict, defs: dict) -> str:
    """What a schema node accepts, in words: 'a positive integer', "one of ['fast', 'paper']"."""
    node = resolve(node, defs)
    if "anyOf" in node:                                        # cell_size: a positive number or "auto"
        return " or ".join(expected(n, defs) if "const" not in n else repr(n["const"]) for n in node["anyOf"])
    if "enum" in node:
        return f"one of {node['enum']}"
    kind = node.get("type")
    if kind == "boolean":
        return "true or false"
    if kind == "string":
        return "a string"
    if kind in ("integer", "number"):
        noun = "integer" if kind == "integer" else "number"
        low, high = node.get("exclusiveMinimum", node.get("minimum")), node.get("maximum")
        if low == 0 and high == 1:
            return f"a number in {'(' if 'exclusiveMinimum' in node else '['}0, 1]"
        if node.get("exclusiveMinimum") == 0:
            return f"a positive {noun}"
        if node.get("minimum") == 0:
            return "a non-negative integer" if kind == "integer" else "a number >= 0"
        return f"an {noun}" if kind == "integer" else "a number"
    if kind == "array":
        if node.get("minItems") is not None and node.get("minItems") == node.get("maxItems"):   # [low, high]
            return f"a list of {node['minItems']} {_plural(expected(node['items'], defs))}"
        return f"a {'non-empty ' if node.get('minItems') else ''}list of {_plural(expected(node['items'], defs))}"
    if kind == "object" and isinstance(node.get("additionalProperties"), dict):
        return f"a mapping of names to {_plural(expected(node['additionalProperties'], defs))}"
    return "a mapping"


def _plural(words: str) -> str:
    words = words.removeprefix("a ").removeprefix("an ")
    for noun in ("integer", "number", "mapping", "string"):
        found = re.search(rf"\b{noun}\b", words)
        if found:
            return words[:found.end()] + "s" + words[found.end():]
    return words


def dig(tree, parts: list):
    """tree[parts[0]][parts[1]]..., or dataclasses.MISSING where the path is not in it."""
    for p in parts:
        try:
            tree = tree[p]
        except (KeyError, IndexError, TypeError):
            return dataclasses.MISSING
    return tree


def error_line(path, error: dict, tree: dict, overrides: dict, schema: dict) -> str:
    """One line for the first of pydantic's errors on the settings: where (the file, or the command line when
    the key came from there), the key path, what was found and what was expected."""
    defs = schema["$defs"]
    node, key, parts = resolve(schema, defs), "", []
    for item in error["loc"]:
        props = node.get("properties")
        if props is not None and (isinstance(item, str) or error["type"] == "invalid_key"):   # a key like 0: unknown
            name = f"{key}.{item}" if key else item
            if item not in props:
                where = "command line" if dig(overrides, parts + [item]) is not dataclasses.MISSING else path
                return f"{where}: unknown key '{name}'; expected one of {sorted(props)}"
            node, key = resolve(props[item], defs), name
        elif node.get("type") == "array" and isinstance(item, int) and "properties" in resolve(node["items"], defs):
            node, key = resolve(node["items"], defs), f"{key}[{item}]"
        else:
            break                                  # inside a list or mapping of values: report the whole of it
        parts.append(item)
    found = dig(tree, parts)
    where = "command line" if parts and dig(overrides, parts) is not dataclasses.MISSING else path
    found = error["input"] if found is dataclasses.MISSING else found
    if isinstance(error.get("ctx", {}).get("error"), SettingRefused):       # a validator's own words
        return f"{where}: '{key}' is {found!r}; {error['ctx']['error']}"
    return f"{where}: '{key}' is {found!r}; expected {expected(node, defs)}"
