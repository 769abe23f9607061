"""Independent judge of a zoned plan: keepout, per-zone revisit planned and driven.

Only map loading, the judge's own visibility and shortest paths (``benchmarks/judge.py``)
and the simulator are used; the zones are rasterised here from the zones YAML, with their
own point-in-polygon test, not the planner's:

* **keepout**: free cells within the robot radius of a keepout cell centre (scipy EDT) are
  not drivable; every waypoint must stand on a drivable cell of the start's component, every
  leg (8-connected Dijkstra between consecutive waypoints, ``judge.dijkstra_path``) must
  keep off them, and the plan's smoothed path, sampled every quarter cell, too (a sample
  exactly on a cell corner is skipped: a segment through a corner enters neither cell
  beside it);
* **planned revisit** (the metrics' rule): waypoint ``k`` is reached at ``t_k`` (leg lengths
  / v_lin + turns / v_ang, turns from the path headings 0.5 m before and after it) and
  sights the zone cells it sees (``judge.seen_from``); a cell's period is its longest cyclic
  gap between sightings;
* **driven revisit**: ``drive`` runs the plan's waypoints in order, loop after loop, in the
  simulator (``fare_patrol.sim.world.World``, in-process, on this judge's drivable mask)
  and samples the pose every ``sample_s`` and whenever a goal is reached;
  ``driven_revisit`` counts a cell as sighted at every sample whose pose sees it (snapped to
  the cell centre, ``judge.seen_from``), and takes, per cell, the longest gap between
  sightings that ends after the first loop (the first loop is the warm-up; every gap of the
  periodic patrol then appears), over the zone cells the plan's waypoints see.

Usage: ``python benchmarks/judge_zones.py plan.json zones.yaml [--loops 3]`` prints JSON.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from scipy import ndimage

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks import judge  # noqa: E402
from fare_patrol.planner.map_io import load_map  # noqa: E402

EIGHT = np.ones((3, 3), dtype=bool)


@dataclass
class JudgedZone:
    name: str
    kind: str
    deadline_s: float | None
    cells: np.ndarray


def _inside(xs: np.ndarray, ys: np.ndarray, polygon: list[list[float]]) -> np.ndarray:
    """Even-odd rule, boundary (within 1e-9 m) inside."""
    ring = [tuple(map(float, p)) for p in polygon]
    if ring[0] == ring[-1]:
        ring = ring[:-1]
    inside = np.zeros(xs.shape, dtype=bool)
    on_edge = np.zeros(xs.shape, dtype=bool)
    for (x1, y1), (x2, y2) in zip(ring, ring[1:] + ring[:1], strict=True):
        straddle = (y1 > ys) != (y2 > ys)
        with np.errstate(divide="ignore", invalid="ignore"):
            cross_x = x1 + (ys - y1) * (x2 - x1) / (y2 - y1)
        inside ^= straddle & (xs < cross_x)
        length2 = (x2 - x1) ** 2 + (y2 - y1) ** 2
        t = np.clip(((xs - x1) * (x2 - x1) + (ys - y1) * (y2 - y1)) / length2, 0, 1)
        on_edge |= np.hypot(xs - x1 - t * (x2 - x1), ys - y1 - t * (y2 - y1)) <= 1e-9
    return inside | on_edge


def zone_masks(zones_path: Path, grid: Any) -> list[JudgedZone]:
    """Every zone and keepout entry of the YAML as cells of ``grid`` (own rasterisation)."""
    data = yaml.safe_load(zones_path.read_text())
    values = None
    if data.get("mask"):
        mask_yaml = zones_path.parent / data["mask"]
        meta = yaml.safe_load(mask_yaml.read_text())
        image = cv2.imread(str(mask_yaml.parent / meta["image"]), cv2.IMREAD_GRAYSCALE)
        values = image.astype(np.int32)
    rows, cols = np.mgrid[0 : grid.rows, 0 : grid.cols]
    res = grid.resolution_m
    gx, gy = (cols + 0.5) * res, (grid.rows - rows - 0.5) * res
    yaw = grid.origin.yaw_rad
    xs = grid.origin.x_m + math.cos(yaw) * gx - math.sin(yaw) * gy
    ys = grid.origin.y_m + math.sin(yaw) * gx + math.cos(yaw) * gy
    out = []
    for kind, section in (("zone", "zones"), ("keepout", "keepout")):
        for entry in data.get(section) or []:
            if "polygon" in entry:
                cells = _inside(xs, ys, entry["polygon"])
            else:
                cells = values == int(entry["mask_value"])
            deadline = entry.get("revisit_deadline_s")
            out.append(
                JudgedZone(
                    entry["name"], kind, None if deadline is None else float(deadline), cells
                )
            )
    return out


def drivable(
    grid: Any, radius_m: float, keepout: np.ndarray, start_xy: tuple[float, float]
) -> np.ndarray:
    """Free cells farther than the radius from every non-free and every keepout cell centre,
    in the start's 8-connected component."""
    free = grid.occupancy == judge.FREE
    radius_cells = radius_m / grid.resolution_m
    clearance = ndimage.distance_transform_edt(np.pad(free, 1, constant_values=False))[1:-1, 1:-1]
    ok = free & (clearance > radius_cells + 1e-6)
    if keepout.any():
        ok &= ndimage.distance_transform_edt(~keepout) > radius_cells + 1e-6
    labels, _ = ndimage.label(ok, structure=EIGHT)
    row_f, col_f = grid.world_to_rc(start_xy)
    start = (math.floor(row_f), math.floor(col_f))
    if not ok[start]:
        raise ValueError(f"start {start} is not drivable")
    return labels == labels[start]


