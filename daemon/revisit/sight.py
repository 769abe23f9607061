"""What the robot's camera sees from a pose: the monitor's visibility sets, fast.

``Sight(grid, sensor).cells(x_m, y_m, yaw_rad, snap=True)`` gives the flat indices of the
visible cells (``planner.visibility``: range, FoV, wall occlusion). With ``snap`` the position
is snapped to its cell centre and the FoV sector comes from a precomputed ``SectorTemplate``
(cost proportional to the cells in the sector); without, the exact continuous position and
``sector_mask`` are used.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from fare_patrol.planner.grid import OccupancyGrid, wrap_angle
from fare_patrol.planner.types import PatrolPlan, SensorModel
from fare_patrol.planner.visibility import sector_mask, visible_disk

IndexArray = NDArray[np.intp]


class Sight:
    """Visible cells of one map for one sensor (see the module docstring)."""

    def __init__(self, grid: OccupancyGrid, sensor: SensorModel) -> None:
        self.grid = grid
        self.sensor = sensor
        self._occupied = grid.occupied
        self._template: SectorTemplate | None = None

    def template(self) -> SectorTemplate:
        """The sector template of the sensor's range on this map (built once)."""
        range_cells = self.sensor.range_m / self.grid.resolution_m
        if self._template is None or self._template.range_cells != range_cells:
            self._template = SectorTemplate(range_cells)
        return self._template

    def cells(self, x_m: float, y_m: float, yaw_rad: float, snap: bool) -> IndexArray:
        """Flat indices of the cells visible from a world pose.

        ``snap``: the position is snapped to its cell centre and the FoV sector is taken
        from a precomputed template (cost proportional to the cells in the sector);
        otherwise the exact continuous position and ``sector_mask`` are used.
        """
        grid = self.grid
        range_cells = self.sensor.range_m / grid.resolution_m
        if snap:
            cell = grid.world_to_cell((x_m, y_m))
            center = (cell.row + 0.5, cell.col + 0.5)
        else:
            center = grid.world_to_rc((x_m, y_m))
        window = visible_disk(self._occupied, center, range_cells)
        if window.mask.size == 0:
            return np.zeros(0, dtype=np.intp)
        yaw_grid = grid.yaw_to_grid(yaw_rad)
        if not snap:
            mask = window.mask & sector_mask(window, center, yaw_grid, self.sensor.fov_rad)
            rows, cols = np.nonzero(mask)
            return ((rows + window.row0) * grid.cols + (cols + window.col0)).astype(np.intp)
        template = self.template()
        d_rows, d_cols = template.select(yaw_grid, self.sensor.fov_rad)
        rows = d_rows + cell.row
        cols = d_cols + cell.col
        win_rows, win_cols = window.shape
        inside = (
            (rows >= window.row0)
            & (rows < window.row0 + win_rows)
            & (cols >= window.col0)
            & (cols < window.col0 + win_cols)
        )
        rows, cols = rows[inside], cols[inside]
        seen = window.mask[rows - window.row0, cols - window.col0]
        return (rows[seen] * grid.cols + cols[seen]).astype(np.intp)


class SectorTemplate:
    """Cell offsets within ``range_cells`` of a cell centre, sorted by bearing.

    Selecting a FoV sector is then a ``searchsorted`` range (two when it wraps at +-pi).
    Same rule as ``planner.visibility.sector_mask``: bearing (grid frame, x = +col,
    y = -row) within +-fov/2 of the yaw. The centre cell (no bearing) is always included,
    as ``seen_from_pose`` does for a position a rounding error off the centre.
    """

    def __init__(self, range_cells: float) -> None:
        self.range_cells = range_cells
        half = math.ceil(range_cells) + 1
        d_rows, d_cols = np.mgrid[-half : half + 1, -half : half + 1]
        d_rows, d_cols = d_rows.ravel(), d_cols.ravel()
        keep = (d_rows**2 + d_cols**2 <= range_cells**2) & ((d_rows != 0) | (d_cols != 0))
        d_rows, d_cols = d_rows[keep], d_cols[keep]
        bearing = np.arctan2(-d_rows.astype(np.float64), d_cols.astype(np.float64))
        order = np.argsort(bearing, kind="stable")
        self.bearing = bearing[order]
        self.d_rows = d_rows[order].astype(np.intp)
        self.d_cols = d_cols[order].astype(np.intp)

    def select(
        self, yaw_grid_rad: float, fov_rad: float, stride: int = 1
    ) -> tuple[IndexArray, IndexArray]:
        """Offsets in the sector (every ``stride``-th), plus the centre cell (the floor the
        robot stands on)."""
        if fov_rad >= 2.0 * math.pi:
            picks = np.arange(0, len(self.bearing), stride)
        else:
            low = wrap_angle(yaw_grid_rad - fov_rad / 2.0)
            high = low + fov_rad
            first = int(np.searchsorted(self.bearing, low, side="left"))
            if high < math.pi:
                last = int(np.searchsorted(self.bearing, high, side="right"))
                picks = np.arange(first, last, stride)
            else:
                wrapped = int(np.searchsorted(self.bearing, high - 2.0 * math.pi, side="right"))
                picks = np.r_[first : len(self.bearing), 0:wrapped][::stride]
        zero = np.zeros(1, dtype=np.intp)
        return (
            np.concatenate([zero, self.d_rows[picks]]),
            np.concatenate([zero, self.d_cols[picks]]),
        )

    def sector_size(self, fov_rad: float) -> int:
        """About how many offsets a sector of ``fov_rad`` selects."""
        return int(len(self.bearing) * min(1.0, fov_rad / (2.0 * math.pi))) + 1


def footprint_last_seen(
    sight: Sight,
    plan: PatrolPlan,
    cell_last_s: NDArray[np.float64],
    start_s: float,
    fraction: float,
) -> NDArray[np.float64]:
    """Per waypoint of ``plan``: the time by which ``fraction`` of its area was seen, from the
    cells' last-seen times (``start_s`` where none of its area is known).

    For speed (a plan swap must not stall the pose stream) the area is the waypoint's sensor
    sector *without* occlusion restricted to the plan's seen cells, sampled to at most ~2000
    cells; the monitor computes the exact footprint later, lazily.
    """
    grid, fov_rad = sight.grid, sight.sensor.fov_rad
    quantile = 1.0 - fraction
    template = sight.template()
    plan_seen = plan.seen.reshape(-1)
    stride = max(1, template.sector_size(fov_rad) // 2048)
    result = np.full(len(plan.waypoints), start_s, dtype=np.float64)
    for index, waypoint in enumerate(plan.waypoints):
        cell = grid.world_to_cell((waypoint.x_m, waypoint.y_m))
        d_rows, d_cols = template.select(grid.yaw_to_grid(waypoint.yaw_rad), fov_rad, stride)
        rows, cols = d_rows + cell.row, d_cols + cell.col
        inside = (rows >= 0) & (rows < grid.rows) & (cols >= 0) & (cols < grid.cols)
        flat = rows[inside] * grid.cols + cols[inside]
        flat = flat[plan_seen[flat]]
        if flat.size:
            # the k-th oldest time: at least ``fraction`` of the area is younger
            times = cell_last_s[flat]
            k = int(quantile * (times.size - 1))
            result[index] = float(np.partition(times, k)[k])
    return result
