"""The ``fare`` motion bridge: the project's JSON protocol (``daemon.protocol.fare``) on the bus.

Goals and cancellations are published on ``fare/<id>/bridge/{goal,cancel}``; poses, goal
statuses and the bridge clock arrive on ``fare/<id>/bridge/{pose,status,clock}`` and are
decoded with a never-raising ``Decoder`` each; presence is the liveliness token
``fare/<id>/alive/bridge``. Statuses and presence are handed to the sink first thing, poses as
they come; clock samples go to ``clock.observe``.

Inputs are not trusted because they decode (``docs/security.md``):

* **One bridge run at a time.** Every message names its run: the bridge's ``session`` id, or
  for a bridge that sends none, the presence epoch (it changes when the liveliness token goes
  and comes back). The bridge follows one run; messages of another run while the followed one
  is live (it sent something within ``RUN_LIVE_WALL_S`` of wall time and its presence did not
  go) are refused and reported as a conflict (two bridges for one robot id); once the
  followed run has been quiet that long or left, a new run takes over (a restart: the clock
  continues across it).
* **Statuses only for goals sent, from the run that took them.** A status for a goal id this
  bridge never sent is refused (``unknown_goal``) before it costs the loop anything; the
  first status of a goal binds it to its run, and statuses of that goal from another run are
  refused (``foreign_session``).
* **A clock that cannot be dragged**: ``clock.observe`` refuses stale and jumping samples;
  the refusals are counted here (``clock``).

Every refusal is counted by reason in ``counters()["bridge"]`` (the service's ``bad_input``
alert names them) and costs a decode and a lookup, never memory.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Mapping

from fare_patrol.daemon.bridges.base import BridgeSink, Outbox, RejectionCounter
from fare_patrol.daemon.bus.base import Bus, Subscription, undeclare_all
from fare_patrol.daemon.clock import Clock, MonotonicClock
from fare_patrol.daemon.protocol import (
    Cancel,
    Decoder,
    Goal,
    GoalStatus,
    Keys,
    Rejections,
    RobotPose,
)
from fare_patrol.daemon.protocol import Clock as ClockMessage

RUN_LIVE_WALL_S = 1.0
"""A followed bridge run is live while it sent a message within this much wall time."""
KNOWN_GOALS = 256
"""Goal ids remembered (the newest): statuses for others are refused."""
CONFLICT_REPORT_WALL_S = 1.0
"""At most one conflict report to the sink per this much wall time."""


class FareBridge:
    """``MotionBridge`` over the fare protocol (see the module docstring)."""

    kind = "fare"

    def __init__(self, bus: Bus, keys: Keys, outbox: Outbox, wall: Clock | None = None) -> None:
        self._bus = bus
        self._keys = keys
        self._outbox = outbox
        self._wall = wall or MonotonicClock()
        self._handles: list[Subscription] = []
        self._sink: BridgeSink | None = None
        self._clock: Clock | None = None
        self._poses = Decoder(RobotPose)
        self._statuses = Decoder(GoalStatus)
        self._clocks = Decoder(ClockMessage)
        self.refused = Rejections("bridge")
        self._lock = threading.Lock()
        self._followed: str | None = None
        self._followed_wall_s = 0.0
        self._epoch = 0
        self._present = False
        self._goals: OrderedDict[str, str | None] = OrderedDict()
        self._last_conflict_report_s = -1e18

    def open(self, sink: BridgeSink, clock: Clock) -> None:
        self._sink, self._clock = sink, clock
        keys, bus = self._keys, self._bus
        self._handles += [
            bus.subscribe(keys.clock, self._on_clock),
            bus.subscribe(keys.pose, self._on_pose),
            bus.subscribe(keys.status, self._on_status),
            bus.watch_liveliness(keys.alive_bridge, self._on_liveliness),
        ]

    def send_goal(self, goal: Goal) -> None:
        with self._lock:
            self._goals[goal.goal_id] = self._goals.get(goal.goal_id)  # a re-send keeps its run
            self._goals.move_to_end(goal.goal_id)
            while len(self._goals) > KNOWN_GOALS:
                self._goals.popitem(last=False)
        self._outbox.publish(self._keys.goal, goal, goal.stamp_s)

    def cancel(self, cancel: Cancel) -> None:
        self._outbox.publish(self._keys.cancel, cancel, None)

    def counters(self) -> Mapping[str, RejectionCounter]:
        return {
            "pose": self._poses,
            "status": self._statuses,
            "clock": self._clocks,
            "bridge": self.refused,
        }

    @property
    def followed_run(self) -> str | None:
        """The bridge run (session id or presence epoch) followed now."""
        return self._followed

    def close(self) -> None:
        undeclare_all(self._handles)
        self._sink = None

    # --- which run to believe --------------------------------------------------------------
    def _run(self, session: str) -> str:
        return session or f"presence-{self._epoch}"

    def _admit(self, session: str) -> str | None:
        """The run of a message if it is the followed one (or takes over), else ``None``."""
        now = self._wall.now_s()
        report = ""
        with self._lock:
            run = self._run(session)
            live = now - self._followed_wall_s <= RUN_LIVE_WALL_S
            # a bridge without session ids came back (a new presence epoch): its restart
            renewed = not session and (self._followed or "").startswith("presence-")
            if self._followed is None or run == self._followed or not live or renewed:
                self._followed, self._followed_wall_s = run, now
                return run
            report = f"messages of bridge run {run!r} while following run {self._followed!r}"
            due = now - self._last_conflict_report_s >= CONFLICT_REPORT_WALL_S
            if due:
                self._last_conflict_report_s = now
        self.refused.reject("conflict", report)
        sink = self._sink
        if due and sink is not None:
            sink.on_conflict(f"two bridges for robot {self._keys.robot_id}: {report}")
        return None

    # --- bus callbacks (bus threads: decode, check and hand over only) ---------------------
    def _on_clock(self, _key: str, payload: bytes) -> None:
        message = self._clocks.decode(payload)
        if message is None or self._clock is None:
            return
        run = self._admit(message.session)
        if run is None:
            return
        refusal = self._clock.observe(message.sim_time_s, message.time_scale, run)
        if refusal is not None:
            self.refused.reject("clock", refusal)

    def _on_pose(self, _key: str, payload: bytes) -> None:
        message = self._poses.decode(payload)
        sink = self._sink
        if message is not None and sink is not None and self._admit(message.session):
            sink.on_pose(message, self._keys.pose)

    def _on_status(self, _key: str, payload: bytes) -> None:
        message = self._statuses.decode(payload)
        sink = self._sink
        if message is None or sink is None:
            return
        with self._lock:
            known = message.goal_id in self._goals
            bound = self._goals.get(message.goal_id)
        if not known:
            self.refused.reject("unknown_goal", f"status for goal {message.goal_id!r} never sent")
            return
        run = self._admit(message.session)
        if run is None:
            return
        with self._lock:
            if bound is None and message.goal_id in self._goals:
                self._goals[message.goal_id] = bound = run
        if bound != run:
            detail = f"status for goal {message.goal_id!r} of run {bound!r} from run {run!r}"
            self.refused.reject("foreign_session", detail)
            return
        sink.on_status(message, self._keys.status)

    def _on_liveliness(self, _key: str, alive: bool) -> None:
        with self._lock:
            if alive and not self._present:
                self._epoch += 1  # a bridge without session ids: its next run starts here
            if not alive:
                self._followed_wall_s = -1e18  # the followed run left: the next one may follow
            self._present = alive
        sink = self._sink
        if sink is not None:
            sink.on_presence(alive)
