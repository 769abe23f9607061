"""JSON schemas of our own ``fare.*`` channels, in the shape Foxglove-compatible viewers parse.

A ``fare.<ClassName>`` schema starts as the pydantic model's JSON schema (serialisation
mode) with every ``$ref`` resolved into place (``inline_refs``). Viewers do not run a full
JSON-schema validator on it: Foxglove Studio and Lichtblick turn it into message
definitions with a small parser (``parseJsonSchema`` in their ``mcap-support`` package) and
reject the whole channel when a property has a shape it does not know. ``viewer_rules``
restates that parser's rules (read from Lichtblick 1.28.1; the real-viewer tests in
``tests/viewer/`` run the parser itself), and ``viewer_schema`` rewrites the two pydantic
shapes it rejects without losing what a validator checks:

* an optional field, ``anyOf: [{X}, {"type": "null"}]``, becomes ``X`` (the parser takes a
  field's ``type``; a ``null`` value in a message still decodes, and ``required`` keeps
  saying the field may be absent or not);
* a field the parser cannot describe at all (an array of arrays such as ``path_m``, the
  closed path as ``[x, y]`` pairs, which pydantic writes with ``prefixItems``) moves from
  ``properties`` to ``patternProperties`` (``^path_m$``) in draft-07 form (``items`` with
  ``minItems``/``maxItems``): a validator still checks every pair, the parser skips it, and
  the viewer still shows the field (the message is JSON, decoded whole).
"""

from __future__ import annotations

import copy
import re
from collections.abc import Mapping
from typing import Any

from pydantic import BaseModel

__all__ = [
    "ViewerSchemaError",
    "inline_refs",
    "model_schema",
    "viewer_rules",
    "viewer_schema",
]


class ViewerSchemaError(ValueError):
    """A JSON schema a Foxglove-compatible viewer would reject; the message is the viewer's
    (``Unsupported type ... for <field path>``), prefixed by the schema name."""


