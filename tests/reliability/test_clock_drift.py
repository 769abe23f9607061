"""The daemon's view of bridge time must not run ahead of the bridge under delivery jitter.

``daemon.clock.BridgeClock`` extrapolates the last ``Clock`` message with the time scale. A
message that arrives a little late (a busy machine, Zenoh batching) is *behind* that
extrapolation; treating every such message as "the bridge restarted its clock" adds the lag
to a permanent offset, so at 60x a few milliseconds of jitter per message add up to seconds
of sim time ahead within a minute (measured 7-8.5 s with the rig on this machine before the
fix; 58 s in this model), which inflates idleness and shortens goal timeouts. A real restart
(the clock going back to ~0) must still keep the time line monotonic.
"""

from __future__ import annotations

import random

import pytest

from fare_patrol.daemon.clock import BridgeClock, ManualClock

SCALE = 60.0
PERIOD_SIM_S = 0.1  # the simulator's 10 Hz clock


def _run(
    jitter_wall_s: float, messages: int, seed: int = 1
) -> tuple[BridgeClock, ManualClock, float]:
    rng = random.Random(seed)
    wall = ManualClock(0.0)
    clock = BridgeClock(wall=wall)
    sim_s = 0.0
    for _ in range(messages):
        sim_s += PERIOD_SIM_S
        sent_wall = sim_s / SCALE
        wall.set(max(wall.now_s(), sent_wall + rng.uniform(0.0, jitter_wall_s)))
        clock.observe(sim_s, SCALE)
    return clock, wall, sim_s


def test_without_jitter_the_clock_follows_the_bridge() -> None:
    clock, _wall, sim_s = _run(0.0, 2000)
    assert clock.now_s() == pytest.approx(sim_s, abs=0.01)


def test_delivery_jitter_does_not_push_the_clock_ahead() -> None:
    # up to 50 ms of wall jitter = 3 s of sim time at 60x; 10 minutes of sim time
    jitter_wall_s = 0.050
    clock, _wall, sim_s = _run(jitter_wall_s, 6000)
    # ahead of the last message by at most what one late message can explain
    assert clock.now_s() - sim_s < jitter_wall_s * SCALE + 0.5, clock.now_s() - sim_s


def test_a_restarted_bridge_clock_keeps_time_monotonic() -> None:
    wall = ManualClock(0.0)
    clock = BridgeClock(wall=wall)
    clock.observe(500.0, 1.0)
    wall.advance(1.0)
    before = clock.now_s()
    clock.observe(0.5, 1.0, "run-2")  # the bridge came back (a new run) with its clock at 0
    assert clock.now_s() >= before
    wall.advance(1.0)
    assert clock.now_s() == pytest.approx(before + 1.0, abs=0.6)
