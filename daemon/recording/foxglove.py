"""Foxglove messages for the recorder and the live view: official schemas, our builders.

Every ``foxglove.*`` channel is **protobuf** with the official Foxglove schema
(``foxglove-schemas-protobuf``, compiled from the foxglove-sdk repository's ``.proto``
files): the channel's schema is the ``FileDescriptorSet`` of the message
(``schema_data``), named after the Foxglove type (``foxglove.Grid``), as Foxglove Studio,
Lichtblick and the foxglove-sdk write them. The builders here return the protobuf message;
``encode(message)`` gives its bytes. Chosen over JSON with the official JSON schemas after
measuring both (docs/mcap.md, "Size and speed"): a pose is 127 bytes instead of 407 and
costs a third of the CPU, and the same schema bytes serve the recorder and the live view.

``to_json_dict(message)`` is the inverse used by readers (``logread.LogRecord.json()``): the
message as a dict in the conventions of Foxglove's published JSON schemas (a time is
``{"sec", "nsec"}``, bytes are base64 strings, enums are integers, every field present), so
code that reads ``/map`` or ``/robot/pose`` is the same for JSON and protobuf logs.

Map frame conventions: ``OccupancyGrid`` row 0 is the *top* of the image, while
``foxglove.Grid`` row 0 is at its ``pose`` (the map origin, i.e. the *bottom*), so the rows
are flipped when building a Grid. Grid cells are 5 bytes: ``red, green, blue, alpha``
(uint8) and ``occupancy`` (int8: 0 free, 100 occupied, -1 unknown, as in nav_msgs).
``grid_from_message`` inverts ``grid_message``.
"""

from __future__ import annotations

import base64
import functools
import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, Protocol

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.Grid_pb2 import Grid
from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.Pose_pb2 import Pose as PbPose
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf import descriptor_pb2
from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.message import DecodeError, Message
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict

from fare_patrol.daemon.protocol import Finite, NonNegative
from fare_patrol.planner.grid import OccupancyGrid, Pose

MAP_FRAME = "map"
ROBOT_FRAME = "base_link"
ENCODING = "protobuf"
"""Message and schema encoding of every ``foxglove.*`` channel."""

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
HEAT_FIELDS: tuple[tuple[str, int, int], ...] = (
    ("red", 0, UINT8),
    ("green", 1, UINT8),
    ("blue", 2, UINT8),
    ("alpha", 3, UINT8),
    ("idleness_pct", 4, UINT8),
)
HEAT_MAX_SIDE = 200
"""The idleness heat map has at most this many cells a side (blocks of map cells)."""

MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.DESCRIPTOR.full_name: cls
    for cls in (Grid, PoseInFrame, PosesInFrame, SceneUpdate, Log, FrameTransform)
}
"""Schema name -> protobuf class of every Foxglove type the recorder writes."""


# --- schemas, encoding, decoding ------------------------------------------------------------
@functools.cache
def schema_data(name: str) -> bytes:
    """The ``FileDescriptorSet`` (serialised) of Foxglove type ``name``: its ``.proto`` file
    and every file it imports, dependencies first (what an MCAP protobuf schema holds)."""
    cls = MESSAGE_TYPES.get(name)
    if cls is None:
        raise KeyError(f"no Foxglove type {name!r}")
    files = descriptor_pb2.FileDescriptorSet()
    seen: set[str] = set()

    def add(file: Any) -> None:  # a FileDescriptor (the python or the upb class)
        if file.name in seen:
            return
        seen.add(file.name)
        for dependency in file.dependencies:
            add(dependency)
        file.CopyToProto(files.file.add())

    add(cls.DESCRIPTOR.file)
    return bytes(files.SerializeToString())


def encode(message: Message) -> bytes:
    return bytes(message.SerializeToString())


def decode(schema_name: str, data: bytes) -> Message:
    """The protobuf message of a ``foxglove.*`` record; ``ValueError`` when it does not parse."""
    cls = MESSAGE_TYPES.get(schema_name)
    if cls is None:
        raise ValueError(f"no Foxglove type {schema_name!r}")
    message = cls()
    try:
        message.ParseFromString(data)
    except DecodeError as error:
        raise ValueError(f"{schema_name} does not parse: {error}") from None
    return message


