"""daemon.bridges.nav2_goals: daemon goal ids <-> Nav2 UUIDs and the outcome table."""

from __future__ import annotations

import itertools

import pytest

from fare_patrol.daemon.bridges.nav2_goals import GoalBook, error_name, result_outcome
from fare_patrol.daemon.protocol import Goal
from fare_patrol.daemon.protocol.ros2 import (
    GoalResult,
    GoalStatusCode,
    GoalStatusEntry,
    Nav2ErrorCode,
    Stamp,
)

S = GoalStatusCode


def goal(goal_id: str = "s-1") -> Goal:
    return Goal(goal_id=goal_id, seq=0, plan_id="p", x_m=1.0, y_m=2.0, yaw_rad=0.0)


def counting_ids() -> GoalBook:
    counter = itertools.count(1)
    return GoalBook(capacity=8, new_id=lambda: next(counter).to_bytes(16, "big"))


@pytest.mark.parametrize(
    ("result", "preempted_by", "expected"),
    [
        (GoalResult(S.SUCCEEDED, 0, ""), None, ("reached", "nav2: succeeded")),
        (GoalResult(S.CANCELED, 0, ""), None, ("canceled", "nav2: canceled")),
        (
            GoalResult(S.ABORTED, 9003, "controller timed out"),
            None,
            ("failed", "nav2: aborted, TIMEOUT (9003): controller timed out"),
        ),
        (
            GoalResult(S.ABORTED, 104, ""),
            None,
            ("failed", "nav2: aborted, error 104"),
        ),
        (
            GoalResult(S.ABORTED),
            None,
            ("failed", "nav2: aborted (a Humble result carries no error code)"),
        ),
        (
            GoalResult(S.ABORTED, 0, ""),
            "abc",
            ("canceled", "nav2: preempted by goal abc of another client"),
        ),
        (GoalResult(S.EXECUTING, 0, ""), None, None),
    ],
)
def test_results_map_onto_the_daemon_goal_lifecycle(
    result: GoalResult, preempted_by: str | None, expected: tuple[str, str] | None
) -> None:
    assert result_outcome(result, preempted_by) == expected


def test_error_names() -> None:
    assert error_name(int(Nav2ErrorCode.TF_ERROR)) == "TF_ERROR (9002)"
    assert error_name(7) == "error 7"


def test_every_send_is_a_fresh_uuid_and_only_the_latest_speaks() -> None:
    book = GoalBook()
    first = book.start(goal(), "run.1")
    resend = book.start(goal(), "run.1")  # the daemon's re-send: same goal id
    assert first.uuid != resend.uuid
    assert not book.is_latest(first) and book.is_latest(resend)
    for attempt in (first, resend):
        book.accepted(attempt.uuid, Stamp(5, 0))
    # Nav2 aborts the preempted attempt: recorded, not reported, not a failure
    old = book.on_result(first.uuid, GoalResult(S.ABORTED, 0, ""))
    assert old is not None and not old.report and old.state == "canceled"
    assert old.reason.startswith("nav2: preempted by our newer try")
    new = book.on_result(resend.uuid, GoalResult(S.SUCCEEDED, 0, ""))
    assert new is not None and new.report and new.state == "reached"
    assert book.on_result(resend.uuid, GoalResult(S.SUCCEEDED, 0, "")) is None  # once


def test_another_clients_goal_accepted_after_ours_is_a_preemption() -> None:
    book = counting_ids()
    ours = book.start(goal(), "run.1")
    book.accepted(ours.uuid, Stamp(10, 0))
    stranger = b"\xff" * 16
    book.on_status_array(
        [
            GoalStatusEntry(b"\xee" * 16, Stamp(3, 0), S.SUCCEEDED),  # long before ours
            GoalStatusEntry(ours.uuid, Stamp(10, 0), S.EXECUTING),
            GoalStatusEntry(stranger, Stamp(12, 0), S.EXECUTING),
        ]
    )
    outcome = book.on_result(ours.uuid, GoalResult(S.ABORTED, 0, ""))
    assert outcome is not None and outcome.report
    assert outcome.state == "canceled" and "ffffffff" in outcome.reason


