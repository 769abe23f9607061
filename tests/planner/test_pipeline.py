"""plan_patrol end to end on hand-drawn maps: reachability, determinism, metric agreement."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from fare_patrol.planner.errors import PlanningCancelled, StartNotNavigable
from fare_patrol.planner.grid import Cell, Pose
from fare_patrol.planner.map_io import load_map, save_map
from fare_patrol.planner.metrics import evaluate_plan
from fare_patrol.planner.paths import segment_cells
from fare_patrol.planner.pipeline import plan_patrol
from fare_patrol.planner.plan_io import write_plan
from fare_patrol.planner.types import PlanOptions, SensorModel
from tests.helpers.maps import shared_map, two_rooms

OPTIONS = PlanOptions(sensor=SensorModel.from_degrees(90.0, 3.0))


def test_two_rooms_plan_is_valid() -> None:
    grid = two_rooms()
    plan = plan_patrol(grid, OPTIONS)
    from fare_patrol.planner.free_space import compute_free_space

    free = compute_free_space(grid, OPTIONS.robot.radius_m, OPTIONS.start)
    assert plan.metrics.coverage >= 0.95
    cols = []
    for wp in plan.waypoints:
        cell = grid.world_to_cell((wp.x_m, wp.y_m))
        assert free.reachable[cell]
        cols.append(cell.col)
    assert min(cols) < 81 < max(cols)  # both rooms are visited
    # the driven path never enters a non-reachable cell
    rc = [grid.world_to_cell(tuple(p)) for p in plan.path_m]
    for a, b in itertools.pairwise(rc):
        rows, cols_ = segment_cells(a, b)
        assert free.reachable[rows, cols_].all()
    assert np.allclose(plan.path_m[0], plan.path_m[-1])
    assert len(plan.waypoint_path_index) == len(plan.waypoints)
    for k, index in enumerate(plan.waypoint_path_index):
        assert np.allclose(plan.path_m[index], [plan.waypoints[k].x_m, plan.waypoints[k].y_m])
    assert plan.metrics.revisit_time_s == pytest.approx(
        plan.metrics.length_m / 0.3 + plan.metrics.rotation_rad / 0.52
    )


def test_first_waypoint_is_nearest_the_start() -> None:
    grid = two_rooms()
    start = Pose(*grid.cell_to_world(Cell(32, 150)), 0.0)
    plan = plan_patrol(grid, PlanOptions(sensor=OPTIONS.sensor, start=start))
    first = plan.waypoints[0]
    assert grid.world_to_cell((first.x_m, first.y_m)).col > 82
    assert plan.start == start


def test_same_seed_same_plan() -> None:
    grid = two_rooms()
    a = plan_patrol(grid, OPTIONS)
    b = plan_patrol(grid, OPTIONS)
    assert a.waypoints == b.waypoints
    assert np.array_equal(a.path_m, b.path_m)


def test_errors_are_typed() -> None:
    grid = two_rooms()
    with pytest.raises(StartNotNavigable):
        plan_patrol(grid, PlanOptions(start=Pose(-1.0 + 0.02, 2.02, 0.0)))
    with pytest.raises(PlanningCancelled):
        plan_patrol(grid, OPTIONS, should_stop=lambda: True)


def test_evaluate_plan_agrees_with_the_planner(tmp_path: Path) -> None:
    grid = two_rooms()
    yaml_path = save_map(grid, tmp_path / "rooms.yaml")
    loaded = load_map(yaml_path)
    plan = plan_patrol(loaded, OPTIONS)
    out = write_plan(plan, tmp_path / "plan.json", map_path=yaml_path)
    again = evaluate_plan(out)
    assert again.seen_cells == plan.metrics.seen_cells
    assert again.floor_cells == plan.metrics.floor_cells
    assert again.length_m == pytest.approx(plan.metrics.length_m)
    assert again.rotation_rad == pytest.approx(plan.metrics.rotation_rad)


@pytest.mark.slow
@pytest.mark.parametrize("fov_deg", [90.0, 120.0])
def test_house_plan(fov_deg: float) -> None:
    grid = load_map(shared_map("house"))
    plan = plan_patrol(grid, PlanOptions(sensor=SensorModel.from_degrees(fov_deg, 5.0)))
    assert plan.metrics.coverage >= 0.95
    assert plan.metrics.revisit_time_s < 400.0  # the published implementation's figure


@pytest.mark.slow
def test_warehouse_plan() -> None:
    grid = load_map(shared_map("warehouse"))
    plan = plan_patrol(grid, PlanOptions())
    assert plan.metrics.coverage >= 0.95


def test_initial_order_is_validated_and_used() -> None:
    from fare_patrol.planner.free_space import compute_free_space
    from fare_patrol.planner.pipeline import plan_from_viewpoints
    from fare_patrol.planner.selection import select_viewpoints

    grid = two_rooms()
    free = compute_free_space(grid, OPTIONS.robot.radius_m, OPTIONS.start)
    sel = select_viewpoints(free, OPTIONS)
    assert sel.initial_order is not None
    with pytest.raises(ValueError, match="permutation"):
        plan_from_viewpoints(free, sel.viewpoints, OPTIONS, initial_order=[0, 0])
    hinted = plan_from_viewpoints(free, sel.viewpoints, OPTIONS, initial_order=sel.initial_order)
    plain = plan_from_viewpoints(free, sel.viewpoints, OPTIONS)
    assert len(hinted.waypoints) == len(plain.waypoints)
    # one more construction can only help the ordering's own estimate of the loop
    assert hinted.metrics.revisit_time_s <= plain.metrics.revisit_time_s * 1.02


def test_plan_patrol_hands_the_selection_loop_to_the_ordering(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from fare_patrol.planner import ordering

    seen: list[object] = []
    real = ordering.order_tour

    def spy(*args: object, **kwargs: object) -> ordering.Tour:
        seen.append(kwargs.get("initial"))
        return real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(ordering, "order_tour", spy)
    plan = plan_patrol(two_rooms(), OPTIONS)
    # the last call is the ordering stage's (the selection's refinement orders on its own)
    assert seen and seen[-1] is not None
    assert sorted(seen[-1]) == list(range(len(plan.waypoints)))  # type: ignore[call-overload]
