"""Free space of a map for a circular robot: inflation by the robot radius and reachability.

Rule (the evaluator's, see docs/maps.md): a cell is *traversable* when it is free and its
centre lies strictly farther than the robot radius from the centre of every non-free cell
(occupied or unknown; cells outside the map count as non-free). Distances are exact
Euclidean centre-to-centre distances (``cv2.distanceTransform`` with ``DIST_MASK_PRECISE``,
an exact EDT). A distance equal to the radius (to within 1e-6 cell) is *not* farther, so
floating-point rounding can only make our traversable set smaller than an evaluator's,
never larger. ``reachable`` is the 8-connected component of traversable cells that
contains the start; ``floor`` is the 8-connected component of free cells (before
inflation) that contains the start, the denominator of coverage.

With no start pose, the start is the traversable cell of largest clearance in the largest
8-connected traversable component (ties: the first in row-major order).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

from fare_patrol.planner.errors import NoReachableFreeSpace, StartNotNavigable
from fare_patrol.planner.grid import FREE, OCCUPIED, UNKNOWN, Cell, OccupancyGrid, Pose
from fare_patrol.planner.types import FreeSpace, PlanWarning

__all__ = [
    "SEE_THROUGH_GAP_CELLS",
    "SEE_THROUGH_WARN_SHARE",
    "clearance_cells",
    "compute_free_space",
    "see_through_unknown",
    "see_through_warning",
    "start_pose",
]

# cells closer than this to the radius count as "at" the radius (not farther than it)
_RADIUS_TOLERANCE_CELLS = 1e-6


def clearance_cells(free: NDArray[np.bool_]) -> NDArray[np.float32]:
    """Exact distance [cells] from each cell centre to the nearest non-free cell centre.

    Cells outside the array count as non-free, so a border cell has clearance 1.
    Non-free cells have clearance 0.

    OpenCV's precise transform differs in the last bit with the input buffer's memory
    alignment (15.811387 or 15.811388 for sqrt(250)), which made the same map give other
    clearances, thresholds and start cells from one allocation to the next. A distance
    between cell centres is the root of an integer, so each value is snapped to it: exact
    up to about 2000 cells, the same whatever the alignment.
    """
    padded = np.zeros((free.shape[0] + 2, free.shape[1] + 2), dtype=np.uint8)
    padded[1:-1, 1:-1] = free
    distance = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
    squared = np.rint(np.square(distance, dtype=np.float64))
    return np.ascontiguousarray(np.sqrt(squared), dtype=np.float32)


def _components(mask: NDArray[np.bool_]) -> tuple[int, NDArray[np.int32]]:
    count, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    return int(count), np.asarray(labels, dtype=np.int32)


def _component_of(mask: NDArray[np.bool_], cell: Cell) -> NDArray[np.bool_]:
    _, labels = _components(mask)
    label = labels[cell.row, cell.col]
    result: NDArray[np.bool_] = labels == label
    return result


def _readonly(array: NDArray[np.generic]) -> None:
    array.flags.writeable = False


def _check_start(
    grid: OccupancyGrid,
    start: Pose,
    clearance: NDArray[np.float32],
    radius_cells: float,
    robot_radius_m: float,
) -> Cell:
    cell = grid.world_to_cell((start.x_m, start.y_m))
    pose = f"start pose ({start.x_m:.3f}, {start.y_m:.3f}, {start.yaw_rad:.3f})"
    if not all(math.isfinite(v) for v in start):
        raise StartNotNavigable(f"{grid.source}: {pose} is not a finite pose")
    if not grid.in_bounds(cell):
        raise StartNotNavigable(
            f"{grid.source}: {pose} is outside the map (cell {cell.row}, {cell.col} of "
            f"{grid.rows} x {grid.cols})"
        )
    state = int(grid.occupancy[cell.row, cell.col])
    if state == OCCUPIED:
        raise StartNotNavigable(f"{grid.source}: {pose} is in an obstacle (occupied cell)")
    if state == UNKNOWN:
        raise StartNotNavigable(f"{grid.source}: {pose} is in unknown space")
    if not clearance[cell.row, cell.col] > radius_cells + _RADIUS_TOLERANCE_CELLS:
        clearance_m = float(clearance[cell.row, cell.col]) * grid.resolution_m
        raise StartNotNavigable(
            f"{grid.source}: {pose} is in the inflated zone: {clearance_m:.3f} m from the "
            f"nearest obstacle or unknown cell, robot radius {robot_radius_m:.3f} m"
        )
    return cell


def compute_free_space(
    grid: OccupancyGrid,
    robot_radius_m: float,
    start: Pose | None = None,
    *,
    keepout: NDArray[np.bool_] | None = None,
) -> FreeSpace:
    """Inflate obstacles and unknown space by ``robot_radius_m`` and keep what the start reaches.

    ``keepout`` (grid-shaped, optional; ``docs/zones.md``): cells the robot must not drive
    through. A cell is traversable only if its centre is also farther than the radius from
    every keepout cell centre, so no leg enters a keepout area inflated by the robot radius;
    keepout cells stay part of ``floor`` (they may be seen and count for coverage).

    Raises ``StartNotNavigable`` (start outside the map, in an obstacle, in unknown space,
    in the inflated zone or in an inflated keepout area; the message says which) and
    ``NoReachableFreeSpace`` (no free cell, or none farther than the radius from every
    non-free cell).
    """
    if not (math.isfinite(robot_radius_m) and robot_radius_m >= 0.0):
        raise ValueError(f"robot_radius_m must be finite and >= 0, got {robot_radius_m}")
    free = grid.occupancy == FREE
    if not free.any():
        raise NoReachableFreeSpace(f"{grid.source}: the map has no free cell")
    clearance = clearance_cells(free)
    radius_cells = robot_radius_m / grid.resolution_m
    traversable = free & (clearance > radius_cells + _RADIUS_TOLERANCE_CELLS)
    if keepout is not None and np.any(keepout):
        traversable &= _keepout_clear(np.asarray(keepout, dtype=bool), grid, radius_cells)
    if start is not None:
        start_cell = _check_start(grid, start, clearance, radius_cells, robot_radius_m)
        if not traversable[start_cell]:
            raise StartNotNavigable(
                f"{grid.source}: start pose ({start.x_m:.3f}, {start.y_m:.3f}) is in a keepout "
                f"area or within the robot radius {robot_radius_m:.3f} m of one"
            )
        reachable = _component_of(traversable, start_cell)
    else:
        if not traversable.any():
            raise NoReachableFreeSpace(
                f"{grid.source}: no free cell is farther than the robot radius "
                f"{robot_radius_m:.3f} m from every obstacle or unknown cell"
            )
        count, labels = _components(traversable)
        sizes = np.bincount(labels.ravel(), minlength=count)
        sizes[0] = 0  # background
        reachable = labels == int(np.argmax(sizes))
        flat = int(np.argmax(np.where(reachable, clearance, -1.0)))
        start_cell = Cell(*map(int, np.unravel_index(flat, grid.shape)))
    floor = _component_of(free, start_cell)
    clearance_m = (clearance * np.float32(grid.resolution_m)).astype(np.float32)
    for array in (traversable, reachable, floor, clearance_m):
        _readonly(array)
    return FreeSpace(
        grid=grid,
        robot_radius_m=robot_radius_m,
        start=start_cell,
        traversable=traversable,
        reachable=reachable,
        floor=floor,
        clearance_m=clearance_m,
    )


def _keepout_clear(
    keepout: NDArray[np.bool_], grid: OccupancyGrid, radius_cells: float
) -> NDArray[np.bool_]:
    """Cells whose centre is farther than ``radius_cells`` from every keepout cell centre."""
    if keepout.shape != grid.shape:
        raise ValueError(f"keepout has shape {keepout.shape}, the grid {grid.shape}")
    # exact EDT to the nearest keepout cell (zero pixels); the image border is not a zero
    distance = cv2.distanceTransform(
        (~keepout).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE
    )
    clear: NDArray[np.bool_] = distance > radius_cells + _RADIUS_TOLERANCE_CELLS
    return clear


def start_pose(free_space: FreeSpace, yaw_rad: float = 0.0) -> Pose:
    """The world pose at the centre of ``free_space.start`` (the default start if none given)."""
    point = free_space.grid.cell_to_world(free_space.start)
    return Pose(point.x_m, point.y_m, yaw_rad)


#: Unknown runs of at most this many cells between two free cells are *see-through gaps*.
SEE_THROUGH_GAP_CELLS = 4
#: ``see_through_warning`` speaks when gap cells are at least this share of gap cells plus
#: free cells along occupied ones (the walls the floor touches).
SEE_THROUGH_WARN_SHARE = 0.3
_DIRECTIONS = ((0, 1), (1, 0), (1, 1), (1, -1))


def see_through_unknown(
    occupancy: NDArray[np.int8], max_gap_cells: int = SEE_THROUGH_GAP_CELLS
) -> tuple[int, int]:
    """``(gap cells, wall-side cells)`` of an occupancy array (FREE / OCCUPIED / UNKNOWN).

    Gap cells: unknown cells in a straight run (along a row, a column or a diagonal) of at
    most ``max_gap_cells`` unknown cells with a free cell at each end -- places where the
    evaluation rule lets sight pass from floor to floor through cells nobody mapped, as a
    wall greyed by blur or resampling does. Wall-side cells: free cells 8-adjacent to an
    occupied one. A clean map has almost no gap cells; one whose walls were anti-aliased
    into unknown has few wall-side cells and many gap cells.
    """
    grid = np.asarray(occupancy)
    rows, cols = grid.shape
    pad = max_gap_cells + 1
    padded = np.pad(grid, pad, constant_values=OCCUPIED)
    free, unknown = padded == FREE, padded == UNKNOWN

    def view(mask: NDArray[np.bool_], dr: int, dc: int) -> NDArray[np.bool_]:
        """``mask`` moved so that ``view[r, c] == mask[r + dr, c + dc]`` (map indices)."""
        return mask[pad + dr : pad + dr + rows, pad + dc : pad + dc + cols]

    gap = np.zeros(padded.shape, dtype=bool)
    for dr, dc in _DIRECTIONS:
        for length in range(1, max_gap_cells + 1):
            # a run starting at (r, c): free before it, ``length`` unknown cells, free after
            run = view(free, -dr, -dc) & view(free, length * dr, length * dc)
            for j in range(length):
                run = run & view(unknown, j * dr, j * dc)
            for j in range(length):
                gap[pad + j * dr : pad + j * dr + rows, pad + j * dc : pad + j * dc + cols] |= run
    gap_cells = int(np.count_nonzero(gap[pad : pad + rows, pad : pad + cols]))
    occupied = (grid == OCCUPIED).astype(np.uint8)
    near_wall = cv2.dilate(occupied, np.ones((3, 3), np.uint8), borderValue=0) > 0
    wall_side = int(np.count_nonzero(near_wall & (grid == FREE)))
    return gap_cells, wall_side


def see_through_warning(grid: OccupancyGrid) -> PlanWarning | None:
    """A ``see_through_unknown`` warning when ``grid`` looks like its walls turned into
    unknown, else None.

    The rule (docs/maps.md) lets sight pass through unknown cells, so a plan on such a map
    is right by the rule but optimistic for a real camera.
    """
    gaps, wall_side = see_through_unknown(np.asarray(grid.occupancy))
    share = gaps / max(1, gaps + wall_side)
    if gaps == 0 or share < SEE_THROUGH_WARN_SHARE:
        return None
    return PlanWarning(
        "see_through_unknown",
        f"{grid.source}: {gaps} unknown cells lie in gaps of <= "
        f"{SEE_THROUGH_GAP_CELLS} cells between free cells ({100 * share:.0f} % of gaps plus "
        f"{wall_side} floor cells along walls); sight passes through unknown, so if these "
        "are walls greyed by blur or resampling the plan is optimistic for a real camera: "
        "re-threshold the map (occupied_thresh) or repaint its walls",
    )
