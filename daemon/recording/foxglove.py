"""Foxglove JSON schemas and message builders for the MCAP recorder.

The MCAP files use ``message_encoding = "json"`` and ``schema encoding = "jsonschema"``.
Channels that Foxglove should draw without setup carry a schema *named* after the
Foxglove type (``foxglove.Grid``, ``foxglove.PoseInFrame``, ...) and follow the JSON
conventions of Foxglove's published JSON schemas: a time is ``{"sec", "nsec"}``, bytes are
base64 strings, enums are integers. The schemas here are written out by hand, fully
inlined (no ``$ref``), with the fields we fill in.

Our own messages get the schema ``fare.<ClassName>``: the pydantic model's JSON schema
with every ``$ref`` resolved into place (``inline_refs``).

Map frame conventions: ``OccupancyGrid`` row 0 is the *top* of the image, while
``foxglove.Grid`` row 0 is at its ``pose`` (the map origin, i.e. the *bottom*), so the rows
are flipped when building a Grid. Grid cells are 5 bytes: ``red, green, blue, alpha``
(uint8, the colours Foxglove shows by default) and ``occupancy`` (int8: 0 free,
100 occupied, -1 unknown, as in nav_msgs). ``grid_from_message`` inverts ``grid_message``.
"""

from __future__ import annotations

import base64
import copy
import itertools
import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict

from fare_patrol.daemon.protocol import Finite, NonNegative
from fare_patrol.planner.grid import OccupancyGrid, Pose

MAP_FRAME = "map"
ROBOT_FRAME = "base_link"

# Log.level (foxglove.Log.Level)
LOG_LEVELS: dict[str, int] = {
    "unknown": 0,
    "debug": 1,
    "info": 2,
    "warning": 3,
    "warn": 3,
    "error": 4,
    "fatal": 5,
    "critical": 5,
}
# PackedElementField.type (foxglove.NumericType)
UINT8 = 1
INT8 = 2
# SceneEntityDeletion.type
DELETE_ALL = 1
# LinePrimitive.type
LINE_STRIP = 0
LINE_LOOP = 1

GRID_CELL_STRIDE = 5
GRID_FIELDS: tuple[tuple[str, int, int], ...] = (
    ("red", 0, UINT8),
    ("green", 1, UINT8),
    ("blue", 2, UINT8),
    ("alpha", 3, UINT8),
    ("occupancy", 4, INT8),
)


# --- JSON schema pieces (plain dicts; json.dumps writes each use out in full) -----------
def _number(description: str = "") -> dict[str, Any]:
    return {"type": "number", "description": description} if description else {"type": "number"}


def _object(title: str, properties: dict[str, Any], **extra: Any) -> dict[str, Any]:
    """An object schema; like Foxglove's own schemas every field is required."""
    schema: dict[str, Any] = {
        "title": title,
        "type": "object",
        "properties": properties,
        "required": list(properties),
    }
    schema.update(extra)
    return schema


TIME_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
    "required": ["sec", "nsec"],
}
DURATION_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "duration",
    "properties": {
        "sec": {"type": "integer"},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
    "required": ["sec", "nsec"],
}
VECTOR3_SCHEMA = _object("foxglove.Vector3", {k: _number() for k in ("x", "y", "z")})
VECTOR2_SCHEMA = _object("foxglove.Vector2", {k: _number() for k in ("x", "y")})
POINT3_SCHEMA = _object("foxglove.Point3", {k: _number() for k in ("x", "y", "z")})
QUATERNION_SCHEMA = _object("foxglove.Quaternion", {k: _number() for k in ("x", "y", "z", "w")})
POSE_SCHEMA = _object(
    "foxglove.Pose", {"position": VECTOR3_SCHEMA, "orientation": QUATERNION_SCHEMA}
)
COLOR_SCHEMA = _object("foxglove.Color", {k: _number() for k in ("r", "g", "b", "a")})

