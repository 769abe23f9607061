"""Unicycle kinematics with speed, turn-rate and acceleration limits, and a path follower.

Model: state ``(x, y, yaw, v, w)``; each step of ``dt`` first moves ``v`` and ``w`` toward the
commanded values by at most ``max_accel * dt`` / ``max_ang_accel * dt`` (and clamps them to
the speed limits), then integrates the pose exactly along the arc of constant ``(v, w)``.

Follower ("turn, drive, turn"), in the spirit of regulated pure pursuit:

1. The path (polyline from the robot to the goal) is cut into *runs* at every vertex where the
   heading changes by more than ``turn_in_place_rad``. Between runs the robot stops on the
   vertex and turns in place; at the start it turns in place if its heading error to the
   first segment is above that threshold.
2. Along a run it follows the polyline by pure pursuit (lookahead ``lookahead_m``, curvature
   ``2 sin(alpha) / L``) with the speed profile ``v = min(v_max, sqrt(2 a d_left), w_max / |k|)``,
   so it arrives at the run's end at rest (trapezoidal profile).
3. At the goal it turns in place to the goal yaw.

In-place turns use the same profile on the angle (``w = min(w_max, sqrt(2 alpha |err|))``).

``predicted_time_s`` is the analytic time of that behaviour: the sum of trapezoidal profiles
(``d / v_max + v_max / a``, or ``2 sqrt(d / a)`` when ``v_max`` is never reached) over runs and
in-place turns. Steering inside runs and the discrete step make the simulation a little
slower (tests hold it within 10 %).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from fare_patrol.planner.grid import wrap_angle

POSITION_EPS_M = 0.005
"""A run ends when less than this is left along it."""
ANGLE_EPS_RAD = 0.005
"""An in-place turn ends when the heading error is below this."""
_MIN_SPEED_FRACTION = 0.1
"""Crawl speed near the end of a profile (fraction of the limit): profiles end in finite steps."""


@dataclass(frozen=True, slots=True)
class Limits:
    """Kinematic limits and follower tuning (SI units)."""

    max_speed_mps: float = 0.5
    max_turn_rate_radps: float = 1.0
    max_accel_mps2: float = 0.5
    max_ang_accel_radps2: float = 2.0
    turn_in_place_rad: float = 0.5
    lookahead_m: float = 0.3

    def __post_init__(self) -> None:
        for name in (
            "max_speed_mps",
            "max_turn_rate_radps",
            "max_accel_mps2",
            "max_ang_accel_radps2",
            "turn_in_place_rad",
            "lookahead_m",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"Limits.{name} must be finite and > 0, got {value}")


@dataclass(frozen=True, slots=True)
class RobotState:
    x_m: float
    y_m: float
    yaw_rad: float
    v_mps: float = 0.0
    w_radps: float = 0.0


def _toward(current: float, target: float, max_delta: float) -> float:
    return current + max(-max_delta, min(max_delta, target - current))


def step_unicycle(
    state: RobotState, v_cmd_mps: float, w_cmd_radps: float, dt_s: float, limits: Limits
) -> RobotState:
    """Advance ``state`` by ``dt_s`` under commands, with acceleration and speed limits."""
    v_target = max(-limits.max_speed_mps, min(limits.max_speed_mps, v_cmd_mps))
    w_target = max(-limits.max_turn_rate_radps, min(limits.max_turn_rate_radps, w_cmd_radps))
    v = _toward(state.v_mps, v_target, limits.max_accel_mps2 * dt_s)
    w = _toward(state.w_radps, w_target, limits.max_ang_accel_radps2 * dt_s)
    yaw0 = state.yaw_rad
    if abs(w) < 1e-9:
        x = state.x_m + v * dt_s * math.cos(yaw0)
        y = state.y_m + v * dt_s * math.sin(yaw0)
    else:  # exact integration along the arc of radius v / w
        yaw1 = yaw0 + w * dt_s
        x = state.x_m + v / w * (math.sin(yaw1) - math.sin(yaw0))
        y = state.y_m - v / w * (math.cos(yaw1) - math.cos(yaw0))
    return RobotState(x, y, wrap_angle(yaw0 + w * dt_s), v, w)


# --- analytic timing ----------------------------------------------------------------------
def trapezoid_time_s(distance: float, max_rate: float, max_accel: float) -> float:
    """Time to cover ``distance`` from rest to rest under a rate and an acceleration limit."""
    distance = abs(distance)
    if distance == 0.0:
        return 0.0
    if distance >= max_rate * max_rate / max_accel:
        return distance / max_rate + max_rate / max_accel
    return 2.0 * math.sqrt(distance / max_accel)


def _clean(points: Sequence[tuple[float, float]]) -> NDArray[np.float64]:
    """Points as an (N, 2) array without consecutive duplicates (closer than 1 mm)."""
    array = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if array.shape[0] == 0:
        raise ValueError("a path needs at least one point")
    keep = [0]
    for index in range(1, array.shape[0]):
        if float(np.hypot(*(array[index] - array[keep[-1]]))) > 1e-3:
            keep.append(index)
    return array[keep]


@dataclass(frozen=True, slots=True)
class Phase:
    """One step of a route: ``turn`` to ``heading_rad``, or ``drive`` along ``points``."""

    kind: Literal["turn", "drive"]
    heading_rad: float = 0.0
    points: NDArray[np.float64] | None = None
    length_m: float = 0.0


def plan_phases(
    points: Sequence[tuple[float, float]], start_yaw_rad: float, goal_yaw_rad: float, limits: Limits
) -> list[Phase]:
    """The turn/drive phases the follower carries out for a path from the robot to a goal."""
    path = _clean(points)
    phases: list[Phase] = []
    if path.shape[0] >= 2:
        deltas = np.diff(path, axis=0)
        headings = np.arctan2(deltas[:, 1], deltas[:, 0])
        lengths = np.hypot(deltas[:, 0], deltas[:, 1])
        if abs(wrap_angle(float(headings[0]) - start_yaw_rad)) > limits.turn_in_place_rad:
            phases.append(Phase("turn", heading_rad=float(headings[0])))
        run_start = 0
        for index in range(1, len(headings) + 1):
            is_end = index == len(headings)
            if is_end or (
                abs(wrap_angle(float(headings[index] - headings[index - 1])))
                > limits.turn_in_place_rad
            ):
                run_points = path[run_start : index + 1]
                phases.append(
                    Phase(
                        "drive",
                        points=run_points,
                        length_m=float(lengths[run_start:index].sum()),
                    )
                )
                if not is_end:
                    phases.append(Phase("turn", heading_rad=float(headings[index])))
                run_start = index
    phases.append(Phase("turn", heading_rad=goal_yaw_rad))
    return phases


def predicted_time_s(
    points: Sequence[tuple[float, float]], start_yaw_rad: float, goal_yaw_rad: float, limits: Limits
) -> float:
    """Analytic time the follower needs for ``points`` (robot position first, goal last)."""
    total = 0.0
    heading = start_yaw_rad
    for phase in plan_phases(points, start_yaw_rad, goal_yaw_rad, limits):
        if phase.kind == "turn":
            angle = wrap_angle(phase.heading_rad - heading)
            if abs(angle) > ANGLE_EPS_RAD:  # the turn stops ANGLE_EPS_RAD short at most
                total += trapezoid_time_s(
                    abs(angle) - ANGLE_EPS_RAD,
                    limits.max_turn_rate_radps,
                    limits.max_ang_accel_radps2,
                )
            heading = phase.heading_rad
        else:
            assert phase.points is not None
            total += trapezoid_time_s(phase.length_m, limits.max_speed_mps, limits.max_accel_mps2)
            last = phase.points[-1] - phase.points[-2]
            heading = math.atan2(float(last[1]), float(last[0]))
    return total


# --- the follower -------------------------------------------------------------------------
class _Polyline:
    """Arc-length parametrisation of a run, with monotone projection of the robot on it.

    Plain floats rather than numpy: runs have a handful of vertices and this is called every
    step, where numpy's per-call overhead would dominate.
    """

    def __init__(self, points: NDArray[np.float64]) -> None:
        self.xs = [float(x) for x in points[:, 0]]
        self.ys = [float(y) for y in points[:, 1]]
        self.lengths = [
            math.hypot(self.xs[k + 1] - self.xs[k], self.ys[k + 1] - self.ys[k])
            for k in range(len(self.xs) - 1)
        ]
        self.cumulative = [0.0]
        for length in self.lengths:
            self.cumulative.append(self.cumulative[-1] + length)
        self.length_m = self.cumulative[-1]
        self.progress_m = 0.0
        self._segment = 0  # the segment holding progress_m

    def point_at(self, s_m: float) -> tuple[float, float]:
        s_m = min(max(s_m, 0.0), self.length_m)
        index = min(bisect.bisect_right(self.cumulative, s_m) - 1, len(self.lengths) - 1)
        fraction = (s_m - self.cumulative[index]) / max(self.lengths[index], 1e-12)
        x = self.xs[index] + fraction * (self.xs[index + 1] - self.xs[index])
        y = self.ys[index] + fraction * (self.ys[index + 1] - self.ys[index])
        return x, y

    def project(self, x_m: float, y_m: float) -> float:
        """Arc length of the closest point ahead of the last progress (never goes back)."""
        best_s, best_d2, best_index = self.progress_m, math.inf, self._segment
        for index in range(self._segment, len(self.lengths)):
            if self.cumulative[index] > self.progress_m + 2.0:
                break  # far enough ahead: the robot cannot be there
            ax, ay = self.xs[index], self.ys[index]
            abx, aby = self.xs[index + 1] - ax, self.ys[index + 1] - ay
            t = ((x_m - ax) * abx + (y_m - ay) * aby) / max(abx * abx + aby * aby, 1e-12)
            t = min(max(t, 0.0), 1.0)
            s = self.cumulative[index] + t * self.lengths[index]
            if s < self.progress_m:
                s, t = (
                    self.progress_m,
                    (self.progress_m - self.cumulative[index]) / max(self.lengths[index], 1e-12),
                )
            dx, dy = x_m - (ax + t * abx), y_m - (ay + t * aby)
            d2 = dx * dx + dy * dy
            if d2 < best_d2 - 1e-15:
                best_s, best_d2, best_index = s, d2, index
        self.progress_m = max(self.progress_m, best_s)
        self._segment = best_index
        return self.progress_m


class PathFollower:
    """Turns the phases of one goal into ``(v, w)`` commands; ``done`` after the final turn.

    Deterministic: the same path, limits and ``dt`` give the same commands.
    """

    def __init__(
        self,
        points: Sequence[tuple[float, float]],
        start_yaw_rad: float,
        goal_yaw_rad: float,
        limits: Limits,
    ) -> None:
        self.limits = limits
        self.phases = plan_phases(points, start_yaw_rad, goal_yaw_rad, limits)
        self.index = 0
        self._run: _Polyline | None = None
        self.done = False

    @property
    def phase(self) -> Phase | None:
        return self.phases[self.index] if self.index < len(self.phases) else None

    def command(self, state: RobotState, dt_s: float) -> tuple[float, float]:
        """The ``(v_mps, w_radps)`` command for ``state``; advances phases as they complete."""
        for _ in range(len(self.phases) + 1):  # bounded: each pass either commands or advances
            phase = self.phase
            if phase is None:
                self.done = True
                return 0.0, 0.0
            if phase.kind == "turn":
                command = self._turn(state, phase.heading_rad)
            else:
                command = self._drive(state, phase)
            if command is not None:
                return command
            self.index += 1
            self._run = None
        self.done = True
        return 0.0, 0.0

    def _turn(self, state: RobotState, heading_rad: float) -> tuple[float, float] | None:
        error = wrap_angle(heading_rad - state.yaw_rad)
        if abs(error) < ANGLE_EPS_RAD and abs(state.v_mps) < 1e-3:
            return None
        limits = self.limits
        rate = min(
            limits.max_turn_rate_radps, math.sqrt(2.0 * limits.max_ang_accel_radps2 * abs(error))
        )
        rate = max(rate, _MIN_SPEED_FRACTION * limits.max_turn_rate_radps)
        if abs(error) < ANGLE_EPS_RAD:
            rate = 0.0  # aligned; only waiting for v to reach 0
        return 0.0, math.copysign(rate, error)

    def _drive(self, state: RobotState, phase: Phase) -> tuple[float, float] | None:
        assert phase.points is not None
        if self._run is None:
            self._run = _Polyline(phase.points)
        run = self._run
        limits = self.limits
        s_m = run.project(state.x_m, state.y_m)
        left_m = run.length_m - s_m
        if left_m < POSITION_EPS_M:
            return None
        target = run.point_at(s_m + limits.lookahead_m)
        dx, dy = target[0] - state.x_m, target[1] - state.y_m
        distance = math.hypot(dx, dy)
        alpha = wrap_angle(math.atan2(dy, dx) - state.yaw_rad)
        if abs(alpha) > limits.turn_in_place_rad and distance > POSITION_EPS_M:
            # pushed off course (e.g. started misaligned within the threshold): re-aim in place
            rate = min(
                limits.max_turn_rate_radps,
                math.sqrt(2.0 * limits.max_ang_accel_radps2 * abs(alpha)),
            )
            return 0.0, math.copysign(rate, alpha)
        speed = min(limits.max_speed_mps, math.sqrt(2.0 * limits.max_accel_mps2 * left_m))
        speed = max(speed, _MIN_SPEED_FRACTION * limits.max_speed_mps)
        curvature = 2.0 * math.sin(alpha) / max(distance, POSITION_EPS_M)
        if distance < 2 * POSITION_EPS_M:
            curvature = 0.0
        if abs(curvature) > 1e-9:
            speed = min(speed, limits.max_turn_rate_radps / abs(curvature))
        return speed, speed * curvature


def drive_to_completion(
    state: RobotState, follower: PathFollower, dt_s: float, max_steps: int = 1_000_000
) -> tuple[RobotState, float]:
    """Run ``follower`` from ``state`` with no map (tests, benchmarks): final state, time [s]."""
    for step in range(max_steps):
        v_cmd, w_cmd = follower.command(state, dt_s)
        if follower.done:
            return replace(state, v_mps=0.0, w_radps=0.0), step * dt_s
        state = step_unicycle(state, v_cmd, w_cmd, dt_s, follower.limits)
    raise RuntimeError(f"follower did not finish within {max_steps} steps")
