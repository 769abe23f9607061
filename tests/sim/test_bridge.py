"""sim.bridge in manual stepping mode over InMemoryBus: wire behaviour and every fault kind."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from fare_patrol.daemon.bus.memory import InMemoryBus, InMemoryHub
from fare_patrol.daemon.protocol import Cancel, Clock, Decoder, Goal, GoalStatus, Keys, RobotPose
from fare_patrol.sim.bridge import SimBridge, SimConfig
from fare_patrol.sim.faults import FaultConfigError, SimFaults, faults_from, load_faults
from tests.helpers.maps import ROOMS, ROOT, grid_of

KEYS = Keys("r1")


class Recorder:
    """The daemon side: decodes what the bridge publishes and tracks its liveliness."""

    def __init__(self, bus: InMemoryBus) -> None:
        self.poses: list[RobotPose] = []
        self.clocks: list[Clock] = []
        self.statuses: list[GoalStatus] = []
        self.alive: list[bool] = []
        pose, clock, status = Decoder(RobotPose), Decoder(Clock), Decoder(GoalStatus)
        bus.subscribe(KEYS.pose, lambda k, p: self.poses.append(pose.decode(p)))  # type: ignore[arg-type]
        bus.subscribe(KEYS.clock, lambda k, p: self.clocks.append(clock.decode(p)))  # type: ignore[arg-type]
        bus.subscribe(KEYS.status, lambda k, p: self.statuses.append(status.decode(p)))  # type: ignore[arg-type]
        bus.watch_liveliness(KEYS.alive_bridge, lambda k, alive: self.alive.append(alive))

    def states(self, goal_id: str) -> list[str]:
        return [s.state for s in self.statuses if s.goal_id == goal_id]


def make(
    faults: SimFaults | None = None, **config: object
) -> tuple[SimBridge, InMemoryBus, Recorder]:
    hub = InMemoryHub()
    daemon_bus = InMemoryBus(hub)
    recorder = Recorder(daemon_bus)
    bridge = SimBridge(
        InMemoryBus(hub),
        grid_of(ROOMS),
        "r1",
        SimConfig(manual=True, robot_radius_m=0.1, faults=faults or SimFaults(), **config),  # type: ignore[arg-type]
    )
    bridge.start()
    return bridge, daemon_bus, recorder


def goal(goal_id: str, x_m: float = 1.65, y_m: float = 0.25, yaw_rad: float = 0.0) -> bytes:
    return Goal(goal_id=goal_id, seq=0, plan_id="p", x_m=x_m, y_m=y_m, yaw_rad=yaw_rad).to_bytes()


def test_rates_lifecycle_and_token() -> None:
    bridge, bus, rec = make()
    assert rec.alive == [True]
    bridge.advance(1.0)
    # 20 Hz and 10 Hz of sim time: ticks 0, 0.05, ..., 1.0 (the first one at the first step)
    assert len(rec.poses) == 21 and len(rec.clocks) == 11
    assert rec.clocks[-1].sim_time_s == pytest.approx(1.0)
    assert [p.stamp_s for p in rec.poses[:4]] == pytest.approx([0.025, 0.05, 0.1, 0.15])
    bus.publish(KEYS.goal, goal("g1"))
    assert bridge.step_until(lambda: "reached" in rec.states("g1"), 60.0)
    assert rec.states("g1") == ["accepted", "active", "reached"]
    bridge.stop()
    assert rec.alive == [True, False]


def test_malformed_payloads_are_counted_and_the_sim_keeps_working() -> None:
    bridge, bus, rec = make()
    junk = [
        b"\x00\xff\x10random",
        b"{wrong json",
        json.dumps({"version": 1, "goal_id": "x"}).encode(),  # missing fields
        json.dumps({**json.loads(goal("v")), "version": 9}).encode(),
        b"[" * 200_000,  # huge
        b'{"version": 1, "goal_id": "n", "seq": 0, "plan_id": "p", "x_m": NaN, "y_m": 0, '
        b'"yaw_rad": 0}',
    ]
    for payload in junk:
        bus.publish(KEYS.goal, payload)
        bus.publish(KEYS.cancel, payload)
    stats = bridge.stats()
    assert stats["goal"]["rejected"] == {
        "not_json": 2,
        "invalid": 2,
        "wrong_version": 1,
        "oversized": 1,
    }
    # {"version": 1, "goal_id": "x"} is a valid Cancel (every Cancel field has a default)
    assert stats["rejected_total"] == 11
    bus.publish(KEYS.goal, goal("ok"))
    assert bridge.step_until(lambda: "reached" in rec.states("ok"), 60.0)


def test_cancel_and_preempt_over_the_wire() -> None:
    bridge, bus, rec = make()
    bus.publish(KEYS.goal, goal("a"))
    bridge.advance(0.5)
    bus.publish(KEYS.goal, goal("b", 0.6, 0.9))
    bridge.advance(0.1)
    bus.publish(KEYS.cancel, Cancel(goal_id="b", reason="stop").to_bytes())
    bridge.advance(0.1)
    assert rec.states("a") == ["accepted", "active", "canceled"]
    assert rec.states("b") == ["accepted", "active", "canceled"]
    assert rec.statuses[-1].reason == "stop"


def test_drop_and_delay_are_seeded_and_counted() -> None:
    faults = SimFaults(seed=3, drop_outgoing=0.5, delay_ms=100, delay_fraction=0.5)
    counts = []
    for _ in range(2):
        bridge, _, rec = make(faults)
        bridge.advance(10.0)
        counts.append(
            (len(rec.poses), bridge.stats()["dropped_outgoing"], bridge.stats()["delayed"])
        )
    assert counts[0] == counts[1]  # same seed, same run
    poses, dropped, delayed = counts[0]
    assert 0.35 < dropped / (poses + dropped) < 0.65
    assert delayed > 0
    bridge, bus, rec = make(SimFaults(drop_incoming=1.0))
    bus.publish(KEYS.goal, goal("lost"))
    bridge.advance(1.0)
    assert rec.states("lost") == [] and bridge.stats()["dropped_incoming"] == 1


def test_delay_holds_goals_back_in_sim_time() -> None:
    bridge, bus, rec = make(SimFaults(delay_ms=500))
    bus.publish(KEYS.goal, goal("late"))
    bridge.advance(0.4)
    assert rec.states("late") == []
    bridge.advance(0.7)  # handled at 0.5 s, its status held back 0.5 s more
    assert rec.states("late") == ["accepted", "active"]


def test_blocked_stall_silence_and_death() -> None:
    faults = SimFaults(
        blocked=[{"x_m": 1.65, "y_m": 0.25, "radius_m": 0.2, "name": "dock"}],  # type: ignore[list-item]
        stalls=[{"on_goal": 2, "duration_s": 3.0}],  # type: ignore[list-item]
        silences=[{"at_s": 1.0, "duration_s": 1.0}],  # type: ignore[list-item]
        deaths=[{"at_s": 30.0, "down_s": 2.0}],  # type: ignore[list-item]
    )
    bridge, bus, rec = make(faults)
    bus.publish(KEYS.goal, goal("blocked"))
    bridge.advance(0.1)
    assert rec.states("blocked") == ["accepted", "failed"]
    assert rec.statuses[-1].reason == "blocked: dock"
    bridge.advance(2.9)
    stamps = [p.stamp_s for p in rec.poses]
    assert not any(1.0 <= s < 2.0 for s in stamps) and any(s >= 2.0 for s in stamps)
    start = bridge.state
    bus.publish(KEYS.goal, goal("stalled", 1.0, 0.55))
    bridge.advance(2.9)
    moved = math.hypot(bridge.state.x_m - start.x_m, bridge.state.y_m - start.y_m)
    assert moved < 1e-9
    assert bridge.step_until(lambda: "reached" in rec.states("stalled"), 40.0)
    bridge.advance(30.1 - bridge.time_s)  # dead from 30 s on
    bus.publish(KEYS.goal, goal("during-death", 0.6, 0.9))
    bridge.advance(1.0)
    assert rec.alive == [True, False] and bridge.dead
    count = len(rec.poses)
    bridge.advance(0.5)
    assert len(rec.poses) == count
    assert rec.states("during-death") == []  # nobody was subscribed
    bridge.advance(1.0)
    assert rec.alive == [True, False, True] and not bridge.dead
    bus.publish(KEYS.goal, goal("after", 0.6, 0.9))
    assert bridge.step_until(lambda: "reached" in rec.states("after"), 30.0)


def test_fault_files_load_and_report_errors_in_one_line(tmp_path: Path) -> None:
    example = load_faults(ROOT / "configs" / "sim_faults.example.yaml")
    assert example.any and example.blocked[0].name == "loading-dock"
    assert not SimFaults().any
    bad = tmp_path / "f.yaml"
    for text, expect in [
        ("drop_outgoing: 2\n", "drop_outgoing: Input should be less than or equal to 1"),
        ("stalls: [{duration_s: 1}]\n", "stalls.0: Value error, give exactly one of"),
        ("dorp: 1\n", "dorp: Extra inputs are not permitted"),
        ("a: [\n", "not valid YAML"),
    ]:
        bad.write_text(text)
        with pytest.raises(FaultConfigError) as caught:
            load_faults(bad)
        assert expect in str(caught.value) and "\n" not in str(caught.value)
    with pytest.raises(FaultConfigError, match="cannot read"):
        load_faults(tmp_path / "missing.yaml")
    assert faults_from({}) == SimFaults()


def test_start_pose_near_a_wall_is_allowed_but_not_inside_one() -> None:
    from fare_patrol.planner.errors import StartNotNavigable
    from fare_patrol.planner.grid import Pose

    bridge, bus, rec = make(start=Pose(0.15, 0.55, 0.0))  # free cell, inside the inflated zone
    bus.publish(KEYS.goal, goal("back", 0.6, 0.9))
    assert bridge.step_until(lambda: "reached" in rec.states("back"), 30.0)
    with pytest.raises(StartNotNavigable):
        make(start=Pose(1.25, 1.0, 0.0))  # in the wall


def test_a_resent_goal_id_is_idempotent_and_reannounces_its_state() -> None:
    bridge, bus, rec = make()
    bus.publish(KEYS.goal, goal("g1"))
    bus.publish(KEYS.goal, goal("g1"))  # before it was planned: "accepted" again
    bridge.advance(0.5)
    bus.publish(KEYS.goal, goal("g1"))  # while driving: "active" again, not restarted
    assert rec.states("g1") == ["accepted", "accepted", "active", "active"]
    assert rec.statuses[-1].reason == rec.statuses[-2].reason  # the same path and prediction
    assert bridge.world.goal is not None and bridge.world.goal.started_s == 0.0
    assert bridge.step_until(lambda: "reached" in rec.states("g1"), 60.0)
    bus.publish(KEYS.goal, goal("g1"))  # after it finished: the final status again
    assert rec.states("g1")[-2:] == ["reached", "reached"]
    assert bridge.world.goal is None and bridge.world.goals_received == 1
    bus.publish(KEYS.goal, goal("g2", x_m=0.45))
    bus.publish(KEYS.goal, goal("g1"))  # a stale duplicate neither preempts nor restarts
    bridge.advance(0.1)
    assert rec.states("g2") == ["accepted", "active"] and rec.states("g1")[-1] == "reached"
    assert bridge.stats()["duplicate_goals"] == 4
