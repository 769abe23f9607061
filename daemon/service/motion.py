"""Plausibility of reported poses: the robot cannot teleport.

A pose is taken when it lies within ``max_jump_m`` plus ``max_speed_mps`` x the stamp gap of
the last taken pose (``max_speed_mps`` is well above the robot's planned speed: a real robot
drives faster than the plan assumes, and a localiser may correct itself by some decimetres).
Any other pose is refused (``implausible``) and never reaches the revisit monitor or the state
machine, so poses forged at each goal cannot fake arrivals or "seen" places.

A robot that really was moved (carried, relocalised, a simulator restarted elsewhere) sends a
new track: when ``confirm`` poses in a row are consistent with each other but not with the old
track, the new track is taken (``relocated``; the service raises ``implausible_motion``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from fare_patrol.daemon.protocol import Rejections, RobotPose
from fare_patrol.daemon.service.effects import Alerts, QuietingAlert

Verdict = Literal["taken", "implausible", "relocated"]


@dataclass(frozen=True, slots=True)
class _Fix:
    stamp_s: float
    x_m: float
    y_m: float


class MotionCheck:
    """Takes or refuses poses (see the module docstring); one caller at a time."""

    def __init__(self, max_speed_mps: float, *, max_jump_m: float = 1.0, confirm: int = 5) -> None:
        self.max_speed_mps = max_speed_mps
        self.max_jump_m = max_jump_m
        self.confirm = confirm
        self._last: _Fix | None = None
        self._candidate: _Fix | None = None
        self._candidate_count = 0
        self.refused = 0

    @classmethod
    def for_robot(cls, v_lin_mps: float) -> MotionCheck:
        """Limits for a robot planned at ``v_lin_mps``: 3 x that, and at least 1 m/s."""
        return cls(max(1.0, 3.0 * v_lin_mps))

    def _reachable(self, before: _Fix, after: _Fix) -> bool:
        gap_s = max(0.0, after.stamp_s - before.stamp_s)
        distance = math.hypot(after.x_m - before.x_m, after.y_m - before.y_m)
        return distance <= self.max_jump_m + self.max_speed_mps * gap_s

    def check(self, pose: RobotPose) -> Verdict:
        fix = _Fix(pose.stamp_s, pose.x_m, pose.y_m)
        if self._last is None or self._reachable(self._last, fix):
            self._last, self._candidate, self._candidate_count = fix, None, 0
            return "taken"
        if self._candidate is not None and self._reachable(self._candidate, fix):
            self._candidate_count += 1
        else:
            self._candidate_count = 1
        self._candidate = fix
        if self._candidate_count >= self.confirm:
            self._last, self._candidate, self._candidate_count = fix, None, 0
            return "relocated"
        self.refused += 1
        return "implausible"

    def describe(self, pose: RobotPose) -> str:
        """Why ``pose`` was refused (one line)."""
        last = self._last
        if last is None:
            return "no track yet"
        distance = math.hypot(pose.x_m - last.x_m, pose.y_m - last.y_m)
        gap_s = pose.stamp_s - last.stamp_s
        return (
            f"pose ({pose.x_m:.2f}, {pose.y_m:.2f}) is {distance:.2f} m from the robot's last "
            f"({last.x_m:.2f}, {last.y_m:.2f}) after {gap_s:.2f} s (limit "
            f"{self.max_jump_m:.1f} m + {self.max_speed_mps:.1f} m/s)"
        )


class PoseScreen:
    """The service's gate for bridge poses: refused ones are counted (``refused``, a rejection
    counter for the ``bad_input`` alert) and raise ``implausible_motion``, as does a robot
    that was moved; the alert clears after a quiet spell (``settle``)."""

    def __init__(self, alerts: Alerts, v_lin_mps: float) -> None:
        self.check = MotionCheck.for_robot(v_lin_mps)
        self.refused = Rejections("pose motion")
        self.alert = QuietingAlert(alerts, "implausible_motion")

    def admit(self, pose: RobotPose, wall_s: float) -> bool:
        """Whether ``pose`` may reach the monitor and the state machine."""
        verdict = self.check.check(pose)
        if verdict == "implausible":
            detail = self.check.describe(pose)
            self.refused.reject("implausible", detail)
            self.alert.occurred(f"refused a pose: {detail}", wall_s)
            return False
        if verdict == "relocated":
            where = f"({pose.x_m:.2f}, {pose.y_m:.2f})"
            self.alert.occurred(f"the robot was moved: new track at {where}", wall_s)
        return True

    def settle(self, wall_s: float) -> None:
        self.alert.settle(wall_s)
