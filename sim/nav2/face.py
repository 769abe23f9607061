"""Nav2's wire face on a bus: the action's queryables and publications, topics and tokens.

``Nav2Face(bus, wire, handler, ...)`` declares, for the flavour of ``wire``:

* deferred queryables (``complete=True``) for ``send_goal``, ``cancel_goal`` and
  ``get_result``; a request is decoded with ``CdrDecoder`` (non-CDR and undecodable payloads
  are counted and the query is finished without a reply, as the bridge and rmw_zenoh drop
  them); the rmw_zenoh flavour also requires the request attachment and refuses a duplicate
  ``(gid, sequence)``, and its replies echo the sequence number and GID;
* publications: feedback (volatile), status, ``/amcl_pose`` and ``/map`` (cached publishers:
  transient local), ``/tf`` and ``/clock`` (volatile); rmw_zenoh puts carry attachments;
* liveliness: zenoh-bridge-ros2dds' ``AS`` token of the action route, or rmw_zenoh's node,
  service and publisher tokens.

The behaviour behind the queries is the ``ActionHandler``'s (``server.FakeNav2``). A
``get_result`` handler answers through ``respond`` when the goal ends, from any thread;
``detach()`` finishes every query still waiting (a server that goes away answers nothing).
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from typing import Any, Protocol

from fare_patrol.daemon.protocol.ros2 import (
    Attachment,
    AttachmentError,
    CancelReply,
    CdrDecoder,
    DuplicateFilter,
    EntityKind,
    Feedback,
    Flavour,
    GoalInfo,
    GoalRequest,
    GoalResult,
    GoalStatusEntry,
    GridMessage,
    Nav2Wire,
    PoseWithCovarianceStamped,
    SendGoalReply,
    SequenceCounter,
    Stamp,
    TransformStamped,
    codec,
    gid_of,
    parse_attachment,
)
from fare_patrol.daemon.protocol.ros2 import definitions as defs
from fare_patrol.daemon.protocol.ros2.keys import Endpoint
from fare_patrol.sim.nav2.bus import CachedPublisherLike, HandleLike, Nav2Bus, QueryLike

Respond = Callable[[GoalResult], None]

NODE_BT_NAVIGATOR = "bt_navigator"
NODE_AMCL = "amcl"
NODE_MAP_SERVER = "map_server"
NODE_CLOCK = "sim_clock"


class ActionHandler(Protocol):
    """The server behaviour behind the wire (called on bus threads; must not block)."""

    def on_send_goal(self, request: GoalRequest) -> SendGoalReply: ...

    def on_cancel(self, info: GoalInfo) -> CancelReply: ...

    def on_get_result(self, goal_id: bytes, respond: Respond) -> None: ...


class Nav2Face:
    """The wire side of the fake Nav2 (see the module docstring)."""

    def __init__(self, bus: Nav2Bus, wire: Nav2Wire, handler: ActionHandler) -> None:
        self.bus = bus
        self.wire = wire
        self.distro = wire.distro
        self.handler = handler
        distro = wire.distro
        self.topics = {
            "amcl_pose": wire.topic(
                "amcl_pose", defs.POSE_WITH_COVARIANCE_STAMPED, transient_local=True
            ),
            "map": wire.topic("map", defs.OCCUPANCY_GRID, transient_local=True),
            "tf": wire.topic("tf", defs.TF_MESSAGE),
            "clock": wire.topic("/clock", defs.CLOCK),
        }
        self.decoders: dict[str, CdrDecoder[Any]] = {
            "send_goal": CdrDecoder("SendGoal", lambda p: codec.decode_send_goal(distro, p)),
            "cancel_goal": CdrDecoder("CancelGoal", lambda p: codec.decode_cancel(distro, p)),
            "get_result": CdrDecoder("GetResult", lambda p: codec.decode_get_result(distro, p)),
        }
        self.refused: Counter[str] = Counter()
        self.published: Counter[str] = Counter()
        self.publish_errors = 0
        self._duplicates = DuplicateFilter()
        self._lock = threading.Lock()
        self._handles: list[HandleLike] = []
        self._cached: dict[str, CachedPublisherLike] = {}
        self._senders: dict[str, SequenceCounter] = {}
        self._waiting: set[Any] = set()
        self.attached = False

    @property
    def rmw(self) -> bool:
        return self.wire.flavour is Flavour.RMW_ZENOH

    # --- lifecycle ----------------------------------------------------------------------
    def attach(self) -> None:
        """Declare queryables, cached publishers and tokens on the bus."""
        wire, bus = self.wire, self.bus
        services = (
            (wire.send_goal, self._on_send_goal),
            (wire.cancel_goal, self._on_cancel),
            (wire.get_result, self._on_get_result),
        )
        for endpoint, on_query in services:
            self._handles.append(bus.declare_deferred_queryable(endpoint.key, on_query))
        for name in ("amcl_pose", "map"):
            self._cached[name] = bus.declare_cached_publisher(self.topics[name].key, history=1)
        self._cached["status"] = bus.declare_cached_publisher(wire.status.key, history=1)
        for token in self._tokens():
            self._handles.append(bus.declare_token(token))
        self.attached = True

    def detach(self) -> None:
        """Undeclare everything; queries still waiting are finished without a reply."""
        self.attached = False
        with self._lock:
            waiting, self._waiting = self._waiting, set()
        for query in waiting:
            query.finish()
        for handle in [*self._handles, *self._cached.values()]:
            try:
                handle.undeclare()
            except Exception:  # noqa: BLE001 - the session may already be gone
                pass
        self._handles = []
        self._cached = {}

    def _tokens(self) -> list[str]:
        """Liveliness tokens of this flavour (and the rmw publisher GIDs they define)."""
        wire, zid = self.wire, self.bus.zid
        if not self.rmw:
            return [wire.bridge_action_token(zid)]
        tokens = []
        nodes = (
            (NODE_BT_NAVIGATOR, 1, {"feedback": wire.feedback, "status": wire.status}),
            (NODE_AMCL, 2, {"amcl_pose": self.topics["amcl_pose"], "tf": self.topics["tf"]}),
            (NODE_MAP_SERVER, 3, {"map": self.topics["map"]}),
            (NODE_CLOCK, 4, {"clock": self.topics["clock"]}),
        )
        for node, node_id, publishers in nodes:
            tokens.append(wire.rmw_node_token(zid, node_id, node))
            entity_id = node_id * 100
            if node == NODE_BT_NAVIGATOR:
                for endpoint in (wire.send_goal, wire.cancel_goal, wire.get_result):
                    entity_id += 1
                    tokens.append(
                        wire.rmw_entity_token(
                            zid, node_id, entity_id, EntityKind.SERVICE, endpoint, node
                        )
                    )
            for name, endpoint in publishers.items():
                entity_id += 1
                token = wire.rmw_entity_token(
                    zid, node_id, entity_id, EntityKind.PUBLISHER, endpoint, node
                )
                self._senders[name] = SequenceCounter(gid_of(token))
                tokens.append(token)
        return tokens

    # --- requests (bus threads) ---------------------------------------------------------
    def _admit(self, name: str, query: QueryLike) -> tuple[Any, Attachment | None] | None:
        """Decode a request (and its rmw attachment); ``None``: refused, query finished."""
        request_attachment: Attachment | None = None
        if self.rmw:
            try:
                request_attachment = parse_attachment(query.attachment)
            except AttachmentError:
                missing = query.attachment is None
                self._refuse(query, "no_attachment" if missing else "bad_attachment")
                return None
            if self._duplicates.seen(request_attachment):
                self._refuse(query, "duplicate_request")
                return None
        value = self.decoders[name].decode(query.payload)
        if value is None:
            self._refuse(query, "undecodable")
            return None
        return value, request_attachment

    def _refuse(self, query: QueryLike, reason: str) -> None:
        with self._lock:
            self.refused[reason] += 1
        query.finish()

    def _reply(self, query: QueryLike, payload: bytes, request: Attachment | None) -> None:
        attachment = None
        if request is not None:
            attachment = Attachment(request.sequence_number, time.time_ns(), request.gid).to_bytes()
        query.reply(payload, attachment=attachment)
        query.finish()

    def _on_send_goal(self, query: QueryLike) -> None:
        admitted = self._admit("send_goal", query)
        if admitted is not None:
            request, attachment = admitted
            reply = self.handler.on_send_goal(request)
            self._reply(query, codec.encode_send_goal_reply(self.distro, reply), attachment)

    def _on_cancel(self, query: QueryLike) -> None:
        admitted = self._admit("cancel_goal", query)
        if admitted is not None:
            info, attachment = admitted
            reply = self.handler.on_cancel(info)
            self._reply(query, codec.encode_cancel_reply(self.distro, reply), attachment)

    def _on_get_result(self, query: QueryLike) -> None:
        admitted = self._admit("get_result", query)
        if admitted is None:
            return
        goal_id, attachment = admitted
        with self._lock:
            self._waiting.add(query)

        def respond(result: GoalResult) -> None:
            with self._lock:
                if query not in self._waiting:
                    return  # detached meanwhile: the query is already finished
                self._waiting.discard(query)
            self._reply(query, codec.encode_result(self.distro, result), attachment)

        self.handler.on_get_result(goal_id, respond)

    @property
    def waiting_results(self) -> int:
        with self._lock:
            return len(self._waiting)

    # --- publications -------------------------------------------------------------------
    def _put(self, name: str, endpoint: Endpoint, payload: bytes, stamp_ns: int) -> None:
        if not self.attached:
            return
        sender = self._senders.get(name)
        attachment = sender.next(stamp_ns).to_bytes() if sender is not None else None
        try:
            cached = self._cached.get(name)
            if cached is not None:
                cached.put(payload, attachment=attachment)
            else:
                self.bus.put(endpoint.key, payload, attachment=attachment)
            with self._lock:
                self.published[name] += 1
        except Exception:  # noqa: BLE001 - a publish failure must not stop the simulation
            with self._lock:
                self.publish_errors += 1

    def publish_feedback(self, feedback: Feedback) -> None:
        payload = codec.encode_feedback(self.distro, feedback)
        self._put("feedback", self.wire.feedback, payload, time.time_ns())

    def publish_status(self, entries: Sequence[GoalStatusEntry]) -> None:
        payload = codec.encode_status_array(self.distro, entries)
        self._put("status", self.wire.status, payload, time.time_ns())

    def publish_amcl_pose(self, pose: PoseWithCovarianceStamped) -> None:
        payload = codec.encode_pose_with_covariance(self.distro, pose)
        self._put("amcl_pose", self.topics["amcl_pose"], payload, time.time_ns())

    def publish_tf(self, transforms: Sequence[TransformStamped]) -> None:
        payload = codec.encode_tf(self.distro, transforms)
        self._put("tf", self.topics["tf"], payload, time.time_ns())

    def publish_map(self, grid: GridMessage) -> None:
        payload = codec.encode_grid(self.distro, grid)
        self._put("map", self.topics["map"], payload, time.time_ns())

    def publish_clock(self, stamp: Stamp) -> None:
        self._put(
            "clock", self.topics["clock"], codec.encode_clock(self.distro, stamp), time.time_ns()
        )

    def stats(self) -> dict[str, Any]:
        with self._lock:
            refused = dict(self.refused)
            published = dict(self.published)
        return {
            "refused": refused,
            "published": published,
            "publish_errors": self.publish_errors,
            "decoders": {name: decoder.stats() for name, decoder in self.decoders.items()},
        }
