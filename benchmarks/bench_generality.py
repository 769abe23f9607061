"""Generality of ``fare-patrol plan``: maps the planner was never tuned on, judged independently.

Every map is *derived at run time* into a temporary directory (nothing is committed, the real
maps of ../shared/maps are only read):

* ``format``: each real map re-encoded as a tinted RGB PNG, an opaque RGBA PNG, an RGBA PNG
  whose unknown pixels are transparent white, a 16-bit PGM, and an inverted image with
  ``negate: 1``. These must load to exactly the cells of the original (checked) and plan
  like it.
* ``antialias``: resampled by 1.37 (``INTER_LINEAR``) and 0.73 (``INTER_AREA``), resolution
  scaled to match, so walls get grey edges (unknown between the thresholds); plus a Gaussian
  blur at the original resolution.
* ``slam``: speckle (isolated occupied pixels in free space), ragged free/unknown borders,
  0.3 m gaps punched into walls, 1-pixel free "window rays" through walls into the space
  beyond (floor the robot cannot reach), walls thinned to the 1-pixel layer facing free space,
  the image content rotated by 17 deg (nearest neighbour), the origin yaw set to 17 deg, and
  all of speckle + ragged + gaps + rotation at once.
* ``sitegen``: ``planner.sitegen.generate_site`` with other seeds, sizes and resolutions.
* ``synthetic``: layouts drawn here: offices on a corridor (thick and 1-pixel walls, the
  latter also rotated), a long narrow corridor, a round room with a pillar, a ring corridor,
  an office whose one room has a 0.25 m door (the robot cannot enter; the room is only seen
  through the doorway), and one whose room has a 0.1 m slit (95 % unattainable).

Each map is planned by the real command (subprocess, default options: FoV 90 deg, range 5 m,
radius 0.15 m, target 0.95, seed 0) and re-judged by ``benchmarks/judge.py``: coverage
(independent visibility rule), every waypoint in the reachable space, every leg an existing
8-connected path, and additionally every point of the smoothed ``path`` (sampled every 0.25
cell) on the judge's reachable cells. Where the judged coverage is below 95 %, the attainable
maximum is estimated (every floor cell seen in 360 deg from every ``--max-stride``-th
reachable cell, by the planner's exact kernel, a lower bound of the true maximum) and the
verdict says whether the target was attainable and whether the plan's notes say it was
missed.

Usage: ``python benchmarks/bench_generality.py [--only NAME,...] [--family F,...] [--fast]
[--keep DIR] [--rows-json FILE] [--no-write]``; writes benchmarks/results/generality.md when
every variant has a row (all run now, or the rest kept in ``--rows-json`` from an earlier
run, so a subset can be re-run and merged), unless ``--no-write``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray
from scipy import ndimage

ROOT = Path(__file__).resolve().parent.parent
MAPS = ROOT.parent / "shared" / "maps"
RESULTS = ROOT / "benchmarks" / "results" / "generality.md"
REAL_MAPS = ("house", "warehouse", "warehouse_large", "lab_ipa")
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import judge as judge_mod  # noqa: E402

from fare_patrol.planner.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, Pose  # noqa: E402
from fare_patrol.planner.map_io import load_map, save_map  # noqa: E402

TARGET = 0.95
#: a judged coverage this far below the planner's own is reported as a metric mismatch
MISMATCH_TOLERANCE = 0.005
PGM_FREE, PGM_UNKNOWN, PGM_OCCUPIED = 254, 205, 0
UInt8 = NDArray[np.uint8]


# --- writing derived maps --------------------------------------------------------------
def write_pgm(path: Path, pixels: NDArray[Any]) -> None:
    """A binary P5 PGM, 8 bit (maxval 255) or 16 bit big-endian (maxval 65535)."""
    wide = pixels.dtype == np.uint16
    body = pixels.astype(">u2").tobytes() if wide else pixels.astype(np.uint8).tobytes()
    header = f"P5\n{pixels.shape[1]} {pixels.shape[0]}\n{65535 if wide else 255}\n"
    path.write_bytes(header.encode("ascii") + body)


def write_map(
    directory: Path,
    image: NDArray[Any],
    resolution_m: float,
    origin: tuple[float, float, float],
    *,
    ext: str = "png",
    negate: int = 0,
) -> Path:
    """Write ``image`` (grey, BGR or BGRA; 8 or 16 bit) and its map_server YAML; the YAML path."""
    directory.mkdir(parents=True, exist_ok=True)
    name = f"map.{ext}"
    if ext == "pgm":
        write_pgm(directory / name, image)
    elif not cv2.imwrite(str(directory / name), image):
        raise OSError(f"cv2 could not write {directory / name}")
    meta = {
        "image": name,
        "resolution": float(resolution_m),
        "origin": [float(v) for v in origin],
        "negate": negate,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }
    path = directory / "map.yaml"
    path.write_text(yaml.safe_dump(meta, sort_keys=False))
    return path


def trinary(occupancy: NDArray[np.int8]) -> UInt8:
    """Cell states as map_saver grey values (254 free, 205 unknown, 0 occupied)."""
    image = np.full(occupancy.shape, PGM_UNKNOWN, dtype=np.uint8)
    image[occupancy == FREE] = PGM_FREE
    image[occupancy == OCCUPIED] = PGM_OCCUPIED
    return image


def states(image: UInt8) -> NDArray[np.int8]:
    """Grey values -> cell states by the default thresholds (for transforms on trinary maps)."""
    p = 1.0 - image.astype(np.float64) / 255.0
    out = np.full(image.shape, UNKNOWN, dtype=np.int8)
    out[p < 0.196] = FREE
    out[p > 0.65] = OCCUPIED
    return out


@dataclass(frozen=True)
class Source:
    """A real map: its grey image (row 0 = top), resolution and origin."""

    grey: UInt8
    resolution_m: float
    origin: tuple[float, float, float]
    yaml_path: Path


def load_source(name: str) -> Source:
    path = MAPS / name / "map.yaml"
    meta = yaml.safe_load(path.read_text())
    image = cv2.imread(str(path.parent / meta["image"]), cv2.IMREAD_UNCHANGED)
    if image is None or image.dtype != np.uint8 or image.ndim != 2 or meta.get("negate", 0):
        raise ValueError(f"{path}: expected an 8-bit grey image without negate")
    origin = tuple(float(v) for v in meta["origin"])
    return Source(image, float(meta["resolution"]), (origin[0], origin[1], origin[2]), path)


# --- format transforms (must keep every cell) ------------------------------------------
def tinted_bgr(grey: UInt8) -> UInt8:
    """Colour channels that differ (R +6, B -6, clipped) but average to the same state."""
    g = grey.astype(np.int16)
    return np.stack([np.clip(g - 6, 0, 255), g, np.clip(g + 6, 0, 255)], axis=2).astype(np.uint8)


def bgra(grey: UInt8, *, transparent_unknown: bool) -> UInt8:
    image = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGRA)
    if transparent_unknown:
        unknown = states(grey) == UNKNOWN
        image[unknown] = (255, 255, 255, 0)  # white: only the alpha makes it unknown
    return image


# --- anti-aliasing ---------------------------------------------------------------------
def resampled(source: Source, factor: float, interpolation: int) -> tuple[UInt8, float]:
    rows, cols = source.grey.shape
    new_cols, new_rows = round(cols * factor), round(rows * factor)
    image = cv2.resize(source.grey, (new_cols, new_rows), interpolation=interpolation)
    return image, source.resolution_m * cols / new_cols


# --- SLAM-like transforms on cell states -----------------------------------------------
def speckled(occ: NDArray[np.int8], rng: np.random.Generator, p: float) -> NDArray[np.int8]:
    out = occ.copy()
    out[(occ == FREE) & (rng.random(occ.shape) < p)] = OCCUPIED
    return out


def ragged(occ: NDArray[np.int8], rng: np.random.Generator, width_px: int = 4) -> NDArray[np.int8]:
    """Flip free <-> unknown at random within ``width_px`` of the free/unknown border."""
    free, unknown = occ == FREE, occ == UNKNOWN
    near = ndimage.binary_dilation(free, iterations=width_px) & ndimage.binary_dilation(
        unknown, iterations=width_px
    )
    flip = near & (rng.random(occ.shape) < 0.35)
    out = occ.copy()
    out[flip & free] = UNKNOWN
    out[flip & unknown] = FREE
    return out


def gapped(
    occ: NDArray[np.int8], rng: np.random.Generator, count: int, size_px: int
) -> NDArray[np.int8]:
    """Carve ``count`` free squares of ``size_px`` centred on wall pixels that face free space."""
    facing = (occ == OCCUPIED) & ndimage.binary_dilation(occ == FREE)
    rows, cols = np.nonzero(facing)
    out = occ.copy()
    half = size_px // 2
    for k in rng.choice(rows.size, size=min(count, rows.size), replace=False):
        r, c = int(rows[k]), int(cols[k])
        block = out[max(0, r - half) : r - half + size_px, max(0, c - half) : c - half + size_px]
        block[block == OCCUPIED] = FREE
    return out


def window_rays(
    occ: NDArray[np.int8], rng: np.random.Generator, count: int, length_px: int
) -> NDArray[np.int8]:
    """1-pixel free rays through walls into the space beyond (lidar beams through windows).

    Each starts on a wall pixel facing free space and runs away from the free floor's
    centroid; its cells join the floor (8-connected through the 1-pixel cut) but the robot
    cannot follow them, and a camera sees along one only from in line with it.
    """
    facing = (occ == OCCUPIED) & ndimage.binary_dilation(occ == FREE)
    rows, cols = np.nonzero(facing)
    fr, fc = (float(v.mean()) for v in np.nonzero(occ == FREE))
    layer = np.zeros(occ.shape, dtype=np.uint8)
    for k in rng.choice(rows.size, size=min(count, rows.size), replace=False):
        r, c = int(rows[k]), int(cols[k])
        norm = math.hypot(r - fr, c - fc) or 1.0
        dr, dc = (r - fr) / norm, (c - fc) / norm
        end = (round(c + dc * length_px), round(r + dr * length_px))
        cv2.line(layer, (c, r), end, 1, thickness=1, lineType=cv2.LINE_8)
    out = occ.copy()
    out[layer.astype(bool)] = FREE
    return out


def thinned(occ: NDArray[np.int8]) -> NDArray[np.int8]:
    """Keep only the occupied pixels 4-adjacent to free space (1-pixel walls); the rest unknown."""
    cross = ndimage.generate_binary_structure(2, 1)
    facing = (occ == OCCUPIED) & ndimage.binary_dilation(occ == FREE, structure=cross)
    out = occ.copy()
    out[(occ == OCCUPIED) & ~facing] = UNKNOWN
    return out


def rotated(image: UInt8, angle_deg: float, fill: int = PGM_UNKNOWN) -> UInt8:
    """Image content rotated counter-clockwise on an enlarged canvas, nearest neighbour."""
    rows, cols = image.shape
    matrix = cv2.getRotationMatrix2D((cols / 2.0, rows / 2.0), angle_deg, 1.0)
    cos, sin = abs(matrix[0, 0]), abs(matrix[0, 1])
    new_cols = math.ceil(rows * sin + cols * cos)
    new_rows = math.ceil(rows * cos + cols * sin)
    matrix[0, 2] += new_cols / 2.0 - cols / 2.0
    matrix[1, 2] += new_rows / 2.0 - rows / 2.0
    return cv2.warpAffine(
        image,
        matrix,
        (new_cols, new_rows),
        flags=cv2.INTER_NEAREST,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=fill,
    )


# --- synthetic layouts -----------------------------------------------------------------
@dataclass
class Canvas:
    """Cell states drawn in metres (x right, y up from the lower-left corner), unknown outside."""

    width_m: float
    height_m: float
    resolution_m: float = 0.05
    cells: NDArray[np.int8] = field(init=False)

    def __post_init__(self) -> None:
        shape = (round(self.height_m / self.resolution_m), round(self.width_m / self.resolution_m))
        self.cells = np.full(shape, UNKNOWN, dtype=np.int8)

    def px(self, x_m: float, y_m: float) -> tuple[int, int]:
        """(col, row) of a point."""
        return round(x_m / self.resolution_m), round((self.height_m - y_m) / self.resolution_m)

    def rect(self, x0: float, y0: float, x1: float, y1: float, state: int) -> None:
        c0, r1 = self.px(x0, y0)
        c1, r0 = self.px(x1, y1)
        self.cells[max(0, r0) : r1, max(0, c0) : c1] = state

    def disk(self, x: float, y: float, r_m: float, state: int) -> None:
        layer = np.zeros(self.cells.shape, dtype=np.uint8)
        cv2.circle(layer, self.px(x, y), round(r_m / self.resolution_m), 1, thickness=-1)
        self.cells[layer.astype(bool)] = state

    def grid(self) -> OccupancyGrid:
        return OccupancyGrid(self.cells.copy(), self.resolution_m, Pose(0.0, 0.0, 0.0))


def office(
    *, thin: bool = False, narrow_door_m: float | None = None, rooms: int = 5
) -> OccupancyGrid:
    """A 2 m corridor along the middle, ``rooms`` rooms above and below, 0.9 m doors."""
    width, depth, corridor, wall = 5.0 * rooms + 2.0, 5.0, 2.0, 0.15
    canvas = Canvas(width, 2 * depth + corridor + 2.0)
    t = canvas.resolution_m if thin else wall
    x0, y0 = 1.0, 1.0
    x1, y1 = x0 + 5.0 * rooms, y0 + 2 * depth + corridor
    canvas.rect(x0 - t, y0 - t, x1 + t, y1 + t, OCCUPIED)
    canvas.rect(x0, y0, x1, y1, FREE)
    for y in (y0 + depth, y0 + depth + corridor):  # corridor walls
        canvas.rect(x0, y - t / 2, x1, y + t / 2, OCCUPIED)
    for k in range(1, rooms):  # room walls
        x = x0 + 5.0 * k
        canvas.rect(x - t / 2, y0, x + t / 2, y0 + depth, OCCUPIED)
        canvas.rect(x - t / 2, y0 + depth + corridor, x + t / 2, y1, OCCUPIED)
    for k in range(rooms):  # doors
        x = x0 + 5.0 * k + 2.0
        for y in (y0 + depth, y0 + depth + corridor):
            door = 0.9 if not (narrow_door_m and k == 0 and y == y0 + depth) else narrow_door_m
            canvas.rect(x, y - t, x + door, y + t, FREE)
    canvas.rect(x1 - t - 0.01, y0 + depth + 0.4, x1 + t, y0 + depth + 1.6, FREE)  # exit ...
    canvas.rect(x1, y0 + depth, x1 + 1.0 - 0.01, y0 + depth + corridor, FREE)  # ... a porch
    canvas.rect(x1, y0 + depth - t, x1 + 1.0, y0 + depth, OCCUPIED)
    canvas.rect(x1, y0 + depth + corridor, x1 + 1.0, y0 + depth + corridor + t, OCCUPIED)
    return canvas.grid()


def long_corridor(length_m: float = 45.0, width_m: float = 0.9) -> OccupancyGrid:
    """A long narrow corridor with an L bend and three small niches."""
    canvas = Canvas(length_m + 2.0, 14.0)
    canvas.rect(0.8, 0.8, length_m + 1.2, 2.2 + width_m, OCCUPIED)
    canvas.rect(1.0, 1.0, length_m + 1.0, 1.0 + width_m, FREE)
    canvas.rect(length_m + 1.0 - width_m - 0.2, 1.0, length_m + 1.2, 13.2, OCCUPIED)
    canvas.rect(length_m + 1.0 - width_m, 1.0, length_m + 1.0, 13.0, FREE)  # the bend up
    for x in (8.0, 21.0, 33.0):  # niches 1.2 m x 1.0 m on the far side
        canvas.rect(x - 0.2, 1.0 + width_m, x + 1.4, 2.2 + width_m, OCCUPIED)
        canvas.rect(x, 1.0 + width_m - 0.01, x + 1.2, 2.0 + width_m, FREE)
    return canvas.grid()


def round_room(radius_m: float = 7.0, pillar_m: float = 1.2) -> OccupancyGrid:
    canvas = Canvas(2 * radius_m + 2.0, 2 * radius_m + 2.0)
    c = radius_m + 1.0
    canvas.disk(c, c, radius_m + 0.2, OCCUPIED)
    canvas.disk(c, c, radius_m, FREE)
    canvas.disk(c, c, pillar_m, OCCUPIED)
    return canvas.grid()


def ring_corridor(outer_m: float = 8.0, inner_m: float = 6.5) -> OccupancyGrid:
    canvas = Canvas(2 * outer_m + 2.0, 2 * outer_m + 2.0)
    c = outer_m + 1.0
    canvas.disk(c, c, outer_m + 0.2, OCCUPIED)
    canvas.disk(c, c, outer_m, FREE)
    canvas.disk(c, c, inner_m, OCCUPIED)
    canvas.disk(c, c, inner_m - 0.2, UNKNOWN)
    return canvas.grid()


# --- the variants ----------------------------------------------------------------------
Builder = Callable[[Path], Path]


@dataclass(frozen=True)
class Variant:
    """A derived map: ``build(directory)`` writes it there and returns its YAML path."""

    name: str
    family: str
    build: Builder
    same_cells_as: str | None = None  # a real map whose cells this one must reproduce
    needs_shared: bool = True
    fast: bool = False


def _grid_builder(make: Callable[[], OccupancyGrid]) -> Builder:
    def build(directory: Path) -> Path:
        directory.mkdir(parents=True, exist_ok=True)
        return save_map(make(), directory / "map.yaml")

    return build


def _format_variants(name: str) -> list[Variant]:
    def make(kind: str) -> Builder:
        def build(directory: Path) -> Path:
            s = load_source(name)
            if kind == "rgb":
                return write_map(directory, tinted_bgr(s.grey), s.resolution_m, s.origin)
            if kind == "rgba":
                image = bgra(s.grey, transparent_unknown=False)
                return write_map(directory, image, s.resolution_m, s.origin)
            if kind == "rgba_transparent":
                image = bgra(s.grey, transparent_unknown=True)
                return write_map(directory, image, s.resolution_m, s.origin)
            if kind == "pgm16":
                wide = s.grey.astype(np.uint16) * 257
                return write_map(directory, wide, s.resolution_m, s.origin, ext="pgm")
            inverted = (255 - s.grey).astype(np.uint8)
            return write_map(directory, inverted, s.resolution_m, s.origin, ext="pgm", negate=1)

        return build

    kinds = ("rgb", "rgba", "rgba_transparent", "pgm16", "negate")
    return [Variant(f"{name}/{k}", "format", make(k), same_cells_as=name) for k in kinds]


def _antialias_variants(name: str, factors: tuple[float, ...]) -> list[Variant]:
    def make(factor: float) -> Builder:
        def build(directory: Path) -> Path:
            s = load_source(name)
            method = cv2.INTER_AREA if factor < 1.0 else cv2.INTER_LINEAR
            image, resolution = resampled(s, factor, method)
            return write_map(directory, image, resolution, s.origin)

        return build

    out = [
        Variant(f"{name}/x{f:g}_{'area' if f < 1 else 'linear'}", "antialias", make(f))
        for f in factors
    ]

    def blur(directory: Path) -> Path:
        s = load_source(name)
        image = cv2.GaussianBlur(s.grey, (0, 0), 1.0)
        return write_map(directory, image, s.resolution_m, s.origin)

    out.append(Variant(f"{name}/blur1px", "antialias", blur))
    return out


def _slam_builder(name: str, kind: str, seed: int = 0) -> Builder:
    def build(directory: Path) -> Path:
        s = load_source(name)
        occ = states(s.grey)
        rng = np.random.default_rng(seed)
        res, origin = s.resolution_m, s.origin
        if kind == "speckle":
            occ = speckled(occ, rng, 0.002)
        elif kind == "ragged":
            occ = ragged(occ, rng)
        elif kind == "gaps":
            occ = gapped(occ, rng, 40, round(0.3 / res))
        elif kind == "rays":
            occ = window_rays(occ, rng, 30, round(3.0 / res))
        elif kind == "thin":
            occ = thinned(occ)
        elif kind == "yaw17":
            origin = (origin[0], origin[1], math.radians(17.0))
        elif kind in ("rot17", "combo"):
            if kind == "combo":
                occ = gapped(ragged(speckled(occ, rng, 0.002), rng), rng, 40, round(0.3 / res))
            image = rotated(trinary(occ), 17.0)
            return write_map(directory, image, res, origin, ext="pgm")
        else:
            raise ValueError(kind)
        return write_map(directory, trinary(occ), res, origin, ext="pgm")

    return build


def _slam_variants(name: str, kinds: tuple[str, ...]) -> list[Variant]:
    return [Variant(f"{name}/{k}", "slam", _slam_builder(name, k)) for k in kinds]


def _sitegen(width_m: float, height_m: float, res_m: float, seed: int, fast: bool) -> Variant:
    from fare_patrol.planner.sitegen import generate_site

    return Variant(
        f"site {width_m:g}x{height_m:g}@{res_m:g} s{seed}",
        "sitegen",
        _grid_builder(lambda: generate_site(width_m, height_m, res_m, seed)),
        needs_shared=False,
        fast=fast,
    )


def _synthetic_rotated(make: Callable[[], OccupancyGrid], angle_deg: float) -> Builder:
    def build(directory: Path) -> Path:
        grid = make()
        image = rotated(trinary(grid.occupancy), angle_deg)
        return write_map(directory, image, grid.resolution_m, tuple(grid.origin), ext="pgm")

    return build


def _synthetic_formats() -> list[Variant]:
    """A small synthetic office in every image format (fast, needs no shared maps)."""

    def make(kind: str) -> Builder:
        def build(directory: Path) -> Path:
            grid = office(rooms=3)
            grey = trinary(grid.occupancy)
            o = tuple(grid.origin)
            if kind == "rgba_transparent":
                return write_map(directory, bgra(grey, transparent_unknown=True), 0.05, o)
            if kind == "rgb":
                return write_map(directory, tinted_bgr(grey), 0.05, o)
            wide = grey.astype(np.uint16) * 257
            return write_map(directory, wide, 0.05, o, ext="pgm")

        return build

    return [
        Variant(f"office3/{k}", "format", make(k), needs_shared=False, fast=k != "rgb")
        for k in ("rgb", "rgba_transparent", "pgm16")
    ]


def variants() -> list[Variant]:
    out: list[Variant] = []
    for name in REAL_MAPS:
        out.append(
            Variant(f"{name}/original", "reference", lambda d, n=name: MAPS / n / "map.yaml")
        )
        out += _format_variants(name)
    out += _antialias_variants("house", (1.37, 0.73))
    out += _antialias_variants("warehouse", (1.37, 0.73))
    out += _antialias_variants("lab_ipa", (1.37, 0.73))
    out += _antialias_variants("warehouse_large", (0.73,))
    slam_all = ("speckle", "ragged", "gaps", "rays", "thin", "rot17", "yaw17", "combo")
    out += _slam_variants("house", slam_all)
    out += _slam_variants("warehouse", slam_all)
    out += _slam_variants("lab_ipa", ("speckle", "gaps", "rays", "rot17", "combo"))
    out += [
        _sitegen(24, 20, 0.05, 3, fast=False),
        _sitegen(30, 24, 0.05, 1, fast=False),
        _sitegen(40, 30, 0.05, 11, fast=False),
        _sitegen(60, 40, 0.05, 5, fast=False),
        _sitegen(36, 28, 0.1, 4, fast=False),
        _sitegen(30, 24, 0.03, 9, fast=False),
    ]
    synthetic = [
        ("office", lambda: office(), True),
        ("office_thin", lambda: office(thin=True), False),
        ("long_corridor", long_corridor, True),
        ("round_room", round_room, True),
        ("ring_corridor", ring_corridor, False),
        ("office_narrow_door", lambda: office(narrow_door_m=0.25), False),
        ("office_slit_room", lambda: office(narrow_door_m=0.1, rooms=3), False),
    ]
    for name, make, fast in synthetic:
        out.append(Variant(name, "synthetic", _grid_builder(make), needs_shared=False, fast=fast))
    out.append(
        Variant(
            "office_thin/rot17",
            "synthetic",
            _synthetic_rotated(lambda: office(thin=True), 17.0),
            needs_shared=False,
        )
    )
    out += _synthetic_formats()
    return out


# --- running and judging ---------------------------------------------------------------
@dataclass
class Row:
    """The outcome of one variant."""

    name: str
    family: str
    cells: int = 0
    resolution_m: float = 0.0
    waypoints: int = 0
    coverage: float | None = None
    judge_coverage: float | None = None
    revisit_s: float | None = None
    judge_revisit_s: float | None = None
    wall_s: float = 0.0
    judge_s: float = 0.0
    achievable: float | None = None
    notes: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    info: list[str] = field(default_factory=list)
    plan: dict[str, Any] | None = None
    judged: dict[str, Any] | None = None

    @property
    def ok(self) -> bool:
        return not self.problems

    def verdict(self) -> str:
        if self.problems:
            return "FAIL: " + "; ".join(self.problems)
        return "ok" + (" (" + "; ".join(self.info) + ")" if self.info else "")


def wall_limit_s(cells: int) -> float:
    """A generous bound on a reasonable whole-command wall time for a map of ``cells``."""
    return 6.0 + 12.0 * cells / 1e6


def _reachable(grid: OccupancyGrid, start: dict[str, float], radius_m: float) -> NDArray[Any]:
    """The judge's reachable set, recomputed here the same literal way (scipy EDT)."""
    free = grid.occupancy == FREE
    clearance = ndimage.distance_transform_edt(np.pad(free, 1))[1:-1, 1:-1]
    traversable = free & (clearance > radius_m / grid.resolution_m + 1e-6)
    labels, _ = ndimage.label(traversable, structure=np.ones((3, 3), dtype=bool))
    row_f, col_f = grid.world_to_rc((float(start["x"]), float(start["y"])))
    label = labels[math.floor(row_f), math.floor(col_f)]
    result: NDArray[Any] = (labels == label) & (label > 0)
    return result