def test_status_array_reports_active_once_and_adopts_lost_replies() -> None:
    book = counting_ids()
    sent = book.start(goal(), "run.1")  # its SendGoal reply never came
    entry = GoalStatusEntry(sent.uuid, Stamp(1, 0), S.EXECUTING)
    news = book.on_status_array([entry])
    assert news.adopted == [sent] and news.activated == [sent]
    again = book.on_status_array([entry])
    assert again.adopted == [] and again.activated == []
    assert book.claim_waiter(sent.uuid) and not book.claim_waiter(sent.uuid)


def test_an_expired_result_falls_back_to_the_status_array_or_fails() -> None:
    book = counting_ids()
    known = book.start(goal("s-1"), "run.1")
    book.accepted(known.uuid, Stamp(1, 0))
    book.on_status_array([GoalStatusEntry(known.uuid, Stamp(1, 0), S.SUCCEEDED)])
    outcome = book.on_result(known.uuid, GoalResult(S.UNKNOWN))
    assert outcome is not None and outcome.state == "reached" and "expired" in outcome.reason
    lost = book.start(goal("s-2"), "run.1")
    book.accepted(lost.uuid, Stamp(2, 0))
    outcome = book.on_result(lost.uuid, GoalResult(S.UNKNOWN))
    assert outcome is not None and outcome.state == "failed"
    assert "does not know goal" in outcome.reason


def test_unreadable_results_are_decided_by_the_status_array() -> None:
    book = counting_ids()
    attempt = book.start(goal(), "run.1")
    book.accepted(attempt.uuid, Stamp(1, 0))
    assert book.unreadable(attempt.uuid) is None  # not ended yet
    news = book.on_status_array([GoalStatusEntry(attempt.uuid, Stamp(1, 0), S.ABORTED)])
    assert [(o.state, o.report) for o in news.outcomes] == [("failed", True)]


def test_a_new_server_run_ends_the_goals_of_the_old_one() -> None:
    book = counting_ids()
    early = book.start(goal("s-0"), "")  # sent before the server's presence was heard
    book.accepted(early.uuid, Stamp(1, 0))
    assert book.run_changed("zid.1") == [] and early.run == "zid.1"
    book.end_quietly(early.uuid)
    attempt = book.start(goal(), "zid.1")
    book.accepted(attempt.uuid, Stamp(1, 0))
    assert book.run_changed("zid.1") == []
    (outcome,) = book.run_changed("other.2")
    assert outcome.state == "failed" and "restarted" in outcome.reason
    assert book.live(None) == []


def test_probes_never_speak_for_a_goal_and_live_lists_accepted_attempts() -> None:
    book = counting_ids()
    real = book.start(goal(), "r")
    probe = book.start(goal(), "r", probe=True)
    book.accepted(real.uuid, Stamp())
    book.accepted(probe.uuid, Stamp())
    assert book.is_latest(real) and not book.is_latest(probe)
    assert {a.uuid for a in book.live("s-1")} == {real.uuid, probe.uuid}
    book.mark_canceling(probe.uuid)
    assert book.live(None) == [real]


def test_the_book_is_bounded() -> None:
    book = counting_ids()
    for index in range(50):
        attempt = book.start(goal(f"s-{index}"), "r")
        book.end_quietly(attempt.uuid)
        book.on_status_array([GoalStatusEntry(bytes([index]) * 16, Stamp(index, 0), S.ABORTED)])
    assert len(book) <= 8


def test_a_goal_preempted_by_our_next_goal_is_canceled_not_failed() -> None:
    book = counting_ids()
    current = book.start(goal("s-1"), "r")
    book.accepted(current.uuid, Stamp(1, 0))
    following = book.start(goal("s-2"), "r")  # the daemon moved on (arrival from the pose)
    book.accepted(following.uuid, Stamp(2, 0))
    outcome = book.on_result(current.uuid, GoalResult(S.ABORTED, 0, ""))
    assert outcome is not None and outcome.state == "canceled"
    assert outcome.reason == "nav2: preempted by our newer goal s-2"
    refused = book.start(goal("s-3"), "r")  # never accepted: preempts nothing
    book.end_quietly(refused.uuid)
    outcome = book.on_result(following.uuid, GoalResult(S.ABORTED, 9000, "stuck"))
    assert outcome is not None and outcome.state == "failed"