_TIME_TYPES = frozenset({"google.protobuf.Timestamp", "google.protobuf.Duration"})


def _value_to_json(field: Any, value: Any) -> Any:  # field: a FieldDescriptor
    if field.type == FieldDescriptor.TYPE_MESSAGE:
        return to_json_dict(value)
    if field.type == FieldDescriptor.TYPE_BYTES:
        return base64.b64encode(value).decode("ascii")
    if field.type == FieldDescriptor.TYPE_ENUM:
        return int(value)
    return value


def to_json_dict(message: Message) -> dict[str, Any]:
    """``message`` as Foxglove's JSON schemas spell it: every field present, a time or
    duration ``{"sec", "nsec"}``, bytes base64, enums integers, repeated fields lists."""
    descriptor = message.DESCRIPTOR
    if descriptor.full_name in _TIME_TYPES:
        return {"sec": int(message.seconds), "nsec": int(message.nanos)}  # type: ignore[attr-defined]
    out: dict[str, Any] = {}
    for field in descriptor.fields:
        value = getattr(message, field.name)
        if field.is_repeated:
            out[field.name] = [_value_to_json(field, item) for item in value]
        else:
            out[field.name] = _value_to_json(field, value)
    return out


# --- our own records -------------------------------------------------------------------------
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


class CellIdleness(Protocol):
    """What the idleness heat map is drawn from (``revisit.RevisitMonitor.cell_idleness``):
    per map cell (flat, row-major as ``OccupancyGrid``) the last time it was seen, whether
    the plan covers it and whether it was seen since the monitor started."""

    @property
    def grid(self) -> OccupancyGrid: ...

    @property
    def now_s(self) -> float: ...

    @property
    def deadline_s(self) -> float: ...

    @property
    def last_seen_s(self) -> NDArray[np.float64]: ...

    @property
    def in_plan(self) -> NDArray[np.bool_]: ...

    @property
    def ever_seen(self) -> NDArray[np.bool_]: ...


# --- small builders --------------------------------------------------------------------------
def _stamp(message: Any, ns: int) -> None:
    ns = max(0, int(ns))
    message.seconds, message.nanos = divmod(ns, 1_000_000_000)


def _set_pose(pose: PbPose, x_m: float, y_m: float, yaw_rad: float, z_m: float = 0.0) -> None:
    pose.position.x, pose.position.y, pose.position.z = x_m, y_m, z_m
    half = 0.5 * yaw_rad
    pose.orientation.z, pose.orientation.w = math.sin(half), math.cos(half)


def _color(r: float, g: float, b: float, a: float) -> Color:
    return Color(r=r, g=g, b=b, a=a)


def _point(x_m: float, y_m: float, z_m: float) -> Point3:
    return Point3(x=x_m, y=y_m, z=z_m)


def quaternion_of_yaw(yaw_rad: float) -> dict[str, float]:
    half = 0.5 * yaw_rad
    return {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)}


def pose_in_frame(x_m: float, y_m: float, yaw_rad: float, timestamp_ns: int) -> PoseInFrame:
    message = PoseInFrame(frame_id=MAP_FRAME)
    _stamp(message.timestamp, timestamp_ns)
    _set_pose(message.pose, x_m, y_m, yaw_rad)
    return message


def frame_transform(
    x_m: float, y_m: float, yaw_rad: float, timestamp_ns: int, child_frame_id: str = ROBOT_FRAME
) -> FrameTransform:
    """``map -> base_link`` (or ``child_frame_id``) at the robot pose."""
    message = FrameTransform(parent_frame_id=MAP_FRAME, child_frame_id=child_frame_id)
    _stamp(message.timestamp, timestamp_ns)
    message.translation.x, message.translation.y = x_m, y_m
    half = 0.5 * yaw_rad
    message.rotation.z, message.rotation.w = math.sin(half), math.cos(half)
    return message


def log_message(level: str, message: str, name: str, timestamp_ns: int) -> Log:
    """A ``foxglove.Log``; an unknown level name maps to UNKNOWN (0)."""
    log = Log(level=LOG_LEVELS.get(level.lower(), 0), message=message, name=name)  # type: ignore[arg-type]
    _stamp(log.timestamp, timestamp_ns)
    return log


