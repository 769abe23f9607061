"""A raw Nav2 action client for tests: our codec over a real bus, nothing of the bridge.

``RawNav2Client(bus, wire)`` subscribes feedback and status (status with late-joiner
history) before any goal, then sends goals with fresh UUIDs (rmw_zenoh: with attachments
from its own client GID), gets results and cancels, keeping what it received.
"""

from __future__ import annotations

import threading
import time
from typing import Any

from fare_patrol.daemon.bus.base import Bus, Consolidation, QueryResult, QueryTarget, Sample
from fare_patrol.daemon.protocol.ros2 import (
    CancelReply,
    EntityKind,
    Feedback,
    Flavour,
    GoalInfo,
    GoalResult,
    GoalStatusEntry,
    Nav2Wire,
    Pose3,
    PoseStamped,
    SendGoalReply,
    SequenceCounter,
    Stamp,
    codec,
    gid_of,
    new_goal_id,
)

DEFAULT = object()


class RawNav2Client:
    def __init__(self, bus: Bus, wire: Nav2Wire) -> None:
        self.bus = bus
        self.wire = wire
        self.distro = wire.distro
        self.lock = threading.Lock()
        self.feedback: list[Feedback] = []
        self.statuses: list[tuple[GoalStatusEntry, ...]] = []
        self.feedback_attachments: list[bytes | None] = []
        token = wire.rmw_entity_token(
            bus.zid, 9, 901, EntityKind.CLIENT, wire.send_goal, "fare_patrol"
        )
        self.counter = SequenceCounter(gid_of(token))
        self._handles = [
            bus.subscribe_samples(wire.feedback.key, self._on_feedback),
            bus.subscribe_samples(wire.status.key, self._on_status, history=1),
        ]

    def _on_feedback(self, sample: Sample) -> None:
        with self.lock:
            self.feedback.append(codec.decode_feedback(self.distro, sample.payload))
            self.feedback_attachments.append(sample.attachment)

    def _on_status(self, sample: Sample) -> None:
        with self.lock:
            self.statuses.append(codec.decode_status_array(self.distro, sample.payload))

    def attachment(self) -> bytes | None:
        if self.wire.flavour is Flavour.ROS2DDS:
            return None
        return self.counter.next(time.time_ns()).to_bytes()

    def call(
        self, key: str, payload: bytes, timeout_s: float, attachment: Any = DEFAULT
    ) -> QueryResult:
        return self.bus.query(
            key,
            payload,
            attachment=self.attachment() if attachment is DEFAULT else attachment,
            timeout_s=timeout_s,
            target=QueryTarget.ALL_COMPLETE,
            consolidation=Consolidation.NONE,
        )

    def send_goal(
        self, x_m: float, y_m: float, yaw_rad: float = 0.0, *, goal_id: bytes | None = None,
        behavior_tree: str = "", frame_id: str = "map",
    ) -> tuple[bytes, SendGoalReply]:  # fmt: skip
        goal_id = goal_id or new_goal_id()
        target = PoseStamped(Pose3.planar(x_m, y_m, yaw_rad), frame_id)
        payload = codec.encode_send_goal(self.distro, goal_id, target, behavior_tree)
        result = self.call(self.wire.send_goal.key, payload, 5.0)
        assert len(result.ok) == 1, result
        return goal_id, codec.decode_send_goal_reply(self.distro, result.ok[0].payload)

    def get_result(self, goal_id: bytes, timeout_s: float = 30.0) -> GoalResult | None:
        """The result, or ``None`` when the query timed out."""
        result = self.call(
            self.wire.get_result.key, codec.encode_get_result(self.distro, goal_id), timeout_s
        )
        if not result.ok:
            assert result.timed_out, result
            return None
        return codec.decode_result(self.distro, result.ok[0].payload)

    def cancel(self, goal_id: bytes, stamp: Stamp | None = None) -> CancelReply:
        payload = codec.encode_cancel(self.distro, GoalInfo(goal_id, stamp or Stamp()))
        result = self.call(self.wire.cancel_goal.key, payload, 5.0)
        assert len(result.ok) == 1, result
        return codec.decode_cancel_reply(self.distro, result.ok[0].payload)

    def status_of(self, goal_id: bytes) -> int | None:
        with self.lock:
            if not self.statuses:
                return None
            latest = self.statuses[-1]
        return next((int(entry.status) for entry in latest if entry.goal_id == goal_id), None)

    def seen_status(self, goal_id: bytes, status: int) -> bool:
        with self.lock:
            arrays = list(self.statuses)
        return any(e.goal_id == goal_id and e.status == status for a in arrays for e in a)

    def close(self) -> None:
        for handle in self._handles:
            handle.undeclare()
