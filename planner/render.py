"""Pictures of maps, plans, driven trajectories and idleness heat maps (OpenCV drawing).

``render_plan`` draws, in this order: the map (free light, occupied dark, unknown grey), an
optional per-cell heat map (e.g. seconds unseen) with a colour bar, the seen area as a tint,
FoV wedges of the waypoints, the loop path, an optional driven trajectory, numbered
waypoints, a title strip and a legend with a scale bar. Everything geometric is given in the
map frame [m] and placed through ``OccupancyGrid.world_to_rc``, so rotated origins work.
Small maps are upscaled to about 1000 px on the long side; lines are anti-aliased and drawn
with sub-pixel precision. ``write_png`` checks ``cv2.imwrite``'s return value.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.grid import FREE, OCCUPIED, OccupancyGrid
from planner.types import SensorModel

__all__ = ["PoseLike", "render_plan", "write_png"]

Color = tuple[int, int, int]

FREE_BGR: Color = (250, 250, 250)
OCCUPIED_BGR: Color = (45, 45, 45)
UNKNOWN_BGR: Color = (196, 196, 196)
SEEN_BGR: Color = (150, 215, 150)
PATH_BGR: Color = (200, 90, 20)
TRAJECTORY_BGR: Color = (20, 120, 240)
WAYPOINT_BGR: Color = (160, 40, 40)
WEDGE_BGR: Color = (60, 170, 250)
TEXT_BGR: Color = (30, 30, 30)

_SHIFT = 4  # sub-pixel bits for cv2 drawing
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_TARGET_PX = 1000.0


class PoseLike(Protocol):
    """Anything with a map-frame position and heading (``Pose``, ``Waypoint``)."""

    @property
    def x_m(self) -> float: ...

    @property
    def y_m(self) -> float: ...

    @property
    def yaw_rad(self) -> float: ...


def _pixels(grid: OccupancyGrid, points_m: ArrayLike, scale: float) -> NDArray[np.int32]:
    """Map-frame points ``(N, 2)`` -> fixed-point pixel coordinates ``(N, 2)`` for cv2."""
    points = np.asarray(points_m, dtype=np.float64).reshape(-1, 2)
    dx = points[:, 0] - grid.origin.x_m
    dy = points[:, 1] - grid.origin.y_m
    cos, sin = math.cos(grid.origin.yaw_rad), math.sin(grid.origin.yaw_rad)
    gx = (cos * dx + sin * dy) / grid.resolution_m
    gy = (-sin * dx + cos * dy) / grid.resolution_m
    col = gx * scale
    row = (grid.rows - gy) * scale
    return np.round(np.stack([col, row], axis=1) * (1 << _SHIFT)).astype(np.int32)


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


def _resize(image: NDArray[np.uint8], scale: float) -> NDArray[np.uint8]:
    rows, cols = image.shape[:2]
    size = (max(1, round(cols * scale)), max(1, round(rows * scale)))
    interpolation = cv2.INTER_NEAREST if scale >= 1.0 else cv2.INTER_AREA
    return np.asarray(cv2.resize(image, size, interpolation=interpolation), dtype=np.uint8)


def _text(
    image: NDArray[np.uint8],
    text: str,
    org: tuple[int, int],
    size: float,
    color: Color = TEXT_BGR,
    thickness: int = 1,
) -> None:
    cv2.putText(image, text, org, _FONT, size, color, thickness, cv2.LINE_AA)


def _label(image: NDArray[np.uint8], text: str, centre: tuple[int, int], size: float) -> None:
    (width, height), _ = cv2.getTextSize(text, _FONT, size, 1)
    org = (centre[0] - width // 2, centre[1] + height // 2)
    cv2.putText(image, text, org, _FONT, size, (255, 255, 255), 3, cv2.LINE_AA)
    cv2.putText(image, text, org, _FONT, size, WAYPOINT_BGR, 1, cv2.LINE_AA)


def _wedge(
    grid: OccupancyGrid, pose: PoseLike, sensor: SensorModel, scale: float
) -> NDArray[np.int32]:
    fov = min(sensor.fov_rad, 2.0 * math.pi)
    steps = max(8, int(math.degrees(fov) / 3))
    angles = pose.yaw_rad + np.linspace(-fov / 2, fov / 2, steps)
    arc = np.stack(
        [pose.x_m + sensor.range_m * np.cos(angles), pose.y_m + sensor.range_m * np.sin(angles)],
        axis=1,
    )
    points = np.vstack([[pose.x_m, pose.y_m], arc]) if fov < 2.0 * math.pi else arc
    return _pixels(grid, points, scale)


def _scale_bar_m(width_px: float, scale_px_per_m: float) -> float:
    target_m = width_px / scale_px_per_m
    for candidate in (0.5, 1, 2, 5, 10, 20, 50, 100, 200, 500):
        if candidate >= target_m:
            return float(candidate)
    return 1000.0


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
) -> NDArray[np.uint8]:
    """A BGR image of ``grid`` with the given overlays (every overlay is optional).

    ``seen`` and ``heat`` are grid-shaped (heat: per-cell value, NaN = no value; drawn on
    non-occupied cells, scaled to ``heat_max`` or the 99th percentile). ``path_m`` and
    ``trajectory_m`` are ``(N, 2)`` map-frame points. ``sensor`` adds FoV wedges to the
    waypoints. ``scale`` is pixels per cell (default: about 1000 px on the long side).
    """
    rows, cols = grid.shape
    if scale is None:
        scale = _TARGET_PX / max(rows, cols)
        scale = float(max(1, round(scale))) if scale >= 1.0 else scale
    if not scale > 0.0:
        raise ValueError(f"scale must be positive, got {scale}")
    base = np.empty((rows, cols, 3), dtype=np.uint8)
    base[:] = UNKNOWN_BGR
    base[grid.occupancy == FREE] = FREE_BGR
    occupied = grid.occupancy == OCCUPIED
    base[occupied] = OCCUPIED_BGR
    heat_vmax = 0.0
    if heat is not None:
        values = np.asarray(heat, dtype=np.float64)
        if values.shape != grid.shape:
            raise ValueError(f"heat has shape {values.shape}, the grid {grid.shape}")
        finite = np.isfinite(values) & ~occupied
        if finite.any():
            heat_vmax = float(heat_max) if heat_max else float(np.percentile(values[finite], 99))
            colors = _heat_colors(values, heat_vmax)
            base[finite] = (
                colors[finite].astype(np.float32) * 0.8 + base[finite].astype(np.float32) * 0.2
            ).astype(np.uint8)
    if seen is not None:
        if seen.shape != grid.shape:
            raise ValueError(f"seen has shape {seen.shape}, the grid {grid.shape}")
        _blend(base, seen & ~occupied, SEEN_BGR, 0.55 if heat is None else 0.15)
    image = _resize(base, scale)
    height, width = image.shape[:2]
    line = max(1, round(min(width, height) / 400))

    if sensor is not None and waypoints:
        overlay = image.copy()
        for index, pose in enumerate(waypoints):
            color = waypoint_colors_bgr[index] if waypoint_colors_bgr else WEDGE_BGR
            polygon = _wedge(grid, pose, sensor, scale)
            cv2.fillPoly(overlay, [polygon], color, cv2.LINE_AA, _SHIFT)
        cv2.addWeighted(overlay, 0.14, image, 0.86, 0.0, dst=image)
        for index, pose in enumerate(waypoints):
            color = waypoint_colors_bgr[index] if waypoint_colors_bgr else WEDGE_BGR
            polygon = _wedge(grid, pose, sensor, scale)
            cv2.polylines(image, [polygon], True, color, 1, cv2.LINE_AA, _SHIFT)
    if path_m is not None:
        path = _pixels(grid, path_m, scale)
        if len(path) >= 2:
            cv2.polylines(image, [path], False, PATH_BGR, line + 1, cv2.LINE_AA, _SHIFT)
    if trajectory_m is not None:
        trajectory = _pixels(grid, trajectory_m, scale)
        if len(trajectory) >= 2:
            cv2.polylines(image, [trajectory], False, TRAJECTORY_BGR, line, cv2.LINE_AA, _SHIFT)
    radius = max(9, round(min(width, height) / 80))
    font_size = max(0.4, radius / 22)
    for index, pose in enumerate(waypoints):
        color = waypoint_colors_bgr[index] if waypoint_colors_bgr else WAYPOINT_BGR
        centre = _pixels(grid, [[pose.x_m, pose.y_m]], scale)[0]
        heading = _pixels(
            grid,
            [
                [
                    pose.x_m + math.cos(pose.yaw_rad) * radius * 2.2 / scale * grid.resolution_m,
                    pose.y_m + math.sin(pose.yaw_rad) * radius * 2.2 / scale * grid.resolution_m,
                ]
            ],
            scale,
        )[0]
        cv2.line(image, tuple(centre), tuple(heading), color, line, cv2.LINE_AA, _SHIFT)
        cv2.circle(image, tuple(centre), radius << _SHIFT, (255, 255, 255), -1, cv2.LINE_AA, _SHIFT)
        cv2.circle(image, tuple(centre), radius << _SHIFT, color, line, cv2.LINE_AA, _SHIFT)
        if number_waypoints:
            pixel = (int(centre[0]) >> _SHIFT, int(centre[1]) >> _SHIFT)
            _label(image, str(index + 1), pixel, font_size)

    return _frame(
        image,
        grid,
        scale,
        title,
        seen,
        waypoints,
        path_m,
        trajectory_m,
        heat_vmax if heat is not None else None,
        heat_label,
    )


def _frame(
    image: NDArray[np.uint8],
    grid: OccupancyGrid,
    scale: float,
    title: str,
    seen: NDArray[np.bool_] | None,
    waypoints: Sequence[PoseLike],
    path_m: ArrayLike | None,
    trajectory_m: ArrayLike | None,
    heat_vmax: float | None,
    heat_label: str,
) -> NDArray[np.uint8]:
    """Add a title strip, a legend strip with a scale bar, and a colour bar for the heat map."""
    height, width = image.shape[:2]
    text_size = 0.5
    header = 34
    footer = 36
    bar = 90 if heat_vmax is not None else 0
    canvas = np.full((height + header + footer, width + bar + 2 * 10, 3), 255, dtype=np.uint8)
    canvas[header : header + height, 10 : 10 + width] = image
    cv2.rectangle(canvas, (9, header - 1), (10 + width, header + height), (150, 150, 150), 1)
    if title:
        _text(canvas, title, (10, 23), 0.6, thickness=1)
    # legend
    entries: list[tuple[str, Color, str]] = [
        ("free", FREE_BGR, "box"),
        ("occupied", OCCUPIED_BGR, "box"),
        ("unknown", UNKNOWN_BGR, "box"),
    ]
    if seen is not None:
        entries.append(("seen", SEEN_BGR, "box"))
    if path_m is not None:
        entries.append(("loop", PATH_BGR, "line"))
    if trajectory_m is not None:
        entries.append(("driven", TRAJECTORY_BGR, "line"))
    if waypoints:
        entries.append((f"waypoints ({len(waypoints)})", WAYPOINT_BGR, "dot"))
    x = 12
    y = header + height + 23
    for label, color, kind in entries:
        if kind == "box":
            cv2.rectangle(canvas, (x, y - 11), (x + 14, y + 2), color, -1)
            cv2.rectangle(canvas, (x, y - 11), (x + 14, y + 2), (120, 120, 120), 1)
        elif kind == "line":
            cv2.line(canvas, (x, y - 4), (x + 16, y - 4), color, 3, cv2.LINE_AA)
        else:
            cv2.circle(canvas, (x + 7, y - 4), 6, color, 2, cv2.LINE_AA)
        _text(canvas, label, (x + 20, y), text_size)
        (text_width, _), _ = cv2.getTextSize(label, _FONT, text_size, 1)
        x += 20 + text_width + 16
    # scale bar at the right end of the title strip
    px_per_m = scale / grid.resolution_m
    bar_m = _scale_bar_m(min(120.0, width / 5), px_per_m)
    bar_px = round(bar_m * px_per_m)
    x1 = 10 + width - 4
    x0 = x1 - bar_px
    y = 20
    cv2.line(canvas, (x0, y), (x1, y), TEXT_BGR, 2)
    cv2.line(canvas, (x0, y - 5), (x0, y + 5), TEXT_BGR, 2)
    cv2.line(canvas, (x1, y - 5), (x1, y + 5), TEXT_BGR, 2)
    label = f"{bar_m:g} m"
    (text_width, _), _ = cv2.getTextSize(label, _FONT, text_size, 1)
    _text(canvas, label, (x0 - text_width - 8, y + 5), text_size)
    if heat_vmax is not None:
        left = 10 + width + 18
        top, bottom = header + 20, header + height - 20
        levels = np.linspace(1.0, 0.0, max(2, bottom - top))[:, None] * heat_vmax
        strip = _heat_colors(np.repeat(levels, 18, axis=1), heat_vmax)
        canvas[top : top + strip.shape[0], left : left + 18] = strip
        cv2.rectangle(
            canvas, (left - 1, top - 1), (left + 18, top + strip.shape[0]), (120, 120, 120), 1
        )
        for fraction in (0.0, 0.25, 0.5, 0.75, 1.0):
            ty = round(top + (1.0 - fraction) * (strip.shape[0] - 1))
            _text(canvas, f"{fraction * heat_vmax:.0f}", (left + 22, ty + 4), 0.4)
        _text(canvas, heat_label, (left - 6, top - 8), 0.38)
    return canvas


def write_png(image: NDArray[np.uint8], path: str | Path) -> Path:
    """Write ``image`` as PNG, creating the folder; raises ``OSError`` with the path on failure."""
    target = Path(path)
    if target.suffix.lower() != ".png":
        raise OSError(f"{target}: the image file name must end in .png")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise OSError(f"{target}: cannot create the folder ({error.strerror})") from None
    if not cv2.imwrite(str(target), image):
        raise OSError(f"{target}: cannot write the PNG (cv2.imwrite failed)")
    return target
