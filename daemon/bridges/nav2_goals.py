"""The ``nav2`` bridge's goal book: daemon goal ids <-> Nav2 goal ids, and what each outcome means.

Every send of a daemon goal — the first, every re-send with the same ``goal_id``, a readiness
probe — is a new Nav2 goal with a fresh UUID (an ``Attempt``); Nav2 never sees an id twice.
Only the **latest** attempt of a daemon goal speaks for it: statuses of earlier attempts (a
re-send preempts them: Nav2 ends them ABORTED) are recorded, never reported. The book maps
what Nav2 says onto the daemon's goal lifecycle (``GoalState``):

=========================================  ==========================================
Nav2                                        daemon
=========================================  ==========================================
SendGoal accepted                           ``accepted``
status array EXECUTING                      ``active``
GetResult SUCCEEDED                         ``reached``
GetResult CANCELED                          ``canceled``
GetResult ABORTED, a newer goal of ours or  ``canceled`` (preempted: not a failure of the
another client's accepted after it          robot)
GetResult ABORTED                           ``failed``, with Jazzy's ``error_code`` (name)
                                             and ``error_msg``; Humble has no code
GetResult UNKNOWN (result expired, server   the status array's final status of the goal if
restarted)                                   it has one, else ``failed``
the server's run changed under a goal        ``failed`` (the goal is lost with it)
=========================================  ==========================================

Pure bookkeeping: no bus, no threads, no clock; thread-safe (one lock). Bounded: at most
``capacity`` attempts and ``capacity`` foreign goal ids are remembered (oldest first out).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from fare_patrol.daemon.protocol import Goal, GoalState
from fare_patrol.daemon.protocol.ros2 import (
    GoalResult,
    GoalStatusCode,
    GoalStatusEntry,
    Nav2ErrorCode,
    Stamp,
    new_goal_id,
)
from fare_patrol.daemon.protocol.ros2.messages import goal_id_hex

CAPACITY = 512


@dataclass(slots=True)
class Attempt:
    """One Nav2 goal sent for a daemon goal."""

    uuid: bytes
    goal: Goal
    run: str
    probe: bool = False
    order: int = 0
    """Send order among all our attempts (a newer accepted one preempts an older one)."""
    accepted: bool = False
    accepted_stamp: Stamp = field(default_factory=Stamp)
    status: GoalStatusCode = GoalStatusCode.UNKNOWN
    """The latest status the server's status array gave it."""
    final: bool = False
    active_reported: bool = False
    cancel_requested: bool = False
    requeries: int = 0
    results_unreadable: bool = False
    """GetResult cannot be read (distro mismatch): the status array decides the outcome."""
    waiting: bool = False
    """A thread waits for its result."""

    @property
    def text(self) -> str:
        return goal_id_hex(self.uuid)


@dataclass(frozen=True, slots=True)
class Outcome:
    """What an attempt's end means for the daemon; ``report`` when it is the latest attempt
    of its goal (else it is only recorded)."""

    attempt: Attempt
    state: GoalState
    reason: str
    report: bool


@dataclass(slots=True)
class StatusNews:
    """What a status array told: ``activated`` — latest attempts now EXECUTING (report
    ``active``); ``adopted`` — attempts the server accepted before their SendGoal reply came
    (or whose reply was lost): report ``accepted`` and wait for their results; ``outcomes``
    — attempts ended by the array (their results cannot be read)."""

    activated: list[Attempt] = field(default_factory=list)
    adopted: list[Attempt] = field(default_factory=list)
    outcomes: list[Outcome] = field(default_factory=list)


def error_name(code: int) -> str:
    """``TIMEOUT (9003)``, or ``error 104`` for a code of another Nav2 server or BT node."""
    try:
        return f"{Nav2ErrorCode(code).name} ({code})"
    except ValueError:
        return f"error {code}"


def result_outcome(result: GoalResult, preempted_by: str | None) -> tuple[GoalState, str] | None:
    """The daemon state and reason of a final ``GetResult`` (``None``: not final)."""
    status = result.status
    if status is GoalStatusCode.SUCCEEDED:
        return "reached", "nav2: succeeded"
    if status is GoalStatusCode.CANCELED:
        return "canceled", "nav2: canceled"
    if status is not GoalStatusCode.ABORTED:
        return None
    if preempted_by is not None:
        return "canceled", f"nav2: preempted by goal {preempted_by} of another client"
    if result.error_code is None:
        return "failed", "nav2: aborted (a Humble result carries no error code)"
    if result.error_code == 0:
        detail = f": {result.error_msg}" if result.error_msg else ""
        return "failed", f"nav2: aborted without an error code{detail}"
    message = f": {result.error_msg}" if result.error_msg else ""
    return "failed", f"nav2: aborted, {error_name(result.error_code)}{message}"


