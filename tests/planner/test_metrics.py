"""Metric definitions on hand-built loops: length, rotation, revisit, per-place periods."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fare_patrol.planner.free_space import compute_free_space
from fare_patrol.planner.grid import FREE, OCCUPIED, Cell, OccupancyGrid, Pose
from fare_patrol.planner.metrics import (
    cell_revisit_periods,
    compute_metrics,
    loop_rotation,
    polyline_turning_rad,
)
from fare_patrol.planner.paths import loop_legs
from fare_patrol.planner.types import RobotModel, SensorModel
from fare_patrol.planner.visibility import Window


def room(rows: int = 30, cols: int = 40) -> OccupancyGrid:
    occ = np.full((rows, cols), FREE, dtype=np.int8)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = OCCUPIED
    return OccupancyGrid(occ, 0.1)


def test_square_loop_length_and_rotation() -> None:
    grid = room()
    free = compute_free_space(grid, 0.15)
    cells = [Cell(5, 5), Cell(5, 25), Cell(20, 25), Cell(20, 5)]
    legs = loop_legs(free.reachable, cells)
    assert sum(leg.length_cells for leg in legs) == pytest.approx(70.0)
    # yaws along the outgoing leg: E, S (-pi/2), W, N -> each waypoint turns pi/2 once
    yaws = [0.0, -math.pi / 2, math.pi, math.pi / 2]
    rot = loop_rotation(grid, legs, yaws)
    assert rot.turn_out_rad == pytest.approx((0.0,) * 4)
    assert rot.turn_in_rad == pytest.approx((math.pi / 2,) * 4)
    poses = [Pose(*grid.cell_to_world(c), y) for c, y in zip(cells, yaws, strict=True)]
    robot = RobotModel()
    metrics, seen = compute_metrics(free, poses, legs, SensorModel(), robot)
    assert metrics.length_m == pytest.approx(7.0)
    assert metrics.rotation_rad == pytest.approx(2 * math.pi)
    assert metrics.revisit_time_s == pytest.approx(7.0 / 0.3 + 2 * math.pi / 0.52)
    assert sum(metrics.leg_times_s) == pytest.approx(metrics.revisit_time_s)
    assert metrics.floor_cells == 28 * 38
    assert metrics.coverage == pytest.approx(seen.sum() / (28 * 38))
    assert 0 < metrics.mean_cell_revisit_s <= metrics.max_cell_revisit_s <= metrics.revisit_time_s


def test_cell_revisit_periods_cyclic_gaps() -> None:
    a = Window(0, 0, np.array([[True, True, False]]))
    b = Window(0, 0, np.array([[True, False, False]]))
    periods = cell_revisit_periods([a, b], [0.0, 3.0], 10.0, (1, 3))
    # cell 0 seen at 0 and 3: gaps 3 and 7; cell 1 only at 0: whole period; cell 2 never
    assert periods[0, 0] == pytest.approx(7.0)
    assert periods[0, 1] == pytest.approx(10.0)
    assert math.isnan(periods[0, 2])


def test_polyline_turning() -> None:
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]], dtype=float)
    assert polyline_turning_rad(square) == pytest.approx(2 * math.pi)
    assert polyline_turning_rad(np.array([[0, 0], [1, 0], [2, 0]], dtype=float)) == 0.0