def _cell(grid: Any, x: float, y: float) -> tuple[int, int]:
    row_f, col_f = grid.world_to_rc((x, y))
    return math.floor(row_f), math.floor(col_f)


def _on_corner(grid: Any, x: float, y: float) -> bool:
    row_f, col_f = grid.world_to_rc((x, y))
    return abs(row_f - round(row_f)) < 1e-6 and abs(col_f - round(col_f)) < 1e-6


def _cyclic_worst(sightings: dict[int, list[float]], period_s: float) -> dict[int, float]:
    worst = {}
    for cell, times in sightings.items():
        times = sorted(times)
        gaps = [b - a for a, b in itertools.pairwise(times)]
        gaps.append(times[0] + period_s - times[-1])
        worst[cell] = max(gaps)
    return worst


def _read(
    plan_path: Path, zones_path: Path, map_path: Path | None
) -> tuple[dict[str, Any], Any, list[JudgedZone], np.ndarray]:
    """The plan.json, its map (``map_path`` or the plan's own), the zones on it and the union
    of the keepout areas."""
    data = json.loads(plan_path.read_text())
    grid = load_map(map_path or data["map"]["path"])
    zones = zone_masks(zones_path, grid)
    keepout = np.zeros(grid.shape, dtype=bool)
    for zone in zones:
        if zone.kind == "keepout":
            keepout |= zone.cells
    return data, grid, zones, keepout


