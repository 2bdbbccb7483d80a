"""A JSON-schema node in words ('a positive integer', "one of ['fast', 'paper']"): what the settings'
errors say was expected and what docs/configuration.md lists as each key's type. Schema in, words out;
`defs` is the schema's "$defs" (where the settings' sections live)."""
from __future__ import annotations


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
        return f"a {'non-empty ' if node.get('minItems') else ''}list of {_plural(expected(node['items'], defs))}"
    if kind == "object" and isinstance(node.get("additionalProperties"), dict):
        return f"a mapping of names to {_plural(expected(node['additionalProperties'], defs))}"
    return "a mapping"


def _plural(words: str) -> str:
    words = words.removeprefix("a ").removeprefix("an ")
    for noun in ("integer", "number", "mapping", "string"):
        if noun in words:
            return words.replace(noun, noun + "s", 1)
    return words
