"""Revisit monitor: when was each waypoint and each coverage cell last actually seen.

Inputs are the robot poses the bridge reports and the plan's sensor model; times come from
an injected ``Clock`` (never wall time). Definitions (docs/revisit.md):

* A **cell** is seen at time ``t`` when it is visible (planner/visibility.py, the exact
  rule: range, FoV, wall occlusion) from the robot pose processed at ``t``. The position
  is snapped to its cell centre, and a new visibility set is computed only when the robot
  moved at least ``min_move_m`` or turned ``min_turn_rad`` since the last computed set, or
  ``refresh_s`` passed; in between, every pose keeps the last set in view (stamped lazily,
  O(1) per pose). So last-seen times have that spatial/angular granularity, and the cost
  follows the distance driven and the turning rather than the pose rate.
* A **waypoint** is seen when (a) the robot is within ``xy_tolerance_m`` of it and its yaw
  within ``yaw_tolerance_rad`` of the waypoint's yaw, or (b) at least ``footprint_fraction``
  of the waypoint's footprint (the cells seen from the waypoint's cell centre with its yaw;
  computed lazily, ``footprints_per_pose`` per pose) is visible from the current pose.
* **Idleness** of waypoint ``i`` at ``now`` is ``now - last_seen[i]``; everything counts as
  seen at the monitor's start (idleness starts at 0, as in the patrolling literature).
  ``current`` = max over waypoints now; ``average`` = the time-average since the plan
  started of the mean idleness over waypoints, ``(1/(N T)) sum_i integral idleness_i dt``
  (exact: idleness is piecewise linear); ``worst`` = the maximum idleness any waypoint
  reached since the plan started. Cell figures are over the plan's seen cells: worst and
  mean of ``now - last_seen`` and the fraction seen at least once since the start.
* **Deadline** = ``deadline_factor * plan.metrics.revisit_time_s`` (0, i.e. no alerts, when
  the plan has no revisit time). ``check()`` raises ``Alert(kind="waypoint_overdue")`` when a
  waypoint's idleness exceeds it and clears it (``active=False``, same ``alert_id``) once the
  waypoint is seen again.

``swap_plan`` keeps the cell history (mapped by world position if the map geometry
changed); a new waypoint's last-seen time is the time by which ``footprint_fraction`` of its
area (its sensor sector without occlusion, within the plan's seen cells, sampled) had been
seen. ``snapshot()``/``restore()`` carry last-seen times across restarts (cells per block).
Poses with NaN/inf or outside the map are ignored and counted in ``ignored``.
"""

from __future__ import annotations

import math
import threading
import zlib
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fare_patrol.daemon.clock import Clock
from fare_patrol.daemon.protocol import MAX_STAMP_S, Alert, RevisitReport, RobotPose
from fare_patrol.daemon.revisit.sight import Sight, footprint_last_seen
from fare_patrol.daemon.revisit.snapshot import decode_cells, encode_cells
from fare_patrol.planner.grid import Cell, OccupancyGrid, Pose, wrap_angle
from fare_patrol.planner.types import PatrolPlan

SNAPSHOT_VERSION = 1
ALERT_KIND = "waypoint_overdue"

FloatArray = NDArray[np.float64]
IndexArray = NDArray[np.intp]


def _check_times(snapshot: dict[str, Any], then: float) -> None:
    """Every time in a snapshot is finite, on the bridge clock's range and not after the
    snapshot itself; a worst idleness no longer than the snapshot's plan has run: a snapshot
    that broke one of these (a hijacked clock, a hand-edited file) is not restored."""
    times = [then, float(snapshot["start_s"]), float(snapshot["plan_start_s"])]
    times += [float(t) for t in snapshot["waypoint_last_seen_s"]]
    times += [float(t) for t in snapshot["waypoint_integral_from_s"]]
    if not all(math.isfinite(t) and 0.0 <= t <= MAX_STAMP_S for t in times):
        raise ValueError("a time outside the bridge clock's range")
    if max(times) > then + 1e-6:
        raise ValueError("a time after the snapshot was taken")
    worst = float(snapshot["worst_closed_s"])
    if not (math.isfinite(worst) and 0.0 <= worst <= then - float(snapshot["start_s"]) + 1e-6):
        raise ValueError(f"worst idleness {worst} s longer than the monitor ran")