# --- grids -----------------------------------------------------------------------------------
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


def _grid(
    origin: Pose,
    cell_m: float,
    cells: NDArray[np.uint8],
    fields: Iterable[tuple[str, int, int]],
    timestamp_ns: int,
    z_m: float = 0.0,
) -> Grid:
    """A ``foxglove.Grid`` of ``cells`` (rows, cols, stride) with row 0 at ``origin``."""
    _rows, cols, stride = cells.shape
    message = Grid(
        frame_id=MAP_FRAME,
        column_count=cols,
        row_stride=cols * stride,
        cell_stride=stride,
        data=np.ascontiguousarray(cells).tobytes(),
    )
    _stamp(message.timestamp, timestamp_ns)
    _set_pose(message.pose, origin.x_m, origin.y_m, origin.yaw_rad, z_m)
    message.cell_size.x = message.cell_size.y = cell_m
    for name, offset, kind in fields:
        message.fields.add(name=name, offset=offset, type=kind)  # type: ignore[arg-type]
    return message


def grid_message(grid: OccupancyGrid, timestamp_ns: int) -> Grid:
    """A ``foxglove.Grid`` of ``grid`` in the map frame (rows flipped: row 0 at the origin)."""
    occupancy = np.ascontiguousarray(grid.occupancy[::-1]).view(np.uint8)
    cells = np.take(_CELL_TABLE, occupancy, axis=0)  # (rows, cols, 5): RGBA + occupancy
    return _grid(grid.origin, grid.resolution_m, cells, GRID_FIELDS, timestamp_ns)


