"""Faults of a Nav2 robot over real Zenoh (unix socket): the daemon and the fake Nav2 at 20x.

The server disappears and returns; goals are aborted; a goal never ends; GetResult waits
time out; feedback floods at 100 Hz; the map changes mid-patrol (and arrives broken);
Humble and Jazzy disagree; Nav2's lifecycle is inactive; the daemon starts without a map
file. Every wait is on a condition with a generous bound.
"""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

from fare_patrol.daemon.bridges.nav2 import Nav2Bridge
from fare_patrol.daemon.bridges.nav2_records import Nav2Cancel
from fare_patrol.daemon.bus.zenoh import ZenohBus
from fare_patrol.daemon.clock import BridgeClock
from fare_patrol.daemon.commands.rig import DemoRig
from fare_patrol.daemon.config import config_from_mapping
from fare_patrol.daemon.protocol import Goal
from fare_patrol.daemon.protocol.ros2 import Distro, GoalStatusCode
from fare_patrol.daemon.recording.logread import read_logs
from fare_patrol.daemon.service.startup import ServiceError
from fare_patrol.planner.grid import Pose
from fare_patrol.planner.map_io import load_map
from fare_patrol.sim.faults import BlockedRegion, SimFaults
from fare_patrol.sim.nav2 import FakeNav2, Nav2SimConfig
from tests.helpers.maps import room_grid, write_room
from tests.helpers.rig import NAV2_BRIDGES, make_nav2_rig
from tests.helpers.zenoh import TIMESTAMPING, connector, listener, unix_endpoint, wait_until

pytestmark = pytest.mark.integration


def active_alerts(rig: DemoRig) -> dict[str, str]:
    return {key: alert.message for key, alert in rig.service.active_alerts.items()}


def raised(rig: DemoRig, kind: str) -> list[str]:
    with rig.observed.lock:
        return [a.message for a in rig.observed.alerts if a.kind == kind and a.active]


def reached(rig: DemoRig) -> int:
    return len(rig.observed.kinds("goal_reached"))


@pytest.mark.parametrize("bridge", NAV2_BRIDGES)
def test_the_server_disappears_pauses_with_an_alert_and_resumes_at_the_nearest_waypoint(
    tmp_path: Path, bridge: str
) -> None:
    with make_nav2_rig(tmp_path, bridge) as rig:
        fake, service = rig.nav2, rig.service
        assert fake is not None
        assert rig.wait(lambda: reached(rig) >= 3, 60.0)
        fake.disappear()  # bt_navigator (or the bridge) gone: tokens, queryables, topics
        assert rig.wait(lambda: service.patrol.state.value == "paused", 10.0)
        assert rig.wait(lambda: "bridge_lost" in active_alerts(rig), 10.0)
        before = reached(rig)
        fake.reappear()  # a new session: a new run of the server
        assert rig.wait(lambda: bool(rig.observed.kinds("resumed")), 15.0)
        assert rig.wait(lambda: "bridge_lost" not in active_alerts(rig), 10.0)
        assert rig.wait(lambda: reached(rig) >= before + 3, 60.0)
        resumed = rig.observed.kinds("goal_sent")[before:]
        assert resumed and resumed[0].data["attempt"] == 0


def test_aborted_goals_fail_with_the_error_code_and_are_skipped(tmp_path: Path) -> None:
    rig = make_nav2_rig(tmp_path, "nav2-ros2dds", overrides={"failure": {"retries": 1}})
    rig.start(bridge=False)
    try:
        active = rig.service.active
        assert active is not None
        blocked = 2 % len(active.plan.waypoints)
        target = active.plan.waypoints[blocked]
        region = BlockedRegion(x_m=target.x_m, y_m=target.y_m, radius_m=0.12, name="closed door")
        rig.start_bridge(SimFaults(blocked=[region]))
        assert rig.wait(lambda: len(rig.observed.kinds("loop_completed")) >= 1, 90.0)
        failed = rig.observed.kinds("goal_failed")
        assert failed and all(int(e.data["seq"]) == blocked for e in failed)
        reason = failed[0].data["reason"]
        assert reason == "nav2: aborted, UNKNOWN (9000): blocked: closed door"
        assert rig.observed.kinds("goal_skipped")
        assert rig.wait(lambda: f"goal_skipped/{blocked}" in active_alerts(rig), 10.0)
    finally:
        rig.close()


