"""planner.nearest: the waypoint to resume at is the nearest by path length, not straight line."""

from __future__ import annotations

import math

import numpy as np

from fare_patrol.planner.free_space import compute_free_space
from fare_patrol.planner.grid import OccupancyGrid, Point, Pose
from fare_patrol.planner.nearest import GeodesicNearest
from fare_patrol.planner.pipeline import plan_from_viewpoints
from fare_patrol.planner.types import PatrolPlan, PlanOptions, SensorModel, Viewpoint


def walled_room() -> OccupancyGrid:
    occupancy = np.zeros((40, 40), np.int8)
    occupancy[0, :] = occupancy[-1, :] = occupancy[:, 0] = occupancy[:, -1] = 100
    occupancy[20, 0:34] = 100  # a wall across the room, open at its right end
    return OccupancyGrid(occupancy, 0.1)


def index_of(plan: PatrolPlan, x_m: float, y_m: float) -> int:
    """The waypoint of ``plan`` at ``(x_m, y_m)`` (the closest one)."""
    waypoints = plan.waypoints
    return min(
        range(len(waypoints)),
        key=lambda i: math.hypot(waypoints[i].x_m - x_m, waypoints[i].y_m - y_m),
    )


def test_the_nearest_waypoint_is_nearest_by_path_not_straight_line() -> None:
    grid = walled_room()
    options = PlanOptions(sensor=SensorModel.from_degrees(90.0, 1.0), start=Pose(0.5, 1.5, 0.0))
    free = compute_free_space(grid, options.robot.radius_m, options.start)
    # from (0.5, 1.8) the first place is 0.6 m away through the wall, the second 1.5 m away
    places = ((0.5, 2.4), (2.0, 1.5))
    cells = [grid.world_to_cell(Point(x_m, y_m)) for x_m, y_m in places]
    plan = plan_from_viewpoints(free, [Viewpoint(cell, 0.0, 1) for cell in cells], options)
    nearest = GeodesicNearest(plan)
    assert nearest(0.5, 1.8) == index_of(plan, *places[1])
    assert nearest(0.5, 2.6) == index_of(plan, *places[0])  # beyond the wall: the other way
    assert nearest(-5.0, -5.0) is None  # off the map: the caller falls back to Euclidean
    assert nearest.calls == 3 and nearest.failures == 0
