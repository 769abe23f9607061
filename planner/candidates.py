"""Candidate viewpoints (FaRe-CPP Step 1) and their approximate footprints (Step 2's scorer).

Two ways to propose candidate *positions* (cells of ``FreeSpace.reachable``):

* ``lattice_candidates``: one cell per ``spacing x spacing`` block of the grid, the reachable
  cell of largest clearance in the block (open views, away from walls; a corridor narrower
  than the spacing still gets its centre line). ``lattice_spacing_cells`` picks the spacing
  from the sensor range and the map resolution (see ``docs/selection.md``).
* ``frontier_candidates``: the paper's waypoint candidates -- reachable cells on the boundary
  between seen and unseen floor -- thinned to one per block the same way.

For short-range sensors ``planner.lanes.lane_stops`` adds forward-looking stops along
parallel lanes (the lane sweep, its own module).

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

from fare_patrol.planner.types import FreeSpace, SensorModel

__all__ = [
    "MAX_LATTICE_POSITIONS",
    "SCORING_RANGE_CELLS",
    "Footprints",
    "RestrictedFootprints",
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
    tiles = score.reshape(brows, spacing, bcols, spacing).transpose(0, 2, 1, 3)
    blocks = tiles.reshape(brows, bcols, spacing * spacing)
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


def _pool_sum(mask: NDArray[np.bool_], factor: int, pad: int) -> NDArray[np.int32]:
    rows, cols = mask.shape
    prow = -(-rows // factor)
    pcol = -(-cols // factor)
    full = np.zeros((prow * factor, pcol * factor), dtype=np.int32)
    full[:rows, :cols] = mask
    pooled = full.reshape(prow, factor, pcol, factor).sum(axis=(1, 3), dtype=np.int32)
    return np.pad(pooled, pad).ravel()


def scoring_grid(
    free: FreeSpace, sensor: SensorModel, range_cells: float | None = None
) -> ScoringGrid:
    """Pool the map so the range spans about ``range_cells`` pooled cells (factor >= 1).

    ``range_cells`` defaults to ``SCORING_RANGE_CELLS``.
    """
    grid = free.grid
    range_fine = sensor.range_m / grid.resolution_m
    target = SCORING_RANGE_CELLS if range_cells is None else range_cells
    factor = max(1, math.floor(range_fine / target))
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
    disk_bearing: NDArray[np.float64]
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
    # the position's own cell has no bearing; it is left out of the scored footprint
    keep = (dist <= range_cells) & (dist > 0.0)
    drow, dcol, dist = drow[keep], dcol[keep], dist[keep]
    bearing = np.mod(np.arctan2(-drow, dcol), _TWO_PI)
    bearing[bearing >= _TWO_PI] = 0.0
    order = np.lexsort((dist, bearing))
    drow, dcol, dist, bearing = drow[order], dcol[order], dist[order], bearing[order]
    ray = np.rint(bearing * (rays / _TWO_PI)).astype(np.int64) % rays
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
    ``ScoringGrid`` indices, sorted by bearing). The sector edges of all headings cut the
    circle into arcs; ``piece_start[p, j]`` (relative to ``offset[p]``) is where piece ``j``
    of that bearing order begins, and ``piece_heading[j, h]`` is 1 where piece ``j`` lies in
    the sector of heading ``h``. A sector's gain is then a sum of a few piece sums, and all
    piece sums of all positions are one ``np.add.reduceat``. ``cells`` are the fine-grid
    positions ``(N, 2)``; ``headings_rad`` are grid-frame.
    """

    cells: NDArray[np.int32]
    headings_rad: NDArray[np.float64]
    index: NDArray[np.int64]
    offset: NDArray[np.int64]
    piece_start: NDArray[np.int64]
    piece_heading: NDArray[np.float64]

    @property
    def count(self) -> int:
        return int(self.cells.shape[0])

    def _piece_gains(
        self, vals: NDArray[np.int32], starts: NDArray[np.int64], ends: NDArray[np.int64]
    ) -> NDArray[np.int64]:
        """Sector gains from the weights ``vals`` of concatenated segments.

        ``starts`` (rows x pieces) are absolute piece starts into ``vals``; ``ends`` the
        absolute segment ends per row.
        """
        rows, pieces = starts.shape
        if rows == 0:
            return np.zeros((0, self.headings_rad.size), dtype=np.int64)
        flat = starts.ravel()
        padded = np.concatenate((vals, np.zeros(1, dtype=vals.dtype)))
        sums = np.add.reduceat(padded, np.minimum(flat, vals.size)).reshape(rows, pieces)
        nxt = np.empty_like(starts)
        nxt[:, :-1] = starts[:, 1:]
        nxt[:, -1] = ends
        sums = np.where(nxt > starts, sums, 0)
        gains = sums.astype(np.float64) @ self.piece_heading
        return np.rint(gains).astype(np.int64)

    def all_gains(self, weight: NDArray[np.int32]) -> NDArray[np.int64]:
        """``(N, H)`` scored gain of every position and heading for the weights left."""
        vals = np.take(weight, self.index)
        starts = self.piece_start + self.offset[:-1, None]
        return self._piece_gains(vals, starts, self.offset[1:])

    def gains(self, weight: NDArray[np.int32], position: int) -> NDArray[np.int64]:
        """``(H,)`` scored gain of one position for every heading."""
        seg = self.index[self.offset[position] : self.offset[position + 1]]
        vals = np.take(weight, seg)
        starts = self.piece_start[position : position + 1]
        row: NDArray[np.int64] = self._piece_gains(
            vals, starts, np.array([seg.size], dtype=np.int64)
        )[0]
        return row

    def gains_of(
        self, weight: NDArray[np.int32], positions: NDArray[np.int64]
    ) -> NDArray[np.int64]:
        """``(len(positions), H)`` scored gains of some positions (one vectorised pass)."""
        if positions.size == 0:
            return np.zeros((0, self.headings_rad.size), dtype=np.int64)
        if positions.size * 2 > self.count:
            return self.all_gains(weight)[positions]
        starts = self.offset[positions]
        lengths = self.offset[positions + 1] - starts
        seg_offset = np.concatenate(([0], np.cumsum(lengths)))
        gather = np.arange(int(seg_offset[-1]), dtype=np.int64)
        gather += np.repeat(starts - seg_offset[:-1], lengths)
        vals = np.take(weight, np.take(self.index, gather))
        return self._piece_gains(
            vals, self.piece_start[positions] + seg_offset[:-1, None], seg_offset[1:]
        )

    def restricted(
        self, positions: NDArray[np.int64], weight: NDArray[np.int32]
    ) -> RestrictedFootprints:
        """The footprints of ``positions`` cut down to the pooled cells ``weight`` leaves > 0.

        For a search whose weights only ever fall from ``weight`` on (poses get added), the
        gains of those positions are the same on the much shorter index. ``positions`` must
        be sorted (runs of consecutive positions are gathered as one slice).
        """
        positions = np.asarray(positions, dtype=np.int64)
        if positions.size == 0:
            empty = np.zeros(0, dtype=np.int64)
            return RestrictedFootprints(
                positions, empty, np.zeros((0, self.piece_start.shape[1]), np.int64), empty, self
            )
        breaks = np.flatnonzero(np.diff(positions) != 1) + 1
        run_first = positions[np.concatenate(([0], breaks))]
        run_last = positions[np.concatenate((breaks - 1, [positions.size - 1]))]
        index = np.concatenate(
            [
                self.index[self.offset[a] : self.offset[b + 1]]
                for a, b in zip(run_first.tolist(), run_last.tolist(), strict=True)
            ]
        )
        keep = np.take(weight, index) > 0
        lengths = self.offset[positions + 1] - self.offset[positions]
        seg_offset = np.concatenate(([0], np.cumsum(lengths))).astype(np.int64)
        starts = self.piece_start[positions] + seg_offset[:-1, None]  # into ``index``
        # kept entries per piece (a piece runs to the next one's start, the last to the end)
        bounds = np.concatenate((starts, seg_offset[1:, None]), axis=1).ravel()
        padded = np.concatenate((keep, [False])).astype(np.int32)
        per_piece = np.add.reduceat(padded, np.minimum(bounds, keep.size))
        per_piece = np.where(np.diff(bounds, append=bounds[-1]) > 0, per_piece, 0)
        rank = np.concatenate(([0], np.cumsum(per_piece)))[:-1].reshape(starts.shape[0], -1)
        return RestrictedFootprints(
            positions=positions,
            index=index[keep],
            piece_start=rank[:, :-1].copy(),
            ends=rank[:, -1].copy(),
            parent=self,
        )

    def sector(self, position: int, heading: int) -> NDArray[np.int64]:
        """Flat pooled indices seen by ``position`` at heading index ``heading``."""
        seg = self.index[self.offset[position] : self.offset[position + 1]]
        starts = self.piece_start[position]
        ends = np.append(starts[1:], seg.size)
        parts = [
            seg[a:b]
            for a, b, inside in zip(starts, ends, self.piece_heading[:, heading], strict=True)
            if inside > 0.5
        ]
        return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)


