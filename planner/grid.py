"""Occupancy grid, cell and world coordinates, and the transforms between them.

Conventions (ROS map_server, REP-103):

* ``occupancy[row, col]`` is image-oriented: row 0 is the *top* of the map image, so
  world ``y`` grows as ``row`` shrinks.
* ``origin`` is the world pose of the lower-left corner of the lower-left pixel
  ``(row = rows - 1, col = 0)``; a non-zero origin yaw rotates the whole grid about it.
* A cell centre is at ``((col + 0.5) * res, (rows - row - 0.5) * res)`` in the grid frame.
* Cell states: ``FREE`` (0), ``OCCUPIED`` (100) and ``UNKNOWN`` (-1), as in nav_msgs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

FREE = 0
OCCUPIED = 100
UNKNOWN = -1


class Cell(NamedTuple):
    """A grid index: ``row`` from the top of the image, ``col`` from the left."""

    row: int
    col: int


class Point(NamedTuple):
    """A position in the map frame [m]."""

    x_m: float
    y_m: float


class Pose(NamedTuple):
    """A position and heading in the map frame: [m], [m], [rad] counter-clockwise from +x."""

    x_m: float
    y_m: float
    yaw_rad: float


def wrap_angle(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True, slots=True, eq=False)
class OccupancyGrid:
    """A read-only occupancy map with its geometry.

    ``occupancy`` is an ``int8`` array of ``FREE`` / ``OCCUPIED`` / ``UNKNOWN`` and is made
    read-only on construction. ``sha256`` is the digest of the map's image file (empty when
    the grid was built in memory); ``source`` is the YAML path it came from (or a label).
    """

    occupancy: NDArray[np.int8]
    resolution_m: float
    origin: Pose = field(default=Pose(0.0, 0.0, 0.0))
    source: str = "<memory>"
    sha256: str = ""
    _cos: float = field(init=False, repr=False)
    _sin: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        occupancy = np.asarray(self.occupancy, dtype=np.int8)
        if occupancy.ndim != 2:
            raise ValueError(f"occupancy must be 2-D, got shape {occupancy.shape}")
        if not self.resolution_m > 0.0:
            raise ValueError(f"resolution_m must be positive, got {self.resolution_m}")
        occupancy = occupancy.copy() if occupancy.flags.writeable else occupancy
        occupancy.flags.writeable = False
        object.__setattr__(self, "occupancy", occupancy)
        object.__setattr__(self, "origin", Pose(*map(float, self.origin)))
        object.__setattr__(self, "_cos", math.cos(self.origin.yaw_rad))
        object.__setattr__(self, "_sin", math.sin(self.origin.yaw_rad))

    @property
    def rows(self) -> int:
        return int(self.occupancy.shape[0])

    @property
    def cols(self) -> int:
        return int(self.occupancy.shape[1])

    @property
    def shape(self) -> tuple[int, int]:
        return (self.rows, self.cols)

    @property
    def free(self) -> NDArray[np.bool_]:
        """Boolean mask of free cells (a new array)."""
        return np.asarray(self.occupancy == FREE, dtype=np.bool_)

    @property
    def occupied(self) -> NDArray[np.bool_]:
        """Boolean mask of occupied cells (a new array)."""
        return np.asarray(self.occupancy == OCCUPIED, dtype=np.bool_)

    @property
    def unknown(self) -> NDArray[np.bool_]:
        """Boolean mask of unknown cells (a new array)."""
        return np.asarray(self.occupancy == UNKNOWN, dtype=np.bool_)

    def in_bounds(self, cell: Cell) -> bool:
        return 0 <= cell.row < self.rows and 0 <= cell.col < self.cols

    # --- transforms -------------------------------------------------------------------
    def cell_to_world(self, cell: Cell) -> Point:
        """World position of the centre of ``cell``."""
        gx = (cell.col + 0.5) * self.resolution_m
        gy = (self.rows - cell.row - 0.5) * self.resolution_m
        return Point(
            self.origin.x_m + self._cos * gx - self._sin * gy,
            self.origin.y_m + self._sin * gx + self._cos * gy,
        )

    def world_to_cell(self, point: Point | tuple[float, float]) -> Cell:
        """The cell containing ``point``; may be out of bounds (check with ``in_bounds``)."""
        fx, fy = self.world_to_grid(point)
        return Cell(math.floor(self.rows - fy), math.floor(fx))

    def world_to_grid(self, point: Point | tuple[float, float]) -> tuple[float, float]:
        """Continuous grid-frame coordinates in cells: ``(x_cells, y_cells)`` from the origin."""
        dx = point[0] - self.origin.x_m
        dy = point[1] - self.origin.y_m
        gx = self._cos * dx + self._sin * dy
        gy = -self._sin * dx + self._cos * dy
        return gx / self.resolution_m, gy / self.resolution_m

    def world_to_rc(self, point: Point | tuple[float, float]) -> tuple[float, float]:
        """Continuous image coordinates ``(row_f, col_f)``; cell centres sit at ``k + 0.5``."""
        fx, fy = self.world_to_grid(point)
        return self.rows - fy, fx

    def cells_to_world(
        self, rows: NDArray[np.integer], cols: NDArray[np.integer]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Vectorised ``cell_to_world`` for arrays of cell indices."""
        gx = (np.asarray(cols, dtype=np.float64) + 0.5) * self.resolution_m
        gy = (self.rows - np.asarray(rows, dtype=np.float64) - 0.5) * self.resolution_m
        return (
            self.origin.x_m + self._cos * gx - self._sin * gy,
            self.origin.y_m + self._sin * gx + self._cos * gy,
        )

    def yaw_to_grid(self, yaw_rad: float) -> float:
        """A world heading expressed in the grid frame (x = +col, y = -row)."""
        return wrap_angle(yaw_rad - self.origin.yaw_rad)

    def yaw_to_world(self, grid_yaw_rad: float) -> float:
        """A grid-frame heading expressed in the world frame."""
        return wrap_angle(grid_yaw_rad + self.origin.yaw_rad)

    def with_occupancy(self, occupancy: NDArray[np.int8]) -> OccupancyGrid:
        """A copy with the same geometry and other cell states."""
        return OccupancyGrid(occupancy, self.resolution_m, self.origin, self.source, self.sha256)
