"""``nav_msgs/OccupancyGrid`` (``GridMessage``) to and from the planner's ``OccupancyGrid``.

ROS order has row 0 at the origin (the bottom of the map image); the planner's grid is image
oriented (row 0 at the top), so rows are flipped. Cell values: -1 is unknown; 0..100 is an
occupancy probability in percent, classified with map_server's default thresholds
(occupied above 65 %, free below 19.6 %, unknown in between). A yaw in the origin quaternion
is kept (the planner grid rotates about its origin).
"""

from __future__ import annotations

import numpy as np

from fare_patrol.daemon.protocol.ros2.messages import GridMessage, Pose3, Stamp
from fare_patrol.planner.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, Pose

OCCUPIED_THRESHOLD_PCT = 65.0
FREE_THRESHOLD_PCT = 19.6


def _classes() -> np.ndarray:
    """Cell class by the int8 value's byte (a lookup table: no float compare per cell)."""
    table = np.full(256, UNKNOWN, dtype=np.int8)
    for value in range(101):
        if value < FREE_THRESHOLD_PCT:
            table[value] = FREE
        elif value > OCCUPIED_THRESHOLD_PCT:
            table[value] = OCCUPIED
    return table


_CLASSES = _classes()


def to_planner_grid(message: GridMessage, source: str = "<ros map>") -> OccupancyGrid:
    """The planner's grid of a received map (cells classified by the thresholds above)."""
    data = np.ascontiguousarray(message.data, dtype=np.int8)
    occupancy = _CLASSES[np.flipud(data).view(np.uint8)]
    origin = message.origin
    return OccupancyGrid(
        occupancy,
        float(message.resolution_m),
        Pose(origin.x_m, origin.y_m, origin.yaw_rad),
        source,
    )


def from_planner_grid(
    grid: OccupancyGrid, stamp: Stamp | None = None, frame_id: str = "map"
) -> GridMessage:
    """The ``GridMessage`` of a planner grid (FREE 0, OCCUPIED 100, UNKNOWN -1)."""
    origin = grid.origin
    return GridMessage(
        np.ascontiguousarray(np.flipud(grid.occupancy), dtype=np.int8),
        grid.resolution_m,
        Pose3.planar(origin.x_m, origin.y_m, origin.yaw_rad),
        frame_id,
        stamp or Stamp(),
        stamp or Stamp(),
    )