def judge_zoned(plan_path: Path, zones_path: Path, map_path: Path | None = None) -> dict[str, Any]:
    """Keepout checks and the planned per-zone revisit of a zoned plan.json, from scratch."""
    data, grid, zones, keepout = _read(plan_path, zones_path, map_path)
    robot = data["robot"]
    start = data["start"]
    reach = drivable(grid, float(robot["radius_m"]), keepout, (start["x"], start["y"]))
    problems: list[str] = []
    wps = data["waypoints"]
    cells = [_cell(grid, float(w["x"]), float(w["y"])) for w in wps]
    for k, cell in enumerate(cells):
        if not reach[cell]:
            problems.append(f"waypoint {k} at {cell} is not drivable (keepout or inflated)")
    n = len(cells)
    res = grid.resolution_m
    legs: list[list[tuple[int, int]]] = []
    if not problems:
        memo: dict[tuple[tuple[int, int], tuple[int, int]], list[tuple[int, int]]] = {}
        for k in range(n):
            pair = (cells[k], cells[(k + 1) % n])
            if pair not in memo:
                memo[pair] = judge.dijkstra_path(reach, *pair)
            legs.append(memo[pair])
    for k, (x, y) in enumerate(itertools.pairwise(data["path"])):
        steps = max(1, math.ceil(math.dist(x, y) / (0.25 * res)))
        for s in range(steps + 1):
            px = x[0] + (y[0] - x[0]) * s / steps
            py = x[1] + (y[1] - x[1]) * s / steps
            if _on_corner(grid, px, py):
                continue  # a segment through a corner enters neither cell beside it
            if not reach[_cell(grid, px, py)]:
                problems.append(
                    f"path segment {k} enters an undrivable cell at ({px:.2f}, {py:.2f})"
                )
                break
    v_lin, v_ang = float(robot["v_lin_mps"]), float(robot["v_ang_radps"])
    offset = 0.5 / res
    leg_times = []
    for k, leg in enumerate(legs):
        length = sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in itertools.pairwise(leg))
        depart = judge.heading_at_offset(leg, offset)
        back = judge.heading_at_offset(leg[::-1], offset)
        arrive = math.nan if math.isnan(back) else back + math.pi
        yaw_here = float(wps[k]["yaw"]) - grid.origin.yaw_rad
        yaw_next = float(wps[(k + 1) % n]["yaw"]) - grid.origin.yaw_rad
        turns = judge.turn(yaw_here, depart) + judge.turn(arrive, yaw_next)
        leg_times.append(length * res / v_lin + turns / v_ang)
    period = float(sum(leg_times))
    times = [0.0, *itertools.accumulate(leg_times[:-1])]
    floor = _floor(grid, (start["x"], start["y"]))
    figures = {}
    for zone in zones:
        if zone.kind != "zone":
            continue
        targets = zone.cells & floor
        sightings: dict[int, list[float]] = {}
        for k, seen in enumerate(_waypoint_sightings(data, grid, targets)):
            for cell in np.flatnonzero(seen).tolist():
                sightings.setdefault(cell, []).append(times[k] if legs else 0.0)
        worst = _cyclic_worst(sightings, period)
        figures[zone.name] = _figure(zone, targets, worst)
    return {
        "plan": str(plan_path),
        "waypoints": n,
        "period_s": period,
        "zones": figures,
        "problems": problems,
    }


def _waypoint_sightings(data: dict[str, Any], grid: Any, targets: np.ndarray) -> list[np.ndarray]:
    """Per waypoint of the plan the ``targets`` cells it sees (``judge.seen_from``)."""
    occupied = grid.occupancy == judge.OCCUPIED
    fov = math.radians(float(data["sensor"]["fov_deg"]))
    range_cells = float(data["sensor"]["range_m"]) / grid.resolution_m
    memo: dict[tuple[float, float, float], np.ndarray] = {}
    out = []
    for w in data["waypoints"]:
        key = (float(w["x"]), float(w["y"]), float(w["yaw"]))
        if key not in memo:
            row_f, col_f = grid.world_to_rc(key[:2])
            yaw = key[2] - grid.origin.yaw_rad
            seen = judge.seen_from(occupied, row_f, col_f, yaw, fov, range_cells, targets)
            memo[key] = seen & targets
        out.append(memo[key])
    return out


def _floor(grid: Any, start_xy: tuple[float, float]) -> np.ndarray:
    free = grid.occupancy == judge.FREE
    labels, _ = ndimage.label(free, structure=EIGHT)
    return labels == labels[_cell(grid, *start_xy)]


