"""Benchmark of the MCAP recorder and the revisit monitor -> benchmarks/results/recorder.md.

Before/after issue 13, measured in the same run: **before** is the recorder writing the
Foxglove channels as JSON (``JsonFoxgloveRecorder`` below: the same messages as dicts under
JSON schemas, what the recorder did before) and none of the viewer topics; **after** is the
recorder as it is: the Foxglove channels in protobuf with the official schemas, plus the
viewer topics (``/patrol/status``, ``/patrol/revisit``, the goal scene, the idleness heat
map every 10 s of log time). The middle row (protobuf, no viewer topics) separates the two.

1. Write rate: ``Recorder.record_pose`` (PoseInFrame + FrameTransform) plus ``record`` of the
   wire ``RobotPose``, real wall clock, zstd, 1 s flush; poses per second and microseconds
   per pose, median over ``--runs``.
2. MCAP bytes per hour of patrol: one simulated hour at 20 Hz poses with an injected wall
   clock (each pose advances it 50 ms, so flushes and chunks happen as in real time): per
   pose the two Foxglove messages and the wire pose; at 1 Hz a ``PatrolStatus`` and a
   ``RevisitReport`` (30 waypoints); a goal, its status updates and a log line every 15 s;
   the house map and a 30-waypoint plan at the start. Total and pose-only figures. The
   heat maps come from a ``RevisitMonitor`` fed one pose a second of the same drive.
3. ``RevisitMonitor.on_pose`` cost on the house map (../shared/maps; skipped when absent) while
   driving a loop of 30 waypoints: microseconds per pose at 20 Hz and the CPU share at 1x.

Run: ``.venv/bin/python benchmarks/bench_recorder.py [--runs 5] [--poses 20000]``
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
HOUSE = ROOT.parent / "shared" / "maps" / "house" / "map.yaml"
sys.path.insert(0, str(ROOT))

from benchmarks._common import load_average, machine, write_section  # noqa: E402
from fare_patrol.daemon.clock import ManualClock  # noqa: E402
from fare_patrol.daemon.plans import plan_message  # noqa: E402
from fare_patrol.daemon.protocol import (  # noqa: E402
    Goal,
    GoalStatus,
    Keys,
    PatrolStatus,
    RevisitReport,
    RobotPose,
)
from fare_patrol.daemon.recording import foxglove  # noqa: E402
from fare_patrol.daemon.recording.recorder import Recorder  # noqa: E402
from fare_patrol.daemon.recording.topics import TOPIC_LOG, TOPIC_ROBOT_POSE, TOPIC_TF  # noqa: E402
from fare_patrol.planner.grid import OccupancyGrid, Pose  # noqa: E402
from fare_patrol.planner.types import PatrolPlan, PlanMetrics, PlanOptions, SensorModel, Waypoint  # noqa: E402


class FakeWall:
    def __init__(self) -> None:
        self.ns = 1_700_000_000 * 10**9

    def __call__(self) -> int:
        return self.ns


def load_grid() -> OccupancyGrid:
    if HOUSE.exists():
        from fare_patrol.planner.map_io import load_map

        return load_map(HOUSE)
    occupancy = np.zeros((500, 500), dtype=np.int8)
    occupancy[0, :] = occupancy[-1, :] = occupancy[:, 0] = occupancy[:, -1] = 100
    return OccupancyGrid(occupancy, 0.05, Pose(-12.5, -12.5, 0.0))


def loop_plan(grid: OccupancyGrid, count: int = 30) -> PatrolPlan:
    """A plan of ``count`` free waypoints on a ring (stand-in for a planned loop)."""
    free_rows, free_cols = np.nonzero(grid.free)
    rng = np.random.default_rng(0)
    pick = rng.choice(len(free_rows), count, replace=False)
    xs, ys = grid.cells_to_world(free_rows[pick], free_cols[pick])
    order = np.argsort(np.arctan2(ys - ys.mean(), xs - xs.mean()))
    waypoints = tuple(
        Waypoint(float(xs[i]), float(ys[i]), float(rng.uniform(-math.pi, math.pi))) for i in order
    )
    path = np.array([(w.x_m, w.y_m) for w in waypoints] + [(waypoints[0].x_m, waypoints[0].y_m)])
    length = float(np.sum(np.hypot(*np.diff(path, axis=0).T)))
    sensor = SensorModel(math.radians(90.0), 5.0)
    from fare_patrol.planner.visibility import seen_by_poses

    seen = seen_by_poses(grid, [w.pose for w in waypoints], sensor)
    metrics = PlanMetrics(
        waypoint_count=count,
        length_m=length,
        rotation_rad=0.0,
        revisit_time_s=length / 0.3,
        coverage=0.9,
        seen_cells=int(seen.sum()),
        floor_cells=int(grid.free.sum()),
        compute_time_s=0.0,
        leg_times_s=tuple([length / 0.3 / count] * count),
    )
    return PatrolPlan(
        grid=grid,
        options=PlanOptions(sensor=sensor),
        start=waypoints[0].pose,
        waypoints=waypoints,
        path_m=path,
        waypoint_path_index=tuple(range(count)),
        seen=seen,
        metrics=metrics,
    )


def _time(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _quaternion(yaw_rad: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw_rad / 2), "w": math.cos(yaw_rad / 2)}


class JsonFoxgloveRecorder(Recorder):
    """The recorder before issue 13 on the per-pose and log paths: ``foxglove.*`` messages
    built as dicts and written as JSON (with a JSON schema under the same name); the map is
    the protobuf message's JSON form (same content)."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        for name in (
            "foxglove.PoseInFrame",
            "foxglove.FrameTransform",
            "foxglove.Log",
            "foxglove.Grid",
            "foxglove.PosesInFrame",
            "foxglove.SceneUpdate",
        ):
            self.register_schema(name, {"title": name, "type": "object"})

    def record_pose(self, pose: RobotPose) -> None:
        now = self.log_ns()
        stamp = _time(now)
        position = {"x": pose.x_m, "y": pose.y_m, "z": 0.0}
        pose_data = json.dumps(
            {
                "timestamp": stamp,
                "frame_id": "map",
                "pose": {"position": position, "orientation": _quaternion(pose.yaw_rad)},
            },
            separators=(",", ":"),
        ).encode()
        tf_data = json.dumps(
            {
                "timestamp": stamp,
                "parent_frame_id": "map",
                "child_frame_id": "base_link",
                "translation": position,
                "rotation": _quaternion(pose.yaw_rad),
            },
            separators=(",", ":"),
        ).encode()
        publish = int(pose.stamp_s * 1e9)
        with self._lock:
            self._write_locked(TOPIC_ROBOT_POSE, "foxglove.PoseInFrame", pose_data, publish, now)
            self._write_locked(TOPIC_TF, "foxglove.FrameTransform", tf_data, publish, now)

    def record_log(
        self, level: str, message: str, *, stamp_s: float, name: str = "fare-patrol"
    ) -> None:
        now = self.log_ns()
        body = {
            "timestamp": _time(now),
            "level": foxglove.LOG_LEVELS.get(level, 0),
            "message": message,
            "name": name,
            "file": "",
            "line": 0,
        }
        self._write(
            TOPIC_LOG, "foxglove.Log", json.dumps(body).encode(), int(stamp_s * 1e9), log_ns=now
        )


