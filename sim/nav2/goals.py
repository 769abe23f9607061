"""The action server's goal table: what rcl_action keeps per goal, as pure data over sim time.

A goal is known from its acceptance until ``result_timeout_s`` after it ends (rcl_action
expires results; Nav2's bt_navigator sets ``action_server_result_timeout`` = 900 s). While it
is known, it is in the ``GoalStatusArray`` and ``GetResult`` answers with its result (at once
when it has ended, otherwise when it ends); after that, ``GetResult`` answers
``STATUS_UNKNOWN`` and a ``SendGoal`` with its id is a new goal again. A ``SendGoal`` with the
id of a goal still known is refused (rclcpp_action: "goal already exists").

``GoalTable`` never reads a clock: every method takes ``now_s`` (sim time). Not thread-safe:
the fake's lock guards it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from fare_patrol.daemon.protocol.ros2 import GoalResult, GoalStatusCode, GoalStatusEntry, Stamp

ResultWaiter = Callable[[GoalResult], None]
"""Called once with the goal's result when it ends (a deferred ``GetResult`` reply)."""


@dataclass(slots=True)
class GoalRecord:
    """One goal the server knows."""

    goal_id: bytes
    accepted_stamp: Stamp
    status: GoalStatusCode = GoalStatusCode.ACCEPTED
    result: GoalResult | None = None
    ended_s: float | None = None
    behavior_tree: str = ""
    waiters: list[ResultWaiter] = field(default_factory=list)


class GoalTable:
    """Goals by id, in acceptance order, with result expiry."""

    def __init__(self, result_timeout_s: float) -> None:
        if not result_timeout_s > 0.0:
            raise ValueError(f"result_timeout_s must be > 0, got {result_timeout_s}")
        self.result_timeout_s = result_timeout_s
        self._goals: dict[bytes, GoalRecord] = {}
        self.expired = 0

    def __contains__(self, goal_id: bytes) -> bool:
        return goal_id in self._goals

    def get(self, goal_id: bytes) -> GoalRecord | None:
        return self._goals.get(goal_id)

    def add(self, goal_id: bytes, stamp: Stamp, behavior_tree: str = "") -> GoalRecord:
        """Accept a new goal (the caller checked that the id is not known)."""
        record = GoalRecord(goal_id, stamp, behavior_tree=behavior_tree)
        self._goals[goal_id] = record
        return record

    def active(self) -> list[GoalRecord]:
        """Goals not ended yet, oldest first."""
        return [record for record in self._goals.values() if record.result is None]

    def set_status(self, goal_id: bytes, status: GoalStatusCode) -> bool:
        """A non-terminal transition (EXECUTING, CANCELING); ``True`` if it changed anything."""
        record = self._goals.get(goal_id)
        if record is None or record.result is not None or record.status == status:
            return False
        record.status = status
        return True

    def finish(
        self, goal_id: bytes, result: GoalResult, now_s: float
    ) -> list[tuple[ResultWaiter, GoalResult]]:
        """End a goal with ``result``; returns the waiters to answer (outside any lock)."""
        record = self._goals.get(goal_id)
        if record is None or record.result is not None:
            return []
        record.status = result.status
        record.result = result
        record.ended_s = now_s
        waiters, record.waiters = record.waiters, []
        return [(waiter, result) for waiter in waiters]

    def wait_result(self, goal_id: bytes, waiter: ResultWaiter) -> GoalResult | None:
        """The result now if the goal has ended or is unknown (``UNKNOWN``); otherwise the
        waiter is kept and called when it ends (then ``None`` is returned)."""
        record = self._goals.get(goal_id)
        if record is None:
            return GoalResult(GoalStatusCode.UNKNOWN)
        if record.result is not None:
            return record.result
        record.waiters.append(waiter)
        return None

    def expire(self, now_s: float) -> list[bytes]:
        """Forget goals whose result is older than ``result_timeout_s``; their ids."""
        gone = [
            goal_id
            for goal_id, record in self._goals.items()
            if record.ended_s is not None and now_s - record.ended_s >= self.result_timeout_s
        ]
        for goal_id in gone:
            del self._goals[goal_id]
        self.expired += len(gone)
        return gone

    def clear(self) -> list[ResultWaiter]:
        """Forget everything (the server went away); the waiters that will never be answered."""
        waiters = [waiter for record in self._goals.values() for waiter in record.waiters]
        self._goals.clear()
        return waiters

    def status_entries(self) -> list[GoalStatusEntry]:
        """The ``GoalStatusArray`` content: every known goal, oldest first."""
        return [
            GoalStatusEntry(record.goal_id, record.accepted_stamp, record.status)
            for record in self._goals.values()
        ]
