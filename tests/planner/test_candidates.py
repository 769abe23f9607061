"""Candidate positions (lattice, frontier) and the scorer's footprints on hand-drawn maps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fare_patrol.planner.candidates import (
    compute_footprints,
    frontier_candidates,
    heading_angles,
    lattice_candidates,
    lattice_spacing_cells,
    scoring_grid,
)
from fare_patrol.planner.grid import FREE, OCCUPIED
from fare_patrol.planner.types import SensorModel
from tests.helpers.maps import free_space_of, walled_box


def test_heading_angles() -> None:
    np.testing.assert_allclose(heading_angles(90.0), [0, math.pi / 2, math.pi, 3 * math.pi / 2])
    assert heading_angles(15.0).size == 24
    assert heading_angles(400.0).size == 1
    with pytest.raises(ValueError, match="heading_step_deg"):
        heading_angles(0.0)


def test_lattice_spacing_is_a_tenth_of_the_range_with_a_floor() -> None:
    free = free_space_of(walled_box(40, 40))
    assert lattice_spacing_cells(free, SensorModel.from_degrees(90, 5.0)) == 5
    assert lattice_spacing_cells(free, SensorModel.from_degrees(90, 0.1)) == 2


def test_lattice_takes_the_most_open_reachable_cell_per_block() -> None:
    free = free_space_of(walled_box(21, 21))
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
    free = free_space_of(occ)
    cells = lattice_candidates(free, 10)
    assert len(cells) >= 5
    assert set(cells[:, 0].tolist()) == {4}


def test_frontier_candidates_lie_on_the_seen_unseen_boundary() -> None:
    free = free_space_of(walled_box(20, 40))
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
    free = free_space_of(walled_box(41, 41))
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
    occ = walled_box(41, 41)
    occ[10:31, 25] = OCCUPIED
    free = free_space_of(occ)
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
    free = free_space_of(walled_box(30, 30))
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


def test_restricted_footprints_score_like_the_full_ones_while_weights_fall() -> None:
    occ = walled_box(40, 40)
    occ[10:30, 20] = OCCUPIED
    free = free_space_of(occ)
    sensor = SensorModel.from_degrees(90.0, 1.5)
    scoring = scoring_grid(free, sensor)
    headings = heading_angles(15.0)
    fp = compute_footprints(scoring, lattice_candidates(free, 3), headings, sensor.fov_rad)
    assert fp is not None
    rng = np.random.default_rng(3)
    weight = np.where(rng.random(scoring.weight.size) < 0.2, scoring.weight, 0).astype(np.int32)
    positions = np.array(sorted({1, 2, 3, 7, 8, fp.count - 1}), dtype=np.int64)
    restricted = fp.restricted(positions, weight)
    assert restricted.index.size < fp.index[fp.offset[1] : fp.offset[4]].size * 2
    np.testing.assert_array_equal(restricted.gains(weight), fp.gains_of(weight, positions))
    lower = np.where(rng.random(weight.size) < 0.5, weight, 0).astype(np.int32)
    np.testing.assert_array_equal(restricted.gains(lower), fp.gains_of(lower, positions))
    assert fp.restricted(np.zeros(0, dtype=np.int64), weight).gains(weight).shape == (
        0,
        headings.size,
    )


def test_cancelled_scoring_returns_none() -> None:
    free = free_space_of(walled_box(30, 30))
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
