"""Validators built from the fleet managers' own specifications, copied under tests/specs/ (README there:
upstream repository, commit and licence of each copy).

- openTCS web API v8: an OpenAPI 3.0 document split over YAML files joined by relative `$ref`s. Its schemas
  are JSON Schema but for OpenAPI's `nullable: true`, which `json_schema_of` rewrites as JSON Schema's
  `"null"` type (what openapi-schema-validator's OAS 3.0 validator does), so plain jsonschema checks them.
- Open-RMF: rmf_api_msgs' JSON schemas (draft 2020-12) and rmf_ros2's delivery description schemas, joined
  by their `$id`s.
"""
from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import jsonschema
import yaml
from referencing import Registry, Resource
from referencing.jsonschema import DRAFT202012

SPECS = Path(__file__).resolve().parent / "specs"
OPENTCS = SPECS / "opentcs-web-api-v8"
RMF_DIRS = (SPECS / "rmf_api_msgs" / "schemas", SPECS / "rmf_fleet_adapter" / "schemas")


def json_schema_of(node):
    """An OpenAPI 3.0 schema tree with `nullable: true` written as JSON Schema's type "null"."""
    if isinstance(node, list):
        return [json_schema_of(n) for n in node]
    if not isinstance(node, dict):
        return node
    out = {k: json_schema_of(v) for k, v in node.items() if k != "nullable"}
    if node.get("nullable") is True:
        if isinstance(out.get("type"), str):
            out["type"] = [out["type"], "null"]
        if "enum" in out:
            out["enum"] = [*out["enum"], None]
    return out


@cache
def _opentcs_resource(uri: str) -> Resource:
    # Cached: a registry that retrieves keeps nothing between validations, and parsing the spec's YAML
    # again for every instance made each check a quarter of a second.
    path = Path(uri.removeprefix("file://"))
    return DRAFT202012.create_resource(json_schema_of(yaml.safe_load(path.read_text())))


@cache
def _opentcs_registry() -> Registry:
    return Registry(retrieve=_opentcs_resource)


def _validator(schema: dict, registry: Registry) -> jsonschema.Draft202012Validator:
    return jsonschema.Draft202012Validator(schema, registry=registry)


def opentcs_component(file: str, name: str) -> jsonschema.Draft202012Validator:
    """The validator of component schema `name` of `file` (relative to the spec's folder)."""
    return _validator({"$ref": f"{(OPENTCS / file).as_uri()}#/components/schemas/{name}"}, _opentcs_registry())


def _pointer(part: str) -> str:
    return part.replace("~", "~0").replace("/", "~1")


@cache
def _operation_ref(path: str) -> str:
    """The URI of openapi.yaml's entry for `path` (a `$ref` into one of the paths/ files)."""
    spec = yaml.safe_load((OPENTCS / "openapi.yaml").read_text())
    ref = spec["paths"][path]["$ref"]
    file, fragment = ref.split("#", 1)
    return f"{(OPENTCS / file).resolve().as_uri()}#{fragment}"


def opentcs_body(path: str, method: str, status: int | None = None) -> jsonschema.Draft202012Validator:
    """The validator of the JSON body of `method path` in openapi.yaml: the request's (status None) or
    the response's with that status."""
    where = (["requestBody"] if status is None else ["responses", str(status)]) + ["content", "application/json", "schema"]
    ref = _operation_ref(path) + "/" + "/".join(_pointer(p) for p in [method.lower(), *where])
    return _validator({"$ref": ref}, _opentcs_registry())


def opentcs_statuses(path: str, method: str) -> set[int]:
    """The response statuses openapi.yaml documents for `method path`."""
    file, fragment = _operation_ref(path).removeprefix("file://").split("#", 1)
    node = yaml.safe_load(Path(file).read_text())
    for part in fragment.strip("/").split("/"):
        node = node[part.replace("~1", "/").replace("~0", "~")]
    return {int(s) for s in node[method.lower()]["responses"]}


@cache
def _rmf_registry() -> Registry:
    resources = []
    for folder in RMF_DIRS:
        for f in sorted(folder.glob("*.json")):
            schema = json.loads(f.read_text())
            resources.append((schema["$id"], DRAFT202012.create_resource(schema)))
    return Registry().with_resources(resources)


def rmf_schema(name: str) -> jsonschema.Draft202012Validator:
    """The validator of rmf_api_msgs' (or rmf_fleet_adapter's) schema `name`, e.g. "fleet_state"."""
    for folder in RMF_DIRS:
        if (folder / f"{name}.json").is_file():
            schema = json.loads((folder / f"{name}.json").read_text())
            return _validator(schema, _rmf_registry())
    raise KeyError(name)


def valid(validator: jsonschema.Draft202012Validator, instance) -> None:
    """Raise with every error the spec finds, not only the first."""
    errors = sorted(validator.iter_errors(instance), key=lambda e: list(e.absolute_path))
    assert not errors, "; ".join(f"{list(e.absolute_path)}: {e.message}" for e in errors)