def inline_refs(schema: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of a pydantic JSON schema with every local ``$ref`` replaced by its target.

    ``$defs`` is dropped. A recursive model (a ``$ref`` to a definition being expanded)
    cannot be inlined and raises ``ValueError``.
    """
    definitions: dict[str, Any] = dict(schema.get("$defs", {}))

    def expand(node: Any, stack: tuple[str, ...]) -> Any:
        if isinstance(node, dict):
            ref = node.get("$ref")
            if isinstance(ref, str) and ref.startswith("#/$defs/"):
                name = ref.removeprefix("#/$defs/")
                if name in stack:
                    raise ValueError(f"recursive schema {name!r} cannot be inlined")
                target = expand(copy.deepcopy(definitions[name]), (*stack, name))
                siblings = {k: expand(v, stack) for k, v in node.items() if k != "$ref"}
                return {**target, **siblings}
            return {k: expand(v, stack) for k, v in node.items() if k != "$defs"}
        if isinstance(node, list):
            return [expand(item, stack) for item in node]
        return node

    result = expand(dict(schema), ())
    assert isinstance(result, dict)
    return result


def model_schema(model: type[BaseModel], title: str | None = None) -> dict[str, Any]:
    """The ``fare.*`` schema of a pydantic model: inlined, viewer-shaped, ``title`` set."""
    schema = viewer_schema(inline_refs(model.model_json_schema(mode="serialization")))
    if title is not None:
        schema["title"] = title
    return schema


# --- the viewer's rules -------------------------------------------------------------------
def _unsigned(schema: Mapping[str, Any]) -> bool:
    minimum = schema.get("minimum")
    exclusive = schema.get("exclusiveMinimum")
    return (
        isinstance(minimum, int | float) and not isinstance(minimum, bool) and minimum >= 0
    ) or (isinstance(exclusive, int | float) and not isinstance(exclusive, bool) and exclusive >= 0)


def _js(value: Any) -> str:
    """``JSON.stringify`` of a schema ``type`` value as the viewer prints it."""
    if value is None:
        return "undefined"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list):
        return "[" + ",".join(_js(v) for v in value) + "]"
    return str(value)


def _field_problem(name: str, field: Mapping[str, Any], path: list[str]) -> str | None:
    """Why the viewer rejects property ``name`` (``None`` when it takes it); recursive."""
    dotted = ".".join([*path, name])
    one_of = field.get("oneOf")
    if isinstance(one_of, list):
        if all(
            isinstance(alt, Mapping) and isinstance(alt.get("const"), int | float) for alt in one_of
        ):
            return None
        return f"Unsupported type for {dotted}: oneOf alternatives must have number values"
    kind = field.get("type")
    if kind in ("boolean", "number", "integer"):
        return None
    if kind == "string":
        encoding = field.get("contentEncoding")
        if encoding in (None, "base64"):
            return None
        return f"Unsupported contentEncoding {_js(encoding)} in {dotted}"
    if kind == "object":
        return _object_problem(field, [*path, name])
    if kind == "array":
        items = field.get("items")
        if not isinstance(items, Mapping):
            return f"Cannot read properties of undefined (reading 'type') at {dotted}"
        item_kind = items.get("type")
        if item_kind in ("boolean", "number", "integer"):
            return None
        if item_kind == "string":
            if items.get("contentEncoding") is not None:
                encoding = _js(items.get("contentEncoding"))
                return f"Unsupported contentEncoding {encoding} for array item {dotted}"
            return None
        if item_kind == "object":
            return _object_problem(items, [*path, name])
        return f"Unsupported type {_js(item_kind)} for array item {dotted}"
    return f"Unsupported type {_js(kind)} for {dotted}"


def _object_problem(schema: Mapping[str, Any], path: list[str]) -> str | None:
    if schema.get("type") != "object":
        where = ".".join(path) or "<root>"
        return f'Expected "type": "object" for schema {where}, got {_js(schema.get("type"))}'
    properties = schema.get("properties") or {}
    for name, field in properties.items():
        if not isinstance(field, Mapping):
            return f"Cannot read properties of {_js(field)} at {'.'.join([*path, name])}"
        problem = _field_problem(name, field, path)
        if problem is not None:
            return problem
    return None


def viewer_rules(schema: Mapping[str, Any], name: str) -> None:
    """Raise ``ViewerSchemaError`` if the viewers' JSON-schema parser rejects ``schema``.

    The rules (Lichtblick 1.28.1 ``parseJsonSchema``, as Foxglove Studio's): the root and
    every nested object has ``"type": "object"``; every property either has a ``oneOf`` of
    alternatives with numeric ``const`` (an enum) or a ``type`` among boolean, string
    (``contentEncoding`` absent or ``base64``), number, integer, object (same rules
    inside) and array; an array has ``items`` whose ``type`` is boolean, string (no
    ``contentEncoding``), number, integer or object. ``null``, a missing ``type`` (e.g. an
    ``anyOf``) and arrays of arrays are rejected. Only ``properties`` are read.
    """
    problem = _object_problem(schema, [])
    if problem is not None:
        raise ViewerSchemaError(f"{name}: {problem}")


# --- reshaping pydantic schemas -----------------------------------------------------------
_KEEP_ON_UNWRAP = ("title", "description", "default")


def _unwrap_optional(field: dict[str, Any]) -> dict[str, Any]:
    """``anyOf: [X, {"type": "null"}]`` -> ``X`` (with the field's title/description)."""
    alternatives = field.get("anyOf")
    if not isinstance(alternatives, list):
        return field
    concrete = [a for a in alternatives if not (isinstance(a, dict) and a.get("type") == "null")]
    if len(concrete) != 1 or len(concrete) == len(alternatives):
        return field
    merged = dict(concrete[0])
    for key in _KEEP_ON_UNWRAP:
        if key in field and key not in merged:
            merged[key] = field[key]
    return merged


def _draft7(node: Any) -> Any:
    """``prefixItems`` of one repeated type -> ``items`` + min/max items (recursively)."""
    if isinstance(node, list):
        return [_draft7(item) for item in node]
    if not isinstance(node, dict):
        return node
    out = {key: _draft7(value) for key, value in node.items()}
    prefix = out.pop("prefixItems", None)
    if isinstance(prefix, list) and prefix:
        if all(item == prefix[0] for item in prefix):
            out["items"] = prefix[0]
        else:
            out["items"] = {"anyOf": prefix}
        out.setdefault("minItems", len(prefix))
        out.setdefault("maxItems", len(prefix))
    return out


def viewer_schema(schema: Mapping[str, Any]) -> dict[str, Any]:
    """``schema`` reshaped so that ``viewer_rules`` accepts it (see the module docstring);
    nested objects and array items are reshaped too. Pure: returns a new dict."""
    out = copy.deepcopy(dict(schema))
    _reshape_object(out)
    return out


def _reshape_object(schema: dict[str, Any]) -> None:
    properties = schema.get("properties")
    if not isinstance(properties, dict):
        return
    moved: dict[str, Any] = {}
    for name in list(properties):
        field = _unwrap_optional(properties[name])
        if field.get("type") == "object":
            _reshape_object(field)
        elif field.get("type") == "array" and isinstance(field.get("items"), dict):
            items = _unwrap_optional(field["items"])
            if items.get("type") == "object":
                _reshape_object(items)
            field["items"] = items
        properties[name] = field
        if _field_problem(name, field, []) is not None:
            moved[f"^{re.escape(name)}$"] = _draft7(properties.pop(name))
    if moved:
        schema.setdefault("patternProperties", {}).update(moved)
