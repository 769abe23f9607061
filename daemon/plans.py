"""The one plan -> message builder: ``plan_message`` makes the ``PlanMessage`` of a plan.

The daemon publishes it (``patrol/plan``), the recorder writes it (``/plan``, and the path and
waypoint scene drawn from it) and the report reads it back with the same model, so a plan has
one serialised shape. Metrics are the ``PlanMetrics`` figures by name, finite ones only (JSON
carries no NaN/inf).
"""

from __future__ import annotations

import math

from fare_patrol.daemon.protocol import PlanMessage, PlanWaypoint
from fare_patrol.planner.types import PatrolPlan

METRIC_NAMES = (
    "waypoint_count",
    "length_m",
    "rotation_rad",
    "revisit_time_s",
    "coverage",
    "seen_cells",
    "floor_cells",
    "compute_time_s",
    "max_cell_revisit_s",
    "mean_cell_revisit_s",
)
"""The ``PlanMetrics`` fields a ``PlanMessage`` carries in ``metrics``."""


def plan_metrics(plan: PatrolPlan) -> dict[str, float]:
    """``METRIC_NAMES`` -> value, leaving out those that are not finite."""
    values = {name: float(getattr(plan.metrics, name)) for name in METRIC_NAMES}
    return {name: value for name, value in values.items() if math.isfinite(value)}


def plan_message(
    plan: PatrolPlan, plan_id: str, robot_id: str, map_sha256: str, stamp_s: float
) -> PlanMessage:
    """The ``PlanMessage`` of ``plan`` (``stamp_s`` below 0 is recorded as 0)."""
    sensor, robot = plan.options.sensor, plan.options.robot
    return PlanMessage(
        robot_id=robot_id,
        plan_id=plan_id,
        map_sha256=map_sha256,
        stamp_s=max(0.0, stamp_s),
        waypoints=[PlanWaypoint(x_m=w.x_m, y_m=w.y_m, yaw_rad=w.yaw_rad) for w in plan.waypoints],
        path_m=[(float(x), float(y)) for x, y in plan.path_m.reshape(-1, 2).tolist()],
        leg_times_s=[float(t) for t in plan.metrics.leg_times_s],
        metrics=plan_metrics(plan),
        sensor_fov_rad=sensor.fov_rad,
        sensor_range_m=sensor.range_m,
        robot_radius_m=robot.radius_m,
        v_lin_mps=robot.v_lin_mps,
        v_ang_radps=robot.v_ang_radps,
        waypoint_path_index=[int(i) for i in plan.waypoint_path_index],
        notes=list(plan.notes),
    )
