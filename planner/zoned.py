"""A plain patrol loop + zones -> the zoned plan (``docs/zones.md``).

``plan_with_zones(plan, free, zone_map)`` is the last stage of ``plan_patrol`` when zones are
given (``free`` already keeps the robot out of the keepout areas, so the plain loop's stops
and legs avoid them):

* without a zone deadline the plan is the plain loop, its metrics gaining each zone's
  figures (``zone_metrics.zone_figures`` on the loop's own leg times);
* with deadlines, ``priority.schedule_visits`` builds the closed sequence of stops, aiming
  at ``DEADLINE_MARGIN`` under each deadline, on estimated times (geodesics for the pairs
  the loop does not drive, the loop's exact leg times for the pairs it does); the legs the
  sequence uses are then computed exactly and the schedule is redone with their exact
  times, at most ``priority.ROUNDS`` times, keeping the best sequence by its exact score.
  The plan's waypoints are that sequence (a stop visited twice appears twice), its legs,
  path and metrics the exact ones, and ``PatrolPlan.zones.stop_index`` says which
  waypoints are the same stop.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from fare_patrol.planner.grid import Cell
from fare_patrol.planner.metrics import (
    compute_metrics,
    loop_rotation,
    polyline_turning_rad,
    pose_sightings,
)
from fare_patrol.planner.paths import (
    Leg,
    choose_factor,
    geodesic_matrix,
    leg_between,
    loop_path_points,
)
from fare_patrol.planner.priority import (
    ROUNDS,
    Schedule,
    ZoneDemand,
    schedule_visits,
    score_sequence,
)
from fare_patrol.planner.types import FreeSpace, PatrolPlan
from fare_patrol.planner.visibility import Window
from fare_patrol.planner.zone_metrics import compress, zone_figures, zone_sightings
from fare_patrol.planner.zones import ZoneMap, ZonePlan

__all__ = ["DEADLINE_MARGIN", "plan_with_zones"]

_ESTIMATE_BLOCK_M = 0.2  # geodesic estimate on blocks of about this size
#: The schedule aims at this much under each deadline: its times (travel at v_lin, turns at
#: the waypoints and at path vertices, ``_exact_times``) leave out that a robot accelerates.
#: Figures and lateness are always reported against the deadline itself.
DEADLINE_MARGIN = 0.02


def _on_floor(windows: Sequence[Window], floor: NDArray[np.bool_]) -> list[Window]:
    out = []
    for window in windows:
        rows, cols = window.shape
        box = floor[window.row0 : window.row0 + rows, window.col0 : window.col0 + cols]
        out.append(Window(window.row0, window.col0, window.mask & box))
    return out


def _stop_index(sequence: Sequence[int]) -> tuple[int, ...]:
    """Stops renumbered in order of first visit."""
    numbers: dict[int, int] = {}
    return tuple(numbers.setdefault(stop, len(numbers)) for stop in sequence)


class _Legs:
    """Exact legs between stops, computed once per ordered pair."""

    def __init__(self, free: FreeSpace, cells: Sequence[Cell], hints: NDArray[np.float64]):
        self.free = free
        self.cells = cells
        self.hints = hints
        self.cache: dict[tuple[int, int], Leg] = {}

    def __call__(self, a: int, b: int) -> Leg:
        leg = self.cache.get((a, b))
        if leg is None:
            hint = float(self.hints[a, b]) if np.isfinite(self.hints[a, b]) else None
            leg = leg_between(
                self.free.reachable, self.cells[a], self.cells[b], length_hint_cells=hint
            )
            self.cache[(a, b)] = leg
        return leg

    def loop(self, sequence: Sequence[int]) -> list[Leg]:
        m = len(sequence)
        return [self(sequence[k], sequence[(k + 1) % m]) for k in range(m)]


def _estimated_edges(
    plan: PatrolPlan, free: FreeSpace, cells: Sequence[Cell]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Fixed-yaw times between all stops [s] and the geodesic lengths [cells] (leg hints)."""
    from fare_patrol.planner.ordering import edge_cost_s, tour_cost

    grid, robot = plan.grid, plan.options.robot
    # an estimate the exact legs correct: 0.2 m blocks are 4x cheaper than the ordering's
    # 0.1 m and keep corridors open (a block is open when any of its cells is)
    factor = choose_factor(int(np.count_nonzero(free.reachable)), len(cells), grid.resolution_m)
    geo = geodesic_matrix(
        free.reachable,
        list(cells),
        resolution_m=grid.resolution_m,
        origin_yaw_rad=grid.origin.yaw_rad,
        factor=max(factor, round(_ESTIMATE_BLOCK_M / grid.resolution_m)),
    )
    cost = tour_cost(
        geo.dist_m,
        geo.arrive_rad,
        geo.depart_rad,
        [[w.yaw_rad] for w in plan.waypoints],
        v_lin_mps=robot.v_lin_mps,
        v_ang_radps=robot.v_ang_radps,
    )
    edge = np.array(edge_cost_s(cost), dtype=np.float64)
    hints = geo.dist_m / grid.resolution_m
    n = len(cells)
    times, lengths = plan.metrics.leg_times_s, plan.metrics.leg_lengths_m
    if len(times) == n == len(lengths):  # the plain loop's own legs are known exactly
        for k in range(n):
            edge[k, (k + 1) % n] = times[k]
            hints[k, (k + 1) % n] = lengths[k] / grid.resolution_m  # a tight search crop
    return edge, hints


