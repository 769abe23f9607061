"""Zones end to end: daemon + simulator over real Zenoh (unix socket), sim time at 40x.

* ``zone_site`` (``tests/helpers/maps.py``: five rooms on a corridor; a 90 deg / 3 m camera)
  with two zones, the middle room ``hot`` (deadline 120 s; the plain loop leaves it ~210 s)
  and the west room ``normal`` (no deadline): the daemon plans and patrols the zoned cycle,
  ``hot`` is never overdue and its measured worst stays within its deadline; an operator
  pause with the robot away from it raises ``zone_overdue/hot`` (the zone's deadline, not the
  waypoint rule's 1.5 x the cycle) and the resumed patrol clears it; ``patrol/revisit``
  carries the per-zone figures; the MCAP read back by the report shows the per-zone table.
* ``keepout_room`` with a keepout lane the plain loop drives through: every pose the
  simulator reports keeps the robot radius off the lane.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from scipy import ndimage

from fare_patrol.daemon.commands.rig import DemoRig
from fare_patrol.daemon.protocol import RevisitReport
from fare_patrol.daemon.report.analyse import build_report
from fare_patrol.daemon.report.markdown import markdown, write_report
from fare_patrol.planner.map_io import save_map
from fare_patrol.planner.polygons import polygon_cells
from tests.helpers.maps import KEEPOUT_LANE, keepout_room, zone_site, zone_site_room
from tests.helpers.rig import make_rig

pytestmark = pytest.mark.integration

DEADLINE_S = 120.0
TIME_SCALE = 40.0
HOT_ROOM = zone_site_room(2)


def _zones_file(directory: Path, document: dict[str, Any]) -> Path:
    path = directory / "zones.yaml"
    path.write_text(yaml.safe_dump(document))
    return path


def _hot_figures(rig: DemoRig) -> Any:
    report = rig.observed.revisit
    assert report is not None
    return next(zone for zone in report.zones if zone.name == "hot")


def _zone_alerts(rig: DemoRig) -> list[tuple[str, bool]]:
    with rig.observed.lock:
        return [(a.alert_id, a.active) for a in rig.observed.alerts if a.kind == "zone_overdue"]


def _away_from_the_hot_room(rig: DemoRig) -> bool:
    """The robot stands in the west rooms: it cannot see into the middle room from there."""
    poses = rig.observed.poses
    return bool(poses) and poses[-1][1] < 4.0


@pytest.fixture(scope="module")
def zoned_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp_path = tmp_path_factory.mktemp("zones")
    map_path = save_map(zone_site(), tmp_path / "maps" / "site.yaml")
    zones = _zones_file(
        tmp_path / "maps",
        {
            "zones": [
                {"name": "hot", "polygon": HOT_ROOM, "revisit_deadline_s": DEADLINE_S},
                {"name": "normal", "polygon": zone_site_room(0)},
            ]
        },
    )
    overrides = {"zones": str(zones), "sensor": {"range_m": 3.0, "fov_deg": 90.0}}
    rig = make_rig(tmp_path, map_path, overrides, time_scale=TIME_SCALE)
    out: dict[str, Any] = {"dir": tmp_path}
    rig.start()
    try:
        active = rig.service.active
        assert active is not None and active.plan.zones is not None
        out["plan"] = active.plan
        # two zoned cycles, patrolled as planned
        assert rig.wait(lambda: len(rig.observed.kinds("loop_completed")) >= 2, 240.0)
        out["patrolled"] = rig.observed.revisit
        out["alerts_patrolling"] = _zone_alerts(rig)
        # held away: paused in the west rooms, longer than the hot zone's deadline
        assert rig.wait(lambda: _away_from_the_hot_room(rig), 120.0)
        rig.service.pause()
        assert rig.wait(lambda: ("zone_overdue/hot", True) in _zone_alerts(rig), 60.0)
        out["paused_pose"] = rig.observed.poses[-1]
        out["overdue"] = rig.observed.revisit
        rig.service.resume()
        assert rig.wait(lambda: ("zone_overdue/hot", False) in _zone_alerts(rig), 120.0)
        out["alerts"] = _zone_alerts(rig)
        with rig.observed.lock:
            out["all_alerts"] = list(rig.observed.alerts)
    finally:
        rig.close()
    out["files"] = list(rig.service.recorder.files)  # type: ignore[union-attr]
    return out


def test_the_hot_zone_is_never_overdue_while_the_zoned_plan_is_patrolled(
    zoned_run: dict[str, Any],
) -> None:
    plan = zoned_run["plan"]
    figures = {zone.name: zone for zone in plan.metrics.zones}
    # the zoned cycle meets the deadline the plain loop misses (by the planner's figures)
    assert figures["hot"].worst_revisit_s <= DEADLINE_S < plan.metrics.revisit_time_s
    assert len(plan.waypoints) > plan.zones.stop_count  # the hot room is visited repeatedly
    assert zoned_run["alerts_patrolling"] == []
    report: RevisitReport = zoned_run["patrolled"]
    hot = next(zone for zone in report.zones if zone.name == "hot")
    normal = next(zone for zone in report.zones if zone.name == "normal")
    assert hot.deadline_s == DEADLINE_S and normal.deadline_s is None
    assert hot.planned_worst_s == pytest.approx(figures["hot"].worst_revisit_s)
    # measured from the driven poses, within the deadline, near what was planned
    assert hot.worst_idleness_s <= DEADLINE_S and not hot.overdue
    assert hot.worst_idleness_s == pytest.approx(hot.planned_worst_s, rel=0.15)
    assert hot.cells == figures["hot"].seen_cells
    # the zone without a deadline waits for the whole cycle
    assert normal.worst_idleness_s > DEADLINE_S and not normal.overdue
    # the waypoint rule (1.5 x the cycle) raised nothing
    assert not [a for a in zoned_run["all_alerts"] if a.kind == "waypoint_overdue"]


def test_holding_the_robot_away_raises_the_zone_alert_and_patrolling_clears_it(
    zoned_run: dict[str, Any],
) -> None:
    x_m, _y_m = zoned_run["paused_pose"][1:]
    assert x_m < 4.0  # away from the hot room when the alert came
    overdue: RevisitReport = zoned_run["overdue"]
    hot = next(zone for zone in overdue.zones if zone.name == "hot")
    assert hot.deadline_s == DEADLINE_S
    assert zoned_run["alerts"] == [("zone_overdue/hot", True), ("zone_overdue/hot", False)]
    raised = next(a for a in zoned_run["all_alerts"] if a.kind == "zone_overdue" and a.active)
    assert "zone 'hot' not seen for" in raised.message and "deadline 120 s" in raised.message
    # the waypoint rule would have waited 1.5 x the cycle: the zone's own deadline came first
    cycle_s = zoned_run["plan"].metrics.revisit_time_s
    assert (
        not [
            a
            for a in zoned_run["all_alerts"]
            if a.kind == "waypoint_overdue" and a.stamp_s <= raised.stamp_s
        ]
        and 1.5 * cycle_s > DEADLINE_S
    )


def test_the_report_read_from_the_mcap_shows_the_zones(
    zoned_run: dict[str, Any], tmp_path: Path
) -> None:
    report, data, arrays = build_report(zoned_run["files"])
    by_name = {zone.name: zone for zone in report.zones}
    assert list(by_name) == ["hot", "normal"]
    hot, normal = by_name["hot"], by_name["normal"]
    plan = zoned_run["plan"]
    assert hot.deadline_s == DEADLINE_S and normal.deadline_s is None
    assert hot.planned_worst_s == pytest.approx(plan.metrics.zones[0].worst_revisit_s)
    assert hot.overdue_alerts == 1 and hot.overdue_s > 0
    # the pause held the hot room unseen past its deadline: the report measures it too
    assert hot.worst_s is not None and hot.worst_s > DEADLINE_S and hot.met is False
    assert normal.overdue_alerts == 0 and normal.met is None
    text = markdown(report)
    assert "## Zones: idleness per zone" in text
    row = next(line for line in text.splitlines() if line.startswith("| hot |"))
    assert row.startswith("| hot | 2.0 min | ") and row.endswith(" | **no** |")
    written = write_report(report, data, arrays, tmp_path)
    assert (tmp_path / "idleness.png") in written


@pytest.fixture(scope="module")
def keepout_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp_path = tmp_path_factory.mktemp("keepout")
    map_path = save_map(keepout_room(), tmp_path / "maps" / "hall.yaml")
    zones = _zones_file(tmp_path / "maps", {"keepout": [{"name": "lane", "polygon": KEEPOUT_LANE}]})
    rig = make_rig(tmp_path, map_path, {"zones": str(zones)}, time_scale=TIME_SCALE)
    rig.start()
    try:
        assert rig.wait(lambda: len(rig.observed.kinds("loop_completed")) >= 1, 180.0)
        plan = rig.service.active.plan  # type: ignore[union-attr]
        skipped = rig.observed.kinds("goal_skipped")  # takes the lock itself
        return {"poses": list(rig.observed.poses), "plan": plan, "skipped": skipped}
    finally:
        rig.close()


def test_the_simulator_never_drives_into_keepout(keepout_run: dict[str, Any]) -> None:
    grid = keepout_room()
    lane = polygon_cells(grid, [tuple(p) for p in KEEPOUT_LANE])
    distance_m = ndimage.distance_transform_edt(~lane) * grid.resolution_m
    poses = keepout_run["poses"]
    assert len(poses) > 100
    cells = [grid.world_to_cell((x, y)) for _, x, y in poses]
    closest = min(float(distance_m[cell.row, cell.col]) for cell in cells)
    radius = keepout_run["plan"].options.robot.radius_m
    # every recorded pose keeps the radius off every lane cell centre (less the half cell
    # the follower may cut a corner by)
    assert closest >= radius - 0.05, closest
    # and the loop crossed from one side of the lane to the other (through the gap)
    xs = np.array([x for _, x, _ in poses])
    assert xs.min() < 4.0 and xs.max() > 6.0
    assert keepout_run["skipped"] == []
