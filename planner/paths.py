"""Shortest paths on the inflated grid: 8-connected Dijkstra, line-of-sight smoothing, geodesics.

Contract (the rules the evaluator uses, see ``docs/metrics.md``):

* The graph: every ``True`` cell of a mask is a node; each cell is joined to its eight
  neighbours that are also ``True``, with cost 1 (edge neighbour) or sqrt 2 (diagonal
  neighbour), in cells. Diagonal moves between two blocked cells are allowed: the segment
  between the two centres only touches the blocked cells' shared corner, it never enters them.
  Distances here are therefore exactly the evaluator's "8-connected shortest path
  (diagonal = sqrt 2 cells)".
* :func:`smooth_path` shortcuts a cell path by line of sight so that it can be driven: every
  straight segment of the result passes only through the interiors of ``True`` cells (an
  exact supercover test, :func:`segment_cells`); grazing a corner is not entering a cell.
* :func:`geodesic_matrix` gives the N x N geodesic distances between cells on the reachable
  mask (multi-source Dijkstra with :mod:`scipy.sparse.csgraph`) and, per ordered pair, the
  departure heading at ``i`` toward ``j`` and the arrival heading at ``j`` from ``i``, taken
  at the point ``heading_offset_m`` (0.5 m) along the path, as the evaluator's rotation rule
  does. For big maps it runs on a coarsened copy of the mask (blocks of ``factor`` x ``factor``
  cells) so that N sources x nodes stays within a work budget; the loop legs themselves are
  always recomputed on the full-resolution mask (:func:`loop_legs`).

All functions are pure; the sparse graph of a mask is cached by the mask's bytes so repeated
queries on the same map (the simulator, the loop legs) build it once.
"""

from __future__ import annotations

import hashlib
import math
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fare_patrol.planner.grid import Cell, OccupancyGrid

SQRT2 = math.sqrt(2.0)

# (d_row, d_col, cost) of the four "forward" neighbours; the graph stores both directions.
_FORWARD_STEPS: tuple[tuple[int, int, float], ...] = (
    (0, 1, 1.0),
    (1, 0, 1.0),
    (1, 1, SQRT2),
    (1, -1, SQRT2),
)


# --- the sparse graph of a mask ----------------------------------------------------------
@dataclass(frozen=True, slots=True, eq=False)
class GridGraph:
    """The 8-connected graph of a boolean mask.

    ``node_of[row, col]`` is the node index of a ``True`` cell and -1 elsewhere;
    ``rows[k], cols[k]`` is the cell of node ``k``; ``matrix`` is the symmetric CSR adjacency
    matrix with edge costs in cells.
    """

    shape: tuple[int, int]
    node_of: NDArray[np.int32]
    rows: NDArray[np.int32]
    cols: NDArray[np.int32]
    matrix: object  # scipy.sparse.csr_matrix (scipy is imported lazily)

    @property
    def node_count(self) -> int:
        return int(self.rows.shape[0])


def build_graph(mask: NDArray[np.bool_]) -> GridGraph:
    """Build the 8-connected graph of ``mask`` (vectorised; about 0.1 s per million cells)."""
    from scipy.sparse import csr_matrix

    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise ValueError(f"mask must be 2-D, got shape {mask.shape}")
    n_rows, n_cols = mask.shape
    rows, cols = np.nonzero(mask)
    node_of = np.full(mask.shape, -1, dtype=np.int32)
    node_of[rows, cols] = np.arange(rows.shape[0], dtype=np.int32)
    sources: list[NDArray[np.int32]] = []
    targets: list[NDArray[np.int32]] = []
    weights: list[NDArray[np.float64]] = []
    for d_row, d_col, cost in _FORWARD_STEPS:
        # cells (r, c) with both (r, c) and (r + d_row, c + d_col) inside the mask
        r_lo, r_hi = 0, n_rows - d_row
        c_lo, c_hi = max(0, -d_col), n_cols - max(0, d_col)
        here = mask[r_lo:r_hi, c_lo:c_hi]
        there = mask[r_lo + d_row : r_hi + d_row, c_lo + d_col : c_hi + d_col]
        both = here & there
        a = node_of[r_lo:r_hi, c_lo:c_hi][both]
        b = node_of[r_lo + d_row : r_hi + d_row, c_lo + d_col : c_hi + d_col][both]
        sources += [a, b]
        targets += [b, a]
        weights.append(np.full(2 * a.shape[0], cost))
    n = int(rows.shape[0])
    if sources:
        src = np.concatenate(sources)
        dst = np.concatenate(targets)
        wgt = np.concatenate(weights)
    else:  # pragma: no cover - _FORWARD_STEPS is never empty
        src = dst = np.zeros(0, dtype=np.int32)
        wgt = np.zeros(0)
    matrix = csr_matrix((wgt, (src, dst)), shape=(n, n))
    return GridGraph(
        (n_rows, n_cols), node_of, rows.astype(np.int32), cols.astype(np.int32), matrix
    )


