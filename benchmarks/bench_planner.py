"""Benchmark of ``fare-patrol plan`` on the issue's cases; writes benchmarks/results/planner.md.

Each case runs the real command as a subprocess (import time included), the median wall
time of several runs (``--runs``, fewer for slow cases), the peak RSS of the child
(``resource.getrusage(RUSAGE_CHILDREN)`` is cumulative, so every run is measured from its
own ``/usr/bin/time``-free wrapper: ``ru_maxrss`` of a fresh child via ``os.wait4``). The
figures are re-judged by ``benchmarks/judge.py`` (independent implementation of the rules).

Usage: ``python benchmarks/bench_planner.py [--runs 3] [--only house_90,...] [--skip-large]
[--baseline OTHER/.venv/bin/fare-patrol --baseline-label "the code before"]``; with a
baseline every run alternates between the two commands (before/after under the same load).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
MAPS = ROOT.parent / "shared" / "maps"
sys.path.insert(0, str(ROOT))

from benchmarks._common import load_average, machine, write_section  # noqa: E402


@dataclass(frozen=True)
class Case:
    name: str
    map_name: str  # a ../shared/maps name, or "site100" for the generated site
    fov_deg: float
    range_m: float
    strategy: str = "lattice"
    wall_target_s: float | None = None
    coverage_target: float | None = None  # required coverage (fraction)
    revisit_target_s: float | None = None
    memory_target_mb: float | None = None
    slow: bool = False


CASES = [
    Case("house_90", "house", 90, 5, wall_target_s=0.5, coverage_target=0.95, revisit_target_s=200),
    Case("house_120", "house", 120, 5, wall_target_s=2, coverage_target=0.96, revisit_target_s=280),
    Case(
        "warehouse_90",
        "warehouse",
        90,
        5,
        wall_target_s=3,
        coverage_target=0.95,
        revisit_target_s=270,
    ),
    Case("warehouse_120", "warehouse", 120, 5),
    Case(
        "house_58_1.3",
        "house",
        58.4,
        1.3,
        wall_target_s=5,
        coverage_target=0.92,
        revisit_target_s=850,
    ),
    Case(
        "warehouse_large_90",
        "warehouse_large",
        90,
        5,
        wall_target_s=20,
        coverage_target=0.95,
        memory_target_mb=2048,
        slow=True,
    ),
    Case(
        "site100_90",
        "site100",
        90,
        5,
        wall_target_s=60,
        memory_target_mb=4096,
        slow=True,
    ),
    Case("house_90_frontier", "house", 90, 5, strategy="frontier", coverage_target=0.95),
    Case("warehouse_90_frontier", "warehouse", 90, 5, strategy="frontier", coverage_target=0.95),
]


def site_map(workdir: Path) -> Path:
    from fare_patrol.planner.map_io import save_map
    from fare_patrol.planner.sitegen import generate_site

    target = workdir / "site100" / "map.yaml"
    if not target.exists():
        grid = generate_site(seed=7, width_m=100.0, height_m=100.0, resolution_m=0.05)
        save_map(grid, target)
    return target


@dataclass(frozen=True)
class Run:
    """One child process: wall time [s], CPU time (user + system) [s], peak RSS [MB]."""

    wall_s: float
    cpu_s: float
    peak_mb: float
    code: int
    stderr: str


def run_once(cmd: list[str]) -> Run:
    """Run ``cmd`` as a child process and measure it (CPU time is steadier under load)."""
    started = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - started
    stderr = proc.stderr.read().decode() if proc.stderr else ""
    if proc.stdout:
        proc.stdout.read()
    cpu = usage.ru_utime + usage.ru_stime
    return Run(wall, cpu, usage.ru_maxrss / 1024.0, os.waitstatus_to_exitcode(status), stderr)


def _plan_command(binary: Path, case: Case, map_path: Path, out: Path, seed: int) -> list[str]:
    cmd = [
        str(binary),
        "plan",
        str(map_path),
        "--fov-deg",
        str(case.fov_deg),
        "--range-m",
        str(case.range_m),
        "--strategy",
        case.strategy,
        "--seed",
        str(seed),
        "--out",
        str(out),
        "--quiet",
    ]
    if case.coverage_target is not None:
        cmd += ["--coverage-target", str(case.coverage_target)]
    return cmd


def bench_case(
    case: Case, runs: int, workdir: Path, seed: int, baseline: Path | None = None
) -> dict[str, Any]:
    """One case: the command ``runs`` times (1 for slow cases), judged.

    With ``baseline`` (another checkout's ``fare-patrol``) each run of this checkout is
    followed by one of the baseline, so both see the same machine load; the row then
    carries the baseline's figures under ``"before"``.
    """
    from benchmarks.judge import judge

    map_path = (
        site_map(workdir) if case.map_name == "site100" else MAPS / case.map_name / "map.yaml"
    )
    if not map_path.exists():
        return {"case": case.name, "skipped": f"{map_path} not present"}
    out = workdir / f"{case.name}.json"
    cmd = _plan_command(ROOT / ".venv" / "bin" / "fare-patrol", case, map_path, out, seed)
    before_out = workdir / f"{case.name}.before.json"
    before_cmd = (
        None if baseline is None else _plan_command(baseline, case, map_path, before_out, seed)
    )
    after: list[Run] = []
    before_runs: list[Run] = []
    n_runs = 1 if case.slow else runs
    for _ in range(n_runs):
        run = run_once(cmd)
        if run.code != 0:
            return {"case": case.name, "failed": run.stderr.strip().splitlines()[-1:]}
        after.append(run)
        if before_cmd is not None:
            run = run_once(before_cmd)
            if run.code != 0:
                failed = run.stderr.strip().splitlines()[-1:]
                return {"case": case.name, "failed": ["baseline: ", *failed]}
            before_runs.append(run)
    plan = json.loads(out.read_text())
    metrics = plan["metrics"]
    bound = None
    for note in plan.get("notes", []):
        found = re.search(r"no order below ([0-9.]+) s", note)
        if found:
            bound = float(found.group(1))
    judged = judge(out, map_path) if not case.slow else None
    before = None
    if before_cmd is not None:
        old = json.loads(before_out.read_text())["metrics"]
        before = {
            "wall_s": statistics.median(r.wall_s for r in before_runs),
            "walls_s": [r.wall_s for r in before_runs],
            "cpu_s": statistics.median(r.cpu_s for r in before_runs),
            "peak_mb": max(r.peak_mb for r in before_runs),
            "waypoints": old["waypoint_count"],
            "revisit_s": old["revisit_time_s"],
            "judge": judge(before_out, map_path) if not case.slow else None,
        }
    return {
        "case": case.name,
        "map": case.map_name,
        "fov_deg": case.fov_deg,
        "range_m": case.range_m,
        "strategy": case.strategy,
        "seed": seed,
        "runs": n_runs,
        "wall_s": statistics.median(r.wall_s for r in after),
        "walls_s": [r.wall_s for r in after],
        "cpu_s": statistics.median(r.cpu_s for r in after),
        "peak_mb": max(r.peak_mb for r in after),
        "waypoints": metrics["waypoint_count"],
        "coverage": metrics["coverage"],
        "length_m": metrics["length_m"],
        "rotation_rad": metrics["rotation_rad"],
        "revisit_s": metrics["revisit_time_s"],
        "max_place_revisit_s": metrics["max_cell_revisit_s"],
        "order_bound_s": bound,
        "notes": plan.get("notes", []),
        "judge": judged,
        "before": before,
        "targets": case,
    }


def verdict(row: dict[str, Any]) -> str:
    case: Case = row["targets"]
    misses = []
    if case.wall_target_s is not None and row["wall_s"] > case.wall_target_s:
        misses.append(
            f"wall {row['wall_s']:.2f} s > {case.wall_target_s} s "
            f"(+{row['wall_s'] - case.wall_target_s:.2f} s)"
        )
    if case.coverage_target is not None and row["coverage"] < case.coverage_target:
        misses.append(
            f"coverage {100 * row['coverage']:.2f} % < {100 * case.coverage_target:.0f} %"
        )
    revisit = row["judge"]["revisit_time_s"] if row.get("judge") else row["revisit_s"]
    if case.revisit_target_s is not None and revisit > case.revisit_target_s:
        misses.append(
            f"revisit {revisit:.1f} s > {case.revisit_target_s} s "
            f"(+{revisit - case.revisit_target_s:.1f} s)"
        )
    if case.memory_target_mb is not None and row["peak_mb"] > case.memory_target_mb:
        misses.append(f"memory {row['peak_mb']:.0f} MB > {case.memory_target_mb} MB")
    return "; ".join(misses) if misses else "all targets met"


#: Hand-written reading of the last run (kept in the script so the file is reproducible).
ANALYSIS = """
Where the targets stand (run of 2026-12-17; the 5 m cases, house 1.3 m and frontier in one
run at load 0.6-2.0, warehouse_large and the 100 m site in an earlier one at 1.4-3.9;
before / after interleaved in each, table above):

- house 90 deg / 5 m: judged revisit 220.9 -> 197.0 s (target <= 200 s: met, 3 s to spare),
  95.41 % (target 95 %), 26 stops (27). Fewer stops was not the lever: a min-count cover
  by swaps reached 17 stops but a 253 s loop; what pays is where the stops stand. The
  greedy's loop is now refined by ruin and recreate on the estimated loop time
  (docs/selection.md, *Refinement*: 20 times, 5 consecutive stops are taken out and the
  coverage refilled by cost-benefit insertion with the turns at both ends of the insertion
  edge priced; redundant stops dropped, stops turned to their least-turning heading that
  keeps the target; kept when the estimate is shorter). The loop becomes a ring through the
  corridor with short excursions: 40.9 m and 31.1 rad (was 44.8 m, 35.8 rad). The greedy
  alone (--refine-ruins 0) gives 219.4 s; 30 / 60 ruins give 187-197 / 190-191 s over the
  targets 95.0-95.2 %, 20 ruins 191-197 s.
- warehouse 90 deg / 5 m: 316.7 -> 242.7 s (target <= 270 s: met), 95.48 %, 32 stops (30);
  over the targets 95.0-95.2 % 238-262 s.
- whole `fare-patrol plan` on house 90: 1.41 -> 1.66 s wall, CPU 1.67 -> 1.92 s (target
  0.5 s: missed by 1.16 s). Where the time goes now (in-process, load ~2): Python and
  imports 0.35-0.4 s (numpy 0.07-0.1, scipy.sparse 0.11-0.2 -- about 0.1 s of it is
  scipy's array-API shim, which touches numpy.f2py, numpy.testing and numpy.ma --,
  scipy.sparse.csgraph 0.09 -- scipy.linalg, pulled in by csgraph's laplacian --, cv2 +
  yaml 0.03, our modules 0.08-0.1); map and free space 0.02 s; selection 0.3 s (fine
  footprints 0.07-0.1, greedy 0.15, exact views); the refinement 0.6 s (per ruin ~25 ms:
  a third the exact views of new candidate positions, the rest rescoring, insertion costs
  and bookkeeping); ordering 0.07 s (geodesics included); legs, yaws and metrics 0.09 s.
  Cut this round: the GRASP restarts after a selection loop (0.25 s; they never found a
  better loop on these cases), scipy.spatial (0.06 s of import: the lattice pairs are
  bucketed in numpy), visible_disk 40 % faster (occupied cells inside occupied regions are
  never a first blocker) -- so without the refinement the command takes about 1.07 s at
  219.4 s judged. The refinement buys 24 s of revisit for about 0.6 s. What 0.5 s would
  take: own graph searches instead of scipy.sparse.csgraph for the lattice graph, the
  geodesics and the legs (-0.2 s of imports), and a refinement about three times cheaper
  (exact views for a sector only, insertion costs updated instead of recomputed); not
  done this round.
- house 120 deg: 222.0 -> 211.3 s; warehouse 120 deg: 266.3 -> 230.0 s; both faster
  loops, 0.2-0.5 s more wall (the refinement).
- house 58.4 deg / 1.3 m: 829.5 s, unchanged to the digit (lanes: no refinement, and the
  lattice graph keeps straight-line weights there), wall 4.51 -> 4.23 s (target 5 s).
- warehouse_large (2 cm): 299.1 -> 247.9 s (planner's figure), 2.6 -> 4.4 s wall
  (target 20 s), peak 297 -> 452 MB (target 2 GB; the exact views the refinement keeps
  for its candidates are 25 times larger at 2 cm). 100 m site: 9345.3 -> 9343.2 s (the
  8-connected lattice graph; no refinement above 120 stops), 22.5 -> 20.0 s wall (target
  60 s), peak 1.34 -> 1.18 GB (target 4 GB).
- frontier (the paper's Steps 1-3) now honours --coverage-target (PlanOptions.frontier_stop
  = "coverage", the default): house 95.14 % (was 94.77 %, stopped on dA/A < eps), 21 stops,
  333.4 s; warehouse 95.42 %, 25 stops, 369.3 s. The paper's rule stays available
  (--frontier-stop paper: the previous 94.8 % / 319.6 s on the house).
"""


def write_markdown(
    rows: list[dict[str, Any]], runs: int, load: tuple[str, str], baseline_label: str = ""
) -> str:
    lines = [
        "## Planner (`fare-patrol plan`)",
        "",
        f"Machine: {machine()}; load average (1/5/15 min) {load[0]} before the run and "
        f"{load[1]} after it (2 cores shared with other jobs: compare wall times within one "
        f"run). Whole command as a subprocess (imports included), median of {runs} runs (1 "
        "for the large maps), seed 0, robot radius 0.15 m, 0.3 m/s, 0.52 rad/s, the case's "
        "coverage target (house 120 deg: 0.96, house 58.4 deg: 0.92, else 0.95), default "
        "heading step 15 deg and ordering budget 1 s. `judge` columns: benchmarks/judge.py, "
        "an independent re-implementation of the evaluation rules (own visibility, own "
        "Dijkstra). `order bound`: no visiting order of the selected waypoints can beat it "
        "(assignment relaxation of the ordering cost, on the same coarse geodesics as the "
        "ordering; `order s` is the ordering's own estimate of its loop there). `CPU s`: user + "
        "system time of the command (steadier than the wall time when other jobs share the "
        "cores).",
        "",
        "| case | strategy | waypoints | coverage % | length m | rotation rad | revisit s "
        "| judge cov % | judge revisit s | order s / bound s | max place revisit s | wall s "
        "| CPU s | peak MB | verdict |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        if "skipped" in row or "failed" in row:
            lines.append(
                f"| {row['case']} |" + " |" * 13 + f" {row.get('skipped') or row.get('failed')} |"
            )
            continue
        j = row.get("judge")
        j_cov = f"{100 * j['coverage']:.2f}" if j else "-"
        j_rev = f"{j['revisit_time_s']:.1f}" if j else "-"
        estimate = None
        for note in row.get("notes", []):
            found = re.search(r"; ([0-9.]+) s on the geodesic estimate", note)
            if found:
                estimate = float(found.group(1))
        bound = "-"
        if estimate is not None:
            known = row.get("order_bound_s")
            bound = f"{estimate:.0f} / " + (f"{known:.0f}" if known is not None else "-")
        lines.append(
            f"| {row['case']} | {row['strategy']} | {row['waypoints']} "
            f"| {100 * row['coverage']:.2f} "
            f"| {row['length_m']:.1f} | {row['rotation_rad']:.1f} | {row['revisit_s']:.1f} "
            f"| {j_cov} | {j_rev} | {bound} | {row['max_place_revisit_s']:.1f} "
            f"| {row['wall_s']:.2f} | {row['cpu_s']:.2f} | {row['peak_mb']:.0f} | {verdict(row)} |"
        )
    compared = [row for row in rows if row.get("before")]
    if compared:
        lines += [
            "",
            "Before / after, interleaved in this run (each run of this checkout followed by "
            f"one of `{baseline_label}`, so both saw the same load; medians):",
            "",
            "| case | waypoints before / after | revisit s (judge) before / after "
            "| wall s before / after | CPU s before / after | peak MB before / after |",
            "|---|---|---|---|---|---|",
        ]
        for row in compared:
            old = row["before"]
            j_old = old["judge"]["revisit_time_s"] if old["judge"] else old["revisit_s"]
            j_new = row["judge"]["revisit_time_s"] if row["judge"] else row["revisit_s"]
            lines.append(
                f"| {row['case']} | {old['waypoints']} / {row['waypoints']} "
                f"| {j_old:.1f} / {j_new:.1f} | {old['wall_s']:.2f} / {row['wall_s']:.2f} "
                f"| {old['cpu_s']:.2f} / {row['cpu_s']:.2f} "
                f"| {old['peak_mb']:.0f} / {row['peak_mb']:.0f} |"
            )
    lines += [
        "",
        "Reference (published implementation, run here on house 90 deg / 5 m): 508 s wall, "
        "25 waypoints, 95.4 % coverage, revisit 400 s (120 deg: 96.2 %, 412 s).",
        "",
        "Rotation differs slightly between the planner and the judge because 8-connected "
        "shortest paths are not unique: the heading 0.5 m along the path depends on which of "
        "the equally short paths a Dijkstra returns (length and coverage agree exactly).",
        "",
    ]
    if ANALYSIS:
        lines += [ANALYSIS.strip(), ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--only", default="", help="comma-separated case names")
    parser.add_argument("--skip-large", action="store_true")
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument(
        "--baseline",
        type=Path,
        help="another checkout's fare-patrol to run interleaved with this one (before/after)",
    )
    parser.add_argument("--baseline-label", default="", help="what the baseline is")
    parser.add_argument(
        "--rows",
        type=Path,
        help="do not run: re-write the section from the JSON rows a previous run printed "
        "(to update the hand-written reading without re-measuring)",
    )
    parser.add_argument("--load", default="", help="with --rows: 'before; after' load averages")
    args = parser.parse_args(argv)
    if args.rows is not None:
        return _rewrite(args)
    only = {s for s in args.only.split(",") if s}
    rows = []
    load_before = load_average()
    with tempfile.TemporaryDirectory(prefix="bench_planner_") as tmp:
        for case in CASES:
            if only and case.name not in only:
                continue
            if args.skip_large and case.slow:
                continue
            row = bench_case(case, args.runs, Path(tmp), args.seed, args.baseline)
            rows.append(row)
            printable = {k: v for k, v in row.items() if k != "targets"}
            print(json.dumps(printable, default=str), flush=True)
    label = args.baseline_label or (str(args.baseline) if args.baseline else "")
    text = write_markdown(rows, args.runs, (load_before, load_average()), label)
    print(text)
    if not args.no_write:
        write_section("planner", [text], echo=False)
    return 0


def _rewrite(args: argparse.Namespace) -> int:
    """The section from a previous run's printed rows (``--rows``), with today's ANALYSIS."""
    by_name = {case.name: case for case in CASES}
    rows = []
    for line in args.rows.read_text().splitlines():
        if line.startswith("{"):
            row = json.loads(line)
            row["targets"] = by_name[row["case"]]
            rows.append(row)
    before, _, after = args.load.partition(";")
    label = args.baseline_label or (str(args.baseline) if args.baseline else "")
    runs = max((int(row.get("runs", 1)) for row in rows), default=1)
    text = write_markdown(rows, runs, (before.strip(), after.strip()), label)
    print(text)
    if not args.no_write:
        write_section("planner", [text], echo=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
