"""The monitor: a live view of patrolling robots over Zenoh (``fare-patrol monitor`` shows it).

Split in two (tested apart):

* **Model** — ``MonitorState``: per robot the latest ``PatrolStatus``, ``RevisitReport``,
  active alerts and daemon liveliness, updated only from decoded messages (``feed_*``
  methods; bad payloads are counted by ``protocol.Decoder`` and ignored). ``attach(bus,
  robot_id)`` wires it to a ``Bus``: subscriptions to ``fare/<id>/patrol/{status,revisit,
  alert}``, the liveliness of ``fare/<id>/alive/daemon`` (``*`` for every robot) and a
  late-join query of the ``patrol/status`` and ``patrol/plan`` queryables.
* **View** — ``rows(state)`` (deterministic, sorted by robot id), ``render_text`` (a plain
  table, no ANSI: what ``--once`` prints) and ``render_rich`` (a ``rich`` table for the live
  view). Robots patrolling a zoned plan get a second table, one row per zone
  (``zone_rows``: idleness now and worst since the plan started against the zone's deadline
  and the planned worst, from ``RevisitReport.zones``; OVERDUE past the deadline).

A robot is **LOST** when its daemon's liveliness token went away (a crash is seen within
milliseconds, a hung process after the Zenoh lease), or, when a robot id was named on the
command line, when no token for it exists at all. Its last known figures stay on screen.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from fare_patrol.daemon.bus.base import Bus, Subscription
from fare_patrol.daemon.protocol import (
    Alert,
    Decoder,
    Keys,
    PatrolStatus,
    PlanMessage,
    RevisitReport,
)

__all__ = [
    "COLUMNS",
    "ZONE_COLUMNS",
    "MonitorState",
    "RobotView",
    "attach",
    "render_rich",
    "render_text",
    "rows",
    "zone_rows",
]

COLUMNS = (
    "robot",
    "state",
    "plan",
    "waypoint",
    "loops",
    "loop time / planned",
    "worst idleness / deadline",
    "alerts",
)
ZONE_COLUMNS = (
    "robot",
    "zone",
    "idle now / deadline",
    "worst / planned",
    "mean idle",
    "places",
)


@dataclass
class RobotView:
    """What the monitor knows about one robot."""

    robot_id: str
    alive: bool | None = None
    """Daemon liveliness: True (token present), False (token gone), None (never seen)."""
    status: PatrolStatus | None = None
    revisit: RevisitReport | None = None
    plan: PlanMessage | None = None
    alerts: dict[str, Alert] = field(default_factory=dict)
    updated_wall_s: float = 0.0

    @property
    def lost(self) -> bool:
        return self.alive is False


class MonitorState:
    """Thread-safe model of every watched robot; fed from bus callbacks."""

    def __init__(self, *, wall: Callable[[], float] = time.monotonic) -> None:
        self._lock = threading.Lock()
        self._wall = wall
        self.robots: dict[str, RobotView] = {}
        self.status_decoder = Decoder(PatrolStatus)
        self.revisit_decoder = Decoder(RevisitReport)
        self.alert_decoder = Decoder(Alert)
        self.plan_decoder = Decoder(PlanMessage, max_bytes=16 * 1024 * 1024)
        self.changed = threading.Event()

    def _robot(self, robot_id: str) -> RobotView:
        view = self.robots.get(robot_id)
        if view is None:
            view = self.robots[robot_id] = RobotView(robot_id)
        view.updated_wall_s = self._wall()
        return view

    def expect(self, robot_id: str) -> None:
        """Show ``robot_id`` even before anything arrives (``--robot-id r1``)."""
        with self._lock:
            self._robot(robot_id)

    def feed_status(self, key: str, payload: bytes) -> None:
        message = self.status_decoder.decode(payload)
        if message is None:
            return
        robot_id = Keys.robot_of(key) or message.robot_id
        with self._lock:
            view = self._robot(robot_id)
            if view.status is None or message.stamp_s >= view.status.stamp_s:
                view.status = message
        self.changed.set()

    def feed_revisit(self, key: str, payload: bytes) -> None:
        message = self.revisit_decoder.decode(payload)
        if message is None:
            return
        robot_id = Keys.robot_of(key) or message.robot_id
        with self._lock:
            view = self._robot(robot_id)
            if view.revisit is None or message.stamp_s >= view.revisit.stamp_s:
                view.revisit = message
        self.changed.set()

    def feed_alert(self, key: str, payload: bytes) -> None:
        message = self.alert_decoder.decode(payload)
        if message is None:
            return
        robot_id = Keys.robot_of(key) or message.robot_id
        with self._lock:
            view = self._robot(robot_id)
            if message.active:
                view.alerts[message.alert_id] = message
            else:
                view.alerts.pop(message.alert_id, None)
        self.changed.set()

    def feed_plan(self, key: str, payload: bytes) -> None:
        message = self.plan_decoder.decode(payload)
        if message is None:
            return
        robot_id = Keys.robot_of(key) or message.robot_id
        with self._lock:
            self._robot(robot_id).plan = message
        self.changed.set()

    def feed_liveliness(self, key: str, alive: bool) -> None:
        robot_id = Keys.robot_of(key)
        if robot_id is None:
            return
        with self._lock:
            self._robot(robot_id).alive = alive
        self.changed.set()

    def mark_absent(self, robot_id: str) -> None:
        """No liveliness token exists for a robot we were told to watch: it is lost."""
        with self._lock:
            view = self._robot(robot_id)
            if view.alive is None:
                view.alive = False

    def views(self) -> list[RobotView]:
        """Copies of every robot's view, sorted by id."""
        with self._lock:
            return [
                RobotView(
                    v.robot_id,
                    v.alive,
                    v.status,
                    v.revisit,
                    v.plan,
                    dict(v.alerts),
                    v.updated_wall_s,
                )
                for _, v in sorted(self.robots.items())
            ]


