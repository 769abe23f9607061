"""The ``nav2`` motion bridge: a Nav2 robot's NavigateToPose over Zenoh, no ROS installation.

The daemon speaks the action itself, as zenoh-bridge-ros2dds or rmw_zenoh put it on the
wire (``daemon.protocol.ros2``: keys, CDR, attachments; docs/nav2.md). ``open()`` subscribes
feedback and the (transient-local) status array before any goal is sent, the pose source of
the config, ``/clock`` with ``use_sim_time``, the map topic when one is set, and watches the
action server's liveliness tokens; rmw_zenoh gets our node's client and subscriber tokens
too (their GIDs sign our requests). Then:

* **Goals** (``nav2_lane.GoalLane``, ``nav2_goals.GoalBook``): every send is a new Nav2
  goal with a fresh UUID; statuses reach the daemon only for goals it sent, from the latest
  attempt of each; outcomes are mapped onto accepted / active / reached / failed /
  canceled with reasons; refused goals mean "not ready" (alert, probes with backoff).
* **Poses** (``nav2_pose``): feedback ``current_pose`` while navigating, plus ``/amcl_pose``
  or the ``/tf`` composition per ``pose_source`` (``feedback``: feedback alone, with the
  latched ``/amcl_pose`` only as the pose before the first goal), reported at
  ``pose_rate_hz`` and held (re-reported every ``pose_hold_s``) while the server is present
  when the source is sparse.
  Poses are stamped on the daemon's time line; only poses in ``frame_id`` are taken.
* **Time** (``nav2_time``): ``use_sim_time`` -> ``/clock`` drives ``clock.observe``;
  otherwise the robot's stamps are checked against the wall clock; either way a skew raises
  ``clock_skew``.
* **Presence** (``nav2_presence``): the server's tokens are the bridge's presence
  (``sink.on_presence``); a new run of the server ends the goals of the old one.
* **Map** (``nav2_map``): the map topic becomes ``sink.on_map``.
* **Recording**: the traffic, decoded, on ``/nav2/...`` (``nav2_records``).

Bus callbacks decode, check and hand over; the sink only queues; every blocking call runs on
the lane's threads. Bad input is counted (``counters()``), never raised.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

from pydantic import BaseModel, ValidationError

from fare_patrol.daemon.bridges.base import BridgeSink, Outbox, RejectionCounter
from fare_patrol.daemon.bridges.nav2_client import ActionClient
from fare_patrol.daemon.bridges.nav2_goals import GoalBook
from fare_patrol.daemon.bridges.nav2_lane import GoalLane
from fare_patrol.daemon.bridges.nav2_map import MapCheck, MapIntake, map_info, map_label
from fare_patrol.daemon.bridges.nav2_pose import Estimate, PoseTracker, TfBuffer, frame
from fare_patrol.daemon.bridges.nav2_presence import ServerPresence, client_tokens
from fare_patrol.daemon.bridges.nav2_records import (
    Nav2Feedback,
    Nav2Pose,
    Nav2StatusArray,
    Nav2StatusEntry,
)
from fare_patrol.daemon.bridges.nav2_time import RosClock, SkewWatch
from fare_patrol.daemon.bus.base import Bus, Sample, Subscription, undeclare_all
from fare_patrol.daemon.clock import Clock, MonotonicClock
from fare_patrol.daemon.config import Nav2BridgeConfig
from fare_patrol.daemon.protocol import (
    AlertKind,
    Cancel,
    Goal,
    GoalState,
    GoalStatus,
    Rejections,
    RobotPose,
)
from fare_patrol.daemon.protocol.ros2 import (
    AttachmentError,
    CdrDecoder,
    Flavour,
    GridMessage,
    Nav2Wire,
    SequenceCounter,
    codec,
    parse_attachment,
)
from fare_patrol.daemon.protocol.ros2 import definitions as defs
from fare_patrol.daemon.protocol.ros2.keys import Endpoint
from fare_patrol.daemon.protocol.ros2.messages import goal_id_hex
from fare_patrol.daemon.recording.topics import (
    TOPIC_NAV2_AMCL,
    TOPIC_NAV2_FEEDBACK,
    TOPIC_NAV2_MAP,
    TOPIC_NAV2_STATUS,
)
from fare_patrol.planner.grid import OccupancyGrid

TICK_WALL_S = 0.02
"""The ticker's period: held poses, probes, the /clock watchdog."""
CLOCK_WAIT_WALL_S = 5.0
"""With ``use_sim_time``: a server present this long with no ``/clock`` is a config error."""
NODE_NAME = "fare_patrol"


