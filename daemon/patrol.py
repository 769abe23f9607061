"""The patrol state machine as data: states, events, commands, a transition table and ``step``.

``step(patrol, event) -> (patrol, commands)`` is pure: it never touches the bus, a clock or a
file. ``daemon/service.py`` feeds it events (bridge poses and goal statuses, liveliness,
ticks, operator commands, new plans) and carries out the commands it returns (send/cancel a
goal, raise/clear an alert, emit an event, activate a plan).

States (``PatrolState``) and what moves between them (``TRANSITIONS`` is the table; an event
not listed for a state changes nothing but the bookkeeping of the last pose and liveliness)::

    idle ──Start──▶ waiting_for_bridge ──first Pose──▶ patrolling (a goal outstanding)
    patrolling ──reached──▶ patrolling (next waypoint; loop counted at the loop's first waypoint)
    patrolling ──failed / canceled / timeout──▶ patrolling (same waypoint again, ``retries``
                 times; then skipped with a ``goal_skipped`` alert and the next waypoint)
    patrolling ──bridge lost (no pose for lost_after_s, or the liveliness token gone and no
                 pose for presence_grace_wall_s)──▶ paused(bridge)
    patrolling ──Pause──▶ paused(operator, or navigation: the bridge says it is not ready)
    paused ──bridge back / Resume──▶ patrolling, at the waypoint nearest the robot
    any ──Stop──▶ stopped (terminal; the outstanding goal is cancelled)

Arrival: a goal is reached when its ``reached`` status arrives or (``arrival_from_pose``, the
default) when a pose puts the robot within the goal's own tolerances of the waypoint, whichever
comes first: a lost ``reached`` status then costs nothing, and the bridge's late status for it
is ignored as stale.

Goal delivery is at-least-once: a goal with no status for it after the ack timeout (in bridge
time *and* wall time), or whose robot stands near the goal (2x the tolerances) without a final
status for that long, is re-sent with the same ``goal_id`` (the bridge treats a goal id it
already has idempotently and re-announces its state), at most ``max_resends`` times per goal;
the goal deadline is not extended by a re-send.

A ``NewPlan`` while a goal is outstanding is held and swapped in at the next goal boundary
(reached or skipped), starting at the new plan's waypoint nearest the robot; when no goal is
outstanding it is swapped in at once. Loops: a loop starts at the first waypoint reached after
start, resume or plan swap, and is complete when the patrol gets back to that waypoint
(reached or skipped); ``loop_time_s`` is bridge time between the two.

Times: ``now_s`` is bridge time (sim time under a time-scaled simulator); ``wall_s`` is a
monotonic wall clock used only so that a fast sim's jitter is never taken for a bridge outage.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import Any

from fare_patrol.daemon.protocol import AlertKind
from fare_patrol.planner.types import PatrolPlan


class PatrolState(StrEnum):
    IDLE = "idle"
    WAITING_FOR_BRIDGE = "waiting_for_bridge"
    PATROLLING = "patrolling"
    PAUSED = "paused"
    STOPPED = "stopped"


BRIDGE = "bridge"
OPERATOR = "operator"
NAVIGATION = "navigation"
"""The pause reason of a navigation that refuses goals (Nav2 lifecycle inactive): the bridge
says so with a ``bridge_not_ready`` alert and the service pauses until it clears."""


# --- plan and policy ----------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class PlanRef:
    """What the state machine needs of a plan: its id, waypoints and planned leg times.

    ``leg_times_s[i]`` is the planned time of the leg from waypoint ``i`` to ``i + 1`` (the
    last one closes the loop), as in ``PlanMetrics``.
    """

    plan_id: str
    waypoints: tuple[tuple[float, float, float], ...]
    leg_times_s: tuple[float, ...] = ()
    revisit_time_s: float = 0.0
    nearest_fn: Callable[[float, float], int | None] | None = field(
        default=None, compare=False, repr=False
    )
    """Optional ``(x_m, y_m) -> waypoint index`` (None: no answer, use Euclidean)."""

    def __post_init__(self) -> None:
        if not self.waypoints:
            raise ValueError("a plan needs at least one waypoint")

    @classmethod
    def from_plan(
        cls,
        plan: PatrolPlan,
        plan_id: str,
        nearest_fn: Callable[[float, float], int | None] | None = None,
    ) -> PlanRef:
        return cls(
            plan_id,
            tuple((w.x_m, w.y_m, w.yaw_rad) for w in plan.waypoints),
            tuple(float(t) for t in plan.metrics.leg_times_s),
            float(plan.metrics.revisit_time_s),
            nearest_fn,
        )

    @property
    def count(self) -> int:
        return len(self.waypoints)

    def arrival_leg_s(self, index: int, *, in_order: bool) -> float:
        """Planned time to reach waypoint ``index``: its incoming leg when driving in plan
        order, else (start, resume, swap) the longest leg of the plan."""
        if not self.leg_times_s:
            return self.revisit_time_s / max(1, self.count)
        if in_order and len(self.leg_times_s) == self.count:
            return self.leg_times_s[(index - 1) % self.count]
        return max(self.leg_times_s)

    def nearest(self, x_m: float, y_m: float) -> int:
        """Index of the waypoint nearest to ``(x_m, y_m)``: by ``nearest_fn`` (the service
        gives a geodesic one) when set and it has an answer, else Euclidean; lowest on ties."""
        if self.nearest_fn is not None:
            index = self.nearest_fn(x_m, y_m)
            if index is not None and 0 <= index < self.count:
                return index
        return self.nearest_euclidean(x_m, y_m)

    def nearest_euclidean(self, x_m: float, y_m: float) -> int:
        """Index of the waypoint nearest (Euclidean) to ``(x_m, y_m)``; the lowest on ties."""
        best, best_d2 = 0, math.inf
        for index, (wx, wy, _) in enumerate(self.waypoints):
            d2 = (wx - x_m) ** 2 + (wy - y_m) ** 2
            if d2 < best_d2:
                best, best_d2 = index, d2
        return best


@dataclass(frozen=True, slots=True)
class Policy:
    """Failure and bridge-loss policy (from ``DaemonConfig``; see docs/config.md)."""

    goal_timeout_factor: float = 3.0
    goal_timeout_slack_s: float = 10.0
    retries: int = 2
    skip: bool = True
    lost_after_s: float = 5.0
    lost_after_wall_s: float = 0.5
    xy_tolerance_m: float = 0.10
    yaw_tolerance_rad: float = 0.10
    ack_timeout_s: float = 2.0
    ack_timeout_wall_s: float = 0.1
    max_resends: int = 3
    arrival_from_pose: bool = True
    presence_grace_wall_s: float = 0.25
    """A gone liveliness token pauses only once no pose came for this long (wall): a starved
    process can miss its lease while its poses still flow."""

    @classmethod
    def from_config(cls, config: Any) -> Policy:
        """From a ``daemon.config.DaemonConfig``."""
        return cls(
            goal_timeout_factor=config.failure.goal_timeout_factor,
            goal_timeout_slack_s=config.failure.goal_timeout_slack_s,
            retries=config.failure.retries,
            skip=config.failure.skip,
            lost_after_s=config.bridge.lost_after_s,
            lost_after_wall_s=config.bridge.lost_after_wall_s,
            xy_tolerance_m=config.patrol.xy_tolerance_m,
            yaw_tolerance_rad=config.patrol.yaw_tolerance_rad,
            ack_timeout_s=config.failure.ack_timeout_s,
            ack_timeout_wall_s=config.failure.ack_timeout_wall_s,
            max_resends=config.failure.max_resends,
            arrival_from_pose=config.patrol.arrival_from_pose,
            presence_grace_wall_s=config.bridge.presence_grace_wall_s,
        )

    def goal_timeout_s(self, planned_leg_s: float) -> float:
        return self.goal_timeout_factor * planned_leg_s + self.goal_timeout_slack_s


# --- the machine's state --------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Patrol:
    """Everything ``step`` knows. ``index`` is the waypoint of the outstanding goal (or the
    last one), ``goal_id`` is empty when no goal is outstanding."""

    policy: Policy = Policy()
    state: PatrolState = PatrolState.IDLE
    session: str = "s"
    plan: PlanRef | None = None
    pending_plan: PlanRef | None = None
    index: int = -1
    goal_id: str = ""
    goal_counter: int = 0
    attempt: int = 0
    goal_deadline_s: float = math.inf
    loop_count: int = 0
    loop_start_index: int = -1
    loop_start_s: float | None = None
    last_loop_time_s: float | None = None
    pause_reasons: frozenset[str] = frozenset()
    bridge_alive: bool | None = None
    last_pose: tuple[float, float, float] | None = None
    last_pose_s: float = 0.0
    last_pose_wall_s: float = 0.0
    since_s: float = 0.0
    since_wall_s: float = 0.0
    bridge_alert: bool = False
    skipped: frozenset[int] = frozenset()
    goals_sent: int = 0
    goals_reached: int = 0
    goals_skipped: int = 0
    goal_acked: bool = False
    """A status of the outstanding goal has arrived."""
    goal_sent_s: float = 0.0
    goal_sent_wall_s: float = 0.0
    """When the outstanding goal was last (re)sent, or last probed."""
    resends: int = 0
    """Re-sends of the outstanding goal (same goal_id)."""
    goals_resent: int = 0
    goals_reached_by_pose: int = 0
    """Of ``goals_reached``, those the pose stream showed before their status arrived."""
    at_goal_since_s: float | None = None
    at_goal_since_wall_s: float = 0.0
    """Since when the robot stands at the outstanding goal (None: it does not)."""
    last_wall_s: float = 0.0
    """The latest wall time any event carried."""


# --- events ---------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Start:
    now_s: float
    wall_s: float
    plan: PlanRef
    loop_count: int = 0
    session: str = "s"


@dataclass(frozen=True, slots=True)
class Pose:
    now_s: float
    wall_s: float
    x_m: float
    y_m: float
    yaw_rad: float


@dataclass(frozen=True, slots=True)
class GoalUpdate:
    now_s: float
    goal_id: str
    state: str
    reason: str = ""
    wall_s: float | None = None


@dataclass(frozen=True, slots=True)
class Tick:
    now_s: float
    wall_s: float


@dataclass(frozen=True, slots=True)
class BridgeLiveliness:
    now_s: float
    alive: bool
    wall_s: float | None = None


@dataclass(frozen=True, slots=True)
class Pause:
    now_s: float
    source: str = OPERATOR


@dataclass(frozen=True, slots=True)
class Resume:
    now_s: float
    source: str = OPERATOR


@dataclass(frozen=True, slots=True)
class NewPlan:
    now_s: float
    plan: PlanRef


@dataclass(frozen=True, slots=True)
class Stop:
    now_s: float


Event = Start | Pose | GoalUpdate | Tick | BridgeLiveliness | Pause | Resume | NewPlan | Stop


# --- commands -------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class SendGoal:
    goal_id: str
    seq: int
    plan_id: str
    x_m: float
    y_m: float
    yaw_rad: float
    xy_tolerance_m: float
    yaw_tolerance_rad: float
    attempt: int
    timeout_s: float
    resend: int = 0
    """0 for a new goal; n for the n-th re-send of the same ``goal_id``."""


@dataclass(frozen=True, slots=True)
class CancelGoal:
    goal_id: str
    reason: str


@dataclass(frozen=True, slots=True)
class RaiseAlert:
    kind: AlertKind
    alert_id: str
    message: str
    waypoint_index: int | None = None


@dataclass(frozen=True, slots=True)
class ClearAlert:
    kind: AlertKind
    alert_id: str
    message: str
    waypoint_index: int | None = None


@dataclass(frozen=True, slots=True)
class Emit:
    """A ``PatrolEvent`` to publish: ``kind`` is one of ``EVENT_KINDS``."""

    kind: str
    message: str = ""
    data: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class ActivatePlan:
    """The service must make ``plan_id`` the current plan (monitor, publish, record, persist)."""

    plan_id: str
    start_index: int


Command = SendGoal | CancelGoal | RaiseAlert | ClearAlert | Emit | ActivatePlan
Outcome = tuple[Patrol, tuple[Command, ...]]

EVENT_KINDS = (
    "started",
    "goal_sent",
    "goal_resent",
    "goal_reached",
    "goal_failed",
    "goal_timeout",
    "goal_retry",
    "goal_skipped",
    "loop_completed",
    "plan_swapped",
    "paused",
    "resumed",
    "bridge_lost",
    "bridge_back",
    "stopped",
)


# --- helpers --------------------------------------------------------------------------------
def _goal_command(
    p: Patrol,
    plan: PlanRef,
    goal_id: str,
    index: int,
    attempt: int,
    timeout_s: float,
    resend: int = 0,
) -> SendGoal:
    """The ``SendGoal`` to waypoint ``index`` of ``plan`` with the policy's tolerances."""
    x_m, y_m, yaw_rad = plan.waypoints[index]
    policy = p.policy
    return SendGoal(
        goal_id,
        index,
        plan.plan_id,
        x_m,
        y_m,
        yaw_rad,
        policy.xy_tolerance_m,
        policy.yaw_tolerance_rad,
        attempt,
        timeout_s,
        resend,
    )


