"""Benchmark: ``fare-patrol report`` time and peak RSS on a long sim-time log; MCAP size per hour.

The log is generated with the real ``daemon.recorder.Recorder`` at the daemon's message rates
(not by a real run): bridge poses at 20 Hz (each also recorded as ``/robot/pose`` + ``/tf``),
the bridge clock at 10 Hz, patrol status at 2 Hz, revisit reports at 1 Hz, goals, goal statuses
and events per waypoint, a loop event per loop. The patrol is a 4-waypoint rectangle in a
20 m x 16 m room (0.05 m cells), driven at 0.3 m/s. Log time follows sim time (injected
wall clock), so rotation happens every hour of patrol as on a robot.

Targets (issue 5): the report of a 24 h log in < 30 s and < 1 GB on this machine.

    .venv/bin/python benchmarks/bench_report.py [--hours 24] [--runs 3] [--keep DIR]

Writes benchmarks/results/report.md.
"""

from __future__ import annotations

import argparse
import math
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks._common import machine, write_section  # noqa: E402
from fare_patrol.daemon.plans import plan_message  # noqa: E402
from fare_patrol.daemon.protocol import (  # noqa: E402
    Clock,
    Goal,
    GoalStatus,
    Keys,
    PatrolEvent,
    PatrolStatus,
    RevisitReport,
    RobotPose,
)
from fare_patrol.daemon.recording.recorder import Recorder  # noqa: E402
from fare_patrol.planner.grid import FREE, OCCUPIED, OccupancyGrid, Pose  # noqa: E402
from fare_patrol.planner.types import PatrolPlan, PlanMetrics, PlanOptions, SensorModel, Waypoint  # noqa: E402

SPEED_MPS = 0.3
POSE_HZ = 20.0
CORNERS = ((3.0, 3.0), (17.0, 3.0), (17.0, 13.0), (3.0, 13.0))


def site() -> tuple[OccupancyGrid, PatrolPlan]:
    occupancy = np.full((320, 400), FREE, dtype=np.int8)
    occupancy[:3, :] = occupancy[-3:, :] = OCCUPIED
    occupancy[:, :3] = occupancy[:, -3:] = OCCUPIED
    occupancy[120:200, 150:250] = OCCUPIED
    grid = OccupancyGrid(occupancy, 0.05, Pose(0.0, 0.0, 0.0), source="bench", sha256="bench")
    yaws = [math.atan2(8.0 - y, 10.0 - x) for x, y in CORNERS]
    legs = [math.dist(CORNERS[i], CORNERS[(i + 1) % 4]) / SPEED_MPS for i in range(len(CORNERS))]
    metrics = PlanMetrics(
        waypoint_count=4,
        length_m=48.0,
        rotation_rad=2 * math.pi,
        revisit_time_s=sum(legs),
        coverage=0.9,
        seen_cells=1,
        floor_cells=1,
        compute_time_s=0.0,
        leg_times_s=tuple(legs),
    )
    plan = PatrolPlan(
        grid=grid,
        options=PlanOptions(sensor=SensorModel.from_degrees(90.0, 5.0)),
        start=Pose(*CORNERS[0], yaws[0]),
        waypoints=tuple(Waypoint(x, y, yaw) for (x, y), yaw in zip(CORNERS, yaws, strict=True)),
        path_m=np.array([*CORNERS, CORNERS[0]], dtype=np.float64),
        waypoint_path_index=(0, 1, 2, 3),
        seen=np.zeros(grid.shape, dtype=bool),
        metrics=metrics,
    )
    return grid, plan


