"""Clocks: every component takes one, so tests never sleep and sim time can drive the daemon.

One ``Clock`` protocol every clock satisfies: ``now_s()`` (never decreases), ``synced`` (the
clock is on the time line it follows) and ``observe(stamp_s, time_scale, source)`` (a time
sample from the bridge's run ``source``; it returns why it refused the sample, or ``None``;
clocks that follow nothing ignore it). ``MonotonicClock`` is wall time for
production at 1x; ``ManualClock`` is advanced by tests; ``BridgeClock`` follows the ``Clock``
messages of the motion bridge (like ROS ``use_sim_time``) and extrapolates between them with
the announced time scale. ``PatrolTime`` is the service's view of both time lines: bridge time
and wall time.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    """A time line [s]."""

    def now_s(self) -> float:
        """Current time [s] on this clock; never decreases."""
        ...

    @property
    def synced(self) -> bool:
        """Whether ``now_s`` is on the time line this clock follows (always, for a clock that
        follows nothing; a ``BridgeClock`` once it has heard the bridge)."""
        ...

    def observe(self, stamp_s: float, time_scale: float, source: str = "") -> str | None:
        """A sample of the followed time line from the bridge's run ``source``: ``stamp_s``
        now, running at ``time_scale``. Returns ``None`` when taken (or ignored as a reordered
        duplicate), else the reason it was refused (one line)."""
        ...


class MonotonicClock:
    """Wall time since construction (``time.monotonic``); follows nothing."""

    synced = True

    def __init__(self) -> None:
        self._t0 = time.monotonic()

    def now_s(self) -> float:
        return time.monotonic() - self._t0

    def observe(self, stamp_s: float, time_scale: float, source: str = "") -> str | None:
        return None


class ManualClock:
    """A clock that moves only when told to (``advance``, ``set``); ``observe`` is ignored."""

    synced = True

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

    def observe(self, stamp_s: float, time_scale: float, source: str = "") -> str | None:
        return None


class BridgeClock:
    """Sim time from the bridge: the last observed stamp plus scaled elapsed wall time.

    Before the first sample it reports 0 and ``synced`` is false. It never goes backwards.

    A bridge restart is known by its identity, never guessed from a stamp: a sample from a
    new ``source`` (the bridge's session id, or a new presence epoch of a bridge that sends
    none) starts a new run whose clock may begin again at 0; it is folded into ``offset`` so
    the time line keeps increasing. Within one run:

    * a stamp older than the last by at most ``REORDER_S`` is a reordered message: ignored;
    * a stamp older by more is refused (``backwards``): a stale or replayed message must not
      move the clock (it used to be taken for a restart and added to the offset);
    * a stamp ahead of the extrapolation by more than ``MAX_AHEAD_S`` plus twice the scaled
      wall time since the last sample is refused (``jump``); the allowance uses the scale the
      clock already follows, never the one the new sample claims.

    A late message (a busy machine, batching) is always behind the extrapolation and is
    taken as it is: delivery delays never accumulate into the offset.
    """

    REORDER_S = 1.0
    MAX_AHEAD_S = 30.0

    def __init__(self, wall: Clock | None = None) -> None:
        self._wall = wall or MonotonicClock()
        self._lock = threading.Lock()
        self._sim_s = 0.0
        self._wall_at_s = self._wall.now_s()
        self._scale = 1.0
        self._offset_s = 0.0
        self._last_reported_s = 0.0
        self._last_stamp_s = 0.0
        self._source = ""
        self._synced = False
        self.restarts = 0

    @property
    def synced(self) -> bool:
        return self._synced

    @property
    def source(self) -> str:
        """The bridge run whose clock is followed."""
        return self._source

    def observe(self, stamp_s: float, time_scale: float, source: str = "") -> str | None:
        with self._lock:
            now_wall = self._wall.now_s()
            if self._synced and source != self._source:
                # a new run of the bridge: keep our time line monotonic across it
                self._offset_s = self._extrapolate(now_wall) - stamp_s
                self.restarts += 1
            elif self._synced:
                if stamp_s <= self._last_stamp_s:
                    if stamp_s < self._last_stamp_s - self.REORDER_S:
                        return f"backwards: {stamp_s:.3f} s after {self._last_stamp_s:.3f} s"
                    return None  # a reordered (older) or repeated stamp: nothing new
                gap_s = max(0.0, now_wall - self._wall_at_s)
                expected = self._last_stamp_s + gap_s * self._scale
                allowance = self.MAX_AHEAD_S + 2.0 * gap_s * self._scale
                if stamp_s - expected > allowance:
                    return f"jump: {stamp_s - expected:.1f} s ahead of {expected:.3f} s"
            self._last_stamp_s = stamp_s
            self._sim_s = stamp_s + self._offset_s
            self._wall_at_s = now_wall
            self._scale = time_scale
            self._source = source
            self._synced = True
            return None

    def _extrapolate(self, now_wall: float) -> float:
        return self._sim_s + (now_wall - self._wall_at_s) * self._scale

    @property
    def time_scale(self) -> float:
        with self._lock:
            return self._scale

    def now_s(self) -> float:
        with self._lock:
            value = self._extrapolate(self._wall.now_s()) if self._synced else 0.0
            self._last_reported_s = max(self._last_reported_s, value)
            return self._last_reported_s


class PatrolTime:
    """The service's two time lines: ``clock`` (bridge time) and ``wall`` (monotonic wall time,
    used only so that a fast sim's jitter is never taken for an outage).

    ``now_s`` is the state machine's time: bridge time once the clock is synced, before that
    wall seconds since this object was made (it times the start-up ``bridge_lost`` alert).
    ``stamp_s`` is the stamp of everything published and recorded: bridge time, and 0 before
    the clock is synced (bridge time is unknown then), so stamps never run backwards across
    the first clock sample.
    """

    def __init__(self, clock: Clock, wall: Clock) -> None:
        self.clock = clock
        self.wall = wall
        self._t0_wall_s = wall.now_s()

    @property
    def synced(self) -> bool:
        return self.clock.synced

    def now_s(self) -> float:
        if not self.clock.synced:
            return self.wall.now_s() - self._t0_wall_s
        return self.clock.now_s()

    def stamp_s(self) -> float:
        if not self.clock.synced:
            return 0.0
        return max(0.0, self.clock.now_s())

    def wall_s(self) -> float:
        return self.wall.now_s()