class GoalBook:
    """Attempts by UUID, the latest per daemon goal, and the other clients' goals seen."""

    def __init__(self, capacity: int = CAPACITY, new_id: Callable[[], bytes] = new_goal_id):
        self.capacity = capacity
        self._new_id = new_id
        self._lock = threading.Lock()
        self._attempts: OrderedDict[bytes, Attempt] = OrderedDict()
        self._latest: OrderedDict[str, bytes] = OrderedDict()
        self._foreign: OrderedDict[bytes, Stamp] = OrderedDict()
        self._sent = 0

    # --- sending ----------------------------------------------------------------------------
    def start(self, goal: Goal, run: str, *, probe: bool = False) -> Attempt:
        """A new attempt (fresh UUID) for ``goal``; it is the goal's latest unless a probe."""
        with self._lock:
            self._sent += 1
            attempt = Attempt(self._new_id(), goal, run, probe=probe, order=self._sent)
            self._attempts[attempt.uuid] = attempt
            if not probe:
                self._latest[goal.goal_id] = attempt.uuid
                self._latest.move_to_end(goal.goal_id)
            self._trim()
        return attempt

    def accepted(self, uuid: bytes, stamp: Stamp) -> Attempt | None:
        """The server took the attempt; it is returned (``None``: unknown, ended, or already
        known accepted from the status array, which came before the SendGoal reply)."""
        with self._lock:
            attempt = self._attempts.get(uuid)
            if attempt is None or attempt.final or attempt.accepted:
                return None
            attempt.accepted, attempt.accepted_stamp = True, stamp
            if attempt.status is GoalStatusCode.UNKNOWN:
                attempt.status = GoalStatusCode.ACCEPTED
            return attempt

    def end_quietly(self, uuid: bytes) -> None:
        """The attempt ended without an outcome to report (refused, lost with the server)."""
        with self._lock:
            attempt = self._attempts.get(uuid)
            if attempt is not None:
                attempt.final = True

    def is_latest(self, attempt: Attempt) -> bool:
        with self._lock:
            return self._is_latest(attempt)

    def _is_latest(self, attempt: Attempt) -> bool:
        return not attempt.probe and self._latest.get(attempt.goal.goal_id) == attempt.uuid

    def get(self, uuid: bytes) -> Attempt | None:
        with self._lock:
            return self._attempts.get(uuid)

    def goal_of(self, uuid: bytes) -> str:
        """The daemon goal id of one of our attempts (empty for another client's goal)."""
        with self._lock:
            attempt = self._attempts.get(uuid)
            return attempt.goal.goal_id if attempt is not None else ""

    def live(self, goal_id: str | None) -> list[Attempt]:
        """Accepted attempts not ended nor being canceled, of ``goal_id`` (``None``: all)."""
        with self._lock:
            return [
                attempt
                for attempt in self._attempts.values()
                if attempt.accepted
                and not attempt.final
                and not attempt.cancel_requested
                and (goal_id is None or attempt.goal.goal_id == goal_id)
            ]

    # --- what the server says ---------------------------------------------------------------
    def on_status_array(self, entries: Iterable[GoalStatusEntry]) -> StatusNews:
        """Take a status array (see ``StatusNews``)."""
        news = StatusNews()
        with self._lock:
            for entry in entries:
                attempt = self._attempts.get(entry.goal_id)
                if attempt is None:
                    self._note_foreign(entry.goal_id, entry.stamp)
                    continue
                attempt.status = entry.status
                if attempt.final:
                    continue
                if not attempt.accepted:
                    attempt.accepted, attempt.accepted_stamp = True, entry.stamp
                    news.adopted.append(attempt)
                if entry.status is GoalStatusCode.EXECUTING and not attempt.active_reported:
                    attempt.active_reported = True
                    if self._is_latest(attempt):
                        news.activated.append(attempt)
                if entry.status.terminal and attempt.results_unreadable:
                    news.outcomes.append(self._end_by_status(attempt, "status array"))
        return news

    def claim_waiter(self, uuid: bytes) -> bool:
        """``True`` once per attempt: the caller waits for its result (nobody else does)."""
        with self._lock:
            attempt = self._attempts.get(uuid)
            if attempt is None or attempt.waiting or attempt.final:
                return False
            attempt.waiting = True
            return True

    def mark_canceling(self, uuid: bytes) -> None:
        with self._lock:
            attempt = self._attempts.get(uuid)
            if attempt is not None:
                attempt.cancel_requested = True

    def on_result(self, uuid: bytes, result: GoalResult) -> Outcome | None:
        """A ``GetResult`` answer: the outcome if it ends the attempt (``None``: it did not,
        or the attempt ended already)."""
        with self._lock:
            attempt = self._attempts.get(uuid)
            if attempt is None or attempt.final:
                return None
            if result.status is GoalStatusCode.UNKNOWN:
                if attempt.status.terminal:
                    return self._end_by_status(attempt, "status array (result expired)")
                text = attempt.text
                reason = (
                    f"nav2: the server does not know goal {text} (its result expired or the "
                    "server restarted)"
                )
                return self._end(attempt, "failed", reason)
            newer = self._newer_of_ours(attempt)
            if result.status is GoalStatusCode.ABORTED and newer is not None:
                attempt.status = result.status  # preempted by our own newer goal: expected
                return self._end(attempt, "canceled", f"nav2: preempted by our newer {newer}")
            mapped = result_outcome(result, self._preempted_by(attempt))
            if mapped is None:
                return None
            attempt.status = result.status
            return self._end(attempt, *mapped)

    def unreadable(self, uuid: bytes) -> Outcome | None:
        """Results of the attempt cannot be read: the status array decides (now, if it has
        already said the goal ended)."""
        with self._lock:
            attempt = self._attempts.get(uuid)
            if attempt is None or attempt.final:
                return None
            attempt.results_unreadable = True
            if attempt.status.terminal:
                return self._end_by_status(attempt, "status array")
            return None

    def run_changed(self, run: str) -> list[Outcome]:
        """The server is a new run: every attempt of an earlier run that had not ended is
        lost with it (``failed``)."""
        with self._lock:
            for attempt in self._attempts.values():
                if not attempt.run:  # sent before the server's presence was known: its run
                    attempt.run = run
            lost = [a for a in self._attempts.values() if not a.final and a.run != run]
            return [
                self._end(attempt, "failed", "nav2: the navigation server restarted; goal lost")
                for attempt in lost
            ]

    # --- under the lock ---------------------------------------------------------------------
    def _end(self, attempt: Attempt, state: GoalState, reason: str) -> Outcome:
        attempt.final = True
        return Outcome(attempt, state, reason, self._is_latest(attempt))

    def _end_by_status(self, attempt: Attempt, source: str) -> Outcome:
        status = attempt.status
        if status is GoalStatusCode.SUCCEEDED:
            return self._end(attempt, "reached", f"nav2: succeeded ({source})")
        if status is GoalStatusCode.CANCELED:
            return self._end(attempt, "canceled", f"nav2: canceled ({source})")
        newer = self._newer_of_ours(attempt)
        if newer is not None:
            return self._end(attempt, "canceled", f"nav2: preempted by our newer {newer}")
        preempted_by = self._preempted_by(attempt)
        if preempted_by is not None:
            reason = f"nav2: preempted by goal {preempted_by} of another client ({source})"
            return self._end(attempt, "canceled", reason)
        return self._end(attempt, "failed", f"nav2: aborted ({source})")

    def _newer_of_ours(self, attempt: Attempt) -> str | None:
        """An attempt of ours sent after ``attempt`` and accepted or still unanswered (Nav2
        runs one goal at a time: the newer one preempted it; its SendGoal reply may come
        after the preempted goal's result), named for the record."""
        for newer in reversed(self._attempts.values()):
            if newer.order <= attempt.order:
                return None
            if newer.accepted or not newer.final:
                if newer.goal.goal_id == attempt.goal.goal_id:
                    return f"try {newer.text} of the same goal"
                return f"goal {newer.goal.goal_id}"
        return None

    def _preempted_by(self, attempt: Attempt) -> str | None:
        """Another client's goal accepted at or after ours (Nav2 aborts ours for it)."""
        if not attempt.accepted:
            return None
        for uuid, stamp in reversed(self._foreign.items()):
            if stamp >= attempt.accepted_stamp:
                return goal_id_hex(uuid)
        return None

    def _note_foreign(self, uuid: bytes, stamp: Stamp) -> None:
        if uuid not in self._foreign:
            self._foreign[uuid] = stamp
            while len(self._foreign) > self.capacity:
                self._foreign.popitem(last=False)

    def _trim(self) -> None:
        while len(self._attempts) > self.capacity:
            oldest = next(
                (uuid for uuid, attempt in self._attempts.items() if attempt.final),
                next(iter(self._attempts)),
            )
            self._attempts.pop(oldest)
        while len(self._latest) > self.capacity:
            self._latest.popitem(last=False)

    def __len__(self) -> int:
        with self._lock:
            return len(self._attempts)
