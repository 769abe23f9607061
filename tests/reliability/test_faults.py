"""The fault suite: the daemon and the simulator over real Zenoh, with the simulator's faults.

Each test states what the daemon must do and fails without that behaviour (the reason is in
each docstring). The rig is ``daemon.demo.DemoRig`` at 40x real time on a small walled room
(tests/integration/daemon_harness.py), so a patrol loop takes about a second of wall time.
Killing/restarting the bridge and a silent bridge are in tests/integration/test_daemon_faults.py;
here the resume point (the waypoint nearest the robot) is checked on top.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import pytest

from fare_patrol.daemon.bus.zenoh import ZenohBus
from fare_patrol.daemon.commands.rig import DemoRig
from fare_patrol.daemon.protocol import Keys, RobotPose
from fare_patrol.sim.faults import SimFaults, Stall

pytestmark = pytest.mark.integration

Rigs = Callable[..., DemoRig]
FAST_FAILURES = {"failure": {"retries": 1, "goal_timeout_factor": 1.5, "goal_timeout_slack_s": 3.0}}


def _reached(rig: DemoRig) -> int:
    return len(rig.observed.kinds("goal_reached"))


def _loops(rig: DemoRig) -> int:
    return len(rig.observed.kinds("loop_completed"))


def test_killed_bridge_resumes_at_the_waypoint_nearest_the_robot(rigs: Rigs) -> None:
    """Bridge killed mid-patrol: pause with a ``bridge_lost`` alert; restarted: resume at the
    waypoint nearest the robot (not at index 0, not where it was). Fails if the daemon keeps
    sending goals into the void, or restarts the loop from the first waypoint."""
    rig = rigs()
    service = rig.service
    assert rig.wait(lambda: _reached(rig) >= 4, 60.0)
    rig.kill_bridge()
    assert rig.wait(lambda: service.patrol.state.value == "paused", 10.0)
    assert rig.wait(
        lambda: any(a.kind == "bridge_lost" and a.active for a in rig.observed.alerts), 10.0
    )
    sent_before = len(rig.observed.kinds("goal_sent"))
    robot = service.patrol.last_pose
    assert robot is not None
    rig.start_bridge()  # comes back where the robot stood
    assert rig.wait(lambda: len(rig.observed.kinds("goal_sent")) > sent_before, 15.0)
    first = rig.observed.kinds("goal_sent")[sent_before]
    plan = service.active.plan  # type: ignore[union-attr]
    distances = [math.hypot(w.x_m - robot[0], w.y_m - robot[1]) for w in plan.waypoints]
    assert int(first.data["seq"]) == distances.index(min(distances))
    assert not any(a.kind == "bridge_lost" for a in service.active_alerts.values())


def test_a_goal_never_answered_times_out_is_retried_then_skipped(rigs: Rigs) -> None:
    """The bridge swallows every goal (no status ever): each goal times out (factor x planned
    leg + slack), is resent ``retries`` times, then skipped with an alert, and the patrol moves
    on to the next waypoint. Fails if the daemon waits for an answer forever."""
    rig = rigs(faults=SimFaults(drop_incoming=1.0), overrides=FAST_FAILURES)
    assert rig.wait(lambda: len(rig.observed.kinds("goal_skipped")) >= 2, 60.0)
    timeouts = rig.observed.kinds("goal_timeout")
    retries = rig.observed.kinds("goal_retry")
    skipped = rig.observed.kinds("goal_skipped")
    assert len(timeouts) >= 4 and retries
    assert skipped[0].data["attempts"] == 2  # first try + 1 retry
    assert skipped[1].data["seq"] != skipped[0].data["seq"]  # it moved on
    assert any(a.kind == "goal_skipped" and a.active for a in rig.observed.alerts)
    assert rig.service.patrol.state.value == "patrolling"


def test_a_robot_stalled_mid_leg_times_out_and_the_patrol_goes_on(rigs: Rigs) -> None:
    """The robot stops mid-leg while its goal stays "active" (a stuck navigation stack): the
    goal times out and is retried; once the robot moves again the patrol completes loops.
    Fails if an "active" goal is trusted forever."""
    stall = Stall(on_goal=3, duration_s=120.0)
    rig = rigs(faults=SimFaults(stalls=[stall]), overrides=FAST_FAILURES)
    assert rig.wait(lambda: bool(rig.observed.kinds("goal_timeout")), 60.0)
    timed_out = rig.observed.kinds("goal_timeout")[0]
    assert rig.wait(lambda: _loops(rig) >= 1 and _reached(rig) >= 8, 90.0)
    assert rig.service.patrol.state.value == "patrolling"
    assert timed_out.stamp_s >= 0.0


def test_dropped_and_delayed_messages_still_give_a_correct_patrol(rigs: Rigs) -> None:
    """10 % of the messages dropped in each direction and every message delayed 500 ms: the
    patrol completes loops (a lost goal or status costs one goal timeout and a retry) and the
    revisit figures are right: the planned period and deadline are the plan's, every
    waypoint's idleness is at most the time since the robot last reached it, and exactly the
    waypoints idle beyond the deadline are reported overdue. Fails if a lost status stalls the
    patrol (no loops) or a late/missing pose corrupts the idleness figures."""
    faults = SimFaults(
        seed=5, drop_outgoing=0.10, drop_incoming=0.10, delay_ms=500.0, delay_fraction=1.0
    )
    rig = rigs(faults=faults)
    assert rig.wait(lambda: _loops(rig) >= 3, 150.0)
    service = rig.service
    report = service.monitor.report()
    plan = service.active.plan  # type: ignore[union-attr]
    factor = service.config.revisit.deadline_factor
    assert report.planned_revisit_s == pytest.approx(plan.metrics.revisit_time_s)
    assert report.deadline_s == pytest.approx(factor * plan.metrics.revisit_time_s)
    last_reached: dict[int, float] = {}
    for event in rig.observed.kinds("goal_reached"):
        last_reached[int(event.data["seq"])] = event.stamp_s
    assert len(last_reached) == len(plan.waypoints)  # every waypoint was reached
    slack_s = 1.0  # the 500 ms delay plus the monitor's sampling
    for index, idle_s in enumerate(report.waypoint_idleness_s):
        assert 0.0 <= idle_s <= report.stamp_s - last_reached[index] + slack_s, index
    overdue = [i for i, idle in enumerate(report.waypoint_idleness_s) if idle > report.deadline_s]
    assert report.overdue_waypoints == overdue
    assert report.worst_idleness_s >= max(report.waypoint_idleness_s) - 1e-6
    stats = rig.bridge.stats() if rig.bridge is not None else {}
    assert stats["dropped_outgoing"] > 0 and stats["dropped_incoming"] > 0
    assert stats["delayed"] > 100


def _hostile_pose(stamp_s: float, x_m: str, y_m: str, session: str = "") -> bytes:
    return (
        f'{{"version": 1, "stamp_s": {stamp_s}, "x_m": {x_m}, "y_m": {y_m}, "yaw_rad": 0.0, '
        f'"session": "{session}"}}'
    ).encode()


def test_nan_inf_and_out_of_map_poses_are_ignored_and_counted(
    rigs: Rigs, client_of: Callable[[DemoRig], ZenohBus]
) -> None:
    """An attacker (or a broken bridge) publishes NaN/inf and far-out-of-map poses: they are
    rejected by the decoder (NaN/inf), refused as another bridge run's (no session of the
    followed run) or, with the run's session forged, as motion the robot cannot make (a
    teleport far off the map); each counted, ``bad_input`` and ``implausible_motion`` alerts
    are raised, and the patrol goes on. Fails if one of them raises in a callback, stops the
    loop, or reaches the revisit monitor."""
    rig = rigs()
    service = rig.service
    assert rig.wait(lambda: _reached(rig) >= 2, 60.0)
    attacker = client_of(rig)
    key = Keys(service.config.robot_id).pose
    now = service.now_s()
    for bad in ("NaN", "Infinity", "-Infinity", "1e999"):
        attacker.publish(key, _hostile_pose(now, bad, "1.0"))
    decoder = service.decoders["pose"]
    assert rig.wait(lambda: decoder.rejected["invalid"] >= 4, 5.0)
    bridge_refused = service.decoders["bridge"]
    for index in range(3):
        attacker.publish(key, _hostile_pose(now + index * 0.01, "1e6", "-1e6"))
    assert rig.wait(lambda: bridge_refused.rejected["conflict"] >= 3, 5.0)
    assert rig.bridge is not None
    forged = rig.bridge.session
    for index in range(3):
        attacker.publish(key, _hostile_pose(now + index * 0.01, "1e5", "-1e5", forged))
    motion = service.decoders["pose_motion"]
    assert rig.wait(lambda: motion.rejected["implausible"] >= 3, 5.0)
    assert service.monitor.ignored["out_of_map"] == 0  # none reached the monitor
    assert rig.wait(lambda: "bad_input" in service.active_alerts, 5.0)
    assert rig.wait(lambda: "implausible_motion" in service.active_alerts, 5.0)
    reached = _reached(rig)
    assert rig.wait(lambda: _reached(rig) >= reached + 3, 60.0)
    assert service.patrol.state.value == "patrolling"
    assert rig.bridge is not None
    RobotPose.model_validate_json(_hostile_pose(1.0, "2.0", "3.0"))  # the template is valid


def test_a_full_log_disk_degrades_logging_with_an_alert_and_the_patrol_goes_on(
    rigs: Rigs, tmp_path: Path, tmpfs: Callable[[Path, int], Path]
) -> None:
    """The MCAP directory is a 256 KiB tmpfs: when it fills, recording degrades with a
    ``logging_degraded`` alert while goals keep flowing. Fails if a write error (ENOSPC)
    escapes into the patrol loop or stops it."""
    logs = tmpfs(tmp_path / "full-disk", 256)
    rig = rigs(overrides={"logging": {"mcap_dir": str(logs), "flush_interval_s": 0.2}})
    service = rig.service
    assert rig.wait(lambda: "logging_degraded" in service.active_alerts, 90.0)
    alert = service.active_alerts["logging_degraded"]
    assert alert.kind == "logging_degraded" and alert.active
    reached = _reached(rig)
    assert rig.wait(lambda: _reached(rig) >= reached + 3, 60.0)
    assert service.patrol.state.value == "patrolling"
    assert service.recorder.degraded