def test_a_goal_that_never_ends_times_out_is_cancelled_on_nav2_and_the_patrol_goes_on(
    tmp_path: Path,
) -> None:
    overrides = {"failure": {"retries": 0, "goal_timeout_factor": 1.0, "goal_timeout_slack_s": 5.0}}
    with make_nav2_rig(tmp_path, "nav2-rmw-zenoh", overrides=overrides) as rig:
        fake = rig.nav2
        assert fake is not None
        assert rig.wait(lambda: reached(rig) >= 2, 60.0)
        fake.set_hang(True)  # goals accepted from now on never end
        assert rig.wait(lambda: bool(rig.observed.kinds("goal_timeout")), 60.0)
        fake.set_hang(False)
        assert rig.wait(lambda: bool(rig.observed.kinds("goal_skipped")), 30.0)
        bridge = rig.service.bridge
        assert rig.wait(lambda: bridge.stats()["canceled"] >= 1, 10.0)  # type: ignore[union-attr]
        hung = [
            bytes.fromhex(cancel.uuid.replace("-", ""))
            for cancel in cancel_records(rig)
            if cancel.reason == "timeout"
        ]
        assert hung
        assert rig.wait(lambda: fake.status_of(hung[0]) == GoalStatusCode.CANCELED, 10.0)
        before = reached(rig)
        assert rig.wait(lambda: reached(rig) >= before + 2, 60.0)


def cancel_records(rig: DemoRig) -> list[Nav2Cancel]:
    """The bridge's ``/nav2/cancel`` records so far, read back from the MCAP being written."""
    recorder = rig.service.recorder
    assert recorder is not None
    recorder.flush()
    return [
        Nav2Cancel.model_validate(record.json())
        for record in read_logs(list(recorder.files)).records
        if record.topic == "/nav2/cancel"
    ]


def test_get_result_waits_that_time_out_are_asked_again_and_goals_still_complete(
    tmp_path: Path,
) -> None:
    with make_nav2_rig(tmp_path, "nav2-ros2dds", nav2={"result_wait_s": 0.05}) as rig:
        assert rig.wait(lambda: len(rig.observed.kinds("loop_completed")) >= 1, 90.0)
        stats = rig.service.bridge.stats()  # type: ignore[union-attr]
        assert stats["requeries"] >= 10  # a 5 s leg at 20x is 0.25 s: several waits each
        assert stats["results"] >= reached(rig) - 1
        assert not raised(rig, "bad_input")


def test_feedback_at_100_hz_is_bounded_and_never_stalls_the_loop(tmp_path: Path) -> None:
    rig = make_nav2_rig(tmp_path, "nav2-rmw-zenoh", time_scale=5.0, feedback_rate_hz=100.0)
    with rig:
        threads_at_start = threading.active_count()
        assert rig.wait(lambda: len(rig.observed.kinds("loop_completed")) >= 1, 120.0)
        bridge, service = rig.service.bridge, rig.service
        stats = bridge.stats()  # type: ignore[union-attr]
        sim_s = service.now_s()
        assert stats["decoded"]["feedback"] >= 60 * sim_s  # ~100 Hz of sim time while driving
        # the daemon handles poses at the bridge's pose rate, not at the feedback rate
        assert service.loop_stats["poses"] <= 12.0 * sim_s
        assert service.stats["queue_full"] == 0
        assert service.loop_stats["pose_latency_max_s"] < 1.0
        assert threading.active_count() <= threads_at_start + 4  # no waiter threads pile up
        assert stats["attempts"] <= 512