_GRAPH_CACHE: OrderedDict[tuple[tuple[int, int], str], GridGraph] = OrderedDict()
_GRAPH_CACHE_SIZE = 4


def graph_of(mask: NDArray[np.bool_]) -> GridGraph:
    """``build_graph(mask)``, cached by the mask's shape and bytes (a few recent masks)."""
    mask = np.ascontiguousarray(mask, dtype=bool)
    key = (mask.shape, hashlib.blake2b(mask.tobytes(), digest_size=16).hexdigest())
    graph = _GRAPH_CACHE.get(key)
    if graph is None:
        graph = build_graph(mask)
        _GRAPH_CACHE[key] = graph
        while len(_GRAPH_CACHE) > _GRAPH_CACHE_SIZE:
            _GRAPH_CACHE.popitem(last=False)
    else:
        _GRAPH_CACHE.move_to_end(key)
    return graph


def _dijkstra(
    graph: GridGraph, sources: NDArray[np.int32] | list[int], limit: float = np.inf
) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    from scipy.sparse.csgraph import dijkstra

    dist, pred = dijkstra(
        graph.matrix, directed=True, indices=sources, return_predecessors=True, limit=limit
    )
    return np.atleast_2d(dist), np.atleast_2d(pred).astype(np.int32, copy=False)


def _walk_back(pred: NDArray[np.int32], goal: int) -> list[int]:
    nodes = [goal]
    node = goal
    while True:
        node = int(pred[node])
        if node < 0:
            break
        nodes.append(node)
    nodes.reverse()
    return nodes


def octile_distance(a: Cell, b: Cell) -> float:
    """The 8-connected distance between two cells on an empty grid [cells]."""
    d_row, d_col = abs(a[0] - b[0]), abs(a[1] - b[1])
    return float(max(d_row, d_col) + (SQRT2 - 1.0) * min(d_row, d_col))


def _check_cell(mask: NDArray[np.bool_], cell: Cell, what: str) -> None:
    row, col = int(cell[0]), int(cell[1])
    if not (0 <= row < mask.shape[0] and 0 <= col < mask.shape[1]):
        raise ValueError(f"{what} {tuple(cell)} is outside the {mask.shape} grid")