@dataclass(frozen=True, slots=True, eq=False)
class RestrictedFootprints:
    """Some positions' footprints on fewer pooled cells (``Footprints.restricted``).

    ``index`` holds the kept flat pooled cells of all ``positions`` one after the other;
    ``piece_start[i, j]`` is where piece ``j`` of position ``i`` starts in it (absolute) and
    ``ends[i]`` where position ``i`` ends.
    """

    positions: NDArray[np.int64]
    index: NDArray[np.int64]
    piece_start: NDArray[np.int64]
    ends: NDArray[np.int64]
    parent: Footprints

    def gains(self, weight: NDArray[np.int32]) -> NDArray[np.int64]:
        """``(len(positions), H)`` scored gains for ``weight`` (at most the creation weight)."""
        return self.parent._piece_gains(np.take(weight, self.index), self.piece_start, self.ends)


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

    Rays are processed for chunks of positions at once (one gather of opacity samples, the
    first opaque sample of each ray, one gather per disk cell), so the cost is a few numpy
    calls per chunk, about ``4 pi R^2`` samples per position for a range of ``R`` pooled
    cells.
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
    disk_piece_start, piece_heading = _disk_pieces(tables.disk_bearing, headings_rad, fov_rad)
    per_position = max(tables.rays * tables.samples, side * side)
    chunk = max(1, min(256, 2_000_000 // per_position))
    index_parts: list[NDArray[np.int64]] = []
    count_parts: list[NDArray[np.int64]] = []
    piece_parts: list[NDArray[np.int64]] = []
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
        # visible cells are a bearing-sorted subsequence of the disk: a piece starts after
        # the visible cells that precede the disk's own piece start
        rank = np.zeros((size, visible.shape[1] + 1), dtype=np.int32)
        np.cumsum(visible, axis=1, dtype=np.int32, out=rank[:, 1:])
        piece_parts.append(rank[:, disk_piece_start].astype(np.int64))
        if progress is not None:
            progress(min(1.0, (first + size) / n))
    pieces = disk_piece_start.size
    index = np.concatenate(index_parts) if index_parts else np.zeros(0, np.int64)
    counts = np.concatenate(count_parts) if count_parts else np.zeros(0, np.int64)
    offset = np.concatenate(([0], np.cumsum(counts))).astype(np.int64)
    piece_start = np.concatenate(piece_parts) if piece_parts else np.zeros((0, pieces), np.int64)
    return Footprints(
        cells=np.asarray(cells, dtype=np.int32),
        headings_rad=headings_rad,
        index=index,
        offset=offset,
        piece_start=piece_start,
        piece_heading=piece_heading,
    )


def _disk_pieces(
    disk_bearing: NDArray[np.float64], headings_rad: NDArray[np.float64], fov_rad: float
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Cut the bearing-sorted disk at every sector edge.

    Returns the disk index where each piece starts (the first piece starts at 0) and the
    ``(pieces, H)`` 0/1 matrix of which piece lies in which heading's sector (a piece is in
    a sector when its middle bearing is).
    """
    heads = headings_rad.size
    if fov_rad >= _TWO_PI:
        return np.zeros(1, dtype=np.int64), np.ones((1, heads), dtype=np.float64)
    half = fov_rad / 2.0
    edges = np.unique(np.mod(np.concatenate((headings_rad - half, headings_rad + half)), _TWO_PI))
    starts = np.concatenate(([0], np.searchsorted(disk_bearing, edges, side="left")))
    # piece j spans bearings [edges[j - 1], edges[j]); piece 0 wraps around from the last edge
    lower = np.concatenate(([edges[-1] - _TWO_PI], edges))
    upper = np.concatenate((edges, [edges[0] + _TWO_PI]))
    middle = (lower + upper) / 2.0
    offset = np.abs((middle[:, None] - headings_rad[None, :] + math.pi) % _TWO_PI - math.pi)
    inside = (offset <= half).astype(np.float64)
    return starts.astype(np.int64), inside