def path_off_reach(grid: OccupancyGrid, path: list[list[float]], reach: NDArray[Any]) -> int:
    """How many samples (every 0.25 cell) of the smoothed path lie outside ``reach``."""
    pts = np.asarray(path, dtype=np.float64)
    if len(pts) < 2:
        return 0
    pts = np.vstack([pts, pts[:1]])  # closed loop
    samples = []
    for a, b in itertools.pairwise(pts):
        n = max(1, math.ceil(float(np.hypot(*(b - a))) / grid.resolution_m * 4))
        t = np.linspace(0.0, 1.0, n, endpoint=False)[:, None]
        samples.append(a + t * (b - a))
    xy = np.vstack(samples)
    rc = np.array([grid.world_to_rc((float(x), float(y))) for x, y in xy])
    # a point on a cell border (a diagonal step passes through a grid corner) belongs to
    # every cell that touches it: it is on reach if any of them is
    good = np.zeros(len(rc), dtype=bool)
    for dr, dc in itertools.product((-1e-6, 1e-6), repeat=2):
        r = np.floor(rc[:, 0] + dr).astype(int)
        c = np.floor(rc[:, 1] + dc).astype(int)
        inside = (r >= 0) & (r < grid.rows) & (c >= 0) & (c < grid.cols)
        hit = np.zeros(len(rc), dtype=bool)
        hit[inside] = reach[r[inside], c[inside]]
        good |= hit
    bad = ~good
    return int(bad.sum())


