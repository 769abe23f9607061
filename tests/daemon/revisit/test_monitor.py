"""Revisit monitor: exact idleness figures on a hand-built plan, alerts, swap, persistence."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fare_patrol.daemon.clock import ManualClock
from fare_patrol.daemon.protocol import RobotPose
from fare_patrol.daemon.revisit import RevisitMonitor
from fare_patrol.daemon.revisit import snapshot as revisit_snapshot
from fare_patrol.planner.grid import Cell, OccupancyGrid, Pose
from fare_patrol.planner.types import PatrolPlan, PlanMetrics, PlanOptions, SensorModel, Waypoint
from fare_patrol.planner.visibility import sector_mask, seen_by_poses, visible_disk

RES_M = 0.1
SENSOR = SensorModel(math.radians(90.0), 0.8)


def make_grid() -> OccupancyGrid:
    """A 20 x 30 room (2 m x 3 m) with walls around and a wall stub in the middle."""
    occupancy = np.zeros((20, 30), dtype=np.int8)
    occupancy[0, :] = occupancy[-1, :] = 100
    occupancy[:, 0] = occupancy[:, -1] = 100
    occupancy[8:20, 15] = 100
    return OccupancyGrid(occupancy, RES_M, Pose(0.0, 0.0, 0.0), sha256="cd" * 32)


def centre(row: int, col: int) -> tuple[float, float]:
    """World position of a cell centre of make_grid()."""
    return ((col + 0.5) * RES_M, (20 - row - 0.5) * RES_M)


def make_plan(grid: OccupancyGrid, poses: list[tuple[float, float, float]]) -> PatrolPlan:
    waypoints = tuple(Waypoint(*p) for p in poses)
    seen = seen_by_poses(grid, [Pose(*p) for p in poses], SENSOR)
    path = np.array([p[:2] for p in poses] + [poses[0][:2]], dtype=np.float64)
    metrics = PlanMetrics(
        waypoint_count=len(poses),
        length_m=10.0,
        rotation_rad=0.0,
        revisit_time_s=100.0,
        coverage=0.5,
        seen_cells=int(seen.sum()),
        floor_cells=int(grid.free.sum()),
        compute_time_s=0.0,
    )
    return PatrolPlan(
        grid=grid,
        options=PlanOptions(sensor=SENSOR),
        start=Pose(*poses[0]),
        waypoints=waypoints,
        path_m=path,
        waypoint_path_index=tuple(range(len(poses))),
        seen=seen,
        metrics=metrics,
    )


WP0 = (*centre(10, 5), 0.0)  # left room, looking right (+x)
WP1 = (*centre(4, 22), -math.pi / 2)  # right part, looking down (-y)


def at(waypoint: tuple[float, float, float], stamp_s: float = 0.0) -> RobotPose:
    return RobotPose(stamp_s=stamp_s, x_m=waypoint[0], y_m=waypoint[1], yaw_rad=waypoint[2])


def monitor(clock: ManualClock, poses: list[tuple[float, float, float]] | None = None, **kw):  # type: ignore[no-untyped-def]
    grid = make_grid()
    plan = make_plan(grid, poses or [WP0, WP1])
    return RevisitMonitor(grid, plan, "p1", deadline_factor=1.5, clock=clock, robot_id="r1", **kw)


def test_idleness_grows_from_the_start_and_resets_when_seen() -> None:
    clock = ManualClock(1000.0)
    mon = monitor(clock)
    report = mon.report()
    assert report.waypoint_idleness_s == [0.0, 0.0] and report.average_idleness_s == 0.0
    assert (report.planned_revisit_s, report.deadline_s) == (100.0, 150.0)
    clock.advance(10.0)
    report = mon.report()
    assert report.waypoint_idleness_s == [10.0, 10.0]
    assert report.current_idleness_s == 10.0 and report.worst_idleness_s == 10.0
    assert report.average_idleness_s == pytest.approx(5.0)  # mean of a ramp 0 -> 10
    mon.on_pose(at(WP0))
    clock.advance(10.0)
    report = mon.report()
    assert report.waypoint_idleness_s == [10.0, 20.0]
    assert report.current_idleness_s == 20.0 and report.worst_idleness_s == 20.0
    # integral: waypoint 0 = 50 + 50, waypoint 1 = 200; over 2 waypoints x 20 s
    assert report.average_idleness_s == pytest.approx(300.0 / 40.0)
    assert mon.visits.tolist() == [1, 0]


def test_worst_keeps_the_maximum_ever() -> None:
    clock = ManualClock()
    mon = monitor(clock)
    clock.advance(30.0)
    mon.on_pose(at(WP0))
    mon.on_pose(at(WP1))
    clock.advance(5.0)
    report = mon.report()
    assert report.current_idleness_s == 5.0 and report.worst_idleness_s == 30.0
    assert mon.worst_idleness_s() == report.worst_idleness_s  # the status's cheap figure
    clock.advance(40.0)
    assert mon.worst_idleness_s() == mon.report().worst_idleness_s == 45.0


def test_overdue_alert_raised_once_then_cleared_with_the_same_id() -> None:
    clock = ManualClock()
    mon = monitor(clock)
    clock.advance(150.0)
    assert mon.check() == []  # idleness == deadline is not late
    clock.advance(1.0)
    raised = mon.check()
    assert [(a.kind, a.active, a.waypoint_index) for a in raised] == [
        ("waypoint_overdue", True, 0),
        ("waypoint_overdue", True, 1),
    ]
    assert mon.check() == []
    assert mon.report().overdue_waypoints == [0, 1]
    mon.on_pose(at(WP0))
    cleared = mon.check()
    assert [(a.active, a.waypoint_index) for a in cleared] == [(False, 0)]
    assert cleared[0].alert_id == raised[0].alert_id == "waypoint_overdue/p1/0"
    assert mon.active_alerts == ["waypoint_overdue/p1/1"]


def test_waypoint_seen_needs_position_and_heading_or_its_footprint() -> None:
    clock = ManualClock()
    mon = monitor(clock, xy_tolerance_m=0.25, yaw_tolerance_rad=0.35)
    clock.advance(10.0)
    # right place, facing away: not seen (the footprint is behind the camera)
    mon.on_pose(RobotPose(stamp_s=0.0, x_m=WP0[0], y_m=WP0[1], yaw_rad=math.pi))
    assert mon.report().waypoint_idleness_s == [10.0, 10.0]
    # 0.2 m off and 0.3 rad off: within tolerance
    mon.on_pose(RobotPose(stamp_s=0.0, x_m=WP0[0] - 0.2, y_m=WP0[1], yaw_rad=0.3))
    assert mon.report().waypoint_idleness_s == [0.0, 10.0]


def test_footprint_rule_alone() -> None:
    clock = ManualClock()
    mon = monitor(clock, xy_tolerance_m=0.0, yaw_tolerance_rad=0.0)
    clock.advance(10.0)
    # same cell, a hair off the waypoint: the pose rule fails, the footprint is all visible
    mon.on_pose(RobotPose(stamp_s=0.0, x_m=WP0[0] + 0.01, y_m=WP0[1], yaw_rad=0.01))
    assert mon.report().waypoint_idleness_s == [0.0, 10.0]


def test_cells_figures_over_the_plan_cells() -> None:
    clock = ManualClock()
    mon = monitor(clock)
    grid = mon.grid
    footprint0 = seen_by_poses(grid, [Pose(*WP0)], SENSOR)
    plan_cells = int(mon.plan.seen.sum())
    clock.advance(4.0)
    mon.on_pose(at(WP0))
    clock.advance(1.0)
    report = mon.report()
    assert report.cells_seen_fraction == pytest.approx(footprint0.sum() / plan_cells)
    assert report.cell_worst_idleness_s == 5.0
    share = footprint0.sum() / plan_cells
    assert report.cell_mean_idleness_s == pytest.approx(share * 1.0 + (1 - share) * 5.0)


def test_cell_idleness_is_a_copy_of_the_per_cell_times() -> None:
    """The heat map's source: last-seen times, the plan's cells and the cells seen so far,
    agreeing with the report's cell figures, and not the monitor's own arrays."""
    clock = ManualClock()
    mon = monitor(clock)
    footprint0 = seen_by_poses(mon.grid, [Pose(*WP0)], SENSOR).reshape(-1)
    clock.advance(4.0)
    mon.on_pose(at(WP0))
    clock.advance(1.0)
    cells = mon.cell_idleness()
    report = mon.report()
    assert cells.now_s == 5.0 and cells.deadline_s == mon.deadline_s
    assert (cells.in_plan == mon.plan.seen.reshape(-1)).all()
    seen_share = (cells.ever_seen & cells.in_plan).sum() / cells.in_plan.sum()
    assert seen_share == pytest.approx(report.cells_seen_fraction)
    assert seen_share == pytest.approx(footprint0.sum() / cells.in_plan.sum())
    idle = cells.now_s - cells.last_seen_s[cells.in_plan]
    assert idle.max() == report.cell_worst_idleness_s
    assert idle.mean() == pytest.approx(report.cell_mean_idleness_s)
    cells.last_seen_s[:] = -1.0  # a copy: the monitor is untouched
    assert mon.report().cell_worst_idleness_s == report.cell_worst_idleness_s


def test_bad_poses_are_ignored_and_counted() -> None:
    clock = ManualClock()
    mon = monitor(clock)
    clock.advance(5.0)
    mon.on_pose(RobotPose.model_construct(stamp_s=0.0, x_m=math.nan, y_m=1.0, yaw_rad=0.0))
    mon.on_pose(RobotPose.model_construct(stamp_s=0.0, x_m=1.0, y_m=math.inf, yaw_rad=0.0))
    mon.on_pose(RobotPose(stamp_s=0.0, x_m=-5.0, y_m=1.0, yaw_rad=0.0))
    mon.on_pose(RobotPose(stamp_s=0.0, x_m=1.0, y_m=2.05, yaw_rad=0.0))
    assert mon.ignored == {"non_finite": 2, "out_of_map": 2}
    assert mon.poses_used == 0 and mon.report().waypoint_idleness_s == [5.0, 5.0]


def test_standing_still_reuses_the_visible_set() -> None:
    clock = ManualClock()
    mon = monitor(clock)
    for _ in range(50):
        clock.advance(0.05)
        mon.on_pose(at(WP0))
    assert mon.visibility_computations == 1
    assert mon.report().waypoint_idleness_s[0] == 0.0
    mon.on_pose(RobotPose(stamp_s=0.0, x_m=WP0[0] + 0.3, y_m=WP0[1], yaw_rad=0.0))
    assert mon.visibility_computations == 2


def test_snapshot_restore_counts_downtime_as_idleness() -> None:
    clock = ManualClock()
    mon = monitor(clock)
    clock.advance(10.0)
    mon.on_pose(at(WP0))
    clock.advance(5.0)
    state = json.loads(json.dumps(mon.snapshot()))  # must survive JSON
    # the daemon restarts 20 s later on the same time line
    later = ManualClock(35.0)
    resumed = monitor(later)
    assert resumed.restore(state)
    report = resumed.report()
    assert report.waypoint_idleness_s == [25.0, 35.0]
    assert report.worst_idleness_s == 35.0
    assert report.cells_seen_fraction == mon.report().cells_seen_fraction


def test_restore_after_the_clock_restarted_keeps_the_ages() -> None:
    clock = ManualClock()
    mon = monitor(clock)
    clock.advance(10.0)
    mon.on_pose(at(WP0))
    clock.advance(5.0)
    state = mon.snapshot()
    resumed = monitor(ManualClock(2.0))  # a bridge clock that started again from 0
    assert resumed.restore(state)
    assert resumed.report().waypoint_idleness_s == [5.0, 15.0]


def test_restore_rejects_a_snapshot_of_another_map() -> None:
    clock = ManualClock()
    mon = monitor(clock)
    state = mon.snapshot()
    state["grid"]["rows"] = 99
    assert not mon.restore(state)
    assert not mon.restore({"version": 1})
    assert mon.ignored["bad_snapshot"] == 2


def test_swap_plan_keeps_cell_history_and_clears_alerts() -> None:
    clock = ManualClock()
    mon = monitor(clock)
    clock.advance(10.0)
    mon.on_pose(at(WP0))  # footprint of WP0 seen at t=10
    clock.advance(151.0)  # t=161: both overdue
    assert len(mon.check()) == 2
    wp2 = (*centre(15, 25), math.pi / 2)  # never looked at
    new_plan = make_plan(mon.grid, [WP0, wp2])
    mon.swap_plan(new_plan, "p2")
    alerts = mon.check()  # the old plan's alerts cleared, the new plan's raised at once
    assert [(a.alert_id, a.active) for a in alerts] == [
        ("waypoint_overdue/p1/0", False),
        ("waypoint_overdue/p1/1", False),
        ("waypoint_overdue/p2/0", True),
        ("waypoint_overdue/p2/1", True),
    ]
    report = mon.report()
    assert report.plan_id == "p2"
    # WP0 from its cells (seen at 10); wp2's footprint never seen: since the start (0)
    assert report.waypoint_idleness_s == [151.0, 161.0]


def test_swap_to_a_map_of_another_size_maps_cells_by_position() -> None:
    clock = ManualClock()
    mon = monitor(clock)
    clock.advance(10.0)
    mon.on_pose(at(WP0))
    clock.advance(5.0)
    bigger = np.zeros((20, 40), dtype=np.int8)
    bigger[:, :30] = mon.grid.occupancy
    bigger[0, :] = bigger[-1, :] = 100
    bigger[:, -1] = 100
    grid2 = OccupancyGrid(bigger, RES_M, Pose(0.0, 0.0, 0.0))
    mon.swap_plan(make_plan(grid2, [WP0, WP1]), "p3", grid2)
    assert mon.report().waypoint_idleness_s == [5.0, 15.0]


def test_sector_template_matches_the_exact_sector_mask() -> None:
    """The snapped fast path selects exactly visible_disk & sector_mask (plus the centre)."""
    rng = np.random.default_rng(3)
    occupancy = np.where(rng.random((40, 50)) < 0.12, 100, 0).astype(np.int8)
    grid = OccupancyGrid(occupancy, 0.05, Pose(-1.0, 0.5, 0.3))
    clock = ManualClock()
    for fov_deg in (60.0, 90.0, 180.0, 360.0):
        sensor = SensorModel(math.radians(fov_deg), 0.6)
        plan = make_plan(grid, [(0.0, 1.0, 0.0)])
        plan = PatrolPlan(
            grid=grid,
            options=PlanOptions(sensor=sensor),
            start=plan.start,
            waypoints=plan.waypoints,
            path_m=plan.path_m,
            waypoint_path_index=plan.waypoint_path_index,
            seen=plan.seen,
            metrics=plan.metrics,
        )
        mon = RevisitMonitor(grid, plan, "p", deadline_factor=1.5, clock=clock, robot_id="r1")
        for _ in range(40):
            row, col = int(rng.integers(0, 40)), int(rng.integers(0, 50))
            yaw = float(rng.uniform(-math.pi, math.pi))
            x_m, y_m = grid.cell_to_world(Cell(row, col))
            fast = np.sort(mon._sight_cells(x_m, y_m, yaw, snap=True))
            center = (row + 0.5, col + 0.5)
            window = visible_disk(grid.occupied, center, sensor.range_m / grid.resolution_m)
            mask = window.mask & sector_mask(window, center, grid.yaw_to_grid(yaw), sensor.fov_rad)
            mask[row - window.row0, col - window.col0] = window.mask[
                row - window.row0, col - window.col0
            ]
            rows, cols = np.nonzero(mask)
            exact = np.sort((rows + window.row0) * grid.cols + cols + window.col0)
            assert fast.tolist() == exact.tolist(), (fov_deg, row, col, yaw)


def test_cells_stay_seen_while_standing_still() -> None:
    clock = ManualClock()
    mon = monitor(clock)
    footprint = mon._sight_cells(*WP0, snap=True)
    for _ in range(40):
        clock.advance(0.05)
        mon.on_pose(at(WP0))
    clock.advance(1.0)
    assert mon.visibility_computations == 1
    mon.report()  # writes the lazily kept stamps
    idle = clock.now_s() - mon._cell_last[footprint]
    assert np.allclose(idle, 1.0)


@pytest.mark.parametrize("block", [3, 4])
def test_cell_history_is_persisted_per_block_conservatively(
    monkeypatch: pytest.MonkeyPatch, block: int
) -> None:
    clock = ManualClock()
    mon = monitor(clock)
    clock.advance(10.0)
    mon.on_pose(at(WP0))
    clock.advance(10.0)
    mon.on_pose(at(WP1))
    clock.advance(1.0)
    monkeypatch.setattr(revisit_snapshot, "snapshot_block", lambda grid: block)
    state = json.loads(json.dumps(mon.snapshot()))
    resumed = monitor(ManualClock(21.0))
    assert resumed.restore(state)
    before, after = mon._cell_last, resumed._cell_last
    assert (resumed._cell_ever == mon._cell_ever).all()
    assert (after <= before).all()  # never younger than it was: idleness not understated
    seen = mon._cell_ever
    assert set(np.unique(after[seen]).tolist()) <= {10.0, 20.0}
    assert resumed.report().cell_worst_idleness_s == mon.report().cell_worst_idleness_s
