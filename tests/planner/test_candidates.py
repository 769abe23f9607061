"""Candidate positions (lattice, frontier) and the scorer's footprints on hand-drawn maps."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from fare_patrol.planner.candidates import (
    compute_footprints,
    frontier_candidates,
    heading_angles,
    lane_geometry,
    lane_stops,
    lane_tour,
    lane_transit_costs,
    lanes_pay_off,
    lattice_candidates,
    lattice_spacing_cells,
    scoring_grid,
)
from fare_patrol.planner.free_space import compute_free_space
from fare_patrol.planner.grid import FREE, OCCUPIED, OccupancyGrid
from fare_patrol.planner.types import FreeSpace, SensorModel


def _box(rows: int, cols: int) -> np.ndarray:
    occ = np.full((rows, cols), FREE, dtype=np.int8)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = OCCUPIED
    return occ


def _free(occ: np.ndarray, res: float = 0.1, radius: float = 0.15) -> FreeSpace:
    return compute_free_space(OccupancyGrid(occ, res), radius)


def test_heading_angles() -> None:
    np.testing.assert_allclose(heading_angles(90.0), [0, math.pi / 2, math.pi, 3 * math.pi / 2])
    assert heading_angles(15.0).size == 24
    assert heading_angles(400.0).size == 1
    with pytest.raises(ValueError, match="heading_step_deg"):
        heading_angles(0.0)


def test_lattice_spacing_is_a_tenth_of_the_range_with_a_floor() -> None:
    free = _free(_box(40, 40))
    assert lattice_spacing_cells(free, SensorModel.from_degrees(90, 5.0)) == 5
    assert lattice_spacing_cells(free, SensorModel.from_degrees(90, 0.1)) == 2


def test_lattice_takes_the_most_open_reachable_cell_per_block() -> None:
    free = _free(_box(21, 21))
    cells = lattice_candidates(free, 10)
    assert len(cells) == 4  # the blocks holding only wall (row / col 20) get none
    for row, col in cells:
        br, bc = row // 10 * 10, col // 10 * 10
        block = np.where(
            free.reachable[br : br + 10, bc : bc + 10],
            free.clearance_m[br : br + 10, bc : bc + 10],
            -1.0,
        )
        assert free.clearance_m[row, col] == block.max()
    for row, col in cells:
        assert free.reachable[row, col]
    # every block with a reachable cell gets exactly one candidate
    blocks = {(r // 10, c // 10) for r, c in zip(*np.nonzero(free.reachable), strict=True)}
    assert len(cells) == len(blocks)
    # the candidate in the top-left block is the one farthest from the walls in it
    top_left = next(c for c in cells if c[0] < 10 and c[1] < 10)
    assert tuple(top_left) == (9, 9)


def test_narrow_corridor_keeps_its_centre_line() -> None:
    occ = np.full((9, 60), OCCUPIED, dtype=np.int8)
    occ[2:7, 1:59] = FREE  # 5 cells wide at 0.1 m: only the middle row is reachable
    free = _free(occ)
    cells = lattice_candidates(free, 10)
    assert len(cells) >= 5
    assert set(cells[:, 0].tolist()) == {4}


def test_frontier_candidates_lie_on_the_seen_unseen_boundary() -> None:
    free = _free(_box(20, 40))
    seen = np.zeros(free.grid.shape, dtype=bool)
    seen[:, :20] = True
    cells = frontier_candidates(free, seen, 2)
    assert len(cells) > 0
    assert set(cells[:, 1].tolist()) <= {19, 20}
    for row, col in cells:
        assert free.reachable[row, col]
    # nothing unseen: no boundary
    assert len(frontier_candidates(free, np.ones_like(seen), 2)) == 0


def test_open_room_footprint_is_the_exact_disk_and_sectors_split_it() -> None:
    free = _free(_box(41, 41))
    sensor = SensorModel.from_degrees(90.0, 1.0)  # 10 cells: no pooling
    scoring = scoring_grid(free, sensor)
    assert scoring.factor == 1
    headings = heading_angles(90.0)
    cells = np.array([[20, 20]], dtype=np.int32)
    fp = compute_footprints(scoring, cells, headings, sensor.fov_rad)
    assert fp is not None
    disk = fp.index[fp.offset[0] : fp.offset[1]]
    rows, cols = np.mgrid[-10:11, -10:11]
    # every floor cell within range except the position's own
    assert disk.size == int(np.count_nonzero(rows**2 + cols**2 <= 100)) - 1
    weight = scoring.weight.copy()
    gains = fp.all_gains(weight)[0]
    np.testing.assert_array_equal(gains, fp.gains(weight, 0))
    np.testing.assert_array_equal(gains, fp.gains_of(weight, np.array([0]))[0])
    # four quarter sectors tile the disk: each cell in exactly one (edges go one way)
    assert int(gains.sum()) == disk.size
    assert max(gains) - min(gains) <= 2 * 7  # differ by at most the diagonals on edges
    for h in range(4):
        assert fp.sector(0, h).size == gains[h]
        assert np.sum(weight[fp.sector(0, h)]) == gains[h]


def test_wall_hides_what_lies_behind_it() -> None:
    occ = _box(41, 41)
    occ[10:31, 25] = OCCUPIED
    free = _free(occ)
    sensor = SensorModel.from_degrees(360.0, 1.5)
    scoring = scoring_grid(free, sensor)
    fp = compute_footprints(scoring, np.array([[20, 20]], np.int32), heading_angles(90), 7.0)
    assert fp is not None
    seen = fp.index[fp.offset[0] : fp.offset[1]]
    r = seen // scoring.width - scoring.pad
    c = seen % scoring.width - scoring.pad
    assert np.any(c == 24)
    assert not np.any((c > 25) & (np.abs(r - 20) <= 3))  # straight behind the wall


def test_gains_follow_the_weights_left() -> None:
    free = _free(_box(30, 30))
    sensor = SensorModel.from_degrees(120.0, 1.2)
    scoring = scoring_grid(free, sensor)
    headings = heading_angles(30.0)
    cells = lattice_candidates(free, 4)
    fp = compute_footprints(scoring, cells, headings, sensor.fov_rad)
    assert fp is not None
    weight = scoring.weight.copy()
    weight[fp.sector(0, 3)] = 0
    table = fp.all_gains(weight)
    assert table[0, 3] == 0
    some = np.array([1, 3, 5], dtype=np.int64)
    np.testing.assert_array_equal(fp.gains_of(weight, some), table[some])
    for p in range(fp.count):
        for h in range(headings.size):
            assert table[p, h] == int(np.sum(weight[fp.sector(p, h)]))


def test_cancelled_scoring_returns_none() -> None:
    free = _free(_box(30, 30))
    sensor = SensorModel.from_degrees(90.0, 1.0)
    fp = compute_footprints(
        scoring_grid(free, sensor),
        lattice_candidates(free, 4),
        heading_angles(90.0),
        sensor.fov_rad,
        should_stop=lambda: True,
    )
    assert fp is None


# --- lanes (short-range sensors) -------------------------------------------------------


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
    free = _free(_box(42, 122), res=0.05)  # 6 m x 2 m room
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
    free = _free(_box(122, 42), res=0.05)  # 2 m x 6 m room: lanes along the columns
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
    occ = _box(66, 100)
    occ[1:40, 30:36] = OCCUPIED
    occ[30:65, 62:70] = OCCUPIED
    return _free(occ, res=0.05)


def test_lane_transit_costs_are_symmetric_and_price_turns() -> None:
    free = _free(_box(72, 122), res=0.05)  # 6 m x 3.5 m: three lanes along the rows
    lanes = lane_stops(free, SensorModel.from_degrees(58.4, 1.3), 0.3, 0.52)
    assert not lanes.vertical and int(lanes.lane.max()) + 1 == 3
    from fare_patrol.planner.candidates import _row_lanes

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
    from fare_patrol.planner.candidates import _row_lanes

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
    free = _free(occ, res=0.05, radius=0.0)
    lanes = lane_stops(free, SensorModel.from_degrees(58.4, 1.3), 0.3, 0.52)
    assert lanes.count == 0