def _send(p: Patrol, now_s: float, index: int, *, in_order: bool, attempt: int = 0) -> Outcome:
    """Send the goal for waypoint ``index`` of the current plan; state becomes patrolling."""
    assert p.plan is not None
    plan = p.plan
    counter = p.goal_counter + 1
    goal_id = f"{p.session}-{counter}"
    timeout_s = p.policy.goal_timeout_s(plan.arrival_leg_s(index, in_order=in_order))
    command = _goal_command(p, plan, goal_id, index, attempt, timeout_s)
    p = replace(
        p,
        state=PatrolState.PATROLLING,
        index=index,
        goal_id=goal_id,
        goal_counter=counter,
        attempt=attempt,
        goal_deadline_s=now_s + timeout_s,
        goals_sent=p.goals_sent + 1,
        goal_acked=False,
        goal_sent_s=now_s,
        goal_sent_wall_s=p.last_wall_s,
        resends=0,
        at_goal_since_s=None,
    )
    event = Emit(
        "goal_sent",
        f"goal {goal_id} to waypoint {index}",
        {"goal_id": goal_id, "seq": index, "plan_id": plan.plan_id, "attempt": attempt},
    )
    return p, (command, event)


def _resend(p: Patrol, now_s: float, wall_s: float, why: str) -> Outcome:
    """Send the outstanding goal again with the same id (the deadline stays)."""
    assert p.plan is not None
    resend = p.resends + 1
    timeout_s = max(0.0, p.goal_deadline_s - now_s)
    command = _goal_command(p, p.plan, p.goal_id, p.index, p.attempt, timeout_s, resend)
    p = replace(
        p,
        resends=resend,
        goals_resent=p.goals_resent + 1,
        goal_sent_s=now_s,
        goal_sent_wall_s=wall_s,
    )
    event = Emit(
        "goal_resent",
        f"goal {p.goal_id} to waypoint {p.index} re-sent ({resend}/{p.policy.max_resends}): {why}",
        {"goal_id": p.goal_id, "seq": p.index, "resend": resend, "reason": why},
    )
    return p, (command, event)


