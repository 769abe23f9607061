"""Where the ``nav2`` bridge's robot pose comes from, and how often it is reported.

* ``TfBuffer``: the robot's map pose from ``/tf``, composed as tf2 does: ``map -> odom`` (the
  localiser's correction, e.g. AMCL) times ``odom -> base_link`` (odometry). The last few
  samples of each transform are kept; the composition is taken at the newest
  ``odom -> base_link`` stamp with the ``map -> odom`` sample nearest to it, and refused
  (``stale``) when that sample is more than ``stale_s`` away: a localiser that stopped
  publishing must not silently freeze the correction. ``/tf_static`` is not read.
* ``PoseTracker``: the latest estimate from any source (feedback ``current_pose`` while
  navigating, ``/amcl_pose``, the composed ``/tf``) and when to report it. Estimates are
  reported at most ``rate_hz`` (bridge time), AMCL updates always (they are sparse and
  authoritative). Because ``/amcl_pose`` is published only when AMCL updates (after
  ``update_min_d`` / ``update_min_a`` of motion) and feedback only while a goal runs, a
  tracker that ``holds`` reports its latest estimate again every ``hold_s`` while nothing
  new comes (the bridge does so only while the action server is present): a robot standing
  still is still there, and the daemon's bridge-loss rule (no pose for
  ``bridge.lost_after_s``) stays true to the server's presence.

Both are thread-safe and never read a clock: times are arguments.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass
from typing import Literal

from fare_patrol.daemon.protocol.ros2 import Pose3, TransformStamped

Source = Literal["feedback", "amcl", "tf"]
DEPTH = 8
"""Samples kept per transform."""


def frame(name: str) -> str:
    """A tf2 frame id without a leading ``/`` (ROS 1 style names still occur)."""
    return name.lstrip("/")


@dataclass(frozen=True, slots=True)
class Estimate:
    """A robot pose in the map frame and where it came from."""

    x_m: float
    y_m: float
    yaw_rad: float
    source: Source


class TfBuffer:
    """``map -> odom -> base_link`` from ``/tf`` samples (see the module docstring)."""

    def __init__(self, map_frame: str, odom_frame: str, base_frame: str, stale_s: float) -> None:
        self.map_frame = frame(map_frame)
        self.odom_frame = frame(odom_frame)
        self.base_frame = frame(base_frame)
        self.stale_s = stale_s
        self._lock = threading.Lock()
        self._map_odom: deque[tuple[float, Pose3]] = deque(maxlen=DEPTH)
        self._odom_base: deque[tuple[float, Pose3]] = deque(maxlen=DEPTH)
        self.stale = 0
        """Compositions refused because the two transforms are too far apart in time."""

    def add(self, transforms: tuple[TransformStamped, ...]) -> bool:
        """Keep the samples of our two transforms; ``True`` when ``odom -> base_link`` came
        (a new composition may be taken)."""
        fresh_base = False
        with self._lock:
            for item in transforms:
                pair = (frame(item.parent_frame), frame(item.child_frame))
                stamp_s = item.stamp.to_s()
                if pair == (self.map_frame, self.odom_frame):
                    self._map_odom.append((stamp_s, item.transform))
                elif pair == (self.odom_frame, self.base_frame):
                    self._odom_base.append((stamp_s, item.transform))
                    fresh_base = True
        return fresh_base

    def lookup(self) -> tuple[Pose3, float] | str:
        """The map pose of the base and its stamp [s], or why there is none."""
        with self._lock:
            if not self._odom_base:
                return f"no {self.odom_frame} -> {self.base_frame} yet"
            if not self._map_odom:
                return f"no {self.map_frame} -> {self.odom_frame} yet"
            stamp_s, odom_base = self._odom_base[-1]
            gap_s, map_odom = min(
                ((abs(stamp_s - at_s), pose) for at_s, pose in self._map_odom),
                key=lambda pair: pair[0],
            )
            if gap_s > self.stale_s:
                self.stale += 1
                return (
                    f"stale: {self.map_frame} -> {self.odom_frame} is {gap_s:.2f} s from "
                    f"{self.odom_frame} -> {self.base_frame} (limit {self.stale_s:g} s)"
                )
        return map_odom.compose(odom_base), stamp_s


class PoseTracker:
    """The latest estimate and when to report it (see the module docstring)."""

    def __init__(self, rate_hz: float, hold_s: float, *, holds: bool) -> None:
        self.period_s = 1.0 / rate_hz
        self.hold_s = hold_s
        self.holds = holds
        self._lock = threading.Lock()
        self._latest: Estimate | None = None
        self._last_report_s = -1e18
        self.offered = 0
        self.reported = 0
        self.held = 0

    @property
    def latest(self) -> Estimate | None:
        with self._lock:
            return self._latest

    def offer(self, estimate: Estimate, now_s: float) -> Estimate | None:
        """Take ``estimate``; it is returned when it is to be reported now."""
        with self._lock:
            self._latest = estimate
            self.offered += 1
            due = now_s - self._last_report_s >= self.period_s - 1e-9
            if estimate.source == "amcl" or due:
                self._last_report_s = now_s
                self.reported += 1
                return estimate
        return None

    def hold(self, now_s: float) -> Estimate | None:
        """The latest estimate again, when holding and nothing was reported for ``hold_s``."""
        with self._lock:
            if not self.holds or self._latest is None:
                return None
            if now_s - self._last_report_s < self.hold_s:
                return None
            self._last_report_s = now_s
            self.held += 1
            return self._latest

    def flush(self, now_s: float) -> Estimate | None:
        """The latest estimate now, whatever the rate (e.g. before a goal's final status, so
        the daemon sees where the robot stopped)."""
        with self._lock:
            if self._latest is None:
                return None
            self._last_report_s = now_s
            self.reported += 1
            return self._latest

    def forget(self) -> None:
        """Drop the estimate (the server went away: nothing to hold)."""
        with self._lock:
            self._latest = None
