"""The motion-bridge seam: what the service needs of a robot's navigation, and what it is told.

A ``MotionBridge`` takes goals and cancellations and reports poses, goal statuses, presence and
its clock (and, for a navigation stack that has one, its map and its own alerts).
``open(sink, clock)`` declares everything on the bus; from then on the bridge calls ``sink``
from bus threads (the sink only queues: it never blocks) and feeds clock samples to
``clock.observe``. Poses and statuses reach the service as ``daemon.protocol`` messages
whatever the bridge speaks on the wire, so the state machine, the revisit monitor and the
recorder see one shape. Inputs that fail to decode are counted by the bridge's
``counters()`` (the service turns new rejections into a ``bad_input`` alert).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol

from pydantic import BaseModel

from fare_patrol.daemon.clock import Clock
from fare_patrol.daemon.protocol import AlertKind, Cancel, Goal, GoalStatus, Message, RobotPose
from fare_patrol.planner.grid import OccupancyGrid


class Outbox(Protocol):
    """How a bridge sends and records (the service's ``daemon.service.effects.Outbox``):
    ``publish`` puts a message on the bus, records it and tells the listeners; ``record``
    only records and tells (traffic the bridge sent or received itself)."""

    def publish(self, key: str, message: Message, stamp_s: float | None) -> None: ...

    def record(self, key: str, message: BaseModel, stamp_s: float | None) -> None: ...


class BridgeSink(Protocol):
    """Where a bridge reports (called on bus threads; must not block).

    ``topic`` names where the message came from for the record (the bus key of a ``fare``
    message); ``None`` when the bridge recorded its own traffic.
    """

    def on_pose(self, pose: RobotPose, topic: str | None) -> None: ...

    def on_status(self, status: GoalStatus, topic: str | None) -> None: ...

    def on_presence(self, alive: bool) -> None: ...

    def on_conflict(self, detail: str) -> None:
        """Messages of a second bridge for this robot were refused (at most about once a
        second while it lasts)."""
        ...

    def on_alert(self, kind: AlertKind, message: str, active: bool) -> None:
        """A condition of the bridge raised (``active``) or cleared, e.g. navigation not
        ready or a clock skew; the alert's id is its kind."""
        ...

    def on_map(self, grid: OccupancyGrid, label: str) -> None:
        """A map the robot's navigation published (a ROS map source); ``label`` names it
        (a file-name-safe word)."""
        ...


class RejectionCounter(Protocol):
    """A decoder's count of rejected inputs and the latest reason (``Decoder`` satisfies it)."""

    @property
    def rejected_total(self) -> int: ...

    @property
    def last_error(self) -> str: ...


class MotionBridge(Protocol):
    """A robot's navigation behind the seam (see the module docstring)."""

    @property
    def kind(self) -> str:
        """``fare`` or ``nav2``."""
        ...

    def open(self, sink: BridgeSink, clock: Clock) -> None:
        """Subscribe, watch presence, declare publishers; the sink hears from now on."""
        ...

    def send_goal(self, goal: Goal) -> None:
        """Send (or re-send, with the same ``goal_id``) a goal; never raises for a dead link."""
        ...

    def cancel(self, cancel: Cancel) -> None:
        """Cancel ``cancel.goal_id`` (``None``: whatever the bridge does)."""
        ...

    def counters(self) -> Mapping[str, RejectionCounter]:
        """Input name -> its rejection counter."""
        ...

    def close(self) -> None:
        """Undeclare everything (idempotent); the sink hears nothing more."""
        ...
