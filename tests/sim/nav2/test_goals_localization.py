"""The fake Nav2's pure parts: the goal table (results, waiters, expiry) and localization
(odometry drift whose composition with map->odom is exact; AMCL's update thresholds)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fare_patrol.daemon.protocol.ros2 import GoalResult, GoalStatusCode, Pose3, Stamp
from fare_patrol.sim.nav2.goals import GoalTable
from fare_patrol.sim.nav2.localization import AmclGate, Odometry, remaining_path_m

A, B = b"a" * 16, b"b" * 16


def test_results_wait_until_the_goal_ends_and_expire() -> None:
    table = GoalTable(result_timeout_s=10.0)
    table.add(A, Stamp(1, 0))
    got: list[GoalResult] = []
    assert table.wait_result(A, got.append) is None
    assert table.wait_result(B, got.append) == GoalResult(GoalStatusCode.UNKNOWN)
    assert table.set_status(A, GoalStatusCode.EXECUTING)
    assert not table.set_status(A, GoalStatusCode.EXECUTING)  # no change
    done = GoalResult(GoalStatusCode.SUCCEEDED, 0, "")
    answers = table.finish(A, done, now_s=5.0)
    for waiter, result in answers:
        waiter(result)
    assert got == [done]
    assert table.finish(A, GoalResult(GoalStatusCode.ABORTED), 6.0) == []  # ends once
    assert table.wait_result(A, got.append) == done
    assert table.expire(14.9) == [] and A in table
    assert table.expire(15.0) == [A] and A not in table
    assert table.wait_result(A, got.append) == GoalResult(GoalStatusCode.UNKNOWN)


def test_status_entries_keep_acceptance_order() -> None:
    table = GoalTable(900.0)
    table.add(B, Stamp(1, 0))
    table.add(A, Stamp(2, 0))
    assert [e.goal_id for e in table.status_entries()] == [B, A]
    with pytest.raises(ValueError, match="result_timeout_s"):
        GoalTable(0.0)


@given(
    st.lists(
        st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-math.pi, math.pi)),
        min_size=1,
        max_size=30,
    )
)
def test_odometry_composition_gives_the_map_pose(path: list[tuple[float, float, float]]) -> None:
    odometry = Odometry(drift_m_per_m=0.05, drift_rad_per_m=0.03)
    for x, y, yaw in path:
        odometry.update(x, y, yaw)
    x, y, yaw = path[-1]
    truth = Pose3.planar(x, y, yaw)
    composed = odometry.map_to_odom.compose(odometry.odom_to_base(truth))
    assert composed.x_m == pytest.approx(x, abs=1e-9)
    assert composed.y_m == pytest.approx(y, abs=1e-9)
    assert math.cos(composed.yaw_rad - yaw) == pytest.approx(1.0, abs=1e-9)


def test_drift_makes_odom_differ_from_map() -> None:
    odometry = Odometry(drift_m_per_m=0.05, drift_rad_per_m=0.02)
    for step in range(101):
        odometry.update(step * 0.1, 0.0, 0.0)  # 10 m straight
    assert odometry.travelled_m == pytest.approx(10.0)
    odom = odometry.odom_to_base(Pose3.planar(10.0, 0.0, 0.0))
    assert math.hypot(odom.x_m - 10.0, odom.y_m) > 0.3
    assert abs(odometry.map_to_odom.yaw_rad) == pytest.approx(0.2, abs=1e-6)


def test_amcl_updates_only_on_motion_thresholds_or_when_asked() -> None:
    gate = AmclGate(update_min_d_m=0.25, update_min_a_rad=0.2)
    assert gate.due(0.0, 0.0, 0.0)  # the first estimate
    assert not gate.due(0.2, 0.0, 0.0)
    assert gate.due(0.26, 0.0, 0.0)
    assert not gate.due(0.26, 0.0, 0.19)
    assert gate.due(0.26, 0.0, 0.21)
    assert gate.due(0.26, 0.0, 0.21, forced=True)
    assert gate.updates == 4


def test_remaining_path_is_measured_along_the_path() -> None:
    path = [(0.0, 0.0), (2.0, 0.0), (2.0, 3.0)]
    assert remaining_path_m(0.0, 0.0, path) == pytest.approx(5.0)
    assert remaining_path_m(1.0, 0.1, path) == pytest.approx(4.0)  # 1 m to the corner + 3 m
    assert remaining_path_m(2.0, 3.0, path) == pytest.approx(0.0)
    assert remaining_path_m(1.0, 1.0, [(4.0, 5.0)]) == pytest.approx(5.0)
