"""Zoned plans end to end: keepout never crossed, deadlines met in the simulator (judged
independently by ``benchmarks/judge_zones.py``), infeasible deadlines reported with their
lateness, plan.json round trip, pictures, and plain plans unchanged without zones."""

from __future__ import annotations

import importlib.util
import itertools
import math
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest
import yaml
from scipy import ndimage

from fare_patrol.planner.free_space import compute_free_space
from fare_patrol.planner.grid import OccupancyGrid
from fare_patrol.planner.map_io import save_map
from fare_patrol.planner.metrics import evaluate_plan
from fare_patrol.planner.pipeline import plan_patrol
from fare_patrol.planner.plan_io import plan_from_file, plan_to_json, read_plan, write_plan
from fare_patrol.planner.types import PatrolPlan, PlanOptions, SensorModel
from fare_patrol.planner.zones_file import load_zones
from tests.helpers.maps import KEEPOUT_LANE, ROOT, keepout_room, zone_site, zone_site_room


def _load_judge() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "judge_zones", ROOT / "benchmarks" / "judge_zones.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["judge_zones"] = module
    spec.loader.exec_module(module)
    return module


judge = _load_judge()
OPTIONS = PlanOptions(sensor=SensorModel.from_degrees(90.0, 3.0))


def _site(tmp_path: Path, deadline_s: float) -> tuple[OccupancyGrid, Path, Path]:
    grid = zone_site()
    map_yaml = save_map(grid, tmp_path / "site.yaml")
    zones = tmp_path / "zones.yaml"
    zones.write_text(
        yaml.safe_dump(
            {
                "zones": [
                    {"name": "hot", "polygon": zone_site_room(2), "revisit_deadline_s": deadline_s},
                    {"name": "normal", "polygon": zone_site_room(0)},
                ]
            }
        )
    )
    return grid, map_yaml, zones


def _inflated(grid: OccupancyGrid, keepout: np.ndarray, radius_m: float) -> np.ndarray:
    """Cells whose centre is within the radius of a keepout cell centre (independent EDT)."""
    return ndimage.distance_transform_edt(~keepout) <= radius_m / grid.resolution_m + 1e-6


def _path_enters(plan: PatrolPlan, blocked: np.ndarray) -> list[tuple[float, float]]:
    """Points of the smoothed path, sampled every eighth of a cell, in ``blocked`` cells."""
    grid = plan.grid
    hits = []
    points = np.asarray(plan.path_m)
    for a, b in itertools.pairwise(points):
        steps = max(1, math.ceil(np.hypot(*(b - a)) / (grid.resolution_m / 8)))
        for t in np.linspace(0.0, 1.0, steps + 1):
            x, y = a + t * (b - a)
            row_f, col_f = grid.world_to_rc((x, y))
            if abs(row_f - round(row_f)) < 1e-6 and abs(col_f - round(col_f)) < 1e-6:
                continue  # through a corner the segment enters neither cell beside it
            cell = grid.world_to_cell((x, y))
            if blocked[cell]:
                hits.append((float(x), float(y)))
    return hits


