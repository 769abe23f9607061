"""Camera yaws of an ordered loop, chosen again against the exact legs (docs/planner.md).

The ordering stage picks each waypoint's yaw from its heading options against the coarse
geodesic headings. Once the exact legs exist, ``reselect_yaws`` picks each yaw again from
the same options against the legs' real arrival and departure headings (the choice at one
waypoint is independent of the others once the order is fixed), then ``repair_yaws`` gives
back selected yaws, one at a time, while the chosen yaws together see less than the
coverage target (each option keeps the target alone, not necessarily all together).
``fallback_to_selected_yaws`` is the last resort: all selected yaws, if they see more.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from fare_patrol.planner.grid import Cell, OccupancyGrid, Pose
from fare_patrol.planner.metrics import (
    LoopRotation,
    best_yaws,
    compute_metrics,
    loop_rotation,
    pose_sightings,
)
from fare_patrol.planner.paths import Leg
from fare_patrol.planner.types import FreeSpace, PlanMetrics, PlanOptions, Viewpoint
from fare_patrol.planner.visibility import Window

__all__ = [
    "fallback_to_selected_yaws",
    "heading_options",
    "repair_yaws",
    "reselect_yaws",
    "waypoint_pose",
]


def heading_options(vp: Viewpoint) -> tuple[float, ...]:
    """The yaws the ordering may give ``vp``: its heading options, its own yaw first if absent."""
    options = tuple(float(y) for y in vp.heading_options)
    if not any(math.isclose(y, vp.yaw_rad, abs_tol=1e-12) for y in options):
        options = (float(vp.yaw_rad), *options)
    return options


def waypoint_pose(grid: OccupancyGrid, cell: Cell, yaw_rad: float) -> Pose:
    """The map-frame pose of a waypoint at the centre of ``cell`` looking along ``yaw_rad``."""
    point = grid.cell_to_world(cell)
    return Pose(point.x_m, point.y_m, yaw_rad)


def reselect_yaws(
    free: FreeSpace,
    cells: Sequence[Cell],
    options_rad: Sequence[Sequence[float]],
    selected_yaws: Sequence[float],
    legs: Sequence[Leg],
    tour_yaws: Sequence[float],
    options: PlanOptions,
) -> tuple[list[float], list[Window]]:
    """Per waypoint of the loop (in loop order) its yaw and the window of cells it sees.

    ``cells``, ``options_rad`` (the yaws each may take), ``selected_yaws`` (the selection's
    own) and ``tour_yaws`` (the ordering's choice) are in loop order; leg ``k`` runs from
    waypoint ``k`` to ``k + 1``. Each yaw is the best option against the legs' headings,
    then repaired toward the selected yaws while coverage is below the target.
    """
    grid = free.grid
    rotation = loop_rotation(grid, legs, list(tour_yaws))
    yaws = best_yaws(rotation, options_rad)
    poses = [waypoint_pose(grid, c, y) for c, y in zip(cells, yaws, strict=True)]
    sightings = pose_sightings(grid, poses, options.sensor)
    return repair_yaws(free, cells, yaws, list(selected_yaws), sightings, rotation, options)


_REPAIR_MAX_STEPS = 64


def repair_yaws(
    free: FreeSpace,
    cells: Sequence[Cell],
    yaws: list[float],
    selected_yaws: list[float],
    sightings: list[Window],
    rotation: LoopRotation,
    options: PlanOptions,
) -> tuple[list[float], list[Window]]:
    """Give back selected yaws, one at a time, until the loop sees the coverage target.

    Each heading option keeps the target when swapped in alone, but several swaps together
    can lose it. Greedy repair: revert the waypoint whose selected yaw regains the most
    unseen floor per radian of extra turning, until the target is met (at most
    ``_REPAIR_MAX_STEPS`` reverts; ``fallback_to_selected_yaws`` is the last resort).
    """
    floor = np.asarray(free.floor, dtype=bool)
    floor_cells = int(floor.sum())
    need = math.ceil(options.coverage_target * floor_cells - 1e-9)
    counts = np.zeros(floor.shape, dtype=np.int32)

    def on_floor(window: Window) -> tuple[tuple[slice, slice], NDArray[np.bool_]]:
        rows, cols = window.shape
        box = (
            slice(window.row0, window.row0 + rows),
            slice(window.col0, window.col0 + cols),
        )
        return box, window.mask & floor[box]

    for window in sightings:
        box, mask = on_floor(window)
        counts[box] += mask
    seen = int((counts > 0).sum())
    changed = [k for k, (a, b) in enumerate(zip(yaws, selected_yaws, strict=True)) if a != b]
    if seen >= need or not changed:
        return yaws, sightings
    grid = free.grid
    back = pose_sightings(
        grid, [waypoint_pose(grid, cells[k], selected_yaws[k]) for k in changed], options.sensor
    )
    alternative = dict(zip(changed, back, strict=True))
    yaws, sightings = list(yaws), list(sightings)

    def turn(k: int, yaw: float) -> float:
        return _turn_rad(rotation.arrive_rad[k], yaw) + _turn_rad(yaw, rotation.depart_rad[k])

    for _ in range(_REPAIR_MAX_STEPS):
        best, best_score = -1, 0.0
        for k in alternative:
            box, new = on_floor(alternative[k])
            box_old, old = on_floor(sightings[k])
            if box != box_old:  # both are the visible disk around one cell: never
                continue
            here = counts[box]
            # regained: unseen cells the selected yaw sees; lost: cells only the current
            # yaw sees that the selected one does not
            net = int((new & (here == 0)).sum()) - int((old & ~new & (here == 1)).sum())
            if net <= 0:
                continue
            score = net / (1e-6 + max(0.0, turn(k, selected_yaws[k]) - turn(k, yaws[k])))
            if score > best_score:
                best, best_score = k, score
        if best < 0:
            break
        box_old, old = on_floor(sightings[best])
        counts[box_old] -= old
        box_new, new = on_floor(alternative.pop(best))
        counts[box_new] += new
        sightings[best] = back[changed.index(best)]
        yaws[best] = selected_yaws[best]
        seen = int((counts > 0).sum())
        if seen >= need or not alternative:
            break
    return yaws, sightings


def _turn_rad(a: float, b: float) -> float:
    if math.isnan(a) or math.isnan(b):
        return 0.0
    return abs((b - a + math.pi) % (2.0 * math.pi) - math.pi)


def fallback_to_selected_yaws(
    free: FreeSpace,
    viewpoints: Sequence[Viewpoint],
    order: Sequence[int],
    legs: Sequence[Leg],
    options: PlanOptions,
    coverage: float,
    path_m: NDArray[np.float64],
) -> tuple[list[Pose], PlanMetrics, NDArray[np.bool_]] | None:
    """Swapping several yaws at once can cost coverage; then keep the selected yaws."""
    grid = free.grid
    selected_yaws = [float(viewpoints[k].yaw_rad) for k in order]
    poses = [
        waypoint_pose(grid, Cell(int(viewpoints[k].cell[0]), int(viewpoints[k].cell[1])), y)
        for k, y in zip(order, selected_yaws, strict=True)
    ]
    if coverage >= options.coverage_target - 1e-12:
        return None
    metrics, seen = compute_metrics(
        free, poses, legs, options.sensor, options.robot, driven_path_m=path_m
    )
    if metrics.coverage <= coverage:
        return None
    return poses, metrics, seen
