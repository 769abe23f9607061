"""daemon.service.replans: a ROS map with the patrolled cells is no new map."""

from __future__ import annotations

import numpy as np

from fare_patrol.daemon.protocol.ros2 import Distro, codec
from fare_patrol.daemon.protocol.ros2.maps import from_planner_grid, to_planner_grid
from fare_patrol.daemon.service.replans import same_cells
from fare_patrol.planner.grid import OccupancyGrid, Pose
from tests.helpers.maps import room_grid


def test_the_same_map_through_ros_float32_metadata_has_the_same_cells() -> None:
    grid = OccupancyGrid(room_grid().occupancy, 0.05, Pose(-3.2, 1.7, 0.3))
    payload = codec.encode_grid(Distro.JAZZY, from_planner_grid(grid))
    received = to_planner_grid(codec.decode_grid(Distro.JAZZY, payload))
    assert received.resolution_m != grid.resolution_m  # float32 on the wire
    assert same_cells(grid, received)


def test_other_cells_origin_resolution_or_size_are_another_map() -> None:
    grid = room_grid()
    moved = OccupancyGrid(grid.occupancy, grid.resolution_m, Pose(0.5, 0.0, 0.0))
    finer = OccupancyGrid(grid.occupancy, 0.05)
    changed = grid.occupancy.copy()
    changed[5, 5] = 100 - changed[5, 5]
    assert not same_cells(grid, moved)
    assert not same_cells(grid, finer)
    assert not same_cells(grid, OccupancyGrid(changed, grid.resolution_m))
    assert not same_cells(grid, room_grid(cols=61))
    assert same_cells(grid, OccupancyGrid(np.array(grid.occupancy), grid.resolution_m))
