"""Waypoint selection: where the patrol robot stops and where it looks (FaRe-CPP Steps 1-3).

``select_viewpoints(free, options)`` returns an unordered ``Selection`` by one of two
strategies (``options.strategy``); see ``docs/selection.md`` for the full description.

* ``lattice`` (default): candidate poses are the cells of ``candidates.lattice_candidates``
  times the headings at ``options.heading_step_deg``. Their footprints are scored once with
  the fast polar kernel of ``planner.candidates``; lazy greedy max coverage (Nemhauser et
  al.'s accelerated greedy: gains only shrink, so a stale upper bound that still beats the
  next one is the true maximum) picks poses until the floor seen by the *exact* rule reaches
  ``options.coverage_target`` plus a small margin. A pruning pass drops every viewpoint the
  others make redundant, and each viewpoint gets the alternative headings that keep the
  target, for the ordering stage to pick from.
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

import heapq
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.candidates import (
    Footprints,
    ScoringGrid,
    compute_footprints,
    frontier_candidates,
    heading_angles,
    lattice_candidates,
    lattice_spacing_cells,
    scoring_grid,
)
from planner.errors import PlanningCancelled
from planner.grid import Cell, Pose
from planner.types import FreeSpace, PlanOptions, Selection, Viewpoint
from planner.visibility import seen_by_poses, visible_disk
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

__all__ = [
    "COVERAGE_MARGIN",
    "NEGLIGIBLE_GAIN_FRACTION",
    "select_viewpoints",
]

#: The lattice strategy aims this much above ``coverage_target`` (a fraction of the floor).
COVERAGE_MARGIN = 0.003
#: The lattice strategy gives up on an unreachable target when the best gain is below this.
NEGLIGIBLE_GAIN_FRACTION = 5e-4
#: Pair trials of the k -> k - 1 local search, neighbours tried per viewpoint, poses verified.
MERGE_ATTEMPTS = 200
MERGE_NEIGHBOURS = 4
MERGE_VERIFY = 3
#: Decisions use the range shrunk by this much [m] and the FoV by this much [rad].
_RANGE_GUARD_M = 1e-3
_FOV_GUARD_RAD = 2e-3
_TWO_PI = 2.0 * math.pi
_SHARE_SLACK = True
_TRAVEL = True
_STOP_OVERHEAD_RAD = 1.5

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
    if options.strategy == "frontier":
        chosen, reason = _frontier(context)
    else:
        chosen, reason = _lattice(context)
    return context.finish(chosen, reason)


# --- shared state -----------------------------------------------------------------------


@dataclass(frozen=True, slots=True, eq=False)
class _ExactView:
    """The floor cells one position sees in 360 deg (exact rule, conservative sensor)."""

    flat: NDArray[np.int64]  # flat fine indices of floor cells, any bearing
    bearing: NDArray[np.float64]  # their bearing from the position, grid frame
    centre: NDArray[np.bool_]  # the cell at the position itself (no bearing)

    def in_sector(self, heading_rad: float, fov_rad: float) -> NDArray[np.bool_]:
        if fov_rad >= _TWO_PI:
            return np.ones(self.flat.size, dtype=bool)
        offset = np.abs((self.bearing - heading_rad + math.pi) % _TWO_PI - math.pi)
        selected: NDArray[np.bool_] = (offset <= fov_rad / 2.0) & ~self.centre
        return selected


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
        floor = np.asarray(self.free.floor)[
            window.row0 : window.row0 + rows, window.col0 : window.col0 + cols
        ]
        local_r, local_c = np.nonzero(window.mask & floor)
        abs_r = local_r + window.row0
        abs_c = local_c + window.col0
        dy = -(abs_r.astype(np.float64) - row)
        dx = abs_c.astype(np.float64) - col
        view = _ExactView(
            flat=abs_r.astype(np.int64) * self.free.grid.cols + abs_c,
            bearing=np.arctan2(dy, dx),
            centre=(dy == 0.0) & (dx == 0.0),
        )
        self.views[cell] = view
        return view

    def footprint(self, cell: tuple[int, int], heading: int) -> NDArray[np.int64]:
        view = self.view(cell)
        return view.flat[view.in_sector(float(self.headings[heading]), self.fov_rad)]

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
    def finish(self, picks: list[_Pick], reason: str) -> Selection:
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
            stop_reason=reason,
        )


# --- lattice ----------------------------------------------------------------------------


def _lattice(context: _Context) -> tuple[list[_Pick], str]:
    free = context.free
    spacing = lattice_spacing_cells(free, context.options.sensor)
    cells = lattice_candidates(free, spacing)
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
    target = min(1.0, context.options.coverage_target + COVERAGE_MARGIN)
    target_cells = math.ceil(target * context.floor_total - 1e-9)
    negligible = max(1, math.ceil(NEGLIGIBLE_GAIN_FRACTION * context.floor_total))
    if _TRAVEL:
        graph = _lattice_graph(context, footprints.cells, spacing)
        picks, reason = _travel_greedy(context, footprints, graph, target_cells, negligible)
    else:
        picks, reason = _lazy_greedy(context, footprints, target_cells, negligible)
    context.report(0.9)
    picks = _prune(context, picks, target_cells)
    picks = _merge_pairs(context, footprints, picks, target_cells)
    return picks, reason


def _lazy_greedy(
    context: _Context, footprints: Footprints, target_cells: int, negligible: int
) -> tuple[list[_Pick], str]:
    """Accelerated greedy over (position, heading) until the exact seen floor hits the target."""
    dead = np.zeros((footprints.count, context.headings.size), dtype=bool)
    bounds = footprints.all_gains(context.weight)
    heap = [(-int(bounds[p].max()), p) for p in range(footprints.count)]
    heapq.heapify(heap)
    picks: list[_Pick] = []
    # every round either commits a pose (at most count * headings) or kills one
    for _ in range(2 * footprints.count * context.headings.size + 1):
        if context.seen_count >= target_cells:
            return picks, _reached(context, target_cells)
        if context.stopped():
            if not picks:
                raise PlanningCancelled("waypoint selection cancelled before any viewpoint")
            return picks, "stopped by the caller before the target"
        if not heap or -heap[0][0] < negligible:
            return picks, _exhausted(context, target_cells)
        _, position = heapq.heappop(heap)
        gains = np.where(dead[position], -1, footprints.gains(context.weight, position))
        best = int(np.argmax(gains))
        if heap and gains[best] < -heap[0][0]:
            heapq.heappush(heap, (-int(gains[best]), position))
            continue
        if gains[best] < negligible:
            continue  # position worthless now; dropped from the heap
        cell = (int(footprints.cells[position, 0]), int(footprints.cells[position, 1]))
        if context.new_cells(cell, best) < negligible:
            # the scorer saw floor the exact rule does not: never offer this pose again
            dead[position, best] = True
        else:
            picks.append(context.commit(cell, best))
            context.report(0.5 + 0.4 * min(1.0, context.seen_count / max(1, target_cells)))
        heapq.heappush(heap, (-int(gains[best]), position))
    return picks, _exhausted(context, target_cells)


def _lattice_graph(
    context: _Context, cells: NDArray[np.int32], spacing: int
) -> csr_matrix:
    """Lattice positions joined where the straight segment between them stays reachable.

    Pairs closer than ``2.5 spacing`` are candidates (neighbouring blocks and knight moves);
    each segment is sampled every half cell on ``free.reachable``. Weights in metres.
    """
    n = cells.shape[0]
    res = context.free.grid.resolution_m
    if n < 2:
        return csr_matrix((n, n))
    pairs = cKDTree(cells).query_pairs(2.5 * spacing, output_type="ndarray")
    if pairs.size == 0:
        return csr_matrix((n, n))
    a = cells[pairs[:, 0]].astype(np.float64)
    b = cells[pairs[:, 1]].astype(np.float64)
    length = np.hypot(*(b - a).T)
    steps = np.maximum(1, np.ceil(length / 0.5)).astype(np.int64)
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
    return csr_matrix(
        (weight, (pairs[keep, 0], pairs[keep, 1])), shape=(n, n)
    )


def _travel_greedy(
    context: _Context,
    footprints: Footprints,
    graph: csr_matrix,
    target_cells: int,
    negligible: int,
) -> tuple[list[_Pick], str]:
    """Cost-benefit greedy: most new floor per second of patrol time it adds.

    The time a pose adds is its cheapest insertion into the loop of the poses chosen so far
    (geodesic on the lattice graph) over ``v_lin`` plus a fixed turn allowance per stop.
    Gains are cached and re-scored only for positions within twice the range of a new pick.
    """
    robot = context.options.robot
    overhead_s = _STOP_OVERHEAD_RAD / robot.v_ang_radps
    n = footprints.count
    cells = footprints.cells.astype(np.float64)
    gains = footprints.all_gains(context.weight)
    dead = np.zeros(gains.shape, dtype=bool)
    used = np.zeros(n, dtype=bool)
    tour: list[int] = []
    rows: list[NDArray[np.float64]] = []
    picks: list[_Pick] = []
    refresh = 2.0 * context.range_cells + 2.0 * context.scoring.factor
    for _ in range(2 * n * context.headings.size + 1):
        if context.seen_count >= target_cells:
            return picks, _reached(context, target_cells)
        if context.stopped():
            if not picks:
                raise PlanningCancelled("waypoint selection cancelled before any viewpoint")
            return picks, "stopped by the caller before the target"
        live = np.where(dead, -1, gains)
        best_h = np.argmax(live, axis=1)
        best_g = live[np.arange(n), best_h]
        best_g[used] = -1
        if not tour:
            added_s = np.full(n, overhead_s)
        else:
            stack = np.stack(rows)
            nxt = np.roll(stack, -1, axis=0)
            here = np.array(tour)
            edge = stack[:, np.roll(here, -1)].diagonal() if len(tour) > 1 else np.zeros(1)
            insert = (stack + nxt - edge[:, None]).min(axis=0) if len(tour) > 1 else 2 * stack[0]
            added_s = insert / robot.v_lin_mps + overhead_s
        ratio = np.where(best_g >= negligible, best_g / added_s, -1.0)
        p = int(np.argmax(ratio))
        if ratio[p] < 0:
            return picks, _exhausted(context, target_cells)
        h = int(best_h[p])
        cell = (int(footprints.cells[p, 0]), int(footprints.cells[p, 1]))
        if context.new_cells(cell, h) < negligible:
            dead[p, h] = True
            continue
        picks.append(context.commit(cell, h))
        used[p] = True
        row = dijkstra(graph, directed=False, indices=p)
        row = np.where(np.isfinite(row), row, 4.0 * np.hypot(*(cells - cells[p]).T) * context.free.grid.resolution_m)
        if len(tour) < 2:
            tour.append(p)
            rows.append(row)
        else:
            stack = np.stack(rows)
            nxt = np.roll(stack, -1, axis=0)
            here = np.array(tour)
            edge = stack[:, np.roll(here, -1)].diagonal()
            k = int(np.argmin(stack[:, p] + nxt[:, p] - edge))
            tour.insert(k + 1, p)
            rows.insert(k + 1, row)
        near = np.flatnonzero(np.hypot(*(cells - cells[p]).T) <= refresh)
        gains[near] = footprints.gains_of(context.weight, near)
        context.report(0.5 + 0.4 * min(1.0, context.seen_count / max(1, target_cells)))
    return picks, _exhausted(context, target_cells)


def _reached(context: _Context, target_cells: int) -> str:
    return (
        f"coverage target {context.options.coverage_target:.1%} reached "
        f"({context.seen_count / max(1, context.floor_total):.2%} of the floor, "
        f"aiming {target_cells / max(1, context.floor_total):.2%})"
    )


def _exhausted(context: _Context, target_cells: int) -> str:
    return (
        f"coverage target {context.options.coverage_target:.1%} unreachable: no candidate "
        f"adds {NEGLIGIBLE_GAIN_FRACTION:.2%} of the floor any more; stopped at "
        f"{context.seen_count / max(1, context.floor_total):.2%}"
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


def _merge_pairs(
    context: _Context, footprints: Footprints, picks: list[_Pick], target_cells: int
) -> list[_Pick]:
    """Local search k -> k - 1: replace two nearby viewpoints by one pose that keeps the target.

    For each viewpoint ``i`` (least unique floor first) and each of its nearest neighbours
    ``j``, the floor only ``i`` and ``j`` see is the deficit; the candidate positions within
    range of ``i`` are scored against it and the best pose is checked with the exact rule.
    Bounded by ``MERGE_ATTEMPTS`` pair trials, so it is deterministic and cheap.
    """
    if len(picks) < 2:
        return picks
    floor = context.floor_flat
    count = np.zeros(floor.size, dtype=np.int32)
    for pick in picks:
        count[pick.cells] += 1
    seen = int(np.count_nonzero(count))
    need = min(target_cells, seen)
    reach = 2.0 * context.range_cells
    positions = footprints.cells.astype(np.float64)
    attempts = 0
    improved = True
    while improved and attempts < MERGE_ATTEMPTS and len(picks) >= 2:
        improved = False
        where = np.array([p.cell for p in picks], dtype=np.float64)
        unique = [int(np.count_nonzero(count[p.cells] == 1)) for p in picks]
        order = sorted(range(len(picks)), key=lambda k: (unique[k], k))
        for i in order:
            gap = np.hypot(*(where - where[i]).T)
            gap[i] = np.inf
            for j in [int(k) for k in np.argsort(gap, kind="stable")[:MERGE_NEIGHBOURS]]:
                if not gap[j] <= reach or attempts >= MERGE_ATTEMPTS:
                    break
                attempts += 1
                count[picks[i].cells] -= 1
                count[picks[j].cells] -= 1
                residual = floor & (count == 0)
                deficit = need - (seen - int(np.count_nonzero(residual)) + (floor.size - int(np.count_nonzero(floor))) * 0)
                deficit = need - (int(np.count_nonzero(floor)) - int(np.count_nonzero(residual)))
                replacement = _best_replacement(
                    context, footprints, positions, where[[i, j]], residual, deficit
                )
                if replacement is None:
                    count[picks[i].cells] += 1
                    count[picks[j].cells] += 1
                    continue
                count[replacement.cells] += 1
                seen = int(np.count_nonzero(count))
                picks = [p for k, p in enumerate(picks) if k not in (i, j)] + [replacement]
                improved = True
                break
            if improved or attempts >= MERGE_ATTEMPTS:
                break
    _resync(context, count)
    return picks


def _best_replacement(
    context: _Context,
    footprints: Footprints,
    positions: NDArray[np.float64],
    pair: NDArray[np.float64],
    residual: NDArray[np.bool_],
    deficit: int,
) -> _Pick | None:
    """The pose near ``pair`` that sees at least ``deficit`` residual floor cells, if any."""
    if deficit <= 0:
        return None
    grid = context.free.grid
    weight = context.scoring.pooled_weights(residual.reshape(grid.shape))
    near = np.flatnonzero(
        np.hypot(*(positions - pair.mean(axis=0)).T)
        <= context.range_cells + 0.5 * float(np.hypot(*(pair[0] - pair[1])))
    )
    scored = [(int(g.max()), int(g.argmax()), int(p)) for p in near for g in [footprints.gains(weight, int(p))]]
    scored.sort(key=lambda t: (-t[0], t[2]))
    for score, heading, position in scored[:MERGE_VERIFY]:
        if score < deficit * 0.9:
            break
        cell = (int(footprints.cells[position, 0]), int(footprints.cells[position, 1]))
        cells = context.footprint(cell, heading)
        gain = int(np.count_nonzero(residual[cells]))
        if gain >= deficit:
            return _Pick(cell=cell, heading=heading, gain=gain, cells=cells)
    return None


def _resync(context: _Context, count: NDArray[np.int32]) -> None:
    """Make the context's seen set match the final picks (their coverage count)."""
    context.seen = count > 0
    context.seen_count = int(np.count_nonzero(context.seen))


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
    share = (seen - need) / (len(picks) if _SHARE_SLACK else 1)
    result: list[tuple[int, ...]] = []
    for pick in picks:
        view = context.view(pick.cell)
        here = count[view.flat]
        current = view.in_sector(float(context.headings[pick.heading]), context.fov_rad)
        only_mine = current & (here == 1)
        unseen = here == 0
        allowed = [pick.heading]
        for h in range(context.headings.size):
            if h == pick.heading:
                continue
            other = view.in_sector(float(context.headings[h]), context.fov_rad)
            lost = int(np.count_nonzero(only_mine & ~other))
            won = int(np.count_nonzero(other & unseen))
            if won - lost >= -share:
                allowed.append(h)
        result.append(tuple(allowed))
    return result


