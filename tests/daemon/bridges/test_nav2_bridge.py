"""daemon.bridges.nav2: the bridge against the fake Nav2 in manual mode on the in-memory bus.

The fake steps only when a test advances it, so every outcome is deterministic; the bridge's
own threads (calls, result waiters, ticker) run for real and every wait on them is bounded
(``wait_until``). Real Zenoh runs are in tests/integration/test_nav2_*.py.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import pytest
from pydantic import BaseModel

from fare_patrol.daemon.bridges.nav2 import Nav2Bridge
from fare_patrol.daemon.bus.memory import InMemoryBus, InMemoryHub
from fare_patrol.daemon.clock import BridgeClock, Clock, MonotonicClock
from fare_patrol.daemon.config import Nav2BridgeConfig
from fare_patrol.daemon.protocol import Cancel, Goal, GoalStatus, Message, RobotPose
from fare_patrol.daemon.protocol.ros2 import (
    Distro,
    Flavour,
    GoalStatusCode,
    Pose3,
    PoseStamped,
    PoseWithCovarianceStamped,
    codec,
)
from fare_patrol.daemon.protocol.ros2 import definitions as defs
from fare_patrol.planner.grid import OccupancyGrid, Pose
from fare_patrol.sim.nav2 import FakeNav2, Nav2SimConfig
from tests.helpers.maps import room_grid
from tests.helpers.zenoh import wait_until

START = Pose(1.0, 1.0, 0.0)


@dataclass
class Sink:
    poses: list[RobotPose] = field(default_factory=list)
    statuses: list[GoalStatus] = field(default_factory=list)
    presence: list[bool] = field(default_factory=list)
    alerts: list[tuple[str, str, bool]] = field(default_factory=list)
    maps: list[tuple[OccupancyGrid, str]] = field(default_factory=list)

    def on_pose(self, pose: RobotPose, topic: str | None) -> None:
        self.poses.append(pose)

    def on_status(self, status: GoalStatus, topic: str | None) -> None:
        self.statuses.append(status)

    def on_presence(self, alive: bool) -> None:
        self.presence.append(alive)

    def on_conflict(self, detail: str) -> None:
        raise AssertionError(detail)

    def on_alert(self, kind: Any, message: str, active: bool) -> None:
        self.alerts.append((kind, message, active))

    def on_map(self, grid: OccupancyGrid, label: str) -> None:
        self.maps.append((grid, label))

    def states(self, goal_id: str) -> list[str]:
        return [s.state for s in list(self.statuses) if s.goal_id == goal_id]

    def raised(self, kind: str) -> list[str]:
        return [m for k, m, active in list(self.alerts) if k == kind and active]


class Records:
    def __init__(self) -> None:
        self.items: list[tuple[str, BaseModel]] = []

    def publish(self, key: str, message: Message, stamp_s: float | None) -> None:
        raise AssertionError("the nav2 bridge publishes nothing of the fare protocol")

    def record(self, key: str, message: BaseModel, stamp_s: float | None) -> None:
        self.items.append((key, message))

    def topics(self) -> set[str]:
        return {key for key, _ in list(self.items)}


@dataclass
class World:
    fake: FakeNav2
    bridge: Nav2Bridge
    sink: Sink
    records: Records
    server: InMemoryBus
    clock: Clock

    def until(self, condition: Any, max_sim_s: float = 30.0) -> bool:
        """Step the fake until ``condition()`` (the bridge's threads get their turn)."""
        for _ in range(round(max_sim_s / self.fake.config.dt_s)):
            if condition():
                return True
            self.fake.advance(self.fake.config.dt_s)
            time.sleep(0.0005)  # let the bridge's threads answer
        return bool(condition())


def goal(goal_id: str, x_m: float = 2.5, y_m: float = 1.0) -> Goal:
    return Goal(goal_id=goal_id, seq=0, plan_id="p", x_m=x_m, y_m=y_m, yaw_rad=0.0)


@contextmanager
def world(
    flavour: Flavour = Flavour.ROS2DDS,
    fake_distro: Distro = Distro.JAZZY,
    fake_options: dict[str, Any] | None = None,
    **settings: Any,
) -> Iterator[World]:
    hub = InMemoryHub()
    server, client = InMemoryBus(hub), InMemoryBus(hub)
    options = {"flavour": flavour, "distro": fake_distro, "namespace": "/bot1", "manual": True,
               "start": START, "robot_radius_m": 0.1, **(fake_options or {})}  # fmt: skip
    fake = FakeNav2(server, room_grid(), Nav2SimConfig(**options)).start()
    values = {"flavour": flavour.value, "namespace": "/bot1", "use_sim_time": True, **settings}
    bridge_settings = Nav2BridgeConfig(**values)
    records, sink = Records(), Sink()
    clock: Clock = BridgeClock() if bridge_settings.use_sim_time else MonotonicClock()
    bridge = Nav2Bridge(client, bridge_settings, records)
    bridge.open(sink, clock)
    try:
        yield World(fake, bridge, sink, records, server, clock)
    finally:
        bridge.close()
        fake.stop()


FLAVOURS = pytest.mark.parametrize("flavour", [Flavour.ROS2DDS, Flavour.RMW_ZENOH])


@FLAVOURS
def test_a_goal_is_accepted_active_and_reached_with_poses_and_records(flavour: Flavour) -> None:
    with world(flavour) as w:
        assert w.sink.presence == [True]
        assert w.until(lambda: w.clock.synced, 1.0)
        w.bridge.send_goal(goal("s-1"))
        assert w.until(lambda: "reached" in w.sink.states("s-1"))
        assert w.sink.states("s-1") == ["accepted", "active", "reached"]
        status = w.sink.statuses[-1]
        assert status.reason == "nav2: succeeded" and status.session == w.bridge.run
        assert w.fake.goals_accepted == 1
        stamps = [pose.stamp_s for pose in w.sink.poses]
        assert len(stamps) > 5 and stamps == sorted(stamps)
        last = w.sink.poses[-1]
        assert math.hypot(last.x_m - 2.5, last.y_m - 1.0) < 0.3  # where the robot stopped
        assert {"/nav2/goal", "/nav2/goal_response", "/nav2/result", "/nav2/status",
                "/nav2/feedback", "/nav2/amcl_pose"} <= w.records.topics()  # fmt: skip
        if flavour is Flavour.RMW_ZENOH:
            refused = w.fake.face.stats()["refused"] if w.fake.face else {}
            assert refused == {}  # every request carried a valid attachment


def test_a_resend_is_a_new_nav2_goal_and_the_preempted_one_is_not_reported() -> None:
    with world() as w:
        w.until(lambda: w.clock.synced, 1.0)
        w.bridge.send_goal(goal("s-1"))
        assert w.until(lambda: w.sink.states("s-1") == ["accepted", "active"])
        w.bridge.send_goal(goal("s-1"))  # the daemon's at-least-once re-send
        assert w.until(lambda: "reached" in w.sink.states("s-1"))
        assert w.fake.goals_accepted == 2
        uuids = {m.uuid for k, m in w.records.items if k == "/nav2/goal"}  # type: ignore[attr-defined]
        assert len(uuids) == 2
        results = [m for k, m in w.records.items if k == "/nav2/result"]
        assert sorted(r.status_name for r in results) == ["aborted", "succeeded"]  # type: ignore[attr-defined]
        assert "failed" not in w.sink.states("s-1") and "canceled" not in w.sink.states("s-1")


def test_cancel_ends_the_nav2_goal_canceled() -> None:
    with world() as w:
        w.until(lambda: w.clock.synced, 1.0)
        w.bridge.send_goal(goal("s-1", 4.8, 3.0))
        assert w.until(lambda: "active" in w.sink.states("s-1"))
        w.bridge.cancel(Cancel(goal_id="s-1", reason="paused"))
        assert w.until(lambda: "canceled" in w.sink.states("s-1"))
        (uuid,) = [m.uuid for k, m in w.records.items if k == "/nav2/goal"]  # type: ignore[attr-defined]
        cancels = [m for k, m in w.records.items if k == "/nav2/cancel"]
        assert [(c.uuid, c.return_code) for c in cancels] == [(uuid, 0)]  # type: ignore[attr-defined]


def test_refused_goals_mean_not_ready_then_probes_until_nav2_is_active() -> None:
    with world(retry_initial_s=0.02, retry_max_s=0.05) as w:
        w.fake.set_active(False)  # Nav2's lifecycle nodes inactive
        w.until(lambda: w.clock.synced, 1.0)
        w.bridge.send_goal(goal("s-1"))
        assert wait_until(lambda: w.sink.raised("bridge_not_ready"), 5.0)
        assert "refused goal" in w.sink.raised("bridge_not_ready")[0]
        assert wait_until(lambda: w.bridge.stats()["probes"] >= 3, 5.0)
        assert w.sink.states("s-1") == []  # no status for a goal never taken
        w.fake.set_active(True)
        cleared = ("bridge_not_ready", "navigation accepts goals again", False)
        assert wait_until(lambda: w.sink.alerts[-1] == cleared, 5.0)
        # the accepted probe was cancelled at once: the daemon resumes with its own goal
        probes = [m for k, m in w.records.items if k == "/nav2/goal" and m.probe]  # type: ignore[attr-defined]
        assert w.until(
            lambda: (
                w.fake.status_of(bytes.fromhex(probes[-1].uuid.replace("-", "")))  # type: ignore[attr-defined]
                == GoalStatusCode.CANCELED
            ),
            2.0,
        )
        assert w.fake.refused["inactive"] >= 3


def test_a_timed_out_get_result_is_asked_again_with_the_same_id() -> None:
    with world(result_wait_s=0.02) as w:
        w.until(lambda: w.clock.synced, 1.0)
        w.bridge.send_goal(goal("s-1"))
        assert w.until(lambda: "active" in w.sink.states("s-1"))
        assert wait_until(lambda: w.bridge.stats()["requeries"] >= 3, 5.0)  # the fake waits
        assert w.until(lambda: "reached" in w.sink.states("s-1"))
        (result,) = [m for k, m in w.records.items if k == "/nav2/result"]
        assert result.requeries >= 3 and result.status_name == "succeeded"  # type: ignore[attr-defined]


def test_a_humble_daemon_against_a_jazzy_server_says_so_once() -> None:
    with world(distro="humble") as w:
        w.until(lambda: w.clock.synced, 1.0)
        for index in range(2):
            w.bridge.send_goal(goal(f"s-{index}", 2.0 + index, 1.0))
            assert w.until(lambda i=index: "reached" in w.sink.states(f"s-{i}"))  # type: ignore[misc]
        (message,) = w.sink.raised("bridge_config")
        assert "configured distro is humble" in message and "set distro: jazzy" in message
        assert w.bridge.client.results.rejected == {"distro_mismatch": 1}
        assert w.sink.statuses[-1].reason == "nav2: succeeded (status array)"


def test_an_rmw_zenoh_type_hash_of_another_distro_is_a_clear_error() -> None:
    with world(Flavour.RMW_ZENOH, fake_distro=Distro.JAZZY, distro="humble") as w:
        (message,) = w.sink.raised("bridge_config")
        assert "set bridge.nav2.distro: jazzy" in message and "TypeHashNotSupported" in message
        assert w.sink.presence == []  # no server of our type


def test_frames_garbage_and_stale_inputs_are_counted_not_reported() -> None:
    with world() as w:
        w.until(lambda: w.clock.synced, 1.0)
        before = len(w.sink.poses)
        key = w.bridge.topics["amcl_pose"].key
        odom = PoseWithCovarianceStamped(PoseStamped(Pose3.planar(9.0, 9.0, 0.0), "odom"))
        w.server.put(key, codec.encode_pose_with_covariance(Distro.JAZZY, odom))
        w.server.put(w.bridge.wire.feedback.key, b"\x00\x01\x00\x00garbage")
        counters = w.bridge.counters()
        assert counters["nav2"].rejected_total == 1 and "wrong_frame" in counters["nav2"].last_error
        assert counters["feedback"].rejected_total == 1
        assert all(abs(p.x_m - 9.0) > 1.0 for p in w.sink.poses[before:])


def test_tf_pose_source_composes_the_true_pose_through_odometry_drift() -> None:
    options = {"odom_drift_m_per_m": 0.05, "odom_drift_rad_per_m": 0.05}
    with world(fake_options=options, pose_source="tf") as w:
        w.until(lambda: w.clock.synced, 1.0)
        w.bridge.send_goal(goal("s-1", 4.8, 3.0))
        assert w.until(lambda: "reached" in w.sink.states("s-1"))
        w.sink.poses.clear()
        w.fake.advance(0.5)  # standing: tf keeps coming (no holding needed)
        assert wait_until(lambda: len(w.sink.poses) >= 2, 2.0)
        state, pose = w.fake.state, w.sink.poses[-1]
        assert math.hypot(pose.x_m - state.x_m, pose.y_m - state.y_m) < 0.02
        assert w.bridge.stats()["poses_held"] == 0


def test_amcl_is_sparse_so_the_last_pose_is_held_while_the_server_is_present() -> None:
    with world(pose_hold_s=0.5) as w:
        w.until(lambda: w.clock.synced, 1.0)
        assert wait_until(lambda: w.sink.poses, 2.0)
        w.fake.advance(3.0)  # nothing moves: AMCL publishes nothing
        assert wait_until(lambda: w.bridge.stats()["poses_held"] >= 2, 5.0)
        held = w.sink.poses[-1]
        assert (held.x_m, held.y_m) == pytest.approx((START.x_m, START.y_m), abs=0.06)
        w.fake.disappear()
        assert w.sink.presence == [True, False]
        count = len(w.sink.poses)
        w.fake.advance(3.0)
        time.sleep(0.1)
        assert len(w.sink.poses) == count  # gone: nothing is held


def test_a_restarted_server_is_a_new_run_and_its_old_goals_fail() -> None:
    with world() as w:
        w.until(lambda: w.clock.synced, 1.0)
        first_run = w.bridge.run
        w.bridge.send_goal(goal("s-1", 4.8, 3.0))
        assert w.until(lambda: "active" in w.sink.states("s-1"))
        w.fake.disappear()  # the goal table is lost with it
        w.fake.reappear()
        assert w.sink.presence == [True, False, True] and w.bridge.run != first_run
        assert wait_until(lambda: "failed" in w.sink.states("s-1"), 2.0)
        assert "restarted" in w.sink.statuses[-1].reason


def test_the_ros_map_is_handed_over_once_per_change_and_bad_maps_are_refused() -> None:
    with world(map_topic="map", max_map_cells=3000) as w:
        assert wait_until(lambda: len(w.sink.maps) == 1, 5.0)
        grid, label = w.sink.maps[0]
        assert label == "ros_bot1_map" and grid.occupancy.shape == (40, 60)
        w.fake.publish_map(room_grid())  # republished, unchanged
        changed = room_grid(pillar=False)
        w.fake.publish_map(changed)
        assert wait_until(lambda: len(w.sink.maps) == 2, 5.0)
        assert (w.sink.maps[1][0].occupancy == changed.occupancy).all()
        w.fake.publish_map(room_grid(cols=80, rows=50))  # 4000 cells > 3000
        assert wait_until(lambda: w.sink.raised("map_rejected"), 5.0)
        assert "max_map_cells" in w.sink.raised("map_rejected")[0]
        key = w.bridge.topics["map"].key
        w.server.put(key, b"\x00\x01\x00\x00\x01")
        assert wait_until(lambda: len(w.sink.raised("map_rejected")) == 2, 5.0)
        assert "truncated" in w.sink.raised("map_rejected")[1]
        assert len(w.sink.maps) == 2  # the daemon keeps its plan
        assert w.bridge.topics["map"].ros_type == defs.OCCUPANCY_GRID


def test_a_wall_clock_robot_with_skewed_stamps_raises_clock_skew() -> None:
    behind = time.time() - 30.0  # the robot's clock is 30 s slow
    with world(fake_options={"stamp_epoch_s": behind}, use_sim_time=False) as w:
        w.bridge.send_goal(goal("s-1", 4.8, 3.0))
        assert w.until(lambda: w.sink.raised("clock_skew"), 5.0)
        message = w.sink.raised("clock_skew")[0]
        assert "behind the wall clock" in message and "chrony" in message
