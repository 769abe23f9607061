"""Visibility kernel: exact values on hand-drawn maps and equality with the brute-force oracle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fare_patrol.planner.grid import FREE, OCCUPIED, Cell, OccupancyGrid, Pose
from fare_patrol.planner.types import SensorModel
from fare_patrol.planner.visibility import (
    Window,
    full_mask,
    sector_mask,
    seen_by_poses,
    seen_from_pose,
    visibility_oracle,
    visible_disk,
)


def _occ(rows: list[str]) -> np.ndarray:
    return np.array([[ch == "#" for ch in row] for row in rows], dtype=bool)


def _disk(occ: np.ndarray, center: tuple[float, float], range_cells: float) -> np.ndarray:
    return full_mask(visible_disk(occ, center, range_cells), occ.shape)


def test_open_room_sees_every_cell_in_range() -> None:
    occ = np.zeros((9, 9), dtype=bool)
    seen = _disk(occ, (4.5, 4.5), 3.0)
    rows, cols = np.mgrid[0:9, 0:9]
    # a centre exactly at the range is out (ties never count as seen)
    np.testing.assert_array_equal(seen, (rows - 4) ** 2 + (cols - 4) ** 2 < 9)


def test_diagonal_squeeze_blocks_only_when_both_corner_cells_occupied() -> None:
    both = _occ([".#..", "#...", "....", "...."])
    seen = _disk(both, (0.5, 0.5), 10.0)
    assert not seen[1, 1] and not seen[2, 2] and not seen[3, 3]
    assert not seen[0, 1] and not seen[1, 0]  # an occupied cell contains its centre: crossed
    one = _occ([".#..", "....", "....", "...."])
    seen = _disk(one, (0.5, 0.5), 10.0)
    assert seen[1, 1] and seen[2, 2] and seen[3, 3]
    assert not seen[0, 2] and not seen[0, 3]  # straight behind the wall cell


def test_wall_between_two_halves_with_a_gap() -> None:
    occ = _occ(["...#...", "...#...", ".......", "...#...", "...#..."])
    seen = _disk(occ, (0.5, 0.5), 20.0)
    # (3, 5) is seen through the exact corner (row 2, col 3) beside one wall cell
    expected = np.array(
        [
            [1, 1, 1, 0, 0, 0, 0],
            [1, 1, 1, 0, 0, 0, 0],
            [1, 1, 1, 1, 0, 0, 0],
            [1, 1, 1, 0, 0, 1, 0],
            [1, 1, 1, 0, 0, 0, 1],
        ],
        dtype=bool,
    )
    np.testing.assert_array_equal(seen, expected)
    np.testing.assert_array_equal(seen, visibility_oracle(occ, (0.5, 0.5), 20.0))


def test_unknown_does_not_block_and_world_pose_frame() -> None:
    cells = np.full((5, 9), FREE, dtype=np.int8)
    cells[:, 2] = -1  # an unknown column does not block
    cells[2, 6] = OCCUPIED
    grid = OccupancyGrid(cells, 0.5, Pose(10.0, -3.0, 0.0))
    centre = grid.cell_to_world(Cell(2, 4))
    east = seen_from_pose(grid, Pose(centre.x_m, centre.y_m, 0.0), SensorModel(math.pi / 2, 10.0))
    assert east[2, 5] and not east[2, 6] and not east[2, 7] and not east[2, 8]
    assert not east[:, :4].any()  # behind the camera
    assert not east[2, 4]  # its own cell has no bearing: only seen with a 360 deg FoV
    west = seen_from_pose(
        grid, Pose(centre.x_m, centre.y_m, math.pi), SensorModel(math.pi / 2, 10.0)
    )
    assert west[2, 0] and west[2, 2] and not west[:, 5:].any() and not west[2, 4]
    both = seen_by_poses(
        grid,
        [Pose(centre.x_m, centre.y_m, 0.0), Pose(centre.x_m, centre.y_m, math.pi)],
        SensorModel(),
    )
    np.testing.assert_array_equal(both, east | west)


def test_rotated_origin_turns_the_sensor_with_the_map() -> None:
    cells = np.zeros((7, 7), dtype=np.int8)
    grid = OccupancyGrid(cells, 1.0, Pose(0.0, 0.0, math.pi / 2))
    centre = grid.cell_to_world(Cell(3, 3))
    # world yaw pi/2 is grid yaw 0 (towards +col)
    seen = seen_from_pose(grid, Pose(centre.x_m, centre.y_m, math.pi / 2), SensorModel(0.2, 3.0))
    assert seen[3, 4] and seen[3, 5] and seen.sum() == 2  # 3 cells = the range: out


def test_sector_mask_boundaries() -> None:
    window = visible_disk(np.zeros((5, 5), dtype=bool), (2.5, 2.5), 5.0)
    sector = sector_mask(window, (2.5, 2.5), 0.0, math.pi / 2)
    assert sector[2, 4] and sector[1, 3] and sector[3, 3]  # +-45 deg exactly is inside
    assert not sector[1, 2] and not sector[2, 0]
    assert not sector[2, 2]  # the camera's own cell has no bearing
    assert sector_mask(window, (2.5, 2.5), 0.0, 2 * math.pi).all()


def test_window_is_clipped_at_the_map_border() -> None:
    window = visible_disk(np.zeros((4, 6), dtype=bool), (0.5, 5.5), 3.0)
    assert (window.row0, window.col0) == (0, 2)
    assert window.mask.shape == (4, 4)
    assert visible_disk(np.zeros((4, 6), dtype=bool), (50.0, 50.0), 3.0).mask.size == 0


# --- property: the fast kernel equals the oracle --------------------------------------
@st.composite
def _scenes(draw: st.DrawFn) -> tuple[np.ndarray, tuple[float, float], float, float, float]:
    rows = draw(st.integers(2, 14))
    cols = draw(st.integers(2, 14))
    # dense scenes have occupied cells inside occupied regions (never a first blocker)
    density = draw(st.sampled_from([0.0, 0.15, 0.3, 0.5, 0.7, 0.85]))
    seed = draw(st.integers(0, 2**32 - 1))
    occ = np.random.default_rng(seed).random((rows, cols)) < density
    kind = draw(st.sampled_from(["centre", "quarter", "corner", "float"]))
    if kind == "centre":
        center = (draw(st.integers(0, rows - 1)) + 0.5, draw(st.integers(0, cols - 1)) + 0.5)
    elif kind == "quarter":
        center = (draw(st.integers(0, 4 * rows)) / 4, draw(st.integers(0, 4 * cols)) / 4)
    elif kind == "corner":
        center = (float(draw(st.integers(0, rows))), float(draw(st.integers(0, cols))))
    else:
        center = (
            draw(st.floats(0, rows, allow_nan=False)),
            draw(st.floats(0, cols, allow_nan=False)),
        )
    range_cells = draw(st.sampled_from([1.0, 2.5, 4.0, 6.3, 12.0]))
    yaw = draw(st.sampled_from([0.0, math.pi / 4, math.pi / 2, -3 * math.pi / 4, 1.234]))
    fov = draw(st.sampled_from([math.radians(58.4), math.pi / 2, math.radians(120), 2 * math.pi]))
    return occ, center, range_cells, yaw, fov


@settings(max_examples=400, deadline=None)
@given(_scenes())
def test_fast_kernel_equals_oracle(
    scene: tuple[np.ndarray, tuple[float, float], float, float, float],
) -> None:
    occ, center, range_cells, yaw, fov = scene
    window = visible_disk(occ, center, range_cells)
    fast = np.zeros(occ.shape, dtype=bool)
    sector = sector_mask(window, center, yaw, fov)
    rows, cols = window.shape
    fast[window.row0 : window.row0 + rows, window.col0 : window.col0 + cols] = window.mask & sector
    expected = visibility_oracle(occ, center, range_cells, yaw, fov)
    np.testing.assert_array_equal(fast, expected)
    # skipping the quadrants outside the sector changes nothing inside it
    pruned = visible_disk(occ, center, range_cells, sector=(yaw, fov))
    np.testing.assert_array_equal(
        full_mask(pruned, occ.shape)
        & full_mask(
            type(pruned)(pruned.row0, pruned.col0, sector_mask(pruned, center, yaw, fov)), occ.shape
        ),
        expected,
    )


def test_exact_diagonals_on_a_checkerboard() -> None:
    occ = (np.add.outer(np.arange(8), np.arange(8)) % 2 == 1) & (
        np.random.default_rng(5).random((8, 8)) < 0.7
    )
    for center in [(0.5, 0.5), (3.5, 4.5), (4.0, 4.0), (2.0, 6.0), (7.5, 0.5)]:
        np.testing.assert_array_equal(
            _disk(occ, center, 12.0), visibility_oracle(occ, center, 12.0)
        )


def test_world_round_off_is_snapped_to_the_cell_centre() -> None:
    occ = _occ([".#..", "#...", "....", "...."])
    cells = np.where(occ, OCCUPIED, FREE).astype(np.int8)
    grid = OccupancyGrid(cells, 0.05, Pose(-12.5, -12.5, 0.0))
    centre = grid.cell_to_world(Cell(0, 0))
    # the round trip world -> grid is off by an ulp or so; the corner squeeze must still hold
    seen = seen_from_pose(grid, Pose(centre.x_m, centre.y_m, -math.pi / 4), SensorModel(1.0, 1.0))
    assert not seen[1, 1] and not seen[2, 2]
    window = visible_disk(occ, (0.5, 0.5), 20.0)
    exact = Window(0, 0, window.mask & sector_mask(window, (0.5, 0.5), -math.pi / 4, 1.0))
    np.testing.assert_array_equal(seen, full_mask(exact, occ.shape))


@pytest.mark.parametrize("range_cells", [1.0, 2.5, 7.0, 99.98, 100.0])
def test_centred_window_is_visible_disks_window(range_cells: float) -> None:
    from fare_patrol.planner.visibility import centred_window

    occ = np.zeros((420, 420), dtype=bool)
    first, side = centred_window(range_cells)
    window = visible_disk(occ, (210.5, 205.5), range_cells)
    assert (window.row0 - 210, window.col0 - 205) == (first, first)
    assert window.shape == (side, side)
