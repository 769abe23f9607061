"""The service's inbox: what bus threads, jobs and the replanner hand to the loop thread.

Every item is a frozen dataclass (``InboxItem`` is their union); the service dispatches them
with ``match``. Producers never block and the inbox is bounded: ``Inbox.put`` drops an item
when the queue is full (counted in ``full``), and goal statuses and liveliness go ahead of the
poses on an urgent lane that is bounded too
(``put_urgent``): under load a status must not wait behind a burst of poses while the robot
stands idle at its goal.
"""

from __future__ import annotations

import contextlib
import queue
import threading
from collections import deque
from dataclasses import dataclass, field
from typing import Literal

from fare_patrol.daemon.clock import Clock
from fare_patrol.daemon.protocol import AlertKind, GoalStatus, RobotPose
from fare_patrol.daemon.service.plan_book import ActivePlan
from fare_patrol.daemon.service.replanner import PlanResult
from fare_patrol.planner.grid import OccupancyGrid

CommandName = Literal["pause", "resume", "replan", "map"]
JobName = Literal["revisit", "status", "save"]


@dataclass(eq=False)
class Reply:
    """Where the loop puts a command's reply for the queryable thread waiting on ``done``."""

    done: threading.Event = field(default_factory=threading.Event)
    body: bytes = b""

    def send(self, body: bytes) -> None:
        self.body = body
        self.done.set()


@dataclass(frozen=True, slots=True)
class PoseReceived:
    """A pose from the motion bridge; ``topic`` is where it was recorded from (``None``: the
    bridge recorded its own traffic)."""

    pose: RobotPose
    wall_s: float
    topic: str | None


@dataclass(frozen=True, slots=True)
class StatusReceived:
    """A goal status from the motion bridge (``topic`` as for ``PoseReceived``)."""

    status: GoalStatus
    wall_s: float
    topic: str | None


@dataclass(frozen=True, slots=True)
class PresenceChanged:
    """The motion bridge appeared (``alive``) or went away."""

    alive: bool


@dataclass(frozen=True, slots=True)
class ConflictReported:
    """A second bridge for this robot was heard (its messages refused)."""

    detail: str


@dataclass(frozen=True, slots=True)
class BridgeAlert:
    """A condition of the motion bridge raised or cleared (the alert id is its kind)."""

    kind: AlertKind
    message: str
    active: bool


@dataclass(frozen=True, slots=True)
class MapReceived:
    """A map the robot's navigation published (a ROS map source)."""

    grid: OccupancyGrid
    label: str


@dataclass(frozen=True, slots=True)
class PlanFinished:
    """The replanner finished a job (a plan, or the error that stopped it); ``active`` is the
    plan prepared from it and ``refusal`` why its map must not be swapped in (if so)."""

    result: PlanResult
    active: ActivePlan | None = None
    refusal: str | None = None


@dataclass(frozen=True, slots=True)
class MapChanged:
    """The watched map file's content changed."""

    path: str


@dataclass(frozen=True, slots=True)
class CommandReceived:
    """An operator command; ``reply`` is ``None`` for a put (no one waits)."""

    name: CommandName
    payload: bytes = b""
    reply: Reply | None = None


@dataclass(frozen=True, slots=True)
class JobDue:
    """A periodic job's turn (revisit check, status publication, state save)."""

    name: JobName


@dataclass(frozen=True, slots=True)
class RecordingDegraded:
    why: str


@dataclass(frozen=True, slots=True)
class RecordingRecovered:
    path: str


@dataclass(frozen=True, slots=True)
class Wake:
    """Only wakes the loop (an urgent item is waiting)."""


InboxItem = (
    PoseReceived
    | StatusReceived
    | PresenceChanged
    | ConflictReported
    | BridgeAlert
    | MapReceived
    | PlanFinished
    | MapChanged
    | CommandReceived
    | JobDue
    | RecordingDegraded
    | RecordingRecovered
    | Wake
)


class Inbox:
    """A bounded queue for the loop thread plus an urgent lane served first (thread-safe)."""

    def __init__(self, max_items: int = 20_000, max_urgent: int = 4096) -> None:
        self._queue: queue.Queue[InboxItem] = queue.Queue(maxsize=max_items)
        self._urgent: deque[InboxItem] = deque()
        self._max_urgent = max_urgent
        self.full = 0
        """Items dropped because the queue (or the urgent lane) was full."""

    def put(self, item: InboxItem) -> None:
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.full += 1

    def put_urgent(self, item: InboxItem) -> None:
        """Queue ``item`` ahead of everything ``put`` (and wake the loop); a full urgent lane
        drops the item (counted: a flood costs CPU, never memory)."""
        if len(self._urgent) >= self._max_urgent:
            self.full += 1
            return
        self._urgent.append(item)
        with contextlib.suppress(queue.Full):  # a full queue: the loop is awake anyway
            self._queue.put_nowait(Wake())

    def urgent(self, limit: int = 1024) -> list[InboxItem]:
        """Take up to ``limit`` urgent items, oldest first."""
        taken: list[InboxItem] = []
        while len(taken) < limit:
            try:
                taken.append(self._urgent.popleft())
            except IndexError:
                break
        return taken

    def get(self, timeout_s: float) -> InboxItem | None:
        """The next item, waiting at most ``timeout_s``; ``None`` when there was none."""
        try:
            return self._queue.get(timeout=timeout_s)
        except queue.Empty:
            return None

    def get_nowait(self) -> InboxItem | None:
        try:
            return self._queue.get_nowait()
        except queue.Empty:
            return None


class BridgeEvents:
    """The service's ``BridgeSink``: bridge reports become inbox items (never blocks).

    Statuses and presence take the urgent lane; poses queue in order. ``wall`` stamps when
    each item was queued (latency figures).
    """

    def __init__(self, inbox: Inbox, wall: Clock) -> None:
        self._inbox = inbox
        self._wall = wall

    def on_pose(self, pose: RobotPose, topic: str | None) -> None:
        self._inbox.put(PoseReceived(pose, self._wall.now_s(), topic))

    def on_status(self, status: GoalStatus, topic: str | None) -> None:
        self._inbox.put_urgent(StatusReceived(status, self._wall.now_s(), topic))

    def on_presence(self, alive: bool) -> None:
        self._inbox.put_urgent(PresenceChanged(alive))

    def on_conflict(self, detail: str) -> None:
        self._inbox.put_urgent(ConflictReported(detail))

    def on_alert(self, kind: AlertKind, message: str, active: bool) -> None:
        self._inbox.put_urgent(BridgeAlert(kind, message, active))

    def on_map(self, grid: OccupancyGrid, label: str) -> None:
        self._inbox.put(MapReceived(grid, label))
