"""What AMCL and odometry would publish for a robot whose true map pose is known.

* ``Odometry``: the odom frame drifts away from the map frame as the robot travels
  (``drift_m_per_m`` of translation along the robot's heading and ``drift_rad_per_m`` of
  rotation per metre driven), so ``odom -> base_link`` alone is not the map pose; composing
  ``map -> odom`` (AMCL's correction) with it is, exactly.
* ``AmclGate``: AMCL updates (and publishes ``/amcl_pose``) only after the robot moved
  ``update_min_d_m`` or turned ``update_min_a_rad`` since its last update (AMCL's
  ``update_min_d`` 0.25 m and ``update_min_a`` 0.2 rad by default), or when asked.

* ``remaining_path_m``: what Nav2's feedback calls ``distance_remaining``: the length of the
  planned path from the robot's closest point on it to the goal.

Pure values over poses; no clock, no bus.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

from fare_patrol.daemon.protocol.ros2 import Pose3
from fare_patrol.planner.grid import wrap_angle


class Odometry:
    """Accumulates drift from the true path; gives ``map -> odom`` and ``odom -> base_link``."""

    def __init__(self, drift_m_per_m: float = 0.0, drift_rad_per_m: float = 0.0) -> None:
        self.drift_m_per_m = drift_m_per_m
        self.drift_rad_per_m = drift_rad_per_m
        self.map_to_odom = Pose3()
        self.travelled_m = 0.0
        self._last: tuple[float, float] | None = None

    def update(self, x_m: float, y_m: float, yaw_rad: float) -> None:
        """The robot is now at ``(x, y, yaw)`` in the map: grow the drift by the distance."""
        if self._last is None:
            self._last = (x_m, y_m)
            return
        step_m = math.hypot(x_m - self._last[0], y_m - self._last[1])
        self._last = (x_m, y_m)
        if step_m == 0.0:
            return
        self.travelled_m += step_m
        shift = self.drift_m_per_m * step_m
        drift = Pose3.planar(
            shift * math.cos(yaw_rad), shift * math.sin(yaw_rad), self.drift_rad_per_m * step_m
        )
        self.map_to_odom = drift.compose(self.map_to_odom)

    def odom_to_base(self, map_to_base: Pose3) -> Pose3:
        """``odom -> base_link`` such that ``map_to_odom * odom_to_base == map_to_base``."""
        return self.map_to_odom.inverse().compose(map_to_base)


@dataclass(slots=True)
class AmclGate:
    """Decides when AMCL publishes a new pose estimate."""

    update_min_d_m: float = 0.25
    update_min_a_rad: float = 0.2
    _last: tuple[float, float, float] | None = None
    updates: int = 0

    def due(self, x_m: float, y_m: float, yaw_rad: float, *, forced: bool = False) -> bool:
        """``True`` (and the update is counted) when an update happens at this pose."""
        last = self._last
        moved = (
            last is None
            or forced
            or math.hypot(x_m - last[0], y_m - last[1]) >= self.update_min_d_m
            or abs(wrap_angle(yaw_rad - last[2])) >= self.update_min_a_rad
        )
        if moved:
            self._last = (x_m, y_m, yaw_rad)
            self.updates += 1
        return moved


def remaining_path_m(x_m: float, y_m: float, path: Sequence[tuple[float, float]]) -> float:
    """Path length from the point of ``path`` closest to ``(x_m, y_m)`` to its end [m]."""
    if len(path) < 2:
        return math.dist((x_m, y_m), path[0]) if path else 0.0
    best_index, best_d2, best_point = 0, math.inf, path[0]
    for index, ((ax, ay), (bx, by)) in enumerate(itertools.pairwise(path)):
        abx, aby = bx - ax, by - ay
        t = ((x_m - ax) * abx + (y_m - ay) * aby) / max(abx * abx + aby * aby, 1e-12)
        t = min(max(t, 0.0), 1.0)
        px, py = ax + t * abx, ay + t * aby
        d2 = (x_m - px) ** 2 + (y_m - py) ** 2
        if d2 < best_d2:
            best_index, best_d2, best_point = index, d2, (px, py)
    ahead = [best_point, *path[best_index + 1 :]]
    return float(sum(math.dist(a, b) for a, b in itertools.pairwise(ahead)))