def grid_from_message(message: Mapping[str, Any], *, source: str = "<mcap>") -> OccupancyGrid:
    """The ``OccupancyGrid`` recorded by ``grid_message`` (inverse; rows flipped back), from
    the JSON form (``to_json_dict`` of the protobuf message, or a JSON-encoded log).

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


# idleness as a share of the deadline -> colour: green (just seen), yellow, red (at the
# deadline), purple (overdue); translucent so the map shows through
_HEAT_STOPS = np.array(
    [
        (0.0, 40, 180, 80),
        (0.5, 240, 220, 40),
        (1.0, 220, 40, 30),
        (1.5, 150, 30, 170),
    ],
    dtype=np.float64,
)
HEAT_ALPHA = 150
NEVER_SEEN_RGBA = (70, 90, 220, 110)
"""Cells the plan covers that were not seen since the monitor started (the seen area is
everything else coloured)."""


def heat_colours(ratio: NDArray[np.float64]) -> NDArray[np.uint8]:
    """RGB (uint8, ``(..., 3)``) of idleness / deadline ratios (clipped to the stops)."""
    stops = _HEAT_STOPS
    r = np.clip(ratio, stops[0, 0], stops[-1, 0])
    channels = [np.interp(r, stops[:, 0], stops[:, k]) for k in (1, 2, 3)]
    return np.stack(channels, axis=-1).round().astype(np.uint8)


def heat_block(grid: OccupancyGrid, max_side: int = HEAT_MAX_SIDE) -> int:
    """Map cells per heat-map cell side: the smallest block keeping both sides <= max_side."""
    return max(1, math.ceil(max(grid.rows, grid.cols) / max_side))


def idleness_grid(cells: CellIdleness, timestamp_ns: int, max_side: int = HEAT_MAX_SIDE) -> Grid:
    """The idleness heat map: per block of map cells (``heat_block``) the worst time since
    seen of its plan cells, coloured by share of the deadline (``heat_colours``), in a
    ``foxglove.Grid`` over the map (z = 5 mm). Fields: RGBA and ``idleness_pct`` (idleness
    in % of the deadline, 255 = 255 % or more). Blocks without plan cells are transparent;
    blocks whose plan cells were never seen since the start are ``NEVER_SEEN_RGBA``."""
    grid = cells.grid
    rows, cols = grid.rows, grid.cols
    block = heat_block(grid, max_side)
    out_rows, out_cols = math.ceil(rows / block), math.ceil(cols / block)
    pad = ((0, out_rows * block - rows), (0, out_cols * block - cols))

    def blocks(values: NDArray[Any], fill: Any) -> NDArray[Any]:
        # bottom-up (Grid row 0 at the origin), padded at the top and right, in blocks
        bottom_up = values.reshape(rows, cols)[::-1]
        padded = np.pad(bottom_up, pad, constant_values=fill)
        return padded.reshape(out_rows, block, out_cols, block)

    idle = np.where(cells.in_plan, np.maximum(cells.now_s - cells.last_seen_s, 0.0), -1.0)
    worst = blocks(idle, -1.0).max(axis=(1, 3))
    any_plan = blocks(cells.in_plan, False).any(axis=(1, 3))
    any_seen = blocks(cells.in_plan & cells.ever_seen, False).any(axis=(1, 3))
    deadline = cells.deadline_s if cells.deadline_s > 0 else max(float(worst.max()), 1.0)
    ratio = np.maximum(worst, 0.0) / deadline
    out = np.zeros((out_rows, out_cols, 5), dtype=np.uint8)
    out[..., :3] = heat_colours(ratio)
    out[..., 3] = HEAT_ALPHA
    out[..., 4] = np.clip(np.round(ratio * 100.0), 0, 255).astype(np.uint8)
    out[any_plan & ~any_seen, :4] = NEVER_SEEN_RGBA
    out[~any_plan, :] = 0
    return _grid(grid.origin, grid.resolution_m * block, out, HEAT_FIELDS, timestamp_ns, 0.005)


# --- scenes ----------------------------------------------------------------------------------
def path_message(path_m: NDArray[np.float64], timestamp_ns: int) -> PosesInFrame:
    """``foxglove.PosesInFrame`` of the plan's path; each pose faces the next point."""
    points = np.asarray(path_m, dtype=np.float64).reshape(-1, 2)
    message = PosesInFrame(frame_id=MAP_FRAME)
    _stamp(message.timestamp, timestamp_ns)
    for k in range(len(points)):
        nxt = points[min(k + 1, len(points) - 1)]
        prv = points[max(k - 1, 0)]
        delta = nxt - points[k] if k + 1 < len(points) else points[k] - prv
        yaw = math.atan2(delta[1], delta[0]) if np.any(delta) else 0.0
        _set_pose(message.poses.add(), float(points[k, 0]), float(points[k, 1]), yaw, 0.02)
    return message


def fov_wedge_points(
    x_m: float, y_m: float, yaw_rad: float, fov_rad: float, range_m: float, step_rad: float
) -> list[tuple[float, float]]:
    """The arc of a sensor sector, from ``yaw - fov/2`` to ``yaw + fov/2`` (inclusive)."""
    fov_rad = min(max(fov_rad, 1e-3), 2.0 * math.pi)
    segments = max(2, math.ceil(fov_rad / step_rad))
    angles = yaw_rad - fov_rad / 2.0 + fov_rad * np.arange(segments + 1) / segments
    return [(x_m + range_m * math.cos(a), y_m + range_m * math.sin(a)) for a in angles.tolist()]


def _entity(entity_id: str, timestamp_ns: int, frame_id: str = MAP_FRAME) -> SceneEntity:
    entity = SceneEntity(id=entity_id, frame_id=frame_id)
    _stamp(entity.timestamp, timestamp_ns)
    return entity


def _identity(pose: PbPose) -> None:
    pose.orientation.w = 1.0


def _add_wedge(
    entity: SceneEntity,
    pose: tuple[float, float, float],
    fov_rad: float,
    range_m: float,
    fill: Color,
    outline: Color,
    step_rad: float,
    z_m: float = 0.01,
) -> None:
    """A FoV sector as a triangle fan plus its outline (a line loop)."""
    x_m, y_m, yaw_rad = pose
    arc = fov_wedge_points(x_m, y_m, yaw_rad, fov_rad, range_m, step_rad)
    centre = _point(x_m, y_m, z_m)
    triangles = entity.triangles.add(color=fill)
    _identity(triangles.pose)
    for (ax, ay), (bx, by) in itertools.pairwise(arc):
        triangles.points.extend([centre, _point(ax, ay, z_m), _point(bx, by, z_m)])
    line = entity.lines.add(type=LINE_LOOP, thickness=2.0, scale_invariant=True, color=outline)  # type: ignore[arg-type]
    _identity(line.pose)
    line.points.extend([centre, *(_point(px, py, z_m + 0.005) for px, py in arc)])