VARIANTS = ("before: JSON", "protobuf", "after: protobuf + viewer topics")


def _recorder(variant: str, directory: Path, **kwargs: object) -> Recorder:
    cls = JsonFoxgloveRecorder if variant == VARIANTS[0] else Recorder
    return cls(directory, "r1", version="bench", **kwargs)  # type: ignore[arg-type]


def write_rate(poses: int, runs: int, variant: str) -> tuple[float, float]:
    keys = Keys("r1")
    rates = []
    for _ in range(runs):
        with tempfile.TemporaryDirectory() as tmp:
            recorder = _recorder(variant, Path(tmp))
            started = time.perf_counter()
            for i in range(poses):
                pose = RobotPose(stamp_s=i * 0.05, x_m=i * 1e-3, y_m=1.0, yaw_rad=0.5)
                recorder.record_pose(pose)
                recorder.record(keys.pose, pose)
            recorder.close()
            rates.append(poses / (time.perf_counter() - started))
    rate = statistics.median(rates)
    return rate, 1e6 / rate


def drive(plan: PatrolPlan, count: int) -> list[tuple[float, float, float]]:
    """``count`` poses at 20 Hz along the plan's loop at 0.3 m/s (the loop repeats)."""
    points = np.array(
        [(w.x_m, w.y_m) for w in plan.waypoints] + [(plan.waypoints[0].x_m, plan.waypoints[0].y_m)]
    )
    poses: list[tuple[float, float, float]] = []
    while len(poses) < count:
        for k in range(len(plan.waypoints)):
            a, b = points[k], points[k + 1]
            heading = math.atan2(b[1] - a[1], b[0] - a[0])
            steps = max(1, int(np.hypot(*(b - a)) / (0.3 * 0.05)))
            poses += [(*(a + (b - a) * s / steps), heading) for s in range(steps)]
    return [(float(x), float(y), float(yaw)) for x, y, yaw in poses[:count]]