def _figure(zone: JudgedZone, targets: np.ndarray, worst: dict[int, float]) -> dict[str, Any]:
    values = list(worst.values())
    top = max(values) if values else 0.0
    return {
        "deadline_s": zone.deadline_s,
        "floor_cells": int(targets.sum()),
        "seen_cells": len(values),
        "worst_revisit_s": top,
        "mean_revisit_s": float(np.mean(values)) if values else 0.0,
        "lateness": None if zone.deadline_s is None or not values else top / zone.deadline_s,
    }


# --- driving the plan in the simulator ----------------------------------------------------
@dataclass
class Drive:
    """Sampled poses ``(t, x, y, yaw)`` and the times each loop started (waypoint 0 reached)."""

    samples: list[tuple[float, float, float, float]] = field(default_factory=list)
    loop_starts_s: list[float] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)
    min_keepout_distance_m: float = math.inf


def drive(
    plan_path: Path,
    zones_path: Path,
    *,
    loops: int = 3,
    dt_s: float = 0.05,
    sample_s: float = 0.5,
    map_path: Path | None = None,
) -> Drive:
    """Drive the plan's waypoints in order ``loops`` times (plus the way to waypoint 0) in the
    simulator, with the plan's speeds, on the judge's drivable mask (keepout honoured)."""
    from fare_patrol.sim.kinematics import Limits, RobotState
    from fare_patrol.sim.world import GoalRequest, World

    data, grid, _zones, keepout = _read(plan_path, zones_path, map_path)
    robot, start = data["robot"], data["start"]
    reach = drivable(grid, float(robot["radius_m"]), keepout, (start["x"], start["y"]))
    v_lin, v_ang = float(robot["v_lin_mps"]), float(robot["v_ang_radps"])
    limits = Limits(
        max_speed_mps=v_lin,
        max_turn_rate_radps=v_ang,
        max_accel_mps2=max(1.5, 5.0 * v_lin),
        max_ang_accel_radps2=max(3.0, 5.0 * v_ang),
    )
    world = World(grid, reach, RobotState(start["x"], start["y"], start["yaw"]), limits, dt_s=dt_s)
    keepout_distance = ndimage.distance_transform_edt(~keepout) * grid.resolution_m
    result = Drive()
    wps = data["waypoints"]
    next_sample = 0.0
    # to waypoint 0, then each loop: 1 .. n-1 and back to 0 (a loop starts when 0 is reached)
    goals = [0] + [k for _ in range(loops) for k in (*range(1, len(wps)), 0)]
    for number, k in enumerate(goals):
        w = wps[k]
        goal_id = f"g{number}"
        events = world.submit(GoalRequest(goal_id, float(w["x"]), float(w["y"]), float(w["yaw"])))
        done = None
        for _ in range(2_000_000):
            for event in events:
                if event.goal_id == goal_id and event.state in ("reached", "failed", "canceled"):
                    done = event
            if done is not None:
                break
            events = world.step()
            state = world.state
            cell = _cell(grid, state.x_m, state.y_m)
            if keepout.any() and 0 <= cell[0] < grid.rows and 0 <= cell[1] < grid.cols:
                result.min_keepout_distance_m = min(
                    result.min_keepout_distance_m, float(keepout_distance[cell])
                )
            if world.time_s >= next_sample:
                result.samples.append((world.time_s, state.x_m, state.y_m, state.yaw_rad))
                next_sample += sample_s
        if done is None or done.state != "reached":
            result.failures.append(f"goal {number} (waypoint {k}): {done}")
        # the moment the camera faces the waypoint's yaw is always a sample
        state = world.state
        result.samples.append((world.time_s, state.x_m, state.y_m, state.yaw_rad))
        if k == 0:
            result.loop_starts_s.append(world.time_s)
    return result