def _delete_all(update: SceneUpdate, timestamp_ns: int) -> None:
    deletion = update.deletions.add(type=DELETE_ALL)  # type: ignore[arg-type]
    _stamp(deletion.timestamp, timestamp_ns)


def plan_scene(
    waypoints: Sequence[tuple[float, float, float]],
    path_m: NDArray[np.float64],
    fov_rad: float,
    range_m: float,
    timestamp_ns: int,
    *,
    wedge_step_rad: float = math.radians(7.5),
) -> SceneUpdate:
    """``foxglove.SceneUpdate`` of a plan: deletes all earlier entities, then one entity per
    waypoint (``waypoint/<i>``: arrow, sphere, index label, FoV wedge fill and outline) and
    a ``path`` entity (the closed loop as a line strip)."""
    update = SceneUpdate()
    _delete_all(update, timestamp_ns)
    orange = _color(1.0, 0.55, 0.0, 1.0)
    for index, (x_m, y_m, yaw_rad) in enumerate(waypoints):
        entity = _entity(f"waypoint/{index}", timestamp_ns)
        entity.metadata.extend(
            [
                KeyValuePair(key="index", value=str(index)),
                KeyValuePair(key="yaw_deg", value=f"{math.degrees(yaw_rad):.1f}"),
            ]
        )
        arrow = entity.arrows.add(
            shaft_length=0.35,
            shaft_diameter=0.06,
            head_length=0.15,
            head_diameter=0.15,
            color=orange,
        )
        _set_pose(arrow.pose, x_m, y_m, yaw_rad, 0.05)
        sphere = entity.spheres.add(color=orange)
        sphere.size.x = sphere.size.y = sphere.size.z = 0.15
        _set_pose(sphere.pose, x_m, y_m, 0.0, 0.05)
        _add_wedge(
            entity,
            (x_m, y_m, yaw_rad),
            fov_rad,
            range_m,
            _color(0.2, 0.6, 1.0, 0.18),
            _color(0.2, 0.6, 1.0, 0.9),
            wedge_step_rad,
        )
        text = entity.texts.add(
            billboard=True,
            font_size=14.0,
            scale_invariant=True,
            color=_color(1.0, 1.0, 1.0, 1.0),
            text=str(index),
        )
        _set_pose(text.pose, x_m, y_m, 0.0, 0.3)
        update.entities.append(entity)
    points = np.asarray(path_m, dtype=np.float64).reshape(-1, 2)
    entity = _entity("path", timestamp_ns)
    line = entity.lines.add(
        type=LINE_STRIP,  # type: ignore[arg-type]
        thickness=3.0,
        scale_invariant=True,
        color=_color(0.1, 0.9, 0.3, 1.0),
    )
    _identity(line.pose)
    line.points.extend(_point(float(x), float(y), 0.02) for x, y in points.tolist())
    update.entities.append(entity)
    return update


def fov_scene(
    fov_rad: float,
    range_m: float,
    timestamp_ns: int,
    *,
    step_rad: float = math.radians(5.0),
    robot_frame: str = ROBOT_FRAME,
) -> SceneUpdate:
    """The robot's camera FoV: one entity ``camera_fov`` in ``base_link``, frame-locked, so
    a viewer draws it at the robot's live pose (``/tf``) without a message per pose."""
    update = SceneUpdate()
    _delete_all(update, timestamp_ns)
    entity = _entity("camera_fov", timestamp_ns, robot_frame)
    entity.frame_locked = True
    _add_wedge(
        entity,
        (0.0, 0.0, 0.0),
        fov_rad,
        range_m,
        _color(1.0, 0.9, 0.2, 0.22),
        _color(1.0, 0.85, 0.1, 0.95),
        step_rad,
        z_m=0.03,
    )
    update.entities.append(entity)
    return update


