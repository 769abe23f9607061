"""Exact grid visibility: which cells a camera sees from a position (the planner's hot kernel).

The rule (the evaluator's, docs/maps.md): a cell is *seen* from a point ``P`` if its centre
``Q`` is within range, within +-FoV/2 of the yaw, and the segment ``PQ`` crosses no occupied
cell: it must not pass through the interior of an occupied cell (so an occupied cell, which
contains its own centre, is never seen), and where it passes exactly through a grid corner it
is blocked only when both cells that share the corner and that it passes between are
occupied. Unknown cells do not block. Ties an evaluator would decide by float round-off are
resolved towards "not seen": the cell whose centre is ``P`` (no bearing) is only seen with a
360 deg FoV, and a centre at the range within 1e-9 (relative) is out of range.
Cells outside the map do not exist (neither seen nor blocking). A segment can only run along a
grid line when both ends lie on it, which a cell centre never does, so that case is absent.

Algorithm (``visible_disk``), exact and vectorised, O((N + K log N)) numpy work for N target
cells and K occluders, no per-cell Python:

1. Split the targets into the four open quadrants around ``P`` (plus the axis rays when ``P``
   lies on a row/column of cell centres; those are 1-D prefix sums). A quadrant is mirrored
   into the "down-right" orientation, where a ray has dx > 0, dy > 0.
2. In a quadrant, a direction is the monotone ratio ``u = dy / (dx + dy)`` in (0, 1). An
   occupied cell blocks exactly the directions of the open interval spanned by its part in
   the open quadrant, and only for targets *behind* it. Along such a ray the cells whose
   interior it crosses have strictly increasing ``row + col``, so "behind" is simply
   ``key(target) > key(occluder)`` with ``key = row + col``. A corner squeezed between two
   occupied cells blocks the single direction through it, for targets with
   ``key >= kx + ky``.
3. Targets sorted by ``u``; every occluder becomes an index range ``[lo, hi)`` of them
   (``searchsorted``, strict at the open ends); a segment tree over the sorted targets,
   filled with ``minimum.at`` and pushed down level by level, gives for each target the
   smallest key of an occluder covering its direction. Blocked iff that key is smaller.

Ties are exact when ``P`` has dyadic coordinates (cell centres, corners): the ``u`` values
are correctly rounded quotients of exactly representable numbers, so equal directions give
equal floats. ``visibility_oracle`` is the literal segment-versus-cell test used in tests.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fare_patrol.planner.grid import OccupancyGrid, Pose, wrap_angle
from fare_patrol.planner.types import SensorModel

__all__ = [
    "Window",
    "WindowMask",
    "centred_window",
    "full_mask",
    "sector_mask",
    "seen_by_poses",
    "seen_from_pose",
    "snap_center",
    "visibility_oracle",
    "visible_disk",
]

BoolArray = NDArray[np.bool_]
_NO_OCCLUDER = np.iinfo(np.int32).max


@dataclass(frozen=True, slots=True, eq=False)
class Window:
    """A rectangular part of a grid: ``mask[i, j]`` is about cell ``(row0 + i, col0 + j)``."""

    row0: int
    col0: int
    mask: BoolArray

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.mask.shape[0]), int(self.mask.shape[1]))

    def paste(self, target: BoolArray) -> None:
        """OR this window's mask into the full-size array ``target`` (in place)."""
        rows, cols = self.shape
        target[self.row0 : self.row0 + rows, self.col0 : self.col0 + cols] |= self.mask


WindowMask = Window  # alias: a Window whose mask is the result of a visibility query


def _stabbing_min(
    count: int, lo: NDArray[np.int64], hi: NDArray[np.int64], key: NDArray[np.int32]
) -> NDArray[np.int32]:
    """For each index ``t < count``: the least ``key`` of the ranges ``[lo, hi)`` holding ``t``.

    A segment tree over ``count`` leaves: each range is split into its canonical nodes
    (bottom-up, every level at once), every node keeps the least key put on it (one
    ``minimum.at``), and the minima are pushed down to the leaves level by level.
    """
    size = 1 << max(0, (count - 1).bit_length())
    tree = np.full(2 * size, _NO_OCCLUDER, dtype=np.int32)
    left = lo + size
    right = hi + size
    keys = key
    nodes: list[NDArray[np.int64]] = []
    node_keys: list[NDArray[np.int32]] = []
    while left.size:
        active = left < right
        left, right, keys = left[active], right[active], keys[active]
        if not left.size:
            break
        odd = (left & 1) == 1
        nodes.append(left[odd])
        node_keys.append(keys[odd])
        left = left + odd
        odd = (right & 1) == 1
        right = right - odd
        nodes.append(right[odd])
        node_keys.append(keys[odd])
        left >>= 1
        right >>= 1
    if nodes:
        np.minimum.at(tree, np.concatenate(nodes), np.concatenate(node_keys))
    start = 1
    while start < size:  # push every node's minimum down to its children
        children = tree[2 * start : 4 * start].reshape(-1, 2)
        np.minimum(children, tree[start : 2 * start, None], out=children)
        start *= 2
    return tree[size : size + count]


