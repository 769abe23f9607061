"""The ``nav2`` bridge's goal traffic, on threads of its own: sends, cancels, results, probes.

``GoalLane`` keeps every blocking call off the bus threads and off the daemon's loop:

* **calls thread** (FIFO, so a cancel follows the send it cancels): ``send`` — a fresh
  attempt (UUID) per send, the ``SendGoal`` query with ``send_timeout_s``; accepted ->
  ``accepted`` reported and a result waiter started; refused -> navigation **not ready**.
  ``cancel`` — ``CancelGoal`` for the daemon goal's live attempts (all of ours for ``None``).
* **result waiters** (one thread per accepted attempt, while it runs): ``GetResult`` with
  ``result_wait_s``; a timed-out wait asks again with the same UUID (the reply is deferred
  until the goal ends, not lost); an answer is mapped by the ``GoalBook``; a server that
  finished the query unanswered is asked again a few times while it is present; a result
  that cannot be read because of a distro mismatch raises ``bridge_config`` once, and from
  then on the status array decides outcomes (no more unreadable queries).
* **not ready**: a refused goal (Nav2 refuses goals while its lifecycle nodes are inactive)
  raises ``bridge_not_ready`` (the service pauses the patrol) and the refused goal is sent
  again as a **probe** with exponential backoff (``retry_initial_s`` doubling up to
  ``retry_max_s``, wall time) — a new UUID each time; a probe that is accepted is cancelled
  at once (the daemon resumes with a goal of its own) and the alert clears.

Waiter threads are daemon threads and stop with ``close()``: a blocked query ends with the
bus session at the latest.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from typing import Protocol

from pydantic import BaseModel

from fare_patrol.daemon.bridges.nav2_client import ActionClient
from fare_patrol.daemon.bridges.nav2_goals import Attempt, GoalBook, Outcome
from fare_patrol.daemon.bridges.nav2_records import (
    Nav2Cancel,
    Nav2GoalResponse,
    Nav2GoalSent,
    Nav2Result,
)
from fare_patrol.daemon.config import Nav2BridgeConfig
from fare_patrol.daemon.protocol import AlertKind, Cancel, Goal, GoalState
from fare_patrol.daemon.protocol.ros2 import GoalInfo, GoalResult, Pose3, PoseStamped, Stamp
from fare_patrol.daemon.recording.topics import (
    TOPIC_NAV2_CANCEL,
    TOPIC_NAV2_GOAL,
    TOPIC_NAV2_GOAL_RESPONSE,
    TOPIC_NAV2_RESULT,
)

NO_REPLY_RETRIES = 5
"""GetResult queries finished unanswered while the server is present, before giving up (the
goal is then lost with the server's run)."""
MAX_WAITERS = 32


class LaneHooks(Protocol):
    """What the lane needs of its bridge."""

    def report(self, goal_id: str, state: GoalState, reason: str) -> None: ...

    def alert(self, kind: AlertKind, message: str, active: bool) -> None: ...

    def record(self, topic: str, message: BaseModel) -> None: ...

    def flush_pose(self) -> None: ...

    @property
    def run(self) -> str: ...

    @property
    def present(self) -> bool: ...

    def stamp_s(self) -> float: ...


class GoalLane:
    """Sends, cancels, result waits and probes (see the module docstring)."""

    def __init__(
        self,
        client: ActionClient,
        book: GoalBook,
        settings: Nav2BridgeConfig,
        hooks: LaneHooks,
        wall_s: Callable[[], float] = time.monotonic,
    ) -> None:
        self.client = client
        self.book = book
        self.settings = settings
        self.hooks = hooks
        self._wall_s = wall_s
        self._calls: queue.Queue[Callable[[], None] | None] = queue.Queue()
        self._thread = threading.Thread(target=self._serve, name="nav2-calls", daemon=True)
        self._closed = threading.Event()
        self._lock = threading.Lock()
        self._waiters = 0
        self._not_ready = False
        self._probe: Goal | None = None
        self._probe_busy = False
        self._backoff_s = settings.retry_initial_s
        self._next_probe_s = 0.0
        self._results_unreadable = False
        self.stats = dict.fromkeys(
            ("sent", "accepted", "refused", "no_reply", "probes", "requeries", "results",
             "canceled", "waiters_skipped", "errors", "send_latency_max_s"), 0.0,
        )  # fmt: skip

    # --- lifecycle -------------------------------------------------------------------------
    def start(self) -> None:
        self._thread.start()

    def close(self, timeout_s: float = 2.0) -> None:
        """Finish the calls queued (the daemon's last cancel at its stop), for at most
        ``timeout_s``, then stop the result waiters."""
        self._calls.put(None)
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=timeout_s)
        self._closed.set()

    @property
    def not_ready(self) -> bool:
        with self._lock:
            return self._not_ready

    # --- entry points (any thread; never block) --------------------------------------------
    def send(self, goal: Goal) -> None:
        self._calls.put(lambda: self._send(goal, probe=False))

    def cancel(self, cancel: Cancel) -> None:
        self._calls.put(lambda: self._cancel(cancel))

    def tick(self) -> None:
        """Ticker thread: send a readiness probe when one is due."""
        now = self._wall_s()
        with self._lock:
            if not self._not_ready or self._probe_busy or self._probe is None:
                return
            if now < self._next_probe_s:
                return
            self._probe_busy = True
            probe = self._probe
            self._next_probe_s = now + self._backoff_s
            self._backoff_s = min(2.0 * self._backoff_s, self.settings.retry_max_s)
        self._calls.put(lambda: self._send(probe, probe=True))

    # --- the calls thread --------------------------------------------------------------------
    def _serve(self) -> None:
        while True:
            job = self._calls.get()
            if job is None:
                return
            try:
                job()
            except Exception:  # noqa: BLE001 - one bad call must not end the lane
                self.stats["errors"] += 1

    def _target(self, goal: Goal) -> PoseStamped:
        # stamp 0: "the latest transform" for tf2, as ROS tools send goals
        return PoseStamped(Pose3.planar(goal.x_m, goal.y_m, goal.yaw_rad), self.settings.frame_id)

    def _send(self, goal: Goal, *, probe: bool) -> None:
        attempt = self.book.start(goal, self.hooks.run, probe=probe)
        self.stats["probes" if probe else "sent"] += 1
        self.hooks.record(
            TOPIC_NAV2_GOAL,
            Nav2GoalSent(
                stamp_s=self.hooks.stamp_s(), goal=goal, uuid=attempt.text,
                server=self.client.wire.action_name, frame_id=self.settings.frame_id,
                behavior_tree=self.settings.behavior_tree, probe=probe,
            ),
        )  # fmt: skip
        call = self.client.send_goal(
            attempt.uuid, self._target(goal), self.settings.behavior_tree,
            self.settings.send_timeout_s,
        )  # fmt: skip
        self.stats["send_latency_max_s"] = max(self.stats["send_latency_max_s"], call.latency_s)
        reply = call.value
        outcome = "accepted" if reply and reply.accepted else "refused" if reply else call.failure
        self.hooks.record(
            TOPIC_NAV2_GOAL_RESPONSE,
            Nav2GoalResponse(
                stamp_s=self.hooks.stamp_s(), uuid=attempt.text, goal_id=goal.goal_id,
                outcome=outcome, server_stamp_s=reply.stamp.to_s() if reply else 0.0,
                latency_ms=1e3 * call.latency_s,
            ),
        )  # fmt: skip
        if probe:
            with self._lock:
                self._probe_busy = False
        if reply is None:
            self.stats["no_reply"] += 1
            if call.failure != "timeout":  # a lost reply: the status array may adopt it
                self.book.end_quietly(attempt.uuid)
            return
        if not reply.accepted:
            self.stats["refused"] += 1
            self.book.end_quietly(attempt.uuid)
            self._refused(goal, attempt)
            return
        self.stats["accepted"] += 1
        taken = self.book.accepted(attempt.uuid, reply.stamp)
        self._ready()
        if probe:
            self._cancel_attempt(attempt, "readiness probe accepted")
            return
        if taken is not None:  # else the status array told first (the bridge adopted it)
            self.accepted(attempt)

    def accepted(self, attempt: Attempt) -> None:
        """Report an accepted attempt (when it speaks for its goal) and wait for its result."""
        if self.book.is_latest(attempt):
            self.hooks.report(attempt.goal.goal_id, "accepted", f"nav2 goal {attempt.text}")
        self._start_waiter(attempt)

    def _cancel(self, cancel: Cancel) -> None:
        for attempt in self.book.live(cancel.goal_id):
            self._cancel_attempt(attempt, cancel.reason)

    def _cancel_attempt(self, attempt: Attempt, reason: str) -> None:
        self.book.mark_canceling(attempt.uuid)
        info = GoalInfo(attempt.uuid, Stamp())
        call = self.client.cancel(info, self.settings.cancel_timeout_s)
        self.stats["canceled"] += 1
        code = int(call.value.return_code) if call.value is not None else -1
        self.hooks.record(
            TOPIC_NAV2_CANCEL,
            Nav2Cancel(
                stamp_s=self.hooks.stamp_s(), uuid=attempt.text, goal_id=attempt.goal.goal_id,
                return_code=code, reason=reason[:512],
            ),
        )  # fmt: skip

    # --- readiness ---------------------------------------------------------------------------
    def _refused(self, goal: Goal, attempt: Attempt) -> None:
        with self._lock:
            self._probe = goal
            if self._not_ready:
                return
            self._not_ready = True
            self._backoff_s = self.settings.retry_initial_s
            self._next_probe_s = self._wall_s() + self._backoff_s
        server = self.client.wire.action_name
        message = (
            f"navigation not ready: {server} refused goal {attempt.text} (Nav2's lifecycle "
            f"nodes inactive?); probing every {self.settings.retry_initial_s:g} to "
            f"{self.settings.retry_max_s:g} s"
        )
        self.hooks.alert("bridge_not_ready", message, True)

    def _ready(self) -> None:
        with self._lock:
            if not self._not_ready:
                return
            self._not_ready = False
            self._probe = None
        self.hooks.alert("bridge_not_ready", "navigation accepts goals again", False)

    # --- results -----------------------------------------------------------------------------
    def _start_waiter(self, attempt: Attempt) -> None:
        if not self.book.claim_waiter(attempt.uuid):
            return
        with self._lock:
            if self._waiters >= MAX_WAITERS and not self.book.is_latest(attempt):
                self.stats["waiters_skipped"] += 1
                return
            self._waiters += 1
        name = f"nav2-result-{attempt.text[:8]}"
        threading.Thread(target=self._await, args=(attempt,), name=name, daemon=True).start()

    def _await(self, attempt: Attempt) -> None:
        try:
            self._wait_result(attempt)
        finally:
            with self._lock:
                self._waiters -= 1

    def _wait_result(self, attempt: Attempt) -> None:
        """Long because: one loop over every way a GetResult can end (see the module
        docstring), each a few lines."""
        unanswered = 0
        while not self._closed.is_set() and not attempt.final:
            if self._results_unreadable:
                ended = self.book.unreadable(attempt.uuid)
                if ended is not None:
                    self.finish(ended, None)
                return  # the status array decides
            call = self.client.get_result(attempt.uuid, self.settings.result_wait_s)
            if self._closed.is_set():
                return
            if call.value is not None:
                ended = self.book.on_result(attempt.uuid, call.value)
                if ended is not None:
                    self.finish(ended, call.value)
                    return
                if attempt.final:
                    return
                self._closed.wait(self.settings.retry_initial_s)  # not final yet: ask again
            elif call.failure == "timeout":
                attempt.requeries += 1
                self.stats["requeries"] += 1
            elif call.failure == "undecodable" and call.mismatch:
                self._results_unreadable = True
                self.hooks.alert("bridge_config", call.mismatch, True)
            elif call.failure == "error" or not self.hooks.present:
                return  # the server's next run ends the attempt (run_changed)
            else:
                unanswered += 1
                if unanswered > NO_REPLY_RETRIES:
                    return
                self._closed.wait(self.settings.retry_initial_s)

    def finish(self, outcome: Outcome, result: GoalResult | None) -> None:
        """Record an ended attempt and report it when it speaks for its goal."""
        attempt = outcome.attempt
        self.stats["results"] += 1
        code = -1 if result is None or result.error_code is None else int(result.error_code)
        status = result.status if result is not None else attempt.status
        self.hooks.record(
            TOPIC_NAV2_RESULT,
            Nav2Result(
                stamp_s=self.hooks.stamp_s(), uuid=attempt.text, goal_id=attempt.goal.goal_id,
                status=int(status), status_name=status.name.lower(), error_code=code,
                error_msg=(result.error_msg or "") if result is not None else "",
                state=outcome.state if outcome.report else "", reason=outcome.reason[:512],
                requeries=attempt.requeries,
            ),
        )  # fmt: skip
        if outcome.report:
            self.hooks.flush_pose()
            self.hooks.report(attempt.goal.goal_id, outcome.state, outcome.reason)