def achievable_coverage(yaml_path: Path, start: dict[str, float], stride: int) -> float:
    """Floor seen in 360 deg from every ``stride``-th reachable cell (planner's exact kernel)."""
    from fare_patrol.planner.free_space import compute_free_space
    from fare_patrol.planner.visibility import visible_disk

    grid = load_map(yaml_path)
    free = compute_free_space(grid, 0.15, Pose(float(start["x"]), float(start["y"]), 0.0))
    occupied = grid.occupancy == OCCUPIED
    floor = np.asarray(free.floor)
    seen = np.zeros(grid.shape, dtype=bool)
    range_cells = 5.0 / grid.resolution_m - 1e-3
    rows, cols = np.nonzero(np.asarray(free.reachable))
    keep = (rows % stride == 0) & (cols % stride == 0)
    for r, c in zip(rows[keep], cols[keep], strict=True):
        w = visible_disk(occupied, (r + 0.5, c + 0.5), range_cells)
        h, wd = w.mask.shape
        seen[w.row0 : w.row0 + h, w.col0 : w.col0 + wd] |= w.mask
    return float((seen & floor).sum() / floor.sum())


def fare_patrol() -> Path:
    """The console script of the interpreter running this (the project's .venv)."""
    script = Path(sys.executable).parent / "fare-patrol"
    return script if script.exists() else ROOT / ".venv" / "bin" / "fare-patrol"


