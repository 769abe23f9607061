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

    def on_pose(self, pose: RobotPose, topic: str | None) -> None:
        self.poses.append((pose, topic))

    def on_status(self, status: GoalStatus, topic: str | None) -> None:
        self.statuses.append((status, topic))

    def on_presence(self, alive: bool) -> None:
        self.presence.append(alive)


class Out:
    def __init__(self, bus: InMemoryBus) -> None:
        self.bus = bus
        self.sent: list[tuple[str, BaseModel]] = []

    def publish(self, key: str, message: Message, stamp_s: float | None) -> None:
        self.bus.publish(key, message.to_bytes())
        self.sent.append((key, message))

    def record(self, key: str, message: BaseModel, stamp_s: float | None) -> None:
        self.sent.append((key, message))


def test_the_fare_bridge_decodes_reports_and_sends_goals() -> None:
    hub = InMemoryHub()
    robot = InMemoryBus(hub)
    goals: list[bytes] = []
    robot.subscribe(KEYS.goal, lambda _k, p: goals.append(p))
    token = robot.declare_token(KEYS.alive_bridge)
    sink, wall = Sink(), ManualClock()
    clock = BridgeClock(wall=wall)
    bridge = FareBridge(InMemoryBus(hub), KEYS, Out(InMemoryBus(hub)))
    bridge.open(sink, clock)
    assert sink.presence == [True]  # a token already there counts (liveliness history)
    pose = RobotPose(stamp_s=3.0, x_m=1.0, y_m=2.0, yaw_rad=0.5)
    robot.publish(KEYS.pose, pose.to_bytes())
    robot.publish(KEYS.status, GoalStatus(goal_id="g", state="active").to_bytes())
    robot.publish(KEYS.clock, Clock(sim_time_s=40.0, time_scale=2.0).to_bytes())
    robot.publish(KEYS.pose, b"{broken")
    assert sink.poses == [(pose, KEYS.pose)] and sink.statuses[0][1] == KEYS.status
    assert clock.synced and clock.now_s() == 40.0
    assert bridge.counters()["pose"].rejected_total == 1
    goal = Goal(goal_id="g2", seq=0, plan_id="p", x_m=0.0, y_m=0.0, yaw_rad=0.0)
    bridge.send_goal(goal)
    bridge.cancel(Cancel(goal_id="g2"))
    assert [Goal.model_validate_json(g) for g in goals] == [goal]
    token.undeclare()
    assert sink.presence == [True, False]
    bridge.close()
    robot.publish(KEYS.pose, pose.to_bytes())
    assert len(sink.poses) == 1  # closed: nothing more reaches the sink
