"""The live view: robots' Zenoh traffic as Foxglove channels, served over the Foxglove
WebSocket protocol (``fare-patrol monitor --foxglove``; docs/monitor.md).

Split like the monitor (tested apart):

* **Model** — ``LiveView`` turns decoded messages of ``fare/<id>/...`` into the channels a
  recording has (``daemon/recording/topics.py``): the wire messages under their keys
  (JSON, ``fare.*`` schemas), ``/patrol/status`` and ``/patrol/revisit`` (every robot on one
  topic, picked in a layout with ``{robot_id==$robot}``) and the pictures (``/robot/pose``,
  ``/tf``, ``/plan/path``, ``/plan/waypoints``, ``/robot/fov``, ``/patrol/goal``,
  ``/patrol/alerts``, ``/log``; ``/map`` when a map file is given), built by
  ``recording/foxglove.py`` exactly as the recorder builds them. Watching one robot
  (``robot_id``), the pictures keep the recording's names, so ``configs/foxglove-layout.json``
  works live; watching every robot (``*``), they are per robot: ``/<id>/robot/pose``, frame
  ``<id>/base_link``. The latest plan, map, goal and alerts are *latched*: logged again to a
  client that subscribes later (``relatch``). Bad payloads are counted by
  ``protocol.Decoder`` and dropped.
* **Sink** — ``LiveSink`` is where channels go: ``FoxgloveServer`` (foxglove-sdk's WebSocket
  server, bound to 127.0.0.1 unless told otherwise, read-only: no client publishing, no
  services or parameters) or a fake in tests.

Times: the live channels are stamped with wall time at receipt (``wall_ns``), the time a
live viewer plays at; the sim time of each message stays in its ``stamp_s``. Poses are
thinned to ``max_pose_hz`` (30) of wall time per robot: a simulator at 20x sends 400 poses
a second, more than a viewer draws (and it warns of topics above 60 Hz). Every channel's
log times are also kept ``MIN_GAP_NS`` (20 ms) apart: a viewer estimates a live topic's
rate from its first and last message, so a burst (``goal_reached`` and the next
``goal_sent`` in the same millisecond, a latched message logged again for a new client just
before a fresh one) read as hundreds of Hz and raised Lichtblick's high-frequency alert. A
message that would have to be put more than ``MAX_LEAD_NS`` (1 s) ahead of its receipt (a
topic above 50 Hz for seconds) is dropped and counted in ``spaced_out``. ``/log``
(``foxglove.Log``, which viewers do not rate) keeps every line at its receipt time.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from pydantic import BaseModel

from fare_patrol.daemon.bus.base import Bus, Subscription
from fare_patrol.daemon.protocol import (
    Alert,
    Decoder,
    Keys,
    PatrolEvent,
    PatrolStatus,
    PlanMessage,
    RevisitReport,
    RobotPose,
)
from fare_patrol.daemon.recording import foxglove
from fare_patrol.daemon.recording import topics as t
from fare_patrol.daemon.recording.schemas import model_schema
from fare_patrol.planner.grid import OccupancyGrid

__all__ = ["FoxgloveServer", "LiveSink", "LiveView", "attach", "parse_address"]

DEFAULT_ADDRESS = "127.0.0.1:8765"


class LiveSink(Protocol):
    """Where the live channels go (thread-safe)."""

    def log(
        self,
        topic: str,
        schema_name: str,
        schema_encoding: str,
        schema_data: bytes,
        data: bytes,
        log_ns: int,
    ) -> None: ...


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (or ``:PORT``, ``PORT``) -> ``(host, port)``; host defaults to
    127.0.0.1. Raises ``ValueError`` with a one-line reason."""
    host, _, port_text = text.rpartition(":")
    host = host.strip("[]") or "127.0.0.1"
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(
            f"--foxglove {text!r}: expected HOST:PORT, e.g. {DEFAULT_ADDRESS}"
        ) from None
    if not 0 <= port <= 65535:
        raise ValueError(f"--foxglove {text!r}: port {port} out of range")
    return host, port


@dataclass
class _Robot:
    """What the view keeps of one robot."""

    robot_id: str
    plan: PlanMessage | None = None
    last_pose_ns: int = -(2**62)
    goal_id: str = ""
    alerts: dict[str, Alert] = field(default_factory=dict)


MIN_GAP_NS = 20_000_000
MAX_LEAD_NS = 1_000_000_000


