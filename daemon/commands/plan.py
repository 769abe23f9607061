"""``fare-patrol plan``: plan a patrol loop from a ROS map; write plan.json (+ PNG), print metrics.

``--report DIR`` also writes ``DIR/plan.png`` (drawn by ``planner.render.render_patrol_plan``,
the renderer the demo uses for the driven trajectory, so a planned and a driven loop look the
same) and ``DIR/plan.md`` (the metrics table in Markdown).

Expected failures (``PlanningError``: bad map, bad start, nothing reachable; bad arguments)
print one line on stderr and exit 2, never a traceback. A progress bar is drawn on stderr
only when stderr is a terminal and the work has lasted more than a second.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import TextIO

from fare_patrol.planner.errors import PlanningError

__all__ = ["add_arguments", "format_metrics", "run", "write_plan_image", "write_plan_report"]

EXIT_PLANNING_ERROR = 2


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``fare-patrol plan``."""
    parser.add_argument(
        "map",
        metavar="MAP.yaml",
        nargs="?",
        default=None,
        help="ROS map_server YAML file (default: the bundled example map)",
    )
    parser.add_argument("--fov-deg", type=float, default=90.0, help="camera field of view [deg]")
    parser.add_argument("--range-m", type=float, default=5.0, help="camera range [m]")
    parser.add_argument("--robot-radius-m", type=float, default=0.15, help="robot radius [m]")
    parser.add_argument(
        "--coverage-target", type=float, default=0.95, help="fraction of the floor to see"
    )
    parser.add_argument("--strategy", choices=("lattice", "frontier"), default="lattice")
    parser.add_argument(
        "--frontier-stop",
        choices=("coverage", "paper"),
        default="coverage",
        help="when frontier stops: at --coverage-target, or by the paper's A_min / dA/A rules",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the GRASP ordering")
    parser.add_argument(
        "--start",
        nargs=3,
        type=float,
        metavar=("X", "Y", "YAW"),
        help="start pose in the map frame [m m rad] (default: the most open free cell)",
    )
    parser.add_argument(
        "--heading-step-deg", type=float, default=15.0, help="heading search resolution [deg]"
    )
    parser.add_argument(
        "--time-budget-s",
        type=float,
        default=1.0,
        help="time for the ordering's restarts and kicks after its first local optima [s]; "
        "they also stop by themselves when they stall",
    )
    parser.add_argument(
        "--refine-ruins",
        type=int,
        default=20,
        help="ruin-and-recreate steps refining the lattice selection on the loop time "
        "(0: off; fewer: faster, a longer loop)",
    )
    parser.add_argument(
        "--zones",
        type=Path,
        metavar="ZONES.yaml",
        help="zones with revisit deadlines and keepout areas (docs/zones.md)",
    )
    parser.add_argument("--out", required=True, type=Path, help="plan.json to write")
    parser.add_argument("--png", type=Path, help="also draw the plan into this PNG")
    parser.add_argument(
        "--report", type=Path, metavar="DIR", help="also write DIR/plan.png and DIR/plan.md"
    )
    parser.add_argument("--quiet", action="store_true", help="do not print the metrics table")


def _check_args(args: argparse.Namespace) -> str | None:
    checks = [
        (0.0 < args.fov_deg <= 360.0, f"--fov-deg must be in (0, 360], got {args.fov_deg}"),
        (args.range_m > 0.0 and math.isfinite(args.range_m), "--range-m must be positive"),
        (
            args.robot_radius_m >= 0.0 and math.isfinite(args.robot_radius_m),
            "--robot-radius-m must be >= 0",
        ),
        (
            0.0 < args.coverage_target <= 1.0,
            f"--coverage-target must be in (0, 1], got {args.coverage_target}",
        ),
        (args.heading_step_deg > 0.0, "--heading-step-deg must be positive"),
        (args.time_budget_s >= 0.0, "--time-budget-s must be >= 0"),
        (args.refine_ruins >= 0, f"--refine-ruins must be >= 0, got {args.refine_ruins}"),
    ]
    if args.start is not None and not all(math.isfinite(v) for v in args.start):
        return "--start values must be finite numbers"
    for ok, message in checks:
        if not ok:
            return message
    return None


class ProgressBar:
    """A one-line text progress bar on a terminal stream, shown after ``delay_s`` of work."""

    STAGES = ("free_space", "selection", "ordering", "paths", "metrics")
    WEIGHTS = (0.05, 0.55, 0.25, 0.1, 0.05)

    def __init__(self, stream: TextIO, *, delay_s: float = 1.0, width: int = 30) -> None:
        self.stream = stream
        self.enabled = bool(getattr(stream, "isatty", lambda: False)())
        self.delay_s = delay_s
        self.width = width
        self.started = time.monotonic()
        self.shown = False
        self.last_draw = 0.0

    def __call__(self, stage: str, fraction: float) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self.started < self.delay_s or now - self.last_draw < 0.1:
            return
        self.last_draw = now
        index = self.STAGES.index(stage) if stage in self.STAGES else 0
        done = sum(self.WEIGHTS[:index]) + self.WEIGHTS[index] * min(1.0, max(0.0, fraction))
        filled = round(done * self.width)
        bar = "#" * filled + "-" * (self.width - filled)
        self.stream.write(f"\rplanning [{bar}] {100 * done:5.1f}% {stage:<10}")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown:
            self.stream.write("\r" + " " * (self.width + 32) + "\r")
            self.stream.flush()


def _metric_rows(plan: object) -> list[tuple[str, str]]:
    from fare_patrol.planner.types import PatrolPlan

    assert isinstance(plan, PatrolPlan)
    m = plan.metrics
    return [
        ("waypoints", f"{m.waypoint_count}"),
        ("coverage", f"{100 * m.coverage:.2f} % ({m.seen_cells} / {m.floor_cells} cells)"),
        ("loop length", f"{m.length_m:.2f} m"),
        ("rotation", f"{m.rotation_rad:.2f} rad"),
        ("revisit time", f"{m.revisit_time_s:.1f} s"),
        ("max place revisit", f"{m.max_cell_revisit_s:.1f} s"),
        ("mean place revisit", f"{m.mean_cell_revisit_s:.1f} s"),
        ("driven length", f"{m.driven_length_m:.2f} m (smoothed path)"),
        ("path turning", f"{m.path_turning_rad:.2f} rad (smoothed path)"),
        ("compute time", f"{m.compute_time_s:.2f} s"),
        *(
            (
                f"zone {z.name}",
                f"worst {z.worst_revisit_s:.1f} s, mean {z.mean_revisit_s:.1f} s, "
                f"{100 * z.coverage:.1f} % seen"
                + (
                    ""
                    if z.lateness is None
                    else f", deadline {z.revisit_deadline_s:g} s (lateness {z.lateness:.2f})"
                ),
            )
            for z in m.zones
        ),
    ]


def format_metrics(plan: object) -> str:
    """The metrics table printed by the command."""
    rows = _metric_rows(plan)
    width = max(len(name) for name, _ in rows)
    return "\n".join(f"{name:<{width}}  {value}" for name, value in rows)


def write_plan_image(plan: object, path: Path) -> None:
    """Draw ``plan`` (map, seen area, waypoints with FoV wedges, loop) into a PNG.

    The single hook for pictures of a plan; a report renderer can replace it.
    """
    from fare_patrol.planner import render
    from fare_patrol.planner.figures import write_png
    from fare_patrol.planner.types import PatrolPlan

    assert isinstance(plan, PatrolPlan)
    write_png(render.render_patrol_plan(plan), path)


def write_plan_report(plan: object, directory: Path, map_path: Path | None = None) -> list[Path]:
    """``directory/plan.png`` (as ``write_plan_image``) and ``directory/plan.md`` (map, start
    pose and the metrics table in Markdown); returns both paths."""
    from fare_patrol.planner.types import PatrolPlan

    assert isinstance(plan, PatrolPlan)
    directory.mkdir(parents=True, exist_ok=True)
    png = directory / "plan.png"
    write_plan_image(plan, png)
    s = plan.start
    lines = [
        "# Patrol plan",
        "",
        f"Map: `{map_path if map_path is not None else plan.grid.source}` "
        f"(sha256 `{plan.grid.sha256[:12]}`)",
        "",
        f"Start pose: x = {s.x_m:.3f} m, y = {s.y_m:.3f} m, yaw = {s.yaw_rad:.3f} rad",
        "",
        "![plan](plan.png)",
        "",
        "| metric | value |",
        "|---|---|",
        *(f"| {name} | {value} |" for name, value in _metric_rows(plan)),
        "",
    ]
    markdown = directory / "plan.md"
    markdown.write_text("\n".join(lines), encoding="utf-8")
    return [png, markdown]


def run(args: argparse.Namespace) -> int:
    """Plan, write the outputs, print the table; 0 on success, 2 on a planning error."""
    problem = _check_args(args)
    if problem is not None:
        print(f"fare-patrol plan: {problem}", file=sys.stderr)
        return EXIT_PLANNING_ERROR
    bar = ProgressBar(sys.stderr)
    try:
        from fare_patrol.planner.grid import Pose
        from fare_patrol.planner.map_io import load_map
        from fare_patrol.planner.pipeline import plan_patrol
        from fare_patrol.planner.plan_io import write_plan
        from fare_patrol.planner.types import PlanOptions, RobotModel, SensorModel

        if args.map is None:
            from fare_patrol.daemon.resources import bundled_map

            args.map = str(bundled_map())
        grid = load_map(args.map)
        options = PlanOptions(
            sensor=SensorModel.from_degrees(args.fov_deg, args.range_m),
            robot=RobotModel(radius_m=args.robot_radius_m),
            strategy=args.strategy,
            frontier_stop=args.frontier_stop,
            coverage_target=args.coverage_target,
            seed=args.seed,
            start=None if args.start is None else Pose(*args.start),
            heading_step_deg=args.heading_step_deg,
            time_budget_s=args.time_budget_s,
            refine_ruins=args.refine_ruins,
        )
        zones = None
        if args.zones is not None:
            from fare_patrol.planner.zones_file import load_zones

            zones = load_zones(args.zones, grid)
        plan = plan_patrol(grid, options, progress=bar, zones=zones)
        bar.close()
        write_plan(plan, args.out, map_path=Path(args.map).resolve())
        if args.png is not None:
            write_plan_image(plan, args.png)
        if args.report is not None:
            write_plan_report(plan, args.report, Path(args.map).resolve())
    except PlanningError as exc:
        bar.close()
        print(f"fare-patrol plan: {exc}", file=sys.stderr)
        return EXIT_PLANNING_ERROR
    except OSError as exc:
        bar.close()
        print(f"fare-patrol plan: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_PLANNING_ERROR
    for warning in plan.warnings:  # even with --quiet: the plan may mislead
        print(f"fare-patrol plan: warning: {warning.message}", file=sys.stderr)
    if not args.quiet:
        if args.start is None:
            s = plan.start
            print(
                f"start pose (default)  x={s.x_m:.3f} m  y={s.y_m:.3f} m  yaw={s.yaw_rad:.3f} rad"
            )
        print(format_metrics(plan))
        written = [args.out, *(p for p in (args.png,) if p is not None)]
        if args.report is not None:
            written += [args.report / "plan.png", args.report / "plan.md"]
        print("wrote " + ", ".join(str(p) for p in written))
    return 0