def bytes_per_hour(grid: OccupancyGrid, plan: PatrolPlan, variant: str) -> dict[str, float]:
    from fare_patrol.daemon.revisit import RevisitMonitor

    keys = Keys("r1")
    viewer = variant == VARIANTS[2]
    figures: dict[str, float] = {}
    count = 20 * 3600
    path = drive(plan, count)
    for label, with_extras in (("full patrol", True), ("poses only", False)):
        wall = FakeWall()
        clock = ManualClock()
        monitor = RevisitMonitor(
            grid, plan, "plan-1", deadline_factor=1.5, clock=clock, robot_id="r1"
        )
        with tempfile.TemporaryDirectory() as tmp:
            recorder = _recorder(variant, Path(tmp), wall_ns=wall, autoflush=False)
            if with_extras:
                recorder.record_map(grid, stamp_s=0.0)
                recorder.record_plan(plan_message(plan, "plan-1", "r1", grid.sha256, 0.0))
            for i in range(count):
                wall.ns += 50_000_000
                stamp = i * 0.05
                x, y, yaw = path[i]
                pose = RobotPose(stamp_s=stamp, x_m=x, y_m=y, yaw_rad=yaw)
                recorder.record_pose(pose)
                recorder.record(keys.pose, pose)
                if with_extras and i % 20 == 0:
                    clock.set(stamp)
                    if viewer:
                        monitor.on_pose(pose)
                    status = PatrolStatus(
                        robot_id="r1", stamp_s=stamp, state="patrolling", plan_id="plan-1"
                    )
                    recorder.record(keys.patrol_status, status)
                    report = RevisitReport(
                        robot_id="r1",
                        plan_id="plan-1",
                        stamp_s=stamp,
                        planned_revisit_s=300.0,
                        deadline_s=450.0,
                        waypoint_idleness_s=[float(k * 7.3 % 300) for k in range(30)],
                        current_idleness_s=290.0,
                        average_idleness_s=150.0,
                        worst_idleness_s=299.0,
                    )
                    recorder.record(keys.patrol_revisit, report)
                    if viewer:
                        recorder.record_status(status)
                        recorder.record_revisit(report, monitor.cell_idleness)
                if with_extras and i % 300 == 0:
                    goal_id = f"g{i}"
                    goal = Goal(
                        goal_id=goal_id, seq=i % 30, plan_id="plan-1", x_m=1, y_m=2, yaw_rad=0
                    )
                    recorder.record(keys.goal, goal)
                    if viewer:
                        recorder.record_goal(goal)
                    for state in ("accepted", "active", "reached"):
                        recorder.record(
                            keys.status, GoalStatus(goal_id=goal_id, state=state, stamp_s=stamp)
                        )
                    recorder.record_log("info", f"goal {goal_id} reached", stamp_s=stamp)
            recorder.close()
            size = sum(p.stat().st_size for p in recorder.files)
            figures[label] = size
    return figures


