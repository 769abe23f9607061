"""``fare-patrol report``: what a recorded patrol did, from its MCAP files (markdown, PNGs, JSON).

Definitions (``docs/report.md``; every duration is sim time, from message stamps):

* **run**: from the first to the last stamp in the log (poses and events).
* **plan segment**: the time a plan was active, from its ``started``/``plan_swapped`` event
  (or its ``/plan`` record) to the next one or the end of the run.
* **visit** of waypoint ``i``: a ``goal_reached`` event of the daemon for a goal to waypoint
  ``i`` (``PatrolEvent.data.seq``) — the bridge reported the robot at the waypoint facing its
  yaw within tolerance. Without events (foreign recorder) a ``GoalStatus`` ``reached`` for a
  recorded ``Goal`` counts.
* **waypoint idleness** (patrolling literature): at time ``t``, ``t`` minus the last visit (or
  the start of the plan segment). Per waypoint: ``worst`` is the longest such interval,
  including the open one at the end of the segment; ``average`` is its time average
  ``sum(gap^2) / (2 * segment length)``; ``mean_revisit_s`` the mean time between visits.
* **loop**: a ``loop_completed`` event (the daemon counts a loop when the patrol gets back to
  the waypoint the loop started at); its measured time is the event's ``loop_time_s`` and
  the planned time is the plan's revisit time.
* **coverage per loop**: the union of the cells seen from the driven poses during the loop
  (``planner.visibility``: exact rule, the plan's sensor), over the plan's floor (the free
  component of the first waypoint). Poses are evaluated every ``sample_step_m`` /
  ``sample_step_deg`` of motion (and at least every ``sample_max_dt_s``).
* **cell idleness** (``idleness.png``): per floor cell the longest time it went unseen, from
  the same evaluations, including the time before it was first seen and after it was last
  seen; cells never seen are marked apart.
* **pose gap**: consecutive pose stamps more than ``gap_factor`` x the nominal (median)
  period apart. **stall**: the robot stood still (< 5 cm, < 3 deg) for at least
  ``stall_min_s`` while a goal it had not reached was outstanding.

The reading is streamed (``daemon.logread``) and reduced to arrays of sampled poses and a
few lists of events, so a 24 h log stays well inside memory and time budgets.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from array import array
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fare_patrol.daemon.logread import LogFormatError, LogRecord, ReadResult, read_logs
from fare_patrol.planner.grid import OccupancyGrid, Pose
from fare_patrol.planner.types import SensorModel

__all__ = [
    "AlertSpan",
    "GoalProblem",
    "LogData",
    "LoopStat",
    "PlanInfo",
    "Report",
    "WaypointStat",
    "add_arguments",
    "analyse",
    "build_report",
    "extract",
    "run",
    "write_report",
]

DEFAULT_GAP_FACTOR = 5.0
DEFAULT_STALL_MIN_S = 10.0
DEFAULT_SAMPLE_STEP_M = 0.25
DEFAULT_SAMPLE_STEP_DEG = 15.0
DEFAULT_SAMPLE_MAX_DT_S = 5.0
POSE_KEEP_PERIOD_S = 0.2
"""Poses are decoded at most this often (sim time); every stamp still counts for gaps."""
_EPOCH_S = 1e-3
"""Run-relative times start at 1 ms, so 0 can mean "never seen"."""
_STILL_M = 0.05
_STILL_RAD = math.radians(3.0)
_TERMINAL_KINDS = frozenset({"goal_reached", "goal_failed", "goal_timeout"})
_PROBLEM_KINDS = ("goal_failed", "goal_timeout", "goal_skipped")


# --- extracted data ------------------------------------------------------------------------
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
    def from_json(cls, obj: dict[str, Any]) -> PlanInfo:
        metrics = obj.get("metrics", {}) or {}
        default = SensorModel()
        return cls(
            plan_id=str(obj["plan_id"]),
            stamp_s=float(obj.get("stamp_s", 0.0)),
            waypoints=tuple(
                (float(w["x_m"]), float(w["y_m"]), float(w["yaw_rad"])) for w in obj["waypoints"]
            ),
            path_m=tuple((float(p[0]), float(p[1])) for p in obj.get("path_m", [])),
            leg_times_s=tuple(float(t) for t in obj.get("leg_times_s", [])),
            revisit_time_s=float(metrics.get("revisit_time_s", sum(obj.get("leg_times_s", [])))),
            coverage=float(metrics.get("coverage", 0.0)),
            sensor=SensorModel(
                float(obj.get("sensor_fov_rad", default.fov_rad)),
                float(obj.get("sensor_range_m", default.range_m)),
            ),
            robot_radius_m=float(obj.get("robot_radius_m", 0.15)),
        )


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
    goals: dict[str, dict[str, Any]] = field(default_factory=dict)
    statuses: list[dict[str, Any]] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    alerts: list[dict[str, Any]] = field(default_factory=list)
    logs: list[dict[str, Any]] = field(default_factory=list)
    messages: int = 0

    @property
    def start_s(self) -> float:
        candidates = [e["stamp_s"] for e in self.events[:1]]
        if len(self.stamps_s):
            candidates.append(float(self.stamps_s.min()))
        return min(candidates) if candidates else 0.0

    @property
    def end_s(self) -> float:
        candidates = [e["stamp_s"] for e in self.events[-1:]]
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
_WANTED_TOPICS = frozenset({"/map", "/map/info", "/plan", "/robot/pose", "/log"})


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
    from fare_patrol.daemon.foxglove import grid_from_message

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
                data.events.append(record.json())
            elif suffix == "bridge/goal":
                goal = record.json()
                data.goals[str(goal["goal_id"])] = goal
            elif suffix == "bridge/status":
                data.statuses.append(record.json())
            elif suffix == "patrol/alert":
                data.alerts.append(record.json())
            elif record.topic == "/plan":
                plan = PlanInfo.from_json(record.json())
                data.plans.setdefault(plan.plan_id, plan)
            elif record.topic == "/map" and data.grid is None:
                data.grid = grid_from_message(record.json(), source="/map")
            elif record.topic == "/map/info" and not data.map_info:
                data.map_info = record.json()
            elif record.topic == "/log":
                entry = record.json()
                data.logs.append(
                    {
                        "stamp_s": record.publish_time_ns / 1e9,
                        "level": entry.get("level", 0),
                        "message": entry.get("message", ""),
                    }
                )
        except (KeyError, TypeError, ValueError) as error:
            path = result.files[0].path if result.files else "<log>"
            raise LogFormatError(
                path, f"bad {record.schema_name} message on {record.topic!r}: {error!r}"
            ) from None
    stream = bridge if len(bridge.kept) else fox
    data.pose_topic = "bridge/pose" if stream is bridge else "/robot/pose"
    data.stamps_s = np.frombuffer(stream.stamps, dtype=np.float64).copy()
    data.poses = np.frombuffer(stream.kept, dtype=np.float64).reshape(-1, 4).copy()
    data.events.sort(key=lambda e: float(e.get("stamp_s", 0.0)))
    data.alerts.sort(key=lambda e: float(e.get("stamp_s", 0.0)))
    return data


# --- results -------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class WaypointStat:
    plan_id: str
    index: int
    visits: int
    worst_idleness_s: float
    worst_until_s: float
    """When the worst interval ended (the visit that closed it, or the end of the segment)."""
    average_idleness_s: float
    mean_revisit_s: float | None
    worst_arrival_s: float | None
    """Longest time from sending the goal (first attempt) to reaching this waypoint."""
    planned_arrival_s: float | None


@dataclass(frozen=True, slots=True)
class LoopStat:
    loop: int
    plan_id: str
    start_s: float
    end_s: float
    measured_s: float
    planned_s: float
    coverage: float | None
    planned_coverage: float


@dataclass(frozen=True, slots=True)
class GoalProblem:
    stamp_s: float
    kind: str
    waypoint: int
    attempt: int | None
    reason: str


@dataclass(frozen=True, slots=True)
class AlertSpan:
    alert_id: str
    kind: str
    raised_s: float
    cleared_s: float | None
    message: str
    waypoint: int | None


@dataclass(frozen=True, slots=True)
class Interval:
    start_s: float
    duration_s: float
    waypoint: int | None = None


@dataclass
class Report:
    """Everything in report.md / report.json (arrays are kept out of the JSON)."""

    robot_ids: list[str]
    files: list[dict[str, Any]]
    salvaged: bool
    lost_bytes: int
    lost_span_s: float
    messages: int
    start_s: float
    end_s: float
    plans: list[dict[str, Any]]
    loops: list[LoopStat]
    waypoints: list[WaypointStat]
    problems: list[GoalProblem]
    alerts: list[AlertSpan]
    replans: list[dict[str, Any]]
    pose_gaps: list[Interval]
    pose_period_s: float
    stalls: list[Interval]
    coverage_total: float | None
    cells_never_seen: int
    floor_cells: int
    worst_cell_idleness_s: float
    timeline: dict[str, list[float]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        return out


@dataclass
class _Arrays:
    """Big per-cell arrays for the pictures (not in the JSON)."""

    floor: NDArray[np.bool_] | None = None
    worst_cell_s: NDArray[np.float64] | None = None
    never_seen: NDArray[np.bool_] | None = None
    trajectory: NDArray[np.float64] | None = None


# --- analysis ------------------------------------------------------------------------------
def _activations(data: LogData) -> list[tuple[float, str]]:
    """``(stamp_s, plan_id)`` whenever a plan became active, in time order."""
    found: list[tuple[float, str]] = []
    for event in data.events:
        if event.get("kind") in ("started", "plan_swapped"):
            plan_id = str(event.get("data", {}).get("plan_id", ""))
            if plan_id:
                found.append((float(event["stamp_s"]), plan_id))
    if not found:
        found = sorted((plan.stamp_s, plan.plan_id) for plan in data.plans.values())
    return found


def _segments(data: LogData) -> list[tuple[str, float, float]]:
    """``(plan_id, start_s, end_s)`` of every plan segment."""
    activations = _activations(data)
    end = data.end_s
    out: list[tuple[str, float, float]] = []
    for index, (start, plan_id) in enumerate(activations):
        stop = activations[index + 1][0] if index + 1 < len(activations) else end
        if out and out[-1][0] == plan_id:
            out[-1] = (plan_id, out[-1][1], stop)  # a restart that kept the plan
        else:
            out.append((plan_id, start, stop))
    if out:
        # the first plan was active from the start of the log, even if its ``started`` event
        # is stamped after the first goal (the daemon stamps it before the bridge clock syncs)
        out[0] = (out[0][0], min(out[0][1], data.start_s), out[0][2])
    return out


def _visits(data: LogData) -> list[tuple[float, int, str]]:
    """``(stamp_s, waypoint, goal_id)`` of every visit."""
    visits: list[tuple[float, int, str]] = []
    for event in data.events:
        if event.get("kind") == "goal_reached":
            info = event.get("data", {})
            if "seq" in info:
                visits.append((float(event["stamp_s"]), int(info["seq"]), str(info.get("goal_id"))))
    if visits or data.events:
        return visits
    for status in data.statuses:
        goal = data.goals.get(str(status.get("goal_id")))
        if status.get("state") == "reached" and goal is not None:
            visits.append((float(status["stamp_s"]), int(goal["seq"]), str(goal["goal_id"])))
    return sorted(visits)


def _goal_plan(
    data: LogData, goal_id: str, stamp_s: float, segments: Sequence[tuple[str, float, float]]
) -> str:
    goal = data.goals.get(goal_id)
    if goal is not None and goal.get("plan_id"):
        return str(goal["plan_id"])
    for plan_id, start, end in segments:
        if start <= stamp_s <= end:
            return plan_id
    return segments[-1][0] if segments else ""


def _first_sent(data: LogData) -> dict[str, float]:
    """goal_id -> when the first attempt at that waypoint visit was sent."""
    first: dict[str, float] = {}
    pending_start: float | None = None
    for event in data.events:
        kind = event.get("kind")
        info = event.get("data", {})
        if kind == "goal_sent":
            if pending_start is None:
                pending_start = float(event["stamp_s"])
            first[str(info.get("goal_id"))] = pending_start
        elif kind in ("goal_reached", "goal_skipped", "plan_swapped", "paused", "stopped"):
            pending_start = None
    return first


def _waypoint_stats(
    data: LogData,
    segments: Sequence[tuple[str, float, float]],
    visits: Sequence[tuple[float, int, str]],
) -> list[WaypointStat]:
    first_sent = _first_sent(data)
    stats: list[WaypointStat] = []
    for plan_id, start, end in segments:
        plan = data.plans.get(plan_id)
        count = len(plan.waypoints) if plan else 1 + max((v[1] for v in visits), default=-1)
        length = max(end - start, 1e-9)
        for index in range(count):
            times = [
                t
                for t, seq, goal_id in visits
                if seq == index
                and start <= t <= end
                and _goal_plan(data, goal_id, t, segments) == plan_id
            ]
            edges = [start, *times, end]
            gaps = np.diff(np.asarray(edges, dtype=np.float64))
            worst_at = int(np.argmax(gaps))
            arrivals = [
                t - first_sent[goal_id]
                for t, seq, goal_id in visits
                if seq == index and start <= t <= end and goal_id in first_sent
            ]
            planned = None
            if plan and len(plan.leg_times_s) == len(plan.waypoints):
                planned = plan.leg_times_s[(index - 1) % len(plan.waypoints)]
            stats.append(
                WaypointStat(
                    plan_id=plan_id,
                    index=index,
                    visits=len(times),
                    worst_idleness_s=float(gaps[worst_at]),
                    worst_until_s=float(edges[worst_at + 1]),
                    average_idleness_s=float((gaps**2).sum() / (2.0 * length)),
                    mean_revisit_s=float(np.mean(np.diff(times))) if len(times) > 1 else None,
                    worst_arrival_s=max(arrivals) if arrivals else None,
                    planned_arrival_s=planned,
                )
            )
    return stats


def _loops(data: LogData) -> list[LoopStat]:
    loops: list[LoopStat] = []
    for event in data.events:
        if event.get("kind") != "loop_completed":
            continue
        info = event.get("data", {})
        end = float(event["stamp_s"])
        measured = float(info.get("loop_time_s", 0.0))
        plan_id = str(info.get("plan_id", ""))
        plan = data.plans.get(plan_id)
        planned = float(info.get("planned_s", plan.revisit_time_s if plan else 0.0))
        loops.append(
            LoopStat(
                loop=int(info.get("loop", len(loops) + 1)),
                plan_id=plan_id,
                start_s=end - measured,
                end_s=end,
                measured_s=measured,
                planned_s=planned,
                coverage=None,
                planned_coverage=plan.coverage if plan else 0.0,
            )
        )
    return loops


def _problems(data: LogData) -> list[GoalProblem]:
    out: list[GoalProblem] = []
    for event in data.events:
        kind = str(event.get("kind"))
        if kind not in _PROBLEM_KINDS:
            continue
        info = event.get("data", {})
        attempt = info.get("attempt", info.get("attempts"))
        out.append(
            GoalProblem(
                stamp_s=float(event["stamp_s"]),
                kind=kind,
                waypoint=int(info.get("seq", -1)),
                attempt=int(attempt) if attempt is not None else None,
                reason=str(info.get("reason") or event.get("message", "")),
            )
        )
    return out


def _alerts(data: LogData) -> list[AlertSpan]:
    open_: dict[str, dict[str, Any]] = {}
    spans: list[AlertSpan] = []
    for alert in data.alerts:
        alert_id = str(alert.get("alert_id"))
        if alert.get("active"):
            open_.setdefault(alert_id, alert)
        elif alert_id in open_:
            raised = open_.pop(alert_id)
            spans.append(_span(raised, float(alert["stamp_s"])))
    spans.extend(_span(raised, None) for raised in open_.values())
    return sorted(spans, key=lambda span: span.raised_s)


def _span(alert: dict[str, Any], cleared_s: float | None) -> AlertSpan:
    waypoint = alert.get("waypoint_index")
    return AlertSpan(
        alert_id=str(alert.get("alert_id")),
        kind=str(alert.get("kind")),
        raised_s=float(alert["stamp_s"]),
        cleared_s=cleared_s,
        message=str(alert.get("message", "")),
        waypoint=int(waypoint) if waypoint is not None else None,
    )


def _replans(data: LogData) -> list[dict[str, Any]]:
    out = []
    for event in data.events:
        if event.get("kind") == "plan_swapped":
            info = event.get("data", {})
            out.append(
                {
                    "stamp_s": float(event["stamp_s"]),
                    "old_plan_id": str(info.get("old_plan_id", "")),
                    "plan_id": str(info.get("plan_id", "")),
                    "start_index": info.get("start_index"),
                }
            )
    return out


def _pose_gaps(stamps_s: NDArray[np.float64], factor: float) -> tuple[list[Interval], float]:
    if len(stamps_s) < 3:
        return [], 0.0
    diffs = np.diff(stamps_s)
    positive = diffs[diffs > 0]
    if not len(positive):
        return [], 0.0
    period = float(np.median(positive))
    where = np.nonzero(diffs > factor * period)[0]
    gaps = [Interval(float(stamps_s[i]), float(diffs[i])) for i in where]
    return gaps, period


def _outstanding_goals(data: LogData) -> list[tuple[float, float, int, tuple[float, float]]]:
    """``(sent_s, ended_s, seq, (x, y))`` for every goal the daemon sent."""
    sent: dict[str, tuple[float, int]] = {}
    ended: dict[str, float] = {}
    order: list[str] = []
    for event in data.events:
        info = event.get("data", {})
        goal_id = str(info.get("goal_id", ""))
        kind = event.get("kind")
        if kind == "goal_sent" and goal_id:
            sent[goal_id] = (float(event["stamp_s"]), int(info.get("seq", -1)))
            order.append(goal_id)
        elif kind in _TERMINAL_KINDS and goal_id:
            ended.setdefault(goal_id, float(event["stamp_s"]))
    out = []
    end = data.end_s
    for index, goal_id in enumerate(order):
        start, seq = sent[goal_id]
        stop = ended.get(goal_id, end)
        if index + 1 < len(order):  # a newer goal replaces it (cancel, pause, swap)
            stop = min(stop, sent[order[index + 1]][0])
        goal = data.goals.get(goal_id, {})
        target = (float(goal.get("x_m", math.nan)), float(goal.get("y_m", math.nan)))
        out.append((start, stop, seq, target))
    return out


def _stalls(data: LogData, min_s: float) -> list[Interval]:
    """Stationary stretches of at least ``min_s`` with a goal outstanding and not reached."""
    poses = data.poses
    if len(poses) < 2:
        return []
    goals = _outstanding_goals(data)
    sent_times = np.asarray([g[0] for g in goals], dtype=np.float64)
    stalls: list[Interval] = []
    anchor = 0
    count = len(poses)
    for index in range(1, count + 1):
        moved = True
        if index < count:
            dx = poses[index, 1] - poses[anchor, 1]
            dy = poses[index, 2] - poses[anchor, 2]
            turn = abs(math.remainder(poses[index, 3] - poses[anchor, 3], 2.0 * math.pi))
            moved = math.hypot(dx, dy) > _STILL_M or turn > _STILL_RAD
        if not moved:
            continue
        start_s = float(poses[anchor, 0])
        stop_s = float(poses[index - 1, 0])
        if stop_s - start_s >= min_s and len(goals):
            found = _stalled_goal(goals, sent_times, start_s, stop_s, poses[anchor, 1:3])
            if found is not None and found.duration_s >= min_s:
                stalls.append(found)
        anchor = index
    return stalls


def _stalled_goal(
    goals: Sequence[tuple[float, float, int, tuple[float, float]]],
    sent_times: NDArray[np.float64],
    start_s: float,
    stop_s: float,
    where: NDArray[np.float64],
) -> Interval | None:
    """The waypoint whose goals (away from the robot; retries add up) overlap a standstill most."""
    overlaps: dict[int, list[float]] = {}
    at = int(np.searchsorted(sent_times, stop_s, side="left")) - 1
    while at >= 0:
        sent_s, ended_s, seq, target = goals[at]
        if ended_s <= start_s and sent_s < start_s:
            break  # older goals ended before the standstill began
        overlap = min(stop_s, ended_s) - max(start_s, sent_s)
        away = (
            not math.isfinite(target[0])
            or math.hypot(float(where[0]) - target[0], float(where[1]) - target[1]) > 0.3
        )
        if away and overlap > 0:
            entry = overlaps.setdefault(seq, [max(start_s, sent_s), 0.0])
            entry[0] = min(entry[0], max(start_s, sent_s))
            entry[1] += overlap
        at -= 1
    if not overlaps:
        return None
    seq, (first_s, total_s) = max(overlaps.items(), key=lambda item: item[1][1])
    return Interval(first_s, total_s, seq)


def _floor(grid: OccupancyGrid, plan: PlanInfo | None) -> NDArray[np.bool_]:
    from fare_patrol.planner.errors import PlanningError
    from fare_patrol.planner.free_space import compute_free_space

    if plan is not None and plan.waypoints:
        x_m, y_m, yaw_rad = plan.waypoints[0]
        try:
            space = compute_free_space(grid, plan.robot_radius_m, Pose(x_m, y_m, yaw_rad))
            return np.asarray(space.floor)
        except (PlanningError, ValueError):
            pass
    return np.asarray(grid.free)


class _Seen:
    """Cells seen from poses, cached by (cell, heading bin): flat indices into the grid."""

    def __init__(self, grid: OccupancyGrid, heading_bin_rad: float) -> None:
        self.grid = grid
        self.occupied = grid.occupied
        self.bin_rad = heading_bin_rad
        self.cache: dict[tuple[int, int, int, float, float], NDArray[np.intp]] = {}
        self.max_entries = 20000

    def cells(
        self, x_m: float, y_m: float, yaw_rad: float, sensor: SensorModel
    ) -> NDArray[np.intp]:
        from fare_patrol.planner.visibility import sector_mask, visible_disk

        cell = self.grid.world_to_cell((x_m, y_m))
        heading = round(yaw_rad / self.bin_rad)
        key = (cell.row, cell.col, heading, sensor.fov_rad, sensor.range_m)
        found = self.cache.get(key)
        if found is not None:
            return found
        if not self.grid.in_bounds(cell):
            found = np.zeros(0, dtype=np.intp)
        else:
            # evaluate at the cell centre and the bin's heading, so the cache is exact for its key
            centre = (cell.row + 0.5, cell.col + 0.5)
            disk = visible_disk(self.occupied, centre, sensor.range_m / self.grid.resolution_m)
            yaw_grid = self.grid.yaw_to_grid(heading * self.bin_rad)
            mask = disk.mask & sector_mask(disk, centre, yaw_grid, sensor.fov_rad)
            rows, cols = np.nonzero(mask)
            found = (rows + disk.row0) * self.grid.cols + (cols + disk.col0)
        if len(self.cache) >= self.max_entries:
            self.cache.clear()
        self.cache[key] = found
        return found


def _coverage_pass(
    data: LogData,
    segments: Sequence[tuple[str, float, float]],
    loops: list[LoopStat],
    *,
    step_m: float,
    step_rad: float,
    max_dt_s: float,
) -> tuple[list[LoopStat], _Arrays, float | None]:
    """Per-loop coverage and per-cell worst idleness from the sampled poses."""
    grid = data.grid
    arrays = _Arrays(trajectory=data.poses[:, 1:3] if len(data.poses) else None)
    if grid is None or not len(data.poses):
        return loops, arrays, None
    last_plan = data.plans.get(segments[-1][0]) if segments else None
    floor = _floor(grid, last_plan or next(iter(data.plans.values()), None))
    flat_floor = floor.ravel()
    start_s, end_s = data.start_s, data.end_s
    # times relative to the start in float32: half the memory traffic of the hot updates,
    # and 1 ms resolution even after 24 h
    last_seen = np.zeros(grid.rows * grid.cols, dtype=np.float32)
    worst = np.zeros(grid.rows * grid.cols, dtype=np.float32)
    loop_seen = np.zeros(grid.rows * grid.cols, dtype=np.bool_)
    seen = _Seen(grid, step_rad)
    plan_starts = [s for _, s, _ in segments]
    plan_sensors = [
        (data.plans[p].sensor if p in data.plans else SensorModel()) for p, _, _ in segments
    ]
    default_sensor = last_plan.sensor if last_plan else SensorModel()
    loop_index = 0
    coverages: list[float | None] = [None] * len(loops)
    floor_count = max(1, int(flat_floor.sum()))

    def close_loops(now_s: float) -> None:
        nonlocal loop_index
        while loop_index < len(loops) and loops[loop_index].end_s <= now_s:
            coverages[loop_index] = float((loop_seen & flat_floor).sum() / floor_count)
            loop_seen[:] = False
            loop_index += 1

    previous: tuple[float, float, float, float] | None = None
    for stamp_s, x_m, y_m, yaw_rad in data.poses.tolist():
        if previous is not None:
            moved = math.hypot(x_m - previous[1], y_m - previous[2])
            turned = abs(math.remainder(yaw_rad - previous[3], 2.0 * math.pi))
            if moved < step_m and turned < step_rad and stamp_s - previous[0] < max_dt_s:
                continue
        previous = (stamp_s, x_m, y_m, yaw_rad)
        close_loops(stamp_s)
        at = int(np.searchsorted(plan_starts, stamp_s, side="right")) - 1
        sensor = plan_sensors[at] if at >= 0 else default_sensor
        cells = seen.cells(x_m, y_m, yaw_rad, sensor)
        if not len(cells):
            continue
        now = np.float32(stamp_s - start_s + _EPOCH_S)
        worst[cells] = np.maximum(worst[cells], now - last_seen[cells])
        last_seen[cells] = now
        if loop_index < len(loops) and stamp_s >= loops[loop_index].start_s:
            loop_seen[cells] = True
    close_loops(math.inf)
    ever = last_seen > 0.0
    final = np.float32(end_s - start_s + _EPOCH_S)
    longest = np.maximum(worst, final - np.maximum(last_seen, np.float32(_EPOCH_S)))
    worst_grid: NDArray[np.float64] = longest.astype(np.float64).reshape(grid.shape)
    arrays.floor = floor
    arrays.worst_cell_s = worst_grid
    arrays.never_seen = floor & ~ever.reshape(grid.shape)
    covered = [
        LoopStat(**{**asdict(loop), "coverage": coverage})
        for loop, coverage in zip(loops, coverages, strict=True)
    ]
    total = float((ever & flat_floor).sum() / floor_count)
    return covered, arrays, total


def _timeline(
    data: LogData,
    segments: Sequence[tuple[str, float, float]],
    visits: Sequence[tuple[float, int, str]],
    samples: int = 1200,
) -> dict[str, list[float]]:
    """Worst waypoint idleness over time (on a grid of ``samples`` times)."""
    start, end = data.start_s, data.end_s
    if end <= start:
        return {"t_s": [], "worst_idleness_s": []}
    times = np.linspace(start, end, samples)
    worst = np.zeros(samples)
    for plan_id, seg_start, seg_end in segments:
        plan = data.plans.get(plan_id)
        count = len(plan.waypoints) if plan else 1 + max((v[1] for v in visits), default=-1)
        inside = (times >= seg_start) & (times <= seg_end)
        if not inside.any():
            continue
        t = times[inside]
        level = np.zeros(len(t))
        for index in range(count):
            stamps = np.asarray(
                [v[0] for v in visits if v[1] == index and seg_start <= v[0] <= seg_end]
            )
            last = np.full(len(t), seg_start)
            if len(stamps):
                at = np.searchsorted(stamps, t, side="right") - 1
                last = np.where(at >= 0, stamps[np.maximum(at, 0)], seg_start)
            level = np.maximum(level, t - last)
        worst[inside] = level
    return {"t_s": times.tolist(), "worst_idleness_s": worst.tolist()}


def analyse(
    data: LogData,
    *,
    gap_factor: float = DEFAULT_GAP_FACTOR,
    stall_min_s: float = DEFAULT_STALL_MIN_S,
    sample_step_m: float = DEFAULT_SAMPLE_STEP_M,
    sample_step_deg: float = DEFAULT_SAMPLE_STEP_DEG,
    sample_max_dt_s: float = DEFAULT_SAMPLE_MAX_DT_S,
) -> tuple[Report, _Arrays]:
    """The report's figures from extracted log data (see the module docstring)."""
    segments = _segments(data)
    visits = _visits(data)
    loops = _loops(data)
    loops, arrays, coverage_total = _coverage_pass(
        data,
        segments,
        loops,
        step_m=sample_step_m,
        step_rad=math.radians(sample_step_deg),
        max_dt_s=sample_max_dt_s,
    )
    gaps, period = _pose_gaps(data.stamps_s, gap_factor)
    notes: list[str] = []
    if data.grid is None:
        notes.append("no /map in the log: coverage and idleness maps are not available")
    if not data.plans:
        notes.append("no /plan in the log: waypoint figures come from goal numbers only")
    if len(data.robot_ids) > 1:
        notes.append(f"several robots in one log: {', '.join(data.robot_ids)}")
    worst_cell = 0.0
    floor_cells = 0
    never = 0
    if arrays.worst_cell_s is not None and arrays.floor is not None:
        floor_cells = int(arrays.floor.sum())
        assert arrays.never_seen is not None
        never = int(arrays.never_seen.sum())
        seen_floor = arrays.floor & ~arrays.never_seen
        worst_cell = float(arrays.worst_cell_s[seen_floor].max()) if seen_floor.any() else 0.0
    result = data.result
    timeline = _timeline(data, segments, visits)
    report = Report(
        robot_ids=data.robot_ids,
        files=[
            {
                "path": str(f.path),
                "complete": f.complete,
                "messages": f.messages,
                "size_bytes": f.size_bytes,
                "lost_bytes": f.lost_bytes,
                "lost_span_s": f.lost_span_s,
                "lost_wall_span_s": f.lost_wall_span_s,
                "problem": f.problem,
                "summary": f.summary(),
            }
            for f in result.files
        ],
        salvaged=result.salvaged,
        lost_bytes=result.lost_bytes,
        lost_span_s=result.lost_span_s,
        messages=data.messages,
        start_s=data.start_s,
        end_s=data.end_s,
        plans=[
            {
                "plan_id": p.plan_id,
                "stamp_s": p.stamp_s,
                "waypoints": len(p.waypoints),
                "revisit_time_s": p.revisit_time_s,
                "coverage": p.coverage,
                "fov_deg": math.degrees(p.sensor.fov_rad),
                "range_m": p.sensor.range_m,
            }
            for p in data.plans.values()
        ],
        loops=loops,
        waypoints=_waypoint_stats(data, segments, visits),
        problems=_problems(data),
        alerts=_alerts(data),
        replans=_replans(data),
        pose_gaps=gaps,
        pose_period_s=period,
        stalls=_stalls(data, stall_min_s),
        coverage_total=coverage_total,
        cells_never_seen=never,
        floor_cells=floor_cells,
        worst_cell_idleness_s=worst_cell,
        timeline=timeline,
        notes=notes,
    )
    return report, arrays