def test_a_map_update_mid_patrol_is_planned_and_swapped_in(tmp_path: Path) -> None:
    with make_nav2_rig(tmp_path, "nav2-ros2dds") as rig:
        fake, service = rig.nav2, rig.service
        assert fake is not None and service.active is not None
        first_plan = service.active.plan_id
        assert rig.wait(lambda: reached(rig) >= 2, 60.0)
        changed = room_grid()
        changed.occupancy.setflags(write=True)
        changed.occupancy[5:9, 5:9] = 100  # a new crate in a corner (SLAM update)
        fake.publish_map(changed)
        assert rig.wait(lambda: bool(rig.observed.kinds("plan_swapped")), 60.0)
        assert service.active.plan_id != first_plan
        saved = service.store.state_dir / "maps" / "ros_demo_map.yaml"
        assert saved.is_file() and (load_map(saved).occupancy == changed.occupancy).all()
        assert service.active.map_path == str(saved)
        assert rig.observed.kinds("map_received")
        before = reached(rig)
        assert rig.wait(lambda: reached(rig) >= before + 2, 60.0)


def test_an_oversized_or_broken_map_is_refused_once_and_the_plan_is_kept(tmp_path: Path) -> None:
    with make_nav2_rig(tmp_path, "nav2-rmw-zenoh", nav2={"max_map_cells": 2000}) as rig:
        fake, service = rig.nav2, rig.service
        assert fake is not None and fake.bus is not None and service.active is not None
        plan_id = service.active.plan_id
        assert rig.wait(lambda: bool(raised(rig, "map_rejected")), 15.0)  # 60 x 40 > 2000
        assert "max_map_cells" in raised(rig, "map_rejected")[0]
        assert "keeping the current plan" in raised(rig, "map_rejected")[0]
        assert rig.wait(lambda: reached(rig) >= 2, 60.0)
        assert fake.face is not None
        fake.bus.put(fake.face.topics["map"].key, b"\x00\x01\x00\x00\x05\x00")  # cut short
        assert rig.wait(lambda: len(raised(rig, "map_rejected")) == 2, 15.0)
        assert "truncated" in raised(rig, "map_rejected")[1]
        assert rig.wait(lambda: reached(rig) >= 4, 60.0)
        assert service.active.plan_id == plan_id and not rig.observed.kinds("map_received")


@pytest.mark.parametrize("bridge", NAV2_BRIDGES)
def test_a_humble_daemon_against_a_jazzy_robot_is_one_clear_error(
    tmp_path: Path, bridge: str
) -> None:
    rig = make_nav2_rig(tmp_path, bridge, nav2={"distro": "humble"})
    rig.start(bridge=False)
    try:
        rig.start_nav2(distro=Distro.JAZZY)
        assert rig.wait(lambda: bool(raised(rig, "bridge_config")), 30.0)
        message = raised(rig, "bridge_config")[0]
        if bridge == "nav2-ros2dds":  # same keys: the first result shows the other layout
            assert "configured distro is humble" in message and "set distro: jazzy" in message
            # the status array still says when goals end: the patrol goes on
            assert rig.wait(lambda: reached(rig) >= 3, 60.0)
        else:  # rmw_zenoh: the type hashes in the keys differ; nothing matches
            assert "set bridge.nav2.distro: jazzy" in message
            assert rig.wait(lambda: "bridge_lost" in active_alerts(rig), 15.0)
            assert reached(rig) == 0
        assert len(raised(rig, "bridge_config")) == 1
    finally:
        rig.close()


def test_inactive_lifecycle_means_not_ready_backoff_then_patrol_once_active(
    tmp_path: Path,
) -> None:
    nav2 = {"retry_initial_s": 0.05, "retry_max_s": 0.2}
    rig = make_nav2_rig(tmp_path, "nav2-rmw-zenoh", nav2=nav2)
    rig.start(bridge=False)
    try:
        fake = rig.start_nav2(active=False)
        service = rig.service
        assert rig.wait(lambda: "bridge_not_ready" in active_alerts(rig), 30.0)
        assert rig.wait(lambda: service.patrol.state.value == "paused", 10.0)
        assert "navigation" in service.patrol.pause_reasons
        assert rig.wait(lambda: fake.refused["inactive"] >= 4, 30.0)  # probes, backing off
        assert reached(rig) == 0 and not rig.observed.kinds("goal_failed")
        fake.set_active(True)
        assert rig.wait(lambda: "bridge_not_ready" not in active_alerts(rig), 30.0)
        assert rig.wait(lambda: len(rig.observed.kinds("loop_completed")) >= 1, 90.0)
        assert not rig.observed.kinds("goal_skipped")
    finally:
        rig.close()


