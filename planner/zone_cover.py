"""Extra camera poses so that a zone is seen to its own coverage target.

The selection (``planner/selection.py``) sees ``coverage_target`` of the whole floor; a
small zone can lie mostly in the remaining few percent (on the bundled yard the battery bays
behind their material piles: 69 % seen). For each zone with a ``coverage_target``
(``ZoneSpec``; opt-in, because every added stop lengthens the zone's repeated visits) whose
seen share is below it, poses are added greedily before ordering:

* candidates: reachable cells on a lattice of ``_LATTICE_M`` within the camera range of an
  unseen cell of the zone, each with the headings of ``options.heading_step_deg``;
* gain of a pose: the zone's unseen floor cells it sees (the exact visibility rule:
  ``visible_disk`` + the FoV around the heading, bearings from the cell centre);
* the pose of largest gain is added until the zone's target is met or the best gain is
  below ``_MIN_GAIN_SHARE`` of the zone's cells (its last unseen cells are not worth a stop).

The added viewpoints have one heading option (their own); ``initial_order`` gets them
appended (the ordering's local search places them). Pure; no-op without zone targets.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from fare_patrol.planner.grid import Cell
from fare_patrol.planner.types import FreeSpace, PlanOptions, Selection, Viewpoint
from fare_patrol.planner.visibility import visible_disk
from fare_patrol.planner.zones import ZoneMap

__all__ = ["ZoneCover", "cover_zones"]

_LATTICE_M = 0.5
_MIN_GAIN_SHARE = 0.002
_MAX_ADDED = 64


@dataclass(frozen=True, slots=True, eq=False)
class ZoneCover:
    """The selection's viewpoints plus the added ones, the loop suggestion and what was done."""

    viewpoints: tuple[Viewpoint, ...]
    initial_order: tuple[int, ...] | None
    notes: tuple[str, ...]


@dataclass(frozen=True, slots=True, eq=False)
class _Candidate:
    cell: Cell
    ids: NDArray[np.intp]  # flat indices of the zone's floor cells it sees in 360 deg
    bearing_rad: NDArray[np.float64]  # their bearings, grid frame


def _candidates(
    free: FreeSpace, target: NDArray[np.bool_], unseen: NDArray[np.bool_], range_cells: float
) -> list[_Candidate]:
    grid = free.grid
    step = max(1, round(_LATTICE_M / grid.resolution_m))
    radius = math.ceil(range_cells)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    near = cv2.dilate(unseen.astype(np.uint8), kernel) > 0
    lattice = np.zeros(grid.shape, dtype=bool)
    lattice[::step, ::step] = True
    rows, cols = np.nonzero(lattice & near & np.asarray(free.reachable))
    occupied = grid.occupied
    out = []
    for row, col in zip(rows.tolist(), cols.tolist(), strict=True):
        window = visible_disk(occupied, (row + 0.5, col + 0.5), range_cells)
        w_rows, w_cols = window.shape
        box = target[window.row0 : window.row0 + w_rows, window.col0 : window.col0 + w_cols]
        hit_r, hit_c = np.nonzero(window.mask & box)
        if hit_r.size == 0:
            continue
        abs_r, abs_c = hit_r + window.row0, hit_c + window.col0
        bearing = np.arctan2(-(abs_r - row).astype(np.float64), (abs_c - col).astype(np.float64))
        own = (abs_r == row) & (abs_c == col)  # no bearing: never claimed (sector_mask's rule)
        ids = (abs_r * grid.cols + abs_c)[~own]
        out.append(_Candidate(Cell(row, col), ids.astype(np.intp), bearing[~own]))
    return out


def _best_heading(
    candidate: _Candidate, unseen_flat: NDArray[np.bool_], headings: NDArray[np.float64], fov: float
) -> tuple[int, float]:
    """``(gain, grid yaw)`` of the candidate's best heading on the cells still unseen."""
    open_ = unseen_flat[candidate.ids]
    if not open_.any():
        return 0, 0.0
    bearing = candidate.bearing_rad[open_]
    offset = np.abs((bearing[None, :] - headings[:, None] + math.pi) % (2 * math.pi) - math.pi)
    gains = (offset <= fov / 2.0).sum(axis=1)
    k = int(np.argmax(gains))
    return int(gains[k]), float(headings[k])


def cover_zones(
    free: FreeSpace, selection: Selection, zone_map: ZoneMap, options: PlanOptions
) -> ZoneCover:
    """The selection with poses added for the zones with a coverage target (module docstring)."""
    grid = free.grid
    floor = np.asarray(free.floor, dtype=bool)
    seen = np.asarray(selection.seen, dtype=bool) & floor
    sensor = options.sensor
    range_cells = sensor.range_m / grid.resolution_m
    headings = np.radians(np.arange(0.0, 360.0, options.heading_step_deg))
    headings = (headings + math.pi) % (2 * math.pi) - math.pi
    added: list[Viewpoint] = []
    notes: list[str] = []
    for zone in zone_map.zones:
        share = zone.spec.coverage_target
        if share is None:
            continue
        target = np.asarray(zone.cells) & floor
        total = int(target.sum())
        need = math.ceil(share * total - 1e-9)
        before = int((seen & target).sum())
        if before >= need or total == 0:
            continue
        unseen_flat = (target & ~seen).ravel().copy()
        candidates = _candidates(free, target, target & ~seen, range_cells)
        count = before
        min_gain = max(1, math.ceil(_MIN_GAIN_SHARE * total))
        zone_added = 0
        while count < need and zone_added < _MAX_ADDED and candidates:
            scored = [_best_heading(c, unseen_flat, headings, sensor.fov_rad) for c in candidates]
            k = int(np.argmax([gain for gain, _ in scored]))
            gain, yaw_grid = scored[k]
            if gain < min_gain:
                break
            chosen = candidates[k]
            offset = np.abs((chosen.bearing_rad - yaw_grid + math.pi) % (2 * math.pi) - math.pi)
            newly = chosen.ids[(offset <= sensor.fov_rad / 2.0) & unseen_flat[chosen.ids]]
            unseen_flat[newly] = False
            count += int(newly.size)
            yaw = grid.yaw_to_world(yaw_grid)
            added.append(Viewpoint(chosen.cell, yaw, int(newly.size), (yaw,)))
            zone_added += 1
        seen |= ~unseen_flat.reshape(grid.shape) & target
        notes.append(
            f"zone cover: {zone.name!r} {100 * before / total:.1f} % -> "
            f"{100 * count / total:.1f} % seen with {zone_added} added poses"
        )
    if not added:
        return ZoneCover(selection.viewpoints, selection.initial_order, tuple(notes))
    viewpoints = (*selection.viewpoints, *added)
    order = selection.initial_order
    extended: Sequence[int] | None = None
    if order is not None:
        extended = (*order, *range(len(selection.viewpoints), len(viewpoints)))
    return ZoneCover(viewpoints, None if extended is None else tuple(extended), tuple(notes))