def _resend_due(p: Patrol, now_s: float, wall_s: float) -> str | None:
    """Why the outstanding goal should be re-sent now (None: it should not)."""
    if not p.goal_id or p.resends >= p.policy.max_resends:
        return None
    policy = p.policy
    if not p.goal_acked:
        if (
            now_s - p.goal_sent_s >= policy.ack_timeout_s
            and wall_s - p.goal_sent_wall_s >= policy.ack_timeout_wall_s
        ):
            return "no status for it"
        return None
    since = p.at_goal_since_s
    if since is None:
        return None
    # at the goal without a final status: probe no more often than the ack timeout
    since_s = max(since, p.goal_sent_s)
    since_wall_s = max(p.at_goal_since_wall_s, p.goal_sent_wall_s)
    if (
        now_s - since_s >= policy.ack_timeout_s
        and wall_s - since_wall_s >= policy.ack_timeout_wall_s
    ):
        return "at the goal but no final status"
    return None


def _at_goal(p: Patrol, x_m: float, y_m: float, yaw_rad: float, factor: float = 2.0) -> bool:
    """The robot stands within ``factor`` x the goal tolerances of the outstanding goal's
    waypoint (2x: near it, for the re-send probe; 1x: arrived)."""
    if not p.goal_id or p.plan is None or not 0 <= p.index < p.plan.count:
        return False
    gx, gy, gyaw = p.plan.waypoints[p.index]
    yaw_error = abs(math.remainder(yaw_rad - gyaw, math.tau))
    return (
        math.hypot(x_m - gx, y_m - gy) <= factor * p.policy.xy_tolerance_m
        and yaw_error <= factor * p.policy.yaw_tolerance_rad
    )


