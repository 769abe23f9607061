"""Simple polygons in the map frame: validity (no self-intersection) and the cells they cover.

A zone polygon is a closed ring of vertices ``[(x_m, y_m), ...]`` in the map frame (the
closing vertex may repeat the first). It is *simple*: no two edges meet except neighbours at
their shared vertex, and no edge folds back onto its neighbour. :func:`self_intersection`
finds the first pair of edges that break this (an exact orientation test with a tolerance
scaled to the polygon's size, vectorised over all pairs).

Rasterisation rule (:func:`polygon_cells`): a cell belongs to the polygon when its centre
lies inside it or on its boundary (within 1e-9 m). Inside is the even-odd crossing rule,
which for a simple polygon is the usual interior. So a mask image that marks exactly those
cells describes the same zone.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from fare_patrol.planner.grid import OccupancyGrid

__all__ = [
    "BOUNDARY_TOLERANCE_M",
    "points_in_polygon",
    "polygon_area_m2",
    "polygon_cells",
    "self_intersection",
]

#: A cell centre this close to an edge counts as on the boundary, hence inside [m].
BOUNDARY_TOLERANCE_M = 1e-9

Vertices = Sequence[tuple[float, float]] | NDArray[np.float64]
FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def _array(polygon: Vertices) -> NDArray[np.float64]:
    points = np.asarray(polygon, dtype=np.float64).reshape(-1, 2)
    if points.shape[0] >= 2 and np.array_equal(points[0], points[-1]):
        points = points[:-1]
    return points


def polygon_area_m2(polygon: Vertices) -> float:
    """The enclosed area of a simple polygon (shoelace formula, always >= 0) [m^2]."""
    points = _array(polygon)
    if points.shape[0] < 3:
        return 0.0
    x, y = points[:, 0], points[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def self_intersection(polygon: Vertices) -> tuple[int, int] | None:
    """The first pair of edges ``(i, j)`` (edge ``k`` joins vertex ``k`` and ``k + 1``) that
    cross, touch or overlap although they should not; ``None`` for a simple polygon.

    Non-neighbouring edges must not share any point; neighbouring edges must not be
    collinear and pointing back (a spike). A repeated consecutive vertex is edge ``(k, k)``.
    """
    points = _array(polygon)
    n = points.shape[0]
    if n < 3:
        return None
    start = points
    end = np.roll(points, -1, axis=0)
    length = np.hypot(*(end - start).T)
    scale = max(1.0, float(np.abs(points).max()))
    tolerance = 1e-12 * scale * scale
    if (length <= 1e-9 * scale).any():
        k = int(np.argmax(length <= 1e-9 * scale))
        return (k, k)
    direction = end - start
    # neighbours k, k + 1: collinear and folding back
    following = np.roll(direction, -1, axis=0)
    cross = direction[:, 0] * following[:, 1] - direction[:, 1] * following[:, 0]
    dot = (direction * following).sum(axis=1)
    spike = (np.abs(cross) <= tolerance) & (dot < 0)
    if spike.any():
        k = int(np.argmax(spike))
        return (k, (k + 1) % n)
    i_idx, j_idx = np.triu_indices(n, k=2)
    keep = ~((i_idx == 0) & (j_idx == n - 1))
    i_idx, j_idx = i_idx[keep], j_idx[keep]
    if i_idx.size == 0:
        return None
    a, b = start[i_idx], end[i_idx]
    c, d = start[j_idx], end[j_idx]

    def orient(p: FloatArray, q: FloatArray, r: FloatArray) -> FloatArray:
        return (q[:, 0] - p[:, 0]) * (r[:, 1] - p[:, 1]) - (q[:, 1] - p[:, 1]) * (r[:, 0] - p[:, 0])

    def on_segment(p: FloatArray, q: FloatArray, r: FloatArray) -> BoolArray:
        slack = 1e-12 * scale
        return (
            (np.minimum(p[:, 0], q[:, 0]) - slack <= r[:, 0])
            & (r[:, 0] <= np.maximum(p[:, 0], q[:, 0]) + slack)
            & (np.minimum(p[:, 1], q[:, 1]) - slack <= r[:, 1])
            & (r[:, 1] <= np.maximum(p[:, 1], q[:, 1]) + slack)
        )

    o1, o2 = orient(a, b, c), orient(a, b, d)
    o3, o4 = orient(c, d, a), orient(c, d, b)
    proper = (np.sign(o1) * np.sign(o2) < 0) & (np.sign(o3) * np.sign(o4) < 0)
    touching = (
        ((np.abs(o1) <= tolerance) & on_segment(a, b, c))
        | ((np.abs(o2) <= tolerance) & on_segment(a, b, d))
        | ((np.abs(o3) <= tolerance) & on_segment(c, d, a))
        | ((np.abs(o4) <= tolerance) & on_segment(c, d, b))
    )
    bad = proper | touching
    if not bad.any():
        return None
    k = int(np.argmax(bad))
    return (int(i_idx[k]), int(j_idx[k]))


def points_in_polygon(
    x_m: NDArray[np.float64], y_m: NDArray[np.float64], polygon: Vertices
) -> NDArray[np.bool_]:
    """Which points lie inside the polygon or on its boundary (even-odd rule, vectorised)."""
    points = _array(polygon)
    x = np.asarray(x_m, dtype=np.float64)
    y = np.asarray(y_m, dtype=np.float64)
    inside = np.zeros(x.shape, dtype=bool)
    boundary = np.zeros(x.shape, dtype=bool)
    n = points.shape[0]
    for k in range(n):
        x1, y1 = points[k]
        x2, y2 = points[(k + 1) % n]
        crosses = (y1 > y) != (y2 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_cross = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
        inside ^= crosses & (x < x_cross)
        # distance to the edge, for points on the boundary
        dx, dy = x2 - x1, y2 - y1
        span = dx * dx + dy * dy
        t = np.clip(((x - x1) * dx + (y - y1) * dy) / span, 0.0, 1.0) if span > 0 else 0.0
        near = np.hypot(x - (x1 + t * dx), y - (y1 + t * dy)) <= BOUNDARY_TOLERANCE_M
        boundary |= near
    return np.asarray(inside | boundary)


def polygon_cells(grid: OccupancyGrid, polygon: Vertices) -> NDArray[np.bool_]:
    """Grid-shaped mask of the cells whose centre lies in ``polygon`` (map frame, metres).

    Only the polygon's bounding box of cells is tested; parts outside the grid are ignored.
    """
    points = _array(polygon)
    mask = np.zeros(grid.shape, dtype=bool)
    if points.shape[0] < 3:
        return mask
    rc = np.array([grid.world_to_rc((float(x), float(y))) for x, y in points])
    row0 = max(0, math.floor(float(rc[:, 0].min())) - 1)
    row1 = min(grid.rows, math.ceil(float(rc[:, 0].max())) + 1)
    col0 = max(0, math.floor(float(rc[:, 1].min())) - 1)
    col1 = min(grid.cols, math.ceil(float(rc[:, 1].max())) + 1)
    if row0 >= row1 or col0 >= col1:
        return mask
    rows, cols = np.mgrid[row0:row1, col0:col1]
    xs, ys = grid.cells_to_world(rows.ravel(), cols.ravel())
    inside = points_in_polygon(xs, ys, points).reshape(rows.shape)
    mask[row0:row1, col0:col1] = inside
    return mask
