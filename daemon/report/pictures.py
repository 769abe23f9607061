"""Pictures of a patrol report (OpenCV): trajectory, idleness heat map, timeline.

* ``trajectory.png``: the map, the plan's loop, the driven trajectory and the waypoints
  coloured by their worst idleness relative to the planned revisit time (green = as
  planned, red = twice or more). Drawn by ``planner.render.render_plan``, so a planned loop
  (``fare-patrol plan --report``) and a driven one look the same.
* ``idleness.png``: per floor cell the longest time it went unseen (``render_plan``'s heat
  map with a colour bar in seconds); a cell never seen counts as unseen for the whole run.
  A zoned plan's zones (outlined, named with their deadline) and keepout areas (hatched) are
  drawn on it and on the trajectory.
* ``timeline.png``: two panels over run time: worst waypoint idleness (with the planned
  revisit time) and measured loop times (with planned); alerts (red), replans (blue), failed
  goals (orange), stalls and pose gaps (shaded) are marked; axes, ticks, labels, legends.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import NDArray

from fare_patrol.daemon.report.zones import plan_zone_map
from fare_patrol.planner.figures import format_duration, nice_ticks, write_png
from fare_patrol.planner.grid import OccupancyGrid
from fare_patrol.planner.render import render_plan, repeated_stop_labels
from fare_patrol.planner.types import Waypoint
from fare_patrol.planner.zones import ZoneMap

if TYPE_CHECKING:
    from fare_patrol.daemon.report.analyse import CoverageArrays, Report
    from fare_patrol.daemon.report.extract import LogData, PlanInfo

__all__ = [
    "idleness_color_bgr",
    "render_idleness",
    "render_timeline",
    "render_trajectory",
    "stop_labels",
    "write_pictures",
]

Image = NDArray[np.uint8]
FONT = cv2.FONT_HERSHEY_SIMPLEX
WHITE = (255, 255, 255)
INK = (40, 40, 40)
GRID_GREY = (225, 225, 225)
RED = (40, 40, 220)
BLUE = (200, 110, 30)
ORANGE = (0, 140, 255)
GREEN = (60, 170, 60)
PURPLE = (160, 60, 140)
TRAJECTORY = (200, 120, 0)


def idleness_color_bgr(worst_s: float, planned_s: float) -> tuple[int, int, int]:
    """Green at or below the planned revisit time, through yellow to red at twice it."""
    ratio = worst_s / planned_s if planned_s > 0 else 1.0
    level = min(1.0, max(0.0, ratio - 1.0))
    if level < 0.5:
        return (40, 190, int(40 + 400 * level))  # green -> yellow
    return (40, int(190 - 300 * (level - 0.5)), 240)  # yellow -> red


# --- map pictures (drawn by planner.render, the planner's own style) ------------------------
def stop_labels(plan: PlanInfo | None) -> list[str] | None:
    """Labels of a zoned plan's waypoints: each repeated stop once, ``"14 x10"``
    (``planner.render.repeated_stop_labels``); ``None``: the plain numbers."""
    if plan is None or plan.zones is None or len(plan.zones.stop_index) != len(plan.waypoints):
        return None
    return repeated_stop_labels(plan.zones.stop_index)


def render_trajectory(
    grid: OccupancyGrid,
    plan: PlanInfo | None,
    trajectory_m: NDArray[np.float64] | None,
    waypoint_worst_s: Sequence[float],
    *,
    title: str,
    lines: Sequence[str] = (),
    zones: ZoneMap | None = None,
) -> Image:
    """Map, the plan's loop, the driven trajectory, waypoints coloured by worst idleness
    (and ``zones``, a zoned plan's zones and keepout areas)."""
    waypoints = plan.waypoints if plan else ()
    planned = plan.revisit_time_s if plan else 0.0
    colors = [idleness_color_bgr(worst, planned) for worst in waypoint_worst_s]
    colors += [GREEN] * (len(waypoints) - len(colors))
    trajectory = np.zeros((0, 2)) if trajectory_m is None else np.asarray(trajectory_m)
    legend = [
        ("worst idleness <= planned", idleness_color_bgr(1.0, 1.0)),
        ("1.5 x planned", idleness_color_bgr(1.5, 1.0)),
        (">= 2 x planned", idleness_color_bgr(2.0, 1.0)),
    ]
    return render_plan(
        grid,
        waypoints=[Waypoint(*w) for w in waypoints],
        path_m=np.asarray(plan.path_m, dtype=np.float64).reshape(-1, 2) if plan else None,
        trajectory_m=trajectory,
        waypoint_colors_bgr=colors[: len(waypoints)],
        waypoint_labels=stop_labels(plan),
        sensor=plan.sensor if plan else None,
        title=title,
        figures="; ".join(lines),
        legend=legend if waypoints else (),
        zones=zones,
    )


def render_idleness(
    grid: OccupancyGrid,
    worst_s: NDArray[np.float64],
    floor: NDArray[np.bool_],
    never_seen: NDArray[np.bool_],
    waypoints: Sequence[tuple[float, float, float]],
    *,
    title: str,
    zones: ZoneMap | None = None,
    labels: Sequence[str] | None = None,
) -> Image:
    """Heat map of the longest time each floor cell went unseen (seconds scale at the side),
    with ``zones`` (a zoned plan's zones and keepout areas) drawn over it.

    Cells never seen went unseen for the whole run and get that value (the top of the scale).
    """
    return render_plan(
        grid,
        waypoints=[Waypoint(*w) for w in waypoints],
        heat=np.where(floor, worst_s, np.nan),
        heat_label="longest time unseen [s]",
        title=f"{title}; {int(never_seen.sum())} floor cells never seen",
        zones=zones,
        waypoint_labels=labels,
    )


# --- timeline ------------------------------------------------------------------------------
def _legend_row(
    image: Image, items: Sequence[tuple[str, tuple[int, int, int], str]], origin: tuple[int, int]
) -> None:
    """A legend laid out on one line starting at ``origin`` (left, baseline)."""
    x, y = origin
    for label, color, style in items:
        if style == "line":
            cv2.line(image, (x, y - 4), (x + 26, y - 4), color, 2, cv2.LINE_AA)
        elif style == "dash":
            for start in range(x, x + 26, 8):
                cv2.line(image, (start, y - 4), (start + 4, y - 4), color, 2, cv2.LINE_AA)
        elif style == "cross":
            cv2.drawMarker(
                image, (x + 13, y - 4), color, cv2.MARKER_TILTED_CROSS, 11, 2, cv2.LINE_AA
            )
        elif style == "triangle":
            cv2.drawMarker(
                image, (x + 13, y - 4), color, cv2.MARKER_TRIANGLE_DOWN, 12, 2, cv2.LINE_AA
            )
        else:
            cv2.rectangle(image, (x, y - 10), (x + 26, y + 2), color, -1)
        cv2.putText(image, label, (x + 32, y), FONT, 0.48, INK, 1, cv2.LINE_AA)
        x += 32 + cv2.getTextSize(label, FONT, 0.48, 1)[0][0] + 22


class _Panel:
    """One plot area: data -> pixel transforms, axes, ticks and labels."""

    def __init__(
        self,
        image: Image,
        box: tuple[int, int, int, int],
        x_range: tuple[float, float],
        y_range: tuple[float, float],
    ) -> None:
        self.image = image
        self.left, self.top, self.right, self.bottom = box
        self.x0, self.x1 = x_range
        self.y0, self.y1 = y_range

    def x(self, value: float) -> int:
        span = self.x1 - self.x0 or 1.0
        return round(self.left + (value - self.x0) / span * (self.right - self.left))

    def y(self, value: float) -> int:
        span = self.y1 - self.y0 or 1.0
        return round(self.bottom - (value - self.y0) / span * (self.bottom - self.top))

    def axes(self, x_label: str, y_label: str, x_unit_s: float, x_unit: str) -> None:
        image = self.image
        cv2.rectangle(image, (self.left, self.top), (self.right, self.bottom), WHITE, -1)
        for tick in nice_ticks(self.y0, self.y1, 5):
            y = self.y(tick)
            cv2.line(image, (self.left, y), (self.right, y), GRID_GREY, 1)
            text = f"{tick:g}"
            size = cv2.getTextSize(text, FONT, 0.45, 1)[0]
            cv2.putText(
                image, text, (self.left - 8 - size[0], y + 5), FONT, 0.45, INK, 1, cv2.LINE_AA
            )
        for tick in nice_ticks(self.x0 / x_unit_s, self.x1 / x_unit_s, 8):
            x = self.x(tick * x_unit_s)
            cv2.line(image, (x, self.top), (x, self.bottom), GRID_GREY, 1)
            cv2.line(image, (x, self.bottom), (x, self.bottom + 5), INK, 1)
            text = f"{tick:g}"
            size = cv2.getTextSize(text, FONT, 0.45, 1)[0]
            cv2.putText(
                image, text, (x - size[0] // 2, self.bottom + 20), FONT, 0.45, INK, 1, cv2.LINE_AA
            )
        cv2.rectangle(image, (self.left, self.top), (self.right, self.bottom), INK, 1)
        label = f"{x_label} [{x_unit}]"
        size = cv2.getTextSize(label, FONT, 0.5, 1)[0]
        cv2.putText(
            image,
            label,
            ((self.left + self.right - size[0]) // 2, self.bottom + 42),
            FONT,
            0.5,
            INK,
            1,
            cv2.LINE_AA,
        )
        self._vertical_label(y_label)

    def _vertical_label(self, text: str) -> None:
        size = cv2.getTextSize(text, FONT, 0.5, 1)[0]
        strip = np.full((size[1] + 10, size[0] + 10, 3), 255, dtype=np.uint8)
        cv2.putText(strip, text, (5, size[1] + 3), FONT, 0.5, INK, 1, cv2.LINE_AA)
        strip = np.asarray(cv2.rotate(strip, cv2.ROTATE_90_COUNTERCLOCKWISE), dtype=np.uint8)
        height, width = strip.shape[:2]
        y0 = max(0, (self.top + self.bottom - height) // 2)
        x0 = max(0, self.left - 62 - width)
        h = min(height, self.image.shape[0] - y0)
        self.image[y0 : y0 + h, x0 : x0 + width] = strip[:h]

    def clip_poly(self, xs: Sequence[float], ys: Sequence[float]) -> NDArray[np.int32]:
        points = [
            (self.x(x), self.y(min(max(y, self.y0), self.y1))) for x, y in zip(xs, ys, strict=True)
        ]
        return np.asarray(points, dtype=np.int32).reshape(-1, 1, 2)

    def dashed_hline(self, value: float, color: tuple[int, int, int]) -> None:
        if not (self.y0 <= value <= self.y1):
            return
        y = self.y(value)
        for start in range(self.left, self.right, 12):
            cv2.line(self.image, (start, y), (min(start + 7, self.right), y), color, 2, cv2.LINE_AA)

    def vline(self, value: float, color: tuple[int, int, int], dashed: bool = False) -> None:
        x = self.x(value)
        if not (self.left <= x <= self.right):
            return
        if not dashed:
            cv2.line(self.image, (x, self.top + 1), (x, self.bottom - 1), color, 1, cv2.LINE_AA)
            return
        for start in range(self.top, self.bottom, 10):
            cv2.line(
                self.image, (x, start), (x, min(start + 5, self.bottom)), color, 1, cv2.LINE_AA
            )

    def span(self, start: float, end: float, color: tuple[int, int, int]) -> None:
        x0, x1 = max(self.left, self.x(start)), min(self.right, self.x(end))
        if x1 < x0:
            return
        x1 = max(x1, x0 + 2)
        overlay = self.image.copy()
        cv2.rectangle(overlay, (x0, self.top + 1), (x1, self.bottom - 1), color, -1)
        cv2.addWeighted(overlay, 0.35, self.image, 0.65, 0.0, dst=self.image)


def render_timeline(report: Report, *, width: int = 1400, height: int = 860) -> Image:
    """Worst waypoint idleness and loop times over the run, with events marked."""
    image = np.full((height, width, 3), 255, dtype=np.uint8)
    t0 = report.start_s
    span_s = max(report.end_s - t0, 1e-6)
    unit_s, unit = (
        (3600.0, "h") if span_s >= 4 * 3600 else (60.0, "min") if span_s >= 600 else (1.0, "s")
    )
    times = [t - t0 for t in report.timeline.get("t_s", [])]
    worst = report.timeline.get("worst_idleness_s", [])
    planned = max((p["revisit_time_s"] for p in report.plans), default=0.0)
    left, right = 110, width - 30
    cv2.putText(
        image,
        f"Patrol timeline: {', '.join(report.robot_ids) or 'robot'}",
        (left, 30),
        FONT,
        0.75,
        INK,
        2,
        cv2.LINE_AA,
    )
    y_max = max([*worst, planned * 1.15, 1.0]) * 1.08
    top = _Panel(image, (left, 90, right, 430), (0.0, span_s), (0.0, y_max))
    loop_values = [loop.measured_s for loop in report.loops]
    loop_max = max([*loop_values, *(loop.planned_s for loop in report.loops), planned, 1.0]) * 1.15
    low = _Panel(image, (left, 540, right, height - 70), (0.0, span_s), (0.0, loop_max))
    top.axes("run time", "worst waypoint idleness [s]", unit_s, unit)
    low.axes("run time", "loop time [s]", unit_s, unit)
    for panel in (top, low):
        for gap in report.pose_gaps:
            panel.span(gap.start_s - t0, gap.start_s - t0 + gap.duration_s, (170, 170, 255))
        for stall in report.stalls:
            panel.span(stall.start_s - t0, stall.start_s - t0 + stall.duration_s, (190, 190, 190))
        for replan in report.replans:
            panel.vline(replan["stamp_s"] - t0, BLUE, dashed=True)
    _loop_bars(image, low, report, loop_max)
    for alert in report.alerts:
        x = top.x(alert.raised_s - t0)
        top.vline(alert.raised_s - t0, RED)
        cv2.drawMarker(image, (x, top.top + 8), RED, cv2.MARKER_TRIANGLE_DOWN, 12, 2, cv2.LINE_AA)
    if planned > 0:
        top.dashed_hline(planned, GREEN)
    if times:
        cv2.polylines(image, [top.clip_poly(times, worst)], False, PURPLE, 2, cv2.LINE_AA)
    for problem in report.problems:
        x = top.x(problem.stamp_s - t0)
        cv2.drawMarker(
            image, (x, top.bottom - 8), ORANGE, cv2.MARKER_TILTED_CROSS, 11, 2, cv2.LINE_AA
        )
    _timeline_legends(image, left)
    return image


def _loop_bars(image: Image, low: _Panel, report: Report, loop_max: float) -> None:
    """One bar per loop (red when over 1.1 x planned) with its planned time dashed over it;
    drawn before the lines so they stay on top."""
    t0 = report.start_s
    for loop in report.loops:
        x0, x1 = low.x(loop.start_s - t0), low.x(loop.end_s - t0)
        y = low.y(min(loop.measured_s, loop_max))
        over = loop.planned_s > 0 and loop.measured_s > 1.1 * loop.planned_s
        color = (120, 120, 235) if over else (235, 190, 140)
        cv2.rectangle(image, (x0 + 1, y), (max(x0 + 2, x1 - 1), low.bottom - 1), color, -1)
        cv2.rectangle(image, (x0 + 1, y), (max(x0 + 2, x1 - 1), low.bottom - 1), TRAJECTORY, 1)
        if loop.planned_s > 0:
            yp = low.y(min(loop.planned_s, loop_max))
            for start in range(x0, x1, 12):
                cv2.line(image, (start, yp), (min(start + 7, x1), yp), GREEN, 2, cv2.LINE_AA)
    if not report.loops:
        cv2.putText(
            image,
            "no loop completed",
            (low.left + 20, low.top + 30),
            FONT,
            0.55,
            INK,
            1,
            cv2.LINE_AA,
        )


def _timeline_legends(image: Image, left: int) -> None:
    _legend_row(
        image,
        [
            ("worst waypoint idleness", PURPLE, "line"),
            ("planned revisit time", GREEN, "dash"),
            ("alert raised", RED, "triangle"),
            ("goal failed/skipped", ORANGE, "cross"),
            ("replan", BLUE, "dash"),
            ("stall", (190, 190, 190), "box"),
            ("pose gap", (170, 170, 255), "box"),
        ],
        (left, 72),
    )
    _legend_row(
        image,
        [
            ("measured loop time", (235, 190, 140), "box"),
            ("> 1.1 x planned", (120, 120, 235), "box"),
            ("planned loop time", GREEN, "dash"),
        ],
        (left, 522),
    )


# --- all pictures --------------------------------------------------------------------------
def write_pictures(
    report: Report, data: LogData, arrays: CoverageArrays, out_dir: Path
) -> list[Path]:
    """trajectory.png, idleness.png (when the log has a map) and timeline.png in ``out_dir``."""
    written: list[Path] = []
    robot = ", ".join(report.robot_ids) or "robot"
    plan_id = report.plans[-1]["plan_id"] if report.plans else ""
    plan = data.plans.get(plan_id)
    zones = plan_zone_map(plan, data.grid)
    if data.grid is not None:
        worst = [w.worst_idleness_s for w in report.waypoints if w.plan_id == plan_id]
        lines = [
            f"{len(report.loops)} loops; coverage seen {100 * (report.coverage_total or 0):.1f} %; "
            f"planned revisit {format_duration(plan.revisit_time_s, 0) if plan else '-'}",
        ]
        image = render_trajectory(
            data.grid,
            plan,
            arrays.trajectory,
            worst,
            title=f"{robot}: driven trajectory, plan {plan_id}",
            lines=lines,
            zones=zones,
        )
        written.append(write_png(image, out_dir / "trajectory.png"))
        if (
            arrays.worst_cell_s is not None
            and arrays.floor is not None
            and arrays.never_seen is not None
        ):
            image = render_idleness(
                data.grid,
                arrays.worst_cell_s,
                arrays.floor,
                arrays.never_seen,
                plan.waypoints if plan else (),
                title=f"{robot}: longest time unseen per place",
                zones=zones,
                labels=stop_labels(plan),
            )
            written.append(write_png(image, out_dir / "idleness.png"))
    written.append(write_png(render_timeline(report), out_dir / "timeline.png"))
    return written