def _exact_times(plan: PatrolPlan, legs: Sequence[Leg], sequence: Sequence[int]) -> list[float]:
    """Per leg of the sequence its time as a robot drives it [s]: ``leg_times_s``' rule (the
    stops' yaws, travel at v_lin) plus the turns at the smoothed path's interior vertices.

    The paper's time model, which the figures report, leaves those vertex turns out; a robot
    that turns at a vertex before it drives on spends them, and on a loop with many short
    corner segments they are several per cent of the period (the simulator: 5.7 % on the
    zone site). The schedule promises deadlines, so it counts them.
    """
    robot = plan.options.robot
    yaws = [plan.waypoints[s].yaw_rad for s in sequence]
    rotation = loop_rotation(plan.grid, legs, yaws)
    m = len(sequence)
    res = plan.grid.resolution_m
    return [
        (
            rotation.turn_out_rad[k]
            + rotation.turn_in_rad[(k + 1) % m]
            + polyline_turning_rad(np.asarray(legs[k].smoothed, dtype=np.float64))
        )
        / robot.v_ang_radps
        + legs[k].length_cells * res / robot.v_lin_mps
        for k in range(m)
    ]


def _schedule(
    plan: PatrolPlan,
    free: FreeSpace,
    cells: Sequence[Cell],
    demands: Sequence[ZoneDemand],
    should_stop: Callable[[], bool] | None,
) -> tuple[Schedule, list[Leg], list[str]]:
    """The best exact schedule of ``ROUNDS`` (see the module docstring) and its legs."""
    edge, hints = _estimated_edges(plan, free, cells)
    legs_of = _Legs(free, cells, hints)
    exact: set[tuple[int, int]] = set()
    base = list(range(len(cells)))
    best: tuple[tuple[float, float, float], Schedule, list[Leg]] | None = None
    notes: list[str] = []
    budget_s = 1.0 + plan.options.time_budget_s
    for round_index in range(ROUNDS):
        schedule = schedule_visits(
            edge, demands, base, time_budget_s=budget_s, should_stop=should_stop
        )
        seq = schedule.sequence
        pairs = [(seq[k], seq[(k + 1) % len(seq)]) for k in range(len(seq))]
        legs = legs_of.loop(seq)
        known = all(pair in exact for pair in pairs)
        for pair, seconds in zip(pairs, _exact_times(plan, legs, seq), strict=True):
            edge[pair] = seconds
            exact.add(pair)
        score = score_sequence(edge, demands, seq)
        if best is None or score < best[0]:
            best = (score, schedule, legs)
        notes.append(
            f"priority round {round_index + 1}: {len(seq)} visits, {schedule.stop_reason}; "
            f"estimated period {schedule.period_s:.1f} s, exact {score[2]:.1f} s"
        )
        if known or (schedule.excess <= 0.0 and score[0] <= 0.0):
            break
    assert best is not None
    return best[1], best[2], notes