def _swap_pending(p: Patrol) -> tuple[Patrol, tuple[Command, ...]]:
    """Make the pending plan current (if any); the loop restarts."""
    if p.pending_plan is None:
        return p, ()
    new = p.pending_plan
    start = new.nearest(*p.last_pose[:2]) if p.last_pose is not None else 0
    old_id = p.plan.plan_id if p.plan is not None else ""
    p = replace(p, plan=new, pending_plan=None, loop_start_s=None, skipped=frozenset())
    return p, (
        ActivatePlan(new.plan_id, start),
        Emit(
            "plan_swapped",
            f"plan {old_id} -> {new.plan_id}, starting at waypoint {start}",
            {"old_plan_id": old_id, "plan_id": new.plan_id, "start_index": start},
        ),
    )


def _begin_at_nearest(p: Patrol, now_s: float) -> Outcome:
    """(Re)start patrolling at the waypoint nearest the robot (swapping a pending plan in)."""
    p, commands = _swap_pending(p)
    assert p.plan is not None
    index = p.plan.nearest(*p.last_pose[:2]) if p.last_pose is not None else 0
    p = replace(p, loop_start_s=None, pause_reasons=frozenset())
    p, sent = _send(p, now_s, index, in_order=False)
    return p, commands + sent


def _bridge_ok(p: Patrol, now_s: float, wall_s: float) -> bool:
    if p.bridge_alive is False or p.last_pose is None:
        return False
    return not _silent(p, now_s, wall_s)