@dataclass(frozen=True, slots=True, eq=False)
class _QuadrantTargets:
    """Target cells of one quadrant sorted by direction ``u`` (depends only on geometry)."""

    flat: NDArray[np.intp]  # flat index into the (unflipped) window, in sorted order
    u_sorted: NDArray[np.float64]
    key_sorted: NDArray[np.int32]
    max_key: int


_TARGET_CACHE: dict[tuple[float, float, int, int, float, bool, bool], _QuadrantTargets] = {}
_TARGET_CACHE_SIZE = 32


def _quadrant_targets(
    py: float, px: float, rows: int, cols: int, range_cells: float, flip_rows: bool, flip_cols: bool
) -> _QuadrantTargets:
    """Targets with centre row > py and centre col > px in the mirrored window.

    Cached (a few dozen entries) for positions on the half-cell lattice, which is where the
    lattice selection asks; arbitrary robot poses are computed afresh.
    """
    cache_key = (py, px, rows, cols, range_cells, flip_rows, flip_cols)
    cached = _TARGET_CACHE.get(cache_key)
    if cached is not None:
        return cached
    first_row = max(0, math.floor(py - 0.5) + 1)  # smallest i with i + 0.5 > py
    first_col = max(0, math.floor(px - 0.5) + 1)
    dy_axis = np.arange(first_row, rows, dtype=np.float64) + 0.5 - py
    dx_axis = np.arange(first_col, cols, dtype=np.float64) + 0.5 - px
    in_range = dy_axis[:, None] ** 2 + dx_axis[None, :] ** 2 <= range_cells * range_cells
    qi, qj = np.nonzero(in_range)
    dy = dy_axis[qi]
    dx = dx_axis[qj]
    qi = qi + first_row
    qj = qj + first_col
    u = dy / (dx + dy)
    order = np.argsort(u, kind="stable")
    qi, qj = qi[order], qj[order]
    key = (qi + qj).astype(np.int32)
    real_i = rows - 1 - qi if flip_rows else qi
    real_j = cols - 1 - qj if flip_cols else qj
    targets = _QuadrantTargets(
        flat=(real_i * cols + real_j).astype(np.intp),
        u_sorted=u[order],
        key_sorted=key,
        max_key=int(key.max()) if key.size else -1,
    )
    if (2.0 * py).is_integer() and (2.0 * px).is_integer():  # cell centres, edges, corners
        if len(_TARGET_CACHE) >= _TARGET_CACHE_SIZE:
            # a dict is safe enough if callers share it across threads: worst case a miss
            with contextlib.suppress(RuntimeError, StopIteration, KeyError):
                _TARGET_CACHE.pop(next(iter(_TARGET_CACHE)))
        _TARGET_CACHE[cache_key] = targets
    return targets


