"""sim.kinematics: exact profile times, limits respected, follower matches the prediction."""

from __future__ import annotations

import math

import pytest

from fare_patrol.sim.kinematics import (
    Limits,
    PathFollower,
    RobotState,
    drive_to_completion,
    plan_phases,
    predicted_time_s,
    step_unicycle,
    trapezoid_time_s,
)

LIMITS = Limits(
    max_speed_mps=0.5, max_turn_rate_radps=1.0, max_accel_mps2=0.5, max_ang_accel_radps2=2.0
)


def test_trapezoid_exact_values() -> None:
    # 5 m at 0.5 m/s, 0.5 m/s^2: 1 s up (0.25 m), 9 s cruise (4.5 m), 1 s down
    assert trapezoid_time_s(5.0, 0.5, 0.5) == pytest.approx(11.0)
    # pi rad at 1 rad/s, 2 rad/s^2: 0.5 s up and down (0.5 rad), (pi - 0.5) s cruise
    assert trapezoid_time_s(math.pi, 1.0, 2.0) == pytest.approx(math.pi + 0.5)
    # too short to reach the limit: triangular profile 2 sqrt(d / a)
    assert trapezoid_time_s(0.2, 0.5, 0.5) == pytest.approx(2.0 * math.sqrt(0.4))
    assert trapezoid_time_s(-0.2, 0.5, 0.5) == trapezoid_time_s(0.2, 0.5, 0.5)
    assert trapezoid_time_s(0.0, 0.5, 0.5) == 0.0


def test_step_respects_acceleration_and_speed_limits() -> None:
    state = RobotState(0.0, 0.0, 0.0)
    state = step_unicycle(state, 10.0, 10.0, 0.1, LIMITS)
    assert state.v_mps == pytest.approx(0.05)  # 0.5 m/s^2 * 0.1 s
    assert state.w_radps == pytest.approx(0.2)
    for _ in range(100):
        state = step_unicycle(state, 10.0, -10.0, 0.1, LIMITS)
    assert state.v_mps == pytest.approx(0.5) and state.w_radps == pytest.approx(-1.0)


def test_step_integrates_the_arc_exactly() -> None:
    # v = 1, w = 1 for pi/2 s from rest-free state: a quarter circle of radius 1
    fast = Limits(
        max_speed_mps=1.0, max_turn_rate_radps=1.0, max_accel_mps2=100.0, max_ang_accel_radps2=100.0
    )
    state = step_unicycle(RobotState(0.0, 0.0, 0.0, 1.0, 1.0), 1.0, 1.0, math.pi / 2, fast)
    assert (state.x_m, state.y_m, state.yaw_rad) == pytest.approx((1.0, 1.0, math.pi / 2))


def test_rotate_pi_in_place() -> None:
    follower = PathFollower([(0.0, 0.0)], 0.0, math.pi - 1e-6, LIMITS)
    final, elapsed = drive_to_completion(RobotState(0.0, 0.0, 0.0), follower, 0.005)
    assert predicted_time_s([(0.0, 0.0)], 0.0, math.pi - 1e-6, LIMITS) == pytest.approx(
        math.pi + 0.5, abs=0.06
    )
    assert elapsed == pytest.approx(math.pi + 0.5, rel=0.03)
    assert abs(math.remainder(final.yaw_rad - math.pi, 2 * math.pi)) < 0.01
    assert (final.x_m, final.y_m) == (0.0, 0.0)


def test_drive_straight_five_metres() -> None:
    path = [(0.0, 0.0), (5.0, 0.0)]
    follower = PathFollower(path, 0.0, 0.0, LIMITS)
    final, elapsed = drive_to_completion(RobotState(0.0, 0.0, 0.0), follower, 0.01)
    assert predicted_time_s(path, 0.0, 0.0, LIMITS) == pytest.approx(11.0, abs=0.02)
    assert elapsed == pytest.approx(11.0, rel=0.01)
    assert final.x_m == pytest.approx(5.0, abs=0.01) and final.y_m == pytest.approx(0.0, abs=1e-6)


def test_turns_in_place_when_heading_error_is_large() -> None:
    path = [(0.0, 0.0), (0.0, 3.0)]  # start facing +x, goal straight "up"
    phases = plan_phases(path, 0.0, math.pi, LIMITS)
    assert [p.kind for p in phases] == ["turn", "drive", "turn"]
    follower = PathFollower(path, 0.0, math.pi, LIMITS)
    state = RobotState(0.0, 0.0, 0.0)
    max_offset = 0.0
    for _ in range(100_000):
        v, w = follower.command(state, 0.01)
        if follower.done:
            break
        if abs(w) > 0 and follower.phase is not None and follower.phase.kind == "turn":
            assert v == 0.0
        state = step_unicycle(state, v, w, 0.01, LIMITS)
        max_offset = max(max_offset, abs(state.x_m))
    assert max_offset < 0.01  # it did not arc away from the path
    assert state.y_m == pytest.approx(3.0, abs=0.01)


@pytest.mark.parametrize(
    ("path", "start_yaw", "goal_yaw"),
    [
        ([(0.0, 0.0), (2.0, 0.0), (2.0, 2.0)], 0.0, math.pi / 2),
        ([(0.0, 0.0), (3.0, 3.0)], 0.0, 0.0),
        ([(0.0, 0.0), (1.0, 0.2), (2.0, 0.0), (3.0, 0.3), (4.0, 0.0)], 0.0, 0.0),
        ([(0.0, 0.0), (4.0, 0.0), (4.0, -3.0), (0.0, -3.0)], 0.3, -math.pi / 2),
    ],
)
def test_follower_time_within_ten_percent_of_prediction(
    path: list[tuple[float, float]], start_yaw: float, goal_yaw: float
) -> None:
    follower = PathFollower(path, start_yaw, goal_yaw, LIMITS)
    final, elapsed = drive_to_completion(RobotState(*path[0], start_yaw), follower, 0.02)
    predicted = predicted_time_s(path, start_yaw, goal_yaw, LIMITS)
    assert elapsed == pytest.approx(predicted, rel=0.10)
    assert math.hypot(final.x_m - path[-1][0], final.y_m - path[-1][1]) < 0.02
    assert abs(math.remainder(final.yaw_rad - goal_yaw, 2 * math.pi)) < 0.01


def test_limits_are_validated() -> None:
    with pytest.raises(ValueError, match="max_speed_mps"):
        Limits(max_speed_mps=0.0)
    with pytest.raises(ValueError, match="lookahead_m"):
        Limits(lookahead_m=math.nan)