def _silent(p: Patrol, now_s: float, wall_s: float) -> bool:
    return (
        now_s - p.last_pose_s > p.policy.lost_after_s
        and wall_s - p.last_pose_wall_s > p.policy.lost_after_wall_s
    )


def _cancel_outstanding(p: Patrol, reason: str) -> tuple[Patrol, tuple[Command, ...]]:
    if not p.goal_id:
        return p, ()
    command = CancelGoal(p.goal_id, reason)
    return replace(p, goal_id="", goal_deadline_s=math.inf), (command,)


def _pause(p: Patrol, reason: str, why: str) -> Outcome:
    """Add a pause reason; from patrolling this cancels the goal and alerts on bridge loss."""
    commands: tuple[Command, ...] = ()
    was = p.state
    p, cancel = _cancel_outstanding(p, f"paused: {why}")
    commands += cancel
    if reason == BRIDGE and not p.bridge_alert:
        commands += (RaiseAlert("bridge_lost", "bridge_lost", f"bridge lost: {why}"),)
        commands += (Emit("bridge_lost", why),)
        p = replace(p, bridge_alert=True)
    if was != PatrolState.PAUSED:
        commands += (Emit("paused", why, {"reason": reason}),)
    p = replace(
        p,
        state=PatrolState.PAUSED,
        pause_reasons=p.pause_reasons | {reason},
        loop_start_s=None,
    )
    return p, commands


def _bridge_back(p: Patrol, now_s: float) -> Outcome:
    commands: tuple[Command, ...] = ()
    if p.bridge_alert:
        commands += (ClearAlert("bridge_lost", "bridge_lost", "bridge back"),)
        commands += (Emit("bridge_back", "bridge back"),)
    p = replace(p, bridge_alert=False, pause_reasons=p.pause_reasons - {BRIDGE})
    if p.state == PatrolState.PAUSED and not p.pause_reasons:
        p, resumed = _begin_at_nearest(p, now_s)
        return p, (*commands, Emit("resumed", "bridge back"), *resumed)
    return p, commands