@dataclass(frozen=True, slots=True)
class CellTimes:
    """Per map cell (flat, row-major as the grid): when it was last seen [clock s], whether
    the plan covers it, whether it was seen since the monitor started; at ``now_s``."""

    grid: OccupancyGrid
    now_s: float
    deadline_s: float
    last_seen_s: FloatArray
    in_plan: NDArray[np.bool_]
    ever_seen: NDArray[np.bool_]


class RevisitMonitor:
    """Last-seen bookkeeping and idleness figures for one robot (see the module docstring).

    Thread-safe: ``on_pose`` runs on the pose callback thread while ``report``/``check`` run
    on the scheduler's threads.
    """

    def __init__(
        self,
        grid: OccupancyGrid,
        plan: PatrolPlan,
        plan_id: str,
        *,
        deadline_factor: float,
        clock: Clock,
        robot_id: str,
        xy_tolerance_m: float = 0.25,
        yaw_tolerance_rad: float = 0.35,
        footprint_fraction: float = 0.9,
        min_move_m: float = 0.25,
        min_turn_rad: float = math.radians(15.0),
        refresh_s: float = 1.0,
        footprints_per_pose: int = 1,
    ) -> None:
        if not deadline_factor > 0:
            raise ValueError(f"deadline_factor must be positive, got {deadline_factor}")
        self.robot_id = robot_id
        self.deadline_factor = float(deadline_factor)
        self.xy_tolerance_m = float(xy_tolerance_m)
        self.yaw_tolerance_rad = float(yaw_tolerance_rad)
        self.footprint_fraction = float(footprint_fraction)
        self.min_move_m = float(min_move_m)
        self.min_turn_rad = float(min_turn_rad)
        self.refresh_s = float(refresh_s)
        self.footprints_per_pose = int(footprints_per_pose)
        self._clock = clock
        self._lock = threading.RLock()
        self.ignored: Counter[str] = Counter()
        self.poses_used = 0
        self.visibility_computations = 0
        now = clock.now_s()
        self._start_s = now
        self._set_grid(grid)
        self._cell_last = np.full(grid.rows * grid.cols, now, dtype=np.float64)
        self._cell_ever = np.zeros(grid.rows * grid.cols, dtype=np.bool_)
        self._pending_alerts: list[Alert] = []
        self._install_plan(plan, plan_id, now, initial_last_seen=None)
        if plan.waypoints:
            # warm the visibility kernel's per-range cache here, not on the first pose
            first = plan.waypoints[0]
            self._sight_cells(first.x_m, first.y_m, first.yaw_rad, snap=True)

    # --- setup --------------------------------------------------------------------------
    def _set_grid(self, grid: OccupancyGrid) -> None:
        self.grid = grid
        self._scratch = np.zeros(grid.rows * grid.cols, dtype=np.bool_)
        self._last_visible: IndexArray = np.zeros(0, dtype=np.intp)
        self._visible_until_s = -math.inf  # the last pose time the last visible set held
        self._visible_stamped_s = -math.inf  # ... and the time written into _cell_last
        self._last_pose: Pose | None = None
        self._last_compute_s = -math.inf
        self._sight: Sight | None = None

    def _sight_for(self) -> Sight:
        """The visibility sets of the current map and sensor (rebuilt when either changes)."""
        sight = self._sight
        if sight is None or sight.grid is not self.grid or sight.sensor != self.sensor:
            sight = self._sight = Sight(self.grid, self.sensor)
        return sight

    def _sight_cells(self, x_m: float, y_m: float, yaw_rad: float, snap: bool) -> IndexArray:
        return self._sight_for().cells(x_m, y_m, yaw_rad, snap)

    def _stamp_visible(self) -> None:
        """Write the time up to which the last visible set stayed in view (lazy re-stamp)."""
        if self._visible_until_s > self._visible_stamped_s and self._last_visible.size:
            self._cell_last[self._last_visible] = self._visible_until_s
        self._visible_stamped_s = self._visible_until_s

    def _install_plan(
        self, plan: PatrolPlan, plan_id: str, now: float, initial_last_seen: FloatArray | None
    ) -> None:
        if plan.seen.shape != self.grid.shape:
            raise ValueError(
                f"plan {plan_id}: seen mask {plan.seen.shape} does not match "
                f"the map {self.grid.shape}"
            )
        self.plan = plan
        self.plan_id = plan_id
        self.sensor = plan.options.sensor
        self._wp_xy = np.array([(w.x_m, w.y_m) for w in plan.waypoints], dtype=np.float64)
        self._wp_xy = self._wp_xy.reshape(-1, 2)
        self._wp_yaw = np.array([w.yaw_rad for w in plan.waypoints], dtype=np.float64)
        # footprints are computed lazily (a few per pose), so a plan swap never stalls
        self._footprints: list[IndexArray | None] = [None] * len(plan.waypoints)
        self._plan_cells = np.flatnonzero(plan.seen.reshape(-1)).astype(np.intp)
        count = len(plan.waypoints)
        if initial_last_seen is None:
            initial_last_seen = np.full(count, now, dtype=np.float64)
        self._wp_last = np.minimum(initial_last_seen.astype(np.float64), now)
        self._plan_start_s = now
        self._integral_from = np.full(count, now, dtype=np.float64)
        self._integral_closed = np.zeros(count, dtype=np.float64)
        self._worst_closed = 0.0
        self._wp_in_view = np.zeros(count, dtype=np.bool_)
        self._footprint_seen = np.zeros(count, dtype=np.bool_)
        self._last_pose = None  # recompute the visible set for the new footprints
        self.visits = np.zeros(count, dtype=np.int64)
        self._overdue: set[int] = set()
        revisit = float(plan.metrics.revisit_time_s)
        self.planned_revisit_s = revisit if math.isfinite(revisit) and revisit > 0 else 0.0
        self.deadline_s = self.deadline_factor * self.planned_revisit_s

    def _footprint(self, index: int) -> IndexArray:
        """The cells seen from waypoint ``index`` (computed on first use, then kept)."""
        footprint = self._footprints[index]
        if footprint is None:
            waypoint = self.plan.waypoints[index]
            footprint = self._sight_cells(waypoint.x_m, waypoint.y_m, waypoint.yaw_rad, True)
            self._footprints[index] = footprint
        return footprint

    def _footprint_last_seen(self) -> FloatArray:
        """Per waypoint: the time by which ``footprint_fraction`` of its area was seen
        (``sight.footprint_last_seen``)."""
        self._stamp_visible()
        return footprint_last_seen(
            self._sight_for(),
            self.plan,
            self._cell_last,
            self._start_s,
            self.footprint_fraction,
        )

    # --- poses --------------------------------------------------------------------------
    def on_pose(self, pose: RobotPose) -> None:
        """Mark the waypoints and cells seen from ``pose`` (at the clock's now)."""
        x_m, y_m, yaw_rad = float(pose.x_m), float(pose.y_m), float(pose.yaw_rad)
        if not (math.isfinite(x_m) and math.isfinite(y_m) and math.isfinite(yaw_rad)):
            with self._lock:
                self.ignored["non_finite"] += 1
            return
        with self._lock:
            grid = self.grid
            cell = grid.world_to_cell((x_m, y_m))
            if not grid.in_bounds(Cell(cell.row, cell.col)):
                self.ignored["out_of_map"] += 1
                return
            now = self._clock.now_s()
            self.poses_used += 1
            if self._needs_compute(x_m, y_m, yaw_rad, now):
                self._stamp_visible()
                visible = self._sight_cells(x_m, y_m, yaw_rad, snap=True)
                self._last_visible = visible
                self._last_pose = Pose(x_m, y_m, yaw_rad)
                self._last_compute_s = now
                self.visibility_computations += 1
                self._cell_last[visible] = now
                self._cell_ever[visible] = True
                self._visible_until_s = self._visible_stamped_s = now
                self._update_waypoints(x_m, y_m, yaw_rad, now, visible)
            else:
                # the last visible set is still in view: stamped lazily (O(1) per pose)
                self._visible_until_s = now
                self._update_waypoints(x_m, y_m, yaw_rad, now, None)

    def _needs_compute(self, x_m: float, y_m: float, yaw_rad: float, now: float) -> bool:
        last = self._last_pose
        if last is None:
            return True
        moved = math.hypot(x_m - last.x_m, y_m - last.y_m)
        turned = abs(wrap_angle(yaw_rad - last.yaw_rad))
        if moved >= self.min_move_m or turned >= self.min_turn_rad:
            return True
        changed = moved > 1e-6 or turned > 1e-6
        return changed and now - self._last_compute_s >= self.refresh_s

    def _update_waypoints(
        self, x_m: float, y_m: float, yaw_rad: float, now: float, visible: IndexArray | None
    ) -> None:
        if not len(self._wp_yaw):
            return
        distance = np.hypot(self._wp_xy[:, 0] - x_m, self._wp_xy[:, 1] - y_m)
        yaw_error = np.abs((self._wp_yaw - yaw_rad + math.pi) % (2.0 * math.pi) - math.pi)
        seen = (distance <= self.xy_tolerance_m) & (yaw_error <= self.yaw_tolerance_rad)
        if visible is not None:
            # footprint rule, only for waypoints near enough to share visible cells; between
            # computations the last result holds, as the last visible set does for cells
            footprint_seen = np.zeros(len(self._wp_yaw), dtype=np.bool_)
            if visible.size:
                near = np.flatnonzero(
                    distance <= 2.0 * self.sensor.range_m + self.grid.resolution_m
                )
                self._scratch[visible] = True
                budget = self.footprints_per_pose
                for index in near.tolist():
                    footprint = self._footprints[index]
                    if footprint is None:
                        if budget <= 0:
                            continue  # computed on a later pose
                        budget -= 1
                        footprint = self._footprint(index)
                    need = self.footprint_fraction * footprint.size
                    if not footprint.size or visible.size < need:
                        continue
                    # a strided sample first: most nearby footprints are far from 90 % seen
                    sample = footprint[:: max(1, footprint.size // 256)]
                    share = np.count_nonzero(self._scratch[sample]) / sample.size
                    if share < self.footprint_fraction - 0.15:
                        continue
                    footprint_seen[index] = np.count_nonzero(self._scratch[footprint]) >= need
                self._scratch[visible] = False
            self._footprint_seen = footprint_seen
        seen |= self._footprint_seen
        indices = np.flatnonzero(seen)
        if indices.size:
            self._mark_seen(indices, now)
        self.visits[seen & ~self._wp_in_view] += 1
        self._wp_in_view = seen

    def _mark_seen(self, indices: IndexArray, now: float) -> None:
        last = self._wp_last[indices]
        start = self._integral_from[indices]
        self._integral_closed[indices] += 0.5 * ((now - last) ** 2 - (start - last) ** 2)
        self._worst_closed = max(self._worst_closed, float(np.max(now - last)))
        self._wp_last[indices] = now
        self._integral_from[indices] = now

    # --- figures ------------------------------------------------------------------------
    def report(self) -> RevisitReport:
        """The current idleness figures as the wire ``RevisitReport``."""
        with self._lock:
            self._stamp_visible()
            now = self._clock.now_s()
            idleness = np.maximum(now - self._wp_last, 0.0)
            current = float(idleness.max()) if idleness.size else 0.0
            elapsed = now - self._plan_start_s
            if idleness.size and elapsed > 0:
                open_part = 0.5 * (
                    (now - self._wp_last) ** 2 - (self._integral_from - self._wp_last) ** 2
                )
                total = float(np.sum(self._integral_closed + open_part))
                average = max(0.0, total / (idleness.size * elapsed))
            else:
                average = 0.0
            cells = self._plan_cells
            if cells.size:
                cell_idle = np.maximum(now - self._cell_last[cells], 0.0)
                cell_worst = float(cell_idle.max())
                cell_mean = float(cell_idle.mean())
                seen_fraction = float(np.count_nonzero(self._cell_ever[cells])) / cells.size
            else:
                cell_worst = cell_mean = seen_fraction = 0.0
            overdue = (
                np.flatnonzero(idleness > self.deadline_s).tolist() if self.deadline_s > 0 else []
            )
            return RevisitReport(
                robot_id=self.robot_id,
                plan_id=self.plan_id,
                stamp_s=max(0.0, now),
                planned_revisit_s=self.planned_revisit_s,
                deadline_s=self.deadline_s,
                waypoint_idleness_s=[float(v) for v in idleness],
                current_idleness_s=current,
                average_idleness_s=average,
                worst_idleness_s=max(self._worst_closed, current),
                cell_worst_idleness_s=cell_worst,
                cell_mean_idleness_s=cell_mean,
                cells_seen_fraction=min(1.0, max(0.0, seen_fraction)),
                overdue_waypoints=[int(i) for i in overdue],
            )

    def worst_idleness_s(self) -> float:
        """The worst waypoint idleness since the plan started (``report().worst_idleness_s``
        without the cell figures: a pass over the waypoints, not over every cell of a big map;
        0 when it cannot be computed, so a status is always answerable)."""
        try:
            with self._lock:
                now = self._clock.now_s()
                current = float(np.max(now - self._wp_last)) if self._wp_last.size else 0.0
                return max(self._worst_closed, current, 0.0)
        except Exception:  # noqa: BLE001 - a status must always be answerable
            return 0.0

    def cell_idleness(self) -> CellTimes:
        """A copy of the per-cell bookkeeping, for pictures (the recorder's idleness heat
        map): last-seen times, the plan's seen cells and the cells seen since the start."""
        with self._lock:
            self._stamp_visible()
            in_plan = np.zeros(self.grid.rows * self.grid.cols, dtype=np.bool_)
            in_plan[self._plan_cells] = True
            return CellTimes(
                grid=self.grid,
                now_s=self._clock.now_s(),
                deadline_s=self.deadline_s,
                last_seen_s=self._cell_last.copy(),
                in_plan=in_plan,
                ever_seen=self._cell_ever.copy(),
            )

    def _alert(self, index: int, active: bool, now: float, message: str) -> Alert:
        return Alert(
            robot_id=self.robot_id,
            alert_id=f"{ALERT_KIND}/{self.plan_id}/{index}",
            kind=ALERT_KIND,
            active=active,
            stamp_s=max(0.0, now),
            message=message[:2048],
            waypoint_index=index,
        )

    def check(self) -> list[Alert]:
        """Overdue alerts raised or cleared since the last call (raised first by index)."""
        with self._lock:
            now = self._clock.now_s()
            alerts, self._pending_alerts = self._pending_alerts, []
            if self.deadline_s <= 0:
                return alerts
            idleness = now - self._wp_last
            for index in range(len(idleness)):
                late = bool(idleness[index] > self.deadline_s)
                if late and index not in self._overdue:
                    self._overdue.add(index)
                    alerts.append(
                        self._alert(
                            index,
                            True,
                            now,
                            f"waypoint {index} not seen for {idleness[index]:.1f} s "
                            f"(deadline {self.deadline_s:.1f} s)",
                        )
                    )
                elif not late and index in self._overdue:
                    self._overdue.discard(index)
                    alerts.append(self._alert(index, False, now, f"waypoint {index} seen again"))
            return alerts

    @property
    def active_alerts(self) -> list[str]:
        with self._lock:
            return [f"{ALERT_KIND}/{self.plan_id}/{i}" for i in sorted(self._overdue)]

    # --- plan swap ----------------------------------------------------------------------
    def swap_plan(self, plan: PatrolPlan, plan_id: str, grid: OccupancyGrid | None = None) -> None:
        """Monitor a new plan; cell history is kept, waypoint history restarts from it.

        Active overdue alerts of the old plan are cleared (reported by the next ``check``).
        ``grid`` defaults to ``plan.grid``; if its geometry differs, the cell history is
        carried over by world position (cells new to the map start at now).
        """
        grid = plan.grid if grid is None else grid
        with self._lock:
            now = self._clock.now_s()
            for index in sorted(self._overdue):
                self._pending_alerts.append(
                    self._alert(index, False, now, f"waypoint {index}: plan replaced by {plan_id}")
                )
            self._overdue.clear()
            if not _same_geometry(grid, self.grid):
                self._remap_cells(grid, now)
            elif grid is not self.grid:
                self._set_grid(grid)
            self._install_plan(plan, plan_id, now, initial_last_seen=None)
            self._wp_last = np.minimum(self._footprint_last_seen(), now)

    def _remap_cells(self, grid: OccupancyGrid, now: float) -> None:
        self._stamp_visible()
        old = self.grid
        rows, cols = np.divmod(np.arange(grid.rows * grid.cols), grid.cols)
        xs, ys = grid.cells_to_world(rows, cols)
        new_last = np.full(grid.rows * grid.cols, now, dtype=np.float64)
        new_ever = np.zeros(grid.rows * grid.cols, dtype=np.bool_)
        fx, fy = _world_to_grid_vec(old, xs, ys)
        old_rows = np.floor(old.rows - fy).astype(np.int64)
        old_cols = np.floor(fx).astype(np.int64)
        inside = (old_rows >= 0) & (old_rows < old.rows) & (old_cols >= 0) & (old_cols < old.cols)
        flat = old_rows[inside] * old.cols + old_cols[inside]
        new_last[inside] = self._cell_last[flat]
        new_ever[inside] = self._cell_ever[flat]
        self._set_grid(grid)
        self._cell_last = new_last
        self._cell_ever = new_ever

    # --- persistence ----------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """JSON-serialisable last-seen state (for the daemon's persisted state)."""
        with self._lock:
            self._stamp_visible()
            grid = self.grid
            return {
                "version": SNAPSHOT_VERSION,
                "robot_id": self.robot_id,
                "plan_id": self.plan_id,
                "now_s": self._clock.now_s(),
                "start_s": self._start_s,
                "plan_start_s": self._plan_start_s,
                "grid": {
                    "rows": grid.rows,
                    "cols": grid.cols,
                    "resolution_m": grid.resolution_m,
                    "origin": list(grid.origin),
                    "sha256": grid.sha256,
                },
                "waypoint_last_seen_s": [float(v) for v in self._wp_last],
                "waypoint_integral_from_s": [float(v) for v in self._integral_from],
                "waypoint_integral_closed": [float(v) for v in self._integral_closed],
                "worst_closed_s": self._worst_closed,
                "visits": [int(v) for v in self.visits],
                **encode_cells(grid, self._cell_last, self._cell_ever, self._start_s),
                "overdue": sorted(self._overdue),
            }

    def restore(self, snapshot: dict[str, Any]) -> bool:
        """Resume from ``snapshot()``; ``True`` if applied, ``False`` if it does not fit.

        Cell history is restored when the map geometry matches (at the snapshot's block
        granularity: each seen cell gets the oldest time of its block, see
        ``daemon.revisit.snapshot``); waypoint history when the
        plan id and waypoint count match too (else it restarts from the cells). Times are
        kept on the clock's time line if the clock has not gone back (downtime counts as
        idleness); if it has (a restarted bridge clock), they are shifted so that the ages
        at snapshot time are kept.
        """
        try:
            with self._lock:
                return self._restore(snapshot)
        except (KeyError, TypeError, ValueError, zlib.error) as error:
            self.ignored["bad_snapshot"] += 1
            self.last_restore_error = f"revisit snapshot ignored: {error}"
            return False

    last_restore_error = ""

    def _restore(self, snapshot: dict[str, Any]) -> bool:
        if int(snapshot["version"]) != SNAPSHOT_VERSION:
            raise ValueError(f"unsupported snapshot version {snapshot['version']!r}")
        geometry = snapshot["grid"]
        grid = self.grid
        if (int(geometry["rows"]), int(geometry["cols"])) != grid.shape or not math.isclose(
            float(geometry["resolution_m"]), grid.resolution_m
        ):
            raise ValueError("snapshot is for a map of another size")
        now = self._clock.now_s()
        then = float(snapshot["now_s"])
        _check_times(snapshot, then)
        shift = 0.0 if now >= then else now - then
        start = float(snapshot["start_s"]) + shift
        cell_last, cell_ever = decode_cells(grid, snapshot, shift, start)
        self._cell_last = np.minimum(cell_last, now)
        self._cell_ever = cell_ever
        self._start_s = float(snapshot["start_s"]) + shift
        waypoints = len(self._wp_yaw)
        last = np.asarray(snapshot["waypoint_last_seen_s"], dtype=np.float64)
        if snapshot["plan_id"] == self.plan_id and last.size == waypoints:
            self._wp_last = np.minimum(last + shift, now)
            self._integral_from = np.minimum(
                np.asarray(snapshot["waypoint_integral_from_s"], dtype=np.float64) + shift, now
            )
            self._integral_closed = np.asarray(snapshot["waypoint_integral_closed"], np.float64)
            self._plan_start_s = min(float(snapshot["plan_start_s"]) + shift, now)
            self._worst_closed = float(snapshot["worst_closed_s"])
            self.visits = np.asarray(snapshot["visits"], dtype=np.int64)
            self._overdue = {int(i) for i in snapshot["overdue"] if 0 <= int(i) < waypoints}
        else:
            self._wp_last = np.minimum(self._footprint_last_seen(), now)
        return True


def _same_geometry(a: OccupancyGrid, b: OccupancyGrid) -> bool:
    return a.shape == b.shape and a.resolution_m == b.resolution_m and a.origin == b.origin


def _world_to_grid_vec(
    grid: OccupancyGrid, xs: FloatArray, ys: FloatArray
) -> tuple[FloatArray, FloatArray]:
    cos, sin = math.cos(grid.origin.yaw_rad), math.sin(grid.origin.yaw_rad)
    dx, dy = xs - grid.origin.x_m, ys - grid.origin.y_m
    return (cos * dx + sin * dy) / grid.resolution_m, (-sin * dx + cos * dy) / grid.resolution_m
