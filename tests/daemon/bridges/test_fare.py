"""daemon.bridges.fare: the fare protocol behind the MotionBridge seam (InMemoryBus)."""

from __future__ import annotations

from pydantic import BaseModel

from fare_patrol.daemon.bridges.fare import FareBridge
from fare_patrol.daemon.bus.memory import InMemoryBus, InMemoryHub
from fare_patrol.daemon.clock import BridgeClock, ManualClock
from fare_patrol.daemon.protocol import Cancel, Clock, Goal, GoalStatus, Keys, Message, RobotPose

KEYS = Keys("b1")


class Sink:
    def __init__(self) -> None:
        self.poses: list[tuple[RobotPose, str | None]] = []
        self.statuses: list[tuple[GoalStatus, str | None]] = []
        self.presence: list[bool] = []
        self.conflicts: list[str] = []

    def on_pose(self, pose: RobotPose, topic: str | None) -> None:
        self.poses.append((pose, topic))

    def on_status(self, status: GoalStatus, topic: str | None) -> None:
        self.statuses.append((status, topic))

    def on_presence(self, alive: bool) -> None:
        self.presence.append(alive)

    def on_conflict(self, detail: str) -> None:
        self.conflicts.append(detail)


class Out:
    def __init__(self, bus: InMemoryBus) -> None:
        self.bus = bus
        self.sent: list[tuple[str, BaseModel]] = []

    def publish(self, key: str, message: Message, stamp_s: float | None) -> None:
        self.bus.publish(key, message.to_bytes())
        self.sent.append((key, message))

    def record(self, key: str, message: BaseModel, stamp_s: float | None) -> None:
        self.sent.append((key, message))


def opened(hub: InMemoryHub) -> tuple[FareBridge, Sink, ManualClock, BridgeClock]:
    sink, wall = Sink(), ManualClock()
    clock = BridgeClock(wall=wall)
    bridge = FareBridge(InMemoryBus(hub), KEYS, Out(InMemoryBus(hub)), wall)
    bridge.open(sink, clock)
    return bridge, sink, wall, clock


def goal(goal_id: str) -> Goal:
    return Goal(goal_id=goal_id, seq=0, plan_id="p", x_m=0.0, y_m=0.0, yaw_rad=0.0)


def test_the_fare_bridge_decodes_reports_and_sends_goals() -> None:
    hub = InMemoryHub()
    robot = InMemoryBus(hub)
    goals: list[bytes] = []
    robot.subscribe(KEYS.goal, lambda _k, p: goals.append(p))
    token = robot.declare_token(KEYS.alive_bridge)
    bridge, sink, _wall, clock = opened(hub)
    assert sink.presence == [True]  # a token already there counts (liveliness history)
    bridge.send_goal(goal("g"))
    bridge.cancel(Cancel(goal_id="g"))
    assert [Goal.model_validate_json(g) for g in goals] == [goal("g")]
    pose = RobotPose(stamp_s=3.0, x_m=1.0, y_m=2.0, yaw_rad=0.5, session="s1")
    robot.publish(KEYS.pose, pose.to_bytes())
    robot.publish(KEYS.status, GoalStatus(goal_id="g", state="active", session="s1").to_bytes())
    robot.publish(KEYS.clock, Clock(sim_time_s=40.0, time_scale=2.0, session="s1").to_bytes())
    robot.publish(KEYS.pose, b"{broken")
    assert sink.poses == [(pose, KEYS.pose)] and sink.statuses[0][1] == KEYS.status
    assert clock.synced and clock.now_s() == 40.0 and bridge.followed_run == "s1"
    assert bridge.counters()["pose"].rejected_total == 1
    token.undeclare()
    assert sink.presence == [True, False]
    bridge.close()
    robot.publish(KEYS.pose, pose.to_bytes())
    assert len(sink.poses) == 1  # closed: nothing more reaches the sink


def test_statuses_count_only_for_goals_sent_and_from_the_run_that_took_them() -> None:
    hub = InMemoryHub()
    robot = InMemoryBus(hub)
    bridge, sink, wall, _clock = opened(hub)
    for index in range(1000):  # a flood for goals never sent costs a lookup each, no memory
        robot.publish(KEYS.status, GoalStatus(goal_id=f"x{index}", state="failed").to_bytes())
    assert sink.statuses == [] and bridge.refused.rejected["unknown_goal"] == 1000
    bridge.send_goal(goal("g1"))
    robot.publish(KEYS.status, GoalStatus(goal_id="g1", state="accepted", session="a").to_bytes())
    wall.advance(5.0)  # run "a" went quiet: run "b" takes over (a restart) ...
    robot.publish(KEYS.pose, RobotPose(stamp_s=1, x_m=0, y_m=0, yaw_rad=0, session="b").to_bytes())
    # ... but g1 was taken by run "a": "b" may not fail it
    robot.publish(KEYS.status, GoalStatus(goal_id="g1", state="failed", session="b").to_bytes())
    assert [status.state for status, _ in sink.statuses] == ["accepted"]
    assert bridge.refused.rejected["foreign_session"] == 1


def test_a_second_bridge_for_the_robot_is_refused_and_reported_while_the_first_lives() -> None:
    hub = InMemoryHub()
    robot = InMemoryBus(hub)
    bridge, sink, wall, clock = opened(hub)
    robot.publish(KEYS.clock, Clock(sim_time_s=100.0, session="first").to_bytes())
    wall.advance(0.1)
    robot.publish(KEYS.clock, Clock(sim_time_s=5.0e6, session="second").to_bytes())
    robot.publish(
        KEYS.pose, RobotPose(stamp_s=9, x_m=5, y_m=5, yaw_rad=0, session="second").to_bytes()
    )
    assert clock.now_s() == 100.0 + 0.1 and sink.poses == []
    assert bridge.refused.rejected["conflict"] == 2 and len(sink.conflicts) == 1
    assert "first" in sink.conflicts[0] and "second" in sink.conflicts[0]


def test_the_clock_refuses_stale_and_jumping_samples_of_one_run() -> None:
    hub = InMemoryHub()
    robot = InMemoryBus(hub)
    bridge, _sink, wall, clock = opened(hub)
    robot.publish(KEYS.clock, Clock(sim_time_s=10_285.0, session="s").to_bytes())
    wall.advance(0.1)
    robot.publish(KEYS.clock, Clock(sim_time_s=300.0, session="s").to_bytes())  # stale
    robot.publish(KEYS.clock, Clock(sim_time_s=20_649.0, session="s").to_bytes())  # a jump
    robot.publish(KEYS.clock, b'{"sim_time_s": 10300, "time_scale": 1e6, "session": "s"}')
    assert clock.now_s() == 10_285.0 + 0.1
    assert bridge.refused.rejected["clock"] == 2  # stale and jump
    assert bridge.counters()["clock"].rejected_total == 1  # time_scale 1e6: out of bounds
