"""Extraction: a patrol log's records streamed and reduced to ``LogData`` (the report's input).

Poses are thinned to one per ``POSE_KEEP_PERIOD_S`` of sim time (every stamp still counts for
gaps), so a 24 h log stays well inside memory and time budgets (``daemon.recording.logread``
reads and salvages the files).
"""

from __future__ import annotations

import json
import math
from array import array
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError

from fare_patrol.daemon.protocol import Alert, Goal, GoalStatus, PatrolEvent, PlanMessage
from fare_patrol.daemon.recording.logread import LogFormatError, LogRecord, ReadResult, read_logs
from fare_patrol.daemon.recording.topics import TOPIC_NAV2_GOAL
from fare_patrol.planner.grid import OccupancyGrid
from fare_patrol.planner.types import SensorModel

POSE_KEEP_PERIOD_S = 0.2
"""Poses are decoded at most this often (sim time); every stamp still counts for gaps."""


@dataclass(frozen=True, slots=True)
class PlanInfo:
    """A plan as recorded on ``/plan`` (``fare.Plan``)."""

    plan_id: str
    stamp_s: float
    waypoints: tuple[tuple[float, float, float], ...]
    path_m: tuple[tuple[float, float], ...]
    leg_times_s: tuple[float, ...]
    revisit_time_s: float
    coverage: float
    sensor: SensorModel
    robot_radius_m: float

    @classmethod
    def from_message(cls, message: PlanMessage) -> PlanInfo:
        """From the recorded ``PlanMessage`` (``/plan``); a plan recorded without a sensor
        model gets the default one."""
        default = SensorModel()
        legs = tuple(float(t) for t in message.leg_times_s)
        return cls(
            plan_id=message.plan_id,
            stamp_s=message.stamp_s,
            waypoints=tuple((w.x_m, w.y_m, w.yaw_rad) for w in message.waypoints),
            path_m=tuple((float(x), float(y)) for x, y in message.path_m),
            leg_times_s=legs,
            revisit_time_s=float(message.metrics.get("revisit_time_s", sum(legs))),
            coverage=float(message.metrics.get("coverage", 0.0)),
            sensor=SensorModel(
                message.sensor_fov_rad or default.fov_rad,
                message.sensor_range_m or default.range_m,
            ),
            robot_radius_m=message.robot_radius_m or 0.15,
        )


@dataclass(frozen=True, slots=True)
class LogLine:
    """A line of the recorded log (``/log``): sim time, ``foxglove.Log`` level, text."""

    stamp_s: float
    level: int
    message: str


@dataclass
class LogData:
    """What the report needs from a log, reduced while streaming it."""

    result: ReadResult
    robot_ids: list[str] = field(default_factory=list)
    grid: OccupancyGrid | None = None
    map_info: dict[str, Any] = field(default_factory=dict)
    plans: dict[str, PlanInfo] = field(default_factory=dict)
    stamps_s: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    """Stamp of every pose message (for gaps)."""
    poses: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 4)))
    """Decoded poses ``(stamp_s, x_m, y_m, yaw_rad)``, at most one per ``POSE_KEEP_PERIOD_S``."""
    pose_topic: str = ""
    goals: dict[str, Goal] = field(default_factory=dict)
    statuses: list[GoalStatus] = field(default_factory=list)
    events: list[PatrolEvent] = field(default_factory=list)
    alerts: list[Alert] = field(default_factory=list)
    logs: list[LogLine] = field(default_factory=list)
    messages: int = 0

    @property
    def start_s(self) -> float:
        candidates = [e.stamp_s for e in self.events[:1]]
        if len(self.stamps_s):
            candidates.append(float(self.stamps_s.min()))
        return min(candidates) if candidates else 0.0

    @property
    def end_s(self) -> float:
        candidates = [e.stamp_s for e in self.events[-1:]]
        if len(self.stamps_s):
            candidates.append(float(self.stamps_s.max()))
        return max(candidates) if candidates else 0.0


def _suffix(topic: str) -> tuple[str | None, str]:
    parts = topic.split("/")
    if len(parts) >= 4 and parts[0] == "fare":
        return parts[1], "/".join(parts[2:])
    return None, topic


_WANTED_SUFFIXES = frozenset(
    {"bridge/pose", "bridge/goal", "bridge/status", "patrol/event", "patrol/alert"}
)
_WANTED_TOPICS = frozenset({"/map", "/map/info", "/plan", "/robot/pose", "/log", TOPIC_NAV2_GOAL})


def _wanted(topic: str) -> bool:
    return topic in _WANTED_TOPICS or _suffix(topic)[1] in _WANTED_SUFFIXES


class _TopicChooser:
    """The report's topic filter: ``/robot/pose`` duplicates the bridge poses, so it is read
    only until a ``fare/<id>/bridge/pose`` channel has been seen (a fallback for logs of
    recorders that keep only the Foxglove pose)."""

    def __init__(self) -> None:
        self.bridge_pose_seen = False

    def __call__(self, topic: str) -> bool:
        if topic == "/robot/pose":
            return not self.bridge_pose_seen
        if _suffix(topic)[1] == "bridge/pose":
            self.bridge_pose_seen = True
        return _wanted(topic)


