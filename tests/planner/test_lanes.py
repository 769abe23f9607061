"""The lane sweep of short-range sensors: when it pays, its geometry, the lanes and their tour."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from fare_patrol.planner.grid import FREE, OCCUPIED
from fare_patrol.planner.lanes import (
    lane_geometry,
    lane_stops,
    lane_tour,
    lane_transit_costs,
    lanes_pay_off,
)
from fare_patrol.planner.types import FreeSpace, SensorModel
from tests.helpers.maps import free_space_of, walled_box


def test_lanes_pay_off_only_for_short_narrow_sensors() -> None:
    assert lanes_pay_off(SensorModel.from_degrees(58.4, 1.3), 0.3, 0.52)
    assert not lanes_pay_off(SensorModel.from_degrees(90.0, 5.0), 0.3, 0.52)
    assert not lanes_pay_off(SensorModel.from_degrees(180.0, 1.3), 0.3, 0.52)
    # a slow robot turning fast makes rotation cheap: no lanes
    assert not lanes_pay_off(SensorModel.from_degrees(58.4, 1.3), 0.1, 2.0)


def test_lane_geometry_follows_the_sector_width() -> None:
    # half-width 1.3 sin(29.2 deg) = 0.634 m; 1.8 of it = 1.14 m = 23 cells; 0.2 * 1.3 = 0.26 m
    assert lane_geometry(SensorModel.from_degrees(58.4, 1.3), 0.05) == (23, 5)
    assert lane_geometry(SensorModel.from_degrees(10.0, 0.2), 0.1) == (2, 1)


def test_lanes_run_along_the_long_side_and_alternate() -> None:
    free = free_space_of(walled_box(42, 122), resolution_m=0.05)  # 6 m x 2 m room
    lanes = lane_stops(free, SensorModel.from_degrees(58.4, 1.3), 0.3, 0.52)
    assert not lanes.vertical
    assert lanes.count > 0
    assert free.reachable[lanes.cells[:, 0], lanes.cells[:, 1]].all()
    directions = set()
    for k in np.unique(lanes.lane):
        stops = lanes.cells[lanes.lane == k]
        yaw = lanes.yaw_rad[lanes.lane == k]
        assert np.all(yaw == yaw[0])
        assert yaw[0] in (0.0, math.pi)
        directions.add(float(yaw[0]))
        # stops advance along the lane in the direction they look, ``step`` apart (the
        # first gap, to the global stop grid, between half a step and 1.5 steps)
        step = np.diff(stops[:, 1]) * (1 if yaw[0] == 0.0 else -1)
        assert np.all(step[1:] == lanes.step_cells)
        assert lanes.step_cells // 2 <= step[0] <= 1.5 * lanes.step_cells
        assert np.all(stops[:, 0] == stops[0, 0])
    assert directions == {0.0, math.pi}


def test_lanes_turn_with_the_room() -> None:
    free = free_space_of(
        walled_box(122, 42), resolution_m=0.05
    )  # 2 m x 6 m room: lanes along the columns
    lanes = lane_stops(free, SensorModel.from_degrees(58.4, 1.3), 0.3, 0.52)
    assert lanes.vertical
    assert set(lanes.yaw_rad.tolist()) == {math.pi / 2.0, -math.pi / 2.0}
    # looking "south" (grid yaw -pi/2) means walking to larger rows
    south = lanes.cells[(lanes.yaw_rad < 0) & (lanes.lane == lanes.lane[lanes.yaw_rad < 0][0])]
    assert np.all(np.diff(south[:, 0]) > 0)


def _tour_cost(cost: np.ndarray, tour: list[tuple[int, bool]]) -> float:
    ends = [(2 * k, 2 * k + 1) if forward else (2 * k + 1, 2 * k) for k, forward in tour]
    return sum(float(cost[ends[i][1], ends[(i + 1) % len(ends)][0]]) for i in range(len(ends)))


def _room_with_pillars() -> FreeSpace:
    # 5 m x 3.3 m at 5 cm, two walls that cut lanes: six lanes of unequal length
    occ = walled_box(66, 100)
    occ[1:40, 30:36] = OCCUPIED
    occ[30:65, 62:70] = OCCUPIED
    return free_space_of(occ, resolution_m=0.05)


def test_lane_transit_costs_are_symmetric_and_price_turns() -> None:
    free = free_space_of(
        walled_box(72, 122), resolution_m=0.05
    )  # 6 m x 3.5 m: three lanes along the rows
    lanes = lane_stops(free, SensorModel.from_degrees(58.4, 1.3), 0.3, 0.52)
    assert not lanes.vertical and int(lanes.lane.max()) + 1 == 3
    from fare_patrol.planner.lanes import _row_lanes

    found = _row_lanes(np.asarray(free.reachable), 23, 5, 5)
    cost = lane_transit_costs(np.asarray(free.reachable), found, False, 0.05, 0.3, 0.52)
    np.testing.assert_allclose(cost, cost.T)
    # from the east end of lane 0 (driven east) into lane 1 driven west: a U-turn, pi in all
    u_turn = cost[1, 3]
    shift_m = abs(float(found[1][1][-1] - found[0][1][-1])) * 0.05
    assert u_turn == pytest.approx(shift_m / 0.3 + math.pi / 0.52, rel=0.05)
    # into lane 1 driven east from its west end instead: the robot drives back across
    assert cost[1, 2] > u_turn + 4.0 / 0.3


def test_lane_tour_is_optimal_on_a_small_room() -> None:
    free = _room_with_pillars()
    from fare_patrol.planner.lanes import _row_lanes

    found = _row_lanes(np.asarray(free.reachable), 23, 5, 5)
    assert len(found) == 6
    cost = lane_transit_costs(np.asarray(free.reachable), found, False, 0.05, 0.3, 0.52)
    tour = lane_tour(cost)
    assert sorted(k for k, _ in tour) == list(range(len(found)))
    best = math.inf
    rest = list(range(1, len(found)))
    for order in itertools.permutations(rest):
        for directions in itertools.product((True, False), repeat=len(rest)):
            candidate = [(0, True), *zip(order, directions, strict=True)]
            best = min(best, _tour_cost(cost, candidate))
    assert _tour_cost(cost, tour) == pytest.approx(best)


def test_lane_stops_follow_the_lane_tour() -> None:
    free = _room_with_pillars()
    lanes = lane_stops(free, SensorModel.from_degrees(58.4, 1.3), 0.3, 0.52)
    for k in np.unique(lanes.lane):
        stops = lanes.cells[lanes.lane == k]
        yaw = lanes.yaw_rad[lanes.lane == k]
        # each lane in one direction, its stops advancing the way they look
        assert np.all(yaw == yaw[0])
        along = np.diff(stops[:, 0] if lanes.vertical else stops[:, 1])
        forward = yaw[0] in (0.0, -math.pi / 2.0)
        assert np.all(along > 0) if forward else np.all(along < 0)


def test_no_lanes_without_reachable_space() -> None:
    occ = np.full((10, 10), OCCUPIED, dtype=np.int8)
    occ[5, 5] = FREE
    free = free_space_of(occ, resolution_m=0.05, radius_m=0.0)
    lanes = lane_stops(free, SensorModel.from_degrees(58.4, 1.3), 0.3, 0.52)
    assert lanes.count == 0
