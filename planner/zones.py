"""Zones of a site: places that must be seen more often, places the robot must not drive.

Two kinds (``docs/zones.md``):

* a **zone** (``kind="zone"``) is a set of cells with an optional revisit deadline
  ``revisit_deadline_s`` and a ``weight``; the priority stage (``planner/priority.py``)
  visits a zone with a deadline often enough that each of its seen cells is sighted again
  within the deadline (or as nearly as possible), and the metrics report every zone's
  worst and mean per-place revisit period;
* a **keepout** area (``kind="keepout"``) must never be driven: free space inflates it by
  the robot radius like an obstacle (``free_space.compute_free_space(keepout=...)``), so no
  leg enters it and no waypoint stands in it, while its cells stay part of the floor and may
  be seen and counted for coverage.

A zone is described map-independently by a :class:`ZoneSpec` (a polygon in the map frame or
a value of a mask image aligned with the map; read and validated by
``planner/zones_file.py``) and becomes cells of one grid with :func:`rasterize_zones`
(polygon rule: a cell belongs when its centre lies in the polygon, ``planner/polygons.py``).
The result, a :class:`ZoneMap`, is frozen: grid-shaped read-only masks. Zones may overlap
each other and keepout areas.

``encode_cells`` / ``decode_cells`` give the compact row-major run-length form plan.json
stores, so a plan carries its zones' cells without the zones file. ``write_keepout_mask``
writes the keepout cells as a Nav2 keepout filter mask (map_server YAML + PGM aligned with
the map) for a navigation stack that plans its own paths.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from fare_patrol.planner.errors import ZoneFormatError
from fare_patrol.planner.grid import FREE, OCCUPIED, OccupancyGrid

__all__ = [
    "Zone",
    "ZoneKind",
    "ZoneMap",
    "ZonePlan",
    "ZoneSpec",
    "ZonesFile",
    "decode_cells",
    "encode_cells",
    "rasterize_zones",
    "write_keepout_mask",
]

ZoneKind = Literal["zone", "keepout"]
Polygon = tuple[tuple[float, float], ...]


@dataclass(frozen=True, slots=True)
class ZoneSpec:
    """One entry of a zones file, independent of any grid.

    Exactly one of ``polygon_m`` (map-frame vertices, a simple polygon, not closed) and
    ``mask_value`` (the 8-bit value of the zone's pixels in the file's mask image) is set.
    ``revisit_deadline_s`` is ``None`` for a zone without a deadline (and for keepout);
    ``weight`` scales the zone's lateness when deadlines cannot all be met.
    ``coverage_target`` (a fraction, ``None``: none) asks for extra camera poses until that
    share of the zone's floor is seen (``planner/zone_cover.py``). ``where`` names the entry
    in messages (``"zones[0]"``).
    """

    name: str
    kind: ZoneKind = "zone"
    polygon_m: Polygon = ()
    mask_value: int | None = None
    revisit_deadline_s: float | None = None
    weight: float = 1.0
    where: str = ""
    coverage_target: float | None = None


@dataclass(frozen=True, slots=True)
class ZonesFile:
    """The validated contents of a zones YAML; ``mask_source`` is its mask YAML ('' if none)."""

    source: str
    zones: tuple[ZoneSpec, ...] = ()
    keepout: tuple[ZoneSpec, ...] = ()
    mask_source: str = ""


@dataclass(frozen=True, slots=True, eq=False)
class Zone:
    """A zone or keepout area on one grid: its spec and its cells (grid-shaped, read-only)."""

    spec: ZoneSpec
    cells: NDArray[np.bool_]

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def revisit_deadline_s(self) -> float | None:
        return self.spec.revisit_deadline_s

    @property
    def weight(self) -> float:
        return self.spec.weight


@dataclass(frozen=True, slots=True, eq=False)
class ZoneMap:
    """Every zone and keepout area of one grid. ``keepout`` is the union of the keepout
    areas' cells (grid-shaped, read-only; all ``False`` without keepout)."""

    shape: tuple[int, int]
    zones: tuple[Zone, ...]
    keepout_zones: tuple[Zone, ...]
    keepout: NDArray[np.bool_]
    source: str = ""

    @property
    def has_deadlines(self) -> bool:
        return any(zone.revisit_deadline_s is not None for zone in self.zones)

    @property
    def has_coverage_targets(self) -> bool:
        return any(zone.spec.coverage_target is not None for zone in self.zones)

    def zones_at(self, row: int, col: int) -> tuple[str, ...]:
        """The names of the zones (not keepout) that contain cell ``(row, col)``."""
        return tuple(zone.name for zone in self.zones if zone.cells[row, col])


@dataclass(frozen=True, slots=True, eq=False)
class ZonePlan:
    """The zones a plan was made for, and how its waypoints repeat.

    ``stop_index[k]`` is the distinct stop that waypoint ``k`` of ``PatrolPlan.waypoints``
    is (stops numbered in order of first visit): a zone with a deadline may make the loop
    visit a stop several times, each visit a waypoint of its own in the closed sequence.
    """

    zone_map: ZoneMap
    stop_index: tuple[int, ...]

    @property
    def stop_count(self) -> int:
        return len(set(self.stop_index))


