"""Benchmark of zoned planning on the bundled yard; writes benchmarks/results/zones.md.

Map ``configs/maps/recycling_yard.yaml`` with ``configs/maps/recycling_yard_zones.yaml``:
a hot zone (the battery bays, deadline 300 s), a normal zone (the office, no deadline) and a
keepout lane across the east route. Default options (90 deg / 5 m camera, 0.3 m/s).

* plan time: ``plan_patrol`` in-process, plain and zoned alternately, ``--runs`` each, the
  median of each and their ratio (target: zoned < 2x plain);
* per zone, for the plain loop and the zoned plan: the planner's worst and mean revisit,
  the independent judge's worst from the waypoint sequence (``benchmarks/judge_zones.py``:
  own rasterisation, legs, headings, visibility), and the worst and mean *measured* from
  poses driven in the simulator (two loops after a warm-up loop, judged by the judge's
  visibility rule over the cells the plan's waypoints see);
* keepout: the judge's leg and path checks, and the driven robot's least distance to a
  keepout cell;
* a picture of the zoned plan: ``benchmarks/results/zones_yard.png``.

Usage: ``python benchmarks/bench_zones.py [--runs 3] [--loops 2]``
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks import judge_zones  # noqa: E402
from benchmarks._common import RESULTS_DIR, load_average, machine, write_section  # noqa: E402
from fare_patrol.planner import zoned as zoned_module  # noqa: E402
from fare_patrol.planner.map_io import load_map  # noqa: E402
from fare_patrol.planner.pipeline import plan_patrol  # noqa: E402
from fare_patrol.planner.plan_io import write_plan  # noqa: E402
from fare_patrol.planner.render import render_patrol_plan, write_png  # noqa: E402
from fare_patrol.planner.types import PatrolPlan, PlanOptions  # noqa: E402
from fare_patrol.planner.zones_file import load_zones  # noqa: E402

MAP = ROOT / "configs" / "maps" / "recycling_yard.yaml"
ZONES = ROOT / "configs" / "maps" / "recycling_yard_zones.yaml"
PICTURE = RESULTS_DIR / "zones_yard.png"


def _time_plans(
    runs: int,
) -> tuple[list[float], list[float], list[float], PatrolPlan, PatrolPlan]:
    """Wall times of the plain and the zoned plan (alternating) and of the zoned plan's own
    last stage (``zoned.plan_with_zones``, timed around the module function)."""
    grid = load_map(MAP)
    options = PlanOptions()
    plain_s: list[float] = []
    zoned_s: list[float] = []
    stage_s: list[float] = []
    original = zoned_module.plan_with_zones

    def timed(*args: Any, **kwargs: Any) -> PatrolPlan:
        started = time.perf_counter()
        try:
            return original(*args, **kwargs)
        finally:
            stage_s.append(time.perf_counter() - started)

    zoned_module.plan_with_zones = timed  # type: ignore[assignment]
    plain = zoned = None
    try:
        for _ in range(runs):
            started = time.perf_counter()
            plain = plan_patrol(grid, options)
            plain_s.append(time.perf_counter() - started)
            started = time.perf_counter()
            zones = load_zones(ZONES, grid)  # reading the zones is part of the zoned plan
            zoned = plan_patrol(grid, options, zones=zones)
            zoned_s.append(time.perf_counter() - started)
    finally:
        zoned_module.plan_with_zones = original  # type: ignore[assignment]
    assert plain is not None and zoned is not None
    return plain_s, zoned_s, stage_s, plain, zoned


def _row(name: str, plan: PatrolPlan, judged: dict[str, Any], driven: dict[str, Any]) -> list[str]:
    rows = []
    figures = {z.name: z for z in plan.metrics.zones}
    for zone in ("battery_bays", "office"):
        mine = figures.get(zone)
        judge = judged["zones"][zone]
        drove = driven[zone]
        deadline = judge["deadline_s"]
        planned = f"{mine.worst_revisit_s:.0f} / {mine.mean_revisit_s:.0f}" if mine else "-"
        met = "-" if deadline is None else "yes" if drove["worst_revisit_s"] <= deadline else "no"
        rows.append(
            f"| {name} | {zone} | {'-' if deadline is None else f'{deadline:g}'} | "
            f"{judge['seen_cells'] / max(1, judge['floor_cells']):.1%} | {planned} | "
            f"{judge['worst_revisit_s']:.0f} | "
            f"{drove['worst_revisit_s']:.0f} / {drove['p99_revisit_s']:.0f} / "
            f"{drove['mean_revisit_s']:.0f} ({drove['cells_missing_a_loop']}) | "
            f"{met} |"
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--loops", type=int, default=2, help="measured loops after the warm-up")
    args = parser.parse_args(argv)
    load_before = load_average()
    plain_s, zoned_s, stage_s, plain, zoned = _time_plans(args.runs)
    write_png(render_patrol_plan(zoned), PICTURE)
    results: dict[str, tuple[PatrolPlan, dict[str, Any], dict[str, Any], Any]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        # the plain loop knows no keepout: judge and drive it as today, lane included
        without_keepout = Path(tmp) / "zones_only.yaml"
        document = yaml.safe_load(ZONES.read_text())
        document.pop("keepout", None)
        without_keepout.write_text(yaml.safe_dump(document))
        for name, plan, zones in (("plain", plain, without_keepout), ("zoned", zoned, ZONES)):
            path = write_plan(plan, Path(tmp) / f"{name}.json", MAP)
            judged = judge_zones.judge_zoned(path, zones, MAP)
            started = time.perf_counter()
            drive = judge_zones.drive(path, zones, loops=args.loops + 1, map_path=MAP)
            driven = judge_zones.driven_revisit(drive, path, zones, MAP)
            driven["wall_s"] = time.perf_counter() - started
            results[name] = (plan, judged, driven, drive)
    plain_median, zoned_median = statistics.median(plain_s), statistics.median(zoned_s)
    stage_median = statistics.median(stage_s)
    zoned_plan, zoned_judged, zoned_driven, zoned_drive = results["zoned"]
    notes = [n for n in zoned_plan.notes if n.startswith(("priority", "zones:"))]
    lines = [
        "## Zones (bundled yard: hot zone 300 s, normal zone, keepout lane)",
        "",
        f"Machine: {machine()}; load {load_before} before, {load_average()} after.",
        f"Map `configs/maps/recycling_yard.yaml`, zones `configs/maps/recycling_yard_zones.yaml`;"
        f" default options (90 deg / 5 m, 0.3 m/s, 0.52 rad/s, seed 0); "
        f"`python benchmarks/bench_zones.py --runs {args.runs} --loops {args.loops}`.",
        "",
        "| plan | plan time median [s] (runs) | waypoints (stops) | loop period [s] | coverage |",
        "|---|---|---|---|---|",
        f"| plain | {plain_median:.2f} ({', '.join(f'{t:.2f}' for t in plain_s)}) | "
        f"{plain.metrics.waypoint_count} | {plain.metrics.revisit_time_s:.0f} | "
        f"{plain.metrics.coverage:.1%} |",
        f"| zoned | {zoned_median:.2f} ({', '.join(f'{t:.2f}' for t in zoned_s)}) | "
        f"{zoned.metrics.waypoint_count} ({zoned.zones.stop_count if zoned.zones else '-'}) | "
        f"{zoned.metrics.revisit_time_s:.0f} | {zoned.metrics.coverage:.1%} |",
        "",
        f"Plan time zoned / plain: **{zoned_median / plain_median:.2f}x** of the medians, "
        f"{min(zoned_s) / min(plain_s):.2f}x of the fastest runs (target < 2x; same run, "
        "alternating). The machine is shared and its load moves single runs by 2x, so the "
        "zoned plan's own last stage is also timed inside it: `zoned.plan_with_zones` "
        f"(per-zone sightings, the scheduler's geodesic estimate, the schedule, the exact "
        f"legs and metrics of the new sequence) took a median {stage_median:.2f} s "
        f"({', '.join(f'{t:.2f}' for t in stage_s)}), "
        f"**{stage_median / plain_median:.2f}x** of the plain plan on top of it; the rest "
        "of the zoned plan is the plain pipeline on the keepout-aware free space.",
        "",
        "Per zone: worst / mean per-place revisit [s]. *planner*: the plan's own figures; "
        "*judge*: recomputed from the waypoint sequence by `benchmarks/judge_zones.py`; "
        f"*driven*: measured from poses driven in the simulator ({args.loops} loops after a "
        "warm-up loop, sampled every 0.5 s and at each goal), by the judge's visibility rule "
        "over the cells the waypoints see. *Cells missing a loop*: cells the waypoints see only "
        "by the rule's exact ties (a centre exactly on the FoV edge, e.g. the diagonal from a "
        "stop looking along an axis, or exactly at the range) that the driven pose, a few mrad "
        "off the planned yaw, did not see for a whole loop; they set the driven worst of a "
        "zone without a deadline, the p99 shows the rest.",
        "",
        "| plan | zone | deadline [s] | seen | planner worst / mean | judge worst | "
        "driven worst / p99 / mean (cells missing a loop) | deadline met (driven) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name in ("plain", "zoned"):
        plan, judged, driven, _ = results[name]
        lines += _row(name, plan, judged, driven)
    driven_loops = ", ".join(f"{t:.0f}" for t in zoned_driven["loops_s"])
    lines += [
        "",
        f"Keepout: judge problems {len(zoned_judged['problems'])} (every waypoint on a "
        "drivable cell, every judge leg and the plan's smoothed path sampled every quarter "
        f"cell off the inflated lane); the driven robot's least distance to a lane cell "
        f"{zoned_drive.min_keepout_distance_m:.2f} m (robot radius 0.15 m); simulator goal "
        f"failures {len(zoned_drive.failures)}. Driven zoned loops: {driven_loops} s "
        f"(planned {zoned.metrics.revisit_time_s:.0f} s).",
        "",
        "Scheduler notes: " + "; ".join(notes),
        "",
        "Why the period grows: the bays need all four of their stops every 300 s (each sees "
        "cells no other stop sees), and the yard is 40 m wide at 0.3 m/s, so the cycle becomes "
        "the bays' block followed by a petal of the rest of the yard, again and again; the "
        "zones without a deadline wait for the whole, longer cycle. The bays' back corners "
        "behind the material piles are seen by no plain-loop stop (the 'seen' column); a "
        "`coverage_target` on the zone adds stops inside the bays, at the price of a longer "
        "block (docs/zones.md).",
        "",
        f"![zoned plan](results/{PICTURE.name})",
    ]
    write_section("zones", lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
