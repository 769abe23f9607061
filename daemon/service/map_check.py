"""Sanity of a new plan's map before it is swapped in: will the robot be able to patrol it?

A replan (a changed map file, an upload, a new ROS map) is refused, keeping the old plan, when

* the robot's current position is not on the new plan's reachable free space (nor within a
  few cells of it): a map drawn with the robot inside a wall, or a map whose free space split
  with the robot in a part the plan does not cover, would fail every goal;
* less than ``MIN_KEPT_COVERAGE`` of the places the old plan saw are reachable floor of the
  new map: a map that lost most of the site (a wrong file, a half-built SLAM map) is more
  likely a mistake than a new site. An operator's upload is exempt from this rule (an
  operator who uploads a new site means it); the robot rule holds for every map.

``refusal(new, old, robot_xy)`` returns the reason (one line) or ``None``. It builds the new
plan's free-space graph (``GeodesicNearest``), which the swap needs anyway.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from fare_patrol.daemon.service.plan_book import ActivePlan
from fare_patrol.planner.grid import OccupancyGrid

MIN_KEPT_COVERAGE = 0.5
SAMPLE_CELLS = 20_000


def _kept_share(old: ActivePlan, new: ActivePlan) -> float:
    """The share of the old plan's seen cells (sampled) that are reachable floor in the new
    map, compared by world position (the maps may differ in size, resolution or origin)."""
    assert new.nearest is not None
    rows, cols = np.nonzero(old.plan.seen)
    if rows.size == 0:
        return 1.0
    stride = max(1, rows.size // SAMPLE_CELLS)
    rows, cols = rows[::stride], cols[::stride]
    reachable = new.nearest.reachable()
    kept = _cells_in(old.grid, new.grid, rows, cols, reachable)
    return float(kept.mean())


def _cells_in(
    old: OccupancyGrid,
    new: OccupancyGrid,
    rows: NDArray[np.intp],
    cols: NDArray[np.intp],
    mask: NDArray[np.bool_],
) -> NDArray[np.bool_]:
    """``mask`` of ``new`` at the world positions of ``old``'s cells (False off the map)."""
    xs, ys = old.cells_to_world(rows, cols)
    cos, sin = np.cos(new.origin.yaw_rad), np.sin(new.origin.yaw_rad)
    dx, dy = xs - new.origin.x_m, ys - new.origin.y_m
    gx = (cos * dx + sin * dy) / new.resolution_m
    gy = (-sin * dx + cos * dy) / new.resolution_m
    new_rows = np.floor(new.rows - gy).astype(np.intp)
    new_cols = np.floor(gx).astype(np.intp)
    inside = (new_rows >= 0) & (new_rows < new.rows) & (new_cols >= 0) & (new_cols < new.cols)
    found = np.zeros(rows.shape, dtype=np.bool_)
    found[inside] = mask[new_rows[inside], new_cols[inside]]
    return found


def refusal(
    new: ActivePlan,
    old: ActivePlan | None,
    robot_xy: tuple[float, float] | None,
    *,
    check_coverage: bool = True,
) -> str | None:
    """Why ``new`` must not replace ``old`` while the robot is at ``robot_xy`` (or ``None``)."""
    assert new.nearest is not None
    if robot_xy is not None and not new.nearest.on_free_space(*robot_xy):
        x_m, y_m = robot_xy
        return (
            f"the robot at ({x_m:.2f}, {y_m:.2f}) is not on the new map's reachable free space "
            f"(inside a wall, in unknown space, or cut off from the patrolled area)"
        )
    if old is not None and check_coverage:
        share = _kept_share(old, new)
        if share < MIN_KEPT_COVERAGE:
            return (
                f"only {100 * share:.0f} % of the places the current plan sees are reachable "
                f"floor of the new map (at least {100 * MIN_KEPT_COVERAGE:.0f} % expected)"
            )
    return None
