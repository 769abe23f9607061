"""Pictures of maps, plans, driven trajectories and idleness heat maps (OpenCV drawing).

``render_plan`` draws, in this order: the map (free light, occupied dark, unknown grey), an
optional per-cell heat map (e.g. seconds unseen), the seen area as a tint, the camera
footprints of the waypoints, the loop path with direction chevrons, an optional driven
trajectory, the waypoints (dot, heading arrow, number) and the start pose; then a frame with
a title (and a line of key figures), a legend with a scale bar, and a colour bar for the heat.

Layout contract:

* The picture is cropped to the map's content: the bounding box of the known (free or
  occupied) cells and of every overlay point, plus a small margin (``content_bounds``).
* Everything geometric is given in the map frame [m] and placed through the grid transform
  (rotated origins work); lines are anti-aliased with sub-pixel precision. Small maps are
  upscaled by an integer factor to about ``target_px`` on the long side; the scale bar is
  computed from the final pixels per metre.
* Camera footprints (``wedges``): ``"visible"`` outlines each waypoint's exact visible cells
  (``planner.visibility.seen_from_pose``, the planner's own rule, so nothing spills over walls
  or out of the map); ``"sector"`` the nominal full-range sector; ``"none"`` nothing.
* Waypoint ``i`` is labelled ``i + first_number`` (default 0, as ``Goal.seq``, alerts and the
  report tables count). Each label takes the free-most of eight places around its dot.
* Title, figures and legend wrap to the picture's width; the colour bar's label is written
  vertically beside it, so nothing is cut off at the edges.
* Zones (``zones``, a ``planner.zones.ZoneMap``): each zone tinted in a colour of its own
  with an outline and its name (and deadline) inside; keepout areas hatched in red with a
  red outline; one legend entry each. A zoned plan that repeats stops labels each stop once,
  at its first visit, with the visit count (``repeated_stop_labels``: ``"14 x10"``).

``write_png`` (``planner.figures``) checks ``cv2.imwrite``'s return value.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Protocol

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from fare_patrol.planner.figures import format_tick, nice_step, write_png
from fare_patrol.planner.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, Pose
from fare_patrol.planner.types import PatrolPlan, SensorModel
from fare_patrol.planner.visibility import seen_from_pose
from fare_patrol.planner.zones import ZoneMap

__all__ = [
    "PoseLike",
    "WedgeMode",
    "content_bounds",
    "plan_figures",
    "render_patrol_plan",
    "render_plan",
    "repeated_stop_labels",
    "write_png",
]

Color = tuple[int, int, int]
WedgeMode = Literal["visible", "sector", "none"]

FREE_BGR: Color = (250, 250, 250)
OCCUPIED_BGR: Color = (45, 45, 45)
UNKNOWN_BGR: Color = (205, 205, 205)
SEEN_BGR: Color = (150, 215, 150)
PATH_BGR: Color = (200, 90, 20)
CHEVRON_BGR: Color = (110, 40, 0)
TRAJECTORY_BGR: Color = (20, 120, 240)
WAYPOINT_BGR: Color = (150, 40, 40)
WEDGE_BGR: Color = (40, 150, 245)
START_BGR: Color = (30, 30, 30)
TEXT_BGR: Color = (30, 30, 30)
MUTED_BGR: Color = (95, 95, 95)
FRAME_BGR: Color = (150, 150, 150)
WHITE: Color = (255, 255, 255)
KEEPOUT_BGR: Color = (40, 40, 215)
ZONE_BGR: tuple[Color, ...] = (
    (0, 140, 255),
    (190, 60, 170),
    (190, 150, 0),
    (60, 100, 160),
    (120, 40, 220),
    (0, 180, 180),
)

_SHIFT = 4  # sub-pixel bits for cv2 drawing
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_TARGET_PX = 1000
_PAD = 12  # canvas margin around the map [px]
_WEDGE_MODES = ("visible", "sector", "none")


class PoseLike(Protocol):
    """Anything with a map-frame position and heading (``Pose``, ``Waypoint``)."""

    @property
    def x_m(self) -> float: ...

    @property
    def y_m(self) -> float: ...

    @property
    def yaw_rad(self) -> float: ...


# --- geometry of the drawn window ---------------------------------------------------------
@dataclass(frozen=True, slots=True)
class _View:
    """The window of the grid that is drawn (rows ``row0:row0+rows``) and its pixels per cell."""

    grid: OccupancyGrid
    row0: int
    col0: int
    rows: int
    cols: int
    scale: float

    @property
    def height_px(self) -> int:
        return max(1, round(self.rows * self.scale))

    @property
    def width_px(self) -> int:
        return max(1, round(self.cols * self.scale))

    @property
    def px_per_m(self) -> float:
        return self.scale / self.grid.resolution_m

    def rc_to_px(self, rows: ArrayLike, cols: ArrayLike) -> NDArray[np.float64]:
        """Continuous grid image coordinates -> ``(N, 2)`` pixel ``(x, y)`` of the window."""
        x = (np.asarray(cols, dtype=np.float64) - self.col0) * self.scale
        y = (np.asarray(rows, dtype=np.float64) - self.row0) * self.scale
        return np.stack([x.ravel(), y.ravel()], axis=1)

    def world_to_px(self, points_m: ArrayLike) -> NDArray[np.float64]:
        """Map-frame points ``(N, 2)`` -> pixel ``(x, y)`` floats ``(N, 2)``."""
        rows, cols = _world_to_rc(self.grid, points_m)
        return self.rc_to_px(rows, cols)


def _world_to_rc(
    grid: OccupancyGrid, points_m: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    points = np.asarray(points_m, dtype=np.float64).reshape(-1, 2)
    dx = points[:, 0] - grid.origin.x_m
    dy = points[:, 1] - grid.origin.y_m
    cos, sin = math.cos(grid.origin.yaw_rad), math.sin(grid.origin.yaw_rad)
    gx = (cos * dx + sin * dy) / grid.resolution_m
    gy = (-sin * dx + cos * dy) / grid.resolution_m
    return grid.rows - gy, gx


def _fixed(pixels: NDArray[np.float64]) -> NDArray[np.int32]:
    """Float pixels -> the fixed-point integers cv2 draws with (``_SHIFT`` fraction bits)."""
    return np.round(pixels * (1 << _SHIFT)).astype(np.int32).reshape(-1, 2)


def _pt(pixel: NDArray[np.float64]) -> tuple[int, int]:
    fixed = _fixed(pixel)[0]
    return int(fixed[0]), int(fixed[1])


def content_bounds(
    grid: OccupancyGrid,
    *,
    points_m: ArrayLike | None = None,
    margin_cells: int | None = None,
) -> tuple[int, int, int, int]:
    """``(row0, row1, col0, col1)`` (half-open) of the map's content plus a margin.

    The content is every known (free or occupied) cell and every in-map point of
    ``points_m`` (``(N, 2)`` map frame). The margin defaults to 2 % of the content's long
    side, at least 2 cells; the result is clipped to the grid. A map without known cells or
    points keeps its full extent.
    """
    known = grid.occupancy != UNKNOWN
    row_any = np.flatnonzero(known.any(axis=1))
    col_any = np.flatnonzero(known.any(axis=0))
    lows: list[tuple[float, float]] = []
    highs: list[tuple[float, float]] = []
    if row_any.size:
        lows.append((float(row_any[0]), float(col_any[0])))
        highs.append((float(row_any[-1] + 1), float(col_any[-1] + 1)))
    if points_m is not None:
        rows, cols = _world_to_rc(grid, points_m)
        inside = (rows >= 0) & (rows <= grid.rows) & (cols >= 0) & (cols <= grid.cols)
        if inside.any():
            lows.append((float(rows[inside].min()), float(cols[inside].min())))
            highs.append((float(rows[inside].max()), float(cols[inside].max())))
    if not lows:
        return 0, grid.rows, 0, grid.cols
    low_r = math.floor(min(r for r, _ in lows))
    low_c = math.floor(min(c for _, c in lows))
    high_r = math.ceil(max(r for r, _ in highs))
    high_c = math.ceil(max(c for _, c in highs))
    if margin_cells is None:
        margin_cells = max(2, round(0.02 * max(high_r - low_r, high_c - low_c)))
    if margin_cells < 0:
        raise ValueError(f"margin_cells must be >= 0, got {margin_cells}")
    return (
        max(0, low_r - margin_cells),
        min(grid.rows, max(high_r, low_r + 1) + margin_cells),
        max(0, low_c - margin_cells),
        min(grid.cols, max(high_c, low_c + 1) + margin_cells),
    )


# --- small drawing helpers ----------------------------------------------------------------
def _blend(image: NDArray[np.uint8], mask: NDArray[np.bool_], color: Color, alpha: float) -> None:
    if mask.any():
        region = image[mask].astype(np.float32)
        image[mask] = (region * (1.0 - alpha) + np.array(color, np.float32) * alpha).astype(
            np.uint8
        )


def _heat_colors(heat: NDArray[np.floating], vmax: float) -> NDArray[np.uint8]:
    normalised = np.clip(np.nan_to_num(heat, nan=0.0) / max(vmax, 1e-9), 0.0, 1.0)
    levels = (normalised * 255.0).astype(np.uint8)
    colored: NDArray[np.uint8] = cv2.applyColorMap(levels, cv2.COLORMAP_TURBO)
    return colored


def _resize(image: NDArray[np.uint8], view: _View) -> NDArray[np.uint8]:
    size = (view.width_px, view.height_px)
    interpolation = cv2.INTER_NEAREST if view.scale >= 1.0 else cv2.INTER_AREA
    return np.asarray(cv2.resize(image, size, interpolation=interpolation), dtype=np.uint8)


def _text_size(text: str, size: float, thickness: int = 1) -> tuple[int, int, int]:
    """``(width, height above the baseline, descent)`` of ``text`` in pixels."""
    (width, height), baseline = cv2.getTextSize(text, _FONT, size, thickness)
    return int(width), int(height), int(baseline)


def _text(
    image: NDArray[np.uint8],
    text: str,
    org: tuple[int, int],
    size: float,
    color: Color = TEXT_BGR,
    thickness: int = 1,
) -> None:
    cv2.putText(image, text, org, _FONT, size, color, thickness, cv2.LINE_AA)


def _halo_text(
    image: NDArray[np.uint8], text: str, org: tuple[int, int], size: float, color: Color
) -> None:
    """Text with a white outline, readable on any background."""
    cv2.putText(image, text, org, _FONT, size, WHITE, 3, cv2.LINE_AA)
    cv2.putText(image, text, org, _FONT, size, color, 1, cv2.LINE_AA)


def _wrap(text: str, size: float, width_px: int) -> list[str]:
    """Break ``text`` into lines no wider than ``width_px``: at "; " first, then at spaces."""
    lines = [
        line
        for paragraph in text.split("\n")
        for line in _pack(paragraph.split("; "), "; ", size, width_px)
    ]
    return [
        word_line
        for line in lines
        for word_line in _pack(line.split(" "), " ", size, width_px)
        if word_line
    ]


def _pack(parts: list[str], separator: str, size: float, width_px: int) -> list[str]:
    """Greedy line filling: ``parts`` joined by ``separator`` while the line fits
    ``width_px``; a part that does not fit alone gets a line of its own."""
    lines: list[str] = []
    current = ""
    for part in parts:
        candidate = f"{current}{separator}{part}" if current else part
        if _text_size(candidate, size)[0] <= width_px or not current:
            current = candidate
        else:
            lines.append(current)
            current = part
    lines.append(current)
    return lines


def _scale_bar_m(target_px: float, px_per_m: float) -> float:
    """The 1-2-5 length [m] whose bar is closest to, not above, ``target_px`` (at least one)."""
    best = 0.01
    exponent = -2
    while exponent < 6:
        for factor in (1.0, 2.0, 5.0):
            length = factor * 10.0**exponent
            if length * px_per_m <= target_px:
                best = length
        exponent += 1
    return best


# --- camera footprints --------------------------------------------------------------------
def _sector_polygon(view: _View, pose: PoseLike, sensor: SensorModel) -> NDArray[np.int32]:
    fov = min(sensor.fov_rad, 2.0 * math.pi)
    steps = max(8, int(math.degrees(fov) / 3))
    angles = pose.yaw_rad + np.linspace(-fov / 2, fov / 2, steps)
    arc = np.stack(
        [pose.x_m + sensor.range_m * np.cos(angles), pose.y_m + sensor.range_m * np.sin(angles)],
        axis=1,
    )
    points = np.vstack([[pose.x_m, pose.y_m], arc]) if fov < 2.0 * math.pi else arc
    return _fixed(view.world_to_px(points))


def _visible_polygons(
    view: _View, pose: PoseLike, sensor: SensorModel, occupied: NDArray[np.bool_]
) -> list[NDArray[np.int32]]:
    """Outlines (fixed-point pixels) of the cells seen from ``pose``, by the planner's rule."""
    grid = view.grid
    seen = seen_from_pose(grid, Pose(pose.x_m, pose.y_m, pose.yaw_rad), sensor, occupied=occupied)
    row_f, col_f = grid.world_to_rc((pose.x_m, pose.y_m))
    reach = math.ceil(sensor.range_m / grid.resolution_m) + 2
    top, left = max(0, math.floor(row_f) - reach), max(0, math.floor(col_f) - reach)
    window = seen[top : math.floor(row_f) + reach + 1, left : math.floor(col_f) + reach + 1]
    if not window.any():
        return []
    cells = window.astype(np.uint8)
    # a picture, not a measurement: drop the one-cell rays through gaps so outlines stay calm
    opened = cv2.morphologyEx(cells, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    contours, _ = cv2.findContours(
        opened if opened.any() else cells, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
    )
    polygons = []
    for contour in contours:
        simple = cv2.approxPolyDP(contour, 0.7, True)
        points = simple.reshape(-1, 2).astype(np.float64)
        # contour points are the centres of the boundary cells
        pixels = view.rc_to_px(points[:, 1] + top + 0.5, points[:, 0] + left + 0.5)
        polygons.append(_fixed(pixels))
    return polygons


def _draw_footprints(
    image: NDArray[np.uint8],
    view: _View,
    waypoints: Sequence[PoseLike],
    colors: Sequence[Color],
    sensor: SensorModel,
    mode: WedgeMode,
    fill_alpha: float,
) -> None:
    occupied = view.grid.occupied
    shapes: list[tuple[list[NDArray[np.int32]], Color]] = []
    for pose, color in zip(waypoints, colors, strict=True):
        if mode == "sector":
            shapes.append(([_sector_polygon(view, pose, sensor)], color))
        else:
            shapes.append((_visible_polygons(view, pose, sensor, occupied), color))
    if fill_alpha > 0.0:
        overlay = image.copy()
        for polygons, color in shapes:
            if polygons:
                cv2.fillPoly(overlay, polygons, color, cv2.LINE_AA, _SHIFT)
        cv2.addWeighted(overlay, fill_alpha, image, 1.0 - fill_alpha, 0.0, dst=image)
    outlines = image.copy()
    for polygons, color in shapes:
        if polygons:
            cv2.polylines(outlines, polygons, True, color, 1, cv2.LINE_AA, _SHIFT)
    # many overlapping outlines read as noise: fade them as the count grows
    alpha = float(np.clip(3.0 / math.sqrt(max(1, len(shapes))), 0.25, 0.6))
    cv2.addWeighted(outlines, alpha, image, 1.0 - alpha, 0.0, dst=image)


# --- loop, trajectory, waypoints ----------------------------------------------------------
def _chevrons(
    path_px: NDArray[np.float64], spacing_px: float, avoid_px: NDArray[np.float64], clear_px: float
) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """``(position, unit direction)`` every ``spacing_px`` along the path, off ``avoid_px``."""
    steps = np.diff(path_px, axis=0)
    lengths = np.hypot(steps[:, 0], steps[:, 1])
    keep = lengths > 1e-9
    if not keep.any():
        return []
    starts, steps, lengths = path_px[:-1][keep], steps[keep], lengths[keep]
    cumulative = np.concatenate([[0.0], np.cumsum(lengths)])
    total = float(cumulative[-1])
    if total < spacing_px / 2:
        return []
    marks = np.arange(spacing_px / 2, total, spacing_px)
    segment = np.clip(np.searchsorted(cumulative, marks, side="right") - 1, 0, len(lengths) - 1)
    fraction = (marks - cumulative[segment]) / lengths[segment]
    positions = starts[segment] + steps[segment] * fraction[:, None]
    directions = steps[segment] / lengths[segment][:, None]
    if len(avoid_px):
        distance = np.min(
            np.hypot(
                positions[:, None, 0] - avoid_px[None, :, 0],
                positions[:, None, 1] - avoid_px[None, :, 1],
            ),
            axis=1,
        )
        far = distance > clear_px
        positions, directions = positions[far], directions[far]
    return list(zip(positions, directions, strict=True))


def _chevron_polygon(
    position: NDArray[np.float64], direction: NDArray[np.float64], size_px: float
) -> NDArray[np.int32]:
    normal = np.array([-direction[1], direction[0]])
    tip = position + direction * size_px
    back = position - direction * size_px * 0.7
    return _fixed(np.array([tip, back + normal * size_px * 0.8, back - normal * size_px * 0.8]))


class _Occupancy:
    """Which pixels are already taken (path, dots, arrows, labels), for placing labels."""

    def __init__(self, height: int, width: int) -> None:
        self.mask = np.zeros((height, width), dtype=np.uint8)

    def cost(self, left: int, top: int, width: int, height: int) -> int:
        rows, cols = self.mask.shape
        outside = max(0, -left) + max(0, -top) + max(0, left + width - cols)
        outside += max(0, top + height - rows)
        region = self.mask[max(0, top) : max(0, top + height), max(0, left) : max(0, left + width)]
        return int(region.sum(dtype=np.int64)) + 40 * outside * max(width, height)

    def take(self, left: int, top: int, width: int, height: int, weight: int) -> None:
        region = self.mask[max(0, top) : max(0, top + height), max(0, left) : max(0, left + width)]
        np.maximum(region, weight, out=region)


def _label_places(
    centre: tuple[float, float], heading: tuple[float, float], gap: float, size: tuple[int, int]
) -> list[tuple[int, int]]:
    """Top-left corners of eight label boxes around a dot, opposite the heading arrow first."""
    width, height = size
    base = math.atan2(-heading[1], -heading[0])
    steps = (0, 1, -1, 2, -2, 3, -3, 4)
    places = []
    for step in steps:
        dx, dy = math.cos(base + step * math.pi / 4), math.sin(base + step * math.pi / 4)
        # the box's near edge clears the dot; boxes straight above/below stay centred
        cx = centre[0] + dx * (gap + 2) + (width / 2 + 1) * _side(dx)
        cy = centre[1] + dy * (gap + 2) + (height / 2 + 1) * _side(dy)
        places.append((round(cx - width / 2), round(cy - height / 2)))
    return places


def _side(component: float) -> float:
    return 0.0 if abs(component) < 0.38 else math.copysign(1.0, component)


def _zone_pixels(view: _View, cells: NDArray[np.bool_]) -> NDArray[np.uint8]:
    """The part of a grid-shaped mask in the view, scaled to the view's pixels (0/1)."""
    window = np.asarray(cells[view.row0 : view.row0 + view.rows, view.col0 : view.col0 + view.cols])
    size = (view.width_px, view.height_px)
    return np.asarray(
        cv2.resize(window.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST), dtype=np.uint8
    )


def _zone_label_at(pixels: NDArray[np.uint8]) -> tuple[int, int] | None:
    """The pixel deepest inside a mask (where its label goes), ``None`` if it is empty."""
    if not pixels.any():
        return None
    depth = cv2.distanceTransform(pixels, cv2.DIST_L2, 3)
    y, x = np.unravel_index(int(np.argmax(depth)), depth.shape)
    return int(x), int(y)


def _draw_zones(
    image: NDArray[np.uint8], view: _View, zones: ZoneMap
) -> list[tuple[str, tuple[int, int], Color]]:
    """Tint and outline each zone, hatch and outline each keepout area; returns the labels
    ``(text, pixel, colour)`` to write once everything else is drawn."""
    height, width = image.shape[:2]
    line = max(1, round(max(height, width) / 600))
    labels: list[tuple[str, tuple[int, int], Color]] = []
    for index, zone in enumerate(zones.zones):
        color = ZONE_BGR[index % len(ZONE_BGR)]
        pixels = _zone_pixels(view, zone.cells)
        _blend(image, pixels > 0, color, 0.18)
        contours, _ = cv2.findContours(pixels, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(image, contours, -1, color, line + 1, cv2.LINE_AA)
        where = _zone_label_at(pixels)
        deadline = zone.revisit_deadline_s
        text = zone.name if deadline is None else f"{zone.name} ({deadline:g} s)"
        if where is not None:
            labels.append((text, where, color))
    if zones.keepout_zones:
        rows, cols = np.mgrid[0:height, 0:width]
        spacing = max(6, round(max(height, width) / 110))
        stripes = ((rows + cols) % spacing) < max(1, spacing // 4)
        for zone in zones.keepout_zones:
            pixels = _zone_pixels(view, zone.cells)
            _blend(image, pixels > 0, KEEPOUT_BGR, 0.12)
            image[(pixels > 0) & stripes] = KEEPOUT_BGR
            contours, _ = cv2.findContours(pixels, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            cv2.drawContours(image, contours, -1, KEEPOUT_BGR, line + 1, cv2.LINE_AA)
            where = _zone_label_at(pixels)
            if where is not None:
                labels.append((f"keepout: {zone.name}", where, KEEPOUT_BGR))
    return labels


def _write_zone_labels(
    image: NDArray[np.uint8], labels: Sequence[tuple[str, tuple[int, int], Color]], size: float
) -> None:
    height, width = image.shape[:2]
    for text, (x, y), color in labels:
        text_width, text_height, _ = _text_size(text, size, 2)
        left = min(max(2, x - text_width // 2), max(2, width - text_width - 2))
        org = (left, min(height - 2, y + text_height // 2))
        cv2.putText(image, text, org, _FONT, size, WHITE, 4, cv2.LINE_AA)
        cv2.putText(image, text, org, _FONT, size, color, 2, cv2.LINE_AA)


def _draw_start(image: NDArray[np.uint8], view: _View, start: PoseLike, size_px: float) -> None:
    centre = view.world_to_px([[start.x_m, start.y_m]])[0]
    heading = view.grid.yaw_to_grid(start.yaw_rad)
    direction = np.array([math.cos(heading), -math.sin(heading)])
    normal = np.array([-direction[1], direction[0]])
    triangle = np.array(
        [
            centre + direction * size_px * 1.3,
            centre - direction * size_px * 0.8 + normal * size_px * 0.9,
            centre - direction * size_px * 0.8 - normal * size_px * 0.9,
        ]
    )
    polygon = _fixed(triangle)
    cv2.fillPoly(image, [polygon], START_BGR, cv2.LINE_AA, _SHIFT)
    cv2.polylines(image, [polygon], True, WHITE, 1, cv2.LINE_AA, _SHIFT)


def _draw_map(
    grid: OccupancyGrid,
    view: _View,
    *,
    seen: NDArray[np.bool_] | None,
    waypoints: Sequence[PoseLike],
    path_m: ArrayLike | None,
    trajectory_m: ArrayLike | None,
    colors: Sequence[Color] | None,
    sensor: SensorModel | None,
    heat: NDArray[np.float64] | None,
    heat_vmax: float,
    wedges: WedgeMode,
    number_waypoints: bool,
    first_number: int,
    start: PoseLike | None,
    chevrons: bool,
    zones: ZoneMap | None = None,
    labels: Sequence[str] | None = None,
) -> NDArray[np.uint8]:
    """The map panel: cells, heat or seen area, wedges, loop, trajectory, waypoints, start.

    Long because it draws the overlays in their z-order on one canvas and each one is a
    few lines of OpenCV calls on the same view transform; split, every piece would take
    the canvas, the view and the scale as arguments and nothing would read easier.
    """
    rows = slice(view.row0, view.row0 + view.rows)
    cols = slice(view.col0, view.col0 + view.cols)
    occupancy = grid.occupancy[rows, cols]
    occupied = occupancy == OCCUPIED
    base = np.empty((view.rows, view.cols, 3), dtype=np.uint8)
    base[:] = UNKNOWN_BGR
    base[occupancy == FREE] = FREE_BGR
    base[occupied] = OCCUPIED_BGR
    if heat is not None:
        values = heat[rows, cols]
        finite = np.isfinite(values) & ~occupied
        if finite.any():
            heat_colors = _heat_colors(values, heat_vmax)
            base[finite] = (
                heat_colors[finite].astype(np.float32) * 0.8 + base[finite].astype(np.float32) * 0.2
            ).astype(np.uint8)
    if seen is not None:
        _blend(base, seen[rows, cols] & ~occupied, SEEN_BGR, 0.55 if heat is None else 0.15)
    image = _resize(base, view)
    if view.scale < 1.0:
        # averaging would fade thin walls to grey: a pixel partly on a wall is a wall
        share = cv2.resize(
            occupied.astype(np.float32),
            (view.width_px, view.height_px),
            interpolation=cv2.INTER_AREA,
        )
        image[share > 0.2] = OCCUPIED_BGR
    height, width = image.shape[:2]
    long_side = max(height, width)
    line = max(1, round(long_side / 500))
    radius = float(np.clip(long_side / 170, 3.0, 8.0))
    font_size = float(np.clip(long_side / 2500, 0.33, 0.5))
    zone_labels = _draw_zones(image, view, zones) if zones is not None else []
    taken = _Occupancy(height, width)
    # labels read badly on walls: occupied pixels count against a place, less than the loop
    walls = cv2.resize(occupied.astype(np.uint8), (width, height), interpolation=cv2.INTER_NEAREST)
    taken.mask[walls > 0] = 1

    point_colors = list(colors) if colors else [WAYPOINT_BGR] * len(waypoints)
    if sensor is not None and waypoints and wedges != "none":
        footprint_colors = list(colors) if colors else [WEDGE_BGR] * len(waypoints)
        fill = 0.12 if seen is None and heat is None else (0.0 if wedges == "visible" else 0.1)
        _draw_footprints(image, view, waypoints, footprint_colors, sensor, wedges, fill)

    centres = (
        view.world_to_px([[p.x_m, p.y_m] for p in waypoints]) if waypoints else np.zeros((0, 2))
    )
    if path_m is not None:
        path_px = view.world_to_px(path_m)
        if len(path_px) >= 2:
            fixed = _fixed(path_px)
            cv2.polylines(image, [fixed], False, PATH_BGR, line + 1, cv2.LINE_AA, _SHIFT)
            cv2.polylines(taken.mask, [fixed], False, 2, line + 3, cv2.LINE_8, _SHIFT)
            if chevrons:
                spacing = float(np.clip(long_side / 16, 40.0, 120.0))
                size = 3.5 + 2.0 * line
                for position, direction in _chevrons(path_px, spacing, centres, radius + 7):
                    polygon = _chevron_polygon(position, direction, size)
                    cv2.fillPoly(image, [polygon], CHEVRON_BGR, cv2.LINE_AA, _SHIFT)
    if trajectory_m is not None:
        trajectory = _fixed(view.world_to_px(trajectory_m))
        if len(trajectory) >= 2:
            thickness = max(1, line - 1)
            cv2.polylines(
                image, [trajectory], False, TRAJECTORY_BGR, thickness, cv2.LINE_AA, _SHIFT
            )
            cv2.polylines(taken.mask, [trajectory], False, 2, thickness + 2, cv2.LINE_8, _SHIFT)

    headings = []
    for pose, centre, color in zip(waypoints, centres, point_colors, strict=True):
        yaw = view.grid.yaw_to_grid(pose.yaw_rad)
        heading = np.array([math.cos(yaw), -math.sin(yaw)])
        headings.append(heading)
        tip = centre + heading * radius * 2.8
        cv2.arrowedLine(image, _pt(centre), _pt(tip), color, line, cv2.LINE_AA, _SHIFT, 0.4)
        cv2.line(taken.mask, _pt(centre), _pt(tip), 4, line + 4, cv2.LINE_8, _SHIFT)
    for centre, color in zip(centres, point_colors, strict=True):
        fixed_radius = round(radius * (1 << _SHIFT))
        cv2.circle(image, _pt(centre), fixed_radius, color, -1, cv2.LINE_AA, _SHIFT)
        cv2.circle(image, _pt(centre), fixed_radius, WHITE, 1, cv2.LINE_AA, _SHIFT)
        cv2.circle(taken.mask, _pt(centre), fixed_radius + (3 << _SHIFT), 6, -1, cv2.LINE_8, _SHIFT)
    if start is not None:
        _draw_start(image, view, start, radius * 1.3)
        corner = view.world_to_px([[start.x_m, start.y_m]])[0] - radius * 1.8
        taken.take(round(corner[0]), round(corner[1]), round(radius * 3.6), round(radius * 3.6), 6)
    if number_waypoints:
        for index, (centre, heading) in enumerate(zip(centres, headings, strict=True)):
            label = str(index + first_number) if labels is None else labels[index]
            if not label:
                continue
            text_width, text_height, descent = _text_size(label, font_size)
            box = (text_width + 2, text_height + descent + 2)
            places = _label_places((centre[0], centre[1]), (heading[0], heading[1]), radius, box)
            costs = [taken.cost(left, top, *box) for left, top in places]
            left, top = places[int(np.argmin(costs))]
            taken.take(left, top, box[0], box[1], 8)
            _halo_text(image, label, (left + 1, top + 1 + text_height), font_size, TEXT_BGR)
    _write_zone_labels(image, zone_labels, font_size * 1.1)
    return image


# --- frame: title, legend, scale bar, colour bar ------------------------------------------
def _colorbar(height: int, vmax: float, label: str) -> NDArray[np.uint8]:
    """A vertical colour bar panel ``height`` px tall: ramp, ticks, vertical label."""
    tick_size = 0.4
    step = nice_step(vmax, 5)
    ticks = [k * step for k in range(int(vmax / step + 1e-9) + 1)]
    tick_texts = [format_tick(value, step) for value in ticks]
    tick_width = max(_text_size(text, tick_size)[0] for text in tick_texts)
    label_size = 0.45
    label_lines = _wrap(label, label_size, max(40, height - 40))
    _, label_height, label_descent = _text_size("Ag", label_size)
    line_height = label_height + label_descent + 4
    bar_width = 16
    width = 10 + bar_width + 6 + tick_width + 10 + line_height * len(label_lines) + 4
    panel = np.full((height, width, 3), 255, dtype=np.uint8)
    top, bottom = 10, height - 10
    span = max(2, bottom - top)
    levels = np.linspace(vmax, 0.0, span)[:, None]
    panel[top : top + span, 10 : 10 + bar_width] = _heat_colors(
        np.repeat(levels, bar_width, axis=1), vmax
    )
    cv2.rectangle(panel, (9, top - 1), (10 + bar_width, top + span), FRAME_BGR, 1)
    for value, text in zip(ticks, tick_texts, strict=True):
        y = round(top + (1.0 - value / max(vmax, 1e-9)) * (span - 1))
        cv2.line(panel, (10 + bar_width, y), (10 + bar_width + 4, y), TEXT_BGR, 1)
        _, text_height, _ = _text_size(text, tick_size)
        baseline = min(max(y + text_height // 2, top + text_height), height - 2)
        _text(panel, text, (10 + bar_width + 6, baseline), tick_size)
    # the label, written bottom-to-top beside the ticks
    strip = np.full((line_height * len(label_lines), span, 3), 255, dtype=np.uint8)
    for index, text in enumerate(label_lines):
        text_width = _text_size(text, label_size)[0]
        org = ((span - text_width) // 2, index * line_height + label_height + 2)
        _text(strip, text, org, label_size)
    rotated = cv2.rotate(strip, cv2.ROTATE_90_COUNTERCLOCKWISE)
    left = 10 + bar_width + 6 + tick_width + 10
    panel[top : top + span, left : left + rotated.shape[1]] = rotated
    return panel


@dataclass(frozen=True, slots=True)
class _LegendEntry:
    label: str
    color: Color
    kind: Literal["box", "line", "dot", "footprint", "start", "loop", "zone", "hatch"]


def _legend_symbol(canvas: NDArray[np.uint8], entry: _LegendEntry, x: int, y: int) -> None:
    """Draw the 18 px wide symbol of ``entry`` with its vertical middle at ``y``."""
    if entry.kind == "box":
        cv2.rectangle(canvas, (x, y - 6), (x + 14, y + 6), entry.color, -1)
        cv2.rectangle(canvas, (x, y - 6), (x + 14, y + 6), (120, 120, 120), 1)
    elif entry.kind == "zone":
        overlay = canvas.copy()
        cv2.rectangle(overlay, (x, y - 6), (x + 14, y + 6), entry.color, -1)
        cv2.addWeighted(overlay, 0.35, canvas, 0.65, 0.0, dst=canvas)
        cv2.rectangle(canvas, (x, y - 6), (x + 14, y + 6), entry.color, 2)
    elif entry.kind == "hatch":
        patch = canvas[y - 6 : y + 7, x : x + 15]
        rows, cols = np.mgrid[0 : patch.shape[0], 0 : patch.shape[1]]
        patch[((rows + cols) % 5) < 2] = entry.color
        cv2.rectangle(canvas, (x, y - 6), (x + 14, y + 6), entry.color, 2)
    elif entry.kind == "footprint":
        cv2.rectangle(canvas, (x, y - 6), (x + 14, y + 6), entry.color, 1, cv2.LINE_AA)
    elif entry.kind == "line":
        cv2.line(canvas, (x, y), (x + 18, y), entry.color, 2, cv2.LINE_AA)
    elif entry.kind == "loop":
        cv2.line(canvas, (x, y), (x + 18, y), entry.color, 3, cv2.LINE_AA)
        tip = np.array([[x + 14.0, y], [x + 6.0, y - 5.0], [x + 6.0, y + 5.0]])
        cv2.fillPoly(canvas, [_fixed(tip)], CHEVRON_BGR, cv2.LINE_AA, _SHIFT)
    elif entry.kind == "start":
        triangle = np.array([[x + 17.0, y], [x + 3.0, y - 6.0], [x + 3.0, y + 6.0]])
        cv2.fillPoly(canvas, [_fixed(triangle)], entry.color, cv2.LINE_AA, _SHIFT)
    else:
        cv2.circle(canvas, (x + 8, y), 5, entry.color, -1, cv2.LINE_AA)
        cv2.circle(canvas, (x + 8, y), 5, WHITE, 1, cv2.LINE_AA)


def _frame(
    image: NDArray[np.uint8],
    view: _View,
    *,
    title: str,
    figures: str,
    entries: Sequence[_LegendEntry],
    heat_vmax: float | None,
    heat_label: str,
) -> NDArray[np.uint8]:
    """Put the map panel on a white canvas with title, legend, scale bar and colour bar."""
    map_height, width = image.shape[:2]
    # the body is at least tall enough for a readable colour bar
    height = max(map_height, 160) if heat_vmax is not None else map_height
    bar = _colorbar(height, heat_vmax, heat_label) if heat_vmax is not None else None
    bar_width = bar.shape[1] if bar is not None else 0
    canvas_width = max(width + bar_width, 420) + 2 * _PAD
    text_width = canvas_width - 2 * _PAD

    title_size, figures_size, legend_size = 0.6, 0.48, 0.45
    header: list[tuple[str, float, Color]] = [
        (line, title_size, TEXT_BGR) for line in _wrap(title, title_size, text_width)
    ]
    header += [(line, figures_size, MUTED_BGR) for line in _wrap(figures, figures_size, text_width)]
    header_px = _PAD + sum(_text_size("Ag", size)[1] + 9 for _, size, _ in header)
    header_px += 4 if header else 0

    # the scale bar sits at the right end of the first legend row
    bar_m = _scale_bar_m(min(160.0, width / 4), view.px_per_m)
    bar_px = max(1, round(bar_m * view.px_per_m))
    bar_text = f"{bar_m:g} m"
    scale_width = bar_px + 8 + _text_size(bar_text, legend_size)[0]
    rows: list[list[tuple[_LegendEntry, int]]] = [[]]
    x = 0
    for entry in entries:
        item_width = 24 + _text_size(entry.label, legend_size)[0]
        limit = text_width - (scale_width + 24 if len(rows) == 1 else 0)
        if rows[-1] and x + item_width > limit:
            rows.append([])
            x = 0
        rows[-1].append((entry, x))
        x += item_width + 18
    row_px = 22
    footer_px = 10 + row_px * len(rows) + 4

    canvas = np.full((header_px + height + footer_px, canvas_width, 3), 255, dtype=np.uint8)
    canvas[header_px : header_px + map_height, _PAD : _PAD + width] = image
    cv2.rectangle(
        canvas, (_PAD - 1, header_px - 1), (_PAD + width, header_px + map_height), FRAME_BGR
    )
    if bar is not None:
        canvas[header_px : header_px + height, _PAD + width : _PAD + width + bar_width] = bar
    y = _PAD
    for line, size, color in header:
        ascent = _text_size("Ag", size)[1]
        _text(canvas, line, (_PAD, y + ascent), size, color)
        y += ascent + 9
    for index, row in enumerate(rows):
        middle = header_px + height + 10 + row_px * index + row_px // 2
        for entry, offset in row:
            _legend_symbol(canvas, entry, _PAD + offset, middle)
            ascent = _text_size(entry.label, legend_size)[1]
            _text(canvas, entry.label, (_PAD + offset + 24, middle + ascent // 2), legend_size)
    middle = header_px + height + 10 + row_px // 2
    x1 = _PAD + text_width
    x0 = x1 - bar_px
    cv2.line(canvas, (x0, middle + 3), (x1, middle + 3), TEXT_BGR, 2)
    cv2.line(canvas, (x0, middle - 3), (x0, middle + 3), TEXT_BGR, 2)
    cv2.line(canvas, (x1, middle - 3), (x1, middle + 3), TEXT_BGR, 2)
    label_width, ascent, _ = _text_size(bar_text, legend_size)
    _text(canvas, bar_text, (x0 - label_width - 8, middle + ascent // 2), legend_size)
    return canvas


# --- the entry points ---------------------------------------------------------------------
def render_plan(
    grid: OccupancyGrid,
    *,
    seen: NDArray[np.bool_] | None = None,
    waypoints: Sequence[PoseLike] = (),
    path_m: ArrayLike | None = None,
    trajectory_m: ArrayLike | None = None,
    waypoint_colors_bgr: Sequence[Color] | None = None,
    sensor: SensorModel | None = None,
    heat: NDArray[np.floating] | None = None,
    heat_label: str = "seconds unseen",
    heat_max: float | None = None,
    title: str = "",
    scale: float | None = None,
    number_waypoints: bool = True,
    wedges: WedgeMode = "visible",
    first_number: int = 0,
    start: PoseLike | None = None,
    figures: str = "",
    legend: Sequence[tuple[str, Color]] = (),
    crop: bool = True,
    margin_cells: int | None = None,
    chevrons: bool = True,
    frame: bool = True,
    target_px: int = _TARGET_PX,
    zones: ZoneMap | None = None,
    waypoint_labels: Sequence[str] | None = None,
) -> NDArray[np.uint8]:
    """A BGR image of ``grid`` with the given overlays (every overlay is optional).

    ``seen`` and ``heat`` are grid-shaped (heat: per-cell value, NaN = no value; drawn on
    non-occupied cells, scaled to ``heat_max`` or the 99th percentile). ``path_m`` and
    ``trajectory_m`` are ``(N, 2)`` map-frame points. ``sensor`` enables the camera
    footprints (``wedges``). ``scale`` is pixels per cell (default: about ``target_px`` on the
    long side of the drawn window). ``start`` marks the start pose; ``figures`` is a line of
    key figures under the title; ``legend`` adds ``(label, colour)`` dot entries (e.g. what
    ``waypoint_colors_bgr`` mean). ``crop=False`` draws the whole grid. ``frame=False``
    returns the bare map panel (no title, legend or colour bar). ``zones`` draws the zones
    (tinted, outlined, named) and keepout areas (hatched red) of a ``ZoneMap``;
    ``waypoint_labels`` replaces the numbers (one string per waypoint, ``""``: none).
    Raises ``ValueError`` for overlays of the wrong shape and bad options.

    Long because it checks every optional overlay against the grid before drawing
    anything, then lays out title, panel, legend and colour bar, each depending on the
    options before it (the drawing itself is ``_draw_map``).
    """
    if wedges not in _WEDGE_MODES:
        raise ValueError(f"wedges must be one of {', '.join(_WEDGE_MODES)}, got {wedges!r}")
    if first_number not in (0, 1):
        raise ValueError(f"first_number must be 0 or 1, got {first_number}")
    if waypoint_colors_bgr is not None and len(waypoint_colors_bgr) not in (0, len(waypoints)):
        raise ValueError(
            f"waypoint_colors_bgr has {len(waypoint_colors_bgr)} colours for "
            f"{len(waypoints)} waypoints"
        )
    if seen is not None and seen.shape != grid.shape:
        raise ValueError(f"seen has shape {seen.shape}, the grid {grid.shape}")
    if waypoint_labels is not None and len(waypoint_labels) != len(waypoints):
        raise ValueError(
            f"waypoint_labels has {len(waypoint_labels)} labels for {len(waypoints)} waypoints"
        )
    if zones is not None and zones.shape != grid.shape:
        raise ValueError(f"zones are for shape {zones.shape}, the grid {grid.shape}")
    values: NDArray[np.float64] | None = None
    heat_vmax = 0.0
    if heat is not None:
        values = np.asarray(heat, dtype=np.float64)
        if values.shape != grid.shape:
            raise ValueError(f"heat has shape {values.shape}, the grid {grid.shape}")
        finite = np.isfinite(values) & (grid.occupancy != OCCUPIED)
        if heat_max:
            heat_vmax = float(heat_max)
        elif finite.any():
            heat_vmax = float(np.percentile(values[finite], 99))
        heat_vmax = heat_vmax if heat_vmax > 0.0 else 1.0

    overlay_points = [np.zeros((0, 2))]
    for points in (path_m, trajectory_m):
        if points is not None:
            overlay_points.append(np.asarray(points, dtype=np.float64).reshape(-1, 2))
    overlay_points += [
        np.array([[p.x_m, p.y_m]]) for p in (*waypoints, *([start] if start else []))
    ]
    if crop:
        row0, row1, col0, col1 = content_bounds(
            grid, points_m=np.vstack(overlay_points), margin_cells=margin_cells
        )
    else:
        row0, row1, col0, col1 = 0, grid.rows, 0, grid.cols
    if scale is None:
        fit = target_px / max(row1 - row0, col1 - col0)
        # integer upscaling keeps cells crisp; between 1x and 2x a fraction beats a tiny picture
        scale = float(round(fit)) if fit >= 2.0 else fit
    if not scale > 0.0:
        raise ValueError(f"scale must be positive, got {scale}")
    view = _View(grid, row0, col0, row1 - row0, col1 - col0, float(scale))

    image = _draw_map(
        grid,
        view,
        seen=seen,
        waypoints=waypoints,
        path_m=path_m,
        trajectory_m=trajectory_m,
        colors=waypoint_colors_bgr or None,
        sensor=sensor,
        heat=values,
        heat_vmax=heat_vmax,
        wedges=wedges,
        number_waypoints=number_waypoints,
        first_number=first_number,
        start=start,
        chevrons=chevrons,
        zones=zones,
        labels=waypoint_labels,
    )
    if not frame:
        return image

    window = grid.occupancy[row0:row1, col0:col1]
    # with caller colours the legend symbols stay neutral; ``legend`` says what colours mean
    neutral = MUTED_BGR if waypoint_colors_bgr else None
    entries = [_LegendEntry("free", FREE_BGR, "box"), _LegendEntry("occupied", OCCUPIED_BGR, "box")]
    if (window == UNKNOWN).any():
        entries.append(_LegendEntry("unknown", UNKNOWN_BGR, "box"))
    if seen is not None:
        entries.append(_LegendEntry("seen", SEEN_BGR, "box"))
    if sensor is not None and waypoints and wedges != "none":
        name = "camera view" if wedges == "visible" else "camera sector"
        entries.append(_LegendEntry(name, neutral or WEDGE_BGR, "footprint"))
    if path_m is not None:
        entries.append(_LegendEntry("loop", PATH_BGR, "loop"))
    if trajectory_m is not None:
        entries.append(_LegendEntry("driven", TRAJECTORY_BGR, "line"))
    if waypoints:
        count = len(waypoints)
        numbered = f"{first_number}-{count - 1 + first_number}" if number_waypoints else ""
        label = f"waypoints {numbered}" if numbered and count > 1 else f"waypoints ({count})"
        entries.append(_LegendEntry(label, neutral or WAYPOINT_BGR, "dot"))
    if start is not None:
        entries.append(_LegendEntry("start", START_BGR, "start"))
    if zones is not None:
        for index, zone in enumerate(zones.zones):
            deadline = zone.revisit_deadline_s
            label = zone.name if deadline is None else f"{zone.name}: every {deadline:g} s"
            entries.append(_LegendEntry(label, ZONE_BGR[index % len(ZONE_BGR)], "zone"))
        entries += [
            _LegendEntry(f"keepout: {zone.name}", KEEPOUT_BGR, "hatch")
            for zone in zones.keepout_zones
        ]
    entries += [_LegendEntry(label, color, "dot") for label, color in legend]
    return _frame(
        image,
        view,
        title=title,
        figures=figures,
        entries=entries,
        heat_vmax=heat_vmax if heat is not None else None,
        heat_label=heat_label,
    )


def plan_figures(plan: PatrolPlan) -> str:
    """The key figures of ``plan`` as one line (waypoints, coverage, loop, revisit time)."""
    m = plan.metrics
    text = (
        f"{m.waypoint_count} waypoints; coverage {100 * m.coverage:.1f} %; "
        f"loop {m.length_m:.1f} m; revisit {m.revisit_time_s:.0f} s; "
        f"camera {math.degrees(plan.options.sensor.fov_rad):.0f} deg / "
        f"{plan.options.sensor.range_m:g} m"
    )
    for zone in m.zones:
        limit = "" if zone.revisit_deadline_s is None else f" / {zone.revisit_deadline_s:g} s"
        text += f"; {zone.name} worst {zone.worst_revisit_s:.0f} s{limit}"
    return text


def repeated_stop_labels(stop_index: Sequence[int]) -> list[str]:
    """Waypoint labels for a sequence that repeats stops: each stop once, at its first
    visit, as ``"14"`` or ``"14 x10"`` (its first waypoint index, its visits per cycle)."""
    visits: dict[int, int] = {}
    for stop in stop_index:
        visits[stop] = visits.get(stop, 0) + 1
    labels, done = [], set()
    for index, stop in enumerate(stop_index):
        if stop in done:
            labels.append("")
            continue
        done.add(stop)
        labels.append(str(index) if visits[stop] == 1 else f"{index} x{visits[stop]}")
    return labels


def render_patrol_plan(
    plan: PatrolPlan,
    *,
    title: str | None = None,
    trajectory_m: ArrayLike | None = None,
    **options: object,
) -> NDArray[np.uint8]:
    """``render_plan`` of a whole plan: seen area, footprints, loop, start, key figures.

    ``title`` defaults to the map's file name; further keyword ``options`` go to
    ``render_plan`` unchanged.
    """
    source = Path(plan.grid.source)
    name = source.parent.name if source.stem == "map" and source.parent.name else source.stem
    if "zones" not in options and plan.zones is not None:
        options = {**options, "zones": plan.zones.zone_map}
        if "waypoint_labels" not in options:
            options["waypoint_labels"] = repeated_stop_labels(plan.zones.stop_index)
    return render_plan(
        plan.grid,
        seen=plan.seen,
        waypoints=[w.pose for w in plan.waypoints],
        path_m=plan.path_m,
        trajectory_m=trajectory_m,
        sensor=plan.options.sensor,
        start=plan.start,
        title=f"patrol plan: {name}" if title is None else title,
        figures=plan_figures(plan),
        **options,  # type: ignore[arg-type]
    )
