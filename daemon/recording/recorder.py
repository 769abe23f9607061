"""MCAP recorder: every message in and out, the map, plans, poses and the log; thread-safe.

Contract (docs/mcap.md lists every topic):

* Our pydantic messages are JSON (``message_encoding = "json"``) under a jsonschema named
  ``fare.<ClassName>``: the model's schema inlined and shaped for Foxglove-compatible
  viewers (``daemon/recording/schemas.py``). The ``foxglove.*`` channels are protobuf with
  the official Foxglove schemas (``daemon/recording/foxglove.py``).
* ``log_time`` is the recorder's time line, ``log_ns()``: the daemon's bridge (sim) time
  when it follows a simulator's clock, else wall time; it never decreases within a
  recorder (a value behind the last one is raised to it), so a restarted bridge cannot
  reorder the file. Foxglove plays a file by ``log_time``, so a 40x demo plays back at the
  robot's speed. ``publish_time`` is the message's ``stamp_s`` (bridge/sim time) in ns when
  known, else the log time; the report reads it as sim time. The ``timestamp`` fields
  inside Foxglove messages carry the log time (transform lookups line up with playback).
* Crash safety: the open chunk is closed and the stream flushed at least every
  ``flush_interval_s`` of wall time (on the next record, and by a background flusher
  thread when ``autoflush``), so a SIGKILL loses at most that much; that thread also
  fsyncs every ``fsync_interval_s`` (power cuts) and rotates quiet files on time.
  ``close()`` finishes the file (summary + index) and fsyncs it. Chunk and data-section
  CRCs are written. A file cut short is read back by ``daemon/recording/logread.py``.
* Rotation: a new file when the current one reaches ``rotate_bytes`` or is ``rotate_s``
  old (wall time). Every file starts with metadata (robot id, software version, plan id,
  map sha256, the wall time it was opened, the time base of ``log_time``) and repeats the
  latest map, plan and viewer scenes (goal, alerts, camera FoV), so each file stands alone.
* Write errors (``OSError``: disk full, I/O error, directory gone) never reach the
  caller: the recorder sets ``degraded``, calls ``on_degraded(message)`` once, abandons
  the broken file as it is (what was flushed stays readable) and every
  ``retry_interval_s`` tries a new file; when that works ``degraded`` is cleared and
  ``on_recovered(path)`` is called. Messages recorded while degraded are dropped and
  counted in ``dropped``.

Files are ``<directory>/<robot_id>-<UTC yyyymmddTHHMMSS>-<n>.mcap`` (wall time; ``n``
counts the files of this recorder from 0, skipping names already taken, so names stay
unique and sort in order).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any, Protocol

import numpy as np
from mcap.well_known import SchemaEncoding
from pydantic import BaseModel

from fare_patrol.daemon import resources
from fare_patrol.daemon.protocol import (
    Alert,
    Goal,
    PatrolStatus,
    PlanMessage,
    RevisitReport,
    RobotPose,
)
from fare_patrol.daemon.recording import foxglove
from fare_patrol.daemon.recording.schemas import model_schema
from fare_patrol.daemon.recording.topics import (
    TOPIC_ALERTS,
    TOPIC_GOAL,
    TOPIC_IDLENESS,
    TOPIC_LOG,
    TOPIC_MAP,
    TOPIC_MAP_INFO,
    TOPIC_PLAN,
    TOPIC_PLAN_PATH,
    TOPIC_PLAN_WAYPOINTS,
    TOPIC_REVISIT,
    TOPIC_ROBOT_FOV,
    TOPIC_ROBOT_POSE,
    TOPIC_STATUS,
    TOPIC_TF,
)
from fare_patrol.daemon.recording.writer import MAX_TIME_NS, McapWriter, Sticky
from fare_patrol.planner.grid import OccupancyGrid

PLAN_SCHEMA = "fare.Plan"
"""The schema name of ``/plan`` (the ``PlanMessage`` schema; ``patrol/plan`` calls it
``fare.PlanMessage``)."""
LIBRARY = "fare-patrol"
METADATA_NAME = "fare-patrol"
HEAT_INTERVAL_S = 10.0
"""Log-time seconds between two idleness heat maps (``record_revisit``)."""

CellSource = Callable[[], foxglove.CellIdleness]
"""Called by ``record_revisit`` only when a heat map is due (copying the cells costs)."""


def _dumps(obj: Any) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


def _ns(stamp_s: float | None) -> int | None:
    """Nanoseconds of a stamp; ``None`` (use the log time) when it has none or it is out of
    the uint64 range, so no stamp can overflow a record half-way through writing it."""
    if stamp_s is None or not math.isfinite(stamp_s) or stamp_s < 0:
        return None
    ns = round(stamp_s * 1e9)
    return ns if ns <= MAX_TIME_NS else None


class Recorder(McapWriter):
    """Thread-safe MCAP recorder (see the module docstring for the contract); the files are
    ``McapWriter``'s (``writer.py``: flushing, rotation, degraded mode, the time line).

    ``heat_interval_s`` is the log time between two idleness heat maps (``record_revisit``);
    the other options are ``McapWriter``'s. The constructor never raises for I/O problems:
    it starts degraded instead.
    """

    def __init__(
        self,
        directory: Path,
        robot_id: str,
        *,
        rotate_bytes: int = 256 * 2**20,
        rotate_s: float = 3600.0,
        flush_interval_s: float = 1.0,
        on_degraded: Callable[[str], None] | None = None,
        on_recovered: Callable[[Path], None] | None = None,
        wall_ns: Callable[[], int] = time.time_ns,
        log_ns: Callable[[], int] | None = None,
        time_base: str = "wall",
        retry_interval_s: float = 30.0,
        compression: str = "zstd",
        chunk_size: int = 256 * 1024,
        autoflush: bool = True,
        version: str | None = None,
        opener: Callable[[Path], IO[bytes]] | None = None,
        fsync_interval_s: float = 10.0,
        heat_interval_s: float = HEAT_INTERVAL_S,
    ) -> None:
        self.heat_interval_s = float(heat_interval_s)
        self._last_heat_ns: int | None = None
        self._waypoints_xy: list[tuple[float, float]] = []
        self._alerts: dict[str, Alert] = {}
        super().__init__(
            directory,
            robot_id,
            version=version or resources.version(),
            library=LIBRARY,
            metadata_name=METADATA_NAME,
            rotate_bytes=rotate_bytes,
            rotate_s=rotate_s,
            flush_interval_s=flush_interval_s,
            on_degraded=on_degraded,
            on_recovered=on_recovered,
            wall_ns=wall_ns,
            log_ns=log_ns,
            time_base=time_base,
            retry_interval_s=retry_interval_s,
            compression=compression,
            chunk_size=chunk_size,
            autoflush=autoflush,
            opener=opener,
            fsync_interval_s=fsync_interval_s,
            metadata={"plan_id": "", "map_sha256": ""},
        )

    def _known_schema(self, name: str) -> tuple[str, bytes]:
        """The official schema of the Foxglove types we write (protobuf)."""
        if name not in foxglove.MESSAGE_TYPES:
            raise KeyError(f"no schema registered under {name!r}")
        return SchemaEncoding.Protobuf, foxglove.schema_data(name)

    def record(
        self,
        topic: str,
        message: BaseModel,
        *,
        stamp_s: float | None = None,
        schema_name: str | None = None,
    ) -> None:
        """Record a pydantic message as JSON on ``topic`` (schema ``fare.<ClassName>``, or
        ``schema_name``).

        ``stamp_s`` defaults to the message's own ``stamp_s`` (or ``sim_time_s``) field.
        """
        if stamp_s is None:
            stamp = getattr(message, "stamp_s", getattr(message, "sim_time_s", None))
            stamp_s = float(stamp) if isinstance(stamp, int | float) else None
        schema_name = self._model_schema_name(type(message), schema_name)
        self._write(topic, schema_name, message.model_dump_json().encode(), _ns(stamp_s))

    def record_json(
        self, topic: str, schema_name: str, obj: Any, *, stamp_s: float | None = None
    ) -> None:
        """Record a JSON object under a schema registered with ``register_schema``."""
        self._write(topic, schema_name, _dumps(obj), _ns(stamp_s))

    def record_map(self, grid: OccupancyGrid, *, stamp_s: float) -> None:
        """The map as ``foxglove.Grid`` on ``/map`` plus ``fare.MapInfo`` on ``/map/info``."""
        now = self.log_ns()
        info = foxglove.MapInfo(
            stamp_s=max(0.0, stamp_s),
            source=str(grid.source),
            sha256=grid.sha256,
            rows=grid.rows,
            cols=grid.cols,
            resolution_m=grid.resolution_m,
            origin_x_m=grid.origin.x_m,
            origin_y_m=grid.origin.y_m,
            origin_yaw_rad=grid.origin.yaw_rad,
        )
        publish = _ns(stamp_s)
        info_name = self._model_schema_name(foxglove.MapInfo)
        grid_data = foxglove.encode(foxglove.grid_message(grid, now))
        items = [
            Sticky(TOPIC_MAP, "foxglove.Grid", grid_data, publish),
            Sticky(TOPIC_MAP_INFO, info_name, info.model_dump_json().encode(), publish),
        ]
        with self._lock:
            self._meta["map_sha256"] = grid.sha256
            self._write_sticky_locked(items, now)
        self._drain()

    def record_plan(self, message: PlanMessage) -> None:
        """The plan (``daemon.plans.plan_message``) as ``fare.Plan`` on ``/plan``, with
        ``foxglove.PosesInFrame`` on ``/plan/path``, a ``foxglove.SceneUpdate`` (waypoints,
        labels, FoV wedges, loop) on ``/plan/waypoints`` and the camera FoV frame-locked to
        the robot on ``/robot/fov``, all drawn from it."""
        now = self.log_ns()
        waypoints = [(w.x_m, w.y_m, w.yaw_rad) for w in message.waypoints]
        path_m = np.asarray(message.path_m, dtype=np.float64).reshape(-1, 2)
        fov_rad, range_m = message.sensor_fov_rad, message.sensor_range_m
        plan_scene = foxglove.plan_scene(waypoints, path_m, fov_rad, range_m, now)
        publish = _ns(message.stamp_s)
        plan_schema = self._model_schema_name(PlanMessage, PLAN_SCHEMA)
        items = [
            Sticky(TOPIC_PLAN, plan_schema, message.to_bytes(), publish),
            Sticky(
                TOPIC_PLAN_PATH,
                "foxglove.PosesInFrame",
                foxglove.encode(foxglove.path_message(path_m, now)),
                publish,
            ),
            Sticky(
                TOPIC_PLAN_WAYPOINTS, "foxglove.SceneUpdate", foxglove.encode(plan_scene), publish
            ),
            Sticky(
                TOPIC_ROBOT_FOV,
                "foxglove.SceneUpdate",
                foxglove.encode(foxglove.fov_scene(fov_rad, range_m, now)),
                publish,
            ),
        ]
        with self._lock:
            self._meta["plan_id"] = message.plan_id
            self._meta["map_sha256"] = message.map_sha256 or self._meta["map_sha256"]
            self._waypoints_xy = [(x, y) for x, y, _ in waypoints]
            if TOPIC_ALERTS not in self._sticky:  # the topic exists before the first alert
                empty = foxglove.encode(foxglove.alerts_scene([], now))
                items.append(Sticky(TOPIC_ALERTS, "foxglove.SceneUpdate", empty, publish))
            self._write_sticky_locked(items, now)
            if self._file is not None:
                try:
                    self._file.writer.add_metadata("plan", self._metadata())
                except OSError as error:
                    self._degrade(error)
        self._drain()

    def record_pose(self, pose: RobotPose) -> None:
        """``foxglove.PoseInFrame`` on ``/robot/pose`` and ``map -> base_link`` on ``/tf``."""
        now = self.log_ns()
        publish = _ns(pose.stamp_s)
        pose_data = foxglove.encode(foxglove.pose_in_frame(pose.x_m, pose.y_m, pose.yaw_rad, now))
        tf_data = foxglove.encode(foxglove.frame_transform(pose.x_m, pose.y_m, pose.yaw_rad, now))
        with self._lock:
            self._write_locked(TOPIC_ROBOT_POSE, "foxglove.PoseInFrame", pose_data, publish, now)
            self._write_locked(TOPIC_TF, "foxglove.FrameTransform", tf_data, publish, now)
        self._drain()

    def record_log(
        self, level: str, message: str, *, stamp_s: float, name: str = "fare-patrol"
    ) -> None:
        """A ``foxglove.Log`` on ``/log`` (level: debug, info, warning, error, fatal)."""
        now = self.log_ns()
        data = foxglove.encode(foxglove.log_message(level, message, name, now))
        self._write(TOPIC_LOG, "foxglove.Log", data, _ns(stamp_s), log_ns=now)

    def record_goal(self, goal: Goal) -> None:
        """The goal just sent, drawn on ``/patrol/goal`` (``foxglove.SceneUpdate``: arrow,
        tolerance circle, label ``goal <seq>``); repeated in every new file."""
        now = self.log_ns()
        label = f"goal: waypoint {goal.seq}"
        scene = foxglove.goal_scene(
            goal.x_m, goal.y_m, goal.yaw_rad, goal.xy_tolerance_m, label, now
        )
        item = Sticky(TOPIC_GOAL, "foxglove.SceneUpdate", foxglove.encode(scene), _ns(goal.stamp_s))
        with self._lock:
            self._write_sticky_locked([item], now)
        self._drain()

    def record_alert(self, alert: Alert) -> None:
        """Update the active alerts drawn on ``/patrol/alerts`` (``foxglove.SceneUpdate``):
        an alert of a waypoint as a red ring and label at it, the others as labels over the
        robot; a cleared alert disappears. Repeated in every new file."""
        now = self.log_ns()
        with self._lock:
            if alert.active:
                self._alerts[alert.alert_id] = alert
            else:
                self._alerts.pop(alert.alert_id, None)
            annotations = foxglove.alert_annotations(self._alerts.values(), self._waypoints_xy)
            data = foxglove.encode(foxglove.alerts_scene(annotations, now))
            item = Sticky(TOPIC_ALERTS, "foxglove.SceneUpdate", data, _ns(alert.stamp_s))
            self._write_sticky_locked([item], now)
        self._drain()

    def record_status(self, status: PatrolStatus) -> None:
        """The daemon's status again on ``/patrol/status``: one topic for every robot, so a
        layout picks the robot with a variable (``/patrol/status{robot_id==$robot}``)."""
        self.record(TOPIC_STATUS, status, stamp_s=status.stamp_s)

    def record_revisit(self, report: RevisitReport, cells: CellSource | None = None) -> None:
        """The revisit report again on ``/patrol/revisit`` (as ``record_status``) and, when
        ``heat_interval_s`` of log time passed since the last one, the idleness heat map
        (``foxglove.idleness_grid`` of ``cells()``) on ``/revisit/idleness``."""
        self.record(TOPIC_REVISIT, report, stamp_s=report.stamp_s)
        if cells is None:
            return
        now = self.log_ns()
        with self._lock:
            last = self._last_heat_ns
            if last is not None and now - last < self.heat_interval_s * 1e9:
                return
            self._last_heat_ns = now
        data = foxglove.encode(foxglove.idleness_grid(cells(), now))
        self._write(TOPIC_IDLENESS, "foxglove.Grid", data, _ns(report.stamp_s), log_ns=now)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _model_schema_name(self, model: type[BaseModel], name: str | None = None) -> str:
        name = name or f"fare.{model.__name__}"
        if name not in self._schemas:
            data = _dumps(model_schema(model, name))
            with self._lock:
                self._schemas.setdefault(name, (SchemaEncoding.JSONSchema, data))
        return name


class RecordSink(Protocol):
    """What the daemon records through: ``Recorder`` writes MCAP, ``NullRecorder`` nothing.

    Every method is thread-safe and never raises for an I/O problem (the recorder degrades
    and says so through its hooks); ``degraded``, ``files``, ``messages_written`` and
    ``dropped`` describe what happened.
    """

    degraded: bool
    files: list[Path]
    messages_written: int
    dropped: int
    last_error: str

    @property
    def current_file(self) -> Path | None: ...

    def record(
        self,
        topic: str,
        message: BaseModel,
        *,
        stamp_s: float | None = None,
        schema_name: str | None = None,
    ) -> None: ...

    def record_json(
        self, topic: str, schema_name: str, obj: Any, *, stamp_s: float | None = None
    ) -> None: ...

    def register_schema(self, name: str, schema: dict[str, Any]) -> None: ...

    def record_map(self, grid: OccupancyGrid, *, stamp_s: float) -> None: ...

    def record_plan(self, message: PlanMessage) -> None: ...

    def record_pose(self, pose: RobotPose) -> None: ...

    def record_log(
        self, level: str, message: str, *, stamp_s: float, name: str = "fare-patrol"
    ) -> None: ...

    def record_goal(self, goal: Goal) -> None: ...

    def record_alert(self, alert: Alert) -> None: ...

    def record_status(self, status: PatrolStatus) -> None: ...

    def record_revisit(self, report: RevisitReport, cells: CellSource | None = None) -> None: ...

    def log_ns(self) -> int: ...

    def flush(self) -> None: ...

    def close(self) -> None: ...


class NullRecorder:
    """A ``RecordSink`` that records nothing (unit tests, recording disabled)."""

    def __init__(self) -> None:
        self.degraded = False
        self.files: list[Path] = []
        self.messages_written = 0
        self.dropped = 0
        self.last_error = ""

    @property
    def current_file(self) -> Path | None:
        return None

    def record(
        self,
        topic: str,
        message: BaseModel,
        *,
        stamp_s: float | None = None,
        schema_name: str | None = None,
    ) -> None:
        pass

    def record_json(
        self, topic: str, schema_name: str, obj: Any, *, stamp_s: float | None = None
    ) -> None:
        pass

    def register_schema(self, name: str, schema: dict[str, Any]) -> None:
        pass

    def record_map(self, grid: OccupancyGrid, *, stamp_s: float) -> None:
        pass

    def record_plan(self, message: PlanMessage) -> None:
        pass

    def record_pose(self, pose: RobotPose) -> None:
        pass

    def record_log(
        self, level: str, message: str, *, stamp_s: float, name: str = "fare-patrol"
    ) -> None:
        pass

    def record_goal(self, goal: Goal) -> None:
        pass

    def record_alert(self, alert: Alert) -> None:
        pass

    def record_status(self, status: PatrolStatus) -> None:
        pass

    def record_revisit(self, report: RevisitReport, cells: CellSource | None = None) -> None:
        pass

    def log_ns(self) -> int:
        return time.time_ns()

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self) -> NullRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        pass


def _sinks_satisfy_the_protocol(recorder: Recorder, null: NullRecorder) -> list[RecordSink]:
    """Never called: mypy checks here that both classes satisfy ``RecordSink``."""
    return [recorder, null]