@pytest.fixture(scope="module")
def keepout_case(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    directory = tmp_path_factory.mktemp("keepout")
    grid = keepout_room()
    map_yaml = save_map(grid, directory / "hall.yaml")
    zones_yaml = directory / "zones.yaml"
    zones_yaml.write_text(yaml.safe_dump({"keepout": [{"name": "lane", "polygon": KEEPOUT_LANE}]}))
    zones = load_zones(zones_yaml, grid)
    plain = plan_patrol(grid, OPTIONS)
    zoned = plan_patrol(grid, OPTIONS, zones=zones)
    plan_json = write_plan(zoned, directory / "plan.json", map_yaml)
    return {
        "grid": grid,
        "zones": zones,
        "plain": plain,
        "zoned": zoned,
        "json": plan_json,
        "zones_yaml": zones_yaml,
        "map": map_yaml,
    }


def test_keepout_is_never_driven(keepout_case: dict[str, Any]) -> None:
    grid, zones, zoned = keepout_case["grid"], keepout_case["zones"], keepout_case["zoned"]
    blocked = _inflated(grid, np.asarray(zones.keepout), OPTIONS.robot.radius_m)
    # the check can fail: the plain loop drives straight through the lane
    assert _path_enters(keepout_case["plain"], blocked)
    for waypoint in zoned.waypoints:
        assert not blocked[grid.world_to_cell((waypoint.x_m, waypoint.y_m))], waypoint
    assert _path_enters(zoned, blocked) == []
    # every leg recomputed by the independent judge on its own drivable mask
    verdict = judge.judge_zoned(
        keepout_case["json"], keepout_case["zones_yaml"], keepout_case["map"]
    )
    assert verdict["problems"] == []
    # the lane may be looked at: its cells count for coverage
    assert (zoned.seen & zones.keepout).sum() > 0.5 * zones.keepout.sum()
    assert zoned.metrics.coverage >= OPTIONS.coverage_target


def test_keepout_is_never_driven_in_the_simulator(keepout_case: dict[str, Any]) -> None:
    driven = judge.drive(
        keepout_case["json"], keepout_case["zones_yaml"], loops=1, map_path=keepout_case["map"]
    )
    assert driven.failures == []
    # the robot centre never comes within the radius of a keepout cell centre (minus the
    # half cell the follower may cut a corner by)
    assert driven.min_keepout_distance_m >= OPTIONS.robot.radius_m - 0.05


def test_start_in_keepout_is_refused(keepout_case: dict[str, Any]) -> None:
    from fare_patrol.planner.errors import StartNotNavigable
    from fare_patrol.planner.grid import Pose

    with pytest.raises(StartNotNavigable, match="keepout area"):
        plan_patrol(
            keepout_case["grid"],
            PlanOptions(start=Pose(5.0, 4.0, 0.0)),
            zones=keepout_case["zones"],
        )


@pytest.mark.slow
def test_deadline_met_in_the_simulator_where_the_plain_loop_misses_it(tmp_path: Path) -> None:
    grid, map_yaml, zones_yaml = _site(tmp_path, 120.0)
    zones = load_zones(zones_yaml, grid)
    plain = plan_patrol(grid, OPTIONS)
    zoned = plan_patrol(grid, OPTIONS, zones=zones)
    plain_json = write_plan(plain, tmp_path / "plain.json", map_yaml)
    zoned_json = write_plan(zoned, tmp_path / "zoned.json", map_yaml)
    hot, normal = zoned.metrics.zones
    assert hot.name == "hot" and hot.worst_revisit_s <= 120.0 and hot.lateness is not None
    assert normal.revisit_deadline_s is None and normal.lateness is None
    assert zoned.zones is not None and zoned.zones.stop_count < len(zoned.waypoints)
    # the independent judge agrees with the planner's figures (headings may differ a little)
    verdict = judge.judge_zoned(zoned_json, zones_yaml, map_yaml)
    assert verdict["problems"] == []
    assert verdict["zones"]["hot"]["worst_revisit_s"] == pytest.approx(
        hot.worst_revisit_s, rel=0.03
    )
    assert verdict["period_s"] == pytest.approx(zoned.metrics.revisit_time_s, rel=0.03)
    # measured from poses driven in the simulator, by the judge's visibility rule
    results = {}
    for name, path in (("plain", plain_json), ("zoned", zoned_json)):
        driven = judge.drive(path, zones_yaml, loops=2, map_path=map_yaml)
        assert driven.failures == []
        results[name] = judge.driven_revisit(driven, path, zones_yaml, map_yaml)
    assert results["plain"]["hot"]["worst_revisit_s"] > 120.0
    assert results["zoned"]["hot"]["worst_revisit_s"] <= 120.0
    assert results["zoned"]["hot"]["seen_cells"] == verdict["zones"]["hot"]["seen_cells"]
    # the zone without a deadline waits longer: the loop grew by the repeated visits
    assert (
        results["zoned"]["normal"]["worst_revisit_s"]
        > results["plain"]["normal"]["worst_revisit_s"]
    )


def test_infeasible_deadline_is_reported_with_its_lateness(tmp_path: Path) -> None:
    grid, map_yaml, zones_yaml = _site(tmp_path, 30.0)
    zones = load_zones(zones_yaml, grid)
    plain = plan_patrol(grid, OPTIONS, zones=load_zones(_no_deadline(zones_yaml), grid))
    zoned = plan_patrol(grid, OPTIONS, zones=zones)
    hot = zoned.metrics.zones[0]
    assert hot.lateness is not None and hot.lateness > 1.0
    assert hot.lateness == pytest.approx(hot.worst_revisit_s / 30.0)
    assert hot.miss_s == pytest.approx(hot.worst_revisit_s - 30.0)
    assert hot.lateness < plain.metrics.zones[0].worst_revisit_s / 30.0  # better than plain
    assert any("'hot' misses its deadline 30 s by" in note for note in zoned.notes)
    verdict = judge.judge_zoned(
        write_plan(zoned, tmp_path / "z.json", map_yaml), zones_yaml, map_yaml
    )
    assert verdict["zones"]["hot"]["lateness"] == pytest.approx(hot.lateness, rel=0.03)


def _no_deadline(zones_yaml: Path) -> Path:
    data = yaml.safe_load(zones_yaml.read_text())
    for zone in data["zones"]:
        zone.pop("revisit_deadline_s", None)
    out = zones_yaml.with_name("no_deadline.yaml")
    out.write_text(yaml.safe_dump(data))
    return out


def test_zoned_plan_json_round_trip(tmp_path: Path) -> None:
    grid, map_yaml, zones_yaml = _site(tmp_path, 120.0)
    zoned = plan_patrol(grid, OPTIONS, zones=load_zones(zones_yaml, grid))
    path = write_plan(zoned, tmp_path / "plan.json", map_yaml)
    data = plan_to_json(zoned, map_yaml)
    assert [z["name"] for z in data["zones"]["zones"]] == ["hot", "normal"]
    assert data["zones"]["zones"][0]["revisit_deadline_s"] == 120.0
    assert len(data["zones"]["stop_index"]) == len(data["waypoints"])
    assert {z["name"] for z in data["metrics"]["zones"]} == {"hot", "normal"}
    rebuilt = plan_from_file(read_plan(path), grid)
    assert rebuilt.metrics == zoned.metrics
    assert rebuilt.zones is not None and zoned.zones is not None
    assert rebuilt.zones.stop_index == zoned.zones.stop_index
    for one, other in zip(rebuilt.zones.zone_map.zones, zoned.zones.zone_map.zones, strict=True):
        assert one.spec.name == other.spec.name
        assert np.array_equal(one.cells, other.cells)
    # an evaluator recomputing everything from the file gets the same figures
    again = evaluate_plan(path, map_yaml)
    assert again.length_m == pytest.approx(zoned.metrics.length_m)
    assert again.coverage == pytest.approx(zoned.metrics.coverage)
    assert again.zones[0].worst_revisit_s == pytest.approx(
        zoned.metrics.zones[0].worst_revisit_s, rel=0.03
    )


def test_without_zones_plans_are_unchanged(tmp_path: Path) -> None:
    grid, _, zones_yaml = _site(tmp_path, 120.0)
    start = compute_free_space(grid, 0.15)
    empty = compute_free_space(grid, 0.15, keepout=np.zeros(grid.shape, dtype=bool))
    for name in ("traversable", "reachable", "floor", "clearance_m"):
        assert np.array_equal(getattr(start, name), getattr(empty, name)), name
    assert start.start == empty.start
    plain = plan_patrol(grid, OPTIONS)
    no_deadline = plan_patrol(grid, OPTIONS, zones=load_zones(_no_deadline(zones_yaml), grid))
    assert no_deadline.waypoints == plain.waypoints
    assert np.array_equal(no_deadline.path_m, plain.path_m)
    for name in ("length_m", "rotation_rad", "revisit_time_s", "coverage", "leg_times_s"):
        assert getattr(no_deadline.metrics, name) == getattr(plain.metrics, name), name
    data = plan_to_json(plain)
    assert "zones" not in data and "zones" not in data["metrics"]


def test_picture_shows_zones_and_keepout(keepout_case: dict[str, Any], tmp_path: Path) -> None:
    from fare_patrol.planner.render import KEEPOUT_BGR, ZONE_BGR, render_patrol_plan

    grid, _, zones_yaml = _site(tmp_path, 120.0)
    zoned = plan_patrol(grid, OPTIONS, zones=load_zones(zones_yaml, grid))
    image = render_patrol_plan(zoned)
    assert (image == np.array(ZONE_BGR[0], np.uint8)).all(axis=2).sum() > 100  # outline
    hall = render_patrol_plan(keepout_case["zoned"])
    assert (hall == np.array(KEEPOUT_BGR, np.uint8)).all(axis=2).sum() > 500  # hatching
    plain = render_patrol_plan(keepout_case["plain"])
    assert (plain == np.array(KEEPOUT_BGR, np.uint8)).all(axis=2).sum() == 0


def test_bad_zones_in_plan_json_are_one_clear_error(tmp_path: Path) -> None:
    import json

    from fare_patrol.planner.plan_io import PlanFormatError

    grid, map_yaml, zones_yaml = _site(tmp_path, 120.0)
    zoned = plan_patrol(grid, OPTIONS, zones=load_zones(_no_deadline(zones_yaml), grid))
    path = write_plan(zoned, tmp_path / "plan.json", map_yaml)
    data = json.loads(path.read_text())
    cases = {
        "zones.zones[0].cells": lambda d: d["zones"]["zones"][0].update(cells=[[5, 3], [4, 9]]),
        "zones.stop_index": lambda d: d["zones"].update(stop_index=[0]),
        "zones.zones[1]: not an object with a name": lambda d: d["zones"]["zones"][1].pop("name"),
    }
    for message, spoil in cases.items():
        broken = json.loads(json.dumps(data))
        spoil(broken)
        path.write_text(json.dumps(broken))
        with pytest.raises(PlanFormatError, match=message.replace("[", r"\[").replace("]", r"\]")):
            plan_from_file(read_plan(path), grid)


def test_repeated_stops_are_labelled_once() -> None:
    from fare_patrol.planner.render import render_plan, repeated_stop_labels

    assert repeated_stop_labels([0, 1, 2, 0, 3, 0]) == ["0 x3", "1", "2", "", "4", ""]
    with pytest.raises(ValueError, match="waypoint_labels has 1 labels for 0 waypoints"):
        render_plan(zone_site(), waypoint_labels=["a"])