def encode_cost(count: int, runs: int) -> dict[str, float]:
    """Microseconds to build and encode one pose's PoseInFrame + FrameTransform (no MCAP):
    as JSON dicts (before) and as protobuf (after); and their sizes in bytes."""
    out: dict[str, float] = {}
    for label in ("json", "protobuf"):
        times = []
        for _ in range(runs):
            started = time.perf_counter()
            for i in range(count):
                ns, x = 1_700_000_000 * 10**9 + i, i * 1e-3
                if label == "json":
                    stamp, q = _time(ns), _quaternion(0.5)
                    pos = {"x": x, "y": 1.0, "z": 0.0}
                    pose = {
                        "timestamp": stamp,
                        "frame_id": "map",
                        "pose": {"position": pos, "orientation": q},
                    }
                    tf = {
                        "timestamp": stamp,
                        "parent_frame_id": "map",
                        "child_frame_id": "base_link",
                        "translation": pos,
                        "rotation": q,
                    }
                    data = [json.dumps(m, separators=(",", ":")).encode() for m in (pose, tf)]
                else:
                    data = [
                        foxglove.encode(foxglove.pose_in_frame(x, 1.0, 0.5, ns)),
                        foxglove.encode(foxglove.frame_transform(x, 1.0, 0.5, ns)),
                    ]
            times.append((time.perf_counter() - started) / count)
        out[f"{label}_us"] = statistics.median(times) * 1e6
        out[f"{label}_bytes"] = float(sum(len(d) for d in data))
    return out


def heat_cost(grid: OccupancyGrid, plan: PatrolPlan, runs: int) -> tuple[float, int]:
    """Milliseconds for one idleness heat map (copy the cells, build, encode) and its size."""
    from fare_patrol.daemon.revisit import RevisitMonitor

    clock = ManualClock()
    monitor = RevisitMonitor(grid, plan, "p", deadline_factor=1.5, clock=clock, robot_id="r1")
    for x, y, yaw in drive(plan, 2000)[::10]:
        clock.advance(0.5)
        monitor.on_pose(RobotPose(stamp_s=0.0, x_m=x, y_m=y, yaw_rad=yaw))
    times = []
    for _ in range(max(3, runs)):
        started = time.perf_counter()
        data = foxglove.encode(foxglove.idleness_grid(monitor.cell_idleness(), 0))
        times.append(time.perf_counter() - started)
    return statistics.median(times) * 1e3, len(data)


def revisit_cost(grid: OccupancyGrid, plan: PatrolPlan, runs: int) -> tuple[float, float]:
    from fare_patrol.daemon.revisit import RevisitMonitor

    # drive the loop at 0.3 m/s with 20 Hz poses, turning at each waypoint at 0.52 rad/s
    points = np.array(
        [(w.x_m, w.y_m) for w in plan.waypoints] + [(plan.waypoints[0].x_m, plan.waypoints[0].y_m)]
    )
    poses: list[tuple[float, float, float]] = []
    for k in range(len(plan.waypoints)):
        a, b = points[k], points[k + 1]
        heading = math.atan2(b[1] - a[1], b[0] - a[0])
        steps = max(1, int(np.hypot(*(b - a)) / (0.3 * 0.05)))
        for s in range(steps):
            x, y = a + (b - a) * s / steps
            poses.append((float(x), float(y), heading))
        turn = math.remainder(
            plan.waypoints[(k + 1) % len(plan.waypoints)].yaw_rad - heading, math.tau
        )
        for s in range(max(1, int(abs(turn) / (0.52 * 0.05)))):
            poses.append(
                (float(b[0]), float(b[1]), heading + turn * s / max(1, int(abs(turn) / 0.026)))
            )
    poses = poses[:4000]
    costs = []
    for _ in range(runs):
        clock = ManualClock()
        monitor = RevisitMonitor(grid, plan, "p", deadline_factor=1.5, clock=clock, robot_id="r1")
        messages = [RobotPose(stamp_s=0.0, x_m=x, y_m=y, yaw_rad=yaw) for x, y, yaw in poses]
        started = time.perf_counter()
        for message in messages:
            clock.advance(0.05)
            monitor.on_pose(message)
        costs.append((time.perf_counter() - started) / len(messages))
        computed = monitor.visibility_computations / len(messages)
    per_pose_us = statistics.median(costs) * 1e6
    return per_pose_us, computed