def test_without_a_map_file_the_daemon_plans_the_robots_map_and_keeps_a_copy(
    tmp_path: Path,
) -> None:
    missing = tmp_path / "maps" / "site.yaml"  # the file the ROS map is to be saved to
    rig = make_nav2_rig(tmp_path, "nav2-ros2dds", missing, nav2={"map_wait_s": 30.0})
    grid = load_map(write_room(tmp_path / "robot"))
    endpoint = rig.endpoint
    settings = connector(endpoint, options=TIMESTAMPING)  # connects once the daemon listens
    nav2 = rig.config.bridge.nav2
    fake = FakeNav2(
        ZenohBus.open(settings),
        grid,
        Nav2SimConfig(namespace=nav2.namespace, time_scale=20.0, robot_radius_m=0.15),
        bus_factory=lambda: ZenohBus.open(settings),
    ).start()
    rig.nav2 = fake  # the rig stops it
    saved = tmp_path / "state" / "maps" / "ros_demo_map.yaml"
    try:
        rig.start(bridge=False)  # waits for the robot's map, then plans it
        assert rig.service.active is not None
        assert rig.service.active.map_path == str(saved)
        assert rig.wait(lambda: reached(rig) >= 2, 60.0)
    finally:
        rig.close()
    assert (load_map(saved).occupancy == grid.occupancy).all()
    # a restart without ROS: the saved copy is patrolled, nothing waits
    again = DemoRig(rig.config)
    again.service.start()
    try:
        assert again.service.active is not None
        assert again.service.active.map_path == str(saved)
    finally:
        again.service.stop()
    # no map file, no saved copy, no robot: one clear line
    lonely = make_nav2_rig(tmp_path / "lonely", "nav2-ros2dds", missing, nav2={"map_wait_s": 0.3})
    with pytest.raises(ServiceError, match=r"site\.yaml not found and no good map on .* 0\.3 s"):
        lonely.service.start()
    lonely.service.stop()


def test_feedback_beyond_feedback_max_hz_is_dropped_by_zenoh_before_python(
    tmp_path: Path,
) -> None:
    endpoint = unix_endpoint(tmp_path, "ds")
    bridge_section = {
        "kind": "nav2",
        "nav2": {"namespace": "/bot1", "use_sim_time": True, "feedback_max_hz": 10.0},
    }
    config = config_from_mapping(
        {"robot_id": "r", "map": "m.yaml", "bridge": bridge_section,
         "zenoh": {"mode": "peer", "listen": [], "connect": [endpoint]}}
    )  # fmt: skip
    server = ZenohBus.open(listener(endpoint, options=TIMESTAMPING))
    client = ZenohBus.open(config.zenoh_settings())
    fake_config = Nav2SimConfig(
        namespace="/bot1", feedback_rate_hz=100.0, dt_s=0.01, start=Pose(1.0, 1.0, 0.0),
        robot_radius_m=0.1,
    )  # fmt: skip
    fake = FakeNav2(server, room_grid(), fake_config).start()  # 1x: 100 Hz of wall time
    bridge = Nav2Bridge(client, config.bridge.nav2, _Quiet())
    bridge.open(_Quiet(), BridgeClock())  # type: ignore[arg-type]
    try:
        assert wait_until(lambda: bridge.present, 10.0)
        bridge.send_goal(Goal(goal_id="g", seq=0, plan_id="p", x_m=4.8, y_m=3.0, yaw_rad=0.0))
        assert wait_until(lambda: fake.stats()["wire"]["published"].get("feedback", 0) > 20, 10.0)
        sent0 = fake.stats()["wire"]["published"]["feedback"]
        got0 = bridge.stats()["decoded"]["feedback"]
        assert wait_until(
            lambda: fake.stats()["wire"]["published"]["feedback"] >= sent0 + 150, 10.0
        )
        sent = fake.stats()["wire"]["published"]["feedback"] - sent0
        got = bridge.stats()["decoded"]["feedback"] - got0
        assert 5 <= got <= sent * 0.2, (got, sent)  # ~10 of every 100
    finally:
        bridge.close()
        fake.stop()
        client.close()
        server.close()


class _Quiet:
    """A sink and an outbox that take everything and keep nothing."""

    def __getattr__(self, name: str) -> object:
        return lambda *args, **kwargs: None
