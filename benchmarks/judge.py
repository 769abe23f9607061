"""Independent evaluator of a plan.json: the rules of the issue, implemented from scratch.

Only map loading comes from the planner (``planner.map_io.load_map``); free space, the
visibility rule, the 8-connected shortest paths, the headings and the revisit time are
re-implemented here, literally after the issue text:

* seen: cell centre within range, within +-FoV/2 of the yaw, and the segment from the
  waypoint to that centre crosses no occupied cell (through a grid corner it is blocked only
  when both cells beside the corner are occupied); coverage = seen cells / free cells of the
  8-connected free component the start lies in;
* loop: 8-connected shortest path (diagonal = sqrt 2 cells) between consecutive waypoints on
  free cells whose centre is farther than the robot radius from every non-free cell centre
  (outside the map counts as non-free), the component of the start;
* rotation at a waypoint = |arrival heading -> yaw| + |yaw -> departure heading|, headings
  from the path point 0.5 m before the waypoint / to the point 0.5 m after it;
* revisit time = length / v_lin + rotation / v_ang.

Usage: ``python benchmarks/judge.py plan.json [--map MAP.yaml]`` prints a JSON object.
"""

from __future__ import annotations

import argparse
import heapq
import itertools
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fare_patrol.planner.map_io import load_map  # noqa: E402

FREE, OCCUPIED = 0, 100
EIGHT = np.ones((3, 3), dtype=bool)


def _rc(grid: Any, x: float, y: float) -> tuple[float, float]:
    """Continuous (row, col) of a world point; cell centres at k + 0.5."""
    row_f, col_f = grid.world_to_rc((x, y))
    return float(row_f), float(col_f)


def seen_from(
    occupied: np.ndarray,
    row_f: float,
    col_f: float,
    yaw_grid: float,
    fov: float,
    range_cells: float,
    targets: np.ndarray | None = None,
) -> np.ndarray:
    """Boolean mask of the cells seen from a continuous position, by line-crossing tests.

    ``targets`` (optional, map-shaped bool): only these cells are tested (the others are
    reported unseen), which makes per-zone checks cheap.
    """
    n_rows, n_cols = occupied.shape
    r_lo = max(0, math.floor(row_f - range_cells) - 1)
    r_hi = min(n_rows, math.ceil(row_f + range_cells) + 2)
    c_lo = max(0, math.floor(col_f - range_cells) - 1)
    c_hi = min(n_cols, math.ceil(col_f + range_cells) + 2)
    rows, cols = np.mgrid[r_lo:r_hi, c_lo:c_hi]
    tr = rows.ravel() + 0.5
    tc = cols.ravel() + 0.5
    dy_up = -(tr - row_f)  # world y grows upward = decreasing row
    dx = tc - col_f
    dist = np.hypot(dx, dy_up)
    bearing = np.arctan2(dy_up, dx)
    off = np.abs((bearing - yaw_grid + math.pi) % (2 * math.pi) - math.pi)
    cand = (dist <= range_cells) & ((off <= fov / 2) | (dist == 0))
    if targets is not None:
        cand &= targets[r_lo:r_hi, c_lo:c_hi].ravel()
    tr, tc = tr[cand], tc[cand]
    blocked = np.zeros(tr.shape, dtype=bool)

    def occ(r: np.ndarray, c: np.ndarray) -> np.ndarray:
        inside = (r >= 0) & (r < n_rows) & (c >= 0) & (c < n_cols)
        out = np.ones(r.shape, dtype=bool)  # outside the map: treat as occupied
        out[inside] = occupied[r[inside], c[inside]]
        return out

    # the target cell itself
    blocked |= occ(np.floor(tr).astype(int), np.floor(tc).astype(int))
    for axis in (0, 1):
        p0 = row_f if axis == 0 else col_f
        p1 = tr if axis == 0 else tc
        q0 = col_f if axis == 0 else row_f
        q1 = tc if axis == 0 else tr
        lo = np.minimum(p0, p1)
        hi = np.maximum(p0, p1)
        k_first = np.floor(lo) + 1
        span = int(np.max(np.ceil(hi) - k_first + 1)) if tr.size else 0
        for step in range(max(0, span)):
            k = k_first + step
            active = (k > lo) & (k < hi)
            if not active.any():
                continue
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.where(active, (k - p0) / np.where(active, p1 - p0, 1.0), 0.0)
            q = np.where(active, q0 + t * (q1 - q0), 0.0)
            qi = np.floor(q)
            corner = active & (np.abs(q - np.round(q)) < 1e-9)
            plain = active & ~corner
            ki = k.astype(int)
            # a plain crossing of line k: the cells on both sides (both lie on the segment)
            a_r, a_c = (ki - 1, qi.astype(int)) if axis == 0 else (qi.astype(int), ki - 1)
            b_r, b_c = (ki, qi.astype(int)) if axis == 0 else (qi.astype(int), ki)
            hit = occ(a_r, a_c) | occ(b_r, b_c)
            blocked |= plain & hit
            # a corner: the two cells on the segment, and the two beside it (both needed)
            qr = np.round(q).astype(int)
            if axis == 0:
                rr, cc = ki, qr
            else:
                rr, cc = qr, ki
            d_r = np.sign(tr - row_f).astype(int)
            d_c = np.sign(tc - col_f).astype(int)
            # cells around corner (rr, cc): rows rr-1/rr, cols cc-1/cc
            r_from = np.where(d_r > 0, rr - 1, rr)
            r_to = np.where(d_r > 0, rr, rr - 1)
            c_from = np.where(d_c > 0, cc - 1, cc)
            c_to = np.where(d_c > 0, cc, cc - 1)
            on_seg = occ(r_from, c_from) | occ(r_to, c_to)
            beside = occ(r_from, c_to) & occ(r_to, c_from)
            blocked |= corner & (on_seg | beside)
    mask = np.zeros(occupied.shape, dtype=bool)
    seen_r = np.floor(tr[~blocked]).astype(int)
    seen_c = np.floor(tc[~blocked]).astype(int)
    mask[seen_r, seen_c] = True
    return mask


