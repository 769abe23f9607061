"""The plan's waypoint nearest a position by path length (not straight line): where to resume.

``GeodesicNearest(plan)(x_m, y_m) -> index`` runs one single-source Dijkstra from the robot's
cell on the plan's reachable free space (``planner.free_space``, the 8-connected graph of
``planner.paths``) and returns the waypoint with the smallest path distance (the lowest index
on ties). A robot beside a wall is thus sent to the waypoint it can reach soonest, not to the
one behind the wall.

The free space and graph are built at the first call (about 0.1 s per million cells), so a
plan costs nothing until someone resumes or swaps plans. ``None`` when the robot (or every
waypoint) is off the graph by more than ``SNAP_CELLS``, or the geometry fails: the caller
falls back to Euclidean distance. Not thread-safe: one caller at a time (the daemon calls it
from its loop thread).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from fare_patrol.planner.grid import Cell, Point
from fare_patrol.planner.paths import GridGraph
from fare_patrol.planner.types import PatrolPlan


class GeodesicNearest:
    """``(x_m, y_m) -> index`` of ``plan``'s waypoint nearest by path length (see the module).

    ``calls`` and ``failures`` count the calls and those that fell back (returned ``None``
    because of a geometry error).
    """

    SNAP_CELLS = 6

    def __init__(self, plan: PatrolPlan) -> None:
        self._plan = plan
        self._mask: NDArray[np.bool_] | None = None
        self._graph: GridGraph | None = None
        self._nodes: list[int] = []
        self.calls = 0
        self.failures = 0

    def _node(self, x_m: float, y_m: float) -> int:
        """The graph node of the cell at ``(x_m, y_m)``, snapped to the nearest reachable cell
        within ``SNAP_CELLS``; -1 when there is none."""
        assert self._mask is not None and self._graph is not None
        grid, mask = self._plan.grid, self._mask
        cell = grid.world_to_cell(Point(x_m, y_m))
        if grid.in_bounds(cell) and mask[cell.row, cell.col]:
            return int(self._graph.node_of[cell.row, cell.col])
        radius = self.SNAP_CELLS
        r0, c0 = max(cell.row - radius, 0), max(cell.col - radius, 0)
        r1, c1 = min(cell.row + radius + 1, grid.rows), min(cell.col + radius + 1, grid.cols)
        if r0 >= r1 or c0 >= c1:
            return -1
        rows, cols = np.nonzero(mask[r0:r1, c0:c1])
        if rows.size == 0:
            return -1
        d2 = (rows + r0 - cell.row) ** 2 + (cols + c0 - cell.col) ** 2
        best = int(np.argmin(d2))
        if d2[best] > radius * radius:
            return -1
        snapped = Cell(int(rows[best] + r0), int(cols[best] + c0))
        return int(self._graph.node_of[snapped.row, snapped.col])

    def _build(self) -> None:
        from fare_patrol.planner.free_space import compute_free_space
        from fare_patrol.planner.paths import graph_of

        plan = self._plan
        free = compute_free_space(plan.grid, plan.options.robot.radius_m, plan.start)
        self._mask = free.reachable
        self._graph = graph_of(free.reachable)
        self._nodes = [self._node(w.x_m, w.y_m) for w in plan.waypoints]

    def reachable(self) -> NDArray[np.bool_]:
        """The plan's reachable free space (built at the first use)."""
        if self._mask is None:
            self._build()
        assert self._mask is not None
        return self._mask

    def on_free_space(self, x_m: float, y_m: float) -> bool:
        """Whether ``(x_m, y_m)`` is on the reachable free space, or within ``SNAP_CELLS`` of it."""
        self.reachable()
        return self._node(x_m, y_m) >= 0

    def __call__(self, x_m: float, y_m: float) -> int | None:
        from scipy.sparse.csgraph import dijkstra

        self.calls += 1
        try:
            if self._graph is None:
                self._build()
            assert self._graph is not None
            source = self._node(x_m, y_m)
            if source < 0 or not any(node >= 0 for node in self._nodes):
                return None
            dist = np.atleast_1d(dijkstra(self._graph.matrix, directed=True, indices=source))
            by_waypoint = [float(dist[n]) if n >= 0 else math.inf for n in self._nodes]
        except Exception:  # noqa: BLE001 - a geometry problem: the caller falls back to Euclidean
            self.failures += 1
            return None
        best = min(range(len(by_waypoint)), key=lambda i: (by_waypoint[i], i))
        return best if math.isfinite(by_waypoint[best]) else None
