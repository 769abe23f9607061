"""Time for the ``nav2`` bridge: following ROS ``/clock``, and the skew of the robot's stamps.

* ``RosClock``: with ``use_sim_time`` the daemon follows ``/clock`` (rosgraph_msgs/Clock) as
  it follows the simulator's clock: each sample goes to ``clock.observe(stamp, scale,
  source)``, which refuses stale and jumping samples. ``/clock`` carries no time scale, so
  it is estimated from the samples of the last ``WINDOW_WALL_S`` of wall time (a Gazebo or
  the fake Nav2 running faster than real time). ``source`` is the identity of the clock's
  publisher: a new source is a restart, never guessed from a stamp.
* ``SkewWatch``: the robot's stamps against the daemon's idea of the robot's time (the
  extrapolated ``/clock`` with ``use_sim_time``, the wall clock's epoch time otherwise).
  ``samples`` stamps in a row off by more than ``max_skew_s`` (times the clock's rate: a
  delivery delay is wall time) raise the skew (with a hint when the stamps look like the
  other time base), as many in a row within clear it.

Thread-safe; the wall clock is injected (``daemon.clock.Clock``).
"""

from __future__ import annotations

import threading
from collections import deque

from fare_patrol.daemon.clock import Clock
from fare_patrol.daemon.protocol.fare import MAX_TIME_SCALE

WINDOW_WALL_S = 1.0
MIN_SPAN_WALL_S = 0.05
"""Wall time the window must span before its rate replaces the last estimate."""
EPOCH_LIKE_S = 1e8
"""A stamp above this (~3 years) is on the Unix epoch, i.e. a wall clock, not sim time."""


class RosClock:
    """``/clock`` samples -> ``clock.observe`` with an estimated time scale."""

    def __init__(self, clock: Clock, wall: Clock) -> None:
        self._clock = clock
        self._wall = wall
        self._lock = threading.Lock()
        self._window: deque[tuple[float, float]] = deque()
        self._source = ""
        self.scale = 1.0
        self.samples = 0

    def sample(self, stamp_s: float, source: str) -> str | None:
        """Observe one ``/clock`` stamp; the clock's refusal (one line) or ``None``."""
        now = self._wall.now_s()
        with self._lock:
            if source != self._source or (self._window and stamp_s < self._window[-1][1]):
                self._window.clear()
                self._source = source
            self._window.append((now, stamp_s))
            while len(self._window) > 2 and now - self._window[0][0] > WINDOW_WALL_S:
                self._window.popleft()
            first_wall, first_stamp = self._window[0]
            span = now - first_wall
            if span >= MIN_SPAN_WALL_S and stamp_s > first_stamp:
                self.scale = min(MAX_TIME_SCALE, max(1e-3, (stamp_s - first_stamp) / span))
            scale = self.scale
            self.samples += 1
        return self._clock.observe(stamp_s, scale, source)

    def robot_now_s(self) -> float | None:
        """The robot's time now by the last sample and the scale (``None`` until the window
        spans enough samples to know the scale)."""
        with self._lock:
            if len(self._window) < 3 or self._window[-1][0] - self._window[0][0] < MIN_SPAN_WALL_S:
                return None
            at_wall, stamp_s = self._window[-1]
            return stamp_s + (self._wall.now_s() - at_wall) * self.scale


class SkewWatch:
    """Raises and clears the clock-skew condition (see the module docstring)."""

    def __init__(self, max_skew_s: float, use_sim_time: bool, samples: int = 5) -> None:
        self.max_skew_s = max_skew_s
        self.use_sim_time = use_sim_time
        self.samples = samples
        self._lock = threading.Lock()
        self._run = 0
        self.active = False
        self.worst_s = 0.0

    def check(
        self, stamp_s: float, reference_s: float, scale: float = 1.0
    ) -> tuple[bool, str] | None:
        """One stamp against the reference; ``(active, message)`` when the state changes.

        ``scale`` is the robot clock's rate (sim seconds per wall second): a message's
        delivery delay is wall time, so the limit grows with it."""
        skew_s = stamp_s - reference_s
        limit_s = self.max_skew_s * max(1.0, scale)
        off = abs(skew_s) > limit_s
        with self._lock:
            self.worst_s = max(self.worst_s, abs(skew_s))
            if off != self.active:
                self._run += 1
            else:
                self._run = 0
            if self._run < self.samples:
                return None
            self._run = 0
            self.active = off
        if not off:
            return False, f"robot stamps within {limit_s:g} s of the daemon's clock"
        return True, self._describe(stamp_s, skew_s, limit_s)

    def _describe(self, stamp_s: float, skew_s: float, limit_s: float) -> str:
        base = "ROS /clock" if self.use_sim_time else "the wall clock"
        side = "ahead of" if skew_s > 0 else "behind"
        text = f"robot stamps are {abs(skew_s):.2f} s {side} {base} (limit {limit_s:g} s)"
        if self.use_sim_time and stamp_s > EPOCH_LIKE_S:
            text += "; they look like wall-clock time: set bridge.nav2.use_sim_time: false"
        elif not self.use_sim_time and stamp_s < EPOCH_LIKE_S:
            text += "; they look like sim time: set bridge.nav2.use_sim_time: true"
        else:
            text += "; check the robot's time sync (chrony/NTP)"
        return text
