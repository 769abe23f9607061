"""The simulated robot on an occupancy map: goals, paths, fixed-step motion, wall safety.

``World`` advances in fixed steps of ``dt_s`` sim time (``step()``); it never reads a clock.
Goal lifecycle (``GoalStatus.state``): ``accepted`` when a goal arrives, then ``active`` once a
path exists, then exactly one of ``reached`` / ``failed`` (with a reason) / ``canceled``. A new
goal preempts the current one (the old one is ``canceled`` with reason ``preempted by <id>``).

Paths: 8-connected shortest path on the inflated map (``planner.paths.shortest_path`` on
``FreeSpace.traversable``), shortcut by line of sight (``smooth_path``); the first point is the
robot's exact position and the last the goal's. The follower is ``sim.kinematics.PathFollower``.

Safety: before a step is applied, every point along the move (sampled at a quarter cell) is
checked; if it would enter an occupied cell or leave the map the robot stops where it is and
the goal fails (``collision avoided ...``). The robot centre therefore never enters an occupied
cell, whatever the follower does.

The ``active`` status carries ``path <L> m, predicted <T> s`` as its reason (the analytic
time of ``sim.kinematics.predicted_time_s``). Failure reasons start with one of these stable
prefixes (the daemon may match them): ``goal outside the map``, ``goal inside an obstacle``,
``goal in unknown space``, ``goal too close to an obstacle``, ``unreachable``, ``blocked``,
``collision avoided``, ``timeout``, ``robot not on navigable space``, ``stopped short``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from fare_patrol.daemon.protocol import GoalStatus
from fare_patrol.planner.grid import FREE, OCCUPIED, UNKNOWN, Cell, OccupancyGrid, Point, wrap_angle
from fare_patrol.planner.paths import shortest_path, smooth_path
from fare_patrol.sim.kinematics import (
    Limits,
    PathFollower,
    RobotState,
    predicted_time_s,
    step_unicycle,
)

SNAP_RADIUS_CELLS = 6
"""How far the robot's own cell may be from navigable space and still plan (pure pursuit can
shave corners a little; a robot pushed farther than this is stuck)."""


MAX_FINISHED = 256
"""How many finished goals' final statuses ``World`` remembers for duplicate goals."""

MAX_PREDICTIONS = 1000
"""How many goals' predicted times ``World.predictions`` keeps (oldest dropped first)."""


@dataclass(frozen=True, slots=True)
class GoalRequest:
    goal_id: str
    x_m: float
    y_m: float
    yaw_rad: float
    xy_tolerance_m: float = 0.10
    yaw_tolerance_rad: float = 0.10


@dataclass
class ActiveGoal:
    request: GoalRequest
    follower: PathFollower
    path_m: list[tuple[float, float]]
    started_s: float
    predicted_s: float
    deadline_s: float


BlockedCheck = Callable[[float, float], str | None]
"""``check(x_m, y_m)`` -> a reason when a goal there is blocked (fault injection), else None."""


