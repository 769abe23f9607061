"""The fake Nav2 in manual mode on the in-memory bus: deterministic checks of feedback rate,
AMCL sparsity, /tf composition, /clock, cancel semantics, preemption rules and Humble."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import pytest

from fare_patrol.daemon.bus.base import Sample
from fare_patrol.daemon.bus.memory import InMemoryBus, InMemoryHub
from fare_patrol.daemon.protocol.ros2 import (
    CancelCode,
    Distro,
    Flavour,
    GoalInfo,
    GoalRequest,
    GoalResult,
    GoalStatusCode,
    Pose3,
    PoseStamped,
    Stamp,
    TransformStamped,
    codec,
    new_goal_id,
)
from fare_patrol.planner.grid import Pose
from fare_patrol.sim.nav2 import FakeNav2, Nav2SimConfig
from tests.helpers.maps import room_grid


def goal(x_m: float, y_m: float, behavior_tree: str = "") -> GoalRequest:
    return GoalRequest(new_goal_id(), PoseStamped(Pose3.planar(x_m, y_m, 0.0)), behavior_tree)


@pytest.fixture
def world() -> Iterator[tuple[FakeNav2, dict[str, list[Sample]]]]:
    hub = InMemoryHub()
    server, client = InMemoryBus(hub), InMemoryBus(hub)
    config = Nav2SimConfig(
        flavour=Flavour.ROS2DDS, manual=True, start=Pose(1.0, 1.0, 0.0), robot_radius_m=0.1,
        feedback_rate_hz=100.0, dt_s=0.01, odom_drift_m_per_m=0.05, odom_drift_rad_per_m=0.05,
    )  # fmt: skip
    fake = FakeNav2(server, room_grid(), config)
    got: dict[str, list[Sample]] = {name: [] for name in ("feedback", "amcl", "tf", "clock")}
    keys = {
        "feedback": fake.wire.feedback.key,
        "amcl": "amcl_pose",
        "tf": "tf",
        "clock": "clock",
    }
    for name, key in keys.items():
        client.subscribe_samples(key, got[name].append)
    fake.start()
    yield fake, got
    fake.stop()


def test_feedback_at_100_hz_and_sparse_amcl(world: tuple[FakeNav2, Any]) -> None:
    fake, got = world
    request = goal(4.8, 1.0)
    assert fake.on_send_goal(request).accepted
    got["amcl"].clear()
    got["clock"].clear()
    fake.advance(2.0)
    assert len(got["feedback"]) == 200  # 100 Hz of sim time, every 10 ms step is on the grid
    travelled = fake.odometry.travelled_m
    assert travelled > 0.5
    # AMCL publishes per 0.25 m of motion (at most one update per 50 ms tf tick), not at 20 Hz
    assert 1 <= len(got["amcl"]) <= travelled / 0.25 + 2
    assert len(got["clock"]) == 20  # 10 Hz


def test_tf_composes_to_the_true_pose_and_odom_alone_does_not(world: tuple[FakeNav2, Any]) -> None:
    fake, got = world
    fake.on_send_goal(goal(4.8, 3.0))
    fake.advance(8.0)
    transforms: dict[tuple[str, str], TransformStamped] = {}
    for sample in got["tf"]:
        for item in codec.decode_tf(Distro.JAZZY, sample.payload):
            transforms[(item.parent_frame, item.child_frame)] = item
    map_odom = transforms[("map", "odom")].transform
    odom_base = transforms[("odom", "base_link")].transform
    state = fake.state
    composed = map_odom.compose(odom_base)
    assert math.hypot(composed.x_m - state.x_m, composed.y_m - state.y_m) < 0.02  # one tf tick
    assert math.hypot(odom_base.x_m - state.x_m, odom_base.y_m - state.y_m) > 0.05


def test_cancel_all_and_by_stamp(world: tuple[FakeNav2, Any]) -> None:
    fake, _ = world
    first = goal(4.8, 1.0)
    fake.on_send_goal(first)
    assert fake.on_cancel(GoalInfo(bytes(16), Stamp())).return_code == CancelCode.NONE
    fake.advance(0.05)
    assert fake.status_of(first.goal_id) == GoalStatusCode.CANCELED
    assert fake.on_cancel(GoalInfo(bytes(16), Stamp())).return_code == CancelCode.REJECTED
    second = goal(4.8, 1.0)
    fake.advance(1.0)
    fake.on_send_goal(second)
    stamp = Stamp.from_s(fake.time_s)
    reply = fake.on_cancel(GoalInfo(bytes(16), stamp))
    assert [info.goal_id for info in reply.goals_canceling] == [second.goal_id]


def test_preemption_with_another_behavior_tree_aborts_the_newcomer(
    world: tuple[FakeNav2, Any],
) -> None:
    fake, _ = world
    running = goal(4.8, 1.0, "navigate.xml")
    fake.on_send_goal(running)
    fake.advance(0.01)
    other = goal(2.0, 1.0, "other.xml")
    assert fake.on_send_goal(other).accepted
    assert fake.status_of(other.goal_id) == GoalStatusCode.ABORTED
    assert fake.status_of(running.goal_id) == GoalStatusCode.EXECUTING
    same = goal(2.0, 1.0, "")  # empty: the running tree
    fake.on_send_goal(same)
    assert fake.status_of(running.goal_id) == GoalStatusCode.ABORTED
    assert fake.current_goal == same.goal_id


def test_humble_results_carry_no_error_fields() -> None:
    hub = InMemoryHub()
    config = Nav2SimConfig(distro=Distro.HUMBLE, manual=True, start=Pose(1.0, 1.0, 0.0))
    fake = FakeNav2(InMemoryBus(hub), room_grid(), config).start()
    try:
        request = goal(2.0, 1.0)
        fake.on_send_goal(request)
        results: list[GoalResult] = []
        fake.on_get_result(request.goal_id, results.append)
        assert fake.step_until(lambda: bool(results), 30.0)
        assert results == [GoalResult(GoalStatusCode.SUCCEEDED)]
        payload = codec.encode_result(Distro.HUMBLE, results[0])
        assert len(payload) == 6  # header + int8 status + std_msgs/Empty
    finally:
        fake.stop()


def test_config_is_checked() -> None:
    with pytest.raises(ValueError, match="feedback_rate_hz must be <= 100"):
        Nav2SimConfig(feedback_rate_hz=200.0)
    with pytest.raises(ValueError, match=r"needs dt_s <= 0\.01"):
        Nav2SimConfig(feedback_rate_hz=100.0, dt_s=0.025)
    with pytest.raises(ValueError, match="result_timeout_s"):
        Nav2SimConfig(result_timeout_s=0.0)


def test_a_changed_map_replaces_the_cached_one_and_amcl_updates_on_request() -> None:
    hub = InMemoryHub()
    server, client = InMemoryBus(hub), InMemoryBus(hub)
    config = Nav2SimConfig(manual=True, start=Pose(1.0, 1.0, 0.0))
    fake = FakeNav2(server, room_grid(), config).start()
    try:
        changed = room_grid(pillar=False)
        fake.publish_map(changed)
        late: list[Sample] = []
        client.subscribe_samples(fake.face.topics["map"].key, late.append, history=1)  # type: ignore[union-attr]
        grid = codec.decode_grid(Distro.JAZZY, late[-1].payload)
        assert len(late) == 1 and int((grid.data == 100).sum()) == int(
            (changed.occupancy == 100).sum()
        )
        amcl: list[Sample] = []
        client.subscribe_samples("amcl_pose", amcl.append)
        fake.advance(1.0)
        assert amcl == []  # standing still: AMCL does not publish
        fake.request_amcl_update()
        fake.advance(0.1)
        assert len(amcl) == 1
    finally:
        fake.stop()