class _PoseStream:
    """Every stamp, and decoded poses thinned to one per ``keep_period_s``."""

    def __init__(self, keep_period_s: float) -> None:
        self.keep_ns = int(keep_period_s * 1e9)
        self.stamps = array("d")
        self.kept = array("d")
        self.last_kept_ns = -(2**62)

    def add(self, record: LogRecord, foxglove: bool) -> None:
        publish = record.publish_time_ns
        if publish > 0:
            self.stamps.append(publish / 1e9)
            if publish - self.last_kept_ns < self.keep_ns:
                return
        obj = record.json()
        if foxglove:
            pose = obj["pose"]
            q = pose["orientation"]
            values = (
                publish / 1e9,
                float(pose["position"]["x"]),
                float(pose["position"]["y"]),
                2.0 * math.atan2(float(q["z"]), float(q["w"])),
            )
        else:
            values = (float(obj["stamp_s"]), float(obj["x_m"]), float(obj["y_m"]), obj["yaw_rad"])
            if publish <= 0:
                self.stamps.append(values[0])
        self.kept.extend(values)
        self.last_kept_ns = publish if publish > 0 else int(values[0] * 1e9)


def extract(result: ReadResult, *, keep_period_s: float = POSE_KEEP_PERIOD_S) -> LogData:
    """Stream ``result``'s records into a ``LogData`` (raises ``LogFormatError`` on bad data)."""
    from fare_patrol.daemon.recording.foxglove import grid_from_message

    data = LogData(result=result)
    bridge = _PoseStream(keep_period_s)
    fox = _PoseStream(keep_period_s)
    suffixes: dict[str, str] = {}
    for record in result.records:
        data.messages += 1
        suffix = suffixes.get(record.topic)
        if suffix is None:
            robot, suffix = _suffix(record.topic)
            suffixes[record.topic] = suffix
            if robot is not None and robot not in data.robot_ids:
                data.robot_ids.append(robot)
        try:
            if suffix == "bridge/pose":
                bridge.add(record, foxglove=False)
            elif record.topic == "/robot/pose":
                fox.add(record, foxglove=True)
            elif suffix == "patrol/event":
                data.events.append(PatrolEvent.model_validate_json(record.data))
            elif suffix == "bridge/goal":
                goal = Goal.model_validate_json(record.data)
                data.goals[goal.goal_id] = goal
            elif record.topic == TOPIC_NAV2_GOAL:  # the nav2 bridge's goals (daemon's view)
                goal = Goal.model_validate(json.loads(record.data)["goal"])
                data.goals[goal.goal_id] = goal
            elif suffix == "bridge/status":
                data.statuses.append(GoalStatus.model_validate_json(record.data))
            elif suffix == "patrol/alert":
                data.alerts.append(Alert.model_validate_json(record.data))
            elif record.topic == "/plan":
                plan = PlanInfo.from_message(PlanMessage.model_validate_json(record.data))
                data.plans.setdefault(plan.plan_id, plan)
            elif record.topic == "/map" and data.grid is None:
                data.grid = grid_from_message(record.json(), source="/map")
            elif record.topic == "/map/info" and not data.map_info:
                data.map_info = record.json()
            elif record.topic == "/log":
                entry = record.json()
                level, text = int(entry.get("level", 0)), str(entry.get("message", ""))
                data.logs.append(LogLine(record.publish_time_ns / 1e9, level, text))
        except (KeyError, TypeError, ValueError) as error:
            path = result.files[0].path if result.files else "<log>"
            problem = f"bad {record.schema_name} message on {record.topic!r}: {_why(error)}"
            raise LogFormatError(path, problem) from None
    stream = bridge if len(bridge.kept) else fox
    data.pose_topic = "bridge/pose" if stream is bridge else "/robot/pose"
    data.stamps_s = np.frombuffer(stream.stamps, dtype=np.float64).copy()
    data.poses = np.frombuffer(stream.kept, dtype=np.float64).reshape(-1, 4).copy()
    data.events.sort(key=lambda e: e.stamp_s)
    data.alerts.sort(key=lambda e: e.stamp_s)
    return data


def _why(error: Exception) -> str:
    """One line: a validation error's first problem (field and message), else the repr."""
    if isinstance(error, ValidationError) and error.errors():
        first = error.errors()[0]
        where = ".".join(str(part) for part in first["loc"]) or "message"
        return f"{where}: {first['msg']}"
    return repr(error)


def read_log(paths: Sequence[Path | str]) -> LogData:
    """Read the MCAP files ``paths`` (in time order, salvaging cut files) into ``LogData``."""
    return extract(read_logs(paths, topics=_TopicChooser()))
