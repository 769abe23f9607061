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
     "options": {...}, "strategy", "seed", "notes": [...]}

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

from fare_patrol.planner.errors import PlanningError
from fare_patrol.planner.grid import OccupancyGrid, Pose
from fare_patrol.planner.metrics import metrics_to_dict
from fare_patrol.planner.types import (
    PatrolPlan,
    PlanMetrics,
    PlanOptions,
    RobotModel,
    SensorModel,
    Waypoint,
)

__all__ = [
    "PLAN_VERSION",
    "PlanFile",
    "PlanFormatError",
    "plan_from_file",
    "plan_to_json",
    "read_plan",
    "write_plan",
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
    return {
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
    )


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
    try:
        metrics = PlanMetrics(**values)
    except TypeError as exc:
        raise PlanFormatError(f"{plan_file.path}: metrics: {exc}") from exc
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
    )