def _quadrant_occluders(
    occ: BoolArray,
    edge: BoolArray,
    py: float,
    px: float,
    range_cells: float,
    targets: _QuadrantTargets,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int32]]:
    """Index ranges ``[lo, hi)`` of ``targets`` each occluder covers, and the occluder keys.

    Occluding cells come from ``edge`` (the occupied cells that can be a segment's first
    blocker, see ``_first_blockers``), squeezed corners from ``occ``.
    """
    rows, cols = occ.shape
    u_sorted = targets.u_sorted
    # occluding cells: interior meets the open quadrant (i + 1 > py, j + 1 > px)
    occ_row0 = max(0, math.floor(py))
    occ_col0 = max(0, math.floor(px))
    oi, oj = np.nonzero(edge[occ_row0:, occ_col0:])
    oi = oi + occ_row0
    oj = oj + occ_col0
    keep = (oi + oj) < targets.max_key
    oi, oj = oi[keep], oj[keep]
    y_min = np.maximum(oi, py) - py
    x_min = np.maximum(oj, px) - px
    near = x_min * x_min + y_min * y_min <= range_cells * range_cells
    oi, oj, y_min, x_min = oi[near], oj[near], y_min[near], x_min[near]
    y_max = oi + 1.0 - py
    x_max = oj + 1.0 - px
    lo_parts = [np.searchsorted(u_sorted, y_min / (x_max + y_min), side="right")]
    hi_parts = [np.searchsorted(u_sorted, y_max / (x_min + y_max), side="left")]
    key_parts = [(oi + oj).astype(np.int32)]
    # corners (ky, kx) squeezed between occupied cells (ky, kx - 1) and (ky - 1, kx)
    corner_row0 = max(1, math.floor(py) + 1)  # ky > py
    corner_col0 = max(1, math.floor(px) + 1)
    if corner_row0 < rows and corner_col0 < cols:
        squeezed = occ[corner_row0:, corner_col0 - 1 : -1] & occ[corner_row0 - 1 : -1, corner_col0:]
        ky, kx = np.nonzero(squeezed)
        if ky.size:
            ky = ky + corner_row0
            kx = kx + corner_col0
            keep = (kx + ky - 1) < targets.max_key
            ky, kx = ky[keep], kx[keep]
            ddy = ky - py
            u_corner = ddy / ((kx - px) + ddy)
            lo_parts.append(np.searchsorted(u_sorted, u_corner, side="left"))
            hi_parts.append(np.searchsorted(u_sorted, u_corner, side="right"))
            key_parts.append((kx + ky - 1).astype(np.int32))
    lo = np.concatenate(lo_parts).astype(np.int64)
    hi = np.concatenate(hi_parts).astype(np.int64)
    key = np.concatenate(key_parts)
    nonempty = lo < hi
    return lo[nonempty], hi[nonempty], key[nonempty]


def _first_blockers(occ: BoolArray, py: float, px: float) -> BoolArray:
    """The occupied cells of a window that can block a segment from ``(py, px)`` first.

    An occupied cell whose four edge neighbours are all occupied (inside the window) is
    never the first one a segment from a point outside the occupied region crosses: to
    reach its interior the segment crosses the interior of a neighbour first (through an
    edge), or a corner squeezed between two occupied neighbours (through its corner), both
    with a smaller key, and a segment inside the window never leaves it. Such cells are
    left out, except around the point itself (a point on an occupied cell's boundary).
    """
    inner = np.zeros_like(occ)
    inner[1:-1, 1:-1] = (
        occ[1:-1, 1:-1] & occ[:-2, 1:-1] & occ[2:, 1:-1] & occ[1:-1, :-2] & occ[1:-1, 2:]
    )
    row, col = math.floor(py), math.floor(px)
    inner[max(0, row - 1) : row + 2, max(0, col - 1) : col + 2] = False
    return occ & ~inner


def _axis_rays(occ: BoolArray, py: float, px: float, range_cells: float, out: BoolArray) -> None:
    """Targets straight along P's row/column of cell centres (only when P lies on one)."""
    rows, cols = occ.shape
    if (py - 0.5) == math.floor(py - 0.5) and 0 <= py - 0.5 < rows:
        _axis_line(occ[int(py - 0.5)], px, range_cells, out[int(py - 0.5)])
    if (px - 0.5) == math.floor(px - 0.5) and 0 <= px - 0.5 < cols:
        column = out[:, int(px - 0.5)]
        _axis_line(occ[:, int(px - 0.5)], py, range_cells, column)


def _axis_line(line: BoolArray, p: float, range_cells: float, out: BoolArray) -> None:
    """1-D visibility along a line of cell centres from position ``p`` (cells are [k, k+1))."""
    count = line.size
    prefix = np.concatenate(([0], np.cumsum(line, dtype=np.int64)))
    index = np.arange(count)
    centre = index + 0.5
    in_range = np.abs(centre - p) <= range_cells
    # forward (centre > p): cells [floor(p), q - 1] must be free
    start = max(0, math.floor(p))
    forward = centre > p
    first = np.minimum(start, index)
    blocked_fwd = (prefix[index] - prefix[first]) > 0
    # backward (centre < p): cells [q + 1, ceil(p) - 1] must be free
    stop = min(count, math.ceil(p))
    last = np.maximum(stop, index + 1)
    blocked_bwd = (prefix[last] - prefix[np.minimum(index + 1, count)]) > 0
    on_point = centre == p
    visible = np.where(forward, ~blocked_fwd, ~blocked_bwd) | on_point
    out |= visible & in_range & (forward | (centre < p) | on_point)


