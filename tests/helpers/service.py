"""A PatrolService over the InMemoryBus with a hand-driven fake bridge and a manual clock."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fare_patrol.daemon.bus.memory import InMemoryBus, InMemoryHub
from fare_patrol.daemon.clock import ManualClock
from fare_patrol.daemon.config import DaemonConfig, config_from_mapping
from fare_patrol.daemon.protocol import Goal, GoalStatus, Keys, RobotPose
from fare_patrol.daemon.service.service import PatrolService
from fare_patrol.planner.map_io import save_map
from tests.helpers.maps import room_grid

KEYS = Keys("u1")


def make_config(tmp_path: Path, **overrides: Any) -> DaemonConfig:
    map_path = (
        save_map(room_grid(), tmp_path / "maps" / "room.yaml")
        if not (tmp_path / "maps" / "room.yaml").exists()
        else tmp_path / "maps" / "room.yaml"
    )
    data: dict[str, Any] = {
        "robot_id": "u1",
        "map": str(map_path),
        "sensor": {"range_m": 2.5},
        "planner": {"time_budget_s": 0.2, "heading_step_deg": 30.0},
        "logging": {"enabled": False},
        "state_dir": str(tmp_path / "state"),
        "bridge": {"lost_after_s": 5.0, "lost_after_wall_s": 0.0, "use_bridge_clock": False},
        **overrides,
    }
    return config_from_mapping(data, "<test>", tmp_path)


class FakeBridge:
    """The robot side: records goals, publishes poses and statuses of one session."""

    def __init__(self, hub: InMemoryHub) -> None:
        self.bus = InMemoryBus(hub)
        self.goals: list[Goal] = []
        self.bus.subscribe(KEYS.goal, lambda _k, p: self.goals.append(Goal.model_validate_json(p)))
        self.token = self.bus.declare_token(KEYS.alive_bridge)

    def pose(self, x: float, y: float, stamp_s: float) -> None:
        pose = RobotPose(stamp_s=stamp_s, x_m=x, y_m=y, yaw_rad=0.0)
        self.bus.publish(KEYS.pose, pose.to_bytes())

    def reach(self, stamp_s: float) -> None:
        goal = self.goals[-1]
        self.pose(goal.x_m, goal.y_m, stamp_s)
        status = GoalStatus(goal_id=goal.goal_id, state="reached", stamp_s=stamp_s)
        self.bus.publish(KEYS.status, status.to_bytes())


def reach_goals(service: PatrolService, bridge: FakeBridge, clock: ManualClock, count: int) -> None:
    """``count`` goals reached one after another, 5 s of clock apart, each handled at once."""
    for _ in range(count):
        clock.advance(5.0)
        bridge.reach(clock.now_s())
        service.pump()


def patrolled(
    tmp_path: Path, hub: InMemoryHub, clock: ManualClock, *, extra_goals: int
) -> tuple[PatrolService, FakeBridge]:
    """A started service on ``hub`` whose fake bridge reached a goal per waypoint (one loop)
    and ``extra_goals`` more."""
    service = PatrolService(make_config(tmp_path), bus=InMemoryBus(hub), clock=clock)
    bridge = FakeBridge(hub)
    service.start()
    bridge.pose(0.5, 0.5, 0.0)
    service.pump()
    reach_goals(service, bridge, clock, len(service.active.plan.waypoints) + extra_goals)
    return service, bridge
