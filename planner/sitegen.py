"""Procedural recycling-yard maps in ROS map_server format (the project's own demo maps).

``generate_site(width_m, height_m, resolution_m, seed)`` draws, deterministically per seed:

* a band of unknown space outside a perimeter fence (what a SLAM run would not have mapped);
* an office/workshop building in the upper-left corner: a corridor with rooms on both sides,
  every room with a door onto the corridor and the corridor with a door onto the yard;
* a row of three-sided concrete material bays along the bottom fence, open towards the yard,
  some holding a pile of material;
* rows of 20 ft shipping containers (6.1 m x 2.4 m) with driving aisles between them;
* scattered pallets and bins, each placed only where it keeps 1 m of clearance to everything.

Every door and aisle is at least 0.9 m wide and scattered objects keep 1 m of clearance, so the free
space inside the fence is one 8-connected component. The layout scales with the site size
(a 100 m x 100 m site at 0.05 m, 4 M cells, draws in well under a second: only numpy slices
and a few ``cv2`` ellipses). Run ``python -m fare_patrol.planner.sitegen --seed 7 --out
configs/maps/recycling_yard`` to write ``recycling_yard.yaml`` + ``recycling_yard.pgm``.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from fare_patrol.planner.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, Pose
from fare_patrol.planner.map_io import save_map

__all__ = ["generate_site", "main"]

_MARGIN_M = 1.0  # unknown band outside the fence
_FENCE_M = 0.1
_WALL_M = 0.2
_BAY_WALL_M = 0.3
_CLEARANCE_M = 1.0


@dataclass(slots=True)
class _Canvas:
    """An image-oriented cell array drawn in metres (x right, y up from the lower-left corner)."""

    cells: NDArray[np.int8]
    resolution_m: float
    height_m: float

    def _cols(self, x0: float, x1: float) -> slice:
        width = self.cells.shape[1]
        return slice(
            min(width, max(0, round(x0 / self.resolution_m))),
            min(width, max(0, round(x1 / self.resolution_m))),
        )

    def _rows(self, y0: float, y1: float) -> slice:
        height = self.cells.shape[0]
        return slice(
            min(height, max(0, round((self.height_m - y1) / self.resolution_m))),
            min(height, max(0, round((self.height_m - y0) / self.resolution_m))),
        )

    def rect(self, x0: float, y0: float, x1: float, y1: float, state: int) -> None:
        self.cells[self._rows(y0, y1), self._cols(x0, x1)] = state

    def is_free(self, x0: float, y0: float, x1: float, y1: float) -> bool:
        block = self.cells[self._rows(y0, y1), self._cols(x0, x1)]
        return bool(block.size) and bool((block == FREE).all())

    def ellipse(self, cx: float, cy: float, rx: float, ry: float, angle_deg: float) -> None:
        layer = np.zeros(self.cells.shape, dtype=np.uint8)
        centre = (round(cx / self.resolution_m), round((self.height_m - cy) / self.resolution_m))
        axes = (max(1, round(rx / self.resolution_m)), max(1, round(ry / self.resolution_m)))
        cv2.ellipse(layer, centre, axes, -angle_deg, 0, 360, 1, thickness=-1)
        self.cells[layer.astype(bool)] = OCCUPIED


def _wall_with_doors(
    canvas: _Canvas,
    horizontal: bool,
    fixed: float,
    start: float,
    stop: float,
    doors: Sequence[tuple[float, float]],
) -> None:
    """A wall from ``start`` to ``stop`` along x (horizontal) or y; doors are (centre, width)."""
    cuts = sorted((centre - width / 2, centre + width / 2) for centre, width in doors)
    pieces: list[tuple[float, float]] = []
    position = start
    for low, high in cuts:
        if low > position:
            pieces.append((position, low))
        position = max(position, high)
    if position < stop:
        pieces.append((position, stop))
    half = _WALL_M / 2
    for low, high in pieces:
        if horizontal:
            canvas.rect(low, fixed - half, high, fixed + half, OCCUPIED)
        else:
            canvas.rect(fixed - half, low, fixed + half, high, OCCUPIED)


def _split(rng: np.random.Generator, start: float, stop: float, count: int) -> list[float]:
    """``count + 1`` increasing boundaries from start to stop with jittered spacing."""
    weights = rng.uniform(0.75, 1.25, size=count)
    edges = np.concatenate(([0.0], np.cumsum(weights) / weights.sum()))
    return [start + float(e) * (stop - start) for e in edges]


def _building(
    canvas: _Canvas, rng: np.random.Generator, x0: float, y0: float, x1: float, y1: float
) -> None:
    corridor_w = 1.8
    corridor_y = (y0 + y1) / 2 + float(rng.uniform(-0.5, 0.5))
    c_low, c_high = corridor_y - corridor_w / 2, corridor_y + corridor_w / 2
    # outer walls; the corridor opens onto the yard through a door in the east wall
    _wall_with_doors(canvas, True, y0, x0, x1, [])
    _wall_with_doors(canvas, True, y1, x0, x1, [])
    _wall_with_doors(canvas, False, x0, y0, y1, [])
    _wall_with_doors(canvas, False, x1, y0, y1, [(corridor_y, 1.4)])
    rooms = max(2, round((x1 - x0) / 5.0))
    for low, high, wall_y in ((y0, c_low, c_low), (c_high, y1, c_high)):
        edges = _split(rng, x0, x1, rooms)
        doors = []
        for left, right in itertools.pairwise(edges):
            width = right - left
            centre = left + float(rng.uniform(0.3, 0.7)) * width
            doors.append((centre, min(1.0, width - 0.6)))
        _wall_with_doors(canvas, True, wall_y, x0, x1, doors)
        for edge in edges[1:-1]:
            _wall_with_doors(canvas, False, edge, low, high, [])
        # some furniture against the outer wall of a few rooms
        for left, right in itertools.pairwise(edges):
            if rng.random() < 0.6:
                depth = 0.6
                length = float(rng.uniform(0.3, 0.5)) * (right - left)
                start = left + 0.4
                outer = low if wall_y == c_low else high
                inner = outer + depth if wall_y == c_low else outer - depth
                canvas.rect(start, min(outer, inner), start + length, max(outer, inner), OCCUPIED)


def _bays(canvas: _Canvas, rng: np.random.Generator, x0: float, x1: float, y0: float) -> None:
    bay_w, bay_d = 4.0, 5.0
    count = max(1, int((x1 - x0) // bay_w))
    half = _BAY_WALL_M / 2
    canvas.rect(x0, y0, x0 + count * bay_w, y0 + _BAY_WALL_M, OCCUPIED)  # back wall
    for index in range(count + 1):
        x = x0 + index * bay_w
        canvas.rect(x - half, y0, x + half, y0 + bay_d, OCCUPIED)
    for index in range(count):
        if rng.random() < 0.7:  # a pile of material, clear of the walls
            cx = x0 + (index + 0.5) * bay_w + float(rng.uniform(-0.3, 0.3))
            rx = float(rng.uniform(0.8, bay_w / 2 - 0.8))
            ry = float(rng.uniform(0.8, 1.6))
            cy = y0 + _BAY_WALL_M + 0.7 + ry
            canvas.ellipse(cx, cy, rx, ry, float(rng.uniform(-10, 10)))


def _containers(
    canvas: _Canvas, rng: np.random.Generator, x0: float, y0: float, x1: float, y1: float
) -> None:
    length, depth, aisle = 6.1, 2.4, 3.2
    y = y0
    while y + depth <= y1:
        x = x0 + float(rng.uniform(0.0, 1.5))
        while x + length <= x1:
            if rng.random() < 0.85:
                canvas.rect(x, y, x + length, y + depth, OCCUPIED)
            x += length + float(rng.uniform(1.0, 2.5))
        y += depth + aisle + float(rng.uniform(0.0, 1.0))


def _scatter(
    canvas: _Canvas,
    rng: np.random.Generator,
    x0: float,
    y0: float,
    x1: float,
    y1: float,
    count: int,
) -> None:
    placed = 0
    for _ in range(count * 20):
        if placed >= count:
            break
        x = float(rng.uniform(x0, x1))
        y = float(rng.uniform(y0, y1))
        if rng.random() < 0.5:  # a pallet stack
            w, h = float(rng.uniform(0.8, 1.4)), float(rng.uniform(0.8, 1.2))
            if canvas.is_free(
                x - _CLEARANCE_M, y - _CLEARANCE_M, x + w + _CLEARANCE_M, y + h + _CLEARANCE_M
            ):
                canvas.rect(x, y, x + w, y + h, OCCUPIED)
                placed += 1
        else:  # a bin
            r = float(rng.uniform(0.3, 0.6))
            reach = r + _CLEARANCE_M
            if canvas.is_free(x - reach, y - reach, x + reach, y + reach):
                canvas.ellipse(x, y, r, r, 0.0)
                placed += 1


def generate_site(
    width_m: float = 40.0, height_m: float = 30.0, resolution_m: float = 0.05, seed: int = 7
) -> OccupancyGrid:
    """A recycling yard of ``width_m`` x ``height_m`` (>= 24 m x 20 m), deterministic per seed."""
    if not (width_m >= 24.0 and height_m >= 20.0):
        raise ValueError(f"site must be at least 24 m x 20 m, got {width_m} x {height_m}")
    if not resolution_m > 0.0:
        raise ValueError(f"resolution_m must be positive, got {resolution_m}")
    rng = np.random.default_rng(seed)
    rows = round(height_m / resolution_m)
    cols = round(width_m / resolution_m)
    canvas = _Canvas(np.full((rows, cols), UNKNOWN, dtype=np.int8), resolution_m, height_m)
    m = _MARGIN_M
    canvas.rect(m, m, width_m - m, height_m - m, OCCUPIED)  # fence ...
    canvas.rect(m + _FENCE_M, m + _FENCE_M, width_m - m - _FENCE_M, height_m - m - _FENCE_M, FREE)
    inner_x0, inner_y0 = m + _FENCE_M, m + _FENCE_M
    inner_x1, inner_y1 = width_m - m - _FENCE_M, height_m - m - _FENCE_M
    inner_w, inner_h = inner_x1 - inner_x0, inner_y1 - inner_y0

    bw = min(30.0, max(8.0, 0.38 * inner_w))
    # keep a 3 m driving lane between the building and the bays below it
    bh = min(22.0, max(7.0, 0.40 * inner_h), inner_h - 1.5 - (5.0 + _BAY_WALL_M + 3.0))
    bx0, by1 = inner_x0 + 1.5, inner_y1 - 1.5
    _building(canvas, rng, bx0, by1 - bh, bx0 + bw, by1)

    bays_x1 = inner_x0 + 0.62 * inner_w
    _bays(canvas, rng, inner_x0 + 2.0, bays_x1, inner_y0)

    cx0 = max(bx0 + bw + 4.0, inner_x0 + 0.55 * inner_w)
    _containers(canvas, rng, cx0, inner_y0 + 7.5, inner_x1 - 2.0, inner_y1 - 2.5)

    scatter_count = max(4, round(inner_w * inner_h / 60.0))
    _scatter(
        canvas, rng, inner_x0 + 1.0, inner_y0 + 6.5, inner_x1 - 2.0, inner_y1 - 1.0, scatter_count
    )
    return OccupancyGrid(
        canvas.cells,
        resolution_m,
        Pose(0.0, 0.0, 0.0),
        source=f"<sitegen seed={seed} {width_m:g}x{height_m:g} m @ {resolution_m:g} m>",
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: write a generated site as map_server YAML + PGM."""
    parser = argparse.ArgumentParser(
        prog="python -m fare_patrol.planner.sitegen", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--out", required=True, help="output path without extension (or .yaml)")
    parser.add_argument("--width-m", type=float, default=40.0)
    parser.add_argument("--height-m", type=float, default=30.0)
    parser.add_argument("--resolution-m", type=float, default=0.05)
    args = parser.parse_args(argv)
    out = Path(args.out)
    yaml_path = out if out.suffix == ".yaml" else out.with_name(out.name + ".yaml")
    try:
        grid = generate_site(args.width_m, args.height_m, args.resolution_m, args.seed)
        path = save_map(grid, yaml_path)
    except (ValueError, OSError) as error:
        print(f"sitegen: {error}", file=sys.stderr)
        return 2
    except Exception as error:  # noqa: BLE001 - one line, never a traceback
        # (PlanningError from save_map)
        print(f"sitegen: {error}", file=sys.stderr)
        return 1
    free_m2 = float((grid.occupancy == FREE).sum()) * grid.resolution_m**2
    print(
        f"wrote {path} ({grid.cols} x {grid.rows} cells, {free_m2:.0f} m^2 free, seed {args.seed})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