POSE_IN_FRAME_SCHEMA = _object(
    "foxglove.PoseInFrame",
    {"timestamp": TIME_SCHEMA, "frame_id": {"type": "string"}, "pose": POSE_SCHEMA},
    description="A timestamped pose for an object or reference frame in 3D space",
)
POSES_IN_FRAME_SCHEMA = _object(
    "foxglove.PosesInFrame",
    {
        "timestamp": TIME_SCHEMA,
        "frame_id": {"type": "string"},
        "poses": {"type": "array", "items": POSE_SCHEMA},
    },
    description="An array of timestamped poses for an object or reference frame in 3D space",
)
FRAME_TRANSFORM_SCHEMA = _object(
    "foxglove.FrameTransform",
    {
        "timestamp": TIME_SCHEMA,
        "parent_frame_id": {"type": "string"},
        "child_frame_id": {"type": "string"},
        "translation": VECTOR3_SCHEMA,
        "rotation": QUATERNION_SCHEMA,
    },
    description="A transform between two reference frames in 3D space",
)
LOG_SCHEMA = _object(
    "foxglove.Log",
    {
        "timestamp": TIME_SCHEMA,
        "level": {
            "title": "foxglove.LogLevel",
            "oneOf": [
                {"title": name, "const": value}
                for name, value in (
                    ("UNKNOWN", 0),
                    ("DEBUG", 1),
                    ("INFO", 2),
                    ("WARNING", 3),
                    ("ERROR", 4),
                    ("FATAL", 5),
                )
            ],
        },
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0},
    },
    description="A log message",
)
PACKED_ELEMENT_FIELD_SCHEMA = _object(
    "foxglove.PackedElementField",
    {
        "name": {"type": "string"},
        "offset": {"type": "integer", "minimum": 0},
        "type": {
            "title": "foxglove.NumericType",
            "oneOf": [
                {"title": name, "const": value}
                for value, name in enumerate(
                    (
                        "UNKNOWN",
                        "UINT8",
                        "INT8",
                        "UINT16",
                        "INT16",
                        "UINT32",
                        "INT32",
                        "FLOAT32",
                        "FLOAT64",
                    )
                )
            ],
        },
    },
)
GRID_SCHEMA = _object(
    "foxglove.Grid",
    {
        "timestamp": TIME_SCHEMA,
        "frame_id": {"type": "string"},
        "pose": POSE_SCHEMA,
        "column_count": {"type": "integer", "minimum": 0},
        "cell_size": VECTOR2_SCHEMA,
        "row_stride": {"type": "integer", "minimum": 0},
        "cell_stride": {"type": "integer", "minimum": 0},
        "fields": {"type": "array", "items": PACKED_ELEMENT_FIELD_SCHEMA},
        "data": {"type": "string", "contentEncoding": "base64"},
    },
    description="A 2D grid of data",
)
_ARROW_SCHEMA = _object(
    "foxglove.ArrowPrimitive",
    {
        "pose": POSE_SCHEMA,
        "shaft_length": _number(),
        "shaft_diameter": _number(),
        "head_length": _number(),
        "head_diameter": _number(),
        "color": COLOR_SCHEMA,
    },
)
_SPHERE_SCHEMA = _object(
    "foxglove.SpherePrimitive", {"pose": POSE_SCHEMA, "size": VECTOR3_SCHEMA, "color": COLOR_SCHEMA}
)
_LINE_SCHEMA = _object(
    "foxglove.LinePrimitive",
    {
        "type": {
            "title": "foxglove.LinePrimitiveLineType",
            "oneOf": [
                {"title": "LINE_STRIP", "const": 0},
                {"title": "LINE_LOOP", "const": 1},
                {"title": "LINE_LIST", "const": 2},
            ],
        },
        "pose": POSE_SCHEMA,
        "thickness": _number(),
        "scale_invariant": {"type": "boolean"},
        "points": {"type": "array", "items": POINT3_SCHEMA},
        "color": COLOR_SCHEMA,
        "colors": {"type": "array", "items": COLOR_SCHEMA},
        "indices": {"type": "array", "items": {"type": "integer", "minimum": 0}},
    },
)
_TRIANGLES_SCHEMA = _object(
    "foxglove.TriangleListPrimitive",
    {
        "pose": POSE_SCHEMA,
        "points": {"type": "array", "items": POINT3_SCHEMA},
        "color": COLOR_SCHEMA,
        "colors": {"type": "array", "items": COLOR_SCHEMA},
        "indices": {"type": "array", "items": {"type": "integer", "minimum": 0}},
    },
)
_TEXT_SCHEMA = _object(
    "foxglove.TextPrimitive",
    {
        "pose": POSE_SCHEMA,
        "billboard": {"type": "boolean"},
        "font_size": _number(),
        "scale_invariant": {"type": "boolean"},
        "color": COLOR_SCHEMA,
        "text": {"type": "string"},
    },
)
_KEY_VALUE_SCHEMA = _object(
    "foxglove.KeyValuePair", {"key": {"type": "string"}, "value": {"type": "string"}}
)
SCENE_UPDATE_SCHEMA = _object(
    "foxglove.SceneUpdate",
    {
        "deletions": {
            "type": "array",
            "items": _object(
                "foxglove.SceneEntityDeletion",
                {
                    "timestamp": TIME_SCHEMA,
                    "type": {
                        "title": "foxglove.SceneEntityDeletionType",
                        "oneOf": [
                            {"title": "MATCHING_ID", "const": 0},
                            {"title": "ALL", "const": 1},
                        ],
                    },
                    "id": {"type": "string"},
                },
            ),
        },
        "entities": {
            "type": "array",
            "items": _object(
                "foxglove.SceneEntity",
                {
                    "timestamp": TIME_SCHEMA,
                    "frame_id": {"type": "string"},
                    "id": {"type": "string"},
                    "lifetime": DURATION_SCHEMA,
                    "frame_locked": {"type": "boolean"},
                    "metadata": {"type": "array", "items": _KEY_VALUE_SCHEMA},
                    "arrows": {"type": "array", "items": _ARROW_SCHEMA},
                    "cubes": {"type": "array"},
                    "spheres": {"type": "array", "items": _SPHERE_SCHEMA},
                    "cylinders": {"type": "array"},
                    "lines": {"type": "array", "items": _LINE_SCHEMA},
                    "triangles": {"type": "array", "items": _TRIANGLES_SCHEMA},
                    "texts": {"type": "array", "items": _TEXT_SCHEMA},
                    "models": {"type": "array"},
                },
            ),
        },
    },
    description="An update to the entities displayed in a 3D scene",
)