def shortest_path(
    traversable: NDArray[np.bool_],
    start: Cell,
    goal: Cell,
    *,
    length_hint_cells: float | None = None,
) -> list[Cell] | None:
    """The 8-connected shortest path from ``start`` to ``goal`` on ``traversable`` cells.

    Returns the cells from ``start`` to ``goal`` inclusive, or ``None`` when either end is
    not traversable or no path exists. Ties between equally short paths are broken by
    scipy's Dijkstra (deterministic for a given mask and ends).

    The search is bounded and exact: with a length bound ``L`` (``1.5 x`` the octile
    distance, or a little over ``length_hint_cells``, e.g. a coarse geodesic) every path
    no longer than ``L`` stays within ``L / 2`` of the midpoint of the two ends (its points
    ``p`` have ``|p - start| + |p - goal| <= L``), so a Dijkstra on that crop of the map
    that finds a path of length ``<= L`` has found a shortest path of the whole map. Else
    ``L`` doubles; once the crop is most of the map the cached whole-map graph is used.
    """
    mask = np.asarray(traversable, dtype=bool)
    _check_cell(mask, start, "start")
    _check_cell(mask, goal, "goal")
    start = Cell(int(start[0]), int(start[1]))
    goal = Cell(int(goal[0]), int(goal[1]))
    if not (mask[start] and mask[goal]):
        return None
    if start == goal:
        return [start]
    octile = octile_distance(start, goal)
    limit = 1.5 * octile + 4.0
    if length_hint_cells is not None and math.isfinite(length_hint_cells):
        limit = max(octile + 2.0, 1.05 * length_hint_cells + 4.0)
    mid_r, mid_c = 0.5 * (start[0] + goal[0]), 0.5 * (start[1] + goal[1])
    while True:
        half = 0.5 * limit + 1.0
        r_lo, r_hi = (
            max(0, math.floor(mid_r - half)),
            min(mask.shape[0], math.ceil(mid_r + half) + 1),
        )
        c_lo, c_hi = (
            max(0, math.floor(mid_c - half)),
            min(mask.shape[1], math.ceil(mid_c + half) + 1),
        )
        if (r_hi - r_lo) * (c_hi - c_lo) * 2 >= mask.size:
            return _shortest_path_whole(mask, start, goal, limit)
        graph = build_graph(mask[r_lo:r_hi, c_lo:c_hi])
        source = int(graph.node_of[start[0] - r_lo, start[1] - c_lo])
        target = int(graph.node_of[goal[0] - r_lo, goal[1] - c_lo])
        dist, pred = _dijkstra(graph, [source], limit=limit)
        if dist[0, target] <= limit:
            nodes = _walk_back(pred[0], target)
            return [Cell(int(graph.rows[k]) + r_lo, int(graph.cols[k]) + c_lo) for k in nodes]
        limit *= 2.0


def _shortest_path_whole(
    mask: NDArray[np.bool_], start: Cell, goal: Cell, limit: float
) -> list[Cell] | None:
    """:func:`shortest_path` on the cached graph of the whole mask, widening ``limit``."""
    graph = graph_of(mask)
    source = int(graph.node_of[start])
    target = int(graph.node_of[goal])
    while True:
        dist, pred = _dijkstra(graph, [source], limit=limit)
        if np.isfinite(dist[0, target]):
            nodes = _walk_back(pred[0], target)
            return [Cell(int(graph.rows[k]), int(graph.cols[k])) for k in nodes]
        # not reached: either farther than the limit, or unreachable at all
        reached = np.isfinite(dist[0])
        if not np.any(dist[0, reached] > limit - SQRT2 - 1e-9):
            return None  # the whole component is within the limit and the goal is not in it
        limit *= 2.0


def path_length_cells(cells: list[Cell] | NDArray[np.integer]) -> float:
    """Euclidean length of the polyline through the cell centres [cells]."""
    points = np.asarray(cells, dtype=np.float64).reshape(-1, 2)
    if points.shape[0] < 2:
        return 0.0
    return float(np.hypot(*np.diff(points, axis=0).T).sum())


