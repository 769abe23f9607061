"""Fault handling over real Zenoh: an unreachable waypoint, and the bridge killed and restarted."""

from __future__ import annotations

from pathlib import Path

import pytest

from fare_patrol.sim.faults import BlockedRegion, SimFaults
from tests.helpers.rig import make_rig

pytestmark = pytest.mark.integration


def test_an_unreachable_waypoint_is_retried_skipped_reported_and_the_patrol_goes_on(
    tmp_path: Path,
) -> None:
    rig = make_rig(tmp_path, overrides={"failure": {"retries": 1}})
    rig.start(bridge=False)
    try:
        active = rig.service.active
        assert active is not None
        blocked = 2 % len(active.plan.waypoints)
        target = active.plan.waypoints[blocked]
        region = BlockedRegion(x_m=target.x_m, y_m=target.y_m, radius_m=0.12, name="closed door")
        rig.start_bridge(SimFaults(blocked=[region]))
        assert rig.wait(lambda: len(rig.observed.kinds("loop_completed")) >= 2, 90.0)
        skipped = rig.observed.kinds("goal_skipped")
        assert skipped and all(int(e.data["seq"]) == blocked for e in skipped)
        assert skipped[0].data["attempts"] == 2  # first try + 1 retry
        assert rig.observed.kinds("goal_retry")
        alerts = [a for a in rig.observed.alerts if a.kind == "goal_skipped"]
        assert alerts and alerts[0].active and alerts[0].waypoint_index == blocked
        assert rig.wait(
            lambda: f"goal_skipped/{blocked}" in rig.service.status().active_alerts, 10.0
        )
        assert rig.wait(lambda: rig.service.patrol.state.value == "patrolling", 10.0)
    finally:
        rig.close()


def test_killing_the_bridge_pauses_with_an_alert_and_restarting_it_resumes(tmp_path: Path) -> None:
    with make_rig(tmp_path) as rig:
        service = rig.service
        assert rig.wait(lambda: len(rig.observed.kinds("goal_reached")) >= 3, 60.0)
        rig.kill_bridge()
        assert rig.wait(lambda: "bridge_lost" in service.status().active_alerts, 10.0)
        assert rig.wait(lambda: service.patrol.state.value == "paused", 10.0)
        assert rig.wait(
            lambda: any(a.kind == "bridge_lost" and a.active for a in rig.observed.alerts), 10.0
        )
        reached_before = len(rig.observed.kinds("goal_reached"))
        rig.start_bridge()
        assert rig.wait(lambda: bool(rig.observed.kinds("resumed")), 15.0)
        assert rig.wait(lambda: "bridge_lost" not in service.status().active_alerts, 5.0)
        # resumed at the waypoint nearest the robot, and goals flow again
        assert rig.wait(lambda: len(rig.observed.kinds("goal_reached")) > reached_before + 2, 60.0)
        last_sent = rig.observed.kinds("goal_sent")[-1]
        assert last_sent.data["plan_id"] == service.active.plan_id  # type: ignore[union-attr]


def test_a_silent_bridge_pauses_and_resumes_when_poses_return(tmp_path: Path) -> None:
    from fare_patrol.sim.faults import Silence

    faults = SimFaults(silences=[Silence(at_s=30.0, duration_s=60.0)])  # 3 s wall at 20x
    with make_rig(tmp_path, faults=faults) as rig:
        service = rig.service
        assert rig.wait(lambda: bool(rig.observed.kinds("bridge_lost")), 60.0)
        assert rig.wait(lambda: bool(rig.observed.kinds("bridge_back")), 60.0)
        assert rig.wait(lambda: service.patrol.state.value == "patrolling", 10.0)
        assert rig.wait(lambda: "bridge_lost" not in service.status().active_alerts, 5.0)


def test_lost_goals_and_statuses_are_resent_with_the_same_id_and_the_patrol_goes_on(
    tmp_path: Path,
) -> None:
    faults = SimFaults(seed=3, drop_incoming=0.2, drop_outgoing=0.05)
    with make_rig(tmp_path, faults=faults) as rig:
        service = rig.service
        assert rig.wait(lambda: len(rig.observed.kinds("loop_completed")) >= 1, 120.0)
        resent = rig.observed.kinds("goal_resent")
        assert resent, "a dropped goal must be re-sent, not left to its timeout"
        sent_ids = {e.data["goal_id"] for e in rig.observed.kinds("goal_sent")}
        assert {e.data["goal_id"] for e in resent} <= sent_ids  # the same ids, no new goals
        assert rig.wait(lambda: service.status().goals_resent >= len(resent), 10.0)
        assert rig.wait(lambda: service.patrol.state.value == "patrolling", 10.0)