def _timed(cmd: list[str]) -> tuple[subprocess.CompletedProcess[str], float]:
    started = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=600, check=False)
    return proc, time.perf_counter() - started


def run_variant(
    variant: Variant,
    workdir: Path,
    *,
    reference: dict[str, Row] | None = None,
    max_stride: int = 3,
    judge_max_cells: int = 3_000_000,
) -> Row:
    """Build, plan (subprocess) and judge one variant.

    ``reference`` maps a real map's name to the row of its original: a ``format`` variant
    must give the same waypoints and start, and then (same cells, same plan) reuses its
    judgement instead of re-judging.
    """
    row = Row(variant.name, variant.family)
    directory = workdir / variant.name.replace("/", "__").replace(" ", "_")
    try:
        yaml_path = variant.build(directory)
        grid = load_map(yaml_path)
    except Exception as exc:  # a crash on a format is a finding
        row.problems.append(f"map does not load: {type(exc).__name__}: {exc}")
        return row
    row.cells = grid.rows * grid.cols
    row.resolution_m = grid.resolution_m
    if variant.same_cells_as is not None:
        original = load_map(MAPS / variant.same_cells_as / "map.yaml")
        if not np.array_equal(original.occupancy, grid.occupancy):
            differ = int((original.occupancy != grid.occupancy).sum())
            row.problems.append(f"{differ} cells differ from the original")
    directory.mkdir(parents=True, exist_ok=True)
    plan_path = directory / "plan.json"
    cmd = [str(fare_patrol()), "plan", str(yaml_path), "--out", str(plan_path), "--quiet"]
    proc, row.wall_s = _timed(cmd)
    if proc.returncode == 0 and row.wall_s > wall_limit_s(row.cells):
        # the machine is shared: a load spike should not fail a variant, a slow planner will
        proc, again_s = _timed(cmd)
        row.info.append(f"wall retried: {row.wall_s:.1f} s then {again_s:.1f} s")
        row.wall_s = min(row.wall_s, again_s)
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["(no stderr)"])[-1]
        row.problems.append(f"exit {proc.returncode}: {last}")
        return row
    data = json.loads(plan_path.read_text())
    row.waypoints = len(data["waypoints"])
    row.coverage = float(data["metrics"]["coverage"])
    row.revisit_s = float(data["metrics"]["revisit_time_s"])
    row.notes = [str(n) for n in data.get("notes", [])]
    row.plan = data
    expected = (reference or {}).get(variant.same_cells_as or "")
    same_plan = False
    if expected is not None and expected.plan is not None:
        same_plan = all(data[k] == expected.plan[k] for k in ("waypoints", "start"))
        if not same_plan:
            row.problems.append("waypoints differ from the original map's plan")
    if row.wall_s > wall_limit_s(row.cells):
        row.problems.append(f"wall {row.wall_s:.1f} s > {wall_limit_s(row.cells):.0f} s")
    reach = _reachable(grid, data["start"], float(data["robot"]["radius_m"]))
    off = path_off_reach(grid, data["path"], reach)
    if off:
        row.problems.append(f"{off} samples of the smoothed path leave the reachable space")
    if row.cells > judge_max_cells:
        row.info.append("not judged (size)")
        judged_coverage = row.coverage
    else:
        started = time.perf_counter()
        if same_plan and expected is not None and expected.judged is not None and not row.problems:
            verdict = expected.judged
            row.info.append("judgement of the identical original plan")
        else:
            try:
                verdict = judge_mod.judge(plan_path, yaml_path)
            except ValueError as exc:  # a leg without a path, or an untraversable start
                row.problems.append(f"judge: {exc}")
                return row
        row.judged = verdict
        row.judge_s = time.perf_counter() - started
        row.judge_coverage = float(verdict["coverage"])
        row.judge_revisit_s = float(verdict["revisit_time_s"])
        row.problems += list(verdict["problems"])
        judged_coverage = row.judge_coverage
        if row.judge_coverage < row.coverage - MISMATCH_TOLERANCE:
            row.problems.append(
                f"judge coverage {row.judge_coverage:.2%} < planner's {row.coverage:.2%}"
            )
    if judged_coverage < TARGET:
        row.achievable = achievable_coverage(yaml_path, data["start"], max_stride)
        says = any("unreachable" in n or "not reached" in n for n in row.notes)
        if row.achievable < TARGET + 0.003:
            row.info.append(
                f"95 % unattainable: ~{row.achievable:.1%} seen in 360 deg from every "
                f"{max_stride}. reachable cell, plan {judged_coverage:.1%}; its notes "
                + ("say the target is unreachable" if says else "do NOT say so")
            )
        else:
            row.problems.append(
                f"coverage {judged_coverage:.2%} < 95 % though ~{row.achievable:.1%} is attainable"
            )
    return row


