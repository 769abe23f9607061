"""daemon.clock: every clock satisfies the one Clock protocol; PatrolTime's two time lines."""

from __future__ import annotations

import pytest

from fare_patrol.daemon.clock import BridgeClock, Clock, ManualClock, MonotonicClock, PatrolTime


@pytest.mark.parametrize("make", [MonotonicClock, ManualClock, BridgeClock])
def test_every_clock_satisfies_the_protocol(make: type[Clock]) -> None:
    clock: Clock = make()
    for name in ("now_s", "synced", "observe"):
        assert hasattr(clock, name)
    before = clock.now_s()
    clock.observe(5.0, 1.0)
    assert clock.now_s() >= before and clock.synced


def test_clocks_that_follow_nothing_ignore_observations() -> None:
    manual = ManualClock(3.0)
    manual.observe(1000.0, 50.0)
    assert manual.now_s() == 3.0 and manual.synced


def test_bridge_clock_is_unsynced_until_it_hears_the_bridge() -> None:
    wall = ManualClock()
    clock = BridgeClock(wall=wall)
    assert not clock.synced and clock.now_s() == 0.0
    clock.observe(100.0, 10.0)
    wall.advance(1.0)
    assert clock.synced and clock.now_s() == pytest.approx(110.0)


def test_patrol_time_uses_wall_time_until_the_bridge_clock_is_synced() -> None:
    wall = ManualClock(50.0)
    bridge = BridgeClock(wall=wall)
    time = PatrolTime(bridge, wall)
    wall.advance(2.0)
    assert time.now_s() == pytest.approx(2.0) and time.stamp_s() == 0.0 and not time.synced
    bridge.observe(500.0, 1.0)
    wall.advance(1.0)
    assert time.now_s() == pytest.approx(501.0) and time.stamp_s() == pytest.approx(501.0)
    assert time.wall_s() == pytest.approx(53.0)
