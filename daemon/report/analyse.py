"""Analysis: what a recorded patrol did — loops, idleness, coverage, problems — from ``LogData``.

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
  ``sample_step_deg`` of motion (and at least every ``sample_max_dt_s``), at their heading
  rounded to ``sample_step_deg``; the first pose after each ``goal_reached`` always, at its
  heading to 1 mrad (the robot at a stop sees what the plan counts).
* **cell idleness** (``idleness.png``): per floor cell the longest time it went unseen, from
  the same evaluations, including the time before it was first seen and after it was last
  seen; cells never seen are marked apart.
* **zones** (a zoned plan): per zone of the last plan its cell idleness against its deadline
  and the planned worst, and its ``zone_overdue`` alerts (``daemon.report.zones``).
* **pose gap**: consecutive pose stamps more than ``gap_factor`` x the nominal (median)
  period apart. **stall**: the robot stood still (< 5 cm, < 3 deg) for at least
  ``stall_min_s`` while a goal it had not reached was outstanding.

The reading is streamed (``daemon.logread``) and reduced to arrays of sampled poses and a
few lists of events, so a 24 h log stays well inside memory and time budgets.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fare_patrol.daemon.protocol import Alert
from fare_patrol.daemon.recording.logread import LogFile
from fare_patrol.daemon.report.extract import LogData, PlanInfo, read_log
from fare_patrol.daemon.report.zones import ZoneStat, plan_zone_map, zone_stats
from fare_patrol.planner.grid import OccupancyGrid, Pose
from fare_patrol.planner.types import SensorModel

DEFAULT_GAP_FACTOR = 5.0
DEFAULT_STALL_MIN_S = 10.0
DEFAULT_SAMPLE_STEP_M = 0.25
DEFAULT_SAMPLE_STEP_DEG = 15.0
STOP_HEADING_BIN_RAD = 1e-3
"""The pose at each ``goal_reached`` is evaluated at its heading to this (1 mrad): what the
robot sees where it stops is what the plan counts, and a coarser heading would cut a wedge
off every planned view."""
DEFAULT_SAMPLE_MAX_DT_S = 5.0
_EPOCH_S = 1e-3
"""Run-relative times start at 1 ms, so 0 can mean "never seen"."""
_STILL_M = 0.05
_STILL_RAD = math.radians(3.0)
_TERMINAL_KINDS = frozenset({"goal_reached", "goal_failed", "goal_timeout"})
_PROBLEM_KINDS = ("goal_failed", "goal_timeout", "goal_skipped")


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
    zones: list[ZoneStat] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        return out


@dataclass
class CoverageArrays:
    """Big per-cell arrays for the pictures (not in the JSON)."""

    floor: NDArray[np.bool_] | None = None
    worst_cell_s: NDArray[np.float64] | None = None
    worst_gap_s: NDArray[np.float64] | None = None
    never_seen: NDArray[np.bool_] | None = None
    trajectory: NDArray[np.float64] | None = None


def _activations(data: LogData) -> list[tuple[float, str]]:
    """``(stamp_s, plan_id)`` whenever a plan became active, in time order."""
    found: list[tuple[float, str]] = []
    for event in data.events:
        if event.kind in ("started", "plan_swapped"):
            plan_id = str(event.data.get("plan_id", ""))
            if plan_id:
                found.append((event.stamp_s, plan_id))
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
        if event.kind == "goal_reached" and "seq" in event.data:
            info = event.data
            visits.append((event.stamp_s, int(info["seq"]), str(info.get("goal_id"))))
    if visits or data.events:
        return visits
    for status in data.statuses:
        goal = data.goals.get(status.goal_id)
        if status.state == "reached" and goal is not None:
            visits.append((status.stamp_s, goal.seq, goal.goal_id))
    return sorted(visits)


def _goal_plan(
    data: LogData, goal_id: str, stamp_s: float, segments: Sequence[tuple[str, float, float]]
) -> str:
    goal = data.goals.get(goal_id)
    if goal is not None and goal.plan_id:
        return goal.plan_id
    for plan_id, start, end in segments:
        if start <= stamp_s <= end:
            return plan_id
    return segments[-1][0] if segments else ""


def _first_sent(data: LogData) -> dict[str, float]:
    """goal_id -> when the first attempt at that waypoint visit was sent."""
    first: dict[str, float] = {}
    pending_start: float | None = None
    for event in data.events:
        kind = event.kind
        if kind == "goal_sent":
            if pending_start is None:
                pending_start = event.stamp_s
            first[str(event.data.get("goal_id"))] = pending_start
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
        if event.kind != "loop_completed":
            continue
        info = event.data
        end = event.stamp_s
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
        if event.kind not in _PROBLEM_KINDS:
            continue
        info = event.data
        attempt = info.get("attempt", info.get("attempts"))
        out.append(
            GoalProblem(
                stamp_s=event.stamp_s,
                kind=event.kind,
                waypoint=int(info.get("seq", -1)),
                attempt=int(attempt) if attempt is not None else None,
                reason=str(info.get("reason") or event.message),
            )
        )
    return out


def _alerts(data: LogData) -> list[AlertSpan]:
    open_: dict[str, Alert] = {}
    spans: list[AlertSpan] = []
    for alert in data.alerts:
        if alert.active:
            open_.setdefault(alert.alert_id, alert)
        elif alert.alert_id in open_:
            raised = open_.pop(alert.alert_id)
            spans.append(_span(raised, alert.stamp_s))
    spans.extend(_span(raised, None) for raised in open_.values())
    return sorted(spans, key=lambda span: span.raised_s)


def _span(alert: Alert, cleared_s: float | None) -> AlertSpan:
    return AlertSpan(
        alert_id=alert.alert_id,
        kind=alert.kind,
        raised_s=alert.stamp_s,
        cleared_s=cleared_s,
        message=alert.message,
        waypoint=alert.waypoint_index,
    )


def _replans(data: LogData) -> list[dict[str, Any]]:
    out = []
    for event in data.events:
        if event.kind == "plan_swapped":
            info = event.data
            out.append(
                {
                    "stamp_s": event.stamp_s,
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
        info = event.data
        goal_id = str(info.get("goal_id", ""))
        if event.kind == "goal_sent" and goal_id:
            sent[goal_id] = (event.stamp_s, int(info.get("seq", -1)))
            order.append(goal_id)
        elif event.kind in _TERMINAL_KINDS and goal_id:
            ended.setdefault(goal_id, event.stamp_s)
    out = []
    end = data.end_s
    for index, goal_id in enumerate(order):
        start, seq = sent[goal_id]
        stop = ended.get(goal_id, end)
        if index + 1 < len(order):  # a newer goal replaces it (cancel, pause, swap)
            stop = min(stop, sent[order[index + 1]][0])
        goal = data.goals.get(goal_id)
        target = (goal.x_m, goal.y_m) if goal is not None else (math.nan, math.nan)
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
        self.cache: dict[tuple[int, int, int, float, float, float], NDArray[np.intp]] = {}
        self.max_entries = 20000

    def cells(
        self,
        x_m: float,
        y_m: float,
        yaw_rad: float,
        sensor: SensorModel,
        bin_rad: float | None = None,
    ) -> NDArray[np.intp]:
        """Flat indices of the cells seen from the pose's cell centre at its heading rounded
        to ``bin_rad`` (default: the cache's bin)."""
        from fare_patrol.planner.visibility import sector_mask, visible_disk

        cell = self.grid.world_to_cell((x_m, y_m))
        bin_rad = self.bin_rad if bin_rad is None else bin_rad
        heading = round(yaw_rad / bin_rad)
        key = (cell.row, cell.col, heading, bin_rad, sensor.fov_rad, sensor.range_m)
        found = self.cache.get(key)
        if found is not None:
            return found
        if not self.grid.in_bounds(cell):
            found = np.zeros(0, dtype=np.intp)
        else:
            # evaluate at the cell centre and the bin's heading, so the cache is exact for its key
            centre = (cell.row + 0.5, cell.col + 0.5)
            disk = visible_disk(self.occupied, centre, sensor.range_m / self.grid.resolution_m)
            yaw_grid = self.grid.yaw_to_grid(heading * bin_rad)
            mask = disk.mask & sector_mask(disk, centre, yaw_grid, sensor.fov_rad)
            rows, cols = np.nonzero(mask)
            found = (rows + disk.row0) * self.grid.cols + (cols + disk.col0)
        if len(self.cache) >= self.max_entries:
            self.cache.clear()
        self.cache[key] = found
        return found


def _at_stops(data: LogData) -> NDArray[np.bool_]:
    """Per pose: is it the first pose at or after a ``goal_reached`` (the robot at a stop,
    facing the waypoint's yaw)? Such poses are always evaluated, at their exact heading."""
    out = np.zeros(len(data.poses), dtype=np.bool_)
    stamps = [e.stamp_s for e in data.events if e.kind == "goal_reached"]
    if stamps and len(data.poses):
        index = np.searchsorted(data.poses[:, 0], np.asarray(stamps, dtype=np.float64))
        out[index[index < len(out)]] = True
    return out


def _coverage_pass(
    data: LogData,
    segments: Sequence[tuple[str, float, float]],
    loops: list[LoopStat],
    *,
    step_m: float,
    step_rad: float,
    max_dt_s: float,
) -> tuple[list[LoopStat], CoverageArrays, float | None]:
    """Per-loop coverage and per-cell worst idleness from the sampled poses."""
    grid = data.grid
    arrays = CoverageArrays(trajectory=data.poses[:, 1:3] if len(data.poses) else None)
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
    between = np.zeros(grid.rows * grid.cols, dtype=np.float32)  # from the first sighting on
    loop_seen = np.zeros(grid.rows * grid.cols, dtype=np.bool_)
    seen = _Seen(grid, step_rad)
    at_stop = _at_stops(data)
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
    for index, (stamp_s, x_m, y_m, yaw_rad) in enumerate(data.poses.tolist()):
        stop = bool(at_stop[index])
        if previous is not None and not stop:
            moved = math.hypot(x_m - previous[1], y_m - previous[2])
            turned = abs(math.remainder(yaw_rad - previous[3], 2.0 * math.pi))
            if moved < step_m and turned < step_rad and stamp_s - previous[0] < max_dt_s:
                continue
        previous = (stamp_s, x_m, y_m, yaw_rad)
        close_loops(stamp_s)
        at = int(np.searchsorted(plan_starts, stamp_s, side="right")) - 1
        sensor = plan_sensors[at] if at >= 0 else default_sensor
        cells = seen.cells(x_m, y_m, yaw_rad, sensor, STOP_HEADING_BIN_RAD if stop else None)
        if not len(cells):
            continue
        now = np.float32(stamp_s - start_s + _EPOCH_S)
        before = last_seen[cells]
        gap = now - before
        worst[cells] = np.maximum(worst[cells], gap)
        between[cells] = np.maximum(between[cells], np.where(before > 0.0, gap, 0.0))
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
    arrays.worst_gap_s = (
        np.where(ever, np.maximum(between, final - last_seen), 0.0)
        .astype(np.float64)
        .reshape(grid.shape)
    )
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


def _file_entry(info: LogFile) -> dict[str, Any]:
    return {
        "path": str(info.path),
        "complete": info.complete,
        "messages": info.messages,
        "size_bytes": info.size_bytes,
        "lost_bytes": info.lost_bytes,
        "lost_span_s": info.lost_span_s,
        "lost_wall_span_s": info.lost_wall_span_s,
        "problem": info.problem,
        "summary": info.summary(),
    }


def _plan_entry(plan: PlanInfo) -> dict[str, Any]:
    return {
        "plan_id": plan.plan_id,
        "stamp_s": plan.stamp_s,
        "waypoints": len(plan.waypoints),
        "revisit_time_s": plan.revisit_time_s,
        "coverage": plan.coverage,
        "fov_deg": math.degrees(plan.sensor.fov_rad),
        "range_m": plan.sensor.range_m,
    }


def analyse(
    data: LogData,
    *,
    gap_factor: float = DEFAULT_GAP_FACTOR,
    stall_min_s: float = DEFAULT_STALL_MIN_S,
    sample_step_m: float = DEFAULT_SAMPLE_STEP_M,
    sample_step_deg: float = DEFAULT_SAMPLE_STEP_DEG,
    sample_max_dt_s: float = DEFAULT_SAMPLE_MAX_DT_S,
) -> tuple[Report, CoverageArrays]:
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
    alerts = _alerts(data)
    zones = _zones(data, segments, arrays, alerts, notes)
    report = Report(
        robot_ids=data.robot_ids,
        files=[_file_entry(f) for f in result.files],
        salvaged=result.salvaged,
        lost_bytes=result.lost_bytes,
        lost_span_s=result.lost_span_s,
        messages=data.messages,
        start_s=data.start_s,
        end_s=data.end_s,
        plans=[_plan_entry(p) for p in data.plans.values()],
        loops=loops,
        waypoints=_waypoint_stats(data, segments, visits),
        problems=_problems(data),
        alerts=alerts,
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
        zones=zones,
    )
    return report, arrays


def _zones(
    data: LogData,
    segments: Sequence[tuple[str, float, float]],
    arrays: CoverageArrays,
    alerts: Sequence[AlertSpan],
    notes: list[str],
) -> list[ZoneStat]:
    """Per-zone figures of the last plan, when it is zoned (``daemon.report.zones``)."""
    plan = data.plans.get(segments[-1][0]) if segments else None
    if plan is None or plan.zones is None:
        return []
    zone_map = plan_zone_map(plan, data.grid)
    if zone_map is None or arrays.floor is None:
        notes.append(f"plan {plan.plan_id} has zones, but not for the recorded map")
        return []
    assert arrays.worst_gap_s is not None and arrays.never_seen is not None
    assert data.grid is not None  # plan_zone_map found the zones on it
    from fare_patrol.planner.visibility import seen_by_poses

    planned_seen = seen_by_poses(data.grid, [Pose(*w) for w in plan.waypoints], plan.sensor)
    return zone_stats(
        plan,
        zone_map,
        arrays.floor,
        planned_seen,
        arrays.worst_gap_s,
        arrays.never_seen,
        alerts,
        data.end_s,
    )


def build_report(
    paths: Sequence[Path | str], **options: Any
) -> tuple[Report, LogData, CoverageArrays]:
    """Read ``paths`` and analyse them (``options`` go to ``analyse``)."""
    data = read_log(paths)
    report, arrays = analyse(data, **options)
    return report, data, arrays
