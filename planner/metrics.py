"""The one definition of every figure of a patrol loop (``docs/metrics.md``).

The optimiser (``planner.ordering``) minimises, and the reports print, exactly these:

* ``length_m`` -- sum of the 8-connected shortest-path lengths of the legs between
  consecutive waypoints (diagonal = sqrt 2 cells) on the reachable cells, closing the loop.
* ``rotation_rad`` -- sum over waypoints of ``|arrival heading -> yaw| + |yaw -> departure
  heading|``; the arrival heading points from the point 0.5 m before the waypoint (along the
  incoming leg) to the waypoint, the departure heading from the waypoint to the point 0.5 m
  along the outgoing leg (the whole leg when it is shorter).
* ``revisit_time_s = length_m / v_lin + rotation_rad / v_ang``.
* ``coverage = seen_cells / floor_cells``: floor cells seen from the waypoints by the exact
  visibility rule (``planner.visibility.seen_by_poses``) over the free component the start is in.
* per-place revisit period: each seen cell is sighted at the moments the robot faces the yaw
  of a waypoint that sees it; its period is the longest cyclic gap between two sightings in
  a loop of period ``revisit_time_s`` (a cell seen from one waypoint only: the whole period).
  ``max_cell_revisit_s`` and ``mean_cell_revisit_s`` over the seen cells.
* informative only: ``driven_length_m`` (the smoothed path's own length) and
  ``path_turning_rad`` (sum of |heading changes| at the smoothed path's vertices).
* per zone (plans made with zones, ``docs/zones.md``): the worst and mean per-place revisit
  period over the zone's seen cells, its deadline and lateness (``planner.zone_metrics``,
  the code the priority stage minimises). Waypoints may repeat a stop; every visit is a
  sighting of its own (``cell_revisit_periods`` takes repeated windows as they come).

:func:`evaluate_plan` recomputes all of them from a written ``plan.json`` and its map,
independent of the optimiser's internals (what an evaluator does).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from fare_patrol.planner.grid import Cell, OccupancyGrid, Pose
from fare_patrol.planner.paths import Leg, heading_along, loop_legs
from fare_patrol.planner.types import FreeSpace, PlanMetrics, RobotModel, SensorModel, ZoneMetrics
from fare_patrol.planner.visibility import Window

if TYPE_CHECKING:
    from fare_patrol.planner.zones import ZoneMap

__all__ = [
    "HEADING_OFFSET_M",
    "LoopRotation",
    "cell_revisit_periods",
    "compute_metrics",
    "evaluate_plan",
    "loop_rotation",
    "metrics_to_dict",
    "polyline_turning_rad",
    "pose_sightings",
]

#: The evaluator takes path headings this far before/after each waypoint [m].
HEADING_OFFSET_M = 0.5


def _turn(a: float, b: float) -> float:
    if math.isnan(a) or math.isnan(b):
        return 0.0
    return abs((b - a + math.pi) % (2.0 * math.pi) - math.pi)


@dataclass(frozen=True, slots=True)
class LoopRotation:
    """Per waypoint: arrival and departure headings (map frame) and the turn into/out of yaw."""

    arrive_rad: tuple[float, ...]
    depart_rad: tuple[float, ...]
    turn_in_rad: tuple[float, ...]
    turn_out_rad: tuple[float, ...]

    @property
    def total_rad(self) -> float:
        return float(sum(self.turn_in_rad) + sum(self.turn_out_rad))


def leg_headings(
    grid: OccupancyGrid, legs: Sequence[Leg], offset_m: float = HEADING_OFFSET_M
) -> tuple[list[float], list[float]]:
    """Map-frame (departure at the leg's start, arrival at its end) heading of each leg."""
    offset_cells = offset_m / grid.resolution_m
    departs: list[float] = []
    arrives: list[float] = []
    for leg in legs:
        cells = list(leg.cells)
        dep = heading_along(cells, offset_cells)
        back = heading_along(cells[::-1], offset_cells)
        arr = math.nan if math.isnan(back) else back + math.pi
        departs.append(math.nan if math.isnan(dep) else grid.yaw_to_world(dep))
        arrives.append(math.nan if math.isnan(arr) else grid.yaw_to_world(arr))
    return departs, arrives


def loop_rotation(
    grid: OccupancyGrid, legs: Sequence[Leg], yaws_rad: Sequence[float]
) -> LoopRotation:
    """The evaluator's rotation at every waypoint of the loop (leg i runs from waypoint i)."""
    n = len(yaws_rad)
    if n != len(legs):
        raise ValueError(f"{n} yaws for {len(legs)} legs")
    departs, arrives = leg_headings(grid, legs)
    arrive_at = [arrives[(k - 1) % n] for k in range(n)] if n else []
    turn_in = [_turn(arrive_at[k], yaws_rad[k]) for k in range(n)]
    turn_out = [_turn(yaws_rad[k], departs[k]) for k in range(n)]
    return LoopRotation(tuple(arrive_at), tuple(departs), tuple(turn_in), tuple(turn_out))


def best_yaws(rotation: LoopRotation, options_rad: Sequence[Sequence[float]]) -> list[float]:
    """Per waypoint the option of least ``|arrive -> yaw| + |yaw -> depart|`` (first on ties)."""
    out: list[float] = []
    for k, options in enumerate(options_rad):
        costs = [
            _turn(rotation.arrive_rad[k], y) + _turn(y, rotation.depart_rad[k]) for y in options
        ]
        out.append(float(options[int(np.argmin(costs))]))
    return out


def polyline_turning_rad(points: NDArray[np.float64]) -> float:
    """Sum of |heading changes| at the interior vertices of a polyline (closed if first == last)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    seg = np.diff(pts, axis=0)
    seg = seg[np.hypot(seg[:, 0], seg[:, 1]) > 1e-12]
    if seg.shape[0] < 2:
        return 0.0
    heading = np.arctan2(seg[:, 1], seg[:, 0])
    closed = pts.shape[0] > 2 and np.allclose(pts[0], pts[-1])
    if closed:
        heading = np.concatenate((heading, heading[:1]))
    change = np.mod(np.diff(heading) + math.pi, 2 * math.pi) - math.pi
    return float(np.abs(change).sum())


def pose_sightings(grid: OccupancyGrid, poses: Sequence[Pose], sensor: SensorModel) -> list[Window]:
    """Per pose, the window of cells it sees by the exact rule of ``planner.visibility``."""
    from fare_patrol.planner.visibility import sector_mask, visible_disk

    occupied = grid.occupied
    out: list[Window] = []
    for pose in poses:
        center = grid.world_to_rc((pose.x_m, pose.y_m))
        disk = visible_disk(occupied, center, sensor.range_m / grid.resolution_m)
        sector = sector_mask(disk, center, grid.yaw_to_grid(pose.yaw_rad), sensor.fov_rad)
        out.append(Window(disk.row0, disk.col0, disk.mask & sector))
    return out


def cell_revisit_periods(
    sightings: Sequence[Window],
    times_s: Sequence[float],
    period_s: float,
    shape: tuple[int, int],
) -> NDArray[np.float64]:
    """Per cell: the longest cyclic gap between sightings [s]; ``nan`` for cells never seen.

    ``sightings[k]`` is the window of cells seen at waypoint ``k``, reached at ``times_s[k]``
    (non-decreasing, within ``[0, period_s]``) of a loop repeating every ``period_s``. A cell
    seen at only one waypoint has period ``period_s``.
    """
    first = np.full(shape, np.nan)
    last = np.full(shape, np.nan)
    gap = np.zeros(shape)
    for window, t in zip(sightings, times_s, strict=True):
        rows, cols = window.shape
        box = (slice(window.row0, window.row0 + rows), slice(window.col0, window.col0 + cols))
        mask = window.mask
        f, la, g = first[box], last[box], gap[box]
        seen_before = mask & ~np.isnan(la)
        np.maximum(g, np.where(seen_before, t - np.nan_to_num(la), 0.0), out=g)
        f[mask & np.isnan(f)] = t
        la[mask] = t
    wrap = first + period_s - last
    return np.asarray(np.where(np.isnan(first), np.nan, np.maximum(gap, wrap)))


def compute_metrics(
    free: FreeSpace,
    waypoints: Sequence[Pose],
    legs: Sequence[Leg],
    sensor: SensorModel,
    robot: RobotModel,
    *,
    compute_time_s: float = 0.0,
    driven_path_m: NDArray[np.float64] | None = None,
    sightings: Sequence[Window] | None = None,
    zones: ZoneMap | None = None,
) -> tuple[PlanMetrics, NDArray[np.bool_]]:
    """All figures of the loop through ``waypoints`` along ``legs`` (leg i: waypoint i -> i+1).

    Returns the metrics and the mask of floor cells seen. ``sightings`` (per-waypoint seen
    windows) are computed with :func:`pose_sightings` when not given. With ``zones``, the
    metrics carry each zone's revisit figures (``planner.zone_metrics.zone_figures``; the
    waypoints may repeat a stop, each visit a sighting of its own).
    """
    grid = free.grid
    n = len(waypoints)
    if sightings is None:
        sightings = pose_sightings(grid, waypoints, sensor)
    floor = np.asarray(free.floor, dtype=bool)
    per_wp = []
    for window in sightings:
        rows, cols = window.shape
        box = floor[window.row0 : window.row0 + rows, window.col0 : window.col0 + cols]
        per_wp.append(Window(window.row0, window.col0, window.mask & box))
    seen = np.zeros(grid.shape, dtype=bool)
    for window in per_wp:
        window.paste(seen)
    floor_cells = int(floor.sum())
    seen_cells = int(seen.sum())
    res = grid.resolution_m
    leg_lengths = [leg.length_cells * res for leg in legs]
    rotation = loop_rotation(grid, legs, [p.yaw_rad for p in waypoints])
    length_m = float(sum(leg_lengths))
    rotation_rad = rotation.total_rad
    revisit_s = length_m / robot.v_lin_mps + rotation_rad / robot.v_ang_radps
    # leg i: turn out of waypoint i, drive, turn into waypoint i+1 (its sighting moment)
    leg_times = [
        (rotation.turn_out_rad[k] + rotation.turn_in_rad[(k + 1) % n]) / robot.v_ang_radps
        + leg_lengths[k] / robot.v_lin_mps
        for k in range(n)
    ]
    # sighting moments: waypoint 0 faces its yaw at t = 0
    times = [0.0]
    for k in range(n - 1):
        times.append(times[-1] + leg_times[k])
    periods = cell_revisit_periods(per_wp, times, revisit_s, grid.shape)
    zone_metrics: tuple[ZoneMetrics, ...] = ()
    if zones is not None:
        from fare_patrol.planner.zone_metrics import zone_figures

        zone_metrics = zone_figures(zones.zones, per_wp, times, revisit_s, floor)
    seen_periods = periods[seen]
    driven = 0.0
    turning = 0.0
    if driven_path_m is not None and len(driven_path_m) > 1:
        pts = np.asarray(driven_path_m, dtype=np.float64)
        driven = float(np.hypot(*np.diff(pts, axis=0).T).sum())
        turning = polyline_turning_rad(pts)
    metrics = PlanMetrics(
        waypoint_count=n,
        length_m=length_m,
        rotation_rad=rotation_rad,
        revisit_time_s=revisit_s,
        coverage=seen_cells / floor_cells if floor_cells else 0.0,
        seen_cells=seen_cells,
        floor_cells=floor_cells,
        compute_time_s=compute_time_s,
        leg_lengths_m=tuple(leg_lengths),
        leg_times_s=tuple(leg_times),
        max_cell_revisit_s=float(seen_periods.max()) if seen_periods.size else 0.0,
        mean_cell_revisit_s=float(seen_periods.mean()) if seen_periods.size else 0.0,
        driven_length_m=driven,
        path_turning_rad=turning,
        zones=zone_metrics,
    )
    return metrics, seen


def metrics_to_dict(metrics: PlanMetrics) -> dict[str, Any]:
    """The ``"metrics"`` object of plan.json (all fields; coverage also in percent)."""
    out: dict[str, Any] = {}
    for name in metrics.__dataclass_fields__:
        value = getattr(metrics, name)
        if name == "zones":  # plans made with zones only: a plain plan.json stays as it was
            if value:
                out[name] = [asdict(zone) | {"coverage": zone.coverage} for zone in value]
            continue
        out[name] = list(value) if isinstance(value, tuple) else value
    out["coverage_percent"] = 100.0 * metrics.coverage
    return out


def evaluate_plan(plan_path: str | Path, map_path: str | Path | None = None) -> PlanMetrics:
    """Recompute every metric from a plan.json and its map, as an evaluator would.

    Only the waypoints, the sensor, the robot, the start and (for a zoned plan) the zones'
    cells of the file are used; the legs are recomputed as 8-connected shortest paths on the
    reachable cells (keeping out of the keepout areas) and coverage with the exact
    visibility rule. ``map_path`` defaults to the file's ``map.path``.
    """
    import json

    from fare_patrol.planner.free_space import compute_free_space
    from fare_patrol.planner.map_io import load_map

    plan_path = Path(plan_path)
    data = json.loads(plan_path.read_text())
    path = Path(map_path) if map_path is not None else Path(data["map"]["path"])
    if not path.is_absolute() and not path.exists():
        path = plan_path.parent / path
    grid = load_map(path)
    sensor = SensorModel.from_degrees(
        float(data["sensor"]["fov_deg"]), float(data["sensor"]["range_m"])
    )
    robot_data = data["robot"]
    robot = RobotModel(
        float(robot_data["radius_m"]),
        float(robot_data["v_lin_mps"]),
        float(robot_data["v_ang_radps"]),
    )
    start = data["start"]
    zone_map = _zones_of(data, grid.shape)
    free = compute_free_space(
        grid,
        robot.radius_m,
        Pose(float(start["x"]), float(start["y"]), float(start["yaw"])),
        keepout=None if zone_map is None else zone_map.keepout,
    )
    poses = [Pose(float(w["x"]), float(w["y"]), float(w["yaw"])) for w in data["waypoints"]]
    cells = [grid.world_to_cell((p.x_m, p.y_m)) for p in poses]
    for cell, pose in zip(cells, poses, strict=True):
        if not (grid.in_bounds(cell) and free.reachable[cell]):
            raise ValueError(
                f"{plan_path}: waypoint ({pose.x_m:.3f}, {pose.y_m:.3f}) is not reachable"
            )
    legs = loop_legs(free.reachable, [Cell(*c) for c in cells])
    metrics, _ = compute_metrics(free, poses, legs, sensor, robot, zones=zone_map)
    return metrics


def _zones_of(data: dict[str, Any], shape: tuple[int, int]) -> ZoneMap | None:
    """The zones' cells a zoned plan.json carries (``planner/plan_io.py``), else ``None``."""
    from fare_patrol.planner.zones import ZoneSpec, decode_cells, zone_map_from_cells

    raw = data.get("zones")
    if not isinstance(raw, dict):
        return None
    entries = []
    for kind, key in (("zone", "zones"), ("keepout", "keepout")):
        for item in raw.get(key, []):
            deadline = item.get("revisit_deadline_s")
            spec = ZoneSpec(
                str(item["name"]),
                "zone" if kind == "zone" else "keepout",
                revisit_deadline_s=None if deadline is None else float(deadline),
                weight=float(item.get("weight", 1.0)),
            )
            entries.append((spec, decode_cells(item["cells"], shape)))
    return zone_map_from_cells(shape, entries)