def dijkstra_path(
    reach: np.ndarray, start: tuple[int, int], goal: tuple[int, int]
) -> list[tuple[int, int]]:
    """8-connected shortest path on ``reach`` (heapq Dijkstra, stops at the goal)."""
    if start == goal:
        return [start]
    n_rows, n_cols = reach.shape
    dist = {start: 0.0}
    prev: dict[tuple[int, int], tuple[int, int]] = {}
    heap = [(0.0, start)]
    steps = [(-1, 0, 1.0), (1, 0, 1.0), (0, -1, 1.0), (0, 1, 1.0)] + [
        (dr, dc, math.sqrt(2.0)) for dr in (-1, 1) for dc in (-1, 1)
    ]
    done = set()
    while heap:
        d, cell = heapq.heappop(heap)
        if cell in done:
            continue
        done.add(cell)
        if cell == goal:
            break
        r, c = cell
        for dr, dc, w in steps:
            nr, nc = r + dr, c + dc
            if 0 <= nr < n_rows and 0 <= nc < n_cols and reach[nr, nc]:
                nd = d + w
                if nd < dist.get((nr, nc), math.inf) - 1e-12:
                    dist[(nr, nc)] = nd
                    prev[(nr, nc)] = cell
                    heapq.heappush(heap, (nd, (nr, nc)))
    if goal not in done:
        raise ValueError(f"no path from {start} to {goal}")
    path = [goal]
    while path[-1] != start:
        path.append(prev[path[-1]])
    return path[::-1]


def heading_at_offset(cells: list[tuple[int, int]], offset_cells: float) -> float:
    """Grid-frame heading from cells[0] to the point offset_cells along the centre polyline."""
    if len(cells) < 2:
        return math.nan
    walked = 0.0
    target = cells[-1]
    point: tuple[float, float] = (float(target[0]), float(target[1]))
    for a, b in itertools.pairwise(cells):
        seg = math.hypot(b[0] - a[0], b[1] - a[1])
        if walked + seg >= offset_cells:
            f = (offset_cells - walked) / seg
            point = (a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]))
            break
        walked += seg
    d_row = point[0] - cells[0][0]
    d_col = point[1] - cells[0][1]
    return math.atan2(-d_row, d_col)


