"""Waypoint selection: where the patrol robot stops and where it looks (FaRe-CPP Steps 1-3).

``select_viewpoints(free, options)`` returns an unordered ``Selection`` by one of two
strategies (``options.strategy``); see ``docs/selection.md`` for the full description.

* ``lattice`` (default): candidate poses are the cells of ``candidates.lattice_candidates``
  times the headings at ``options.heading_step_deg``. Their footprints are scored once with
  the fast polar kernel of ``planner.candidates``. A lazy cost-benefit greedy picks the pose
  that adds the most unseen floor per second of patrol time it adds (cheapest insertion into
  the loop through the poses so far, geodesic on a graph of the lattice, plus its turns);
  as in the accelerated greedy of Minoux, gains only shrink, so stale bounds are re-scored
  only while they are on top. It stops when the floor seen by the *exact* rule reaches
  ``options.coverage_target`` plus a small margin. A pruning pass drops every viewpoint the
  others make redundant, and each viewpoint gets the alternative headings whose single
  swap keeps the target, for the ordering stage to pick from.
* ``frontier``: the paper's loop. Start at the start pose; the candidates are reachable
  cells on the boundary between seen and unseen floor; the pose of largest coverage gain
  (over all headings) becomes the next waypoint; repeat until the seen area exceeds
  ``A_min = options.frontier_area_min_fraction`` of the floor, or the relative gain
  ``dA / A`` falls below ``options.frontier_gain_eps``, or no candidate is left.

Both keep the seen set with the exact rule of ``planner.visibility`` (each chosen pose costs
one ``visible_disk``) and feed the floor still unseen back to the scorer, so the scorer's
approximations never decide coverage. Decisions use a slightly *conservative* sensor (range
and FoV shrunk by a hair) so that rounding of the pose in ``plan.json`` cannot lose a cell;
``Selection.seen`` and ``Selection.coverage`` are recomputed with the true sensor.
Deterministic: no randomness, ties broken by candidate order.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from fare_patrol.planner.candidates import (
    Footprints,
    ScoringGrid,
    compute_footprints,
    frontier_candidates,
    heading_angles,
    lattice_candidates,
    lattice_spacing_cells,
    scoring_grid,
)
from fare_patrol.planner.errors import PlanningCancelled
from fare_patrol.planner.grid import Cell, Pose
from fare_patrol.planner.lanes import lane_stops, lanes_pay_off
from fare_patrol.planner.types import FreeSpace, PlanOptions, Selection, Viewpoint
from fare_patrol.planner.visibility import centred_window, seen_by_poses, visible_disk

__all__ = [
    "COVERAGE_MARGIN",
    "NEGLIGIBLE_GAIN_FRACTION",
    "NEGLIGIBLE_SECTOR_FRACTION",
    "select_viewpoints",
]

#: The lattice strategy aims this much above ``coverage_target`` (a fraction of the floor).
COVERAGE_MARGIN = 0.003
#: The lattice strategy gives up on an unreachable target when the best gain is below this
#: fraction of the floor ...
NEGLIGIBLE_GAIN_FRACTION = 5e-4
#: ... or below this fraction of one unobstructed sensor sector, whichever is smaller.
NEGLIGIBLE_SECTOR_FRACTION = 0.01
#: Decisions use the range shrunk by this much [m] and the FoV by this much [rad].
_RANGE_GUARD_M = 1e-3
_FOV_GUARD_RAD = 2e-3
_TWO_PI = 2.0 * math.pi
_STOP_OVERHEAD_RAD = 1.5
_TURN_WEIGHT = 1.0
_RESCORE_BATCH = 16
_DISCONNECTED_FACTOR = 4.0
_SEED_SEARCH_RANGES = 2.0  # seed stops' distances are searched this many ranges out
#: The refinement (``planner.refine``; ``options.refine_ruins`` ruins): stops per ruin, the
#: coarse scorer's range [pooled cells], and the largest loop it runs on (beyond, its ruins
#: reach a small part of the loop and its set-up -- one tree per stop, a reorder -- costs
#: seconds).
REFINE_WINDOW = 5
REFINE_SCORING_CELLS = 25.0
REFINE_MAX_STOPS = 120

ShouldStop = Callable[[], bool]
Progress = Callable[[float], None]


def select_viewpoints(
    free: FreeSpace,
    options: PlanOptions,
    *,
    should_stop: ShouldStop | None = None,
    progress: Progress | None = None,
) -> Selection:
    """Choose the viewpoints that see ``options.coverage_target`` of ``free.floor``.

    Positions lie in ``free.reachable`` (the cell centre is the waypoint position); yaws
    are in the map frame. ``should_stop`` is polled between steps: before any viewpoint
    exists it raises ``PlanningCancelled``, afterwards the selection so far is returned
    with ``stop_reason`` saying so. ``progress`` receives fractions in [0, 1].
    """
    context = _Context.create(free, options, should_stop, progress)
    order: tuple[int, ...] | None = None
    if options.strategy == "frontier":
        chosen, reason = _frontier(context)
    else:
        chosen, reason, order = _lattice(context)
    return context.finish(chosen, reason, order)


# --- shared state -----------------------------------------------------------------------


@dataclass(frozen=True, slots=True, eq=False)
class _DiskOffsets:
    """Cell offsets around a cell centre within a range, sorted by bearing.

    ``d_row``, ``d_col`` and ``bearing`` (grid frame, ``atan2(-d_row, d_col)``) in the order
    ``_ExactView`` keeps (bearing, ties row-major); the centre itself (no bearing) is left
    out. ``window`` is ``(row0 - row, col0 - col, rows, cols)`` of ``visible_disk``'s window
    around a cell when the map does not clip it, and ``local_flat`` the offsets' flat
    indices into that window.
    """

    d_row: NDArray[np.int64]
    d_col: NDArray[np.int64]
    bearing: NDArray[np.float64]
    window: tuple[int, int, int, int]
    local_flat: NDArray[np.int64]


@lru_cache(maxsize=8)
def _disk_offsets(range_cells: float) -> _DiskOffsets:
    reach = math.floor(range_cells) + 1
    d_row, d_col = np.mgrid[-reach : reach + 1, -reach : reach + 1]
    d_row, d_col = d_row.ravel().astype(np.int64), d_col.ravel().astype(np.int64)
    near = d_row * d_row + d_col * d_col <= (range_cells + 1.0) ** 2
    keep = near & ((d_row != 0) | (d_col != 0))
    d_row, d_col = d_row[keep], d_col[keep]
    bearing = np.arctan2(-d_row.astype(np.float64), d_col.astype(np.float64))
    order = np.argsort(bearing, kind="stable")
    d_row, d_col, bearing = d_row[order], d_col[order], bearing[order]
    # visible_disk's window around a cell centre (row + 0.5, col + 0.5), unclipped
    first, side = centred_window(range_cells)
    local_flat = (d_row - first) * side + (d_col - first)
    inside = (d_row >= first) & (d_row < first + side) & (d_col >= first) & (d_col < first + side)
    d_row, d_col, bearing, local_flat = (
        d_row[inside],
        d_col[inside],
        bearing[inside],
        local_flat[inside],
    )
    return _DiskOffsets(d_row, d_col, bearing, (first, first, side, side), local_flat)


@dataclass(frozen=True, slots=True, eq=False)
class _ExactView:
    """The floor cells one position sees in 360 deg (exact rule, conservative sensor).

    ``flat`` (fine flat indices) is sorted by ``bearing`` (grid frame, in [-pi, pi]; due
    west is -pi, from ``atan2(-0.0, dx)``) so a sector is one or two index ranges. The
    position's own cell has no bearing and is kept apart in ``centre`` (it counts only for
    a FoV of 360 deg, as in ``sector_mask``).
    """

    flat: NDArray[np.int64]
    bearing: NDArray[np.float64]
    centre: NDArray[np.int64]

    def ranges(self, heading_rad: float, fov_rad: float) -> list[tuple[int, int]]:
        """Index ranges of the cells within +-fov/2 of ``heading_rad`` (closed interval)."""
        size = self.flat.size
        if fov_rad >= _TWO_PI:
            return [(0, size)]
        centre = (heading_rad + math.pi) % _TWO_PI - math.pi
        low = centre - fov_rad / 2.0
        high = centre + fov_rad / 2.0
        find = self.bearing.searchsorted
        if low < -math.pi:
            return [(int(find(low + _TWO_PI, "left")), size), (0, int(find(high, "right")))]
        if high > math.pi:
            return [(int(find(low, "left")), size), (0, int(find(high - _TWO_PI, "right")))]
        return [(int(find(low, "left")), int(find(high, "right")))]

    def cells(self, heading_rad: float, fov_rad: float) -> NDArray[np.int64]:
        parts = [self.flat[a:b] for a, b in self.ranges(heading_rad, fov_rad)]
        if fov_rad >= _TWO_PI:
            parts.append(self.centre)
        return np.concatenate(parts)


@dataclass(slots=True)
class _Pick:
    """A chosen pose: fine cell, heading index, floor cells it added when chosen."""

    cell: tuple[int, int]
    heading: int
    gain: int
    cells: NDArray[np.int64]  # flat floor cells it sees (conservative sensor)


@dataclass(slots=True, eq=False)
class _Context:
    """Everything both strategies share: the exact seen set and the scorer's residual."""

    free: FreeSpace
    options: PlanOptions
    should_stop: ShouldStop | None
    progress: Progress | None
    occupied: NDArray[np.bool_]
    floor_flat: NDArray[np.bool_]
    floor_total: int
    headings: NDArray[np.float64]
    fov_rad: float  # conservative
    range_cells: float  # conservative, fine cells
    scoring: ScoringGrid
    weight: NDArray[np.int32]  # pooled count of floor cells not yet seen (exact)
    seen: NDArray[np.bool_]  # flat, exact (conservative) seen floor
    seen_count: int
    views: dict[tuple[int, int], _ExactView]

    @classmethod
    def create(
        cls,
        free: FreeSpace,
        options: PlanOptions,
        should_stop: ShouldStop | None,
        progress: Progress | None,
    ) -> _Context:
        grid = free.grid
        sensor = options.sensor
        scoring = scoring_grid(free, sensor)
        floor_flat = np.asarray(free.floor).ravel()
        return cls(
            free=free,
            options=options,
            should_stop=should_stop,
            progress=progress,
            occupied=grid.occupied,
            floor_flat=floor_flat,
            floor_total=int(np.count_nonzero(floor_flat)),
            headings=heading_angles(options.heading_step_deg),
            fov_rad=(
                sensor.fov_rad
                if sensor.fov_rad >= _TWO_PI
                else max(0.0, sensor.fov_rad - _FOV_GUARD_RAD)
            ),
            range_cells=max(0.0, sensor.range_m - _RANGE_GUARD_M) / grid.resolution_m,
            scoring=scoring,
            weight=scoring.weight.copy(),
            seen=np.zeros(floor_flat.size, dtype=bool),
            seen_count=0,
            views={},
        )

    # -- cancellation and progress
    def stopped(self) -> bool:
        return self.should_stop is not None and bool(self.should_stop())

    def report(self, fraction: float) -> None:
        if self.progress is not None:
            self.progress(min(1.0, max(0.0, fraction)))

    # -- exact footprints
    def view(self, cell: tuple[int, int]) -> _ExactView:
        cached = self.views.get(cell)
        if cached is not None:
            return cached
        row, col = cell
        window = visible_disk(self.occupied, (row + 0.5, col + 0.5), self.range_cells)
        rows, cols = window.shape
        width = self.free.grid.cols
        # the disk's offsets come sorted by bearing (ties row-major): no sort per view
        offsets = _disk_offsets(self.range_cells)
        mask = window.mask.ravel()
        if (window.row0 - row, window.col0 - col, rows, cols) == offsets.window:
            keep = mask[offsets.local_flat]  # the window is not clipped by the map's edges
        else:
            local_r = offsets.d_row + (row - window.row0)
            local_c = offsets.d_col + (col - window.col0)
            inside = (local_r >= 0) & (local_r < rows) & (local_c >= 0) & (local_c < cols)
            keep = np.zeros(offsets.d_row.size, dtype=bool)
            keep[inside] = mask[local_r[inside] * cols + local_c[inside]]
        flat = offsets.d_row * width + offsets.d_col + (row * width + col)
        keep[keep] &= self.floor_flat[flat[keep]]
        centre = np.asarray([row * width + col], dtype=np.int64)
        at_centre = bool(
            0 <= row - window.row0 < rows
            and 0 <= col - window.col0 < cols
            and mask[(row - window.row0) * cols + (col - window.col0)]
            and self.floor_flat[centre[0]]
        )
        view = _ExactView(
            flat=flat[keep],
            bearing=offsets.bearing[keep],
            centre=centre if at_centre else centre[:0],
        )
        self.views[cell] = view
        return view

    def footprint(self, cell: tuple[int, int], heading: int) -> NDArray[np.int64]:
        return self.view(cell).cells(float(self.headings[heading]), self.fov_rad)

    def commit(self, cell: tuple[int, int], heading: int) -> _Pick:
        """Add a pose: mark its floor cells seen and take them out of the scorer's weights."""
        cells = self.footprint(cell, heading)
        new = cells[~self.seen[cells]]
        self.seen[new] = True
        self.seen_count += int(new.size)
        if new.size:
            cols = self.free.grid.cols
            pooled = self.scoring.flat_index(
                np.stack((new // cols, new % cols), axis=1).astype(np.int32)
            )
            np.subtract.at(self.weight, pooled, 1)
        return _Pick(cell=cell, heading=heading, gain=int(new.size), cells=cells)

    def new_cells(self, cell: tuple[int, int], heading: int) -> int:
        cells = self.footprint(cell, heading)
        return int(np.count_nonzero(~self.seen[cells]))

    # -- the result
    def finish(
        self, picks: list[_Pick], reason: str, order: tuple[int, ...] | None = None
    ) -> Selection:
        grid = self.free.grid
        sensor = self.options.sensor
        options = _heading_options(self, picks)
        viewpoints = []
        for pick, alternatives in zip(picks, options, strict=True):
            yaw = grid.yaw_to_world(float(self.headings[pick.heading]))
            viewpoints.append(
                Viewpoint(
                    cell=Cell(int(pick.cell[0]), int(pick.cell[1])),
                    yaw_rad=yaw,
                    gain_cells=pick.gain,
                    heading_options=tuple(
                        grid.yaw_to_world(float(self.headings[h])) for h in alternatives
                    ),
                )
            )
        poses = []
        for vp in viewpoints:
            point = grid.cell_to_world(vp.cell)
            poses.append(Pose(point.x_m, point.y_m, vp.yaw_rad))
        seen = seen_by_poses(grid, poses, sensor, occupied=self.occupied)
        seen.flags.writeable = False
        covered = int(np.count_nonzero(seen & np.asarray(self.free.floor)))
        coverage = covered / self.floor_total if self.floor_total else 0.0
        self.report(1.0)
        return Selection(
            viewpoints=tuple(viewpoints),
            seen=seen,
            coverage=coverage,
            strategy=self.options.strategy,
            stop_reason=f"{reason}; {len(viewpoints)} viewpoints see {coverage:.2%}",
            initial_order=order,
        )


# --- lattice ----------------------------------------------------------------------------


def _lattice(context: _Context) -> tuple[list[_Pick], str, tuple[int, ...] | None]:
    """The lattice strategy: picks, stop reason and the greedy's insertion loop over them.

    The loop (indices into the returned picks) is the lane sweep in its chained order with
    every gap fill at the edge where its insertion was cheapest (for a selection without
    lanes: the cheapest-insertion loop of the greedy); ``None`` if the greedy built none.
    """
    free = context.free
    options = context.options
    spacing = lattice_spacing_cells(free, options.sensor)
    use_lanes = lanes_pay_off(options.sensor, options.robot.v_lin_mps, options.robot.v_ang_radps)
    cells = lattice_candidates(free, spacing)
    seed: list[tuple[int, int]] = []
    if use_lanes:
        lanes = lane_stops(free, options.sensor, options.robot.v_lin_mps, options.robot.v_ang_radps)
        if lanes.count:
            # the fill needs no finer lattice than the stops along a lane
            spacing = max(spacing, lanes.step_cells)
            cells = lattice_candidates(free, spacing)
            # lane stops first (in their tour order), then the lattice cells not on them
            width = free.grid.cols
            taken = set((lanes.cells[:, 0].astype(np.int64) * width + lanes.cells[:, 1]).tolist())
            flat = cells[:, 0].astype(np.int64) * width + cells[:, 1]
            rest = cells[~np.isin(flat, np.fromiter(taken, dtype=np.int64))]
            cells = np.concatenate((lanes.cells, rest)).astype(np.int32)
            seed = [
                (i, _nearest_heading(context.headings, float(yaw)))
                for i, yaw in enumerate(lanes.yaw_rad.tolist())
            ]
    footprints = compute_footprints(
        context.scoring,
        cells,
        context.headings,
        context.fov_rad,
        should_stop=context.should_stop,
        progress=lambda f: context.report(0.5 * f),
    )
    if footprints is None:
        raise PlanningCancelled("waypoint selection cancelled while scoring candidates")
    target = min(1.0, options.coverage_target + COVERAGE_MARGIN)
    target_cells = math.ceil(target * context.floor_total - 1e-9)
    negligible = _negligible_cells(context)
    graph = _lattice_graph(context, footprints.cells, spacing, octile=not seed)
    picks, reason, loop = _travel_greedy(context, footprints, graph, target_cells, negligible, seed)
    if seed:
        reason = f"{reason}; lane sweep of {len(seed)} forward-looking stops, then the greedy fill"
    context.report(0.9)
    kept = _prune(context, picks, target_cells)
    # the loop order survives pruning: the remaining picks keep their places on it
    index = {id(pick): k for k, pick in enumerate(kept)}
    order = tuple(index[id(picks[slot])] for slot in loop if id(picks[slot]) in index)
    refine = options.refine_ruins > 0 and not seed and 3 <= len(kept) <= REFINE_MAX_STOPS
    if refine and len(order) == len(kept):
        kept = _refine(context, footprints, graph, [kept[k] for k in order], target_cells)
        order = tuple(range(len(kept)))
        reason = f"{reason}; refined on the loop time"
    return kept, reason, (order if len(order) == len(kept) and kept else None)


def _refine(
    context: _Context,
    footprints: Footprints,
    graph: csr_matrix,
    loop: list[_Pick],
    target_cells: int,
) -> list[_Pick]:
    """``refine.refine_cover`` over the greedy's loop; the picks in the refined loop order.

    The search scores candidates on a coarser pooled grid (``REFINE_SCORING_CELLS``): it
    rescores a neighbourhood at every insertion, and the exact rule decides anyway.
    """
    from fare_patrol.planner.refine import CoverProblem, refine_cover

    robot = context.options.robot
    cells_of = [(int(r), int(c)) for r, c in footprints.cells.tolist()]
    position_of = {cell: k for k, cell in enumerate(cells_of)}
    coarse = scoring_grid(context.free, context.options.sensor, REFINE_SCORING_CELLS)
    coarse_footprints = compute_footprints(
        coarse, footprints.cells, context.headings, context.fov_rad, should_stop=context.should_stop
    )
    if coarse_footprints is None:  # stopped: keep the greedy's loop
        return loop
    problem = CoverProblem(
        footprints=coarse_footprints,
        scoring=coarse,
        view=lambda position: context.view(cells_of[position]),
        fov_rad=context.fov_rad,
        headings_rad=context.headings,
        floor_flat=context.floor_flat,
        grid_cols=context.free.grid.cols,
        need_cells=target_cells,
        negligible_cells=_negligible_cells(context),
        graph=graph,
        resolution_m=context.free.grid.resolution_m,
        v_lin_mps=robot.v_lin_mps,
        v_ang_radps=robot.v_ang_radps,
        stop_overhead_s=_STOP_OVERHEAD_RAD / robot.v_ang_radps,
        range_cells=context.range_cells,
    )
    stops = [(position_of[pick.cell], pick.heading) for pick in loop]
    ruins = context.options.refine_ruins
    refined = refine_cover(
        problem, stops, window=REFINE_WINDOW, max_ruins=ruins, should_stop=context.should_stop
    )
    seen = np.zeros(context.floor_flat.size, dtype=bool)
    picks = []
    for position, heading in refined:
        cell = cells_of[position]
        cells = context.footprint(cell, heading)
        picks.append(
            _Pick(cell=cell, heading=heading, gain=int(np.count_nonzero(~seen[cells])), cells=cells)
        )
        seen[cells] = True
    return picks


def _pairs_within(cells: NDArray[np.int32], radius: float) -> NDArray[np.int64]:
    """All pairs ``i < j`` of cells at most ``radius`` apart, ``(M, 2)``, sorted.

    Cells are bucketed on a grid of ``radius``; a pair lies in one bucket or in two
    neighbouring ones, so each bucket is matched with itself and four of its neighbours.
    """
    n = cells.shape[0]
    points = cells.astype(np.int64)
    size = max(1, math.ceil(radius))
    bucket = points // size
    bucket -= bucket.min(axis=0)
    width = int(bucket[:, 1].max()) + 3
    key = (bucket[:, 0] + 1) * width + bucket[:, 1] + 1
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    limit = radius * radius
    found: list[NDArray[np.int64]] = []
    for offset in (0, 1, width - 1, width, width + 1):
        lo = np.searchsorted(sorted_key, key + offset, side="left")
        hi = np.searchsorted(sorted_key, key + offset, side="right")
        counts = hi - lo
        first = np.repeat(np.arange(n, dtype=np.int64), counts)
        start = np.repeat(lo - np.concatenate(([0], np.cumsum(counts)[:-1])), counts)
        second = order[np.arange(first.size, dtype=np.int64) + start]
        if offset == 0:
            keep = first < second
            first, second = first[keep], second[keep]
        d = points[first] - points[second]
        near = (d * d).sum(axis=1) <= limit
        found.append(np.stack((first[near], second[near]), axis=1))
    pairs = np.concatenate(found)
    pairs = np.sort(pairs, axis=1)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def _lattice_graph(
    context: _Context, cells: NDArray[np.int32], spacing: int, *, octile: bool = False
) -> csr_matrix:
    """Lattice positions joined where the straight segment between them stays reachable.

    Pairs closer than ``2.5 spacing`` are candidates (neighbouring blocks and knight moves);
    each segment is sampled every half cell on ``free.reachable``. Weights in metres.
    """
    n = cells.shape[0]
    res = context.free.grid.resolution_m
    if n < 2:
        return csr_matrix((n, n))
    pairs = _pairs_within(cells, 2.5 * spacing)
    if pairs.size == 0:
        return csr_matrix((n, n))
    a = cells[pairs[:, 0]].astype(np.float64)
    b = cells[pairs[:, 1]].astype(np.float64)
    length = np.hypot(*(b - a).T)
    steps = np.maximum(1, np.ceil(length / 0.5)).astype(np.int64)
    if octile:
        # the evaluator measures 8-connected paths: a straight segment is that long
        delta = np.abs(b - a)
        length = delta.max(axis=1) + (math.sqrt(2.0) - 1.0) * delta.min(axis=1)
    owner = np.repeat(np.arange(pairs.shape[0]), steps + 1)
    first = np.concatenate(([0], np.cumsum(steps + 1)))[:-1]
    t = (np.arange(owner.size) - first[owner]) / steps[owner]
    rows = np.rint(a[owner, 0] + t * (b[owner, 0] - a[owner, 0])).astype(np.int64)
    cols = np.rint(a[owner, 1] + t * (b[owner, 1] - a[owner, 1])).astype(np.int64)
    blocked = ~np.asarray(context.free.reachable)[rows, cols]
    bad = np.zeros(pairs.shape[0], dtype=bool)
    np.logical_or.at(bad, owner, blocked)
    keep = ~bad
    weight = length[keep] * res
    return csr_matrix((weight, (pairs[keep, 0], pairs[keep, 1])), shape=(n, n))


@dataclass(slots=True, eq=False)
class _Ratios:
    """The greedy's table: scored gain, added time [s], ratio and per-position bound.

    ``dead`` marks poses never to offer again; ``bound[p]`` is the best ratio of position
    ``p`` plus a tie-break toward open positions (far below any real ratio difference).
    Rows are kept up to date one by one: only positions whose insertion changed, or that
    were re-scored, are recomputed.
    """

    table: NDArray[np.float64]
    dead: NDArray[np.bool_]
    added_s: NDArray[np.float64]
    tie_break: NDArray[np.float64]
    ratio: NDArray[np.float64]
    bound: NDArray[np.float64]

    def refresh(self, rows: NDArray[np.int64] | slice) -> None:
        self.ratio[rows] = np.where(self.dead[rows], -1.0, self.table[rows] / self.added_s[rows])
        self.bound[rows] = self.ratio[rows].max(axis=1) + self.tie_break[rows]

    def lazy_best(self, footprints: Footprints, weight: NDArray[np.int32], negligible: int) -> int:
        """The position of best ratio, re-scoring stale bounds on top (-1: none is left).

        Scored gains only shrink as the floor gets seen, so a stale gain over the current
        added time bounds a pose's ratio from above: positions are re-scored
        (``_RESCORE_BATCH`` at a time) while a stale one is on top.
        """
        n = self.table.shape[0]
        batch = min(n, _RESCORE_BATCH)
        fresh = np.zeros(n, dtype=bool)
        for _ in range(n + 1):
            top = int(np.argmax(self.bound))
            if self.bound[top] < 0.0:
                return -1
            if fresh[top]:
                return top
            stale = np.argpartition(np.where(fresh, 1.0, -self.bound), batch - 1)[:batch]
            stale = np.sort(stale[(self.bound[stale] >= 0.0) & ~fresh[stale]])
            self.table[stale] = footprints.gains_of(weight, stale.astype(np.int64))
            self.dead[stale] |= self.table[stale] < negligible
            self.refresh(stale)
            fresh[stale] = True
        return -1


def _travel_greedy(
    context: _Context,
    footprints: Footprints,
    graph: csr_matrix,
    target_cells: int,
    negligible: int,
    seed: list[tuple[int, int]] | None = None,
) -> tuple[list[_Pick], str, list[int]]:
    """Cost-benefit greedy: the pose adding the most new floor per second of patrol time.

    The time a pose adds is its cheapest insertion into the loop through the poses chosen
    so far (geodesic length on the lattice graph over ``v_lin``), plus the turns it costs
    there (from the direction of arrival to the heading and on to the direction of
    departure, over ``v_ang``), plus a small allowance per stop. The pose of best ratio
    comes from ``_Ratios.lazy_best`` (lazy evaluation, exact for the scored gains).

    Also returns the insertion loop (indices into the picks, in loop order): pick ``k`` is
    slot ``k`` of the loop, the seed in its order and every later pick at its cheapest edge.
    """
    robot = context.options.robot
    overhead_s = _STOP_OVERHEAD_RAD / robot.v_ang_radps
    n = footprints.count
    res = context.free.grid.resolution_m
    cells = footprints.cells.astype(np.float64)
    dead = np.zeros((n, context.headings.size), dtype=bool)
    loop = _Loop(n)
    picks: list[_Pick] = []
    if seed:
        _seed_loop(context, footprints, graph, seed, negligible, dead, loop, picks)
    table = footprints.all_gains(context.weight).astype(np.float64)
    dead |= table < negligible
    # equal ratios go to the more open position
    clearance = np.asarray(context.free.clearance_m)[footprints.cells[:, 0], footprints.cells[:, 1]]
    tie_break = 1e-9 * clearance.astype(np.float64) / max(1e-9, float(clearance.max(initial=0.0)))

    def added_time_s(rows: NDArray[np.int64]) -> NDArray[np.float64]:
        turns = _turns_rad(loop, cells, context.headings, rows)
        result: NDArray[np.float64] = (
            loop.cost_m[rows, None] / robot.v_lin_mps
            + _TURN_WEIGHT * turns / robot.v_ang_radps
            + overhead_s
        )
        return result

    added_s = np.full(table.shape, overhead_s)
    if loop.nodes:
        added_s = added_time_s(np.arange(n, dtype=np.int64))
    state = _Ratios(table, dead, added_s, tie_break, np.zeros_like(table), np.zeros(n))
    state.refresh(slice(None))
    for _ in range(2 * n * context.headings.size + 1):
        if context.seen_count >= target_cells:
            return picks, _reached(context, target_cells), loop.order()
        if context.stopped():
            if not picks:
                raise PlanningCancelled("waypoint selection cancelled before any viewpoint")
            return picks, "stopped by the caller before the target", loop.order()
        choice = state.lazy_best(footprints, context.weight, negligible)
        if choice < 0:
            return picks, _exhausted(context, target_cells), loop.order()
        heading = int(np.argmax(state.ratio[choice]))
        cell = (int(footprints.cells[choice, 0]), int(footprints.cells[choice, 1]))
        if context.new_cells(cell, heading) < negligible:
            # the scorer saw floor the exact rule does not: never offer this pose again
            state.dead[choice, heading] = True
            state.ratio[choice, heading] = -1.0
            state.bound[choice] = state.ratio[choice].max() + tie_break[choice]
            continue
        picks.append(context.commit(cell, heading))
        state.dead[choice] = True  # one viewpoint per position
        row = dijkstra(graph, directed=False, indices=choice)
        # positions the lattice graph does not connect: a generous straight-line guess
        fallback = _DISCONNECTED_FACTOR * np.hypot(*(cells - cells[choice]).T) * res
        changed = loop.insert(choice, np.where(np.isfinite(row), row, fallback))
        state.added_s[changed] = added_time_s(changed)
        state.refresh(changed)
        state.bound[choice] = -1.0
        context.report(0.5 + 0.4 * min(1.0, context.seen_count / max(1, target_cells)))
    return picks, _exhausted(context, target_cells), loop.order()


def _seed_loop(
    context: _Context,
    footprints: Footprints,
    graph: csr_matrix,
    seed: list[tuple[int, int]],
    negligible: int,
    dead: NDArray[np.bool_],
    loop: _Loop,
    picks: list[_Pick],
) -> None:
    """Commit the lane stops (``seed``: position, heading) and seed ``loop`` with them.

    A stop that adds less than ``negligible`` is skipped. The distances from every stop
    are searched as far as a fill next to it can matter (``_SEED_SEARCH_RANGES``); the
    loop's own edges (stop to the next stop) are always exact.
    """
    res = context.free.grid.resolution_m
    cells = footprints.cells.astype(np.float64)
    kept: list[int] = []
    for position, heading in seed:
        cell = (int(footprints.cells[position, 0]), int(footprints.cells[position, 1]))
        if context.new_cells(cell, heading) < negligible:
            continue
        picks.append(context.commit(cell, heading))
        kept.append(position)
        dead[position] = True
    if not kept:
        return
    sources = np.asarray(kept)
    limit_m = _SEED_SEARCH_RANGES * context.options.sensor.range_m
    rows = np.atleast_2d(dijkstra(graph, directed=False, indices=sources, limit=limit_m))
    beyond = np.flatnonzero(~np.isfinite(rows[np.arange(sources.size), np.roll(sources, -1)]))
    if beyond.size:
        rows[beyond] = np.atleast_2d(dijkstra(graph, directed=False, indices=sources[beyond]))
    for k, position in enumerate(kept):
        fallback = _DISCONNECTED_FACTOR * np.hypot(*(cells - cells[position]).T) * res
        rows[k] = np.where(np.isfinite(rows[k]), rows[k], fallback)
    loop.seed(kept, rows)


def _turns_rad(
    loop: _Loop,
    cells: NDArray[np.float64],
    headings: NDArray[np.float64],
    which: NDArray[np.int64],
) -> NDArray[np.float64]:
    """``(len(which), H)`` turning [rad] at positions ``which`` if inserted at their best edge.

    Arrival and departure directions are the straight lines from and to the edge's ends
    (grid frame); an empty loop turns nowhere.
    """
    if not loop.nodes:
        return np.zeros((which.size, headings.size))
    nodes = np.asarray(loop.nodes, dtype=np.int64)
    succ = np.asarray(loop.succ, dtype=np.int64)
    edge = loop.edge[which]
    here = cells[which]
    before = cells[nodes[edge]]
    after = cells[nodes[succ[edge]]]
    arrive = np.arctan2(-(here[:, 0] - before[:, 0]), here[:, 1] - before[:, 1])
    depart = np.arctan2(-(after[:, 0] - here[:, 0]), after[:, 1] - here[:, 1])
    turn_in = np.abs((headings[None, :] - arrive[:, None] + math.pi) % _TWO_PI - math.pi)
    turn_out = np.abs((depart[:, None] - headings[None, :] + math.pi) % _TWO_PI - math.pi)
    result: NDArray[np.float64] = turn_in + turn_out
    return result


class _Loop:
    """A loop through chosen positions, grown by cheapest insertion.

    Keeps, for every candidate position, the least extra length [m] of inserting it
    (``cost_m``) and the loop edge where that happens, updated incrementally: only the
    positions whose best edge was split are recomputed over all edges.
    """

    def __init__(self, n: int) -> None:
        self.n = n
        self.nodes: list[int] = []  # slot -> position
        self.succ: list[int] = []  # slot -> next slot along the loop
        self.rows = np.zeros((0, n))  # slot -> distances [m] to every position
        self.cost_m = np.zeros(n)
        self.edge = np.zeros(n, dtype=np.int64)  # slot where the best edge starts

    def order(self) -> list[int]:
        """The slots in loop order, from slot 0 (slot ``k`` is the ``k``-th node added)."""
        if not self.nodes:
            return []
        slots = [0]
        for _ in range(len(self.nodes) - 1):
            slots.append(self.succ[slots[-1]])
        return slots

    def _edge_costs(
        self, slots: NDArray[np.int64], targets: NDArray[np.int64]
    ) -> NDArray[np.float64]:
        nxt = np.asarray(self.succ, dtype=np.int64)[slots]
        here = np.asarray(self.nodes, dtype=np.int64)
        span = self.rows[slots, here[nxt]]
        result: NDArray[np.float64] = (
            self.rows[np.ix_(slots, targets)] + self.rows[np.ix_(nxt, targets)] - span[:, None]
        )
        return result

    def seed(self, nodes: list[int], rows: NDArray[np.float64]) -> None:
        """Start from the loop visiting ``nodes`` in this order (``rows``: their distances)."""
        k = len(nodes)
        self.rows = np.array(rows, dtype=np.float64).reshape(k, self.n)
        self.nodes = list(nodes)
        self.succ = [(i + 1) % k for i in range(k)]
        if k == 1:
            self.cost_m = 2.0 * self.rows[0]
            self.edge[:] = 0
            return
        slots = np.arange(k, dtype=np.int64)
        costs = self._edge_costs(slots, np.arange(self.n, dtype=np.int64))
        best = np.argmin(costs, axis=0)
        self.cost_m = costs[best, np.arange(self.n)]
        self.edge = slots[best]

    def insert(self, node: int, row: NDArray[np.float64]) -> NDArray[np.int64]:
        """Add ``node``; returns the positions whose insertion cost or edge changed."""
        slot = len(self.nodes)
        if slot == len(self.rows):
            grown = np.zeros((max(8, 2 * slot), self.n))
            grown[:slot] = self.rows[:slot]
            self.rows = grown
        self.rows[slot] = row
        self.nodes.append(node)
        if slot == 0:
            self.succ.append(0)
            self.cost_m = 2.0 * row
            self.edge[:] = 0
            return np.arange(self.n, dtype=np.int64)
        before = int(self.edge[node])
        after = self.succ[before]
        self.succ[before] = slot
        self.succ.append(after)
        everyone = np.arange(self.n, dtype=np.int64)
        new_edges = np.array([before, slot], dtype=np.int64)
        via = self._edge_costs(new_edges, everyone)
        pick = np.argmin(via, axis=0)
        via_cost = via[pick, everyone]
        split = self.edge == before
        better = (via_cost < self.cost_m) & ~split
        self.cost_m = np.where(better, via_cost, self.cost_m)
        self.edge = np.where(better, new_edges[pick], self.edge)
        if split.any():
            targets = np.flatnonzero(split)
            slots = np.arange(slot + 1, dtype=np.int64)
            costs = self._edge_costs(slots, targets)
            best = np.argmin(costs, axis=0)
            self.cost_m[targets] = costs[best, np.arange(targets.size)]
            self.edge[targets] = slots[best]
        return np.flatnonzero(better | split).astype(np.int64)


def _reached(context: _Context, target_cells: int) -> str:
    return (
        f"coverage target {context.options.coverage_target:.1%} reached "
        f"(aiming {target_cells / max(1, context.floor_total):.2%})"
    )


def _negligible_cells(context: _Context) -> int:
    """The gain [cells] below which a pose is not worth a stop (see the constants)."""
    sensor = context.options.sensor
    sector_m2 = 0.5 * min(sensor.fov_rad, _TWO_PI) * sensor.range_m**2
    sector_cells = sector_m2 / context.free.grid.resolution_m**2
    return max(
        1,
        min(
            math.ceil(NEGLIGIBLE_GAIN_FRACTION * context.floor_total),
            math.ceil(NEGLIGIBLE_SECTOR_FRACTION * sector_cells),
        ),
    )


def _exhausted(context: _Context, target_cells: int) -> str:
    return (
        f"coverage target {context.options.coverage_target:.1%} not reached (unreachable or "
        f"not worth a stop): the best remaining pose adds at most "
        f"{_negligible_cells(context)} floor cells"
    )


def _prune(context: _Context, picks: list[_Pick], target_cells: int) -> list[_Pick]:
    """Drop viewpoints, least unique floor first, while coverage stays at the target.

    Never drops below the coverage reached if the target was missed (``target_cells`` is
    lowered to what the picks see together).
    """
    if len(picks) <= 1:
        return picks
    count = np.zeros(context.floor_flat.size, dtype=np.int32)
    for pick in picks:
        count[pick.cells] += 1
    seen = int(np.count_nonzero(count))
    need = min(target_cells, seen)
    alive = list(picks)
    for _ in range(len(picks)):
        unique = [int(np.count_nonzero(count[p.cells] == 1)) for p in alive]
        order = sorted(range(len(alive)), key=lambda i: (unique[i], i))
        victim = next((i for i in order if seen - unique[i] >= need), None)
        if victim is None or len(alive) == 1:
            break
        seen -= unique[victim]
        count[alive[victim].cells] -= 1
        del alive[victim]
    return alive


# --- heading options --------------------------------------------------------------------


def _heading_options(context: _Context, picks: list[_Pick]) -> list[tuple[int, ...]]:
    """Per pick, the headings whose single swap keeps coverage at the aimed level.

    The slack above the target (coverage target plus margin, or what the picks reach if
    less) is shared evenly among the picks, so that swapping several headings at once is
    unlikely to lose more than the slack either.
    """
    if not picks:
        return []
    count = np.zeros(context.floor_flat.size, dtype=np.int32)
    for pick in picks:
        count[pick.cells] += 1
    seen = int(np.count_nonzero(count))
    target = min(1.0, context.options.coverage_target + COVERAGE_MARGIN)
    need = min(math.ceil(target * context.floor_total - 1e-9), seen)
    share = seen - need
    result: list[tuple[int, ...]] = []
    for pick in picks:
        view = context.view(pick.cell)
        here = count[view.flat]
        current = np.zeros(view.flat.size, dtype=bool)
        for a, b in view.ranges(float(context.headings[pick.heading]), context.fov_rad):
            current[a:b] = True
        # prefix sums over the bearing order: a sector's counts are range sums
        mine = np.concatenate(([0], np.cumsum(current & (here == 1))))
        unseen = np.concatenate(([0], np.cumsum(here == 0)))
        allowed = [pick.heading]
        for h in range(context.headings.size):
            if h == pick.heading:
                continue
            spans = view.ranges(float(context.headings[h]), context.fov_rad)
            kept = sum(int(mine[b] - mine[a]) for a, b in spans)
            won = sum(int(unseen[b] - unseen[a]) for a, b in spans)
            lost = int(mine[-1]) - kept
            if won - lost >= -share:
                allowed.append(h)
        result.append(tuple(allowed))
    return result


# --- frontier (the paper) ---------------------------------------------------------------


def _frontier(context: _Context) -> tuple[list[_Pick], str]:
    """The paper's loop (Steps 1-3) from the start pose; stops by ``options.frontier_stop``.

    ``"coverage"``: until the exact seen floor reaches ``coverage_target`` (like
    ``lattice``, without its margin), or no candidate adds a worthwhile gain (the lattice's
    negligible gain). ``"paper"``: until ``A_total > A_min`` or ``dA/A < eps``.
    """
    free = context.free
    options = context.options
    paper = options.frontier_stop == "paper"
    if paper:
        a_min = options.frontier_area_min_fraction * context.floor_total
    else:
        a_min = math.ceil(options.coverage_target * context.floor_total - 1e-9) - 0.5
    eps = options.frontier_gain_eps if paper else 0.0
    negligible = 1 if paper else _negligible_cells(context)
    spacing = lattice_spacing_cells(free, options.sensor)
    start = (int(free.start.row), int(free.start.col))
    if options.start is not None:
        start_heading = _nearest_heading(
            context.headings, free.grid.yaw_to_grid(options.start.yaw_rad)
        )
    else:
        start_heading = int(
            np.argmax([context.new_cells(start, h) for h in range(context.headings.size)])
        )
    if context.stopped():
        raise PlanningCancelled("waypoint selection cancelled before any viewpoint")
    picks = [context.commit(start, start_heading)]
    used = {start}
    cache: dict[tuple[int, int], tuple[Footprints, int]] = {}
    # each round adds a waypoint at a new cell, so there are at most as many rounds as cells
    for _ in range(int(np.count_nonzero(free.reachable))):
        context.report(min(0.95, context.seen_count / max(1.0, a_min)))
        if context.seen_count > a_min:
            return picks, _frontier_reached(context, paper)
        if context.stopped():
            return picks, "stopped by the caller before a stopping rule held"
        best = _best_frontier_pose(context, spacing, used, cache)
        if best is None:
            return picks, "no candidate left: no frontier cell adds unseen floor"
        best_cell, best_heading = best
        gain = context.new_cells(best_cell, best_heading)
        total = context.seen_count + gain
        if paper and gain / max(1, total) < eps:
            return picks, (
                f"dA/A < eps: the best candidate adds {gain / max(1, total):.4f} "
                f"< {eps} of the seen area"
            )
        if gain < negligible:
            return picks, _exhausted(context, math.ceil(a_min))
        picks.append(context.commit(best_cell, best_heading))
        used.add(best_cell)
    return picks, "no candidate left: every reachable cell was used"


def _frontier_reached(context: _Context, paper: bool) -> str:
    options = context.options
    share = context.seen_count / context.floor_total
    if paper:
        return (
            f"A_total > A_min: seen {share:.2%} > {options.frontier_area_min_fraction:.1%} "
            "of the floor"
        )
    return f"coverage target {options.coverage_target:.1%} reached (seen {share:.2%})"


def _best_frontier_pose(
    context: _Context,
    spacing: int,
    used: set[tuple[int, int]],
    cache: dict[tuple[int, int], tuple[Footprints, int]],
) -> tuple[tuple[int, int], int] | None:
    """The frontier candidate and heading of largest scored gain (``None``: no gain left).

    Candidates new since the last round are scored once; ``cache`` keeps their footprints.
    """
    free = context.free
    seen_mask = context.seen.reshape(free.grid.shape)
    cells = [
        (int(r), int(c))
        for r, c in frontier_candidates(free, seen_mask, spacing)
        if (int(r), int(c)) not in used
    ]
    fresh = [cell for cell in cells if cell not in cache]
    if fresh:
        built = compute_footprints(
            context.scoring,
            np.asarray(fresh, dtype=np.int32).reshape(-1, 2),
            context.headings,
            context.fov_rad,
        )
        assert built is not None  # no should_stop passed: never cut
        for i, cell in enumerate(fresh):
            cache[cell] = (built, i)
    best_gain, best_cell, best_heading = 0, None, 0
    for cell in cells:
        store, index = cache[cell]
        gains = store.gains(context.weight, index)
        heading = int(np.argmax(gains))
        if gains[heading] > best_gain:
            best_gain, best_cell, best_heading = int(gains[heading]), cell, heading
    return None if best_cell is None else (best_cell, best_heading)


def _nearest_heading(headings: NDArray[np.float64], yaw_grid_rad: float) -> int:
    offset = np.abs((headings - yaw_grid_rad + math.pi) % _TWO_PI - math.pi)
    return int(np.argmin(offset))