def driven_revisit(
    driven: Drive, plan_path: Path, zones_path: Path, map_path: Path | None = None
) -> dict[str, Any]:
    """Per zone the worst and mean per-cell gap between sightings from the driven poses,
    counting gaps that end after the first loop (the warm-up), up to the last loop's end.

    Over the zone's cells the plan's waypoints see (as the revisit monitor reports over the
    plan's seen cells): a cell glimpsed only on the way, from a pose the next loop samples
    differently, has no period to keep.
    """
    data = json.loads(plan_path.read_text())
    grid = load_map(map_path or data["map"]["path"])
    zones = [z for z in zone_masks(zones_path, grid) if z.kind == "zone"]
    occupied = grid.occupancy == judge.OCCUPIED
    res = grid.resolution_m
    fov = math.radians(float(data["sensor"]["fov_deg"]))
    range_cells = float(data["sensor"]["range_m"]) / res
    floor = _floor(grid, (data["start"]["x"], data["start"]["y"]))
    begin, end = driven.loop_starts_s[1], driven.loop_starts_s[-1]
    out: dict[str, Any] = {"loops_s": np.diff(driven.loop_starts_s).tolist()}
    for zone in zones:
        targets = zone.cells & floor
        planned = np.zeros(targets.shape, dtype=bool)
        for seen in _waypoint_sightings(data, grid, targets):
            planned |= seen
        targets = planned
        rows, cols = np.nonzero(targets)
        last = np.full(targets.shape, np.nan)
        worst = np.full(targets.shape, np.nan)
        box = (
            rows.min() - range_cells,
            rows.max() + range_cells,
            cols.min() - range_cells,
            cols.max() + range_cells,
        )
        for t, x, y, yaw in driven.samples:
            if t > end + 1e-9:
                break
            row, col = _cell(grid, x, y)
            if not (box[0] <= row <= box[1] and box[2] <= col <= box[3]):
                continue
            seen = judge.seen_from(
                occupied, row + 0.5, col + 0.5, yaw - grid.origin.yaw_rad, fov, range_cells, targets
            )
            seen &= targets
            if t >= begin - 1e-9:
                gap = t - last[seen]
                worst[seen] = np.fmax(worst[seen], gap)
            last[seen] = t
        # a cell not seen since the warm-up's last sighting: the gap is still open at the end
        open_gap = end - last[targets]
        values = np.fmax(worst[targets], np.where(np.isnan(last[targets]), np.nan, open_gap))
        seen_values = values[np.isfinite(values)]
        top = float(seen_values.max()) if seen_values.size else 0.0
        loop_s = float(np.max(np.diff(driven.loop_starts_s)))
        out[zone.name] = {
            "deadline_s": zone.deadline_s,
            "floor_cells": int(targets.sum()),
            "seen_cells": int(seen_values.size),
            "worst_revisit_s": top,
            "p99_revisit_s": float(np.percentile(seen_values, 99)) if seen_values.size else 0.0,
            "mean_revisit_s": float(seen_values.mean()) if seen_values.size else 0.0,
            # cells the waypoints see by the rule's ties (a centre exactly on the FoV edge or
            # at the range) that the driven pose, a few mrad off, missed for a whole loop
            "cells_missing_a_loop": int((seen_values > loop_s * 1.01).sum()),
            "lateness": None if zone.deadline_s is None else top / zone.deadline_s,
        }
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("plan", type=Path)
    parser.add_argument("zones", type=Path)
    parser.add_argument("--map", type=Path)
    parser.add_argument("--loops", type=int, default=0, help="also drive this many loops")
    args = parser.parse_args(argv)
    result = judge_zoned(args.plan, args.zones, args.map)
    if args.loops:
        driven = drive(args.plan, args.zones, loops=args.loops, map_path=args.map)
        result["driven"] = driven_revisit(driven, args.plan, args.zones, args.map)
        result["driven"]["failures"] = driven.failures
        result["driven"]["min_keepout_distance_m"] = driven.min_keepout_distance_m
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