# --- report ----------------------------------------------------------------------------
def machine() -> str:
    model = platform.processor() or "unknown cpu"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} cores, Python {platform.python_version()}"


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.2f}"


def _s(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


OBSERVATIONS = """Observations (what the rows mean beyond pass/fail):

- Formats: RGB (tinted channels), opaque RGBA, RGBA with transparent-white unknown, 16-bit
  PGM and `negate: 1` all load to the original's exact cells and plan to the identical
  waypoints on all four real maps.
- Anti-aliasing lets sight through walls: the rules say only *occupied* cells block sight,
  and a wall pixel greyed by blur or resampling lands between the thresholds (unknown). On
  `house/blur1px` only 79 of the original's 3442 occupied cells stay occupied, so the plan
  needs 15 waypoints instead of 26 and the judge agrees (95.40 %): correct by the rules,
  optimistic for a real camera, so the planner now says so (a `warning: ` plan note and a
  stderr line: docs/maps.md, *Walls greyed into unknown*). Resampled maps (x0.73 / x1.37)
  keep their walls and plan like the originals.
- SLAM-like noise costs waypoints, not coverage: speckle (+12 to +16 waypoints), the combo
  of speckle, ragged borders, gaps and rotation (+13 to +22) all still reach 95 % with every
  waypoint, leg and path sample on the judge's reachable cells.
- A room behind a 0.25 m doorway (`office_narrow_door`) is reached by looking through it:
  51 waypoints instead of 40, revisit +19 %. Behind a 0.1 m slit (`office_slit_room`) 95 %
  is unattainable; the planner stops at 88.6 % with the note "coverage target 95.0 %
  unreachable: no candidate adds more than 35 floor cells any more". The estimated
  attainable maximum (360 deg from every 3rd reachable cell) is ~92.3 %, but only from poses
  aligned with the slit, each adding a few dozen cells: the planner's stop is a
  cost/benefit one rather than a proof of unreachability."""


def render(rows: list[Row], load_before: str, load_after: str) -> str:
    passed = sum(r.ok for r in rows)
    lines = [
        "## Generality (`fare-patrol plan` on maps it was never tuned on)",
        "",
        f"Machine: {machine()}; load average {load_before} before, {load_after} after "
        "(2 cores shared: wall times are indicative). Every map is derived at run time from "
        "../shared/maps, `planner.sitegen` or layouts drawn by the script "
        "(benchmarks/bench_generality.py docstring lists them); one run each of the whole "
        "command as a subprocess with the default options (FoV 90 deg, range 5 m, radius "
        "0.15 m, target 0.95, seed 0). `judge`: benchmarks/judge.py (independent rules); "
        "`format` rows must load to the original's exact cells and give the original's "
        "waypoints. A verdict fails on: an error exit, a map that does not load, a waypoint "
        "outside the reachable space, a leg without a path, a smoothed-path sample off the "
        "reachable cells, judged coverage < 95 % where more is attainable, judged coverage "
        "below the planner's by > 0.5 pp, or a wall time over 6 s + 12 s per M cells.",
        "",
        f"**{passed} of {len(rows)} variants pass.**",
        "",
        "| map variant | family | cells | m/cell | waypoints | coverage % (ours / judge) "
        "| revisit s (ours / judge) | wall s | verdict |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r.name} | {r.family} | {r.cells:,} | {r.resolution_m:.4g} | {r.waypoints} "
            f"| {_pct(r.coverage)} / {_pct(r.judge_coverage)} "
            f"| {_s(r.revisit_s)} / {_s(r.judge_revisit_s)} | {r.wall_s:.2f} | {r.verdict()} |"
        )
    lines += ["", OBSERVATIONS, ""]
    return "\n".join(lines)


def _load() -> str:
    try:
        one, five, fifteen = os.getloadavg()
    except OSError:
        return "?"
    return f"{one:.1f} / {five:.1f} / {fifteen:.1f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", help="comma-separated variant names")
    parser.add_argument("--family", help="comma-separated families")
    parser.add_argument("--fast", action="store_true", help="only the fast subset")
    parser.add_argument("--keep", type=Path, help="write the derived maps and plans here")
    parser.add_argument("--no-write", action="store_true", help="do not write the results file")
    parser.add_argument("--max-stride", type=int, default=3)
    parser.add_argument(
        "--rows-json",
        type=Path,
        help="keep every row here; with a subset, re-run it, take the rest from this file",
    )
    args = parser.parse_args(argv)
    selected = variants()
    subset = bool(args.only or args.family or args.fast)
    if args.only:
        names = set(args.only.split(","))
        selected = [v for v in selected if v.name in names]
    if args.family:
        families = set(args.family.split(","))
        selected = [v for v in selected if v.family in families]
    if args.fast:
        selected = [v for v in selected if v.fast]
    if not MAPS.exists():
        print(f"note: {MAPS} absent, skipping the variants of real maps", file=sys.stderr)
        selected = [v for v in selected if not v.needs_shared]
    load_before = _load()
    rows: list[Row] = []
    reference: dict[str, Row] = {}
    with tempfile.TemporaryDirectory(prefix="generality-") as tmp:
        workdir = args.keep or Path(tmp)
        for variant in selected:
            row = run_variant(variant, workdir, reference=reference, max_stride=args.max_stride)
            if variant.family == "reference" and row.ok:
                reference[variant.name.split("/")[0]] = row
            rows.append(row)
            print(
                f"{row.name:32s} {row.cells:>9,} cells {row.waypoints:4d} wp "
                f"cov {_pct(row.coverage)}/{_pct(row.judge_coverage)} "
                f"wall {row.wall_s:5.2f} s judge {row.judge_s:5.1f} s  {row.verdict()}",
                flush=True,
            )
    if args.rows_json is not None:
        keep = {}
        if args.rows_json.exists():
            keep = {d["name"]: d for d in json.loads(args.rows_json.read_text())}
        keep.update({r.name: {**asdict(r), "plan": None} for r in rows})
        args.rows_json.write_text(json.dumps(list(keep.values()), indent=1))
        known = {v.name for v in variants()}
        fresh = {r.name: r for r in rows}
        rows = [fresh.get(n) or Row(**keep[n]) for n in (v.name for v in variants()) if n in keep]
        subset = not known <= set(keep)
    text = render(rows, load_before, _load())
    if not (subset or args.no_write):
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        RESULTS.write_text(text)
        print(f"wrote {RESULTS}")
    failed = [r.name for r in rows if not r.ok]
    print(
        f"{len(rows) - len(failed)} of {len(rows)} pass" + (f"; failed: {failed}" if failed else "")
    )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
