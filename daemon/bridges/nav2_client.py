"""The three NavigateToPose service calls over the bus: ``send_goal``, ``get_result``, ``cancel``.

``ActionClient(bus, wire)`` encodes the request with our CDR codec, queries the exact key of
the deployment (rmw_zenoh: target ALL_COMPLETE, consolidation NONE, and the request
attachment — sequence number, timestamp and the client's GID — a server requires; replies
must echo the sequence number and GID), and decodes the first good reply with a
``CdrDecoder`` per reply type (rejections counted by reason). Every call blocks for at most
its timeout and returns a ``Call``: the decoded value, or why there is none:

* ``timeout`` — the query lasted its timeout (a deferred ``GetResult`` still waiting: ask
  again with the same goal id);
* ``no_reply`` — it ended with no reply at all: no server on the key, or one that went away
  and finished the query unanswered;
* ``undecodable`` — replies came, none decoded (``mismatch`` holds a distro mismatch);
* ``error`` — the bus failed (closed session).

More than one good reply means two servers answer for one action: counted in
``extra_replies`` (the first is used). Thread-safe; called from the bridge's own threads,
never from a bus callback.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Generic, TypeVar

from fare_patrol.daemon.bus.base import Bus, Consolidation, QueryTarget
from fare_patrol.daemon.protocol import Rejections
from fare_patrol.daemon.protocol.ros2 import (
    Attachment,
    AttachmentError,
    CancelReply,
    CdrDecoder,
    Flavour,
    GoalInfo,
    GoalResult,
    Nav2Wire,
    PoseStamped,
    SendGoalReply,
    SequenceCounter,
    codec,
    parse_attachment,
)
from fare_patrol.daemon.protocol.ros2.keys import Endpoint

T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class Call(Generic[T]):
    """The outcome of one service call: ``value``, or ``failure`` naming why there is none."""

    value: T | None
    failure: str = ""
    latency_s: float = 0.0
    mismatch: str = ""

    @property
    def ok(self) -> bool:
        return self.value is not None


class ActionClient:
    """NavigateToPose's service calls for one deployment (see the module docstring).

    ``senders`` maps each endpoint key to the ``SequenceCounter`` of its client (rmw_zenoh:
    the GID of the client's liveliness token); ``None`` for zenoh-bridge-ros2dds, which needs
    no attachment.
    """

    def __init__(
        self, bus: Bus, wire: Nav2Wire, senders: dict[str, SequenceCounter] | None = None
    ) -> None:
        self.bus = bus
        self.wire = wire
        self.distro = distro = wire.distro
        self.rmw = wire.flavour is Flavour.RMW_ZENOH
        self.senders = senders or {}
        self.send_replies = CdrDecoder(
            "SendGoal reply", lambda p: codec.decode_send_goal_reply(distro, p)
        )
        self.results = CdrDecoder("GetResult reply", lambda p: codec.decode_result(distro, p))
        self.cancel_replies = CdrDecoder(
            "CancelGoal reply", lambda p: codec.decode_cancel_reply(distro, p)
        )
        self.refused = Rejections("nav2 replies")
        """Replies refused before decoding (rmw_zenoh attachment not echoing the request)."""
        self.extra_replies = 0

    def send_goal(
        self, goal_id: bytes, target: PoseStamped, behavior_tree: str, timeout_s: float
    ) -> Call[SendGoalReply]:
        payload = codec.encode_send_goal(self.distro, goal_id, target, behavior_tree)
        return self._call(self.wire.send_goal, payload, timeout_s, self.send_replies)

    def get_result(self, goal_id: bytes, timeout_s: float) -> Call[GoalResult]:
        payload = codec.encode_get_result(self.distro, goal_id)
        return self._call(self.wire.get_result, payload, timeout_s, self.results)

    def cancel(self, info: GoalInfo, timeout_s: float) -> Call[CancelReply]:
        payload = codec.encode_cancel(self.distro, info)
        return self._call(self.wire.cancel_goal, payload, timeout_s, self.cancel_replies)

    def _call(
        self,
        endpoint: Endpoint,
        payload: bytes,
        timeout_s: float,
        decoder: CdrDecoder[T],
    ) -> Call[T]:
        sender = self.senders.get(endpoint.key)
        request = sender.next(time.time_ns()) if sender is not None else None
        started = time.monotonic()
        try:
            result = self.bus.query(
                endpoint.key,
                payload,
                attachment=request.to_bytes() if request is not None else None,
                timeout_s=timeout_s,
                target=QueryTarget.ALL_COMPLETE if self.rmw else QueryTarget.BEST_MATCHING,
                consolidation=Consolidation.NONE if self.rmw else Consolidation.AUTO,
            )
        except Exception:  # noqa: BLE001 - a closed bus: the caller gives up
            return Call(None, "error", time.monotonic() - started, "")
        latency_s = time.monotonic() - started
        values: list[T] = []
        for reply in result.ok:
            if request is not None and not self._echoes(reply.attachment, request):
                continue
            value = decoder.decode(reply.payload)
            if value is not None:
                values.append(value)
        if len(values) > 1:
            self.extra_replies += len(values) - 1
        if values:
            return Call(values[0], "", latency_s)
        if result.ok:
            return Call(None, "undecodable", latency_s, decoder.mismatch)
        return Call(None, "timeout" if result.timed_out else "no_reply", latency_s)

    def _echoes(self, raw: bytes | None, request: Attachment) -> bool:
        """An rmw_zenoh reply must carry the request's sequence number and GID."""
        try:
            echoed = parse_attachment(raw)
        except AttachmentError as error:
            self.refused.reject("reply_attachment", str(error))
            return False
        if echoed.sequence_number != request.sequence_number or echoed.gid != request.gid:
            detail = (
                f"reply echoes sequence {echoed.sequence_number} of GID {echoed.gid.hex()}, "
                f"the request was {request.sequence_number} of {request.gid.hex()}"
            )
            self.refused.reject("reply_attachment", detail)
            return False
        return True
