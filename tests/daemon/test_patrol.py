"""The patrol state machine: exhaustive, table-driven checks of the pure ``step`` function."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from fare_patrol.daemon.patrol import (
    TRANSITIONS,
    ActivatePlan,
    BridgeLiveliness,
    CancelGoal,
    ClearAlert,
    Emit,
    GoalUpdate,
    NewPlan,
    Patrol,
    PatrolState,
    Pause,
    PlanRef,
    Policy,
    Pose,
    RaiseAlert,
    Resume,
    SendGoal,
    Start,
    Stop,
    Tick,
    step,
)

S = PatrolState
# a square of 4 waypoints, 10 s per leg
PLAN = PlanRef(
    "p1",
    ((0.0, 0.0, 0.0), (4.0, 0.0, 1.57), (4.0, 4.0, 3.14), (0.0, 4.0, -1.57)),
    (10.0, 10.0, 10.0, 10.0),
    40.0,
)
PLAN2 = PlanRef("p2", ((3.9, 3.9, 0.0), (0.1, 0.1, 0.0)), (20.0, 20.0), 40.0)
POLICY = Policy(
    goal_timeout_factor=2.0,
    goal_timeout_slack_s=5.0,
    retries=1,
    lost_after_s=3.0,
    lost_after_wall_s=0.0,
    max_resends=0,  # re-sends have their own tests (RESEND_POLICY)
)
RESEND_POLICY = replace(
    POLICY, max_resends=2, ack_timeout_s=2.0, ack_timeout_wall_s=0.5, lost_after_s=1000.0
)


def kinds(commands: tuple[object, ...], kind: type) -> list[object]:
    return [c for c in commands if isinstance(c, kind)]


def goal(commands: tuple[object, ...]) -> SendGoal:
    (sent,) = kinds(commands, SendGoal)
    assert isinstance(sent, SendGoal)
    return sent


def events(commands: tuple[object, ...]) -> list[str]:
    return [c.kind for c in commands if isinstance(c, Emit)]


def started(x: float = 3.9, y: float = 0.2) -> tuple[Patrol, tuple[object, ...]]:
    """Start, then a first pose near waypoint 1: the patrol begins at waypoint 1."""
    p, _ = step(Patrol(policy=POLICY), Start(0.0, 0.0, PLAN, session="t"))
    return step(p, Pose(1.0, 1.0, x, y, 0.0))


def reach(p: Patrol, now_s: float) -> tuple[Patrol, tuple[object, ...]]:
    return step(p, GoalUpdate(now_s, p.goal_id, "reached"))


def test_start_waits_for_the_bridge_then_goes_to_the_nearest_waypoint() -> None:
    p, commands = step(Patrol(policy=POLICY), Start(0.0, 0.0, PLAN, session="t"))
    assert p.state == S.WAITING_FOR_BRIDGE
    assert events(commands) == ["started"]
    p, commands = step(p, Pose(1.0, 1.0, 3.9, 0.2, 0.0))
    assert p.state == S.PATROLLING
    sent = goal(commands)
    assert (sent.seq, sent.goal_id, sent.plan_id, sent.attempt) == (1, "t-1", "p1", 0)
    # first goal: planned time is the longest leg; timeout = 2 x 10 + 5
    assert sent.timeout_s == pytest.approx(25.0)
    assert p.goal_deadline_s == pytest.approx(26.0)


def test_loops_forever_in_plan_order_and_counts_loops() -> None:
    p, _ = started()
    seqs = []
    loop_events = []
    now = 1.0
    for _ in range(9):
        now += 10.0
        p, commands = reach(p, now)
        seqs.append(goal(commands).seq)
        loop_events += [c for c in commands if isinstance(c, Emit) and c.kind == "loop_completed"]
        assert goal(commands).timeout_s == pytest.approx(25.0)  # in order: 2 x 10 + 5
    assert seqs == [2, 3, 0, 1, 2, 3, 0, 1, 2]
    assert p.loop_count == 2
    assert [e.data["loop_time_s"] for e in loop_events] == [pytest.approx(40.0)] * 2
    assert p.last_loop_time_s == pytest.approx(40.0)


def test_a_failed_goal_is_retried_then_skipped_with_an_alert_and_the_patrol_goes_on() -> None:
    p, _ = started()
    p, commands = step(p, GoalUpdate(5.0, p.goal_id, "failed", "blocked"))
    assert events(commands) == ["goal_failed", "goal_retry", "goal_sent"]
    retry = goal(commands)
    assert (retry.seq, retry.attempt) == (1, 1)
    p, commands = step(p, GoalUpdate(9.0, p.goal_id, "failed", "blocked"))
    assert "goal_skipped" in events(commands)
    (alert,) = kinds(commands, RaiseAlert)
    assert isinstance(alert, RaiseAlert)
    assert (alert.kind, alert.waypoint_index) == ("goal_skipped", 1)
    assert goal(commands).seq == 2
    assert p.goals_skipped == 1 and p.skipped == frozenset({1})
    # reaching waypoint 1 again on the next loop clears the alert
    for now in (20.0, 30.0, 40.0):
        p, _ = reach(p, now)
    assert p.index == 1
    p, commands = reach(p, 50.0)
    (cleared,) = kinds(commands, ClearAlert)
    assert isinstance(cleared, ClearAlert) and cleared.alert_id == "goal_skipped/1"


def test_a_goal_timeout_cancels_and_retries() -> None:
    p, _ = started()
    p, _ = step(p, GoalUpdate(1.5, p.goal_id, "accepted"))  # acknowledged: no re-send
    p, _ = step(p, Pose(24.0, 24.0, 3.0, 0.0, 0.0))
    p, commands = step(p, Tick(25.0, 25.0))
    assert commands == ()  # deadline is 26
    p, commands = step(p, Pose(25.5, 25.5, 3.0, 0.0, 0.0))
    p, commands = step(p, Tick(26.0, 26.0))
    cancel = kinds(commands, CancelGoal)
    assert len(cancel) == 1 and isinstance(cancel[0], CancelGoal) and cancel[0].goal_id == "t-1"
    assert "goal_timeout" in events(commands)
    assert goal(commands).attempt == 1


def test_skip_false_retries_forever() -> None:
    p, _ = started()
    p = replace(p, policy=replace(POLICY, skip=False))
    for attempt in range(1, 6):
        p, commands = step(p, GoalUpdate(2.0, p.goal_id, "failed"))
        assert goal(commands).attempt == attempt and goal(commands).seq == 1


def test_stale_statuses_are_ignored() -> None:
    p, _ = started()
    before = p
    for state in ("reached", "failed", "canceled", "active"):
        p, commands = step(p, GoalUpdate(2.0, "someone-else", state))
        assert commands == () and p == before
    p, commands = step(p, GoalUpdate(2.0, p.goal_id, "active"))
    assert commands == ()


def test_bridge_silence_pauses_with_an_alert_and_a_pose_resumes_at_the_nearest_waypoint() -> None:
    p, _ = started()
    p, commands = step(p, Tick(3.9, 3.9))
    assert commands == ()  # 2.9 s since the last pose: not lost yet
    p, commands = step(p, Tick(4.5, 4.5))
    assert p.state == S.PAUSED and p.pause_reasons == frozenset({"bridge"})
    assert [type(c) for c in commands][:2] == [CancelGoal, RaiseAlert]
    assert "bridge_lost" in events(commands) and "paused" in events(commands)
    # more silence: no second alert
    p, commands = step(p, Tick(10.0, 10.0))
    assert commands == ()
    p, commands = step(p, Pose(11.0, 11.0, 0.1, 3.8, 0.0))
    assert p.state == S.PATROLLING
    assert kinds(commands, ClearAlert)
    assert goal(commands).seq == 3  # nearest to (0.1, 3.8)
    assert "resumed" in events(commands)


def test_the_wall_clock_guard_prevents_false_loss_under_a_fast_sim() -> None:
    p, _ = started()
    p = replace(p, policy=replace(POLICY, lost_after_wall_s=0.5))
    p, commands = step(p, Tick(20.0, 1.2))  # 19 sim s but only 0.2 wall s of silence
    assert p.state == S.PATROLLING and commands == ()
    p, commands = step(p, Tick(20.0, 1.6))
    assert p.state == S.PAUSED


def test_liveliness_loss_pauses_and_the_return_of_token_and_pose_resumes() -> None:
    p, _ = started()
    p, commands = step(p, BridgeLiveliness(2.0, False, 2.0))  # 1 s wall without a pose
    assert p.state == S.PAUSED and kinds(commands, RaiseAlert)
    # a late pose while the token is gone does not resume
    p, commands = step(p, Pose(2.1, 2.1, 3.9, 0.2, 0.0))
    assert p.state == S.PAUSED and commands == ()
    p, commands = step(p, BridgeLiveliness(2.2, True))
    assert p.state == S.PATROLLING  # the pose is fresh: resume
    assert goal(commands).seq == 1


def test_a_gone_token_while_poses_still_flow_pauses_only_when_they_stop() -> None:
    p, _ = started()
    p, commands = step(p, Pose(2.0, 2.0, 0.5, 0.5, 0.0))
    p, commands = step(p, BridgeLiveliness(2.05, False, 2.05))  # a starved lease, poses flow
    assert p.state == S.PATROLLING and commands == ()
    p, commands = step(p, Pose(2.1, 2.1, 0.6, 0.5, 0.0))
    p, commands = step(p, Tick(2.3, 2.3))
    assert p.state == S.PATROLLING and commands == ()
    p, commands = step(p, Tick(2.4, 2.4))  # 0.3 s wall without a pose: the bridge is gone
    assert p.state == S.PAUSED and kinds(commands, RaiseAlert)


def test_liveliness_back_without_a_fresh_pose_waits_for_one() -> None:
    p, _ = started()
    p, _ = step(p, BridgeLiveliness(2.0, False, 2.0))
    p, commands = step(p, BridgeLiveliness(20.0, True))
    assert p.state == S.PAUSED and commands == ()
    p, commands = step(p, Pose(21.0, 21.0, 0.0, 0.0, 0.0))
    assert p.state == S.PATROLLING and goal(commands).seq == 0


def test_operator_pause_and_resume() -> None:
    p, _ = started()
    p, commands = step(p, Pause(2.0))
    assert p.state == S.PAUSED and p.pause_reasons == frozenset({"operator"})
    assert kinds(commands, CancelGoal) and not kinds(commands, RaiseAlert)
    p, commands = step(p, Pose(2.5, 2.5, 0.0, 3.9, 0.0))  # a pose does not resume an operator pause
    assert p.state == S.PAUSED and commands == ()
    p, commands = step(p, Resume(3.0))
    assert p.state == S.PATROLLING and goal(commands).seq == 3


def test_operator_pause_and_bridge_loss_both_must_clear() -> None:
    p, _ = started()
    p, _ = step(p, Pause(2.0))
    p, commands = step(p, Tick(9.0, 9.0))
    assert p.pause_reasons == frozenset({"operator", "bridge"}) and kinds(commands, RaiseAlert)
    p, commands = step(p, Pose(10.0, 10.0, 0.0, 0.0, 0.0))
    assert p.state == S.PAUSED and kinds(commands, ClearAlert)  # bridge back, still paused
    p, commands = step(p, Resume(11.0))
    assert p.state == S.PATROLLING and goal(commands).seq == 0


def test_new_plan_is_held_until_the_next_goal_boundary_then_starts_at_the_nearest() -> None:
    p, _ = started()
    p, commands = step(p, NewPlan(2.0, PLAN2))
    assert commands == () and p.pending_plan == PLAN2 and p.plan == PLAN
    p, commands = step(p, Pose(9.0, 9.0, 0.5, 0.5, 0.0))
    p, commands = reach(p, 10.0)
    (activate,) = kinds(commands, ActivatePlan)
    assert isinstance(activate, ActivatePlan) and activate.plan_id == "p2"
    assert p.plan == PLAN2 and p.pending_plan is None
    sent = goal(commands)
    assert (sent.plan_id, sent.seq) == ("p2", 1)  # (0.1, 0.1) is nearest to (0.5, 0.5)
    assert "plan_swapped" in events(commands)


def test_new_plan_while_paused_is_swapped_at_once() -> None:
    p, _ = started()
    p, _ = step(p, Pause(2.0))
    p, commands = step(p, NewPlan(3.0, PLAN2))
    assert p.plan == PLAN2 and kinds(commands, ActivatePlan) and not kinds(commands, SendGoal)


def test_stop_cancels_the_goal_and_is_terminal() -> None:
    p, _ = started()
    p, commands = step(p, Stop(5.0))
    assert p.state == S.STOPPED
    assert isinstance(commands[0], CancelGoal) and events(commands) == ["stopped"]
    for event in (Pose(6.0, 6.0, 0, 0, 0), Resume(6.0), NewPlan(6.0, PLAN2), Tick(99.0, 99.0)):
        p2, commands = step(p, event)
        assert p2.state == S.STOPPED and commands == ()


def test_waiting_for_bridge_alerts_once_after_lost_after_s() -> None:
    p, _ = step(Patrol(policy=POLICY), Start(0.0, 0.0, PLAN))
    p, commands = step(p, Tick(2.0, 2.0))
    assert commands == ()
    p, commands = step(p, Tick(4.0, 4.0))
    assert kinds(commands, RaiseAlert)
    p, commands = step(p, Tick(8.0, 8.0))
    assert commands == ()
    p, commands = step(p, Pose(9.0, 9.0, 0.0, 4.0, 0.0))
    assert kinds(commands, ClearAlert) and goal(commands).seq == 3


def test_loop_count_is_restored_from_persisted_state() -> None:
    p, _ = step(Patrol(policy=POLICY), Start(0.0, 0.0, PLAN, loop_count=41))
    assert p.loop_count == 41


def test_skipping_the_loops_first_waypoint_still_completes_the_loop() -> None:
    p, _ = started()  # at waypoint 1
    for now in (10.0, 20.0, 30.0):
        p, _ = reach(p, now)  # 1 starts the loop, then 2, 3
    p, _ = reach(p, 40.0)  # 0; next goal is 1, the loop's first waypoint
    assert p.index == 1 and p.loop_count == 0
    p, _ = step(p, GoalUpdate(41.0, p.goal_id, "failed"))
    p, commands = step(p, GoalUpdate(42.0, p.goal_id, "failed"))
    assert "loop_completed" in events(commands) and p.loop_count == 1


# every (state, event) pair that is NOT in the table changes nothing but bookkeeping
ALL_EVENTS = [
    Start(0.0, 0.0, PLAN),
    Pose(0.0, 0.0, 1.0, 1.0, 0.0),
    GoalUpdate(0.0, "x", "reached"),
    Tick(0.0, 0.0),
    BridgeLiveliness(0.0, True),
    Pause(0.0),
    Resume(0.0),
    NewPlan(0.0, PLAN2),
    Stop(0.0),
]


OUTSIDE = [
    pytest.param(state, event, id=f"{state.value}-{type(event).__name__}")
    for state in S
    for event in ALL_EVENTS
    if (state, type(event)) not in TRANSITIONS
]


@pytest.mark.parametrize(("state", "event"), OUTSIDE)
def test_pairs_outside_the_table_are_no_ops(state: PatrolState, event: object) -> None:
    p = Patrol(policy=POLICY, state=state, plan=PLAN)
    after, commands = step(p, event)  # type: ignore[arg-type]
    assert commands == ()
    assert after.state == state and after.plan == PLAN and after.goal_id == p.goal_id


def test_plan_ref_helpers() -> None:
    assert PLAN.nearest(3.0, 3.5) == 2
    assert PLAN.arrival_leg_s(0, in_order=True) == 10.0
    assert PlanRef("x", ((0, 0, 0),), (), 12.0).arrival_leg_s(0, in_order=True) == 12.0
    with pytest.raises(ValueError):
        PlanRef("x", ())
    assert Policy().goal_timeout_s(10.0) == pytest.approx(40.0)
    assert math.isinf(Patrol().goal_deadline_s)


# --- at-least-once delivery: re-sends of the same goal id ---------------------------------
def started_resending() -> tuple[Patrol, SendGoal]:
    p, _ = step(Patrol(policy=RESEND_POLICY), Start(0.0, 0.0, PLAN, session="t"))
    p, commands = step(p, Pose(1.0, 1.0, 3.9, 0.2, 0.0))
    return p, goal(commands)


def test_an_unanswered_goal_is_resent_with_the_same_id_bounded_and_counted() -> None:
    p, first = started_resending()
    # 2 s of bridge time but only 0.1 s of wall time: a fast sim, not a lost goal
    p, commands = step(p, Tick(3.5, 1.1))
    assert commands == ()
    p, commands = step(p, Tick(3.5, 1.6))
    again = goal(commands)
    assert again.goal_id == first.goal_id and again.seq == first.seq and again.resend == 1
    assert events(commands) == ["goal_resent"]
    assert p.goals_resent == 1 and p.goals_sent == 1 and p.goal_deadline_s == 1.0 + 25.0
    p, commands = step(p, Tick(4.0, 2.0))
    assert commands == ()  # the ack timeout runs again from the re-send
    p, commands = step(p, Tick(6.0, 2.5))
    assert goal(commands).resend == 2
    p, commands = step(p, Tick(9.0, 9.0))
    assert commands == ()  # max_resends reached: the goal timeout takes over
    p, commands = step(p, Tick(26.0, 26.0))
    assert "goal_timeout" in events(commands) and goal(commands).goal_id != first.goal_id


def test_any_status_of_the_goal_stops_the_resends() -> None:
    p, first = started_resending()
    p, _ = step(p, GoalUpdate(1.2, "someone-else", "accepted"))
    p, _ = step(p, GoalUpdate(1.2, first.goal_id, "active"))
    p, commands = step(p, Tick(10.0, 10.0))
    assert commands == ()


def test_standing_at_the_goal_without_a_final_status_probes_with_a_resend() -> None:
    p, first = started_resending()
    p = replace(p, policy=replace(p.policy, arrival_from_pose=False))
    p, _ = step(p, GoalUpdate(1.2, first.goal_id, "active"))
    p, _ = step(p, Pose(8.0, 8.0, first.x_m + 0.05, first.y_m, first.yaw_rad))
    p, commands = step(p, Tick(9.0, 9.0))
    assert commands == ()  # at the goal for 1 s only
    p, _ = step(p, Pose(10.0, 10.0, first.x_m + 0.05, first.y_m, first.yaw_rad))
    p, commands = step(p, Tick(10.5, 10.5))
    again = goal(commands)
    assert again.goal_id == first.goal_id and again.resend == 1
    # the bridge answers the re-send with the final status: the patrol goes on
    p, commands = step(p, GoalUpdate(10.6, first.goal_id, "reached"))
    assert goal(commands).seq == 2 and "goal_reached" in events(commands)


def test_geodesic_nearest_is_used_when_given_and_falls_back_to_euclidean() -> None:
    plan = replace(PLAN, nearest_fn=lambda _x, _y: 3)
    assert plan.nearest(3.9, 0.2) == 3 and plan.nearest_euclidean(3.9, 0.2) == 1
    assert replace(PLAN, nearest_fn=lambda _x, _y: None).nearest(3.9, 0.2) == 1
    assert replace(PLAN, nearest_fn=lambda _x, _y: 99).nearest(3.9, 0.2) == 1
    assert plan == PLAN  # the function is not part of the plan's identity
    p, _ = step(Patrol(policy=POLICY), Start(0.0, 0.0, plan, session="t"))
    p, commands = step(p, Pose(1.0, 1.0, 3.9, 0.2, 0.0))
    assert goal(commands).seq == 3


# --- arrival from the pose stream ---------------------------------------------------------
def test_a_pose_within_the_goal_tolerances_counts_as_reached_and_the_late_status_is_stale() -> None:
    p, first = started_resending()
    x_m, y_m, yaw_rad = first.x_m, first.y_m, first.yaw_rad
    # within 2x but not 1x the tolerance: not there yet
    p, commands = step(p, Pose(5.0, 5.0, x_m + 0.15, y_m, yaw_rad))
    assert commands == ()
    p, commands = step(p, Pose(5.1, 5.1, x_m, y_m, yaw_rad + 0.15))
    assert commands == ()
    p, commands = step(p, Pose(5.2, 5.2, x_m + 0.08, y_m - 0.05, yaw_rad - 0.09))
    reached = [c for c in commands if isinstance(c, Emit) and c.kind == "goal_reached"]
    assert len(reached) == 1 and reached[0].data["by"] == "pose"
    assert goal(commands).seq == 2 and goal(commands).goal_id != first.goal_id
    assert p.goals_reached == 1 and p.goals_reached_by_pose == 1
    # the bridge's status of the goal arrives afterwards: stale, nothing happens
    p, commands = step(p, GoalUpdate(5.3, first.goal_id, "reached"))
    assert commands == () and p.goals_reached == 1


def test_arrival_from_pose_off_waits_for_the_status() -> None:
    p, first = started_resending()
    p = replace(p, policy=replace(p.policy, arrival_from_pose=False))
    p, commands = step(p, Pose(5.0, 5.0, first.x_m, first.y_m, first.yaw_rad))
    assert commands == ()
    p, commands = step(p, GoalUpdate(5.3, first.goal_id, "reached"))
    assert "goal_reached" in events(commands) and p.goals_reached_by_pose == 0
    reached = [c for c in commands if isinstance(c, Emit) and c.kind == "goal_reached"]
    assert reached[0].data["by"] == "status"


def test_a_pose_at_the_goal_while_paused_does_not_count() -> None:
    p, first = started_resending()
    p, _ = step(p, Pause(2.0))
    p, commands = step(p, Pose(5.0, 5.0, first.x_m, first.y_m, first.yaw_rad))
    assert commands == () and p.goals_reached == 0