# --- line of sight ----------------------------------------------------------------------
def segment_cells(a: Cell, b: Cell) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The cells whose interior the segment between the centres of ``a`` and ``b`` enters.

    Exact (integer arithmetic on the crossing parameters): where the segment passes
    through a grid corner it goes straight into the diagonal cell and enters neither of
    the two cells beside the corner. Returns ``(rows, cols)`` in order from ``a`` to ``b``.
    """
    r0, c0 = int(a[0]), int(a[1])
    r1, c1 = int(b[0]), int(b[1])
    d_row, d_col = r1 - r0, c1 - c0
    if d_row == 0 or d_col == 0:
        n = max(abs(d_row), abs(d_col)) + 1
        steps = np.arange(n, dtype=np.int64)
        return r0 + np.sign(d_row) * steps, c0 + np.sign(d_col) * steps
    abs_r, abs_c = abs(d_row), abs(d_col)
    denom = 2 * abs_r * abs_c  # t * denom is an integer at every crossing
    # column lines x = k for k strictly between the two centres: t = (2k - 2c0 - 1) / (2 dc)
    k_col = np.arange(min(c0, c1) + 1, max(c0, c1) + 1, dtype=np.int64)
    t_col = (2 * k_col - 2 * c0 - 1) * abs_r * np.sign(d_col)
    k_row = np.arange(min(r0, r1) + 1, max(r0, r1) + 1, dtype=np.int64)
    t_row = (2 * k_row - 2 * r0 - 1) * abs_c * np.sign(d_row)
    ticks = np.unique(np.concatenate(([0, denom], t_col, t_row)))
    mid = (ticks[:-1] + ticks[1:]) * (0.5 / denom)
    rows = np.floor(r0 + 0.5 + mid * d_row).astype(np.int64)
    cols = np.floor(c0 + 0.5 + mid * d_col).astype(np.int64)
    return rows, cols


def segment_is_clear(mask: NDArray[np.bool_], a: Cell, b: Cell) -> bool:
    """True when every cell the segment ``a``-``b`` enters is ``True`` in ``mask``."""
    rows, cols = segment_cells(a, b)
    if rows.min() < 0 or cols.min() < 0:
        return False
    if rows.max() >= mask.shape[0] or cols.max() >= mask.shape[1]:
        return False
    return bool(mask[rows, cols].all())


def smooth_path(traversable: NDArray[np.bool_], cells: list[Cell]) -> list[Cell]:
    """Shortcut a cell path by line of sight: fewer vertices, no segment leaves ``traversable``.

    Greedy string pulling: from each kept vertex, jump to the farthest later vertex of the
    input that it sees (galloping search then bisection, each candidate checked with the
    exact :func:`segment_is_clear`). Consecutive input cells are always kept connectable,
    so the output's first and last cells are the input's and every segment is clear even
    where the input path squeezes diagonally between two blocked cells.
    """
    mask = np.asarray(traversable, dtype=bool)
    cells = [Cell(int(c[0]), int(c[1])) for c in cells]
    n = len(cells)
    if n <= 2:
        return list(cells)
    out = [cells[0]]
    anchor = 0
    while anchor < n - 1:
        # galloping: find a visible index `good` and a failing index `bad` (or the end)
        good = anchor + 1
        step = 2
        bad = n
        while True:
            probe = anchor + step
            if probe >= n:
                if segment_is_clear(mask, cells[anchor], cells[n - 1]):
                    good = n - 1
                else:
                    bad = n - 1
                break
            if segment_is_clear(mask, cells[anchor], cells[probe]):
                good = probe
                step *= 2
            else:
                bad = probe
                break
        # bisection between good (visible) and bad (not visible)
        while bad - good > 1:
            mid = (good + bad) // 2
            if segment_is_clear(mask, cells[anchor], cells[mid]):
                good = mid
            else:
                bad = mid
        out.append(cells[good])
        anchor = good
    return out


# --- headings along a path ----------------------------------------------------------------
def heading_along(cells: list[Cell] | NDArray[np.integer], offset_cells: float) -> float:
    """Grid-frame heading from ``cells[0]`` toward the point ``offset_cells`` along the path.

    The point is interpolated on the polyline of cell centres; when the path is shorter
    than the offset its last cell is used. Grid frame: x = +col, y = -row (add the map
    origin's yaw for the map frame). Returns ``nan`` for a path of one cell.
    """
    points = np.asarray(cells, dtype=np.float64).reshape(-1, 2)
    if points.shape[0] < 2:
        return math.nan
    seg = np.hypot(*np.diff(points, axis=0).T)
    cum = np.concatenate(([0.0], np.cumsum(seg)))
    if cum[-1] <= offset_cells:
        target = points[-1]
    else:
        k = int(np.searchsorted(cum, offset_cells, side="left"))
        k = max(k, 1)
        frac = (offset_cells - cum[k - 1]) / seg[k - 1]
        target = points[k - 1] + frac * (points[k] - points[k - 1])
    d_row, d_col = target - points[0]
    return math.atan2(-d_row, d_col)


# --- geodesic distance matrix -----------------------------------------------------------
@dataclass(frozen=True, slots=True, eq=False)
class GeodesicMatrix:
    """Geodesic distances and path headings between N cells.

    ``dist_m[i, j]``: 8-connected shortest-path length from cell i to cell j [m] (``inf``
    when not connected). ``depart_rad[i, j]``: map-frame heading at i of the path toward j,
    from i to the point ``heading_offset_m`` along it; ``arrive_rad[i, j]``: heading at j
    of the path arriving from i, from the point ``heading_offset_m`` before j to j
    (``nan`` on the diagonal). ``factor`` is the coarsening used (1 = full resolution).
    """

    dist_m: NDArray[np.float64]
    depart_rad: NDArray[np.float64]
    arrive_rad: NDArray[np.float64]
    factor: int


def coarsen_mask(mask: NDArray[np.bool_], factor: int) -> NDArray[np.bool_]:
    """Blocks of ``factor`` x ``factor`` cells; a block is open when any of its cells is."""
    if factor <= 1:
        return np.asarray(mask, dtype=bool)
    n_rows, n_cols = mask.shape
    pad_r = (-n_rows) % factor
    pad_c = (-n_cols) % factor
    padded = np.pad(np.asarray(mask, dtype=bool), ((0, pad_r), (0, pad_c)))
    blocks = padded.reshape(padded.shape[0] // factor, factor, padded.shape[1] // factor, factor)
    return np.asarray(blocks.any(axis=(1, 3)))


def choose_factor(
    open_cells: int, sources: int, resolution_m: float, *, max_work: float = 2.5e7
) -> int:
    """Coarsening factor so that ``sources x nodes`` stays under ``max_work`` node visits.

    Never coarser than 0.25 m blocks, and never coarsened below 0.1 m blocks unless the
    work budget demands it (0.1 m keeps corridors of the inflated map open with the
    "any cell" block rule while making 2 cm maps 25 x cheaper).
    """
    factor = max(1, math.floor(0.1 / resolution_m + 1e-9))
    max_factor = max(1, math.floor(0.25 / resolution_m + 1e-9))
    while factor < max_factor and sources * open_cells / factor**2 > max_work:
        factor += 1
    return factor


def geodesic_matrix(
    reachable: NDArray[np.bool_],
    cells: list[Cell] | NDArray[np.integer],
    *,
    resolution_m: float = 1.0,
    origin_yaw_rad: float = 0.0,
    heading_offset_m: float = 0.5,
    factor: int | None = None,
    max_work: float = 2.5e7,
) -> GeodesicMatrix:
    """Geodesic distances [m] and departure/arrival headings between ``cells``.

    ``cells`` must lie on ``reachable`` (``ValueError`` otherwise). ``factor`` forces a
    coarsening (1 = exact); ``None`` picks one with :func:`choose_factor`. On a coarsened
    mask distances are measured between the blocks containing the cells (within about one
    block of the exact figure); the loop's reported length always comes from
    :func:`loop_legs` at full resolution.
    """
    mask = np.asarray(reachable, dtype=bool)
    pts = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    n = pts.shape[0]
    if n and not mask[pts[:, 0], pts[:, 1]].all():
        bad = pts[~mask[pts[:, 0], pts[:, 1]]][0]
        raise ValueError(f"cell {tuple(int(v) for v in bad)} is not on the reachable mask")
    if factor is None:
        factor = choose_factor(int(mask.sum()), n, resolution_m, max_work=max_work)
    coarse = coarsen_mask(mask, factor)
    graph = graph_of(coarse)
    block_pts = pts // factor
    nodes = graph.node_of[block_pts[:, 0], block_pts[:, 1]].astype(np.int32)
    step_m = resolution_m * factor
    offset_cells = heading_offset_m / step_m
    dist = np.full((n, n), np.inf)
    depart = np.full((n, n), np.nan)
    arrive = np.full((n, n), np.nan)
    if n == 0:
        return GeodesicMatrix(dist, depart, arrive, factor)
    # the real positions of the cells in the coarse block frame (block units)
    exact_rc = (pts + 0.5) / factor - 0.5
    unique_nodes, first_of = np.unique(nodes, return_inverse=True)
    limits = _search_limits(exact_rc, first_of, unique_nodes.shape[0], graph.node_count, max_work)
    # sources in order of their limit, in chunks of one limit (scipy takes a scalar)
    by_limit = np.argsort(limits, kind="stable")
    chunk = max(1, int(1.5e8 // max(1, 12 * graph.node_count)))
    for lo in range(0, by_limit.shape[0], chunk):
        members = by_limit[lo : lo + chunk]
        d_all, p_all = _dijkstra(graph, unique_nodes[members], limit=float(limits[members].max()))
        for k, member in enumerate(members):
            rows_i = np.nonzero(first_of == member)[0]
            d_row = d_all[k, nodes]
            arr_heading = _arrival_headings(graph, d_all[k], p_all[k], nodes, offset_cells)
            for i in rows_i:
                dist[i] = d_row * step_m
                arrive[i] = arr_heading
    same_block = nodes[:, None] == nodes[None, :]
    # cells in one block: straight-line distance (the coarse graph cannot tell them apart)
    straight = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1)) * resolution_m
    if factor > 1:
        dist = np.where(same_block, straight, dist)
    np.fill_diagonal(dist, 0.0)
    if not np.isfinite(dist).all():
        dist, arrive = _complete_through_waypoints(graph, nodes, dist, arrive, step_m, offset_cells)
    # departure at i toward j = reverse of the arrival at i on the path from j (undirected)
    with np.errstate(invalid="ignore"):
        depart = np.where(
            np.isnan(arrive.T), np.nan, np.mod(arrive.T + 2 * math.pi, 2 * math.pi) - math.pi
        )
    # where the path is a straight segment inside one block use the direct bearing
    direct = np.arctan2(
        -(exact_rc[None, :, 0] - exact_rc[:, None, 0]), exact_rc[None, :, 1] - exact_rc[:, None, 1]
    )
    fill = same_block | np.isnan(depart)
    depart = np.where(fill, direct, depart)
    arrive = np.where(same_block | np.isnan(arrive), direct, arrive)
    np.fill_diagonal(depart, np.nan)
    np.fill_diagonal(arrive, np.nan)
    if origin_yaw_rad:
        depart = _wrap(depart + origin_yaw_rad)
        arrive = _wrap(arrive + origin_yaw_rad)
    return GeodesicMatrix(dist, depart, arrive, factor)


def _wrap(angle: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.asarray(np.mod(angle + math.pi, 2 * math.pi) - math.pi)


#: The local searches of a big geodesic matrix reach this many nearest waypoints ...
LOCAL_NEIGHBOURS = 16
#: ... times this margin on their straight-line distance [ratio].
LOCAL_RADIUS_MARGIN = 2.5


def _search_limits(
    exact_rc: NDArray[np.float64],
    first_of: NDArray[np.intp],
    sources: int,
    node_count: int,
    max_work: float,
) -> NDArray[np.float64]:
    """Per source node the Dijkstra radius [blocks]: ``inf`` while the whole matrix is cheap.

    Above the work budget each source searches only out to ``LOCAL_RADIUS_MARGIN`` x the
    straight-line distance of its ``LOCAL_NEIGHBOURS``-th nearest waypoint (plus two
    blocks); the pairs left unknown are completed through the waypoints.
    """
    n = exact_rc.shape[0]
    if sources * node_count <= max_work or n <= LOCAL_NEIGHBOURS + 1:
        return np.full(sources, np.inf)
    diff = exact_rc[:, None, :] - exact_rc[None, :, :]
    euclid = np.hypot(diff[..., 0], diff[..., 1])
    np.fill_diagonal(euclid, np.inf)
    kth = np.partition(euclid, LOCAL_NEIGHBOURS - 1, axis=1)[:, LOCAL_NEIGHBOURS - 1]
    per_row = LOCAL_RADIUS_MARGIN * kth + 2.0
    limits = np.zeros(sources)
    np.maximum.at(limits, first_of, per_row)
    return limits


def _complete_through_waypoints(
    graph: GridGraph,
    nodes: NDArray[np.int32],
    dist: NDArray[np.float64],
    arrive: NDArray[np.float64],
    step_m: float,
    offset_cells: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Fill the pairs no local search reached with shortest chains through the waypoints.

    The known pairs form a graph over the waypoints; a pair's chain length is an upper
    bound of its geodesic (tight where waypoints are dense, as coverage waypoints are) and
    its arrival heading is that of the chain's last hop (the departure heading follows from
    the reverse pair, as for the direct pairs). Pieces of the waypoint graph that the local
    searches left apart are joined by whole-map searches from one waypoint of each piece.
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components, dijkstra

    n = dist.shape[0]
    dist = dist.copy()
    arrive = arrive.copy()
    for _ in range(n):  # bounded: every pass joins at least one piece to another
        # an edge needs both directions: each gives the arrival heading at one end
        both = np.isfinite(dist) & np.isfinite(dist.T) & ~np.eye(n, dtype=bool)
        known = np.minimum(dist, dist.T)
        rows, cols = np.nonzero(both)
        # explicit zeros would not be edges: two waypoints in one cell are 1e-9 m apart
        weights = np.maximum(known[rows, cols], 1e-9)
        adjacency = csr_matrix((weights, (rows, cols)), shape=(n, n))
        pieces, label = connected_components(adjacency, directed=False)
        if pieces == 1:
            break
        for piece in range(pieces):
            member = int(np.nonzero(label == piece)[0][0])
            d_all, p_all = _dijkstra(graph, [int(nodes[member])])
            reach = d_all[0, nodes] * step_m
            dist[member] = np.where(np.isfinite(dist[member]), dist[member], reach)
            # the reverse pairs get the distance; their arrival heading at ``member`` is
            # left to the straight bearing (a handful of pairs, see ``geodesic_matrix``)
            dist[:, member] = np.where(np.isfinite(dist[:, member]), dist[:, member], reach)
            heading = _arrival_headings(graph, d_all[0], p_all[0], nodes, offset_cells)
            arrive[member] = np.where(np.isnan(arrive[member]), heading, arrive[member])
    chain, pred = dijkstra(adjacency, directed=False, return_predecessors=True)
    dist = np.where(np.isfinite(dist), dist, chain)
    i_idx, j_idx = np.nonzero(np.isnan(arrive) & ~np.eye(n, dtype=bool))
    last_hop = pred[i_idx, j_idx]
    has_hop = last_hop >= 0
    arrive[i_idx[has_hop], j_idx[has_hop]] = arrive[last_hop[has_hop], j_idx[has_hop]]
    return dist, arrive


def _arrival_headings(
    graph: GridGraph,
    dist: NDArray[np.float64],
    pred: NDArray[np.int32],
    targets: NDArray[np.int32],
    offset_cells: float,
) -> NDArray[np.float64]:
    """Heading at each target of the tree path arriving at it (vectorised walk back)."""
    n = targets.shape[0]
    out = np.full(n, np.nan)
    reached = np.isfinite(dist[targets]) & (pred[targets] >= 0)
    if not reached.any():
        return out
    tgt = targets[reached]
    cur = tgt.copy()
    prev = tgt.copy()
    d_tgt = dist[tgt]
    # walk back until the back-distance reaches offset or the source is hit
    max_steps = math.ceil(offset_cells) + 2
    for _ in range(max_steps):
        back = d_tgt - dist[cur]
        nxt = pred[cur]
        move = (back < offset_cells) & (nxt >= 0)
        if not move.any():
            break
        prev = np.where(move, cur, prev)
        cur = np.where(move, nxt, cur)
    back_cur = d_tgt - dist[cur]
    back_prev = d_tgt - dist[prev]
    # interpolate between prev (back < offset) and cur (back >= offset) when past the offset
    span = back_cur - back_prev
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(
            (back_cur > offset_cells) & (span > 0), (offset_cells - back_prev) / span, 1.0
        )
    frac = np.clip(frac, 0.0, 1.0)
    pr = graph.rows[prev] + frac * (graph.rows[cur] - graph.rows[prev])
    pc = graph.cols[prev] + frac * (graph.cols[cur] - graph.cols[prev])
    d_row = graph.rows[tgt] - pr
    d_col = graph.cols[tgt] - pc
    heading = np.arctan2(-d_row, d_col)
    heading = np.where((d_row == 0) & (d_col == 0), np.nan, heading)
    out[reached] = heading
    return out


# --- the loop -----------------------------------------------------------------------------
@dataclass(frozen=True, slots=True, eq=False)
class Leg:
    """One leg of the loop: the 8-connected shortest cells and their smoothed version."""

    cells: tuple[Cell, ...]
    smoothed: tuple[Cell, ...]
    length_cells: float


def leg_between(
    traversable: NDArray[np.bool_],
    start: Cell,
    goal: Cell,
    *,
    length_hint_cells: float | None = None,
) -> Leg:
    """The leg from ``start`` to ``goal``; ``ValueError`` when they are not connected."""
    cells = shortest_path(traversable, start, goal, length_hint_cells=length_hint_cells)
    if cells is None:
        raise ValueError(f"no path from {tuple(start)} to {tuple(goal)} on the traversable mask")
    smoothed = smooth_path(traversable, cells)
    return Leg(tuple(cells), tuple(smoothed), path_length_cells(cells))


def loop_legs(
    traversable: NDArray[np.bool_],
    cells: list[Cell],
    length_hints_cells: Sequence[float] | None = None,
) -> list[Leg]:
    """The closed loop through ``cells`` in order: leg i goes from cell i to cell i + 1 (mod N).

    ``length_hints_cells[i]`` (optional, e.g. from :func:`geodesic_matrix`) is an estimate
    of leg i's length; it only bounds the search, the legs are exact shortest paths anyway.
    """
    n = len(cells)
    if n == 0:
        return []
    if n == 1:
        c = Cell(int(cells[0][0]), int(cells[0][1]))
        return [Leg((c,), (c,), 0.0)]
    hints = list(length_hints_cells) if length_hints_cells is not None else [None] * n
    if len(hints) != n:
        raise ValueError(f"{len(hints)} length hints for {n} legs")
    return [
        leg_between(traversable, cells[i], cells[(i + 1) % n], length_hint_cells=hints[i])
        for i in range(n)
    ]


def loop_path_points(
    grid: OccupancyGrid, legs: Sequence[Leg]
) -> tuple[NDArray[np.float64], tuple[int, ...]]:
    """The smoothed legs joined into one closed polyline (map frame) and each waypoint's index."""
    rows: list[int] = []
    cols: list[int] = []
    index: list[int] = []
    for leg in legs:
        index.append(len(rows))
        cells = leg.smoothed
        take = cells[:-1] if len(legs) > 1 else cells
        rows.extend(int(c[0]) for c in take)
        cols.extend(int(c[1]) for c in take)
    if legs:
        rows.append(rows[0])
        cols.append(cols[0])
    xs, ys = grid.cells_to_world(np.asarray(rows), np.asarray(cols))
    return np.column_stack((xs, ys)), tuple(index)
