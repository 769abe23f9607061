"""Benchmark of the visibility kernel (planner/visibility.py) -> benchmarks/results/visibility.md.

Measures ``visible_disk`` at lattice positions (cell centres: cached target geometry) and at
arbitrary continuous positions (uncached), and ``seen_from_pose`` with a 90 deg / 5 m sensor,
on the real maps (../shared/maps, skipped when absent) and a generated 100 m x 100 m site.
Every figure is the median over ``--repeats`` runs of ``--poses`` random reachable poses.

Run: ``.venv/bin/python benchmarks/bench_visibility.py [--poses 200 --repeats 5 --seed 0]``
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from planner.free_space import compute_free_space
from planner.grid import Cell, OccupancyGrid, Pose
from planner.map_io import load_map
from planner.sitegen import generate_site
from planner.types import SensorModel
from planner.visibility import seen_from_pose, visible_disk

HERE = Path(__file__).resolve().parent
SHARED = HERE.parent.parent / "shared" / "maps"


def _machine() -> str:
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}"
    )


def _median_ms(run: Callable[[], None], count: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append((time.perf_counter() - start) / count * 1e3)
    return statistics.median(times)


def _bench(name: str, grid: OccupancyGrid, poses: int, repeats: int, seed: int) -> str:
    rng = np.random.default_rng(seed)
    space = compute_free_space(grid, 0.15)
    cells = np.argwhere(space.reachable)
    picked = cells[rng.choice(len(cells), size=poses)]
    occupied = grid.occupied
    range_cells = 5.0 / grid.resolution_m
    centres = [(r + 0.5, c + 0.5) for r, c in picked]
    jitter = rng.uniform(-0.5, 0.5, size=(poses, 2))
    continuous = [
        (r + 0.5 + dr, c + 0.5 + dc) for (r, c), (dr, dc) in zip(picked, jitter, strict=True)
    ]
    sensor = SensorModel.from_degrees(90.0, 5.0)
    world = []
    for (r, c), (dr, dc), yaw in zip(picked, jitter, rng.uniform(-3.14, 3.14, poses), strict=True):
        x_m, y_m = grid.cell_to_world(Cell(int(r), int(c)))
        res = grid.resolution_m
        world.append(Pose(x_m + dc * res, y_m - dr * res, float(yaw)))

    def lattice() -> None:
        for centre in centres:
            visible_disk(occupied, centre, range_cells)

    def arbitrary() -> None:
        for centre in continuous:
            visible_disk(occupied, centre, range_cells)

    def pose() -> None:
        for item in world:
            seen_from_pose(grid, item, sensor, occupied=occupied)

    lattice()  # warm the geometry cache once
    figures = [_median_ms(run, poses, repeats) for run in (lattice, arbitrary, pose)]
    return (
        f"| {name} | {grid.cols} x {grid.rows} @ {grid.resolution_m:g} m | {range_cells:.0f} | "
        + " | ".join(f"{value:.2f}" for value in figures)
        + " |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--poses", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rows = []
    for name in ("house", "warehouse", "warehouse_large"):
        path = SHARED / name / "map.yaml"
        if path.exists():
            rows.append(_bench(name, load_map(path), args.poses, args.repeats, args.seed))
        else:
            rows.append(f"| {name} | (absent: {path}) | | | | |")
    site = generate_site(100.0, 100.0, 0.05, seed=3)
    rows.append(_bench("sitegen 100 m, seed 3", site, args.poses, args.repeats, args.seed))
    text = "\n".join(
        [
            "## Visibility kernel",
            "",
            f"Machine: {_machine()}. `benchmarks/bench_visibility.py --poses {args.poses} "
            f"--repeats {args.repeats} --seed {args.seed}`: median over {args.repeats} runs of the "
            f"mean time per call over {args.poses} random reachable positions "
            "(robot radius 0.15 m), range 5 m, exact rule (planner/visibility.py).",
            "",
            "| map | cells | range [cells] | visible_disk at cell centres [ms] "
            "| visible_disk at arbitrary points [ms] | seen_from_pose 90 deg / 5 m [ms] |",
            "|---|---|---|---|---|---|",
            *rows,
            "",
            "Cell-centre calls reuse the cached target geometry (sorted directions) of their "
            "sub-cell offset; arbitrary points pay for the sort each time.",
            "",
        ]
    )
    out = HERE / "results" / "visibility.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()