def visible_disk(
    occupied: BoolArray,
    center_rc: tuple[float, float],
    range_cells: float,
    *,
    sector: tuple[float, float] | None = None,
) -> Window:
    """Every cell seen in 360 deg within ``range_cells`` of ``center_rc``, by the exact rule.

    ``center_rc`` is a continuous ``(row, col)`` in cell units (cell centres at ``k + 0.5``);
    ``occupied`` is the full map's boolean obstacle mask. The window is clipped to the map.
    The target geometry is cached per sub-cell offset and range, so repeated calls at cell
    centres (the lattice) only pay for the occluders. ``sector=(yaw_grid_rad, fov_rad)``
    skips the quadrants the sector does not touch (their cells are then reported unseen);
    combine with ``sector_mask`` for the exact sector.
    """
    height, width = occupied.shape
    py, px = snap_center(center_rc)
    range_cells = _effective_range(range_cells)
    if not (math.isfinite(py) and math.isfinite(px) and range_cells >= 0.0):
        return Window(0, 0, np.zeros((0, 0), dtype=np.bool_))
    # an unclipped window around P (cells outside the map are padded as not occupied)
    row0 = math.floor(py - range_cells)
    col0 = math.floor(px - range_cells)
    rows = math.floor(py + range_cells) + 1 - row0
    cols = math.floor(px + range_cells) + 1 - col0
    clip_r0, clip_c0 = max(0, row0), max(0, col0)
    clip_r1, clip_c1 = min(height, row0 + rows), min(width, col0 + cols)
    if clip_r1 <= clip_r0 or clip_c1 <= clip_c0:
        return Window(min(max(0, row0), height), min(max(0, col0), width), np.zeros((0, 0), bool))
    if (clip_r0, clip_c0, clip_r1, clip_c1) == (row0, col0, row0 + rows, col0 + cols):
        occ = occupied[row0 : row0 + rows, col0 : col0 + cols]
    else:
        occ = np.zeros((rows, cols), dtype=np.bool_)
        occ[clip_r0 - row0 : clip_r1 - row0, clip_c0 - col0 : clip_c1 - col0] = occupied[
            clip_r0:clip_r1, clip_c0:clip_c1
        ]
    ly, lx = py - row0, px - col0
    lo_parts: list[NDArray[np.int64]] = []
    hi_parts: list[NDArray[np.int64]] = []
    key_parts: list[NDArray[np.int32]] = []
    flat_parts: list[NDArray[np.intp]] = []
    target_keys: list[NDArray[np.int32]] = []
    offset = 0
    blockers = _first_blockers(occ, ly, lx)
    for flip_rows in (False, True):
        for flip_cols in (False, True):
            view = occ[::-1] if flip_rows else occ
            view = view[:, ::-1] if flip_cols else view
            edge = blockers[::-1] if flip_rows else blockers
            edge = edge[:, ::-1] if flip_cols else edge
            if sector is not None and not _sector_touches(sector, flip_rows, flip_cols):
                continue
            qy = rows - ly if flip_rows else ly
            qx = cols - lx if flip_cols else lx
            targets = _quadrant_targets(qy, qx, rows, cols, range_cells, flip_rows, flip_cols)
            if not targets.flat.size:
                continue
            lo, hi, key = _quadrant_occluders(view, edge, qy, qx, range_cells, targets)
            lo_parts.append(lo + offset)
            hi_parts.append(hi + offset)
            key_parts.append(key)
            flat_parts.append(targets.flat)
            target_keys.append(targets.key_sorted)
            offset += int(targets.flat.size)
    mask = np.zeros((rows, cols), dtype=np.bool_)
    if offset:
        first_blocker = _stabbing_min(
            offset,
            np.concatenate(lo_parts),
            np.concatenate(hi_parts),
            np.concatenate(key_parts),
        )
        visible = first_blocker >= np.concatenate(target_keys)
        mask.reshape(-1)[np.concatenate(flat_parts)] = visible
    _axis_rays(occ, ly, lx, range_cells, mask)
    mask &= ~occ  # the segment ends inside an occupied target cell: crossed, so not seen
    mask = mask[clip_r0 - row0 : clip_r1 - row0, clip_c0 - col0 : clip_c1 - col0]
    return Window(clip_r0, clip_c0, mask)


