"""The one plan -> message builder: ``plan_message`` makes the ``PlanMessage`` of a plan.

The daemon publishes it (``patrol/plan``), the recorder writes it (``/plan``, and the path and
waypoint scene drawn from it) and the report reads it back with the same model, so a plan has
one serialised shape. Metrics are the ``PlanMetrics`` figures by name, finite ones only (JSON
carries no NaN/inf). A zoned plan also carries its zones (``PlanZones``: each zone's name,
deadline, cells as plan.json's row-major runs and planned figures, the keepout areas and
``stop_index``); ``zone_map_of`` turns them back into a ``planner.zones.ZoneMap``.
"""

from __future__ import annotations

import math

from fare_patrol.daemon.protocol import PlanKeepout, PlanMessage, PlanWaypoint, PlanZone, PlanZones
from fare_patrol.planner.types import PatrolPlan, ZoneMetrics
from fare_patrol.planner.zones import (
    ZoneMap,
    ZoneSpec,
    decode_cells,
    encode_cells,
    zone_map_from_cells,
)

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
        warnings=[w.message for w in plan.warnings],
        zones=plan_zones(plan),
    )


def _finite(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else max(0.0, float(value))


def _plan_zone(spec: ZoneSpec, runs: list[list[int]], figures: ZoneMetrics | None) -> PlanZone:
    planned: dict[str, float | int | None] = {}
    if figures is not None:
        planned = {
            "floor_cells": figures.floor_cells,
            "seen_cells": figures.seen_cells,
            "worst_revisit_s": _finite(figures.worst_revisit_s) or 0.0,
            "mean_revisit_s": _finite(figures.mean_revisit_s) or 0.0,
            "lateness": _finite(figures.lateness),
            "miss_s": _finite(figures.miss_s) or 0.0,
            "sightings_per_cycle": figures.sightings_per_cycle,
        }
    return PlanZone.model_validate(
        {
            "name": spec.name,
            "revisit_deadline_s": spec.revisit_deadline_s,
            "weight": spec.weight,
            "cells": [(int(start), int(length)) for start, length in runs],
            **planned,
        }
    )


def plan_zones(plan: PatrolPlan) -> PlanZones | None:
    """The ``PlanZones`` of a zoned plan (``None`` for a plain one)."""
    if plan.zones is None:
        return None
    zone_map = plan.zones.zone_map
    figures = {zone.name: zone for zone in plan.metrics.zones}
    rows, cols = zone_map.shape
    return PlanZones(
        rows=rows,
        cols=cols,
        source=zone_map.source[:4096],
        zones=[
            _plan_zone(zone.spec, encode_cells(zone.cells), figures.get(zone.name))
            for zone in zone_map.zones
        ],
        keepout=[
            PlanKeepout(name=zone.name, cells=[(s, n) for s, n in encode_cells(zone.cells)])
            for zone in zone_map.keepout_zones
        ],
        stop_index=[int(k) for k in plan.zones.stop_index],
    )


def zone_map_of(zones: PlanZones, shape: tuple[int, int]) -> ZoneMap:
    """The ``ZoneMap`` of a message's zones on a map of ``shape``; ``ValueError`` when they
    were made for a map of another size or their cell runs do not fit it."""
    if (zones.rows, zones.cols) != tuple(shape):
        raise ValueError(f"zones are for a {zones.rows} x {zones.cols} map, not {shape}")
    entries = [
        (
            ZoneSpec(
                zone.name,
                "zone",
                revisit_deadline_s=zone.revisit_deadline_s,
                weight=zone.weight or 1.0,
            ),
            decode_cells([list(run) for run in zone.cells], shape),
        )
        for zone in zones.zones
    ]
    entries += [
        (ZoneSpec(area.name, "keepout"), decode_cells([list(run) for run in area.cells], shape))
        for area in zones.keepout
    ]
    return zone_map_from_cells(shape, entries, zones.source)
