"""Benchmark: ``planner.render.render_plan`` time for plan / trajectory / heat-map pictures.

Waypoints are random reachable free cells (seeded) with random headings, visited in a
nearest-neighbour order; the loop is the straight polyline through them (the renderer's cost
does not depend on how the loop was found). Cases: many waypoints on house (500 x 500 cells),
the warehouse_large map (1536 x 1504 cells at 0.02 m, 250-cell range) with a plan-sized
waypoint count, each with the default ``wedges="visible"`` (exact footprints) and with
``"sector"`` for comparison, plus the idleness heat map of warehouse_large.

    .venv/bin/python benchmarks/bench_render.py [--runs 5] [--seed 0]

Writes benchmarks/results/render.md.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks._common import machine, median_s, write_section  # noqa: E402
from fare_patrol.planner.grid import OccupancyGrid  # noqa: E402
from fare_patrol.planner.map_io import load_map  # noqa: E402
from fare_patrol.planner.render import render_plan  # noqa: E402
from fare_patrol.planner.types import SensorModel, Waypoint  # noqa: E402

MAPS = ROOT.parent / "shared" / "maps"


def synthetic_plan(grid: OccupancyGrid, count: int, seed: int) -> tuple[list[Waypoint], np.ndarray]:
    """``count`` random free-cell waypoints in nearest-neighbour order and the closed loop."""
    rng = np.random.default_rng(seed)
    rows, cols = np.nonzero(grid.free)
    pick = rng.choice(len(rows), size=count, replace=False)
    xs, ys = grid.cells_to_world(rows[pick], cols[pick])
    points = np.stack([xs, ys], axis=1)
    order = [0]
    left = set(range(1, count))
    while left:
        last = points[order[-1]]
        nearest = min(left, key=lambda k: float(np.hypot(*(points[k] - last))))
        order.append(nearest)
        left.remove(nearest)
    points = points[order]
    yaws = rng.uniform(-math.pi, math.pi, size=count)
    waypoints = [
        Waypoint(float(x), float(y), float(t)) for (x, y), t in zip(points, yaws, strict=True)
    ]
    return waypoints, np.vstack([points, points[:1]])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    house = load_map(MAPS / "house" / "map.yaml")
    large = load_map(MAPS / "warehouse_large" / "map.yaml")
    sensor = SensorModel.from_degrees(90.0, 5.0)
    house_wp, house_path = synthetic_plan(house, 300, args.seed)
    large_wp, large_path = synthetic_plan(large, 40, args.seed)
    trajectory = large_path + 0.05
    heat = np.where(large.free, np.linspace(0.0, 600.0, large.cols)[None, :], np.nan)
    seen = house.free

    cases: list[tuple[str, Callable[[], object]]] = []
    for wedges in ("visible", "sector"):
        cases.append(
            (
                f"house 500 x 500, 300 waypoints, 90 deg / 5 m, seen + loop, wedges={wedges}",
                lambda w=wedges: render_plan(
                    house,
                    seen=seen,
                    waypoints=house_wp,
                    path_m=house_path,
                    sensor=sensor,
                    wedges=w,  # type: ignore[arg-type]
                    title="bench",
                ),
            )
        )
    cases.append(
        (
            "house 500 x 500, 300 waypoints, 58 deg / 1.3 m (the 300-waypoint plan's camera)",
            lambda: render_plan(
                house,
                seen=seen,
                waypoints=house_wp,
                path_m=house_path,
                sensor=SensorModel.from_degrees(58.4, 1.3),
                title="bench",
            ),
        )
    )
    for wedges in ("visible", "sector"):
        cases.append(
            (
                f"warehouse_large 1536 x 1504, 40 waypoints, loop + driven, wedges={wedges}",
                lambda w=wedges: render_plan(
                    large,
                    waypoints=large_wp,
                    path_m=large_path,
                    trajectory_m=trajectory,
                    sensor=sensor,
                    wedges=w,  # type: ignore[arg-type]
                    waypoint_colors_bgr=[(60, 180, 60)] * len(large_wp),
                    title="bench",
                ),
            )
        )
    cases.append(
        (
            "warehouse_large 1536 x 1504, idleness heat map, 40 waypoints",
            lambda: render_plan(
                large, waypoints=large_wp, heat=heat, heat_label="longest time unseen [s]"
            ),
        )
    )

    lines = [
        "## Pictures (benchmarks/bench_render.py)",
        "",
        f"Machine: {machine()}; load average {os.getloadavg()[0]:.1f} at the start. "
        f"Median of {args.runs} runs of `render_plan` (in-memory image, no PNG encoding), "
        f"seed {args.seed}; random reachable waypoints, nearest-neighbour loop.",
        "",
        "| case | median [s] | runs [s] |",
        "|---|---|---|",
    ]
    for name, work in cases:
        median, times = median_s(work, args.runs)
        runs = ", ".join(f"{t:.2f}" for t in times)
        lines.append(f"| {name} | {median:.2f} | {runs} |")
        print(lines[-1], flush=True)
    lines += [
        "",
        "Almost all of the `visible` time is one exact `seen_from_pose` per waypoint (the",
        "planner's kernel, see visibility.md); the drawing itself is the `sector` row.",
    ]
    print(f"wrote {write_section('render', lines, echo=False)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