class World:
    """One robot on one map, stepped at ``dt_s``; every method returns the status transitions."""

    def __init__(
        self,
        grid: OccupancyGrid,
        traversable: NDArray[np.bool_],
        start: RobotState,
        limits: Limits | None = None,
        dt_s: float = 0.02,
        blocked: BlockedCheck | None = None,
        timeout_factor: float = 3.0,
        timeout_margin_s: float = 30.0,
    ) -> None:
        if not dt_s > 0.0:
            raise ValueError(f"dt_s must be > 0, got {dt_s}")
        self.grid = grid
        self.traversable = np.asarray(traversable, dtype=bool)
        self.limits = limits or Limits()
        self.dt_s = dt_s
        self.state = start
        self.time_s = 0.0
        self.steps = 0
        self.goal: ActiveGoal | None = None
        self._pending: GoalRequest | None = None
        self.blocked = blocked
        self.stall_until_s = -1.0
        self.timeout_factor = timeout_factor
        self.timeout_margin_s = timeout_margin_s
        self.goals_received = 0
        self.duplicates_received = 0
        self.collisions_avoided = 0
        self._active_status: GoalStatus | None = None
        self._finished: dict[str, GoalStatus] = {}
        """goal_id -> final status of the latest finished goals (oldest dropped first)."""
        self.predictions: dict[str, float] = {}
        """goal_id -> the kinematics' predicted drive time [s] when it became active."""

    # --- queries ------------------------------------------------------------------------
    def cell_state(self, x_m: float, y_m: float) -> int | None:
        """FREE / OCCUPIED / UNKNOWN of the cell at a point, ``None`` outside the map."""
        cell = self.grid.world_to_cell(Point(x_m, y_m))
        if not self.grid.in_bounds(cell):
            return None
        return int(self.grid.occupancy[cell.row, cell.col])

    @property
    def stalled(self) -> bool:
        return self.time_s < self.stall_until_s

    def stall(self, duration_s: float) -> None:
        """Hold the robot still for ``duration_s`` of sim time from now (goals stay active)."""
        self.stall_until_s = max(self.stall_until_s, self.time_s + duration_s)
        if self.goal is not None:
            self.goal.deadline_s += duration_s

    def _status(self, goal_id: str, state: str, reason: str = "") -> GoalStatus:
        return GoalStatus(
            goal_id=goal_id,
            state=state,  # type: ignore[arg-type]
            reason=reason[:512],
            stamp_s=self.time_s,
        )

    # --- goals --------------------------------------------------------------------------
    def submit(self, request: GoalRequest) -> list[GoalStatus]:
        """``accept`` then ``activate``: the whole lifecycle start of a goal in one call."""
        return self.accept(request) + self.activate()

    def accept(self, request: GoalRequest) -> list[GoalStatus]:
        """Take a goal: the current one is ``canceled`` (preempted), the new one ``accepted``.

        ``activate()`` must follow (the bridge publishes ``accepted`` in between, so the
        daemon hears about the goal before path planning runs).

        A goal whose ``goal_id`` is the one waiting, the one being driven or one that
        finished recently (a re-send: delivery is at-least-once) changes nothing: its current
        state is announced again (``accepted``, ``active`` or its final status, restamped).
        """
        again = self._duplicate(request.goal_id)
        if again is not None:
            self.duplicates_received += 1
            return again
        events: list[GoalStatus] = []
        for previous in (self._pending, self.goal.request if self.goal else None):
            if previous is not None:
                events.append(
                    self._status(previous.goal_id, "canceled", f"preempted by {request.goal_id}")
                )
        self.goal = None
        self.goals_received += 1
        self._pending = request
        events.append(self._status(request.goal_id, "accepted"))
        return self._remember(events)

    def activate(self) -> list[GoalStatus]:
        """Plan the accepted goal: ``active``, or ``failed`` with a reason."""
        request, self._pending = self._pending, None
        if request is None:
            return []
        failure = self._check_goal(request)
        if failure is None:
            planned = self._plan(request)
            if isinstance(planned, str):
                failure = planned
            else:
                self.goal = planned
        if failure is not None:
            return self._remember([self._status(request.goal_id, "failed", failure)])
        assert self.goal is not None
        self.predictions[request.goal_id] = self.goal.predicted_s
        while len(self.predictions) > MAX_PREDICTIONS:  # bounded on a days-long run
            del self.predictions[next(iter(self.predictions))]
        length_m = sum(
            math.dist(a, b) for a, b in zip(self.goal.path_m, self.goal.path_m[1:], strict=False)
        )
        return self._remember(
            [
                self._status(
                    request.goal_id,
                    "active",
                    f"path {length_m:.2f} m, predicted {self.goal.predicted_s:.2f} s",
                )
            ]
        )

    def _duplicate(self, goal_id: str) -> list[GoalStatus] | None:
        """The state of a goal id the world already has, announced again; None if new."""
        if self._pending is not None and self._pending.goal_id == goal_id:
            return [self._status(goal_id, "accepted")]
        if self.goal is not None and self.goal.request.goal_id == goal_id:
            active = self._active_status
            return [self._status(goal_id, "active", active.reason if active else "")]
        final = self._finished.get(goal_id)
        if final is not None:
            return [self._status(goal_id, final.state, final.reason)]
        return None

    def _remember(self, events: list[GoalStatus]) -> list[GoalStatus]:
        """Keep final statuses (for duplicates) and the active one; returns ``events``."""
        for event in events:
            if event.state == "active":
                self._active_status = event
            elif event.state in ("reached", "failed", "canceled"):
                self._finished.pop(event.goal_id, None)
                self._finished[event.goal_id] = event
                while len(self._finished) > MAX_FINISHED:
                    del self._finished[next(iter(self._finished))]
        return events

    @property
    def has_pending(self) -> bool:
        """An ``accept``ed goal waits for ``activate``."""
        return self._pending is not None

    def cancel(self, goal_id: str | None, reason: str = "") -> list[GoalStatus]:
        """Cancel the current goal if ``goal_id`` is it (or ``None``); the robot stops."""
        if self.goal is None or (goal_id is not None and goal_id != self.goal.request.goal_id):
            return []
        canceled = self.goal.request.goal_id
        self.goal = None
        return self._remember([self._status(canceled, "canceled", reason or "canceled")])

    def drop_goal(self) -> None:
        """Forget the current goal without a status (the bridge died)."""
        self.goal = None

    def _check_goal(self, request: GoalRequest) -> str | None:
        state = self.cell_state(request.x_m, request.y_m)
        where = f"({request.x_m:.2f}, {request.y_m:.2f})"
        if state is None:
            return f"goal outside the map: {where}"
        if state == OCCUPIED:
            return f"goal inside an obstacle: {where}"
        if state == UNKNOWN:
            return f"goal in unknown space: {where}"
        if self.blocked is not None:
            reason = self.blocked(request.x_m, request.y_m)
            if reason:
                return f"blocked: {reason}"
        return None

    def _nearest_traversable(self, cell: Cell, radius_cells: int) -> Cell | None:
        if self.grid.in_bounds(cell) and self.traversable[cell.row, cell.col]:
            return cell
        r0, r1 = max(cell.row - radius_cells, 0), min(cell.row + radius_cells + 1, self.grid.rows)
        c0, c1 = max(cell.col - radius_cells, 0), min(cell.col + radius_cells + 1, self.grid.cols)
        if r0 >= r1 or c0 >= c1:
            return None
        window = self.traversable[r0:r1, c0:c1]
        rows, cols = np.nonzero(window)
        if rows.size == 0:
            return None
        d2 = (rows + r0 - cell.row) ** 2 + (cols + c0 - cell.col) ** 2
        best = int(np.argmin(d2))
        if d2[best] > radius_cells * radius_cells:
            return None
        return Cell(int(rows[best] + r0), int(cols[best] + c0))

    def _plan(self, request: GoalRequest) -> ActiveGoal | str:
        grid = self.grid
        start_cell = self._nearest_traversable(
            grid.world_to_cell(Point(self.state.x_m, self.state.y_m)), SNAP_RADIUS_CELLS
        )
        if start_cell is None:
            return "robot not on navigable space"
        goal_cell_raw = grid.world_to_cell(Point(request.x_m, request.y_m))
        snap_cells = max(1, int(request.xy_tolerance_m / grid.resolution_m))
        goal_cell = self._nearest_traversable(goal_cell_raw, snap_cells)
        if goal_cell is None:
            return (
                f"goal too close to an obstacle: ({request.x_m:.2f}, {request.y_m:.2f}) is within "
                "the robot radius of an obstacle or unknown space"
            )
        cells = shortest_path(self.traversable, start_cell, goal_cell)
        if cells is None:
            return f"unreachable: no path from the robot to ({request.x_m:.2f}, {request.y_m:.2f})"
        cells = smooth_path(self.traversable, cells)
        points = [tuple(grid.cell_to_world(cell)) for cell in cells]
        goal_point = (
            (request.x_m, request.y_m)
            if goal_cell == goal_cell_raw
            else tuple(grid.cell_to_world(goal_cell))
        )
        robot_cell = grid.world_to_cell(Point(self.state.x_m, self.state.y_m))
        path: list[tuple[float, float]] = [(self.state.x_m, self.state.y_m)]
        if start_cell != robot_cell:  # snapped: go back to navigable space first
            path.append((float(points[0][0]), float(points[0][1])))
        path.extend((float(x), float(y)) for x, y in points[1:-1])
        path.append((float(goal_point[0]), float(goal_point[1])))
        follower = PathFollower(path, self.state.yaw_rad, request.yaw_rad, self.limits)
        predicted = predicted_time_s(path, self.state.yaw_rad, request.yaw_rad, self.limits)
        return ActiveGoal(
            request=request,
            follower=follower,
            path_m=path,
            started_s=self.time_s,
            predicted_s=predicted,
            deadline_s=self.time_s + predicted * self.timeout_factor + self.timeout_margin_s,
        )

    # --- stepping -----------------------------------------------------------------------
    def _move_is_safe(self, old: RobotState, new: RobotState) -> bool:
        distance = math.hypot(new.x_m - old.x_m, new.y_m - old.y_m)
        samples = max(1, math.ceil(distance / (0.25 * self.grid.resolution_m)))
        for index in range(1, samples + 1):
            fraction = index / samples
            state = self.cell_state(
                old.x_m + fraction * (new.x_m - old.x_m), old.y_m + fraction * (new.y_m - old.y_m)
            )
            if state is None or state == OCCUPIED:
                return False
        return True

    def step(self) -> list[GoalStatus]:
        """Advance one ``dt_s``: follow the active goal (unless stalled), check walls, report."""
        events: list[GoalStatus] = []
        v_cmd = w_cmd = 0.0
        goal = self.goal
        if goal is not None and not self.stalled:
            v_cmd, w_cmd = goal.follower.command(self.state, self.dt_s)
            if goal.follower.done:
                events.extend(self._finish(goal))
                goal = None
        if self.goal is None and self.state.v_mps == 0.0 and self.state.w_radps == 0.0:
            new_state = self.state  # at rest with nothing to do: nothing moves
        elif self.stalled:
            new_state = replace(self.state, v_mps=0.0, w_radps=0.0)
        else:
            new_state = step_unicycle(self.state, v_cmd, w_cmd, self.dt_s, self.limits)
        if new_state is self.state or self._move_is_safe(self.state, new_state):
            self.state = new_state
        else:
            self.collisions_avoided += 1
            self.state = replace(self.state, v_mps=0.0, w_radps=0.0)
            if self.goal is not None:
                failed = self.goal.request.goal_id
                self.goal = None
                events.append(
                    self._status(
                        failed,
                        "failed",
                        f"collision avoided: the next step from ({self.state.x_m:.2f}, "
                        f"{self.state.y_m:.2f}) enters an occupied cell",
                    )
                )
        self.steps += 1
        self.time_s = self.steps * self.dt_s
        if self.goal is not None and self.time_s > self.goal.deadline_s:
            timed_out = self.goal
            self.goal = None
            events.append(
                self._status(
                    timed_out.request.goal_id,
                    "failed",
                    f"timeout: not reached after {self.time_s - timed_out.started_s:.1f} s "
                    f"(predicted {timed_out.predicted_s:.1f} s)",
                )
            )
        return self._remember(events)

    def _finish(self, goal: ActiveGoal) -> list[GoalStatus]:
        self.goal = None
        request = goal.request
        distance = math.hypot(self.state.x_m - request.x_m, self.state.y_m - request.y_m)
        yaw_error = abs(wrap_angle(self.state.yaw_rad - request.yaw_rad))
        if distance <= max(request.xy_tolerance_m, self.grid.resolution_m) and (
            yaw_error <= max(request.yaw_tolerance_rad, 0.01)
        ):
            return [self._status(request.goal_id, "reached")]
        return [
            self._status(
                request.goal_id,
                "failed",
                f"stopped short: {distance:.2f} m and {yaw_error:.2f} rad from the goal",
            )
        ]


def is_free_cell(grid: OccupancyGrid, x_m: float, y_m: float) -> bool:
    """True if the point lies in a FREE cell (tests check every reported pose with this)."""
    cell = grid.world_to_cell(Point(x_m, y_m))
    return grid.in_bounds(cell) and int(grid.occupancy[cell.row, cell.col]) == FREE