def goal_scene(
    x_m: float,
    y_m: float,
    yaw_rad: float,
    tolerance_m: float,
    label: str,
    timestamp_ns: int,
) -> SceneUpdate:
    """The current goal: entity ``goal``, a magenta arrow, its xy tolerance as a circle and
    a label (replaces the previous goal)."""
    update = SceneUpdate()
    _delete_all(update, timestamp_ns)
    entity = _entity("goal", timestamp_ns)
    magenta = _color(1.0, 0.1, 0.8, 1.0)
    arrow = entity.arrows.add(
        shaft_length=0.5, shaft_diameter=0.08, head_length=0.2, head_diameter=0.2, color=magenta
    )
    _set_pose(arrow.pose, x_m, y_m, yaw_rad, 0.08)
    ring = entity.lines.add(type=LINE_LOOP, thickness=2.0, scale_invariant=True, color=magenta)  # type: ignore[arg-type]
    _identity(ring.pose)
    radius = max(tolerance_m, 0.05)
    ring.points.extend(
        _point(x_m + radius * math.cos(a), y_m + radius * math.sin(a), 0.04)
        for a in np.linspace(0.0, 2.0 * math.pi, 32, endpoint=False).tolist()
    )
    text = entity.texts.add(
        billboard=True, font_size=13.0, scale_invariant=True, color=magenta, text=label
    )
    _set_pose(text.pose, x_m, y_m, 0.0, 0.45)
    update.entities.append(entity)
    return update


def alerts_scene(
    alerts: Sequence[tuple[str, str, tuple[float, float] | None]],
    timestamp_ns: int,
    *,
    robot_frame: str = ROBOT_FRAME,
) -> SceneUpdate:
    """Active alerts as annotations: ``(alert_id, text, (x_m, y_m) or None)``. An alert at a
    place (an overdue waypoint) is a red ring and label there; the others are labels over
    the robot (``base_link``, frame-locked). An empty list clears the scene."""
    update = SceneUpdate()
    _delete_all(update, timestamp_ns)
    red = _color(1.0, 0.15, 0.1, 1.0)
    floating = 0
    for alert_id, text, place in alerts:
        if place is None:
            entity = _entity(f"alert/{alert_id}", timestamp_ns, robot_frame)
            entity.frame_locked = True
            label = entity.texts.add(
                billboard=True, font_size=14.0, scale_invariant=True, color=red, text=text
            )
            _set_pose(label.pose, 0.0, 0.0, 0.0, 0.8 + 0.35 * floating)
            floating += 1
        else:
            x_m, y_m = place
            entity = _entity(f"alert/{alert_id}", timestamp_ns)
            ring = entity.lines.add(type=LINE_LOOP, thickness=4.0, scale_invariant=True, color=red)  # type: ignore[arg-type]
            _identity(ring.pose)
            ring.points.extend(
                _point(x_m + 0.45 * math.cos(a), y_m + 0.45 * math.sin(a), 0.06)
                for a in np.linspace(0.0, 2.0 * math.pi, 24, endpoint=False).tolist()
            )
            label = entity.texts.add(
                billboard=True, font_size=13.0, scale_invariant=True, color=red, text=text
            )
            _set_pose(label.pose, x_m, y_m, 0.0, 0.6)
        update.entities.append(entity)
    return update


def alert_annotations(
    alerts: Iterable[Any], waypoints_xy: Sequence[tuple[float, float]]
) -> list[tuple[str, str, tuple[float, float] | None]]:
    """``alerts_scene`` input of active ``Alert`` messages: sorted by id; an alert of a
    waypoint is labelled ``<kind> #<index>`` and placed at that waypoint when known."""
    out: list[tuple[str, str, tuple[float, float] | None]] = []
    for alert in sorted(alerts, key=lambda a: str(a.alert_id)):
        index = alert.waypoint_index
        place = None
        text = str(alert.kind)
        if index is not None:
            text = f"{alert.kind} #{index}"
            if 0 <= index < len(waypoints_xy):
                place = waypoints_xy[index]
        out.append((str(alert.alert_id), text, place))
    return out
