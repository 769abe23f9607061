"""sim.bridge with keepout (``SimConfig.keepout``): the simulated robot plans its own paths
around a keepout area, never through it, and refuses a goal inside one."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from fare_patrol.daemon.bus.memory import InMemoryBus, InMemoryHub
from fare_patrol.daemon.protocol import Decoder, Goal, GoalStatus, Keys, RobotPose
from fare_patrol.planner.grid import Pose
from fare_patrol.planner.polygons import polygon_cells
from fare_patrol.sim.bridge import SimBridge, SimConfig
from tests.helpers.maps import KEEPOUT_LANE, keepout_room

KEYS = Keys("r1")
RADIUS_M = 0.15
START = Pose(1.0, 4.5, 0.0)  # west of the lane, well above its 1.6 m gap
GOAL = (9.0, 4.5)  # east of it


def _drive(keepout: np.ndarray | None) -> tuple[list[RobotPose], list[str]]:
    hub = InMemoryHub()
    bus = InMemoryBus(hub)
    poses: list[RobotPose] = []
    states: list[str] = []
    pose_decoder, status_decoder = Decoder(RobotPose), Decoder(GoalStatus)
    bus.subscribe(KEYS.pose, lambda _k, p: poses.append(pose_decoder.decode(p)))  # type: ignore[arg-type]
    bus.subscribe(KEYS.status, lambda _k, p: states.append(status_decoder.decode(p).state))  # type: ignore[union-attr]
    config = SimConfig(manual=True, robot_radius_m=RADIUS_M, start=START, keepout=keepout)
    bridge = SimBridge(InMemoryBus(hub), keepout_room(), "r1", config).start()
    goal = Goal(goal_id="g1", seq=0, plan_id="p", x_m=GOAL[0], y_m=GOAL[1], yaw_rad=0.0)
    bus.publish(KEYS.goal, goal.to_bytes())
    for _ in range(400):
        bridge.advance(1.0)
        if states and states[-1] in ("reached", "failed"):
            break
    bridge.stop()
    return poses, states


def _lane() -> np.ndarray:
    return polygon_cells(keepout_room(), [tuple(p) for p in KEEPOUT_LANE])


def _closest_m(poses: list[RobotPose], lane: np.ndarray) -> float:
    grid = keepout_room()
    distance = ndimage.distance_transform_edt(~lane) * grid.resolution_m
    return min(float(distance[grid.world_to_cell((p.x_m, p.y_m))]) for p in poses)


def test_without_keepout_the_robot_drives_straight_through_the_lane() -> None:
    poses, states = _drive(None)
    assert states[-1] == "reached"
    assert _closest_m(poses, _lane()) == 0.0  # the check can fail


def test_with_keepout_the_robot_drives_around_the_lane() -> None:
    lane = _lane()
    poses, states = _drive(lane)
    assert states[-1] == "reached"
    # every reported pose keeps the robot radius off every lane cell centre (less the half
    # cell the follower may cut a corner by)
    assert _closest_m(poses, lane) >= RADIUS_M - 0.05
    assert min(p.y_m for p in poses) < 1.6  # it went through the gap at the bottom


def test_a_goal_inside_keepout_fails_and_a_wrong_mask_is_refused() -> None:
    hub = InMemoryHub()
    bus = InMemoryBus(hub)
    states: list[GoalStatus] = []
    decoder = Decoder(GoalStatus)
    bus.subscribe(KEYS.status, lambda _k, p: states.append(decoder.decode(p)))  # type: ignore[arg-type]
    config = SimConfig(manual=True, robot_radius_m=RADIUS_M, start=START, keepout=_lane())
    bridge = SimBridge(InMemoryBus(hub), keepout_room(), "r1", config).start()
    goal = Goal(goal_id="g1", seq=0, plan_id="p", x_m=5.0, y_m=4.0, yaw_rad=0.0)
    bus.publish(KEYS.goal, goal.to_bytes())
    bridge.advance(1.0)
    bridge.stop()
    assert states[-1].state == "failed"
    with pytest.raises(ValueError, match="keepout has shape"):
        SimBridge(InMemoryBus(hub), keepout_room(), "r1", SimConfig(keepout=np.zeros((3, 3), bool)))
