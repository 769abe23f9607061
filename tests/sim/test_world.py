"""sim.world on tiny hand-drawn maps: lifecycle, failures with reasons, never through a wall."""

from __future__ import annotations

import math

import pytest

from fare_patrol.daemon.protocol import GoalStatus
from fare_patrol.planner.free_space import compute_free_space
from fare_patrol.planner.grid import OCCUPIED
from fare_patrol.sim.kinematics import RobotState
from fare_patrol.sim.world import GoalRequest, World, is_free_cell
from tests.helpers.maps import ROOMS, grid_of


# 0.1 m cells; '#' wall, '?' unknown, '.' free. Two rooms joined by a door in the middle wall,
# and a sealed room at the right.
@pytest.fixture
def world() -> World:
    grid = grid_of(ROOMS)
    free_space = compute_free_space(grid, 0.1)
    return World(grid, free_space.traversable, RobotState(0.35, 0.55, 0.0), dt_s=0.02)


def run(world: World, max_sim_s: float = 120.0) -> tuple[list[GoalStatus], list[RobotState]]:
    events: list[GoalStatus] = []
    poses = [world.state]
    for _ in range(int(max_sim_s / world.dt_s)):
        events.extend(world.step())
        poses.append(world.state)
        if events and events[-1].state in ("reached", "failed", "canceled"):
            break
    return events, poses


def test_reaches_goal_in_the_next_room_through_the_door(world: World) -> None:
    events = world.submit(GoalRequest("g1", 1.65, 0.25, math.pi / 2))
    assert [e.state for e in events] == ["accepted", "active"]
    assert world.goal is not None
    predicted = world.goal.predicted_s
    finished, poses = run(world)
    assert [e.state for e in finished] == ["reached"]
    assert finished[0].stamp_s == pytest.approx(predicted, rel=0.10)
    assert all(is_free_cell(world.grid, p.x_m, p.y_m) for p in poses)
    assert math.hypot(world.state.x_m - 1.65, world.state.y_m - 0.25) < 0.1


@pytest.mark.parametrize(
    ("x_m", "y_m", "reason"),
    [
        (5.0, 0.5, "goal outside the map"),
        (1.25, 1.0, "goal inside an obstacle"),
        (2.25, 0.15, "goal in unknown space"),
        (2.25, 0.65, "unreachable"),  # the sealed room
    ],
)
def test_bad_goals_fail_with_a_reason(world: World, x_m: float, y_m: float, reason: str) -> None:
    events = world.submit(GoalRequest("bad", x_m, y_m, 0.0, xy_tolerance_m=0.05))
    assert [e.state for e in events] == ["accepted", "failed"]
    assert events[-1].reason.startswith(reason)
    assert world.goal is None
    assert world.step() == []  # nothing active


def test_goal_next_to_a_wall_is_too_close_for_a_wide_robot() -> None:
    grid = grid_of(ROOMS)
    wide = World(grid, compute_free_space(grid, 0.3).traversable, RobotState(0.55, 0.55, 0.0))
    events = wide.submit(GoalRequest("edge", 0.15, 0.55, 0.0, xy_tolerance_m=0.05))
    assert events[-1].state == "failed"
    assert events[-1].reason.startswith("goal too close to an obstacle")


def test_new_goal_preempts_and_cancel_stops(world: World) -> None:
    world.submit(GoalRequest("g1", 1.65, 0.25, 0.0))
    world.step()
    events = world.submit(GoalRequest("g2", 0.6, 0.9, 0.0))
    assert [(e.goal_id, e.state) for e in events] == [
        ("g1", "canceled"),
        ("g2", "accepted"),
        ("g2", "active"),
    ]
    assert events[0].reason == "preempted by g2"
    assert world.cancel("other") == []
    canceled = world.cancel(None, "operator")
    assert [(e.goal_id, e.state, e.reason) for e in canceled] == [("g2", "canceled", "operator")]
    for _ in range(200):
        world.step()
    assert world.state.v_mps == 0.0


def test_blocked_goals_and_stalls(world: World) -> None:
    world.blocked = lambda x, y: "dock" if x < 0.5 else None
    events = world.submit(GoalRequest("b", 0.35, 0.9, 0.0))
    assert events[-1].reason == "blocked: dock"
    world.submit(GoalRequest("g", 1.0, 0.55, 0.0))
    world.stall(2.0)
    start = world.state
    for _ in range(int(2.0 / world.dt_s) - 1):
        world.step()
    assert (world.state.x_m, world.state.y_m) == (start.x_m, start.y_m)
    finished, _ = run(world)
    assert finished[-1].state == "reached"


def test_wall_check_stops_the_robot_instead_of_passing(world: World) -> None:
    # drive a follower straight at the wall by hand: the world refuses the step
    from fare_patrol.sim.kinematics import PathFollower

    world.submit(GoalRequest("g", 1.0, 0.55, 0.0))
    assert world.goal is not None
    world.goal.follower = PathFollower([(0.35, 0.55), (0.35, 2.0)], 0.0, 0.0, world.limits)
    finished, poses = run(world)
    assert finished[-1].state == "failed"
    assert finished[-1].reason.startswith("collision avoided")
    assert world.collisions_avoided == 1
    assert all(world.cell_state(p.x_m, p.y_m) != OCCUPIED for p in poses)


def test_timeout_fails_a_goal_that_takes_too_long(world: World) -> None:
    world.timeout_factor, world.timeout_margin_s = 0.1, 0.0
    world.submit(GoalRequest("slow", 1.65, 0.25, 0.0))
    finished, _ = run(world)
    assert finished[-1].reason.startswith("timeout")


def test_a_goal_preempted_before_it_was_planned_is_canceled_too(world: World) -> None:
    first = world.accept(GoalRequest("a", 1.65, 0.25, 0.0))
    second = world.accept(GoalRequest("b", 0.6, 0.9, 0.0))
    assert [(e.goal_id, e.state) for e in first + second] == [
        ("a", "accepted"),
        ("a", "canceled"),
        ("b", "accepted"),
    ]
    assert [(e.goal_id, e.state) for e in world.activate()] == [("b", "active")]
    assert world.activate() == []