def _boundary(p: Patrol, now_s: float, *, reached: bool) -> Outcome:
    """Goal boundary at ``p.index``: count loops, swap a pending plan or go to the next one."""
    plan = p.plan
    assert plan is not None
    commands: tuple[Command, ...] = ()
    index = p.index
    if p.loop_start_s is None:
        if reached:
            p = replace(p, loop_start_index=index, loop_start_s=now_s)
    elif index == p.loop_start_index:
        loop_time_s = now_s - p.loop_start_s
        p = replace(
            p, loop_count=p.loop_count + 1, loop_start_s=now_s, last_loop_time_s=loop_time_s
        )
        commands += (
            Emit(
                "loop_completed",
                f"loop {p.loop_count} in {loop_time_s:.1f} s",
                {
                    "loop": p.loop_count,
                    "loop_time_s": loop_time_s,
                    "planned_s": plan.revisit_time_s,
                    "plan_id": plan.plan_id,
                },
            ),
        )
    p = replace(p, goal_id="", goal_deadline_s=math.inf)
    if p.pending_plan is not None:
        p, swapped = _swap_pending(p)
        assert p.plan is not None
        start = next(c.start_index for c in swapped if isinstance(c, ActivatePlan))
        p, sent = _send(p, now_s, start, in_order=False)
        return p, commands + swapped + sent
    p, sent = _send(p, now_s, (index + 1) % plan.count, in_order=True)
    return p, commands + sent


def _goal_failed(p: Patrol, now_s: float, kind: str, reason: str) -> Outcome:
    """A failed or timed-out goal: retry it per the policy, then skip it (with an alert)."""
    assert p.plan is not None
    index, attempt = p.index, p.attempt
    commands: tuple[Command, ...] = (
        Emit(kind, f"goal {p.goal_id} to waypoint {index}: {reason}", _goal_data(p, reason)),
    )
    p = replace(p, goal_id="", goal_deadline_s=math.inf)
    if attempt < p.policy.retries or not p.policy.skip:
        p, sent = _send(p, now_s, index, in_order=p.loop_start_s is not None, attempt=attempt + 1)
        retry = Emit("goal_retry", f"waypoint {index}, attempt {attempt + 1}", {"seq": index})
        return p, (*commands, retry, *sent)
    message = f"waypoint {index} skipped after {attempt + 1} attempts: {reason}"
    commands += (Emit("goal_skipped", message, {"seq": index, "attempts": attempt + 1}),)
    if index not in p.skipped:
        commands += (RaiseAlert("goal_skipped", f"goal_skipped/{index}", message, index),)
    p = replace(p, skipped=p.skipped | {index}, goals_skipped=p.goals_skipped + 1)
    p, more = _boundary(p, now_s, reached=False)
    return p, commands + more


def _goal_data(p: Patrol, reason: str) -> dict[str, Any]:
    return {"goal_id": p.goal_id, "seq": p.index, "attempt": p.attempt, "reason": reason}


# --- transitions ----------------------------------------------------------------------------
def _idle_start(p: Patrol, e: Start) -> Outcome:
    p = replace(
        p,
        plan=e.plan,
        loop_count=e.loop_count,
        session=e.session,
        state=PatrolState.WAITING_FOR_BRIDGE,
        since_s=e.now_s,
        since_wall_s=e.wall_s,
    )
    started = Emit("started", f"plan {e.plan.plan_id}", {"plan_id": e.plan.plan_id})
    if _bridge_ok(p, e.now_s, e.wall_s):
        p, sent = _begin_at_nearest(p, e.now_s)
        return p, (started, *sent)
    return p, (started,)


def _waiting_pose(p: Patrol, e: Pose) -> Outcome:
    if p.bridge_alive is False:
        return p, ()
    commands: tuple[Command, ...] = ()
    if p.bridge_alert:
        commands += (ClearAlert("bridge_lost", "bridge_lost", "bridge up"),)
        p = replace(p, bridge_alert=False)
    p, sent = _begin_at_nearest(p, e.now_s)
    return p, commands + sent


def _waiting_tick(p: Patrol, e: Tick) -> Outcome:
    late = (
        e.now_s - p.since_s > p.policy.lost_after_s
        and e.wall_s - p.since_wall_s > p.policy.lost_after_wall_s
    )
    if late and not p.bridge_alert:
        message = "bridge lost: no pose from the bridge since start"
        return replace(p, bridge_alert=True), (RaiseAlert("bridge_lost", "bridge_lost", message),)
    return p, ()


def _swap_now(p: Patrol, e: NewPlan) -> Outcome:
    return _swap_pending(replace(p, pending_plan=e.plan))


