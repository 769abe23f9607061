"""Lane sweep for short-range sensors: forward-looking stops along parallel lanes.

``lanes_pay_off`` decides whether a sweep is worth it (the sensor reaches less far than the
robot drives during one U-turn); ``lane_stops`` lays lanes across ``FreeSpace.reachable``
along the rows or the columns and places stops on them that look along the lane, visited in
the order and direction of ``lane_tour``: a symmetric TSP over the lane ends (each lane a
fixed edge, driven either way) costed by ``lane_transit_costs`` (geodesic transits plus the
evaluator's turns). See ``docs/selection.md``, *Lane sweep*.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fare_patrol.planner.types import FreeSpace, SensorModel

__all__ = [
    "LANE_RANGE_TURN_RATIO",
    "LANE_SPACING_HALF_WIDTHS",
    "LANE_STEP_RANGE_FRACTION",
    "Lanes",
    "lane_geometry",
    "lane_stops",
    "lane_tour",
    "lane_transit_costs",
    "lanes_pay_off",
]

_TWO_PI = 2.0 * math.pi

#: Lanes are used when driving one sensor range takes less than this many U-turns (see
#: ``lanes_pay_off``).
LANE_RANGE_TURN_RATIO = 1.0
#: Lane spacing as a multiple of the sector's half-width ``range * sin(fov / 2)``.
LANE_SPACING_HALF_WIDTHS = 1.8
#: Stop spacing along a lane as a fraction of the range.
LANE_STEP_RANGE_FRACTION = 0.2
_UNREACHED_M = 1e6  # a lane end no path reaches (not on one component): never a transit
_LANE_SEARCH_MAX = 400  # lanes; above, the lane tour stays the greedy one


@dataclass(frozen=True, slots=True, eq=False)
class Lanes:
    """Stops along parallel lanes that look along the direction of travel.

    ``cells`` ``(K, 2)`` in visiting order (lane after lane, each from its first stop to its
    last); ``yaw_rad`` the grid-frame heading of each stop (the lane's direction of travel);
    ``lane`` the lane index of each stop. ``spacing_cells`` is the distance between lanes,
    ``step_cells`` between consecutive stops of a lane; ``vertical`` tells the lane axis
    (lanes run along grid columns when true, along rows otherwise).
    """

    cells: NDArray[np.int32]
    yaw_rad: NDArray[np.float64]
    lane: NDArray[np.int32]
    spacing_cells: int
    step_cells: int
    vertical: bool

    @property
    def count(self) -> int:
        return int(self.cells.shape[0])


def lanes_pay_off(sensor: SensorModel, v_lin_mps: float, v_ang_radps: float) -> bool:
    """Whether a lane sweep is worth trying for this sensor and robot.

    A stop that looks sideways costs about a U-turn of rotation (turn into the yaw and back
    onto the path); lanes of forward-looking stops save that at the price of driving every
    lane. When the sensor reaches less far than the robot drives during one U-turn
    (``range / v_lin < LANE_RANGE_TURN_RATIO * pi / v_ang``) rotation dominates the revisit
    time of a free-standing plan and lanes win; long-range sensors see whole rooms from a
    few stops and do not need them. A FoV of 180 deg or more has no "forward" to speak of.
    """
    if sensor.fov_rad >= math.pi:
        return False
    return sensor.range_m / v_lin_mps < LANE_RANGE_TURN_RATIO * math.pi / v_ang_radps


def lane_geometry(sensor: SensorModel, resolution_m: float) -> tuple[int, int]:
    """``(lane spacing, stop step)`` [cells] for forward-looking stops of ``sensor``.

    Consecutive forward-looking sectors of stops ``step`` apart sweep a strip about two
    half-widths ``range * sin(fov / 2)`` wide; neighbouring lanes fill each other's gaps
    near the stops (where a sector is narrow) with the wide far end of theirs, whichever
    way each is driven. A stop costs nothing on a straight lane, so the stops are dense
    (``0.2`` ranges apart) and the lanes wide (``1.8`` half-widths): a periodic tiling of
    the plane sees 98-100 % of it (by the phase between lanes), where stops ``0.4`` ranges
    apart needed lanes ``1.6`` half-widths apart for that (docs/selection.md).
    """
    half_width_m = sensor.range_m * math.sin(min(sensor.fov_rad, math.pi) / 2.0)
    spacing = max(2, round(LANE_SPACING_HALF_WIDTHS * half_width_m / resolution_m))
    step = max(1, round(LANE_STEP_RANGE_FRACTION * sensor.range_m / resolution_m))
    return spacing, step


_RowLanes = list[tuple[int, NDArray[np.int64], NDArray[np.int64]]]


def _row_lanes(reach: NDArray[np.bool_], spacing: int, jump: int, min_cells: int) -> _RowLanes:
    """Lanes along the rows of ``reach``: ``(band, rows, cols)`` from west to east.

    The rows are cut into bands of ``spacing`` rows from the first reachable row; in every
    column a band holds its reachable cell nearest the band's middle row. Consecutive
    columns belong to one lane while the chosen row moves by at most ``jump`` rows (the
    path jogs around a small obstacle); a lane shorter than ``min_cells`` is dropped (the
    greedy fill covers such scraps at less cost than a lane end).
    """
    any_row = np.flatnonzero(reach.any(axis=1))
    if any_row.size == 0:
        return []
    first, last = int(any_row[0]), int(any_row[-1])
    result: list[tuple[int, NDArray[np.int64], NDArray[np.int64]]] = []
    for band, top in enumerate(range(first, last + 1, spacing)):
        block = reach[top : top + spacing]
        middle = (block.shape[0] - 1) / 2.0
        offset = np.abs(np.arange(block.shape[0], dtype=np.float64) - middle)
        dist = np.where(block, offset[:, None], np.inf)
        best = np.argmin(dist, axis=0).astype(np.int64) + top
        has: NDArray[np.bool_] = np.asarray(block.any(axis=0))
        # a lane breaks where a column has no cell or the chosen row jumps too far
        cut = ~has[1:] | ~has[:-1] | (np.abs(np.diff(best)) > jump)
        starts = np.concatenate(([0], np.flatnonzero(cut) + 1))
        ends = np.concatenate((starts[1:], [has.size]))
        for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
            if has[a] and b - a >= min_cells:
                cols = np.arange(a, b, dtype=np.int64)
                result.append((band, best[a:b], cols))
    return result


def lane_stops(free: FreeSpace, sensor: SensorModel, v_lin_mps: float, v_ang_radps: float) -> Lanes:
    """Forward-looking stops along lanes across ``free.reachable``, in visiting order.

    Lanes run along the grid rows or along the columns, whichever gives the shorter
    estimated sweep (lane length / ``v_lin`` plus a U-turn, ``pi / v_ang``, per lane).
    Their order and direction come from ``lane_tour`` over ``lane_transit_costs`` (each
    lane driven either way, so a room can be swept out and back instead of ending on its
    far side); a lane's stops lie every ``step`` cells from its first cell on (in its
    direction), each looking along the lane, on a stop grid whose phase alternates by half
    a step between neighbouring bands. The tour is a plausible loop for costing further
    stops; the ordering stage chooses the real one.
    """
    spacing, step = lane_geometry(sensor, free.grid.resolution_m)
    reach = np.asarray(free.reachable)
    jump = max(1, spacing // 4)
    res = free.grid.resolution_m

    # one axis for the whole site, whichever sweeps faster (choosing the axis per room was
    # tried: on open-plan floors it cuts the lanes into more, shorter pieces)
    best: tuple[float, bool, _RowLanes] | None = None
    for axis_vertical in (False, True):
        found = _row_lanes(reach.T if axis_vertical else reach, spacing, jump, step)
        cells = sum(int(cols.size) for _, _, cols in found)
        cost = cells * res / v_lin_mps + len(found) * math.pi / v_ang_radps
        if best is None or cost < best[0]:
            best = (cost, axis_vertical, found)
    assert best is not None
    _, vertical, lanes = best
    tour = lane_tour(lane_transit_costs(reach, lanes, vertical, res, v_lin_mps, v_ang_radps))
    pieces: list[tuple[NDArray[np.int64], NDArray[np.int64], float]] = []
    for k, forward in tour:
        band, rows, cols = lanes[k]
        take = _lane_take(cols, step, (band % 2) * (step // 2), forward)
        r, c = rows[take], cols[take]
        if vertical:
            # transposed: the lane runs along a column; +index is south (grid yaw -pi/2)
            r, c = c, r
            yaw = -math.pi / 2.0 if forward else math.pi / 2.0
        else:
            yaw = 0.0 if forward else math.pi
        pieces.append((r, c, yaw))
    if not pieces:
        empty = np.zeros((0, 2), dtype=np.int32)
        return Lanes(empty, np.zeros(0), np.zeros(0, np.int32), spacing, step, vertical)
    return Lanes(
        cells=np.concatenate([np.stack((r, c), axis=1) for r, c, _ in pieces]).astype(np.int32),
        yaw_rad=np.concatenate([np.full(r.size, yaw) for r, _, yaw in pieces]),
        lane=np.concatenate(
            [np.full(r.size, k, dtype=np.int32) for k, (r, _, _) in enumerate(pieces)]
        ),
        spacing_cells=spacing,
        step_cells=step,
        vertical=vertical,
    )


def _lane_take(cols: NDArray[np.int64], step: int, phase: int, forward: bool) -> NDArray[np.int64]:
    """Indices of a lane's stops in travel order: its first cell, then every ``step`` cells.

    (The gap after the first stop is between half a step and 1.5 steps.)
    The stops after the first sit on a global grid (``col % step == phase``) so that the
    stops of neighbouring lanes keep a fixed offset (``phase`` alternates by half a step),
    which closes the small gaps between lanes better than arbitrary offsets would.
    """
    order = np.arange(cols.size) if forward else np.arange(cols.size - 1, -1, -1)
    along = cols[order]
    on_grid = (along - phase) % step == 0
    far = np.abs(along - along[0]) >= max(1, step // 2)
    keep = on_grid & far
    keep[0] = True
    result: NDArray[np.int64] = order[keep]
    return result


def lane_transit_costs(
    reach: NDArray[np.bool_],
    lanes: _RowLanes,
    vertical: bool,
    resolution_m: float,
    v_lin_mps: float,
    v_ang_radps: float,
) -> NDArray[np.float64]:
    """``(2L, 2L)`` time [s] to get from one lane end to another and turn into the lane.

    End ``2k`` is lane ``k``'s first cell, ``2k + 1`` its last (``lanes`` as from
    ``_row_lanes``, transposed when ``vertical``). ``cost[p, q]``: the robot has driven a
    lane to its end ``p`` (so it heads toward ``p``), drives the geodesic to end ``q``
    (``paths.geodesic_matrix``) and drives lane ``q // 2`` away from ``q``; the time is the
    geodesic length over ``v_lin`` plus the turns over ``v_ang`` from the lane direction to
    the path heading at ``p`` and from the path heading at ``q`` into the next lane (the
    evaluator's headings, 0.5 m along the path). Symmetric: the same transit driven back
    from ``q`` to ``p`` turns by the same angles.
    """
    from fare_patrol.planner.paths import geodesic_matrix

    count = len(lanes)
    ends = np.zeros((2 * count, 2), dtype=np.int64)
    for k, (_, rows, cols) in enumerate(lanes):
        ends[2 * k] = (rows[0], cols[0])
        ends[2 * k + 1] = (rows[-1], cols[-1])
    if vertical:
        ends = ends[:, ::-1].copy()
    if count == 0:
        return np.zeros((0, 0))
    geo = geodesic_matrix(reach, ends, resolution_m=resolution_m)
    forward_yaw = -math.pi / 2.0 if vertical else 0.0  # first cell -> last cell
    # the travel direction arriving at an end (toward it) and leaving one (away from it)
    into = np.where(np.arange(2 * count) % 2 == 1, forward_yaw, forward_yaw + math.pi)
    away = into + math.pi
    turn_out = np.abs((geo.depart_rad - into[:, None] + math.pi) % _TWO_PI - math.pi)
    turn_in = np.abs((away[None, :] - geo.arrive_rad + math.pi) % _TWO_PI - math.pi)
    turns = np.nan_to_num(turn_out, nan=0.0) + np.nan_to_num(turn_in, nan=0.0)
    dist = np.where(np.isfinite(geo.dist_m), geo.dist_m, _UNREACHED_M)
    cost = dist / v_lin_mps + turns / v_ang_radps
    result: NDArray[np.float64] = 0.5 * (cost + cost.T)  # symmetric up to rounding
    return result


def lane_tour(cost: NDArray[np.float64]) -> list[tuple[int, bool]]:
    """Order and direction of the lanes: a short closed tour through all of them.

    ``cost`` is ``lane_transit_costs``; each lane is driven whole, ``True`` from its first
    cell to its last. Reversing a stretch of the tour and driving each of its lanes the
    other way keeps every transit inside the stretch (``cost`` is symmetric), so this is a
    symmetric TSP over the lane ends in which every lane is a fixed edge: greedy nearest
    neighbour from lane 0, then 2-opt (a reversal flips the lanes in it) and moves of a
    single lane to another place, either way round, to a local optimum (the local search
    only up to ``_LANE_SEARCH_MAX`` lanes: each of its moves costs ``O(L^2)``). Returns
    ``(lane, forward)`` in visiting order.
    """
    count = cost.shape[0] // 2
    if count <= 1:
        return [(k, True) for k in range(count)]
    head, tail = _greedy_lane_tour(cost, count)
    if count <= _LANE_SEARCH_MAX:
        head, tail = _improve_lane_tour(cost, head, tail)
    return [(int(h) // 2, int(h) % 2 == 0) for h in head]


def _greedy_lane_tour(
    cost: NDArray[np.float64], count: int
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Nearest neighbour from lane 0 driven forward: ``(head end, tail end)`` per position."""
    left = np.ones(count, dtype=bool)
    left[0] = False
    head, tail = [0], [1]
    for _ in range(count - 1):
        row = np.where(np.repeat(left, 2), cost[tail[-1]], np.inf)
        nxt = int(np.argmin(row))
        head.append(nxt)
        tail.append(nxt ^ 1)
        left[nxt // 2] = False
    return np.asarray(head, dtype=np.int64), np.asarray(tail, dtype=np.int64)


def _improve_lane_tour(
    cost: NDArray[np.float64], head: NDArray[np.int64], tail: NDArray[np.int64]
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """2-opt with flips and single-lane moves (either way round) until neither improves."""
    count = head.size
    for _ in range(50 * count):
        improved = False
        # 2-opt: transits a -> a+1 and b -> b+1 become tail[a] -> tail[b] and
        # head[a+1] -> head[b+1]; the lanes a+1 .. b are driven backwards in reverse order
        nxt = np.roll(np.arange(count), -1)
        old = cost[tail, head[nxt]]
        delta = (
            cost[tail[:, None], tail[None, :]]
            + cost[head[nxt][:, None], head[nxt][None, :]]
            - old[:, None]
            - old[None, :]
        )
        delta = np.triu(delta, 1)
        a, b = np.unravel_index(int(np.argmin(delta)), delta.shape)
        if delta[a, b] < -1e-9:
            seg = np.arange(a + 1, b + 1)
            head[seg], tail[seg] = tail[seg[::-1]].copy(), head[seg[::-1]].copy()
            improved = True
        elif count > 3:
            move = _best_lane_move(cost, head, tail)
            if move is not None:
                head, tail = move
                improved = True
        if not improved:
            break
    return head, tail


def _best_lane_move(
    cost: NDArray[np.float64], head: NDArray[np.int64], tail: NDArray[np.int64]
) -> tuple[NDArray[np.int64], NDArray[np.int64]] | None:
    """The best improving move of one lane to another place, either way round, or ``None``."""
    count = head.size
    best, best_delta = None, -1e-9
    for k in range(count):
        prev, after = (k - 1) % count, (k + 1) % count
        saved = cost[tail[prev], head[k]] + cost[tail[k], head[after]]
        saved -= cost[tail[prev], head[after]]
        rest_head = np.delete(head, k)
        rest_tail = np.delete(tail, k)
        nxt = np.roll(np.arange(count - 1), -1)
        span = cost[rest_tail, rest_head[nxt]]
        for h, t in ((head[k], tail[k]), (tail[k], head[k])):
            added = cost[rest_tail, h] + cost[t, rest_head[nxt]] - span
            slot = int(np.argmin(added))
            delta = float(added[slot]) - float(saved)
            if delta < best_delta:
                best_delta = delta
                new_head = np.insert(rest_head, slot + 1, h)
                new_tail = np.insert(rest_tail, slot + 1, t)
                best = (new_head, new_tail)
    return best
