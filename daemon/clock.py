"""Clocks: every component takes one, so tests never sleep and sim time can drive the daemon.

``MonotonicClock`` is wall time for production at 1x; ``ManualClock`` is advanced by tests;
``BridgeClock`` follows the ``Clock`` messages of the motion bridge (like ROS ``use_sim_time``)
and extrapolates between them with the announced time scale.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    def now_s(self) -> float:
        """Current time [s] on this clock; never decreases."""
        ...


class MonotonicClock:
    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now_s(self) -> float:
        return time.monotonic() - self._t0


class ManualClock:
    """A clock that moves only when told to."""

    def __init__(self, start_s: float = 0.0) -> None:
        self._now_s = start_s
        self._lock = threading.Lock()

    def now_s(self) -> float:
        with self._lock:
            return self._now_s

    def advance(self, delta_s: float) -> None:
        if delta_s < 0:
            raise ValueError("a clock never goes back")
        with self._lock:
            self._now_s += delta_s

    def set(self, now_s: float) -> None:
        with self._lock:
            self._now_s = max(self._now_s, now_s)


class BridgeClock:
    """Sim time from the bridge: the last ``Clock`` message plus scaled elapsed wall time.

    Before the first message it reports 0. It never goes backwards (a restarted bridge
    that starts its clock at 0 again is handled by ``offset``: time keeps increasing).

    A restart is recognised by the bridge's *own* stamps going back (by more than
    ``RESTART_BACK_S``), never by a message being behind the extrapolation: a message that
    arrives late (a busy machine, batching) is always behind it, and taking that for a
    restart would add every delivery delay to a permanent offset (at 50x, 40 ms of latency
    per message ran the daemon's clock 270 s ahead in one loop). An older stamp by less
    than ``RESTART_BACK_S`` (a reordered message) is ignored.
    """

    RESTART_BACK_S = 1.0

    def __init__(self, wall: Clock | None = None) -> None:
        self._wall = wall or MonotonicClock()
        self._lock = threading.Lock()
        self._sim_s = 0.0
        self._wall_at_s = self._wall.now_s()
        self._scale = 1.0
        self._offset_s = 0.0
        self._last_reported_s = 0.0
        self._last_stamp_s = 0.0
        self.synced = False

    def update(self, sim_time_s: float, time_scale: float) -> None:
        with self._lock:
            now_wall = self._wall.now_s()
            if self.synced and sim_time_s < self._last_stamp_s - self.RESTART_BACK_S:
                # the bridge restarted its clock: keep our time line monotonic
                self._offset_s = self._extrapolate(now_wall) - sim_time_s
            elif self.synced and sim_time_s <= self._last_stamp_s:
                return  # a reordered (older) or repeated stamp: nothing new
            self._last_stamp_s = sim_time_s
            self._sim_s = sim_time_s + self._offset_s
            self._wall_at_s = now_wall
            self._scale = time_scale
            self.synced = True

    def _extrapolate(self, now_wall: float) -> float:
        return self._sim_s + (now_wall - self._wall_at_s) * self._scale

    @property
    def time_scale(self) -> float:
        with self._lock:
            return self._scale

    def now_s(self) -> float:
        with self._lock:
            value = self._extrapolate(self._wall.now_s()) if self.synced else 0.0
            self._last_reported_s = max(self._last_reported_s, value)
            return self._last_reported_s