def plan_with_zones(
    plan: PatrolPlan,
    free: FreeSpace,
    zone_map: ZoneMap,
    *,
    should_stop: Callable[[], bool] | None = None,
    started_s: float | None = None,
) -> PatrolPlan:
    """``plan`` (the plain loop on ``free``, which honours the keepout) made for ``zone_map``.

    ``started_s`` (``time.perf_counter()`` at the start of planning) sets
    ``metrics.compute_time_s``. Pure: ``plan`` is not changed.
    """
    grid, options = plan.grid, plan.options
    stops = list(plan.waypoints)
    n = len(stops)
    cells = [grid.world_to_cell((w.x_m, w.y_m)) for w in stops]
    poses = [w.pose for w in stops]
    raw_windows = pose_sightings(grid, poses, options.sensor)
    floor = np.asarray(free.floor, dtype=bool)
    windows = _on_floor(raw_windows, floor)
    demands = [
        ZoneDemand(
            zone.name,
            zone.revisit_deadline_s * (1.0 - DEADLINE_MARGIN),
            zone.weight,
            compress(zone_sightings(np.asarray(zone.cells) & floor, windows))[0],
        )
        for zone in zone_map.zones
        if zone.revisit_deadline_s is not None
    ]
    elapsed = (lambda: time.perf_counter() - started_s) if started_s is not None else None
    if not demands or n < 2:
        times = np.concatenate(([0.0], np.cumsum(plan.metrics.leg_times_s[:-1])))[:n]
        figures = zone_figures(
            zone_map.zones, windows, times.tolist(), plan.metrics.revisit_time_s, floor
        )
        metrics = replace(plan.metrics, zones=figures)
        if elapsed is not None:
            metrics = replace(metrics, compute_time_s=elapsed())
        return replace(
            plan,
            metrics=metrics,
            notes=(*plan.notes, "zones: no revisit deadline, the plain loop"),
            zones=ZonePlan(zone_map, tuple(range(n))),
        )
    schedule, legs, notes = _schedule(plan, free, cells, demands, should_stop)
    seq = schedule.sequence
    seq_poses = [poses[s] for s in seq]
    path_m, path_index = loop_path_points(grid, legs)
    metrics, seen = compute_metrics(
        free,
        seq_poses,
        legs,
        options.sensor,
        options.robot,
        driven_path_m=path_m,
        sightings=[raw_windows[s] for s in seq],
        zones=zone_map,
    )
    if elapsed is not None:
        metrics = replace(metrics, compute_time_s=elapsed())
    for figure in metrics.zones:
        if figure.lateness is not None and figure.lateness > 1.0 + 1e-9:
            notes.append(
                f"zones: {figure.name!r} misses its deadline {figure.revisit_deadline_s:g} s by "
                f"{figure.miss_s:.1f} s (worst revisit {figure.worst_revisit_s:.1f} s, "
                f"lateness {figure.lateness:.3f})"
            )
    seen.flags.writeable = False
    path_m.flags.writeable = False
    return replace(
        plan,
        waypoints=tuple(stops[s] for s in seq),
        path_m=path_m,
        waypoint_path_index=path_index,
        seen=seen,
        metrics=metrics,
        notes=(*plan.notes, *notes),
        zones=ZonePlan(zone_map, _stop_index(seq)),
    )