def _sector_touches(sector: tuple[float, float], flip_rows: bool, flip_cols: bool) -> bool:
    """Whether the FoV sector meets a quadrant (grid frame: x = +col, y = -row)."""
    yaw_grid_rad, fov_rad = sector
    if fov_rad >= 1.5 * math.pi:
        return True
    # unflipped quadrant (row > py, col > px) spans grid bearings (-pi/2, 0)
    centre = (math.pi / 4 if flip_rows else -math.pi / 4) * (3.0 if flip_cols else 1.0)
    return abs(wrap_angle(centre - yaw_grid_rad)) <= fov_rad / 2.0 + math.pi / 4 + 1e-9


def sector_mask(
    window: Window, center_rc: tuple[float, float], yaw_grid_rad: float, fov_rad: float
) -> BoolArray:
    """Cells of ``window`` whose centre lies within +-fov/2 of ``yaw_grid_rad`` (grid frame).

    The grid frame has x = +col and y = -row. A FoV of 2 pi or more selects every cell; a
    cell whose centre coincides with ``center_rc`` has no bearing and is selected only then
    (an evaluator would decide it from round-off noise, so we never claim it).
    """
    rows, cols = window.shape
    if fov_rad >= 2.0 * math.pi:
        return np.ones((rows, cols), dtype=np.bool_)
    center_rc = snap_center(center_rc)
    dy = -(np.arange(window.row0, window.row0 + rows, dtype=np.float64) + 0.5 - center_rc[0])
    dx = np.arange(window.col0, window.col0 + cols, dtype=np.float64) + 0.5 - center_rc[1]
    bearing = np.arctan2(dy[:, None], dx[None, :])
    offset = np.abs((bearing - yaw_grid_rad + math.pi) % (2.0 * math.pi) - math.pi)
    selected: BoolArray = offset <= fov_rad / 2.0
    selected &= (dy[:, None] != 0.0) | (dx[None, :] != 0.0)
    return selected


def centred_window(range_cells: float) -> tuple[int, int]:
    """``(first, side)`` of ``visible_disk``'s window around a cell centre, unclipped.

    For the centre of cell ``(row, col)`` the window starts at ``(row + first, col + first)``
    and is ``side`` cells square.
    """
    effective = _effective_range(range_cells)
    first = math.floor(0.5 - effective)
    return first, math.floor(0.5 + effective) + 1 - first


def _effective_range(range_cells: float) -> float:
    """The range shrunk by 1e-9 (relative): centres exactly at the range count as out."""
    return float(range_cells) * (1.0 - 1e-9)


def snap_center(center_rc: tuple[float, float]) -> tuple[float, float]:
    """Undo world->grid round-off: coordinates within 1e-9 cell of the half-cell lattice.

    A waypoint stored at a cell centre comes back from ``world_to_rc`` as e.g.
    250.49999999999997; snapped, its rays through grid corners are exact ties again (as an
    evaluator with a tolerance sees them) and the cached lattice geometry applies. Every
    function of this module (and the oracle) applies it to its position first.
    """
    snapped = []
    for value in center_rc:
        nearest = round(value * 2.0) / 2.0
        snapped.append(nearest if abs(value - nearest) < 1e-9 else float(value))
    return snapped[0], snapped[1]


def _pose_window(
    grid: OccupancyGrid, occupied: BoolArray, pose: Pose, sensor: SensorModel
) -> Window:
    center = grid.world_to_rc((pose.x_m, pose.y_m))
    yaw_grid = grid.yaw_to_grid(pose.yaw_rad)
    disk = visible_disk(
        occupied, center, sensor.range_m / grid.resolution_m, sector=(yaw_grid, sensor.fov_rad)
    )
    sector = sector_mask(disk, center, yaw_grid, sensor.fov_rad)
    return Window(disk.row0, disk.col0, disk.mask & sector)


def seen_from_pose(
    grid: OccupancyGrid,
    pose: Pose,
    sensor: SensorModel,
    *,
    occupied: BoolArray | None = None,
) -> BoolArray:
    """Full-size mask of the cells seen from a world ``pose`` by ``sensor`` (exact rule).

    Pass ``occupied=grid.occupied`` when calling repeatedly to avoid recomputing it.
    """
    occ = grid.occupied if occupied is None else occupied
    seen = np.zeros(grid.shape, dtype=np.bool_)
    _pose_window(grid, occ, pose, sensor).paste(seen)
    return seen


