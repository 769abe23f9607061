"""The planner facade: occupancy map -> closed patrol loop (FaRe-CPP, ``docs/planner.md``).

``plan_patrol(grid, options)`` composes the stages, each a pure function::

    free_space.compute_free_space   inflate by the robot radius, keep the start's component
    selection.select_viewpoints     camera poses covering the floor (lattice or frontier)
    paths.geodesic_matrix           geodesic distances + path headings between the poses
    ordering.order_tour             local search + GRASP / ILS on the revisit time, picks yaws
    paths.loop_legs                 8-connected shortest legs, smoothed for driving
    metrics.compute_metrics         the evaluator's figures of the loop
    zoned.plan_with_zones           with ``zones=``: per-zone figures, the priority cycle

The first waypoint of the loop is the one geodesically nearest the start pose. Failures are
the typed errors of ``planner.errors``; ``should_stop`` cancels (``PlanningCancelled`` before
a loop exists; during ordering it ends the search with the best loop so far).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from fare_patrol.planner.errors import NoReachableFreeSpace, PlanningCancelled
from fare_patrol.planner.grid import Cell, OccupancyGrid, Pose
from fare_patrol.planner.headings import (
    fallback_to_selected_yaws,
    heading_options,
    reselect_yaws,
    waypoint_pose,
)
from fare_patrol.planner.metrics import compute_metrics
from fare_patrol.planner.paths import GeodesicMatrix, geodesic_matrix, loop_legs, loop_path_points
from fare_patrol.planner.types import (
    FreeSpace,
    PatrolPlan,
    PlanMetrics,
    PlanOptions,
    Viewpoint,
    Waypoint,
)

if TYPE_CHECKING:
    from fare_patrol.planner.ordering import Tour
    from fare_patrol.planner.zones import ZoneMap

__all__ = ["Progress", "plan_from_viewpoints", "plan_patrol"]

#: ``progress(stage, fraction)``: stage name ("free_space", "selection", "ordering",
#: "paths", "metrics") and the fraction of that stage done, in [0, 1].
Progress = Callable[[str, float], None]

DEFAULT_OPTIONS = PlanOptions()


def _check_stop(should_stop: Callable[[], bool] | None, stage: str) -> None:
    if should_stop is not None and should_stop():
        raise PlanningCancelled(f"planning cancelled during {stage}")


def plan_patrol(
    grid: OccupancyGrid,
    options: PlanOptions = DEFAULT_OPTIONS,
    *,
    should_stop: Callable[[], bool] | None = None,
    progress: Progress | None = None,
    zones: ZoneMap | None = None,
) -> PatrolPlan:
    """Plan the closed patrol loop of least revisit time that covers ``options.coverage_target``.

    ``zones`` (``planner.zones_file.load_zones``; cells of this grid, so an argument rather
    than an option): the loop keeps out of the keepout areas and repeats visits so that the
    zones meet their revisit deadlines (``planner/zoned.py``, ``docs/zones.md``).
    Raises ``StartNotNavigable``, ``NoReachableFreeSpace`` or ``PlanningCancelled``.
    """
    from fare_patrol.planner.free_space import compute_free_space, see_through_warning
    from fare_patrol.planner.selection import select_viewpoints

    started = time.perf_counter()
    report = progress if progress is not None else (lambda stage, fraction: None)
    report("free_space", 0.0)
    if zones is None:
        free = compute_free_space(grid, options.robot.radius_m, options.start)
    else:
        free = compute_free_space(
            grid, options.robot.radius_m, options.start, keepout=zones.keepout
        )
    report("free_space", 1.0)
    _check_stop(should_stop, "free space")
    selection = select_viewpoints(
        free,
        options,
        should_stop=should_stop,
        progress=lambda fraction: report("selection", float(fraction)),
    )
    report("selection", 1.0)
    _check_stop(should_stop, "selection")
    notes = [f"selection: {selection.strategy}, {selection.stop_reason}"]
    warning = see_through_warning(grid)
    warnings = () if warning is None else (warning,)
    viewpoints, initial_order = selection.viewpoints, selection.initial_order
    if zones is not None and zones.has_coverage_targets:
        from fare_patrol.planner.zone_cover import cover_zones

        cover = cover_zones(free, selection, zones, options)
        viewpoints, initial_order = cover.viewpoints, cover.initial_order
        notes.extend(cover.notes)
    plan = plan_from_viewpoints(
        free,
        viewpoints,
        options,
        should_stop=should_stop,
        progress=progress,
        started_s=started,
        notes=notes,
        initial_order=initial_order,
    )
    plan = replace(plan, warnings=warnings)
    if zones is None:
        return plan
    from fare_patrol.planner.zoned import plan_with_zones

    return plan_with_zones(plan, free, zones, should_stop=should_stop, started_s=started)


def _start_pose(free: FreeSpace, options: PlanOptions) -> Pose:
    if options.start is not None:
        return Pose(*options.start)
    point = free.grid.cell_to_world(free.start)
    return Pose(point.x_m, point.y_m, 0.0)


def plan_from_viewpoints(
    free: FreeSpace,
    viewpoints: Sequence[Viewpoint],
    options: PlanOptions = DEFAULT_OPTIONS,
    *,
    should_stop: Callable[[], bool] | None = None,
    progress: Progress | None = None,
    started_s: float | None = None,
    notes: Sequence[str] = (),
    initial_order: Sequence[int] | None = None,
) -> PatrolPlan:
    """Order ``viewpoints`` into a loop, choose their yaws, build the path and the metrics.

    Every viewpoint must lie on ``free.reachable`` (``NoReachableFreeSpace`` otherwise).
    ``initial_order`` (indices into ``viewpoints``, a permutation; ``Selection.initial_order``)
    is handed to the ordering as one more construction; ``ValueError`` if it is not a
    permutation.
    """
    started = time.perf_counter() if started_s is None else started_s
    report = progress if progress is not None else (lambda stage, fraction: None)
    grid = free.grid
    start = _start_pose(free, options)
    _check_viewpoints(free, viewpoints)
    cells = [Cell(int(vp.cell[0]), int(vp.cell[1])) for vp in viewpoints]
    options_rad = [heading_options(vp) for vp in viewpoints]
    report("ordering", 0.0)
    tour, geo = _order(free, cells, options_rad, options, should_stop, initial_order)
    report("ordering", 1.0)
    report("paths", 0.0)
    ordered_cells = [cells[k] for k in tour.order]
    order = list(tour.order)
    hints = geo.dist_m[order, np.roll(order, -1)] / grid.resolution_m
    legs = loop_legs(free.reachable, ordered_cells, hints.tolist())
    report("paths", 1.0)
    # the exact legs may leave a waypoint at another heading than the coarse geodesics
    # said: pick each yaw again from its options against the exact headings
    yaws, sightings = reselect_yaws(
        free,
        ordered_cells,
        [options_rad[k] for k in tour.order],
        [float(viewpoints[k].yaw_rad) for k in tour.order],
        legs,
        list(tour.yaw_rad),
        options,
    )
    poses = [waypoint_pose(grid, c, y) for c, y in zip(ordered_cells, yaws, strict=True)]
    report("metrics", 0.0)
    path_m, path_index = loop_path_points(grid, legs)
    metrics, seen = compute_metrics(
        free,
        poses,
        legs,
        options.sensor,
        options.robot,
        driven_path_m=path_m,
        sightings=sightings,
    )
    fallback = fallback_to_selected_yaws(
        free, viewpoints, tour.order, legs, options, metrics.coverage, path_m
    )
    if fallback is not None:
        poses, metrics, seen = fallback
    metrics = _with_compute_time(metrics, time.perf_counter() - started)
    report("metrics", 1.0)
    seen.flags.writeable = False
    path_m.flags.writeable = False
    return PatrolPlan(
        grid=grid,
        options=options,
        start=start,
        waypoints=tuple(Waypoint(p.x_m, p.y_m, p.yaw_rad) for p in poses),
        path_m=path_m,
        waypoint_path_index=path_index,
        seen=seen,
        metrics=metrics,
        notes=(*notes, *_ordering_notes(tour, geo.factor, grid.resolution_m)),
    )


def _check_viewpoints(free: FreeSpace, viewpoints: Sequence[Viewpoint]) -> None:
    grid = free.grid
    if not viewpoints:
        raise NoReachableFreeSpace(f"{grid.source}: no viewpoint was selected")
    for vp in viewpoints:
        if not (grid.in_bounds(vp.cell) and free.reachable[vp.cell]):
            raise NoReachableFreeSpace(
                f"{grid.source}: viewpoint {tuple(vp.cell)} is not in the reachable free space"
            )


def _order(
    free: FreeSpace,
    cells: Sequence[Cell],
    options_rad: Sequence[Sequence[float]],
    options: PlanOptions,
    should_stop: Callable[[], bool] | None,
    initial_order: Sequence[int] | None,
) -> tuple[Tour, GeodesicMatrix]:
    """The geodesics between the waypoints and the ordering's loop over them.

    The loop starts at the waypoint geodesically nearest the start cell.
    """
    from fare_patrol.planner.ordering import order_tour, tour_cost

    grid = free.grid
    n = len(cells)
    # the start cell rides along as an extra source: its row gives "nearest to the start"
    geo = geodesic_matrix(
        free.reachable,
        [*cells, free.start],
        resolution_m=grid.resolution_m,
        origin_yaw_rad=grid.origin.yaw_rad,
    )
    cost = tour_cost(
        geo.dist_m[:n, :n],
        geo.arrive_rad[:n, :n],
        geo.depart_rad[:n, :n],
        options_rad,
        v_lin_mps=options.robot.v_lin_mps,
        v_ang_radps=options.robot.v_ang_radps,
    )
    tour = order_tour(
        cost,
        rng=np.random.default_rng(options.seed),
        should_stop=should_stop,
        time_budget_s=options.time_budget_s,
        alpha=options.grasp_alpha,
        iterations=options.grasp_iterations,
        first=int(np.argmin(geo.dist_m[n, :n])),
        initial=initial_order,
    )
    return tour, geo


def _ordering_notes(tour: Tour, factor: int, resolution_m: float) -> tuple[str, ...]:
    bound = (
        f", no order below {tour.lower_bound_s:.1f} s (assignment bound)"
        if math.isfinite(tour.lower_bound_s)
        else ""
    )
    return (
        f"ordering: {tour.iterations} constructions, {tour.stop_reason}; "
        f"{tour.time_s:.1f} s on the geodesic estimate{bound}",
        f"geodesics at {factor} x {resolution_m:g} m",
    )


def _with_compute_time(metrics: PlanMetrics, seconds: float) -> PlanMetrics:
    return replace(metrics, compute_time_s=seconds)