def build_report(paths: Sequence[Path | str], **options: Any) -> tuple[Report, LogData, _Arrays]:
    """Read ``paths`` and analyse them (``options`` go to ``analyse``)."""
    result = read_logs(paths, topics=_TopicChooser())
    data = extract(result)
    report, arrays = analyse(data, **options)
    return report, data, arrays


# --- markdown ------------------------------------------------------------------------------
def _fmt_s(value: float | None) -> str:
    if value is None or not math.isfinite(value):
        return "–"
    if abs(value) >= 3600:
        return f"{value / 3600:.2f} h"
    if abs(value) >= 120:
        return f"{value / 60:.1f} min"
    return f"{value:.1f} s"


def _pct(value: float | None) -> str:
    return "–" if value is None else f"{100.0 * value:.1f} %"


def _table(header: Sequence[str], rows: Iterable[Sequence[object]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return lines


def markdown(report: Report, *, limit: int = 50) -> str:
    """report.md text (long tables are cut at ``limit`` rows, the JSON has them all)."""
    t0 = report.start_s

    def rel(stamp_s: float) -> str:
        return _fmt_s(stamp_s - t0)

    out = [f"# Patrol report: {', '.join(report.robot_ids) or 'unknown robot'}", ""]
    span = report.end_s - report.start_s
    out += [
        f"- Run: {_fmt_s(span)} of sim time ({report.messages} messages read)",
        f"- Loops completed: **{len(report.loops)}**",
        f"- Coverage seen over the whole run: {_pct(report.coverage_total)} of "
        f"{report.floor_cells} floor cells ({report.cells_never_seen} never seen)",
        f"- Worst time a floor cell went unseen: {_fmt_s(report.worst_cell_idleness_s)}",
        f"- Goals failed/skipped: {len(report.problems)}; alerts: {len(report.alerts)}; "
        f"replans: {len(report.replans)}; pose gaps: {len(report.pose_gaps)}; "
        f"stalls: {len(report.stalls)}",
        "",
        "Times below are from the start of the run (sim time). Pictures: "
        "[trajectory](trajectory.png), [idleness](idleness.png), [timeline](timeline.png).",
        "",
        "## Files",
        "",
    ]
    out += [f"- {f['summary']}" for f in report.files]
    if report.salvaged:
        out += [
            "",
            f"**Salvaged log:** {report.lost_bytes} bytes could not be read "
            f"(~{_fmt_s(report.lost_span_s)} of patrol lost at the end of the cut file(s)).",
        ]
    out += ["", "## Plans", ""]
    out += _table(
        ["plan", "waypoints", "planned revisit", "planned coverage", "sensor"],
        (
            (
                p["plan_id"],
                p["waypoints"],
                _fmt_s(p["revisit_time_s"]),
                _pct(p["coverage"]),
                f"{p['fov_deg']:.0f}° / {p['range_m']:.1f} m",
            )
            for p in report.plans
        ),
    )
    out += ["", "## Loops: measured vs planned revisit time", ""]
    if report.loops:
        out += _table(
            ["loop", "plan", "start", "measured", "planned", "ratio", "coverage", "planned cov."],
            (
                (
                    loop.loop,
                    loop.plan_id,
                    rel(loop.start_s),
                    _fmt_s(loop.measured_s),
                    _fmt_s(loop.planned_s),
                    f"{loop.measured_s / loop.planned_s:.2f}" if loop.planned_s > 0 else "–",
                    _pct(loop.coverage),
                    _pct(loop.planned_coverage),
                )
                for loop in report.loops[:limit]
            ),
        )
    else:
        out.append("No loop was completed.")
    out += ["", "## Waypoint idleness", ""]
    out += _table(
        [
            "plan",
            "waypoint",
            "visits",
            "average",
            "worst",
            "worst ended at",
            "mean revisit",
            "worst arrival",
            "planned leg",
        ],
        (
            (
                w.plan_id,
                w.index,
                w.visits,
                _fmt_s(w.average_idleness_s),
                _fmt_s(w.worst_idleness_s),
                rel(w.worst_until_s),
                _fmt_s(w.mean_revisit_s),
                _fmt_s(w.worst_arrival_s),
                _fmt_s(w.planned_arrival_s),
            )
            for w in report.waypoints
        ),
    )
    out += ["", "## Goals failed or skipped", ""]
    if report.problems:
        out += _table(
            ["time", "waypoint", "what", "attempt", "reason"],
            (
                (rel(p.stamp_s), p.waypoint, p.kind, p.attempt, p.reason)
                for p in report.problems[:limit]
            ),
        )
    else:
        out.append("None.")
    out += ["", "## Alerts", ""]
    if report.alerts:
        out += _table(
            ["raised", "cleared", "kind", "waypoint", "message"],
            (
                (
                    rel(a.raised_s),
                    rel(a.cleared_s) if a.cleared_s is not None else "still active",
                    a.kind,
                    "–" if a.waypoint is None else a.waypoint,
                    a.message,
                )
                for a in report.alerts[:limit]
            ),
        )
    else:
        out.append("None.")
    out += ["", "## Replans", ""]
    if report.replans:
        out += _table(
            ["time", "from", "to", "start waypoint"],
            (
                (rel(r["stamp_s"]), r["old_plan_id"], r["plan_id"], r["start_index"])
                for r in report.replans
            ),
        )
    else:
        out.append("None.")
    out += ["", "## Stalls (robot still with a goal outstanding)", ""]
    if report.stalls:
        out += _table(
            ["start", "duration", "heading to waypoint"],
            ((rel(s.start_s), _fmt_s(s.duration_s), s.waypoint) for s in report.stalls[:limit]),
        )
    else:
        out.append("None.")
    out += [
        "",
        f"## Gaps in the pose stream (nominal period {report.pose_period_s * 1000:.0f} ms)",
        "",
    ]
    if report.pose_gaps:
        longest = sorted(report.pose_gaps, key=lambda g: -g.duration_s)[:limit]
        out += _table(["start", "gap"], ((rel(g.start_s), _fmt_s(g.duration_s)) for g in longest))
    else:
        out.append("None.")
    if report.notes:
        out += ["", "## Notes", ""] + [f"- {note}" for note in report.notes]
    return "\n".join(out) + "\n"


def write_report(
    report: Report, data: LogData, arrays: _Arrays, out_dir: Path, *, write_json: bool = False
) -> list[Path]:
    """Write report.md, the PNGs and (``write_json``) report.json into ``out_dir``."""
    from fare_patrol.daemon import report_render

    out_dir.mkdir(parents=True, exist_ok=True)
    written = [out_dir / "report.md"]
    written[0].write_text(markdown(report), encoding="utf-8")
    written += report_render.write_pictures(report, data, arrays, out_dir)
    if write_json:
        path = out_dir / "report.json"
        path.write_text(json.dumps(report.to_json(), indent=1, allow_nan=False, default=str))
        written.append(path)
    return written


# --- command -------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("logs", nargs="+", type=Path, metavar="LOG.mcap", help="MCAP file(s)")
    parser.add_argument("--out", type=Path, default=Path("report"), help="output directory")
    parser.add_argument("--json", action="store_true", help="also write report.json")
    parser.add_argument(
        "--gap-factor",
        type=float,
        default=DEFAULT_GAP_FACTOR,
        help="a pose gap is a stamp step > this x the nominal period (default %(default)s)",
    )
    parser.add_argument(
        "--stall-min-s",
        type=float,
        default=DEFAULT_STALL_MIN_S,
        help="shortest standstill with a goal outstanding reported as a stall",
    )
    parser.add_argument(
        "--sample-step-m",
        type=float,
        default=DEFAULT_SAMPLE_STEP_M,
        help="evaluate the sensor model every this much motion (default %(default)s m)",
    )


def run(args: argparse.Namespace) -> int:
    try:
        report, data, arrays = build_report(
            args.logs,
            gap_factor=args.gap_factor,
            stall_min_s=args.stall_min_s,
            sample_step_m=args.sample_step_m,
        )
        written = write_report(report, data, arrays, args.out, write_json=args.json)
    except LogFormatError as error:
        print(f"fare-patrol report: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(
            f"fare-patrol report: {error.filename or args.out}: {error.strerror}", file=sys.stderr
        )
        return 1
    for line in report.files:
        if not line["complete"]:
            print(f"fare-patrol report: {line['summary']}", file=sys.stderr)
    print(f"wrote {', '.join(str(path) for path in written)}")
    return 0