FOXGLOVE_SCHEMAS: dict[str, dict[str, Any]] = {
    schema["title"]: schema
    for schema in (
        GRID_SCHEMA,
        POSE_IN_FRAME_SCHEMA,
        POSES_IN_FRAME_SCHEMA,
        SCENE_UPDATE_SCHEMA,
        LOG_SCHEMA,
        FRAME_TRANSFORM_SCHEMA,
    )
}
"""Schema name -> JSON schema of every Foxglove type the recorder writes."""


# --- our own messages: pydantic schema with $ref resolved -------------------------------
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


def model_schema(model: type[BaseModel]) -> dict[str, Any]:
    """The inlined JSON schema of a pydantic model (``fare.<ClassName>`` channels)."""
    return inline_refs(model.model_json_schema(mode="serialization"))


class MapInfo(BaseModel):
    """Where the recorded ``/map`` came from and its geometry (the ``/map/info`` topic)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    stamp_s: NonNegative
    source: str
    sha256: str
    rows: int
    cols: int
    resolution_m: float
    origin_x_m: Finite
    origin_y_m: Finite
    origin_yaw_rad: Finite


# --- builders --------------------------------------------------------------------------
def time_of(ns: int) -> dict[str, int]:
    """A Foxglove time from integer nanoseconds (negative is clamped to 0)."""
    ns = max(0, int(ns))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def quaternion_of_yaw(yaw_rad: float) -> dict[str, float]:
    half = 0.5 * yaw_rad
    return {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)}


def pose_of(x_m: float, y_m: float, yaw_rad: float, z_m: float = 0.0) -> dict[str, Any]:
    return {
        "position": {"x": x_m, "y": y_m, "z": z_m},
        "orientation": quaternion_of_yaw(yaw_rad),
    }


def _color(r: float, g: float, b: float, a: float) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


def pose_in_frame(x_m: float, y_m: float, yaw_rad: float, timestamp_ns: int) -> dict[str, Any]:
    return {
        "timestamp": time_of(timestamp_ns),
        "frame_id": MAP_FRAME,
        "pose": pose_of(x_m, y_m, yaw_rad),
    }


def frame_transform(x_m: float, y_m: float, yaw_rad: float, timestamp_ns: int) -> dict[str, Any]:
    """``map -> base_link`` at the robot pose."""
    return {
        "timestamp": time_of(timestamp_ns),
        "parent_frame_id": MAP_FRAME,
        "child_frame_id": ROBOT_FRAME,
        "translation": {"x": x_m, "y": y_m, "z": 0.0},
        "rotation": quaternion_of_yaw(yaw_rad),
    }


def log_message(level: str, message: str, name: str, timestamp_ns: int) -> dict[str, Any]:
    """A ``foxglove.Log``; an unknown level name maps to UNKNOWN (0)."""
    return {
        "timestamp": time_of(timestamp_ns),
        "level": LOG_LEVELS.get(level.lower(), 0),
        "message": message,
        "name": name,
        "file": "",
        "line": 0,
    }


def _occupancy_rgba_table() -> NDArray[np.uint8]:
    """RGBA per occupancy byte (int8 viewed as uint8): free light, occupied dark, unknown faint."""
    table = np.zeros((256, 4), dtype=np.uint8)
    for value in range(256):
        signed = value - 256 if value > 127 else value
        if signed < 0:
            table[value] = (128, 128, 128, 64)  # unknown: faint grey
        elif signed == 0:
            table[value] = (235, 235, 235, 255)  # free
        else:
            level = round(200 - 180 * min(signed, 100) / 100)  # 1..100: greyer to dark
            table[value] = (level, level, level, 255)
    return table


_RGBA_TABLE = _occupancy_rgba_table()
_CELL_TABLE = np.concatenate([_RGBA_TABLE, np.arange(256, dtype=np.uint8)[:, None]], axis=1)


def grid_message(grid: OccupancyGrid, timestamp_ns: int) -> dict[str, Any]:
    """A ``foxglove.Grid`` of ``grid`` in the map frame (rows flipped: row 0 at the origin)."""
    occupancy = np.ascontiguousarray(grid.occupancy[::-1]).view(np.uint8)
    cells = np.take(_CELL_TABLE, occupancy, axis=0)  # (rows, cols, 5): RGBA + occupancy
    origin = grid.origin
    return {
        "timestamp": time_of(timestamp_ns),
        "frame_id": MAP_FRAME,
        "pose": pose_of(origin.x_m, origin.y_m, origin.yaw_rad),
        "column_count": grid.cols,
        "cell_size": {"x": grid.resolution_m, "y": grid.resolution_m},
        "row_stride": grid.cols * GRID_CELL_STRIDE,
        "cell_stride": GRID_CELL_STRIDE,
        "fields": [{"name": n, "offset": o, "type": t} for n, o, t in GRID_FIELDS],
        "data": base64.b64encode(cells.tobytes()).decode("ascii"),
    }


def grid_json(grid: OccupancyGrid, timestamp_ns: int) -> bytes:
    """``grid_message`` serialised as compact JSON, fast for big maps.

    The base64 payload needs no JSON escaping, so it is spliced in rather than passed
    through ``json.dumps`` (which is slow on a string of tens of megabytes).
    """
    message = grid_message(grid, timestamp_ns)
    data = message.pop("data")
    head = json.dumps(message, separators=(",", ":"), allow_nan=False)
    return f'{head[:-1]},"data":"{data}"}}'.encode("ascii")


def grid_from_message(message: Mapping[str, Any], *, source: str = "<mcap>") -> OccupancyGrid:
    """The ``OccupancyGrid`` recorded by ``grid_message`` (inverse; rows flipped back).

    Reads the ``occupancy`` field; raises ``ValueError`` naming what is wrong if the
    message is not a grid written by this module.
    """
    fields = {f.get("name"): f for f in message.get("fields", [])}
    if "occupancy" not in fields:
        raise ValueError("foxglove.Grid has no 'occupancy' field")
    cols = int(message["column_count"])
    row_stride = int(message["row_stride"])
    cell_stride = int(message["cell_stride"])
    offset = int(fields["occupancy"]["offset"])
    raw = np.frombuffer(base64.b64decode(message["data"]), dtype=np.uint8)
    if cols <= 0 or row_stride <= 0 or raw.size % row_stride:
        raise ValueError("foxglove.Grid data size does not match row_stride/column_count")
    rows = raw.size // row_stride
    cells = raw.reshape(rows, row_stride)[:, offset : offset + cols * cell_stride : cell_stride]
    if cells.shape[1] != cols:
        raise ValueError("foxglove.Grid row_stride too small for column_count x cell_stride")
    size = message["cell_size"]
    position = message["pose"]["position"]
    q = message["pose"]["orientation"]
    yaw_rad = 2.0 * math.atan2(float(q["z"]), float(q["w"]))
    return OccupancyGrid(
        cells[::-1].view(np.int8).copy(),
        float(size["x"]),
        Pose(float(position["x"]), float(position["y"]), yaw_rad),
        source=source,
    )


def path_message(path_m: NDArray[np.float64], timestamp_ns: int) -> dict[str, Any]:
    """``foxglove.PosesInFrame`` of the plan's path; each pose faces the next point."""
    points = np.asarray(path_m, dtype=np.float64).reshape(-1, 2)
    poses = []
    for k in range(len(points)):
        nxt = points[min(k + 1, len(points) - 1)]
        prv = points[max(k - 1, 0)]
        delta = nxt - points[k] if k + 1 < len(points) else points[k] - prv
        yaw = math.atan2(delta[1], delta[0]) if np.any(delta) else 0.0
        poses.append(pose_of(float(points[k, 0]), float(points[k, 1]), yaw, 0.02))
    return {"timestamp": time_of(timestamp_ns), "frame_id": MAP_FRAME, "poses": poses}