def wire_of(settings: Nav2BridgeConfig) -> Nav2Wire:
    """The deployment's keys and tokens for the config's ``bridge.nav2`` section."""
    wire: Nav2Wire = settings.wire()
    return wire


class Nav2Bridge:
    """``MotionBridge`` speaking NavigateToPose (see the module docstring).

    ``wall`` is the daemon's monotonic wall clock, ``epoch_s`` the Unix time (the reference
    of a wall-clock robot's stamps); both are injectable for tests.
    """

    kind = "nav2"

    def __init__(
        self,
        bus: Bus,
        settings: Nav2BridgeConfig,
        outbox: Outbox,
        wall: Clock | None = None,
        *,
        epoch_s: Callable[[], float] = time.time,
    ) -> None:
        self.settings = settings
        self.wire = wire = wire_of(settings)
        self._bus = bus
        self._outbox = outbox
        self._wall = wall or MonotonicClock()
        self._epoch_s = epoch_s
        self._sink: BridgeSink | None = None
        self._clock: Clock | None = None
        self._handles: list[Subscription] = []
        self._lock = threading.Lock()
        self._alerts: dict[str, str] = {}
        self._closed = threading.Event()
        self._ticker: threading.Thread | None = None
        self._present_since_wall_s: float | None = None
        distro = wire.distro
        self.topics = {
            "amcl_pose": wire.topic(
                settings.amcl_topic, defs.POSE_WITH_COVARIANCE_STAMPED, transient_local=True
            ),
            "tf": wire.topic(settings.tf_topic, defs.TF_MESSAGE),
            "clock": wire.topic(settings.clock_topic, defs.CLOCK),
        }
        if settings.map_topic is not None:
            self.topics["map"] = wire.topic(
                settings.map_topic, defs.OCCUPANCY_GRID, transient_local=True
            )
        self.decoders: dict[str, CdrDecoder[Any]] = {
            "feedback": CdrDecoder("Feedback", lambda p: codec.decode_feedback(distro, p)),
            "status": CdrDecoder("GoalStatusArray", lambda p: codec.decode_status_array(distro, p)),
            "amcl_pose": CdrDecoder(
                "PoseWithCovarianceStamped", lambda p: codec.decode_pose_with_covariance(distro, p)
            ),
            "tf": CdrDecoder("TFMessage", lambda p: codec.decode_tf(distro, p)),
            "clock": CdrDecoder("Clock", lambda p: codec.decode_clock(distro, p)),
        }
        self.refused = Rejections("nav2")
        self.presence = ServerPresence(wire)
        self.book = GoalBook()
        self.client = ActionClient(bus, wire)
        self.lane = GoalLane(self.client, self.book, settings, self, self._wall.now_s)
        self.tracker = PoseTracker(
            settings.pose_rate_hz, settings.pose_hold_s, holds=settings.pose_source != "tf"
        )
        self.tf = TfBuffer(
            settings.frame_id, settings.odom_frame, settings.base_frame, settings.tf_stale_s
        )
        self.skew = SkewWatch(settings.max_clock_skew_s, settings.use_sim_time)
        self.ros_clock: RosClock | None = None
        self.map_check: MapCheck | None = None
        self.map_intake: MapIntake | None = None
        self._frame = frame(settings.frame_id)

    # --- MotionBridge --------------------------------------------------------------------------
    def open(self, sink: BridgeSink, clock: Clock) -> None:
        self._sink, self._clock = sink, clock
        settings, wire, bus = self.settings, self.wire, self._bus
        if wire.flavour is Flavour.RMW_ZENOH:
            self.client.senders = self._declare_rmw_tokens()
        if settings.use_sim_time:
            self.ros_clock = RosClock(clock, self._wall)
        subscribe = bus.subscribe_samples
        self._handles += [
            subscribe(wire.feedback.key, self._on_feedback),
            subscribe(wire.status.key, self._on_status, history=1),
        ]
        if settings.pose_source in ("amcl_pose", "feedback"):  # feedback: AMCL for the start
            self._handles.append(subscribe(self.topics["amcl_pose"].key, self._on_amcl, history=1))
        elif settings.pose_source == "tf":
            self._handles.append(subscribe(self.topics["tf"].key, self._on_tf))
        if settings.use_sim_time:
            self._handles.append(subscribe(self.topics["clock"].key, self._on_clock))
        if "map" in self.topics:
            self._open_map(self.topics["map"])
        self.lane.start()
        self._ticker = threading.Thread(target=self._tick_loop, name="nav2-ticker", daemon=True)
        self._ticker.start()
        self._handles.append(bus.watch_liveliness(wire.presence_pattern(), self._on_liveliness))

    def send_goal(self, goal: Goal) -> None:
        self.lane.send(goal)

    def cancel(self, cancel: Cancel) -> None:
        self.lane.cancel(cancel)

    def counters(self) -> Mapping[str, RejectionCounter]:
        counters: dict[str, RejectionCounter] = dict(self.decoders)
        counters.update(
            {
                "send_goal": self.client.send_replies,
                "get_result": self.client.results,
                "cancel_goal": self.client.cancel_replies,
                "nav2_replies": self.client.refused,
                "nav2": self.refused,
            }
        )
        if self.map_check is not None:
            counters["map_topic"] = self.map_check.decoder
            counters["map_check"] = self.map_check.refused
        return counters

    def close(self) -> None:
        self._closed.set()
        self._sink = None
        if self.map_intake is not None:
            self.map_intake.close()
        undeclare_all(self._handles)
        self.lane.close()
        if self._ticker is not None and self._ticker is not threading.current_thread():
            self._ticker.join(timeout=1.0)

    def stats(self) -> dict[str, Any]:
        """Counters for tests, benchmarks and the report (copies)."""
        return {
            **self.lane.stats,
            "present": self.presence.alive,
            "run": self.presence.run,
            "attempts": len(self.book),
            "poses_offered": self.tracker.offered,
            "poses_reported": self.tracker.reported,
            "poses_held": self.tracker.held,
            "tf_stale": self.tf.stale,
            "clock_scale": self.ros_clock.scale if self.ros_clock is not None else 1.0,
            "skew_worst_s": self.skew.worst_s,
            "decoded": {name: dec.accepted for name, dec in self.decoders.items()},
        }

    # --- LaneHooks (and the bridge's own reporting) ------------------------------------------
    @property
    def run(self) -> str:
        return self.presence.run

    @property
    def present(self) -> bool:
        return self.presence.alive

    def stamp_s(self) -> float:
        clock = self._clock
        return max(0.0, clock.now_s()) if clock is not None and clock.synced else 0.0

    def report(self, goal_id: str, state: GoalState, reason: str) -> None:
        sink = self._sink
        if sink is None:
            return
        status = GoalStatus(
            goal_id=goal_id,
            state=state,
            reason=reason[:512],
            stamp_s=self.stamp_s(),
            session=self.presence.run[:64],
        )
        sink.on_status(status, None)

    def alert(self, kind: AlertKind, message: str, active: bool) -> None:
        """Raise (or re-raise with a new message) or clear a condition, once per change."""
        with self._lock:
            if active:
                if self._alerts.get(kind) == message:
                    return
                self._alerts[kind] = message
            elif self._alerts.pop(kind, None) is None:
                return
        sink = self._sink
        if sink is not None:
            sink.on_alert(kind, message[:2000], active)

    def record(self, topic: str, message: BaseModel) -> None:
        try:
            self._outbox.record(topic, message, getattr(message, "stamp_s", None))
        except Exception:  # noqa: BLE001 - recording must never break the bridge
            self.refused.reject("record", f"{topic}: could not record")

    def flush_pose(self) -> None:
        estimate = self.tracker.flush(self.stamp_s())
        if estimate is not None:
            self._report_pose(estimate)

    # --- poses -------------------------------------------------------------------------------
    def _report_pose(self, estimate: Estimate) -> None:
        sink, clock = self._sink, self._clock
        if sink is None or clock is None or not clock.synced:
            return
        try:
            pose = RobotPose(
                stamp_s=max(0.0, clock.now_s()),
                x_m=estimate.x_m,
                y_m=estimate.y_m,
                yaw_rad=estimate.yaw_rad,
                session=self.presence.run[:64],
            )
        except ValidationError as error:
            self.refused.reject("pose", f"{estimate}: {error.errors()[0]['msg']}")
            return
        sink.on_pose(pose, None)

    def _offer(self, estimate: Estimate) -> bool:
        reported = self.tracker.offer(estimate, self.stamp_s())
        if reported is not None:
            self._report_pose(reported)
        return reported is not None

    def _in_frame(self, frame_id: str, what: str) -> bool:
        if frame(frame_id) == self._frame:
            return True
        self.refused.reject("wrong_frame", f"{what} in frame {frame_id!r}, not {self._frame!r}")
        return False

    def _check_skew(self, robot_stamp_s: float) -> None:
        if robot_stamp_s <= 0.0:
            return  # an unset header stamp
        scale = 1.0
        if self.ros_clock is not None:
            reference = self.ros_clock.robot_now_s()
            if reference is None:
                return
            scale = self.ros_clock.scale
        else:
            reference = self._epoch_s()
        change = self.skew.check(robot_stamp_s, reference, scale)
        if change is not None:
            self.alert("clock_skew", change[1], change[0])

    def _on_feedback(self, sample: Sample) -> None:
        feedback = self.decoders["feedback"].decode(sample.payload)
        if feedback is None:
            return
        current = feedback.current_pose
        if not self._in_frame(current.frame_id, "feedback current_pose"):
            return
        self._check_skew(current.stamp.to_s())
        pose = current.pose
        if self._offer(Estimate(pose.x_m, pose.y_m, pose.yaw_rad, "feedback")):
            self.record(
                TOPIC_NAV2_FEEDBACK,
                Nav2Feedback(
                    stamp_s=self.stamp_s(), uuid=goal_id_hex(feedback.goal_id),
                    goal_id=self.book.goal_of(feedback.goal_id), x_m=pose.x_m, y_m=pose.y_m,
                    yaw_rad=pose.yaw_rad, frame_id=current.frame_id,
                    robot_stamp_s=current.stamp.to_s(),
                    distance_remaining_m=feedback.distance_remaining_m,
                    navigation_time_s=feedback.navigation_time_s,
                    estimated_time_remaining_s=feedback.estimated_time_remaining_s,
                    number_of_recoveries=feedback.number_of_recoveries,
                ),
            )  # fmt: skip

    def _on_amcl(self, sample: Sample) -> None:
        message = self.decoders["amcl_pose"].decode(sample.payload)
        if message is None or not self._in_frame(message.pose.frame_id, "amcl_pose"):
            return
        pose, covariance = message.pose.pose, message.covariance
        latest = self.tracker.latest
        if self.settings.pose_source == "amcl_pose" or latest is None or latest.source == "amcl":
            self._offer(Estimate(pose.x_m, pose.y_m, pose.yaw_rad, "amcl"))
        self.record(
            TOPIC_NAV2_AMCL,
            Nav2Pose(
                stamp_s=self.stamp_s(), x_m=pose.x_m, y_m=pose.y_m, yaw_rad=pose.yaw_rad,
                frame_id=message.pose.frame_id, robot_stamp_s=message.pose.stamp.to_s(),
                var_x_m2=covariance[0], var_y_m2=covariance[7], var_yaw_rad2=covariance[35],
            ),
        )  # fmt: skip

    def _on_tf(self, sample: Sample) -> None:
        transforms = self.decoders["tf"].decode(sample.payload)
        if transforms is None or not self.tf.add(transforms):
            return
        found = self.tf.lookup()
        if isinstance(found, str):
            if found.startswith("stale"):
                self.refused.reject("stale_tf", found)
            return
        pose, stamp_s = found
        self._check_skew(stamp_s)
        self._offer(Estimate(pose.x_m, pose.y_m, pose.yaw_rad, "tf"))

    # --- status, clock, presence ---------------------------------------------------------------
    def _on_status(self, sample: Sample) -> None:
        entries = self.decoders["status"].decode(sample.payload)
        if entries is None:
            return
        news = self.book.on_status_array(entries)
        for attempt in news.adopted:  # before (or without) their SendGoal reply
            if not attempt.probe:
                self.lane.accepted(attempt)
        for attempt in news.activated:
            self.report(attempt.goal.goal_id, "active", f"nav2 goal {attempt.text} executing")
        for outcome in news.outcomes:
            self.lane.finish(outcome, None)
        self.record(
            TOPIC_NAV2_STATUS,
            Nav2StatusArray(
                stamp_s=self.stamp_s(),
                goals=[
                    Nav2StatusEntry(
                        uuid=goal_id_hex(entry.goal_id),
                        status=int(entry.status),
                        status_name=entry.status.name.lower(),
                        goal_id=self.book.goal_of(entry.goal_id),
                    )
                    for entry in entries[-64:]
                ],
            ),
        )

    def _on_clock(self, sample: Sample) -> None:
        stamp = self.decoders["clock"].decode(sample.payload)
        if stamp is None or self.ros_clock is None:
            return
        source = self.presence.run or "clock"
        if self.wire.flavour is Flavour.RMW_ZENOH and sample.attachment is not None:
            try:  # the identity of rmw_zenoh's /clock publisher
                source = "gid:" + parse_attachment(sample.attachment).gid.hex()[:24]
            except AttachmentError as error:
                self.refused.reject("clock_attachment", str(error))
        refusal = self.ros_clock.sample(stamp.to_s(), source)
        if refusal is not None:
            self.refused.reject("clock", refusal)

    def _on_liveliness(self, key: str, alive: bool) -> None:
        change, mismatch = self.presence.update(key, alive)
        if mismatch is not None:
            self.alert("bridge_config", mismatch, True)
        if change is None:
            return
        if change.alive:
            self._present_since_wall_s = self._wall.now_s()
            for outcome in self.book.run_changed(change.run):
                self.lane.finish(outcome, None)
        else:
            self._present_since_wall_s = None
            self.tracker.forget()
        sink = self._sink
        if sink is not None:
            sink.on_presence(change.alive)

    # --- the ticker ----------------------------------------------------------------------------
    def _tick_loop(self) -> None:
        while not self._closed.wait(TICK_WALL_S):
            try:
                self._tick()
            except Exception:  # noqa: BLE001 - the ticker must keep ticking
                self.refused.reject("tick", "ticker error")

    def _tick(self) -> None:
        if self.presence.alive:
            held = self.tracker.hold(self.stamp_s())
            if held is not None:
                self._report_pose(held)
        self.lane.tick()
        self._watch_clock()

    def _watch_clock(self) -> None:
        clock, since = self._clock, self._present_since_wall_s
        if self.ros_clock is None or clock is None:
            return
        if clock.synced:
            if self._alerts.get("bridge_config", "").startswith("use_sim_time"):
                self.alert("bridge_config", f"/clock heard on {self.topics['clock'].key}", False)
            return
        if since is not None and self._wall.now_s() - since >= CLOCK_WAIT_WALL_S:
            self.alert(
                "bridge_config",
                f"use_sim_time is set but nothing arrives on {self.topics['clock'].key} "
                f"(ROS {self.settings.clock_topic}); a robot on wall time needs "
                "bridge.nav2.use_sim_time: false",
                True,
            )

    # --- map and rmw_zenoh tokens ----------------------------------------------------------
    def _open_map(self, endpoint: Endpoint) -> None:
        settings = self.settings
        label = map_label(endpoint.ros_name)
        self.map_check = MapCheck(
            self.wire.distro, settings.frame_id, settings.max_map_cells, label
        )
        self.map_intake = MapIntake(
            self._bus, endpoint.key, self.map_check, self._on_map, self._on_map_refused
        )
        self.map_intake.open()

    def _on_map(self, grid: OccupancyGrid, message: GridMessage) -> None:
        self._record_map(message, "")
        self.alert(
            "map_rejected", f"map {self.map_check.label if self.map_check else ''} ok", False
        )
        sink = self._sink
        if sink is not None and self.map_check is not None:
            sink.on_map(grid, self.map_check.label)

    def _on_map_refused(self, problem: str, message: GridMessage | None) -> None:
        self._record_map(message, problem)
        self.alert("map_rejected", f"{problem}; keeping the current plan", True)

    def _record_map(self, message: GridMessage | None, problem: str) -> None:
        self.record(TOPIC_NAV2_MAP, map_info(message, problem, self.stamp_s()))

    def _declare_rmw_tokens(self) -> dict[str, SequenceCounter]:
        """Our node's rmw_zenoh tokens (``nav2_presence.client_tokens``); the request senders."""
        read = "tf" if self.settings.pose_source == "tf" else "amcl_pose"
        topics = [
            endpoint
            for name, endpoint in self.topics.items()
            if name in (read, "map") or (name == "clock" and self.settings.use_sim_time)
        ]
        tokens, senders = client_tokens(self.wire, self._bus.zid, NODE_NAME, topics)
        self._handles += [self._bus.declare_token(token) for token in tokens]
        return senders