def large_map_costs() -> dict[str, float] | None:
    """warehouse_large (0.02 m cells, range 5 m = 250 cells): construct, swap, worst pose."""
    path = ROOT.parent / "shared" / "maps" / "warehouse_large" / "map.yaml"
    if not path.exists():
        return None
    from fare_patrol.daemon.revisit import RevisitMonitor
    from fare_patrol.planner.map_io import load_map

    grid = load_map(path)
    plans = []
    for seed in (0, 1):
        rows, cols = np.nonzero(grid.free)
        rng = np.random.default_rng(seed)
        pick = rng.choice(len(rows), 100, replace=False)
        xs, ys = grid.cells_to_world(rows[pick], cols[pick])
        waypoints = tuple(Waypoint(float(x), float(y), 0.0) for x, y in zip(xs, ys, strict=True))
        plans.append(
            PatrolPlan(
                grid=grid,
                options=PlanOptions(sensor=SensorModel(math.radians(90.0), 5.0)),
                start=waypoints[0].pose,
                waypoints=waypoints,
                path_m=np.array([(w.x_m, w.y_m) for w in waypoints]),
                waypoint_path_index=tuple(range(100)),
                seen=grid.free,  # stand-in: the cell figures only need a mask
                metrics=PlanMetrics(100, 1.0, 0.0, 600.0, 0.9, 1, 1, 0.0),
            )
        )
    clock = ManualClock()
    started = time.perf_counter()
    monitor = RevisitMonitor(grid, plans[0], "a", deadline_factor=1.5, clock=clock, robot_id="r1")
    construct_s = time.perf_counter() - started
    worst_pose_s = 0.0
    for waypoint in plans[0].waypoints[:20]:
        for step in range(8):
            clock.advance(0.05)
            pose = RobotPose(
                stamp_s=0.0, x_m=waypoint.x_m + 0.1 * step, y_m=waypoint.y_m, yaw_rad=0.3 * step
            )
            started = time.perf_counter()
            monitor.on_pose(pose)
            worst_pose_s = max(worst_pose_s, time.perf_counter() - started)
    started = time.perf_counter()
    monitor.swap_plan(plans[1], "b")
    swap_s = time.perf_counter() - started
    started = time.perf_counter()
    monitor.report()
    report_s = time.perf_counter() - started
    started = time.perf_counter()
    snapshot = monitor.snapshot()
    snapshot_s = time.perf_counter() - started
    size = len(str(snapshot))
    return {
        "construct_ms": construct_s * 1e3,
        "swap_ms": swap_s * 1e3,
        "worst_pose_ms": worst_pose_s * 1e3,
        "report_ms": report_s * 1e3,
        "snapshot_ms": snapshot_s * 1e3,
        "snapshot_kib": size / 1024,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--poses", type=int, default=20_000)
    args = parser.parse_args()
    grid = load_grid()
    plan = loop_plan(grid)
    rates = {variant: write_rate(args.poses, args.runs, variant) for variant in VARIANTS[:2]}
    sizes = {variant: bytes_per_hour(grid, plan, variant) for variant in VARIANTS}
    encoding = encode_cost(20_000, args.runs)
    heat_ms, heat_bytes = heat_cost(grid, plan, args.runs)
    revisit_us, computed_share = revisit_cost(grid, plan, max(1, args.runs // 2))
    large = large_map_costs()
    lines = [
        "## MCAP recorder and revisit monitor (`benchmarks/bench_recorder.py`)",
        "",
        f"Machine: {machine()}, load average at the end {load_average()}; shared and noisy, "
        f"medians of {args.runs} runs. zstd chunks, "
        "flush every 1 s, chunk and data CRCs. Map: "
        f"{'../shared/maps/house' if HOUSE.exists() else 'synthetic 500 x 500'}, "
        "a 30-waypoint loop (seed 0), sensor 90 deg / 5 m.",
        "",
        "| figure | before: JSON | protobuf | after: protobuf + viewer topics |",
        "|---|---|---|---|",
        "| write rate, poses/s (PoseInFrame + FrameTransform + wire RobotPose) | "
        + " | ".join(f"{rates[v][0]:,.0f}" for v in VARIANTS[:2])
        + " | (as protobuf) |",
        "| recorder cost per pose | "
        + " | ".join(f"{rates[v][1]:.1f} us" for v in VARIANTS[:2])
        + " | (as protobuf) |",
        "| recorder CPU at 20 Hz poses | "
        + " | ".join(f"{rates[v][1] * 20 / 1e4:.3f} % of one core" for v in VARIANTS[:2])
        + " | (as protobuf) |",
        "| MCAP per hour, full patrol (20 Hz poses, 1 Hz status + revisit, goals, map, plan) | "
        + " | ".join(f"{sizes[v]['full patrol'] / 2**20:.1f} MiB" for v in VARIANTS)
        + " |",
        "| MCAP per hour, poses only (3 messages per pose) | "
        + " | ".join(f"{sizes[v]['poses only'] / 2**20:.1f} MiB" for v in VARIANTS)
        + " |",
        "| MCAP per 24 h, full patrol | "
        + " | ".join(f"{sizes[v]['full patrol'] * 24 / 2**30:.2f} GiB" for v in VARIANTS)
        + " |",
        "| build + encode PoseInFrame + FrameTransform only (no MCAP) | "
        f"{encoding['json_us']:.1f} us, {encoding['json_bytes']:.0f} B | "
        f"{encoding['protobuf_us']:.1f} us, {encoding['protobuf_bytes']:.0f} B | "
        f"(ratio {encoding['json_us'] / encoding['protobuf_us']:.1f}x) |",
        f"| idleness heat map (copy cells, build, encode), every 10 s of log time | - | - | "
        f"{heat_ms:.1f} ms, {heat_bytes / 1024:.0f} KiB raw; "
        f"{heat_ms / 10 / 10:.3f} % of one core at 1x |",
        "",
        "| revisit monitor | value |",
        "|---|---|",
        f"| RevisitMonitor.on_pose, driving a loop | {revisit_us:.0f} us per pose |",
        f"| share of poses that recompute visibility | {computed_share:.0%} |",
        f"| RevisitMonitor CPU at 20 Hz poses, 1x | {revisit_us * 20 / 1e4:.2f} % of one core |",
    ]
    if large is not None:
        lines += [
            "",
            "warehouse_large (1536 x 1504 cells of 0.02 m, 100 random waypoints, 90 deg / 5 m):",
            "",
            "| figure | value |",
            "|---|---|",
            f"| RevisitMonitor construction | {large['construct_ms']:.0f} ms |",
            f"| swap_plan to another 100-waypoint plan | {large['swap_ms']:.0f} ms |",
            f"| longest single on_pose (visibility + lazy footprints) | "
            f"{large['worst_pose_ms']:.0f} ms |",
            f"| report() | {large['report_ms']:.1f} ms |",
            f"| snapshot() | {large['snapshot_ms']:.0f} ms, {large['snapshot_kib']:.0f} KiB JSON |",
        ]
    lines.append("")
    write_section("recorder", lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
