"""``fare.*`` schemas in the shape Foxglove-compatible viewers parse (``recording/schemas.py``):
the parser's rules reject what the viewer rejected, and every recorded schema passes them."""

from __future__ import annotations

import inspect
import json
import re
from typing import Any

import pytest
from pydantic import BaseModel

from fare_patrol.daemon import protocol
from fare_patrol.daemon.bridges import nav2_records
from fare_patrol.daemon.recording import foxglove
from fare_patrol.daemon.recording.schemas import (
    ViewerSchemaError,
    inline_refs,
    model_schema,
    viewer_rules,
    viewer_schema,
)


def models() -> list[type[BaseModel]]:
    found = [
        obj
        for _, obj in inspect.getmembers(protocol, inspect.isclass)
        if issubclass(obj, BaseModel) and obj is not BaseModel
    ]
    nav2 = [
        obj
        for name, obj in inspect.getmembers(nav2_records, inspect.isclass)
        if issubclass(obj, BaseModel) and name.startswith("Nav2")
    ]
    return [*found, foxglove.MapInfo, *nav2]


def raw(model: type[BaseModel]) -> dict[str, Any]:
    return inline_refs(model.model_json_schema(mode="serialization"))


@pytest.mark.parametrize(
    "model, message",
    [
        (protocol.PlanMessage, 'Unsupported type "array" for array item path_m'),
        (protocol.PatrolStatus, "Unsupported type undefined for last_loop_time_s"),
        (protocol.Cancel, "Unsupported type undefined for goal_id"),
        (protocol.Alert, "Unsupported type undefined for waypoint_index"),
    ],
)
def test_the_rules_reject_what_the_viewer_rejected(model: type[BaseModel], message: str) -> None:
    """The messages Lichtblick showed for the schemas as pydantic writes them (issue 13)."""
    with pytest.raises(ViewerSchemaError, match=re.escape(message)):
        viewer_rules(raw(model), f"fare.{model.__name__}")


def test_the_rules_reject_arrays_without_items_and_accept_enums() -> None:
    entity = {"type": "object", "properties": {"cubes": {"type": "array"}}}
    with pytest.raises(ViewerSchemaError, match=r"reading 'type'"):
        viewer_rules(
            {"type": "object", "properties": {"entities": {"type": "array", "items": entity}}}, "x"
        )
    level = {"oneOf": [{"title": "INFO", "const": 2}, {"title": "WARN", "const": 3}]}
    viewer_rules({"type": "object", "properties": {"level": level}}, "x")
    with pytest.raises(ViewerSchemaError, match="oneOf alternatives must have number values"):
        viewer_rules({"type": "object", "properties": {"k": {"oneOf": [{"const": "a"}]}}}, "x")
    with pytest.raises(ViewerSchemaError, match='Unsupported contentEncoding "hex"'):
        viewer_rules(
            {"type": "object", "properties": {"d": {"type": "string", "contentEncoding": "hex"}}},
            "x",
        )


@pytest.mark.parametrize("model", models(), ids=lambda m: m.__name__)
def test_every_recorded_schema_passes_and_keeps_its_fields(model: type[BaseModel]) -> None:
    schema = model_schema(model, f"fare.{model.__name__}")
    viewer_rules(schema, schema["title"])
    kept = set(schema["properties"]) | {p.strip("^$") for p in schema.get("patternProperties", {})}
    assert kept == set(raw(model)["properties"])  # nothing dropped, only moved
    assert "prefixItems" not in json.dumps(schema) and '"null"' not in json.dumps(schema)


def test_path_pairs_stay_described_for_validators() -> None:
    schema = model_schema(protocol.PlanMessage)
    pairs = schema["patternProperties"]["^path_m$"]
    assert pairs["items"] == {
        "type": "array",
        "items": {"type": "number"},
        "minItems": 2,
        "maxItems": 2,
    }
    assert schema["required"] == raw(protocol.PlanMessage)["required"]


def test_optional_fields_keep_their_type_and_title() -> None:
    schema = model_schema(protocol.PatrolStatus)
    field = schema["properties"]["last_loop_time_s"]
    assert field["type"] == "number" and field["minimum"] == 0.0 and field["title"]
    assert viewer_schema(schema) == schema  # idempotent