def _readonly(mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
    out = np.array(mask, dtype=bool, copy=True)
    out.flags.writeable = False
    return out


def _check_vertices(grid: OccupancyGrid, spec: ZoneSpec, source: str) -> None:
    for k, (x_m, y_m) in enumerate(spec.polygon_m):
        row_f, col_f = grid.world_to_rc((x_m, y_m))
        if not (0.0 <= row_f <= grid.rows and 0.0 <= col_f <= grid.cols):
            raise ZoneFormatError(
                source,
                f"{spec.where}.polygon",
                f"vertex {k} ({x_m:.3f}, {y_m:.3f}) of {spec.name!r} is outside the map "
                f"({grid.cols} x {grid.rows} cells of {grid.resolution_m:g} m from the origin "
                f"({grid.origin.x_m:g}, {grid.origin.y_m:g}))",
            )


def _zone_cells(
    grid: OccupancyGrid, spec: ZoneSpec, mask_values: NDArray[np.integer] | None, source: str
) -> NDArray[np.bool_]:
    from fare_patrol.planner.polygons import polygon_cells

    if spec.mask_value is not None:
        if mask_values is None:
            raise ZoneFormatError(
                source, f"{spec.where}.mask_value", "given, but the zones file names no mask"
            )
        cells = np.asarray(mask_values == spec.mask_value)
        if not cells.any():
            raise ZoneFormatError(
                source,
                f"{spec.where}.mask_value",
                f"no pixel of the mask has value {spec.mask_value} ({spec.name!r})",
            )
    else:
        _check_vertices(grid, spec, source)
        cells = polygon_cells(grid, spec.polygon_m)
    if not (cells & (grid.occupancy == FREE)).any():
        field = "mask_value" if spec.mask_value is not None else "polygon"
        raise ZoneFormatError(
            source, f"{spec.where}.{field}", f"{spec.name!r} covers no free cell of the map"
        )
    return cells


def rasterize_zones(
    zones_file: ZonesFile,
    grid: OccupancyGrid,
    mask_values: NDArray[np.integer] | None = None,
) -> ZoneMap:
    """The cells of every zone and keepout area of ``zones_file`` on ``grid``.

    ``mask_values`` is the grid-shaped array of the mask image's 8-bit values (required when
    an entry uses ``mask_value``; ``zones_file.load_zones`` reads and checks it). Raises
    ``ZoneFormatError`` for a vertex outside the map, a mask value no pixel has, or an
    entry that covers no free cell.
    """
    if mask_values is not None and np.shape(mask_values) != grid.shape:
        raise ZoneFormatError(
            zones_file.source,
            "mask",
            f"mask of {np.shape(mask_values)} values for a map of {grid.shape} cells",
        )
    source = zones_file.source
    zones = tuple(
        Zone(spec, _readonly(_zone_cells(grid, spec, mask_values, source)))
        for spec in zones_file.zones
    )
    keepout_zones = tuple(
        Zone(spec, _readonly(_zone_cells(grid, spec, mask_values, source)))
        for spec in zones_file.keepout
    )
    union = np.zeros(grid.shape, dtype=bool)
    for zone in keepout_zones:
        union |= zone.cells
    return ZoneMap(grid.shape, zones, keepout_zones, _readonly(union), source)


def zone_map_from_cells(
    shape: tuple[int, int], entries: Sequence[tuple[ZoneSpec, NDArray[np.bool_]]], source: str = ""
) -> ZoneMap:
    """A :class:`ZoneMap` from specs and their cells (e.g. read back from plan.json)."""
    zones = tuple(Zone(s, _readonly(c)) for s, c in entries if s.kind == "zone")
    keepout_zones = tuple(Zone(s, _readonly(c)) for s, c in entries if s.kind == "keepout")
    union = np.zeros(shape, dtype=bool)
    for zone in keepout_zones:
        union |= zone.cells
    return ZoneMap(shape, zones, keepout_zones, _readonly(union), source)


def encode_cells(mask: NDArray[np.bool_]) -> list[list[int]]:
    """Runs ``[[start, length], ...]`` of ``True`` cells in row-major order (flat indices)."""
    flat = np.asarray(mask, dtype=np.int8).ravel()
    edges = np.diff(np.concatenate(([0], flat, [0])))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1)
    return [[int(s), int(e - s)] for s, e in zip(starts, ends, strict=True)]


def decode_cells(runs: object, shape: tuple[int, int]) -> NDArray[np.bool_]:
    """The mask of :func:`encode_cells` runs; ``ValueError`` for runs that do not fit ``shape``."""
    size = shape[0] * shape[1]
    flat = np.zeros(size, dtype=bool)
    if not isinstance(runs, list):
        raise ValueError("cells must be a list of [start, length] runs")
    previous_end = 0
    for run in runs:
        if (
            not isinstance(run, list)
            or len(run) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in run)
        ):
            raise ValueError(f"run {run!r} is not [start, length] integers")
        start, length = run
        if start < previous_end or length <= 0 or start + length > size:
            raise ValueError(f"run {run!r} overlaps, is empty or leaves the {shape} grid")
        flat[start : start + length] = True
        previous_end = start + length
    return flat.reshape(shape)


def write_keepout_mask(zone_map: ZoneMap, grid: OccupancyGrid, yaml_path: str | Path) -> Path:
    """Write the keepout cells as a Nav2 keepout filter mask aligned with ``grid``.

    map_server YAML + trinary PGM: keepout cells occupied (black), every other cell free, with
    the map's resolution and origin; Nav2's ``KeepoutFilter`` then keeps its own paths out of
    them (its costmap inflation adds the robot's footprint). Returns the YAML path.
    """
    from fare_patrol.planner.map_io import save_map

    occupancy = np.where(zone_map.keepout, OCCUPIED, FREE).astype(np.int8)
    return save_map(grid.with_occupancy(occupancy), yaml_path)