class LiveView:
    """Decoded bus messages -> Foxglove channels on a ``LiveSink`` (see the module docstring).

    ``feed_*`` take the raw payloads of bus callbacks (any thread); ``relatch(topic)`` logs
    the latched message of a topic again (a client just subscribed).
    """

    def __init__(
        self,
        sink: LiveSink,
        robot_id: str = "*",
        *,
        grid: OccupancyGrid | None = None,
        wall_ns: Callable[[], int] = time.time_ns,
        max_pose_hz: float = 30.0,
    ) -> None:
        self.sink = sink
        self.pose_period_ns = int(1e9 / max_pose_hz) if max_pose_hz > 0 else 0
        self.poses_thinned = 0
        self.spaced_out = 0
        self._last_log_ns: dict[str, int] = {}
        self.robot_id = robot_id
        self._wall_ns = wall_ns
        self._lock = threading.RLock()
        self._robots: dict[str, _Robot] = {}
        self._latched: dict[str, tuple[str, bytes]] = {}
        self._schemas: dict[str, tuple[str, bytes]] = {}
        self.decoders: dict[str, Decoder[Any]] = {
            "status": Decoder(PatrolStatus),
            "revisit": Decoder(RevisitReport),
            "alert": Decoder(Alert),
            "event": Decoder(PatrolEvent),
            "plan": Decoder(PlanMessage, max_bytes=16 * 1024 * 1024),
            "pose": Decoder(RobotPose),
        }
        self.grid = grid
        if grid is not None:
            self._map(grid)

    # --- names ------------------------------------------------------------------------------
    def topic(self, robot_id: str, name: str) -> str:
        """The channel of picture ``name`` (``/robot/pose``) for a robot."""
        return name if self.robot_id != "*" else f"/{robot_id}{name}"

    def frame(self, robot_id: str) -> str:
        return foxglove.ROBOT_FRAME if self.robot_id != "*" else f"{robot_id}/base_link"

    # --- output -----------------------------------------------------------------------------
    def _schema(self, name: str, model: type[BaseModel] | None) -> tuple[str, bytes]:
        found = self._schemas.get(name)
        if found is None:
            if model is None:
                found = ("protobuf", foxglove.schema_data(name))
            else:
                text = json.dumps(model_schema(model, name), separators=(",", ":"))
                found = ("jsonschema", text.encode())
            self._schemas[name] = found
        return found

    def _log(
        self,
        topic: str,
        schema_name: str,
        data: bytes,
        now: int,
        *,
        model: type[BaseModel] | None = None,
        latch: bool = False,
    ) -> None:
        with self._lock:
            encoding, schema = self._schema(schema_name, model)
            if latch:
                self._latched[topic] = (schema_name, data)
            last = None if schema_name == "foxglove.Log" else self._last_log_ns.get(topic)
            if last is not None and now < last + MIN_GAP_NS:
                if last + MIN_GAP_NS - now > MAX_LEAD_NS:
                    self.spaced_out += 1
                    return
                now = last + MIN_GAP_NS
            self._last_log_ns[topic] = now
        self.sink.log(topic, schema_name, encoding, schema, data, now)

    def _wire(self, key: str, message: BaseModel, now: int) -> None:
        data = message.model_dump_json().encode()
        self._log(key, f"fare.{type(message).__name__}", data, now, model=type(message))

    def relatch(self, topic: str) -> None:
        """Log the latest latched message of ``topic`` again (no-op for others)."""
        with self._lock:
            latched = self._latched.get(topic)
        if latched is not None:  # its schema is known: it was logged before
            schema_name, data = latched
            self._log(topic, schema_name, data, self._wall_ns())

    def _robot(self, key: str, fallback: str) -> _Robot:
        robot_id = Keys.robot_of(key) or fallback
        with self._lock:
            robot = self._robots.get(robot_id)
            if robot is None:
                robot = self._robots[robot_id] = _Robot(robot_id)
            return robot

    def _map(self, grid: OccupancyGrid) -> None:
        now = self._wall_ns()
        data = foxglove.encode(foxglove.grid_message(grid, now))
        self._log(t.TOPIC_MAP, "foxglove.Grid", data, now, latch=True)

    # --- feeds (bus callbacks) ------------------------------------------------------------
    def _receive(self, name: str, key: str, payload: bytes) -> tuple[Any, _Robot, int] | None:
        """The payload decoded by ``decoders[name]`` (``None``: counted and dropped), the
        robot it is of and the wall time of its receipt."""
        message = self.decoders[name].decode(payload)
        if message is None:
            return None
        return message, self._robot(key, message.robot_id), self._wall_ns()

    def feed_pose(self, key: str, payload: bytes) -> None:
        pose = self.decoders["pose"].decode(payload)
        robot_id = Keys.robot_of(key)
        if pose is None or robot_id is None:
            return
        now = self._wall_ns()
        robot = self._robot(key, robot_id)
        with self._lock:
            if now - robot.last_pose_ns < self.pose_period_ns:
                self.poses_thinned += 1
                return
            robot.last_pose_ns = now
        self._wire(key, pose, now)
        x, y, yaw = pose.x_m, pose.y_m, pose.yaw_rad
        frame = self.frame(robot_id)
        pose_data = foxglove.encode(foxglove.pose_in_frame(x, y, yaw, now))
        tf_data = foxglove.encode(foxglove.frame_transform(x, y, yaw, now, frame))
        self._log(self.topic(robot_id, t.TOPIC_ROBOT_POSE), "foxglove.PoseInFrame", pose_data, now)
        self._log(self.topic(robot_id, t.TOPIC_TF), "foxglove.FrameTransform", tf_data, now)

    def feed_plan(self, key: str, payload: bytes) -> None:
        plan = self.decoders["plan"].decode(payload)
        if plan is None:
            return
        robot = self._robot(key, plan.robot_id)
        now = self._wall_ns()
        with self._lock:
            if robot.plan is not None and robot.plan.plan_id == plan.plan_id:
                return  # the same plan again (a late-join reply after the subscription)
            robot.plan = plan
        self._log(
            Keys(robot.robot_id).patrol_plan,
            "fare.PlanMessage",
            plan.to_bytes(),
            now,
            model=PlanMessage,
            latch=True,
        )
        waypoints = [(w.x_m, w.y_m, w.yaw_rad) for w in plan.waypoints]
        path_m = np.asarray(plan.path_m, dtype=np.float64).reshape(-1, 2)
        fov, reach = plan.sensor_fov_rad, plan.sensor_range_m
        name = robot.robot_id
        scenes = (
            (t.TOPIC_PLAN_PATH, "foxglove.PosesInFrame", foxglove.path_message(path_m, now)),
            (
                t.TOPIC_PLAN_WAYPOINTS,
                "foxglove.SceneUpdate",
                foxglove.plan_scene(waypoints, path_m, fov, reach, now),
            ),
            (
                t.TOPIC_ROBOT_FOV,
                "foxglove.SceneUpdate",
                foxglove.fov_scene(fov, reach, now, robot_frame=self.frame(name)),
            ),
        )
        for topic, schema, message in scenes:
            self._log(self.topic(name, topic), schema, foxglove.encode(message), now, latch=True)
        self._alerts(robot, now)

    def feed_status(self, key: str, payload: bytes) -> None:
        received = self._receive("status", key, payload)
        if received is None:
            return
        status, robot, now = received
        self._wire(Keys(robot.robot_id).patrol_status, status, now)
        self._log(t.TOPIC_STATUS, "fare.PatrolStatus", status.to_bytes(), now, model=PatrolStatus)
        with self._lock:
            plan = robot.plan
            changed = status.goal_id != robot.goal_id
            robot.goal_id = status.goal_id
        index = status.waypoint_index
        if (
            not changed
            or plan is None
            or not status.goal_id
            or not 0 <= index < len(plan.waypoints)
        ):
            return
        goal = plan.waypoints[index]
        scene = foxglove.goal_scene(
            goal.x_m, goal.y_m, goal.yaw_rad, 0.1, f"goal: waypoint {index}", now
        )
        self._log(
            self.topic(robot.robot_id, t.TOPIC_GOAL),
            "foxglove.SceneUpdate",
            foxglove.encode(scene),
            now,
            latch=True,
        )

    def feed_revisit(self, key: str, payload: bytes) -> None:
        received = self._receive("revisit", key, payload)
        if received is None:
            return
        report, robot, now = received
        self._wire(Keys(robot.robot_id).patrol_revisit, report, now)
        self._log(
            t.TOPIC_REVISIT, "fare.RevisitReport", report.to_bytes(), now, model=RevisitReport
        )

    def feed_alert(self, key: str, payload: bytes) -> None:
        received = self._receive("alert", key, payload)
        if received is None:
            return
        alert, robot, now = received
        self._wire(Keys(robot.robot_id).patrol_alert, alert, now)
        with self._lock:
            if alert.active:
                robot.alerts[alert.alert_id] = alert
            else:
                robot.alerts.pop(alert.alert_id, None)
        state = "raised" if alert.active else "cleared"
        level = "warning" if alert.active else "info"
        self._log_line(robot, level, f"alert {state}: {alert.kind}: {alert.message}", now)
        self._alerts(robot, now)

    def feed_event(self, key: str, payload: bytes) -> None:
        received = self._receive("event", key, payload)
        if received is None:
            return
        event, robot, now = received
        self._wire(Keys(robot.robot_id).patrol_event, event, now)
        self._log_line(robot, "info", f"{event.kind}: {event.message}", now)

    def _log_line(self, robot: _Robot, level: str, text: str, now: int) -> None:
        message = foxglove.log_message(level, text, robot.robot_id, now)
        self._log(
            self.topic(robot.robot_id, t.TOPIC_LOG), "foxglove.Log", foxglove.encode(message), now
        )

    def _alerts(self, robot: _Robot, now: int) -> None:
        with self._lock:
            plan = robot.plan
            places = [(w.x_m, w.y_m) for w in plan.waypoints] if plan is not None else []
            annotations = foxglove.alert_annotations(robot.alerts.values(), places)
        scene = foxglove.alerts_scene(annotations, now, robot_frame=self.frame(robot.robot_id))
        topic = self.topic(robot.robot_id, t.TOPIC_ALERTS)
        self._log(topic, "foxglove.SceneUpdate", foxglove.encode(scene), now, latch=True)


