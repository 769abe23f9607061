"""plan.json: the written form of a ``PatrolPlan`` that other tools read (schema version 1).

Field names are a contract (the daemon, the simulator, the report and the evaluator read
them)::

    {"version": 1,
     "map":    {"path", "sha256", "resolution", "origin": [x, y, yaw]},
     "sensor": {"fov_deg", "range_m"},
     "robot":  {"radius_m", "v_lin_mps", "v_ang_radps"},
     "start":  {"x", "y", "yaw"},
     "waypoints": [{"x": m, "y": m, "yaw": rad}, ...],   map frame, REP-103, loop order
     "path": [[x, y], ...],                               the smoothed closed loop [m]
     "waypoint_path_index": [i, ...],                     where waypoint k is reached in path
     "metrics": {...},                                    planner.metrics.metrics_to_dict
     "options": {...}, "strategy", "seed", "notes": [...],
     "zones": {...}}                                      plans made with zones only

``zones`` (``docs/zones.md``): ``source`` (the zones file), ``zones`` and ``keepout`` (each
entry ``name``, ``polygon`` or ``mask_value``, for zones also ``revisit_deadline_s``,
``weight``, ``coverage_target``, and ``cells``: the entry's cells as row-major runs
``[[start, length], ...]``, ``planner.zones.encode_cells``) and ``stop_index`` (per
waypoint, the distinct stop it is; a stop visited twice appears twice in ``waypoints``).
``metrics.zones`` holds the per-zone figures (``planner.types.ZoneMetrics``).

``read_plan`` returns a :class:`PlanFile` (the contents, validated) because a file alone does
not carry the map; ``plan_from_file`` rebuilds a full ``PatrolPlan`` given the grid.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fare_patrol.planner.errors import PlanningError
from fare_patrol.planner.grid import OccupancyGrid, Pose
from fare_patrol.planner.metrics import metrics_to_dict
from fare_patrol.planner.types import (
    PatrolPlan,
    PlanMetrics,
    PlanOptions,
    PlanWarning,
    RobotModel,
    SensorModel,
    Waypoint,
    ZoneMetrics,
)
from fare_patrol.planner.zones import (
    Zone,
    ZonePlan,
    ZoneSpec,
    decode_cells,
    encode_cells,
    zone_map_from_cells,
)

__all__ = [
    "PLAN_VERSION",
    "PlanFile",
    "PlanFormatError",
    "plan_from_file",
    "plan_to_json",
    "read_plan",
    "write_plan",
    "zones_from_file",
    "zones_to_json",
]

PLAN_VERSION = 1


class PlanFormatError(PlanningError):
    """A plan.json is missing, unreadable or lacks a field (message names file and field)."""


def _options_dict(options: PlanOptions) -> dict[str, Any]:
    data = asdict(options)
    data["sensor"] = {
        "fov_deg": math.degrees(options.sensor.fov_rad),
        "range_m": options.sensor.range_m,
    }
    data["start"] = None if options.start is None else list(options.start)
    return data


def plan_to_json(plan: PatrolPlan, map_path: str | Path | None = None) -> dict[str, Any]:
    """The JSON object of ``plan`` (``map_path`` defaults to the grid's source)."""
    grid = plan.grid
    options = plan.options
    data: dict[str, Any] = {
        "version": PLAN_VERSION,
        "map": {
            "path": str(map_path if map_path is not None else grid.source),
            "sha256": grid.sha256,
            "resolution": grid.resolution_m,
            "origin": [grid.origin.x_m, grid.origin.y_m, grid.origin.yaw_rad],
            "rows": grid.rows,
            "cols": grid.cols,
        },
        "sensor": {
            "fov_deg": math.degrees(options.sensor.fov_rad),
            "range_m": options.sensor.range_m,
        },
        "robot": {
            "radius_m": options.robot.radius_m,
            "v_lin_mps": options.robot.v_lin_mps,
            "v_ang_radps": options.robot.v_ang_radps,
        },
        "start": {"x": plan.start.x_m, "y": plan.start.y_m, "yaw": plan.start.yaw_rad},
        "waypoints": [{"x": w.x_m, "y": w.y_m, "yaw": w.yaw_rad} for w in plan.waypoints],
        "path": [[float(x), float(y)] for x, y in np.asarray(plan.path_m)],
        "waypoint_path_index": list(plan.waypoint_path_index),
        "metrics": metrics_to_dict(plan.metrics),
        "strategy": options.strategy,
        "seed": options.seed,
        "options": _options_dict(options),
        "notes": list(plan.notes),
        "warnings": [{"kind": w.kind, "message": w.message} for w in plan.warnings],
    }
    if plan.zones is not None:
        data["zones"] = zones_to_json(plan.zones)
    return data


def _zone_json(zone: Zone) -> dict[str, Any]:
    spec = zone.spec
    entry: dict[str, Any] = {
        "name": spec.name,
        "polygon": [list(v) for v in spec.polygon_m] if spec.polygon_m else None,
        "mask_value": spec.mask_value,
    }
    if spec.kind == "zone":
        entry["revisit_deadline_s"] = spec.revisit_deadline_s
        entry["weight"] = spec.weight
        entry["coverage_target"] = spec.coverage_target
    entry["cells"] = encode_cells(zone.cells)
    return entry


def zones_to_json(zones: ZonePlan) -> dict[str, Any]:
    """The ``"zones"`` object of plan.json (see the module docstring)."""
    zone_map = zones.zone_map
    return {
        "source": zone_map.source,
        "zones": [_zone_json(zone) for zone in zone_map.zones],
        "keepout": [_zone_json(zone) for zone in zone_map.keepout_zones],
        "stop_index": list(zones.stop_index),
    }


def write_plan(plan: PatrolPlan, path: str | Path, map_path: str | Path | None = None) -> Path:
    """Write ``plan`` as JSON to ``path`` (parent directories are created)."""
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(json.dumps(plan_to_json(plan, map_path), indent=1) + "\n")
    except OSError as exc:
        raise PlanFormatError(f"{target}: cannot write plan: {exc.strerror or exc}") from exc
    return target


@dataclass(frozen=True, slots=True)
class PlanFile:
    """The validated contents of a plan.json."""

    path: Path
    map_path: str
    map_sha256: str
    sensor: SensorModel
    robot: RobotModel
    start: Pose
    waypoints: tuple[Waypoint, ...]
    path_m: tuple[tuple[float, float], ...]
    waypoint_path_index: tuple[int, ...]
    metrics: dict[str, Any]
    data: dict[str, Any]
    rows: int = 0
    cols: int = 0


def _field(data: Any, key: str, where: str, path: Path) -> Any:
    if not isinstance(data, dict) or key not in data:
        raise PlanFormatError(f"{path}: {where}{key}: missing")
    return data[key]


def _number(data: Any, key: str, where: str, path: Path) -> float:
    value = _field(data, key, where, path)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise PlanFormatError(f"{path}: {where}{key}: not a finite number ({value!r})")
    return float(value)


def read_plan(path: str | Path) -> PlanFile:
    """Read and validate a plan.json; ``PlanFormatError`` names the file and the field."""
    source = Path(path)
    try:
        data = json.loads(source.read_text())
    except OSError as exc:
        raise PlanFormatError(f"{source}: cannot read plan: {exc.strerror or exc}") from exc
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PlanFormatError(f"{source}: not valid JSON: {exc}") from exc
    map_data = _field(data, "map", "", source)
    sensor_data = _field(data, "sensor", "", source)
    robot_data = _field(data, "robot", "", source)
    start_data = _field(data, "start", "", source)
    sensor = SensorModel.from_degrees(
        _number(sensor_data, "fov_deg", "sensor.", source),
        _number(sensor_data, "range_m", "sensor.", source),
    )
    robot = RobotModel(
        _number(robot_data, "radius_m", "robot.", source),
        _number(robot_data, "v_lin_mps", "robot.", source),
        _number(robot_data, "v_ang_radps", "robot.", source),
    )
    start = Pose(
        _number(start_data, "x", "start.", source),
        _number(start_data, "y", "start.", source),
        _number(start_data, "yaw", "start.", source),
    )
    raw_waypoints = _field(data, "waypoints", "", source)
    if not isinstance(raw_waypoints, list):
        raise PlanFormatError(f"{source}: waypoints: not a list")
    waypoints = tuple(
        Waypoint(
            _number(w, "x", f"waypoints[{k}].", source),
            _number(w, "y", f"waypoints[{k}].", source),
            _number(w, "yaw", f"waypoints[{k}].", source),
        )
        for k, w in enumerate(raw_waypoints)
    )
    raw_path = _field(data, "path", "", source)
    if not isinstance(raw_path, list) or not all(
        isinstance(p, list) and len(p) == 2 for p in raw_path
    ):
        raise PlanFormatError(f"{source}: path: not a list of [x, y] pairs")
    path_m = tuple((float(p[0]), float(p[1])) for p in raw_path)
    index = tuple(int(v) for v in data.get("waypoint_path_index", []))
    metrics = _field(data, "metrics", "", source)
    return PlanFile(
        path=source,
        map_path=str(_field(map_data, "path", "map.", source)),
        map_sha256=str(map_data.get("sha256", "")),
        sensor=sensor,
        robot=robot,
        start=start,
        waypoints=waypoints,
        path_m=path_m,
        waypoint_path_index=index,
        metrics=dict(metrics) if isinstance(metrics, dict) else {},
        data=data,
        rows=int(map_data.get("rows", 0) or 0),
        cols=int(map_data.get("cols", 0) or 0),
    )


def _optional_number(value: object, path: Path, field: str) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise PlanFormatError(f"{path}: {field}: not a finite number or null ({value!r})")
    return float(value)


def _zone_entry(
    raw: object, kind: str, index: int, shape: tuple[int, int], path: Path
) -> tuple[ZoneSpec, NDArray[np.bool_]]:
    where = f"zones.{'zones' if kind == 'zone' else 'keepout'}[{index}]"
    if not isinstance(raw, dict) or not isinstance(raw.get("name"), str):
        raise PlanFormatError(f"{path}: {where}: not an object with a name")
    polygon_raw = raw.get("polygon") or []
    if not isinstance(polygon_raw, list) or not all(
        isinstance(v, list) and len(v) == 2 for v in polygon_raw
    ):
        raise PlanFormatError(f"{path}: {where}.polygon: not a list of [x, y] pairs")
    mask_value = raw.get("mask_value")
    if mask_value is not None and (isinstance(mask_value, bool) or not isinstance(mask_value, int)):
        raise PlanFormatError(f"{path}: {where}.mask_value: not an integer ({mask_value!r})")
    weight = _optional_number(raw.get("weight", 1.0), path, f"{where}.weight")
    spec = ZoneSpec(
        name=raw["name"],
        kind="zone" if kind == "zone" else "keepout",
        polygon_m=tuple((float(x), float(y)) for x, y in polygon_raw),
        mask_value=mask_value,
        revisit_deadline_s=_optional_number(
            raw.get("revisit_deadline_s"), path, f"{where}.revisit_deadline_s"
        ),
        weight=1.0 if weight is None else weight,
        where=where,
        coverage_target=_optional_number(
            raw.get("coverage_target"), path, f"{where}.coverage_target"
        ),
    )
    try:
        cells = decode_cells(raw.get("cells"), shape)
    except ValueError as exc:
        raise PlanFormatError(f"{path}: {where}.cells: {exc}") from None
    return spec, cells


def zones_from_file(plan_file: PlanFile, shape: tuple[int, int]) -> ZonePlan | None:
    """The zones of a read plan.json on a grid of ``shape`` (``None`` for a plain plan)."""
    raw = plan_file.data.get("zones") if isinstance(plan_file.data, dict) else None
    if raw is None:
        return None
    path = plan_file.path
    if not isinstance(raw, dict):
        raise PlanFormatError(f"{path}: zones: not an object")
    if (plan_file.rows, plan_file.cols) not in ((0, 0), shape):
        raise PlanFormatError(
            f"{path}: zones: made for a {plan_file.rows} x {plan_file.cols} map, not {shape}"
        )
    entries = []
    for kind, key in (("zone", "zones"), ("keepout", "keepout")):
        items = raw.get(key, [])
        if not isinstance(items, list):
            raise PlanFormatError(f"{path}: zones.{key}: not a list")
        entries += [_zone_entry(item, kind, k, shape, path) for k, item in enumerate(items)]
    stop_index = raw.get("stop_index", list(range(len(plan_file.waypoints))))
    if (
        not isinstance(stop_index, list)
        or len(stop_index) != len(plan_file.waypoints)
        or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in stop_index)
    ):
        raise PlanFormatError(f"{path}: zones.stop_index: not one index >= 0 per waypoint")
    zone_map = zone_map_from_cells(shape, entries, str(raw.get("source", "")))
    return ZonePlan(zone_map, tuple(stop_index))


