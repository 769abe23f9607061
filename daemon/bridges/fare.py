"""The ``fare`` motion bridge: the project's JSON protocol (``daemon.protocol.fare``) on the bus.

Goals and cancellations are published on ``fare/<id>/bridge/{goal,cancel}``; poses, goal
statuses and the bridge clock arrive on ``fare/<id>/bridge/{pose,status,clock}`` and are
decoded with a never-raising ``Decoder`` each (rejections are counted); presence is the
liveliness token ``fare/<id>/alive/bridge``. Statuses and presence are handed to the sink
first thing, poses as they come; clock samples go straight to ``clock.observe``.
"""

from __future__ import annotations

from collections.abc import Mapping

from fare_patrol.daemon.bridges.base import BridgeSink, Outbox, RejectionCounter
from fare_patrol.daemon.bus.base import Bus, Subscription
from fare_patrol.daemon.clock import Clock
from fare_patrol.daemon.protocol import Cancel, Decoder, Goal, GoalStatus, Keys, RobotPose
from fare_patrol.daemon.protocol import Clock as ClockMessage


class FareBridge:
    """``MotionBridge`` over the fare protocol (see the module docstring)."""

    kind = "fare"

    def __init__(self, bus: Bus, keys: Keys, outbox: Outbox) -> None:
        self._bus = bus
        self._keys = keys
        self._outbox = outbox
        self._handles: list[Subscription] = []
        self._sink: BridgeSink | None = None
        self._clock: Clock | None = None
        self._poses = Decoder(RobotPose)
        self._statuses = Decoder(GoalStatus)
        self._clocks = Decoder(ClockMessage)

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
        self._outbox.publish(self._keys.goal, goal, goal.stamp_s)

    def cancel(self, cancel: Cancel) -> None:
        self._outbox.publish(self._keys.cancel, cancel, None)

    def counters(self) -> Mapping[str, RejectionCounter]:
        return {"pose": self._poses, "status": self._statuses, "clock": self._clocks}

    def close(self) -> None:
        for handle in self._handles:
            try:
                handle.undeclare()
            except Exception:  # noqa: BLE001 - the session may already be closed
                pass
        self._handles.clear()
        self._sink = None

    # --- bus callbacks (bus threads: decode and hand over only) ----------------------------
    def _on_clock(self, _key: str, payload: bytes) -> None:
        message = self._clocks.decode(payload)
        if message is not None and self._clock is not None:
            self._clock.observe(message.sim_time_s, message.time_scale)

    def _on_pose(self, _key: str, payload: bytes) -> None:
        message = self._poses.decode(payload)
        sink = self._sink
        if message is not None and sink is not None:
            sink.on_pose(message, self._keys.pose)

    def _on_status(self, _key: str, payload: bytes) -> None:
        message = self._statuses.decode(payload)
        sink = self._sink
        if message is not None and sink is not None:
            sink.on_status(message, self._keys.status)

    def _on_liveliness(self, _key: str, alive: bool) -> None:
        sink = self._sink
        if sink is not None:
            sink.on_presence(alive)