def attach(
    bus: Bus, view: LiveView, robot_id: str = "*", *, query_timeout_s: float = 1.0
) -> list[Subscription]:
    """Subscribe ``view`` to one robot (or ``*``) and fetch the plan and status late-joiners
    need (the daemons' ``patrol/plan`` and ``patrol/status`` queryables)."""
    keys = Keys(robot_id)
    handles = [
        bus.subscribe(keys.patrol_plan, view.feed_plan),
        bus.subscribe(keys.patrol_status, view.feed_status),
        bus.subscribe(keys.patrol_revisit, view.feed_revisit),
        bus.subscribe(keys.patrol_alert, view.feed_alert),
        bus.subscribe(keys.patrol_event, view.feed_event),
        bus.subscribe(keys.pose, view.feed_pose),
    ]
    for reply in bus.get(keys.patrol_plan, timeout_s=query_timeout_s):
        plan = view.decoders["plan"].decode(reply)
        if plan is not None:
            view.feed_plan(Keys(plan.robot_id).patrol_plan, reply)
    for reply in bus.get(keys.patrol_status, timeout_s=query_timeout_s):
        status = view.decoders["status"].decode(reply)
        if status is not None:
            view.feed_status(Keys(status.robot_id).patrol_status, reply)
    return handles


class FoxgloveServer:
    """A ``LiveSink``: foxglove-sdk's WebSocket server on ``host:port`` (port 0: any free
    one, see ``port``), with its own context; read-only (no capabilities advertised, so
    clients can neither publish nor call anything). ``on_subscribe(topic)`` runs on a
    thread of ours when a client subscribes to a channel. ``close()`` stops it."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 8765,
        *,
        name: str = "fare-patrol",
        on_subscribe: Callable[[str], None] | None = None,
    ) -> None:
        import foxglove as sdk

        self._sdk = sdk
        self._context = sdk.Context()
        self._channels: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._on_subscribe = on_subscribe
        self._requests: list[str] = []
        self._wake = threading.Condition()
        self._closed = False
        self._server = sdk.start_server(
            name=name,
            host=host,
            port=port,
            capabilities=[],
            # the SDK's ServerListener protocol has defaults for what we do not implement
            server_listener=_Listener(self._subscribed),  # type: ignore[arg-type]
            context=self._context,
        )
        self.host = host
        self.port = int(self._server.port)
        self._thread = threading.Thread(target=self._relatch_loop, name="live-relatch", daemon=True)
        self._thread.start()

    def log(
        self,
        topic: str,
        schema_name: str,
        schema_encoding: str,
        schema_data: bytes,
        data: bytes,
        log_ns: int,
    ) -> None:
        with self._lock:
            if self._closed:
                return
            channel = self._channels.get(topic)
            if channel is None:
                schema = self._sdk.Schema(
                    name=schema_name, encoding=schema_encoding, data=schema_data
                )
                encoding = "protobuf" if schema_encoding == "protobuf" else "json"
                channel = self._channels[topic] = self._sdk.Channel(
                    topic, schema=schema, message_encoding=encoding, context=self._context
                )
        channel.log(data, log_time=log_ns)

    def _subscribed(self, topic: str) -> None:
        with self._wake:
            self._requests.append(topic)
            self._wake.notify()

    def _relatch_loop(self) -> None:
        while True:
            with self._wake:
                while not self._requests and not self._closed:
                    self._wake.wait()
                if self._closed:
                    return
                requests, self._requests = self._requests, []
            for topic in requests:
                if self._on_subscribe is not None:
                    try:
                        self._on_subscribe(topic)
                    except Exception:  # noqa: BLE001 - a failed re-send must not stop the loop
                        pass

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        with self._wake:
            self._wake.notify_all()
        self._server.stop()
        self._thread.join(timeout=5.0)


class _Listener:
    """foxglove-sdk ``ServerListener``: only subscriptions matter to us."""

    def __init__(self, subscribed: Callable[[str], None]) -> None:
        self._subscribed = subscribed

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self._subscribed(str(channel.topic))
