"""Candidate viewpoints (FaRe-CPP Step 1) and their approximate footprints (Step 2's scorer).

Two ways to propose candidate *positions* (cells of ``FreeSpace.reachable``):

* ``lattice_candidates``: one cell per ``spacing x spacing`` block of the grid, the reachable
  cell of largest clearance in the block (open views, away from walls; a corridor narrower
  than the spacing still gets its centre line). ``lattice_spacing_cells`` picks the spacing
  from the sensor range and the map resolution (see ``docs/selection.md``).
* ``frontier_candidates``: the paper's waypoint candidates -- reachable cells on the boundary
  between seen and unseen floor -- thinned to one per block the same way.

Scoring candidates with the exact visibility rule would dominate the planning time, so
``compute_footprints`` uses a fast *polar ray* kernel on a ``ScoringGrid`` (the map pooled by
an integer factor so that the range spans about ``SCORING_RANGE_CELLS`` cells): ``A`` rays of
samples every half cell, a running OR of opacity along each ray, and a precomputed table that
maps every disk cell to the ray and sample just before it. A position's footprint is stored
once for all headings: the visible floor cells sorted by bearing, so that the sector of any
heading is one (or two, across the +-pi seam) contiguous index range. Selection then reports
coverage with the exact rule of ``planner.visibility``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray

from planner.types import FreeSpace, SensorModel

__all__ = [
    "MAX_LATTICE_POSITIONS",
    "SCORING_RANGE_CELLS",
    "Footprints",
    "ScoringGrid",
    "compute_footprints",
    "frontier_candidates",
    "heading_angles",
    "lattice_candidates",
    "lattice_spacing_cells",
    "scoring_grid",
]

#: The scorer pools the map until the sensor range spans at least this many pooled cells.
SCORING_RANGE_CELLS = 50.0
#: Upper bound of lattice positions; the spacing grows on very large sites to respect it.
MAX_LATTICE_POSITIONS = 6000
#: Lattice spacing as a fraction of the sensor range (before the bounds above apply).
LATTICE_SPACING_RANGE_FRACTION = 0.1

_TWO_PI = 2.0 * math.pi
_SAMPLE_STEP = 0.5  # ray samples per pooled cell: every half cell
_FIRST_SAMPLE = 1.0  # the first sample is one cell out, so it never falls in the centre cell
_NEAR_CELL = 0.75  # samples closer than this to a target cell's centre may lie in the cell


def heading_angles(heading_step_deg: float) -> NDArray[np.float64]:
    """Headings (grid frame, [rad], from 0) at ``heading_step_deg``; at least 1, at most 360."""
    if not heading_step_deg > 0.0:
        raise ValueError(f"heading_step_deg must be positive, got {heading_step_deg}")
    count = max(1, min(360, round(360.0 / heading_step_deg)))
    return np.arange(count, dtype=np.float64) * (_TWO_PI / count)


def lattice_spacing_cells(free: FreeSpace, sensor: SensorModel) -> int:
    """Lattice spacing [cells]: ``range / 10``, at least 2 cells, grown to bound the count.

    A tenth of the range places candidates densely enough that greedy selection can put a
    viewpoint where it sees a whole room, while the candidate count stays proportional to
    the floor area over the squared range. On very large sites the spacing grows so that
    about ``MAX_LATTICE_POSITIONS`` positions remain.
    """
    res = free.grid.resolution_m
    spacing_m = max(LATTICE_SPACING_RANGE_FRACTION * sensor.range_m, 2.0 * res)
    area_m2 = float(np.count_nonzero(free.reachable)) * res * res
    spacing_m = max(spacing_m, math.sqrt(area_m2 / MAX_LATTICE_POSITIONS))
    return max(2, round(spacing_m / res))


def _best_per_block(
    mask: NDArray[np.bool_], clearance_m: NDArray[np.float32], spacing: int
) -> NDArray[np.int32]:
    """The cell of largest clearance within ``mask`` in every ``spacing``-square block.

    Ties go to the cell nearest the block centre, then to the first in row-major order, so
    the result is deterministic. Returns ``(N, 2)`` int32 ``(row, col)``, row-major by block.
    """
    rows, cols = mask.shape
    brows = -(-rows // spacing)
    bcols = -(-cols // spacing)
    pad_r = brows * spacing - rows
    pad_c = bcols * spacing - cols
    score = np.where(mask, clearance_m.astype(np.float64), -1.0)
    score = np.pad(score, ((0, pad_r), (0, pad_c)), constant_values=-1.0)
    # a tie-break below any clearance difference that matters: prefer the block centre
    offs = np.arange(spacing) - (spacing - 1) / 2.0
    centre_pen = (offs[:, None] ** 2 + offs[None, :] ** 2).ravel() * 1e-9
    blocks = score.reshape(brows, spacing, bcols, spacing).transpose(0, 2, 1, 3)
    blocks = blocks.reshape(brows, bcols, spacing * spacing)
    valid = blocks.max(axis=2) >= 0.0
    best = np.argmax(blocks - centre_pen[None, None, :], axis=2)
    br, bc = np.nonzero(valid)
    k = best[br, bc]
    out = np.empty((br.size, 2), dtype=np.int32)
    out[:, 0] = br * spacing + k // spacing
    out[:, 1] = bc * spacing + k % spacing
    return out


def lattice_candidates(free: FreeSpace, spacing_cells: int) -> NDArray[np.int32]:
    """Lattice positions: per block of ``spacing_cells``, its reachable cell of most clearance."""
    return _best_per_block(np.asarray(free.reachable), free.clearance_m, spacing_cells)


def frontier_candidates(
    free: FreeSpace, seen: NDArray[np.bool_], spacing_cells: int
) -> NDArray[np.int32]:
    """The paper's candidates: reachable cells on the boundary between seen and unseen floor.

    A reachable cell is on the boundary when it or a 4-neighbour is seen floor and it or a
    4-neighbour is unseen floor. They are thinned to one per block of ``spacing_cells``
    (the most open one), which bounds the count without leaving a stretch of boundary out.
    """
    floor = np.asarray(free.floor)
    seen_floor = floor & seen
    unseen_floor = floor & ~seen
    boundary = np.asarray(free.reachable) & _dilate4(seen_floor) & _dilate4(unseen_floor)
    return _best_per_block(boundary, free.clearance_m, spacing_cells)


def _dilate4(mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
    out = mask.copy()
    out[1:, :] |= mask[:-1, :]
    out[:-1, :] |= mask[1:, :]
    out[:, 1:] |= mask[:, :-1]
    out[:, :-1] |= mask[:, 1:]
    return out


# --- the scoring grid -------------------------------------------------------------------


@dataclass(frozen=True, slots=True, eq=False)
class ScoringGrid:
    """The map pooled by ``factor`` and padded by ``pad`` cells on every side.

    ``opaque``: a pooled cell holding any occupied cell (or padding) -- it blocks rays.
    ``weight``: how many floor cells the pooled cell holds; the unit of scored coverage.
    Both are flattened row-major with row length ``width``. ``range_cells`` is the sensor
    range in pooled cells.
    """

    factor: int
    pad: int
    height: int
    width: int
    range_cells: float
    opaque: NDArray[np.bool_]
    weight: NDArray[np.int32]

    def flat_index(self, cells: NDArray[np.int32]) -> NDArray[np.int64]:
        """Flat pooled index of fine-grid cells ``(N, 2)``."""
        rows = cells[:, 0].astype(np.int64) // self.factor + self.pad
        cols = cells[:, 1].astype(np.int64) // self.factor + self.pad
        return rows * self.width + cols

    def pooled_weights(self, floor_cells: NDArray[np.bool_]) -> NDArray[np.int32]:
        """``weight`` recomputed for another fine mask (e.g. the floor not yet seen)."""
        return _pool_sum(floor_cells, self.factor, self.pad)


def _pool_sum(mask: NDArray[np.bool_], factor: int, pad: int) -> NDArray[np.int32]:
    rows, cols = mask.shape
    prow = -(-rows // factor)
    pcol = -(-cols // factor)
    full = np.zeros((prow * factor, pcol * factor), dtype=np.int32)
    full[:rows, :cols] = mask
    pooled = full.reshape(prow, factor, pcol, factor).sum(axis=(1, 3), dtype=np.int32)
    return np.pad(pooled, pad).ravel()


def scoring_grid(free: FreeSpace, sensor: SensorModel) -> ScoringGrid:
    """Pool the map so the range spans about ``SCORING_RANGE_CELLS`` pooled cells (factor >= 1)."""
    grid = free.grid
    range_fine = sensor.range_m / grid.resolution_m
    factor = max(1, math.floor(range_fine / SCORING_RANGE_CELLS))
    range_cells = range_fine / factor
    pad = math.floor(range_cells) + 2
    rows, cols = grid.shape
    prow = -(-rows // factor)
    pcol = -(-cols // factor)
    occ = np.zeros((prow * factor, pcol * factor), dtype=bool)
    occ[:rows, :cols] = grid.occupied
    pooled_occ = occ.reshape(prow, factor, pcol, factor).any(axis=(1, 3))
    opaque = np.pad(pooled_occ, pad, constant_values=True)
    weight = _pool_sum(np.asarray(free.floor), factor, pad)
    return ScoringGrid(
        factor=factor,
        pad=pad,
        height=prow + 2 * pad,
        width=pcol + 2 * pad,
        range_cells=range_cells,
        opaque=opaque.ravel(),
        weight=weight,
    )


# --- the polar ray kernel ---------------------------------------------------------------


@dataclass(frozen=True, slots=True, eq=False)
class _RayTables:
    """Window-local tables for one range: ray samples and the disk cells they serve.

    The window is ``(2 half + 1)`` cells square, centred on the position. ``sample_local``
    lists the flat window offsets of the samples, ray-major (``rays x samples``);
    ``disk_local`` the disk cells, sorted by bearing; a disk cell on ray ``disk_ray`` is
    visible when no opaque sample precedes index ``disk_before`` on that ray.
    """

    half: int
    rays: int
    samples: int
    sample_local: NDArray[np.int64]
    disk_row: NDArray[np.int64]
    disk_col: NDArray[np.int64]
    disk_local: NDArray[np.int64]
    disk_bearing: NDArray[np.float32]
    disk_ray: NDArray[np.int64]
    disk_before: NDArray[np.int64]


@lru_cache(maxsize=8)
def _ray_tables(range_cells: float) -> _RayTables:
    reach = math.floor(range_cells)
    half = reach + 1
    side = 2 * half + 1
    rays = max(8, 8 * math.ceil(_TWO_PI * range_cells / 8.0))
    # the farthest sample any disk cell needs lies _NEAR_CELL short of the range
    samples = max(1, math.floor((range_cells - _NEAR_CELL - _FIRST_SAMPLE) / _SAMPLE_STEP) + 1)
    theta = np.arange(rays) * (_TWO_PI / rays)
    rho = _FIRST_SAMPLE + _SAMPLE_STEP * np.arange(samples)
    srow = np.rint(-np.sin(theta)[:, None] * rho[None, :]).astype(np.int64)
    scol = np.rint(np.cos(theta)[:, None] * rho[None, :]).astype(np.int64)
    sample_local = ((srow + half) * side + (scol + half)).ravel()

    drow, dcol = np.mgrid[-reach : reach + 1, -reach : reach + 1]
    drow = drow.ravel()
    dcol = dcol.ravel()
    dist = np.hypot(drow, dcol)
    keep = dist <= range_cells
    drow, dcol, dist = drow[keep], dcol[keep], dist[keep]
    bearing = np.mod(np.arctan2(-drow, dcol), _TWO_PI).astype(np.float32)
    bearing[bearing >= np.float32(_TWO_PI)] = 0.0
    order = np.lexsort((dist, bearing))
    drow, dcol, dist, bearing = drow[order], dcol[order], dist[order], bearing[order]
    ray = np.rint(bearing.astype(np.float64) * (rays / _TWO_PI)).astype(np.int64) % rays
    before = np.floor((dist - _NEAR_CELL - _FIRST_SAMPLE) / _SAMPLE_STEP).astype(np.int64) + 1
    before = np.clip(before, 0, samples)
    return _RayTables(
        half=half,
        rays=rays,
        samples=samples,
        sample_local=sample_local,
        disk_row=drow.astype(np.int64),
        disk_col=dcol.astype(np.int64),
        disk_local=(drow + half) * side + (dcol + half),
        disk_bearing=bearing,
        disk_ray=ray,
        disk_before=before,
    )


@dataclass(frozen=True, slots=True, eq=False)
class Footprints:
    """Approximate footprints of candidate positions for every heading, stored compactly.

    Position ``p`` sees the pooled floor cells ``index[offset[p]:offset[p + 1]]`` (flat
    ``ScoringGrid`` indices, sorted by bearing). Its footprint at heading ``h``
    is the index range ``[lo[p, h], hi[p, h])`` relative to ``offset[p]``, or, where
    ``wraps[p, h]``, the two ranges ``[lo, n_p)`` and ``[0, hi)`` across the +-pi seam.
    ``cells`` are the fine-grid positions ``(N, 2)``; ``headings_rad`` are grid-frame.
    """

    cells: NDArray[np.int32]
    headings_rad: NDArray[np.float64]
    index: NDArray[np.int64]
    offset: NDArray[np.int64]
    lo: NDArray[np.int64]
    hi: NDArray[np.int64]
    wraps: NDArray[np.bool_]

    @property
    def count(self) -> int:
        return int(self.cells.shape[0])

    def all_gains(self, weight: NDArray[np.int32]) -> NDArray[np.int64]:
        """``(N, H)`` scored gain of every position and heading for the weights left."""
        vals = weight[self.index].astype(np.int64)
        csum = np.concatenate(([0], np.cumsum(vals)))
        start = self.offset[:-1, None]
        low = csum[start + self.lo]
        high = csum[start + self.hi]
        total = (csum[self.offset[1:]] - csum[self.offset[:-1]])[:, None]
        return np.where(self.wraps, total - (low - high), high - low)

    def gains(self, weight: NDArray[np.int32], position: int) -> NDArray[np.int64]:
        """``(H,)`` scored gain of one position for every heading."""
        seg = self.index[self.offset[position] : self.offset[position + 1]]
        csum = np.concatenate(([0], np.cumsum(weight[seg], dtype=np.int64)))
        low = csum[self.lo[position]]
        high = csum[self.hi[position]]
        return np.where(self.wraps[position], csum[-1] - (low - high), high - low)

    def gains_of(
        self, weight: NDArray[np.int32], positions: NDArray[np.int64]
    ) -> NDArray[np.int64]:
        """``(len(positions), H)`` scored gains of some positions (one vectorised pass)."""
        if positions.size == 0:
            return np.zeros((0, self.headings_rad.size), dtype=np.int64)
        starts = self.offset[positions]
        ends = self.offset[positions + 1]
        lengths = ends - starts
        seg_offset = np.concatenate(([0], np.cumsum(lengths)))
        # flat positions of the wanted entries without a Python loop
        gather = np.arange(int(seg_offset[-1]), dtype=np.int64)
        gather += np.repeat(starts - seg_offset[:-1], lengths)
        csum = np.concatenate(([0], np.cumsum(weight[self.index[gather]], dtype=np.int64)))
        base = seg_offset[:-1, None]
        low = csum[base + self.lo[positions]]
        high = csum[base + self.hi[positions]]
        total = (csum[seg_offset[1:]] - csum[seg_offset[:-1]])[:, None]
        return np.where(self.wraps[positions], total - (low - high), high - low)

    def sector(self, position: int, heading: int) -> NDArray[np.int64]:
        """Flat pooled indices seen by ``position`` at heading index ``heading``."""
        seg = self.index[self.offset[position] : self.offset[position + 1]]
        low = int(self.lo[position, heading])
        high = int(self.hi[position, heading])
        if self.wraps[position, heading]:
            return np.concatenate((seg[low:], seg[:high]))
        return seg[low:high]


def compute_footprints(
    scoring: ScoringGrid,
    cells: NDArray[np.int32],
    headings_rad: NDArray[np.float64],
    fov_rad: float,
    *,
    should_stop: Callable[[], bool] | None = None,
    progress: Callable[[float], None] | None = None,
) -> Footprints | None:
    """Scored footprints of ``cells`` (fine grid) for every heading; ``None`` if stopped.

    Rays are processed for chunks of positions at once (one gather of opacity samples, a
    running OR along each ray, one gather per disk cell), so the cost is a few numpy calls
    per chunk, about ``4 pi R^2`` samples per position for a range of ``R`` pooled cells.
    """
    tables = _ray_tables(scoring.range_cells)
    half = tables.half
    side = 2 * half + 1
    base = scoring.flat_index(cells)
    disk_offset = tables.disk_row * scoring.width + tables.disk_col
    opaque2d = scoring.opaque.reshape(scoring.height, scoring.width)
    floor2d = (scoring.weight > 0).reshape(scoring.height, scoring.width)
    opaque_windows = sliding_window_view(opaque2d, (side, side))
    floor_windows = sliding_window_view(floor2d, (side, side))
    corner_row = base // scoring.width - half
    corner_col = base % scoring.width - half
    disk_lo, disk_hi, wraps_h = _disk_sector_bounds(tables.disk_bearing, headings_rad, fov_rad)
    per_position = max(tables.rays * tables.samples, side * side)
    chunk = max(1, min(256, 2_000_000 // per_position))
    index_parts: list[NDArray[np.int64]] = []
    count_parts: list[NDArray[np.int64]] = []
    lo_parts: list[NDArray[np.int64]] = []
    hi_parts: list[NDArray[np.int64]] = []
    n = base.size
    for first in range(0, n, chunk):
        if should_stop is not None and should_stop():
            return None
        rows = corner_row[first : first + chunk]
        cols = corner_col[first : first + chunk]
        size = rows.size
        window = opaque_windows[rows, cols].reshape(size, -1)
        ray_samples = np.take(window, tables.sample_local, axis=1)
        ray_samples = ray_samples.reshape(size, tables.rays, tables.samples)
        # index of the first opaque sample on each ray (``samples`` where there is none)
        first_opaque = np.where(
            ray_samples.any(axis=2), np.argmax(ray_samples, axis=2), tables.samples
        )
        visible = np.take(first_opaque, tables.disk_ray, axis=1) >= tables.disk_before
        visible &= np.take(floor_windows[rows, cols].reshape(size, -1), tables.disk_local, axis=1)
        which, column = np.nonzero(visible)
        index_parts.append(base[first : first + chunk][which] + disk_offset[column])
        count_parts.append(np.bincount(which, minlength=size).astype(np.int64))
        # visible cells are a bearing-sorted subsequence of the disk: a sector's bounds are
        # the number of visible cells before the disk's own bounds
        rank = np.zeros((size, visible.shape[1] + 1), dtype=np.int32)
        np.cumsum(visible, axis=1, dtype=np.int32, out=rank[:, 1:])
        lo_parts.append(rank[:, disk_lo].astype(np.int64))
        hi_parts.append(rank[:, disk_hi].astype(np.int64))
        if progress is not None:
            progress(min(1.0, (first + size) / n))
    heads = headings_rad.size
    index = np.concatenate(index_parts) if index_parts else np.zeros(0, np.int64)
    counts = np.concatenate(count_parts) if count_parts else np.zeros(0, np.int64)
    offset = np.concatenate(([0], np.cumsum(counts))).astype(np.int64)
    lo = np.concatenate(lo_parts) if lo_parts else np.zeros((0, heads), np.int64)
    hi = np.concatenate(hi_parts) if hi_parts else np.zeros((0, heads), np.int64)
    wraps = np.repeat(wraps_h[None, :], counts.size, axis=0)
    return Footprints(
        cells=np.asarray(cells, dtype=np.int32),
        headings_rad=headings_rad,
        index=index,
        offset=offset,
        lo=lo,
        hi=hi,
        wraps=wraps,
    )


def _disk_sector_bounds(
    disk_bearing: NDArray[np.float32], headings_rad: NDArray[np.float64], fov_rad: float
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_]]:
    """Per heading, the bearing-sorted disk index range ``[lo, hi)`` of the sector.

    Where the sector crosses bearing 0 (``wraps``) it is ``[lo, end) + [0, hi)``.
    """
    size = disk_bearing.size
    heads = headings_rad.size
    if fov_rad >= _TWO_PI:
        lo = np.zeros(heads, dtype=np.int64)
        hi = np.full(heads, size, dtype=np.int64)
        return lo, hi, np.zeros(heads, dtype=bool)
    half = fov_rad / 2.0
    start = np.mod(headings_rad - half, _TWO_PI)
    end = np.mod(headings_rad + half, _TWO_PI)
    bearing = disk_bearing.astype(np.float64)
    lo = np.searchsorted(bearing, start, side="left").astype(np.int64)
    hi = np.searchsorted(bearing, end, side="right").astype(np.int64)
    return lo, hi, start > end
