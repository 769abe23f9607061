"""The cell-history remap of a plan swap (``daemon.revisit.snapshot.remap_cells``)."""

from __future__ import annotations

import numpy as np
import pytest

from fare_patrol.daemon.revisit.snapshot import (
    _remap_by_position,
    _remap_separable,
    remap_cells,
)
from fare_patrol.planner.grid import OccupancyGrid, Pose


def _grid(rows: int, cols: int, resolution_m: float, origin: Pose) -> OccupancyGrid:
    return OccupancyGrid(np.zeros((rows, cols), dtype=np.int8), resolution_m, origin)


@pytest.mark.parametrize(
    ("new_shape", "resolution_m", "origin", "yaw_rad"),
    [
        ((40, 50), 0.05, (0.0, 0.0), 0.0),  # the same frame
        ((40, 50), 0.05, (0.5, -0.25), 0.0),  # moved by whole cells
        ((33, 61), 0.05, (0.013, 0.37), 0.0),  # moved by part of a cell, re-cut
        ((20, 25), 0.1, (-0.4, 0.2), 0.0),  # coarser
        ((90, 110), 0.025, (0.3, 0.1), 0.0),  # finer, overhanging the old map
        ((40, 50), 0.05, (0.2, 0.1), 0.4),  # rotated frames of the same yaw
    ],
)
def test_the_row_and_column_lookup_equals_the_per_cell_world_lookup(
    new_shape: tuple[int, int],
    resolution_m: float,
    origin: tuple[float, float],
    yaw_rad: float,
) -> None:
    old = _grid(40, 50, 0.05, Pose(0.0, 0.0, yaw_rad))
    new = _grid(*new_shape, resolution_m, Pose(*origin, yaw_rad))
    rng = np.random.default_rng(7)
    last = rng.uniform(0.0, 100.0, old.rows * old.cols)
    ever = rng.random(old.rows * old.cols) < 0.5
    fast = _remap_separable(old, new, last, ever, 500.0)
    slow = _remap_by_position(old, new, last, ever, 500.0)
    assert np.array_equal(fast[0], slow[0]) and np.array_equal(fast[1], slow[1])
    same_frame = new_shape == (40, 50) and origin == (0.0, 0.0)
    assert (fast[0] == 500.0).any() != same_frame  # cells off the old map start at now


def test_grids_of_other_yaws_go_by_world_position() -> None:
    old = _grid(40, 50, 0.05, Pose(0.0, 0.0, 0.0))
    new = _grid(40, 50, 0.05, Pose(1.0, 0.0, np.pi / 2))
    last = np.arange(old.rows * old.cols, dtype=np.float64)
    ever = np.ones(old.rows * old.cols, dtype=bool)
    got = remap_cells(old, new, last, ever, -1.0)
    want = _remap_by_position(old, new, last, ever, -1.0)
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
