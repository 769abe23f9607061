"""daemon.protocol: round trips, keys, and a Decoder that never raises and counts every reason."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fare_patrol.daemon.protocol import (
    MAX_MESSAGE_BYTES,
    Alert,
    Cancel,
    Clock,
    Decoder,
    Goal,
    GoalStatus,
    Keys,
    PatrolEvent,
    PatrolStatus,
    PlanMessage,
    PlanWaypoint,
    RevisitReport,
    RobotPose,
)

GOAL = Goal(goal_id="g1", seq=3, plan_id="p1", x_m=1.5, y_m=-2.0, yaw_rad=0.5)

SAMPLES = [
    GOAL,
    Cancel(goal_id="g1", reason="operator"),
    Cancel(),
    GoalStatus(goal_id="g1", state="failed", reason="unreachable", stamp_s=3.5),
    RobotPose(stamp_s=1.25, x_m=1.0, y_m=2.0, yaw_rad=-3.1, v_mps=0.3, w_radps=-0.2),
    Clock(sim_time_s=12.5, time_scale=50.0),
    PatrolStatus(robot_id="r1", stamp_s=2.0, state="PATROLLING", active_alerts=["a"]),
    PlanMessage(
        robot_id="r1",
        plan_id="p1",
        map_sha256="ab",
        stamp_s=0.0,
        waypoints=[PlanWaypoint(x_m=1.0, y_m=2.0, yaw_rad=0.0)],
        path_m=[(1.0, 2.0), (3.0, 4.0)],
    ),
    RevisitReport(
        robot_id="r1",
        plan_id="p1",
        stamp_s=5.0,
        planned_revisit_s=60.0,
        deadline_s=90.0,
        waypoint_idleness_s=[1.0, 2.0],
        current_idleness_s=1.5,
        average_idleness_s=1.0,
        worst_idleness_s=2.0,
    ),
    Alert(robot_id="r1", alert_id="x", kind="bridge_lost", active=True, stamp_s=1.0, message="m"),
    PatrolEvent(robot_id="r1", stamp_s=1.0, kind="goal_sent", data={"seq": 1}),
]


@pytest.mark.parametrize("message", SAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip(message: object) -> None:
    decoder = Decoder(type(message))  # type: ignore[arg-type]
    decoded = decoder.decode(message.to_bytes())  # type: ignore[attr-defined]
    assert decoded == message
    assert decoder.accepted == 1 and decoder.rejected_total == 0
    assert json.loads(message.to_bytes())["version"] == 1  # type: ignore[attr-defined]


def test_keys() -> None:
    keys = Keys("r1")
    assert keys.goal == "fare/r1/bridge/goal"
    assert keys.cancel == "fare/r1/bridge/cancel"
    assert keys.status == "fare/r1/bridge/status"
    assert keys.pose == "fare/r1/bridge/pose"
    assert keys.clock == "fare/r1/bridge/clock"
    assert keys.alive_bridge == "fare/r1/alive/bridge"
    assert keys.alive_daemon == "fare/r1/alive/daemon"
    assert Keys("*").pose == "fare/*/bridge/pose"
    assert Keys.robot_of("fare/r7/bridge/pose") == "r7"
    assert Keys.robot_of("other/r7/x") is None
    for bad in ["", "a/b", "a b", "x" * 65, "**"]:
        with pytest.raises(ValueError, match="robot_id"):
            Keys(bad)


def goal_dict(**changes: object) -> dict[str, object]:
    data: dict[str, object] = json.loads(GOAL.to_bytes())
    data.update(changes)
    return data


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"\xff\xfe\x00garbage", "not_json"),
        (b"{not json", "not_json"),
        (b"", "not_json"),
        (b"[1, 2, 3]", "invalid"),
        (b"null", "invalid"),
        (json.dumps(goal_dict(version=2)).encode(), "wrong_version"),
        (json.dumps(goal_dict(version="1")).encode(), "wrong_version"),
        (json.dumps({k: v for k, v in goal_dict().items() if k != "x_m"}).encode(), "invalid"),
        (json.dumps(goal_dict(extra_field=1)).encode(), "invalid"),
        (json.dumps(goal_dict(x_m="far")).encode(), "invalid"),
        (json.dumps(goal_dict(seq=-1)).encode(), "invalid"),
        (json.dumps(goal_dict(goal_id="")).encode(), "invalid"),
        (
            b'{"version": 1, "goal_id": "g", "seq": 0, "plan_id": "p", "x_m": NaN, '
            b'"y_m": 0, "yaw_rad": 0}',
            "invalid",
        ),
        (
            b'{"version": 1, "goal_id": "g", "seq": 0, "plan_id": "p", "x_m": Infinity, '
            b'"y_m": 0, "yaw_rad": 0}',
            "invalid",
        ),
        (
            b'{"version": 1, "goal_id": "g", "seq": 0, "plan_id": "p", "x_m": 1e999, '
            b'"y_m": 0, "yaw_rad": 0}',
            "invalid",
        ),
        (b" " * (MAX_MESSAGE_BYTES + 1), "oversized"),
    ],
)
def test_every_rejection_reason_is_counted(payload: bytes, reason: str) -> None:
    decoder = Decoder(Goal)
    assert decoder.decode(payload) is None
    assert decoder.rejected == {reason: 1}
    assert decoder.accepted == 0
    assert decoder.last_error.startswith(f"Goal: {reason}: ")
    assert "\n" not in decoder.last_error and len(decoder.last_error) <= 300


def test_decoder_takes_str_memoryview_and_odd_objects() -> None:
    decoder = Decoder(Goal)
    raw = GOAL.to_bytes()
    assert decoder.decode(raw.decode()) == GOAL
    assert decoder.decode(memoryview(raw)) == GOAL
    assert decoder.decode(bytearray(raw)) == GOAL
    assert decoder.decode(12345) is None  # type: ignore[arg-type]
    assert decoder.decode(None) is None  # type: ignore[arg-type]
    assert decoder.accepted == 3 and decoder.rejected_total == 2
    stats = decoder.stats()
    assert stats["accepted"] == 3 and sum(stats["rejected"].values()) == 2


def test_huge_payloads_are_rejected_cheaply() -> None:
    decoder = Decoder(Goal)
    huge = json.dumps(goal_dict(plan_id="p" * (MAX_MESSAGE_BYTES * 4))).encode()
    assert decoder.decode(huge) is None
    assert decoder.rejected == {"oversized": 1}
    big_but_allowed = Decoder(Goal, max_bytes=len(huge) + 1)
    assert big_but_allowed.decode(huge) is None  # plan_id is longer than 128
    assert big_but_allowed.rejected == {"invalid": 1}


def test_messages_are_frozen_and_refuse_nan() -> None:
    with pytest.raises(ValueError):
        RobotPose(stamp_s=0.0, x_m=math.nan, y_m=0.0, yaw_rad=0.0)
    with pytest.raises(ValueError):
        GoalStatus(goal_id="g", state="lost")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        GOAL.x_m = 2.0  # type: ignore[misc]


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=512))
def test_random_bytes_never_raise(payload: bytes) -> None:
    for model in (Goal, Cancel, GoalStatus, RobotPose, Clock):
        decoder = Decoder(model)  # type: ignore[type-var]
        result = decoder.decode(payload)
        assert result is None or isinstance(result, model)
        assert decoder.accepted + decoder.rejected_total == 1


@settings(max_examples=100, deadline=None)
@given(
    st.dictionaries(
        st.sampled_from(["version", "goal_id", "seq", "plan_id", "x_m", "y_m", "yaw_rad", "zz"]),
        st.one_of(st.none(), st.integers(), st.floats(), st.text(max_size=8), st.booleans()),
    )
)
def test_random_json_objects_never_raise(data: dict[str, object]) -> None:
    decoder = Decoder(Goal)
    decoder.decode(json.dumps(data).encode())
    assert decoder.accepted + decoder.rejected_total == 1


@pytest.mark.parametrize(
    ("model", "payload"),
    [
        (RobotPose, b'{"version": 1, "stamp_s": 1e11, "x_m": 1, "y_m": 1, "yaw_rad": 0}'),
        (GoalStatus, b'{"version": 1, "goal_id": "g", "state": "failed", "stamp_s": 1e11}'),
        (Clock, b'{"version": 1, "sim_time_s": 1e11, "time_scale": 1}'),
        (Clock, b'{"version": 1, "sim_time_s": 10, "time_scale": 1e6}'),
    ],
)
def test_stamps_and_rates_beyond_their_bounds_are_refused_on_the_wire(
    model: type, payload: bytes
) -> None:
    """Issue 12's first probe: one pose stamped 1e11 s overflowed the MCAP record's uint64
    nanoseconds half-way through a write and corrupted the log for good. Stamps are bounded
    by ``MAX_STAMP_S`` (1e9 s, 31 years) and rates by the model: such a message is one counted
    rejection, never a value inside the daemon."""
    decoder = Decoder(model)
    assert decoder.decode(payload) is None
    assert decoder.rejected == {"invalid": 1}
    assert decoder.decode(payload.replace(b"1e11", b"5").replace(b"1e6", b"2")) is not None
