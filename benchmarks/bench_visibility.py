"""Benchmark of the visibility kernel (planner/visibility.py) -> benchmarks/results/visibility.md.

Measures ``visible_disk`` at lattice positions (cell centres: cached target geometry) and at
arbitrary continuous positions (uncached), and ``seen_from_pose`` with a 90 deg / 5 m sensor,
on the real maps (../shared/maps, skipped when absent) and a generated 100 m x 100 m site.
Every figure is the median over ``--repeats`` runs of ``--poses`` random reachable poses.

Run: ``.venv/bin/python benchmarks/bench_visibility.py [--poses 200 --repeats 5 --seed 0]``
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared" / "maps"
sys.path.insert(0, str(ROOT))

from benchmarks._common import machine, median_s, write_section  # noqa: E402
from fare_patrol.planner.free_space import compute_free_space  # noqa: E402
from fare_patrol.planner.grid import Cell, OccupancyGrid, Pose  # noqa: E402
from fare_patrol.planner.map_io import load_map  # noqa: E402
from fare_patrol.planner.sitegen import generate_site  # noqa: E402
from fare_patrol.planner.types import SensorModel  # noqa: E402
from fare_patrol.planner.visibility import seen_from_pose, visible_disk  # noqa: E402


def _median_ms(run: Callable[[], None], count: int, repeats: int) -> float:
    """Median over ``repeats`` runs of the mean time of one of ``count`` calls [ms]."""
    return median_s(run, repeats)[0] / count * 1e3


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
    write_section(
        "visibility",
        [
            "## Visibility kernel",
            "",
            f"Machine: {machine(f'numpy {np.__version__}')}. "
            f"`benchmarks/bench_visibility.py --poses {args.poses} "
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
        ],
    )


if __name__ == "__main__":
    main()