def _zone_metrics(values: object, path: Path) -> tuple[ZoneMetrics, ...]:
    if not isinstance(values, list):
        raise PlanFormatError(f"{path}: metrics.zones: not a list")
    known = set(ZoneMetrics.__dataclass_fields__)
    out = []
    for k, item in enumerate(values):
        if not isinstance(item, dict):
            raise PlanFormatError(f"{path}: metrics.zones[{k}]: not an object")
        try:
            out.append(ZoneMetrics(**{key: v for key, v in item.items() if key in known}))
        except TypeError as exc:
            raise PlanFormatError(f"{path}: metrics.zones[{k}]: {exc}") from None
    return tuple(out)


def plan_from_file(plan_file: PlanFile, grid: OccupancyGrid) -> PatrolPlan:
    """A ``PatrolPlan`` from a read file and its map (metrics as written; ``seen`` recomputed).

    ``seen`` is, as in ``plan_patrol``, the floor cells (the start's free component) seen.
    """
    from fare_patrol.planner.free_space import compute_free_space
    from fare_patrol.planner.visibility import seen_by_poses

    options_data = plan_file.data.get("options", {}) if isinstance(plan_file.data, dict) else {}
    options = PlanOptions(
        sensor=plan_file.sensor,
        robot=plan_file.robot,
        strategy="frontier" if options_data.get("strategy") == "frontier" else "lattice",
        coverage_target=float(options_data.get("coverage_target", 0.95)),
        seed=int(options_data.get("seed", 0)),
        start=plan_file.start,
    )
    known = set(PlanMetrics.__dataclass_fields__)
    values = {k: v for k, v in plan_file.metrics.items() if k in known}
    for key in ("leg_lengths_m", "leg_times_s"):
        if key in values:
            values[key] = tuple(values[key])
    if "zones" in values:
        values["zones"] = _zone_metrics(values["zones"], plan_file.path)
    try:
        metrics = PlanMetrics(**values)
    except TypeError as exc:
        raise PlanFormatError(f"{plan_file.path}: metrics: {exc}") from exc
    zones = zones_from_file(plan_file, grid.shape)
    free = compute_free_space(grid, plan_file.robot.radius_m, plan_file.start)
    seen = seen_by_poses(grid, [w.pose for w in plan_file.waypoints], plan_file.sensor)
    seen &= free.floor
    seen.flags.writeable = False
    path_m = np.asarray(plan_file.path_m, dtype=np.float64).reshape(-1, 2)
    path_m.flags.writeable = False
    return PatrolPlan(
        grid=grid,
        options=options,
        start=plan_file.start,
        waypoints=plan_file.waypoints,
        path_m=path_m,
        waypoint_path_index=plan_file.waypoint_path_index,
        seen=seen,
        metrics=metrics,
        notes=tuple(str(n) for n in plan_file.data.get("notes", [])),
        zones=zones,
        warnings=_warnings(plan_file.data.get("warnings", [])),
    )


def _warnings(raw: object) -> tuple[PlanWarning, ...]:
    """``warnings`` of a plan file: entries that are not a kind and a message are skipped."""
    if not isinstance(raw, list):
        return ()
    return tuple(
        PlanWarning(str(entry["kind"]), str(entry["message"]))
        for entry in raw
        if isinstance(entry, dict) and "kind" in entry and "message" in entry
    )
