"""daemon.bridges.nav2_pose and nav2_time: /tf composition, pose reporting, /clock, skew."""

from __future__ import annotations

import math

import pytest

from fare_patrol.daemon.bridges.nav2_pose import Estimate, PoseTracker, TfBuffer
from fare_patrol.daemon.bridges.nav2_time import RosClock, SkewWatch
from fare_patrol.daemon.clock import BridgeClock, ManualClock
from fare_patrol.daemon.protocol.ros2 import Pose3, Stamp, TransformStamped


def tf(parent: str, child: str, pose: Pose3, stamp_s: float) -> TransformStamped:
    return TransformStamped(parent, child, pose, Stamp.from_s(stamp_s))


def test_tf_composes_map_odom_and_odom_base_link() -> None:
    buffer = TfBuffer("map", "odom", "base_link", stale_s=0.5)
    map_odom = Pose3.planar(1.0, 2.0, math.pi / 2)  # the localiser's correction
    odom_base = Pose3.planar(1.0, 0.0, 0.0)  # one metre ahead in odom
    assert buffer.lookup() == "no odom -> base_link yet"
    assert not buffer.add((tf("/map", "odom", map_odom, 10.0),))  # leading '/' is tolerated
    assert buffer.add((tf("odom", "base_link", odom_base, 10.1),))
    found = buffer.lookup()
    assert not isinstance(found, str)
    pose, stamp_s = found
    assert stamp_s == pytest.approx(10.1)
    assert (pose.x_m, pose.y_m) == pytest.approx((1.0, 3.0))
    assert pose.yaw_rad == pytest.approx(math.pi / 2)


def test_tf_picks_the_nearest_correction_and_refuses_a_stale_one() -> None:
    buffer = TfBuffer("map", "odom", "base_link", stale_s=0.5)
    buffer.add((tf("map", "odom", Pose3.planar(0.0, 0.0, 0.0), 1.0),))
    buffer.add((tf("map", "odom", Pose3.planar(5.0, 0.0, 0.0), 2.0),))
    buffer.add((tf("odom", "base_link", Pose3(), 1.1),))
    found = buffer.lookup()
    assert not isinstance(found, str) and found[0].x_m == pytest.approx(0.0)
    buffer.add((tf("odom", "base_link", Pose3(), 4.0),))  # the localiser stopped at 2.0
    found = buffer.lookup()
    assert isinstance(found, str) and found.startswith("stale") and buffer.stale == 1
    buffer.add((tf("other", "thing", Pose3(), 4.0),))  # other frames are ignored
    assert isinstance(buffer.lookup(), str)


def test_the_tracker_throttles_reports_amcl_always_and_holds() -> None:
    tracker = PoseTracker(rate_hz=10.0, hold_s=1.0, holds=True)
    feedback = Estimate(1.0, 0.0, 0.0, "feedback")
    assert tracker.offer(feedback, 0.0) == feedback
    assert tracker.offer(feedback, 0.05) is None  # 20 Hz offered, 10 Hz reported
    assert tracker.offer(feedback, 0.1) == feedback
    amcl = Estimate(1.1, 0.0, 0.0, "amcl")
    assert tracker.offer(amcl, 0.11) == amcl  # sparse and authoritative
    assert tracker.hold(0.5) is None
    assert tracker.hold(1.2) == amcl  # standing still: the last estimate again
    assert tracker.hold(1.3) is None
    assert tracker.flush(1.35) == amcl
    tracker.forget()
    assert tracker.hold(10.0) is None and tracker.latest is None
    assert PoseTracker(10.0, 1.0, holds=False).hold(5.0) is None


def test_ros_clock_estimates_the_scale_and_feeds_the_bridge_clock() -> None:
    wall = ManualClock()
    clock = BridgeClock(wall=wall)
    ros = RosClock(clock, wall)
    for step in range(30):  # 20x: 0.1 s of sim time every 5 ms of wall time
        assert ros.sample(0.1 * step, "gid:a") is None
        wall.advance(0.005)
    assert ros.scale == pytest.approx(20.0, rel=0.05)
    assert clock.synced and clock.now_s() == pytest.approx(2.9 + 0.005 * 20, rel=0.01)
    assert ros.robot_now_s() == pytest.approx(3.0, rel=0.01)
    refusal = ros.sample(0.5, "gid:a")  # a stale sample of the same publisher
    assert refusal is not None and refusal.startswith("backwards")
    assert ros.sample(0.5, "gid:b") is None  # a new publisher: a restart, taken


def test_skew_raises_after_consecutive_samples_with_a_hint_and_clears() -> None:
    watch = SkewWatch(max_skew_s=1.0, use_sim_time=False, samples=3)
    epoch = 1.7e9
    assert watch.check(epoch + 0.2, epoch) is None
    assert [watch.check(epoch + 5.0, epoch) for _ in range(2)] == [None, None]
    change = watch.check(epoch + 5.0, epoch)
    assert change is not None and change[0] and "5.00 s ahead of the wall clock" in change[1]
    assert "chrony" in change[1]
    assert [watch.check(epoch, epoch) for _ in range(3)][-1] == (
        False,
        "robot stamps within 1 s of the daemon's clock",
    )
    sim = SkewWatch(max_skew_s=1.0, use_sim_time=False, samples=1)
    change = sim.check(12.0, epoch)  # a robot on sim time, the daemon on wall time
    assert change is not None and "use_sim_time: true" in change[1]
    fast = SkewWatch(max_skew_s=1.0, use_sim_time=True, samples=1)
    assert fast.check(101.5, 100.0, scale=20.0) is None  # delivery delay x 20
    change = fast.check(epoch, 100.0)
    assert change is not None and "use_sim_time: false" in change[1]