def turn(a: float, b: float) -> float:
    if math.isnan(a) or math.isnan(b):
        return 0.0
    return abs((b - a + math.pi) % (2 * math.pi) - math.pi)


def judge(plan_path: Path, map_path: Path | None = None) -> dict[str, Any]:
    data = json.loads(plan_path.read_text())
    grid = load_map(map_path or data["map"]["path"])
    occ = grid.occupancy
    free = occ == FREE
    occupied = occ == OCCUPIED
    res = grid.resolution_m
    fov = math.radians(float(data["sensor"]["fov_deg"]))
    range_cells = float(data["sensor"]["range_m"]) / res
    radius_cells = float(data["robot"]["radius_m"]) / res
    v_lin = float(data["robot"]["v_lin_mps"])
    v_ang = float(data["robot"]["v_ang_radps"])
    start = data["start"]
    s_rc = _rc(grid, float(start["x"]), float(start["y"]))
    s_cell = (math.floor(s_rc[0]), math.floor(s_rc[1]))
    labels, _ = ndimage.label(free, structure=EIGHT)
    floor = labels == labels[s_cell]
    padded = np.pad(free, 1, constant_values=False)
    clearance = ndimage.distance_transform_edt(padded)[1:-1, 1:-1]
    traversable = free & (clearance > radius_cells + 1e-6)
    t_labels, _ = ndimage.label(traversable, structure=EIGHT)
    if not traversable[s_cell]:
        raise ValueError(f"start {s_cell} is not traversable")
    reach = t_labels == t_labels[s_cell]
    wps = data["waypoints"]
    cells: list[tuple[int, int]] = []
    seen = np.zeros(occ.shape, dtype=bool)
    problems: list[str] = []
    for k, w in enumerate(wps):
        row_f, col_f = _rc(grid, float(w["x"]), float(w["y"]))
        cell = (math.floor(row_f), math.floor(col_f))
        if not (0 <= cell[0] < occ.shape[0] and 0 <= cell[1] < occ.shape[1]) or not reach[cell]:
            problems.append(f"waypoint {k} at {cell} is not in the reachable space")
        cells.append(cell)
        yaw_grid = float(w["yaw"]) - grid.origin.yaw_rad
        seen |= seen_from(occupied, row_f, col_f, yaw_grid, fov, range_cells)
    seen &= floor
    n = len(cells)
    length_cells = 0.0
    rotation = 0.0
    offset = 0.5 / res
    legs = []
    if not problems and n > 1:
        legs = [dijkstra_path(reach, cells[k], cells[(k + 1) % n]) for k in range(n)]
    for leg in legs:
        length_cells += sum(
            math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in itertools.pairwise(leg)
        )
    for k in range(n if legs else 0):
        yaw_grid = float(wps[k]["yaw"]) - grid.origin.yaw_rad
        incoming = legs[(k - 1) % n]
        back = heading_at_offset(incoming[::-1], offset)
        arrive = math.nan if math.isnan(back) else back + math.pi
        depart = heading_at_offset(legs[k], offset)
        rotation += turn(arrive, yaw_grid) + turn(yaw_grid, depart)
    length_m = length_cells * res
    return {
        "plan": str(plan_path),
        "waypoints": n,
        "coverage": float(seen.sum() / floor.sum()),
        "seen_cells": int(seen.sum()),
        "floor_cells": int(floor.sum()),
        "length_m": length_m,
        "rotation_rad": rotation,
        "revisit_time_s": length_m / v_lin + rotation / v_ang,
        "problems": problems,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("plan", type=Path)
    parser.add_argument("--map", type=Path)
    args = parser.parse_args(argv)
    print(json.dumps(judge(args.plan, args.map), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