def generate(directory: Path, hours: float) -> list[Path]:
    """Record ``hours`` of sim-time patrol into ``directory``; returns the files."""
    clock = [0.0]
    recorder = Recorder(
        directory, "bench", wall_ns=lambda: int(1.7e18 + clock[0] * 1e9), autoflush=False
    )
    keys = Keys("bench")
    grid, plan = site()
    recorder.record_map(grid, stamp_s=0.0)
    recorder.record_plan(plan_message(plan, "p1", "bench", grid.sha256, 0.0))
    recorder.record(
        keys.patrol_event,
        PatrolEvent(robot_id="bench", stamp_s=0.0, kind="started", data={"plan_id": "p1"}),
    )
    end_s = hours * 3600.0
    dt = 1.0 / POSE_HZ
    now = 0.0
    goals = 0
    loop = 0
    loop_start = 0.0
    tick = 0
    seq = 0
    while now < end_s:
        seq = (seq + 1) % 4
        goals += 1
        goal_id = f"s-{goals}"
        x0, y0 = CORNERS[(seq - 1) % 4]
        x1, y1 = CORNERS[seq]
        recorder.record(
            keys.goal,
            Goal(goal_id=goal_id, seq=seq, plan_id="p1", x_m=x1, y_m=y1, yaw_rad=0.0, stamp_s=now),
        )
        event = {"goal_id": goal_id, "seq": seq, "plan_id": "p1", "attempt": 0}
        recorder.record(
            keys.patrol_event,
            PatrolEvent(robot_id="bench", stamp_s=now, kind="goal_sent", data=event),
        )
        steps = max(1, round(math.dist((x0, y0), (x1, y1)) / SPEED_MPS / dt))
        yaw = math.atan2(y1 - y0, x1 - x0)
        for step in range(1, steps + 1):
            now += dt
            clock[0] = now
            tick += 1
            f = step / steps
            pose = RobotPose(
                stamp_s=now, x_m=x0 + f * (x1 - x0), y_m=y0 + f * (y1 - y0), yaw_rad=yaw
            )
            recorder.record(keys.pose, pose)
            recorder.record_pose(pose)
            if tick % 2 == 0:
                recorder.record(keys.clock, Clock(sim_time_s=now, time_scale=1.0))
            if tick % 10 == 0:
                status = PatrolStatus(
                    robot_id="bench",
                    stamp_s=now,
                    state="patrolling",
                    plan_id="p1",
                    waypoint_index=seq,
                    waypoint_count=4,
                    loop_count=loop,
                )
                recorder.record(keys.patrol_status, status)
            if tick % 20 == 0:
                report = RevisitReport(
                    robot_id="bench",
                    plan_id="p1",
                    stamp_s=now,
                    planned_revisit_s=160.0,
                    deadline_s=320.0,
                    waypoint_idleness_s=[1.0, 2.0, 3.0, 4.0],
                    current_idleness_s=4.0,
                    average_idleness_s=2.0,
                    worst_idleness_s=4.0,
                )
                recorder.record(keys.patrol_revisit, report)
        recorder.record(keys.status, GoalStatus(goal_id=goal_id, state="reached", stamp_s=now))
        recorder.record(
            keys.patrol_event,
            PatrolEvent(robot_id="bench", stamp_s=now, kind="goal_reached", data=event),
        )
        if seq == 0:
            loop += 1
            data = {
                "loop": loop,
                "loop_time_s": now - loop_start,
                "planned_s": 160.0,
                "plan_id": "p1",
            }
            recorder.record(
                keys.patrol_event,
                PatrolEvent(robot_id="bench", stamp_s=now, kind="loop_completed", data=data),
            )
            loop_start = now
    recorder.close()
    return list(recorder.files)


def timed_report(files: list[Path], out: Path) -> tuple[float, float]:
    """Wall seconds and peak RSS [MiB] of one ``fare-patrol report`` process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    started = time.perf_counter()
    subprocess.run(
        [
            sys.executable,
            "-m",
            "fare_patrol.daemon.cli",
            "report",
            *map(str, files),
            "--out",
            str(out),
        ],
        check=True,
        cwd=ROOT,
        capture_output=True,
    )
    elapsed = time.perf_counter() - started
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return elapsed, max(peak, before) / 1024.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=24.0)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--keep", type=Path, default=None, help="reuse/keep the log here")
    args = parser.parse_args()
    work = args.keep or Path(tempfile.mkdtemp(prefix="bench-report-"))
    work.mkdir(parents=True, exist_ok=True)
    files = sorted(work.glob("*.mcap"))
    generate_s = 0.0
    if not files:
        started = time.perf_counter()
        files = generate(work, args.hours)
        generate_s = time.perf_counter() - started
    size = sum(f.stat().st_size for f in files)
    runs = [timed_report(files, work / "out") for _ in range(args.runs)]
    seconds = statistics.median(r[0] for r in runs)
    # ru_maxrss of RUSAGE_CHILDREN is the largest child so far: the peak over all runs
    peak_mib = max(r[1] for r in runs)
    lines = [
        "## Report on a long log (benchmarks/bench_report.py)",
        "",
        f"- machine: {machine()}",
        f"- log: {args.hours:g} h of sim-time patrol recorded with `Recorder` at daemon rates "
        f"(poses 20 Hz + /robot/pose + /tf, clock 10 Hz, status 2 Hz, revisit 1 Hz, "
        f"goals/events per waypoint); 400 x 320 cells at 0.05 m; sensor 90 deg / 5 m; "
        f"deterministic (no randomness, no seed)",
        f"- files: {len(files)} (rotated hourly), {size / 2**20:.1f} MiB in total = "
        f"**{size / 2**20 / args.hours:.1f} MiB per hour of patrol** (zstd, JSON)"
        + (f"; generating it took {generate_s:.0f} s" if generate_s else ""),
        f"- `fare-patrol report` (all files): median **{seconds:.1f} s** over {args.runs} runs "
        f"({', '.join(f'{r[0]:.1f}' for r in runs)} s); peak RSS **{peak_mib:.0f} MiB**",
        "- targets: < 30 s and < 1 GB",
        "",
    ]
    write_section("report", lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