# --- frontier (the paper) ---------------------------------------------------------------


def _frontier(context: _Context) -> tuple[list[_Pick], str]:
    free = context.free
    options = context.options
    a_min = options.frontier_area_min_fraction * context.floor_total
    eps = options.frontier_gain_eps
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
            return picks, (
                f"A_total > A_min: seen {context.seen_count / context.floor_total:.2%} "
                f"> {options.frontier_area_min_fraction:.1%} of the floor"
            )
        if context.stopped():
            return picks, "stopped by the caller before a stopping rule held"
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
                should_stop=context.should_stop,
            )
            if built is None:
                return picks, "stopped by the caller before a stopping rule held"
            for i, cell in enumerate(fresh):
                cache[cell] = (built, i)
        best_gain, best_cell, best_heading = 0, None, 0
        for cell in cells:
            store, index = cache[cell]
            gains = store.gains(context.weight, index)
            heading = int(np.argmax(gains))
            if gains[heading] > best_gain:
                best_gain, best_cell, best_heading = int(gains[heading]), cell, heading
        if best_cell is None:
            return picks, "no candidate left: no frontier cell adds unseen floor"
        gain = context.new_cells(best_cell, best_heading)
        total = context.seen_count + gain
        if gain / max(1, total) < eps:
            return picks, (
                f"dA/A < eps: the best candidate adds {gain / max(1, total):.4f} "
                f"< {eps} of the seen area"
            )
        picks.append(context.commit(best_cell, best_heading))
        used.add(best_cell)
    return picks, "no candidate left: every reachable cell was used"


def _nearest_heading(headings: NDArray[np.float64], yaw_grid_rad: float) -> int:
    offset = np.abs((headings - yaw_grid_rad + math.pi) % _TWO_PI - math.pi)
    return int(np.argmin(offset))
