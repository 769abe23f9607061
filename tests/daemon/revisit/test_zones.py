"""Zones in the revisit monitor: exact per-zone figures on a hand-built zoned plan, the robust
quantile, ``zone_overdue`` alerts against the zone's own deadline, swaps and switches."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from fare_patrol.daemon.clock import ManualClock
from fare_patrol.daemon.protocol import RevisitReport, RobotPose
from fare_patrol.daemon.revisit import RevisitMonitor
from fare_patrol.daemon.revisit.zones import ZoneWatch
from fare_patrol.planner.grid import OccupancyGrid, Pose
from fare_patrol.planner.types import (
    PatrolPlan,
    PlanMetrics,
    PlanOptions,
    SensorModel,
    Waypoint,
    ZoneMetrics,
)
from fare_patrol.planner.visibility import seen_by_poses
from fare_patrol.planner.zones import ZonePlan, ZoneSpec, zone_map_from_cells

RES_M = 0.1
SENSOR = SensorModel(math.radians(90.0), 0.8)


def make_grid() -> OccupancyGrid:
    """A 20 x 40 hall (2 m x 4 m): walls around, a wall across the middle with a door."""
    occupancy = np.zeros((20, 40), dtype=np.int8)
    occupancy[0, :] = occupancy[-1, :] = 100
    occupancy[:, 0] = occupancy[:, -1] = 100
    occupancy[:, 20] = 100
    occupancy[8:12, 20] = 0  # the door
    return OccupancyGrid(occupancy, RES_M, Pose(0.0, 0.0, 0.0), sha256="ab" * 32)


def centre(row: int, col: int) -> tuple[float, float]:
    return ((col + 0.5) * RES_M, (20 - row - 0.5) * RES_M)


WEST = (*centre(10, 5), 0.0)  # looking east (+x), in the west half
EAST = (*centre(10, 34), math.pi)  # looking west, in the east half


def make_plan(
    grid: OccupancyGrid, hot_deadline_s: float | None = 30.0, name: str = "hot"
) -> PatrolPlan:
    """Two waypoints; zone ``name`` = the east half (deadline), ``cold`` = the west half."""
    poses = [WEST, EAST]
    seen = seen_by_poses(grid, [Pose(*p) for p in poses], SENSOR)
    east = np.zeros(grid.shape, dtype=bool)
    east[1:-1, 21:-1] = True
    west = np.zeros(grid.shape, dtype=bool)
    west[1:-1, 1:20] = True
    zone_map = zone_map_from_cells(
        grid.shape,
        [
            (ZoneSpec(name, "zone", revisit_deadline_s=hot_deadline_s), east),
            (ZoneSpec("cold", "zone"), west),
        ],
    )
    figures = tuple(
        ZoneMetrics(zone, deadline, 1.0, 100, 80, worst, worst, None, 0.0, 1)
        for zone, deadline, worst in ((name, hot_deadline_s, 20.0), ("cold", None, 40.0))
    )
    metrics = PlanMetrics(
        waypoint_count=2,
        length_m=10.0,
        rotation_rad=0.0,
        revisit_time_s=40.0,
        coverage=0.5,
        seen_cells=int(seen.sum()),
        floor_cells=int(grid.free.sum()),
        compute_time_s=0.0,
        zones=figures,
    )
    return PatrolPlan(
        grid=grid,
        options=PlanOptions(sensor=SENSOR),
        start=Pose(*WEST),
        waypoints=tuple(Waypoint(*p) for p in poses),
        path_m=np.array([WEST[:2], EAST[:2], WEST[:2]], dtype=np.float64),
        waypoint_path_index=(0, 1),
        seen=seen,
        metrics=metrics,
        zones=ZonePlan(zone_map, (0, 1)),
    )


def at(pose: tuple[float, float, float]) -> RobotPose:
    return RobotPose(stamp_s=0.0, x_m=pose[0], y_m=pose[1], yaw_rad=pose[2])


def monitor(clock: ManualClock, plan: PatrolPlan | None = None, **kw: object) -> RevisitMonitor:
    grid = make_grid()
    plan = plan or make_plan(grid)
    return RevisitMonitor(
        plan.grid,
        plan,
        "p1",
        deadline_factor=10.0,
        clock=clock,
        robot_id="r1",
        **kw,  # type: ignore[arg-type]
    )


def zones_of(report: RevisitReport) -> dict[str, tuple[float, float, float, bool]]:
    return {
        z.name: (z.idleness_s, z.mean_idleness_s, z.worst_idleness_s, z.overdue)
        for z in report.zones
    }


def test_a_plain_plan_reports_no_zones_and_raises_none() -> None:
    clock = ManualClock()
    grid = make_grid()
    plain = replace(make_plan(grid), zones=None, metrics=replace(make_plan(grid).metrics, zones=()))
    mon = monitor(clock, plain)
    clock.advance(500.0)
    assert mon.report().zones == []
    assert all(a.kind == "waypoint_overdue" for a in mon.check())


def test_zone_cells_are_the_cells_of_the_zone_the_plan_sees() -> None:
    mon = monitor(ManualClock())
    plan = mon.plan
    assert plan.zones is not None
    hot = next(z for z in mon.zones.zones if z.name == "hot")
    expected = np.flatnonzero((plan.zones.zone_map.zones[0].cells & plan.seen).ravel())
    assert hot.cells.tolist() == expected.tolist() and 0 < hot.cells.size < 19 * 18
    figures = {z.name: z for z in mon.report().zones}
    assert figures["hot"].cells == hot.cells.size and figures["hot"].planned_worst_s == 20.0
    assert figures["hot"].deadline_s == 30.0 and figures["cold"].deadline_s is None


def test_idleness_mean_and_worst_per_zone_exactly() -> None:
    clock = ManualClock(100.0)
    mon = monitor(clock)
    clock.advance(12.0)
    mon.on_pose(at(EAST))  # the east (hot) zone's seen cells: all seen now
    clock.advance(5.0)
    figures = zones_of(mon.report())
    # hot: every cell seen 5 s ago, its longest stretch the 12 s before; cold: 17 s unseen
    assert figures["hot"] == (5.0, 5.0, 12.0, False)
    assert figures["cold"] == (17.0, 17.0, 17.0, False)
    mon.on_pose(at(WEST))  # the east half out of view from here ...
    clock.advance(20.0)
    mon.on_pose(at(EAST))  # ... until now: a 25 s stretch
    clock.advance(1.0)
    assert zones_of(mon.report())["hot"] == (1.0, 1.0, 25.0, False)


def test_the_zone_figure_is_a_quantile_robust_to_a_few_unseen_places() -> None:
    def with_a_few_places_missed(**kw: object) -> tuple[float, float, bool]:
        clock = ManualClock()
        mon = monitor(clock, **kw)
        hot = next(z for z in mon.zones.zones if z.name == "hot")
        clock.advance(100.0)
        mon.on_pose(at(EAST))
        # under 5 % of the zone's places missed: as if last seen at the start
        mon._cell_last[hot.cells[: hot.cells.size // 25]] = 0.0
        clock.advance(10.0)
        figure = next(z for z in mon.report().zones if z.name == "hot")
        return figure.idleness_s, figure.mean_idleness_s, figure.overdue

    idleness, mean, overdue = with_a_few_places_missed()
    assert idleness == 10.0 and mean > 10.0 and not overdue
    # the strict maximum would hold the zone overdue for those few places
    assert with_a_few_places_missed(zone_quantile=1.0)[0::2] == (110.0, True)


def test_zone_overdue_raised_against_the_zone_deadline_and_cleared_with_the_same_id() -> None:
    clock = ManualClock()
    mon = monitor(clock)  # waypoint deadline 10 x 40 s: far away
    clock.advance(30.0)
    assert mon.check() == []  # at the deadline is not late
    clock.advance(0.5)
    raised = mon.check()
    assert [(a.kind, a.alert_id, a.active, a.waypoint_index) for a in raised] == [
        ("zone_overdue", "zone_overdue/hot", True, None)
    ]
    assert "'hot' not seen for 30.5 s (deadline 30 s; 95th percentile of" in raised[0].message
    assert "zone_overdue/hot" in mon.active_alerts
    assert mon.check() == []  # raised once
    assert zones_of(mon.report())["hot"][3] is True
    mon.on_pose(at(EAST))
    cleared = mon.check()
    assert [(a.alert_id, a.active) for a in cleared] == [("zone_overdue/hot", False)]
    assert "seen again" in cleared[0].message and mon.active_alerts == []


def test_zone_alerts_can_be_switched_off_the_figures_stay() -> None:
    clock = ManualClock()
    mon = monitor(clock, zone_alerts=False)
    clock.advance(60.0)
    assert mon.check() == []
    assert zones_of(mon.report())["hot"] == (60.0, 60.0, 60.0, True)


def test_a_swap_keeps_the_alert_of_a_zone_still_there_and_clears_the_others() -> None:
    clock = ManualClock()
    mon = monitor(clock)
    grid = mon.grid
    clock.advance(40.0)
    assert [a.active for a in mon.check()] == [True]
    mon.swap_plan(make_plan(grid), "p2", grid)  # same zones: still overdue, no churn
    assert mon.check() == [] and mon.active_alerts == ["zone_overdue/hot"]
    mon.swap_plan(make_plan(grid, name="other"), "p3", grid)  # 'hot' gone: cleared
    cleared = mon.check()
    # the cell history is kept: the new zone over the same cells is late at once
    assert [(a.alert_id, a.active) for a in cleared] == [
        ("zone_overdue/hot", False),
        ("zone_overdue/other", True),
    ]
    assert "plan replaced by p3" in cleared[0].message


def test_the_watch_refuses_a_bad_quantile() -> None:
    with pytest.raises(ValueError, match="quantile"):
        ZoneWatch("r1", quantile=0.0)