def seen_by_poses(
    grid: OccupancyGrid,
    poses: Iterable[Pose],
    sensor: SensorModel,
    *,
    occupied: BoolArray | None = None,
) -> BoolArray:
    """Union of ``seen_from_pose`` over ``poses``."""
    occ = grid.occupied if occupied is None else occupied
    seen = np.zeros(grid.shape, dtype=np.bool_)
    for pose in poses:
        _pose_window(grid, occ, Pose(*pose), sensor).paste(seen)
    return seen


def full_mask(window: Window, shape: tuple[int, int]) -> BoolArray:
    """The window's mask placed into a full-size array of ``shape``."""
    result = np.zeros(shape, dtype=np.bool_)
    window.paste(result)
    return result


# --- reference implementation ------------------------------------------------------------
def _segment_crosses_cell(py: float, px: float, qy: float, qx: float, row: int, col: int) -> bool:
    """True when the segment P->Q meets the open interior of cell ``(row, col)``."""
    low, high = 0.0, 1.0
    for start, delta, edge0 in ((px, qx - px, col), (py, qy - py, row)):
        if delta == 0.0:
            if not edge0 < start < edge0 + 1:
                return False
            continue
        t0 = (edge0 - start) / delta
        t1 = (edge0 + 1 - start) / delta
        low = max(low, min(t0, t1))
        high = min(high, max(t0, t1))
    return low < high


def visibility_oracle(
    occupied: BoolArray,
    center_rc: tuple[float, float],
    range_cells: float,
    yaw_grid_rad: float | None = None,
    fov_rad: float = 2.0 * math.pi,
) -> BoolArray:
    """Brute-force reference of the visibility rule (slow; tests only). Full-size mask.

    Literal: for every cell centre in range (and in the sector when ``yaw_grid_rad`` is
    given), test the segment against every occupied cell's open interior, and at every grid
    corner strictly inside the segment, the two cells it passes between.
    """
    rows, cols = occupied.shape
    py, px = snap_center(center_rc)
    range_cells = _effective_range(range_cells)
    occ_cells = list(zip(*np.nonzero(occupied), strict=True))
    seen = np.zeros((rows, cols), dtype=np.bool_)
    for row in range(rows):
        for col in range(cols):
            qy, qx = row + 0.5, col + 0.5
            dy, dx = qy - py, qx - px
            if dy * dy + dx * dx > range_cells * range_cells:
                continue
            if occupied[row, col]:
                continue  # the segment ends inside it
            sectored = yaw_grid_rad is not None and fov_rad < 2.0 * math.pi
            if sectored and dy == 0.0 and dx == 0.0:
                continue
            if sectored:
                bearing = float(np.arctan2(-dy, dx))
                if abs(wrap_angle(bearing - float(yaw_grid_rad or 0.0))) > fov_rad / 2.0:
                    continue
            blocked = any(_segment_crosses_cell(py, px, qy, qx, r, c) for r, c in occ_cells)
            if not blocked and dy != 0.0 and dx != 0.0:
                blocked = _corner_squeeze(occupied, py, px, qy, qx)
            seen[row, col] = not blocked
    return seen


def _corner_squeeze(occupied: BoolArray, py: float, px: float, qy: float, qx: float) -> bool:
    """True when the segment passes exactly through a corner between two occupied cells."""
    rows, cols = occupied.shape
    dy, dx = qy - py, qx - px
    for ky in range(math.ceil(min(py, qy)), math.floor(max(py, qy)) + 1):
        for kx in range(math.ceil(min(px, qx)), math.floor(max(px, qx)) + 1):
            if (ky - py) * dx - (kx - px) * dy != 0.0:
                continue
            along = (ky - py) * dy + (kx - px) * dx
            if not 0.0 < along < dy * dy + dx * dx:
                continue
            # cells around the corner: (ky + a, kx + b), a, b in {-1, 0}
            before_r, before_c = (ky - 1 if dy > 0 else ky), (kx - 1 if dx > 0 else kx)
            after_r, after_c = (ky if dy > 0 else ky - 1), (kx if dx > 0 else kx - 1)
            side_a = (before_r, after_c)
            side_b = (after_r, before_c)
            if all(0 <= r < rows and 0 <= c < cols and occupied[r, c] for r, c in (side_a, side_b)):
                return True
    return False