def _hold_plan(p: Patrol, e: NewPlan) -> Outcome:
    return replace(p, pending_plan=e.plan), ()


def _pause_operator(p: Patrol, e: Pause) -> Outcome:
    why = "navigation not ready" if e.source == NAVIGATION else f"requested by {e.source}"
    return _pause(p, e.source, why)


def _stop(p: Patrol, e: Stop) -> Outcome:
    p, commands = _cancel_outstanding(p, "daemon stopping")
    return replace(p, state=PatrolState.STOPPED), (*commands, Emit("stopped", "daemon stopping"))


def _patrolling_goal(p: Patrol, e: GoalUpdate) -> Outcome:
    if e.goal_id != p.goal_id or not p.goal_id:
        return p, ()  # a stale status of an earlier goal
    if not p.goal_acked:
        p = replace(p, goal_acked=True)
    if e.state == "reached":
        return _reached(p, e.now_s, e.reason, "status")
    if e.state in ("failed", "canceled"):
        return _goal_failed(p, e.now_s, "goal_failed", e.reason or e.state)
    return p, ()  # accepted / active


def _reached(p: Patrol, now_s: float, reason: str, by: str) -> Outcome:
    """The outstanding goal is reached (``by`` its status or the pose stream)."""
    data = {**_goal_data(p, reason), "by": by}
    commands: tuple[Command, ...] = (Emit("goal_reached", f"waypoint {p.index}", data),)
    if p.index in p.skipped:
        commands += (
            ClearAlert("goal_skipped", f"goal_skipped/{p.index}", "reached again", p.index),
        )
    p = replace(p, skipped=p.skipped - {p.index}, goals_reached=p.goals_reached + 1)
    if by == "pose":
        p = replace(p, goals_reached_by_pose=p.goals_reached_by_pose + 1)
    p, more = _boundary(p, now_s, reached=True)
    return p, commands + more


def _patrolling_pose(p: Patrol, e: Pose) -> Outcome:
    if p.policy.arrival_from_pose and _at_goal(p, e.x_m, e.y_m, e.yaw_rad, factor=1.0):
        return _reached(p, e.now_s, "robot at the goal (pose)", "pose")
    return p, ()


def _patrolling_tick(p: Patrol, e: Tick) -> Outcome:
    if p.last_pose is not None and _silent(p, e.now_s, e.wall_s):
        return _pause(p, BRIDGE, f"no pose for {e.now_s - p.last_pose_s:.1f} s")
    if _presence_gone(p, e.wall_s):
        return _pause(p, BRIDGE, "bridge liveliness token gone")
    if e.now_s >= p.goal_deadline_s and p.goal_id:
        cancel = CancelGoal(p.goal_id, "timeout")
        p, commands = _goal_failed(p, e.now_s, "goal_timeout", "timeout")
        return p, (cancel, *commands)
    why = _resend_due(p, e.now_s, e.wall_s)
    if why is not None:
        return _resend(p, e.now_s, e.wall_s, why)
    return p, ()


def _presence_gone(p: Patrol, wall_s: float) -> bool:
    """The liveliness token is gone and no pose came within the grace (wall time)."""
    return p.bridge_alive is False and wall_s - p.last_pose_wall_s > p.policy.presence_grace_wall_s


def _liveliness(p: Patrol, e: BridgeLiveliness) -> Outcome:
    if not e.alive:
        wall_s = e.wall_s if e.wall_s is not None else p.last_wall_s
        if p.state == PatrolState.WAITING_FOR_BRIDGE or not _presence_gone(p, wall_s):
            return p, ()  # poses still flow: the next tick decides
        return _pause(p, BRIDGE, "bridge liveliness token gone")
    fresh = p.last_pose is not None and e.now_s - p.last_pose_s <= p.policy.lost_after_s
    if BRIDGE in p.pause_reasons and fresh:
        return _bridge_back(p, e.now_s)
    return p, ()


def _paused_pose(p: Patrol, e: Pose) -> Outcome:
    if BRIDGE in p.pause_reasons and p.bridge_alive is not False:
        return _bridge_back(p, e.now_s)
    return p, ()