def fov_wedge_points(
    x_m: float, y_m: float, yaw_rad: float, fov_rad: float, range_m: float, step_rad: float
) -> list[tuple[float, float]]:
    """The arc of a sensor sector, from ``yaw - fov/2`` to ``yaw + fov/2`` (inclusive)."""
    fov_rad = min(max(fov_rad, 1e-3), 2.0 * math.pi)
    segments = max(2, math.ceil(fov_rad / step_rad))
    angles = yaw_rad - fov_rad / 2.0 + fov_rad * np.arange(segments + 1) / segments
    return [(x_m + range_m * math.cos(a), y_m + range_m * math.sin(a)) for a in angles.tolist()]


def _point(x_m: float, y_m: float, z_m: float) -> dict[str, float]:
    return {"x": x_m, "y": y_m, "z": z_m}


def plan_scene(
    waypoints: Sequence[tuple[float, float, float]],
    path_m: NDArray[np.float64],
    fov_rad: float,
    range_m: float,
    timestamp_ns: int,
    *,
    wedge_step_rad: float = math.radians(7.5),
) -> dict[str, Any]:
    """``foxglove.SceneUpdate`` of a plan: deletes all earlier entities, then one entity per
    waypoint (``waypoint/<i>``: arrow, sphere, index label, FoV wedge fill and outline) and
    a ``path`` entity (the closed loop as a line strip)."""
    stamp = time_of(timestamp_ns)
    identity = pose_of(0.0, 0.0, 0.0)
    entities: list[dict[str, Any]] = []
    for index, (x_m, y_m, yaw_rad) in enumerate(waypoints):
        arc = fov_wedge_points(x_m, y_m, yaw_rad, fov_rad, range_m, wedge_step_rad)
        centre = _point(x_m, y_m, 0.01)
        fan: list[dict[str, float]] = []
        for (ax, ay), (bx, by) in itertools.pairwise(arc):
            fan += [centre, _point(ax, ay, 0.01), _point(bx, by, 0.01)]
        outline = [centre, *(_point(px, py, 0.015) for px, py in arc)]
        entities.append(
            {
                "timestamp": stamp,
                "frame_id": MAP_FRAME,
                "id": f"waypoint/{index}",
                "lifetime": {"sec": 0, "nsec": 0},
                "frame_locked": False,
                "metadata": [
                    {"key": "index", "value": str(index)},
                    {"key": "yaw_deg", "value": f"{math.degrees(yaw_rad):.1f}"},
                ],
                "arrows": [
                    {
                        "pose": pose_of(x_m, y_m, yaw_rad, 0.05),
                        "shaft_length": 0.35,
                        "shaft_diameter": 0.06,
                        "head_length": 0.15,
                        "head_diameter": 0.15,
                        "color": _color(1.0, 0.55, 0.0, 1.0),
                    }
                ],
                "cubes": [],
                "spheres": [
                    {
                        "pose": pose_of(x_m, y_m, 0.0, 0.05),
                        "size": {"x": 0.15, "y": 0.15, "z": 0.15},
                        "color": _color(1.0, 0.55, 0.0, 1.0),
                    }
                ],
                "cylinders": [],
                "lines": [
                    {
                        "type": LINE_LOOP,
                        "pose": identity,
                        "thickness": 2.0,
                        "scale_invariant": True,
                        "points": outline,
                        "color": _color(0.2, 0.6, 1.0, 0.9),
                        "colors": [],
                        "indices": [],
                    }
                ],
                "triangles": [
                    {
                        "pose": identity,
                        "points": fan,
                        "color": _color(0.2, 0.6, 1.0, 0.18),
                        "colors": [],
                        "indices": [],
                    }
                ],
                "texts": [
                    {
                        "pose": pose_of(x_m, y_m, 0.0, 0.3),
                        "billboard": True,
                        "font_size": 14.0,
                        "scale_invariant": True,
                        "color": _color(1.0, 1.0, 1.0, 1.0),
                        "text": str(index),
                    }
                ],
                "models": [],
            }
        )
    points = np.asarray(path_m, dtype=np.float64).reshape(-1, 2)
    entities.append(
        {
            "timestamp": stamp,
            "frame_id": MAP_FRAME,
            "id": "path",
            "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": False,
            "metadata": [],
            "arrows": [],
            "cubes": [],
            "spheres": [],
            "cylinders": [],
            "lines": [
                {
                    "type": LINE_STRIP,
                    "pose": identity,
                    "thickness": 3.0,
                    "scale_invariant": True,
                    "points": [_point(float(x), float(y), 0.02) for x, y in points.tolist()],
                    "color": _color(0.1, 0.9, 0.3, 1.0),
                    "colors": [],
                    "indices": [],
                }
            ],
            "triangles": [],
            "texts": [],
            "models": [],
        }
    )
    return {
        "deletions": [{"timestamp": stamp, "type": DELETE_ALL, "id": ""}],
        "entities": entities,
    }