def attach(
    bus: Bus, state: MonitorState, robot_id: str = "*", *, query_timeout_s: float = 1.0
) -> list[Subscription]:
    """Subscribe ``state`` to one robot (or ``*``) on ``bus`` and fetch the late-join state."""
    keys = Keys(robot_id)
    if robot_id != "*":
        state.expect(robot_id)
    handles = [
        bus.subscribe(keys.patrol_status, state.feed_status),
        bus.subscribe(keys.patrol_revisit, state.feed_revisit),
        bus.subscribe(keys.patrol_alert, state.feed_alert),
        bus.watch_liveliness(keys.alive_daemon, state.feed_liveliness),
    ]
    for reply in bus.get(keys.patrol_status, timeout_s=query_timeout_s):
        message = state.status_decoder.decode(reply)
        if message is not None:
            state.feed_status(Keys(message.robot_id).patrol_status, reply)
    for reply in bus.get(keys.patrol_plan, timeout_s=query_timeout_s):
        plan = state.plan_decoder.decode(reply)
        if plan is not None:
            state.feed_plan(Keys(plan.robot_id).patrol_plan, reply)
    return handles


# --- view ----------------------------------------------------------------------------------
def _seconds(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def rows(state: MonitorState) -> list[tuple[str, ...]]:
    """One row of ``COLUMNS`` per robot (sorted, deterministic text)."""
    out: list[tuple[str, ...]] = []
    for view in state.views():
        status = view.status
        revisit = view.revisit
        plan_id = (
            status.plan_id
            if status and status.plan_id
            else (view.plan.plan_id if view.plan else "-")
        )
        state_text = status.state if status else "unknown"
        if view.lost:
            state_text = f"LOST (was {state_text})" if status else "LOST"
        waypoint = "-"
        if status and status.waypoint_count:
            waypoint = f"{status.waypoint_index}/{status.waypoint_count}"
        planned = status.planned_revisit_s if status else None
        loop = f"{_seconds(status.last_loop_time_s if status else None)} / {_seconds(planned)} s"
        worst = (
            revisit.worst_idleness_s if revisit else (status.worst_idleness_s if status else None)
        )
        deadline = revisit.deadline_s if revisit else (status.deadline_s if status else None)
        idle = f"{_seconds(worst)} / {_seconds(deadline)} s"
        if worst is not None and deadline and worst > deadline:
            idle += " OVERDUE"
        kinds = sorted(
            {
                a.kind + (f"#{a.waypoint_index}" if a.waypoint_index is not None else "")
                for a in view.alerts.values()
            }
            | (set(status.active_alerts) if status else set())
        )
        out.append(
            (
                view.robot_id,
                state_text,
                plan_id,
                waypoint,
                str(status.loop_count) if status else "-",
                loop,
                idle,
                ", ".join(kinds) if kinds else "-",
            )
        )
    return out


def zone_rows(state: MonitorState) -> list[tuple[str, ...]]:
    """One row of ``ZONE_COLUMNS`` per zone of each robot's latest revisit report."""
    out: list[tuple[str, ...]] = []
    for view in state.views():
        for zone in view.revisit.zones if view.revisit else ():
            idle = f"{_seconds(zone.idleness_s)} / {_seconds(zone.deadline_s)} s"
            if zone.overdue:
                idle += " OVERDUE"
            planned = _seconds(zone.planned_worst_s) if zone.planned_worst_s > 0 else "-"
            out.append(
                (
                    view.robot_id,
                    zone.name,
                    idle,
                    f"{_seconds(zone.worst_idleness_s)} / {planned} s",
                    f"{_seconds(zone.mean_idleness_s)} s",
                    str(zone.cells),
                )
            )
    return out


def _plain(columns: tuple[str, ...], body: list[tuple[str, ...]]) -> list[str]:
    table = [columns, *body]
    widths = [max(len(row[i]) for row in table) for i in range(len(columns))]
    lines = [
        "  ".join(cell.ljust(widths[i]) for i, cell in enumerate(row)).rstrip() for row in table
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return lines


def render_text(state: MonitorState) -> str:
    """A plain-text table (no colour, no ANSI), one line per robot; then one line per zone
    of the robots patrolling a zoned plan."""
    robots = rows(state)
    lines = _plain(COLUMNS, robots)
    if not robots:
        lines.append("(no robot seen)")
    zones = zone_rows(state)
    if zones:
        lines += ["", *_plain(ZONE_COLUMNS, zones)]
    return "\n".join(lines) + "\n"


def render_rich(state: MonitorState) -> Any:
    """A ``rich.table.Table`` of the same rows, LOST in red and OVERDUE in yellow (with a
    second table of the zones, in a ``rich.console.Group``, when a robot has zones)."""
    from rich.table import Table

    table = Table(title="fare-patrol robots", expand=False)
    for column in COLUMNS:
        table.add_column(column)
    for row in rows(state):
        style = (
            "bold red"
            if row[1].startswith("LOST")
            else ("yellow" if "OVERDUE" in row[6] or row[7] != "-" else "")
        )
        table.add_row(*row, style=style)
    zones = zone_rows(state)
    if not zones:
        return table
    from rich.console import Group

    zone_table = Table(title="zones", expand=False)
    for column in ZONE_COLUMNS:
        zone_table.add_column(column)
    for row in zones:
        zone_table.add_row(*row, style="yellow" if "OVERDUE" in row[2] else "")
    return Group(table, zone_table)