def _paused_tick(p: Patrol, e: Tick) -> Outcome:
    if BRIDGE not in p.pause_reasons and p.last_pose is not None and _silent(p, e.now_s, e.wall_s):
        return _pause(p, BRIDGE, f"no pose for {e.now_s - p.last_pose_s:.1f} s")
    return p, ()


def _paused_resume(p: Patrol, e: Resume) -> Outcome:
    p = replace(p, pause_reasons=p.pause_reasons - {e.source})
    if p.pause_reasons:
        return p, ()
    if p.last_pose is None:  # paused before the bridge was ever heard
        return replace(p, state=PatrolState.WAITING_FOR_BRIDGE), (Emit("resumed", e.source),)
    p, commands = _begin_at_nearest(p, e.now_s)
    return p, (Emit("resumed", f"resumed by {e.source}"), *commands)


def _idle_plan(p: Patrol, e: NewPlan) -> Outcome:
    return replace(p, plan=e.plan), ()


Handler = Callable[[Patrol, Any], Outcome]
S = PatrolState
TRANSITIONS: dict[tuple[PatrolState, type], Handler] = {
    (S.IDLE, Start): _idle_start,
    (S.IDLE, NewPlan): _idle_plan,
    (S.IDLE, Stop): _stop,
    (S.WAITING_FOR_BRIDGE, Pose): _waiting_pose,
    (S.WAITING_FOR_BRIDGE, Tick): _waiting_tick,
    (S.WAITING_FOR_BRIDGE, NewPlan): _swap_now,
    (S.WAITING_FOR_BRIDGE, Pause): _pause_operator,
    (S.WAITING_FOR_BRIDGE, Stop): _stop,
    (S.PATROLLING, GoalUpdate): _patrolling_goal,
    (S.PATROLLING, Pose): _patrolling_pose,
    (S.PATROLLING, Tick): _patrolling_tick,
    (S.PATROLLING, BridgeLiveliness): _liveliness,
    (S.PATROLLING, Pause): _pause_operator,
    (S.PATROLLING, NewPlan): _hold_plan,
    (S.PATROLLING, Stop): _stop,
    (S.PAUSED, Pose): _paused_pose,
    (S.PAUSED, Tick): _paused_tick,
    (S.PAUSED, BridgeLiveliness): _liveliness,
    (S.PAUSED, Pause): _pause_operator,
    (S.PAUSED, Resume): _paused_resume,
    (S.PAUSED, NewPlan): _swap_now,
    (S.PAUSED, Stop): _stop,
}
"""``(state, event type) -> handler``; a pair not listed leaves the state unchanged."""


def _bookkeeping(p: Patrol, event: Event) -> Patrol:
    """Updates that hold in every state: the last pose and the bridge's liveliness."""
    if isinstance(event, Pose):
        at_goal = _at_goal(p, event.x_m, event.y_m, event.yaw_rad)
        since_s, since_wall_s = p.at_goal_since_s, p.at_goal_since_wall_s
        if not at_goal:
            since_s = None
        elif since_s is None:
            since_s, since_wall_s = event.now_s, event.wall_s
        return replace(
            p,
            last_pose=(event.x_m, event.y_m, event.yaw_rad),
            last_pose_s=event.now_s,
            last_pose_wall_s=event.wall_s,
            last_wall_s=max(p.last_wall_s, event.wall_s),
            at_goal_since_s=since_s,
            at_goal_since_wall_s=since_wall_s,
        )
    if isinstance(event, Tick | Start):
        return replace(p, last_wall_s=max(p.last_wall_s, event.wall_s))
    if isinstance(event, GoalUpdate) and event.wall_s is not None:
        return replace(p, last_wall_s=max(p.last_wall_s, event.wall_s))
    if isinstance(event, BridgeLiveliness):
        wall_s = max(p.last_wall_s, event.wall_s) if event.wall_s is not None else p.last_wall_s
        return replace(p, bridge_alive=event.alive, last_wall_s=wall_s)
    return p


def step(patrol: Patrol, event: Event) -> Outcome:
    """The pure transition function: the next machine state and the commands to carry out."""
    patrol = _bookkeeping(patrol, event)
    handler = TRANSITIONS.get((patrol.state, type(event)))
    if handler is None:
        return patrol, ()
    return handler(patrol, event)
