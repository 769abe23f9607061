"""Daemon benchmarks: CPU and memory while patrolling, memory over a long sim-time run, the
longest stall of pose handling during a background replan of warehouse_large, MCAP bytes/hour.

* ``cpu``: the daemon as a subprocess (``fare-patrol daemon``), the simulator in this
  process at 1x (20 Hz poses, 10 Hz clock), MCAP on; psutil samples the daemon's CPU and RSS.
* ``soak``: the same at a high time scale for ``--soak-sim-h`` sim hours (24 h by default;
  ``--quick`` shortens it and the result says so); RSS after warm-up vs at the end; MCAP
  bytes per sim hour.
* ``stall``: the service in-process on a small map with an InMemoryBus; a thread feeds 20 Hz
  poses; a replan of ../shared/maps/warehouse_large runs in the worker process and is swapped
  in; the longest queue-to-handled latency of a pose during that window is the stall.

Writes benchmarks/results/daemon.md. Run: ``.venv/bin/python benchmarks/bench_daemon.py``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import threading
import time
from pathlib import Path

import psutil
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks._common import machine, write_section  # noqa: E402
from fare_patrol.daemon.bus.memory import InMemoryBus, InMemoryHub  # noqa: E402
from fare_patrol.daemon.bus.zenoh import ZenohBus  # noqa: E402
from fare_patrol.daemon.bus.zenoh_config import socket_endpoint  # noqa: E402
from fare_patrol.daemon.commands.rig import sim_limits  # noqa: E402
from fare_patrol.daemon.config import config_from_mapping, load_config  # noqa: E402
from fare_patrol.daemon.protocol import Keys, RobotPose  # noqa: E402
from fare_patrol.daemon.service.service import PatrolService  # noqa: E402
from fare_patrol.planner.map_io import load_map  # noqa: E402
from fare_patrol.sim.bridge import SimBridge, SimConfig  # noqa: E402
from tests.helpers.maps import write_room  # noqa: E402
from tests.helpers.rig import spawn_daemon  # noqa: E402
from tests.helpers.zenoh import connector  # noqa: E402

WAREHOUSE_LARGE = ROOT.parent / "shared" / "maps" / "warehouse_large" / "map.yaml"


def _daemon_config(work: Path, map_path: Path) -> Path:
    data = {
        "robot_id": "bench",
        "map": str(map_path),
        "sensor": {"range_m": 2.5},
        "planner": {"time_budget_s": 0.5, "heading_step_deg": 30.0},
        "zenoh": {"mode": "peer", "listen": [socket_endpoint(work)], "lease_ms": 2000},
        "logging": {"mcap_dir": str(work / "logs"), "flush_interval_s": 1.0},
        "state_dir": str(work / "state"),
        "bridge": {"lost_after_s": 10.0, "lost_after_wall_s": 1.0},
    }
    path = work / "bench.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def run_subprocess_patrol(
    work: Path, time_scale: float, wall_s: float, sample_s: float
) -> dict[str, float]:
    """Daemon subprocess + in-process sim; CPU% and RSS of the daemon, MCAP bytes."""
    work.mkdir(parents=True, exist_ok=True)
    map_path = write_room(work / "maps", cols=120, rows=80)
    config_path = _daemon_config(work, map_path)
    config = load_config(config_path)
    log = (work / "daemon.log").open("wb")
    process = spawn_daemon(config_path, log)
    bus = None
    bridge = None
    try:
        endpoint = (config.zenoh.listen or [""])[0]
        sock = Path(endpoint.split("/", 1)[1])
        deadline = time.monotonic() + 120
        while not sock.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        bus = ZenohBus.open(connector(endpoint))
        grid = load_map(map_path)
        bridge = SimBridge(
            bus, grid, "bench", SimConfig(time_scale=time_scale, limits=sim_limits(config))
        ).start()
        proc = psutil.Process(process.pid)
        time.sleep(5.0)  # warm-up: first goals, recorder open
        proc.cpu_percent(None)
        rss_mb: list[float] = []
        cpu: list[float] = []
        sim0 = bridge.time_s
        started = time.monotonic()
        while time.monotonic() - started < wall_s:
            time.sleep(sample_s)
            cpu.append(proc.cpu_percent(None))
            rss_mb.append(proc.memory_info().rss / 2**20)
        sim_h = (bridge.time_s - sim0) / 3600.0
    finally:
        if bridge is not None:
            bridge.stop()
        process.terminate()
        process.wait(timeout=60)
        log.close()
        if bus is not None:
            bus.close()
    mcap_bytes = sum(f.stat().st_size for f in (work / "logs").glob("*.mcap"))
    total_sim_h = max(sim_h, 1e-9)
    warm = rss_mb[len(rss_mb) // 5 :] or rss_mb
    return {
        "cpu_percent_median": statistics.median(cpu),
        "cpu_percent_max": max(cpu),
        "rss_mb_start": warm[0],
        "rss_mb_end": rss_mb[-1],
        "rss_growth_percent": 100.0 * (rss_mb[-1] - warm[0]) / warm[0],
        "sim_hours": sim_h,
        "mcap_mb_per_sim_hour": mcap_bytes / 2**20 / total_sim_h,
    }


def main_stall(work: Path) -> dict[str, float]:
    """Longest pose-handling latency while warehouse_large is replanned and swapped in."""
    if not WAREHOUSE_LARGE.is_file():
        return {"skipped": 1.0}
    work.mkdir(parents=True, exist_ok=True)
    map_path = write_room(work / "maps")
    data = {
        "robot_id": "stall",
        "map": str(map_path),
        "sensor": {"range_m": 2.5},
        "planner": {"time_budget_s": 2.0, "heading_step_deg": 30.0},
        "logging": {"mcap_dir": str(work / "logs")},
        "state_dir": str(work / "state"),
        "bridge": {"use_bridge_clock": False, "lost_after_s": 1e6},
    }
    config = config_from_mapping(data, "<bench>", work)
    hub = InMemoryHub()
    service = PatrolService(config, bus=InMemoryBus(hub))
    service.start()
    loop = threading.Thread(target=service.run, daemon=True)
    loop.start()
    feeder_bus = InMemoryBus(hub)
    keys = Keys("stall")
    stop = threading.Event()

    def feed() -> None:
        t = 0.0
        while not stop.is_set():
            t += 0.05
            pose = RobotPose(stamp_s=t, x_m=1.0, y_m=1.0, yaw_rad=0.0)
            feeder_bus.publish(keys.pose, pose.to_bytes())
            time.sleep(0.05)

    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    time.sleep(2.0)
    service.loop_stats["pose_latency_max_s"] = 0.0
    before = service.active.plan_id if service.active else ""
    started = time.monotonic()
    service.replans.map_path = WAREHOUSE_LARGE
    service.replan()
    deadline = time.monotonic() + 900
    while time.monotonic() < deadline:
        if service.active is not None and service.active.plan_id != before:
            break
        time.sleep(0.1)
    replan_wall_s = time.monotonic() - started
    time.sleep(1.0)
    stall_s = service.stats["pose_latency_max_s"]
    stop.set()
    feeder.join(2)
    service.request_stop()
    loop.join(10)
    service.stop()
    swapped = service.active is not None and service.active.plan_id != before
    return {
        "replan_wall_s": replan_wall_s,
        "max_pose_latency_ms": stall_s * 1000.0,
        "swapped": 1.0 if swapped else 0.0,
        "poses": service.stats["poses"],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--work", type=Path, default=Path("/tmp/fare-bench-daemon"))
    parser.add_argument("--cpu-wall-s", type=float, default=60.0)
    parser.add_argument("--soak-sim-h", type=float, default=24.0)
    parser.add_argument("--soak-scale", type=float, default=200.0)
    parser.add_argument("--quick", action="store_true", help="short runs (stated in the results)")
    args = parser.parse_args()
    if args.quick:
        args.cpu_wall_s = 30.0
        args.soak_sim_h = 1.0
        args.soak_scale = 100.0
    import shutil

    shutil.rmtree(args.work, ignore_errors=True)
    cpu = run_subprocess_patrol(args.work / "cpu", 1.0, args.cpu_wall_s, 1.0)
    soak_wall_s = args.soak_sim_h * 3600.0 / args.soak_scale
    soak = run_subprocess_patrol(args.work / "soak", args.soak_scale, soak_wall_s, 2.0)
    stall = main_stall(args.work / "stall")
    lines = [
        "## Daemon",
        "",
        f"Machine: {machine()}. Script: `benchmarks/bench_daemon.py"
        f"{' --quick' if args.quick else ''}`. Map: a 12 x 8 m walled room with a pillar "
        "(0.1 m cells), sensor range 2.5 m, planner seed 0. The daemon runs as a subprocess; the "
        "simulator (20 Hz poses, 10 Hz clock) in the benchmark process; MCAP on (zstd).",
        "",
        "| figure | value | target |",
        "|---|---|---|",
        f"| daemon CPU at 1x, median over {args.cpu_wall_s:.0f} s (max) | "
        f"{cpu['cpu_percent_median']:.1f} % ({cpu['cpu_percent_max']:.1f} %) of one core "
        "| < 10 % |",
        f"| daemon RSS at 1x | {cpu['rss_mb_end']:.0f} MiB | |",
        f"| soak: {soak['sim_hours']:.1f} sim h at {args.soak_scale:g}x, "
        "RSS after warm-up -> end | "
        f"{soak['rss_mb_start']:.0f} -> {soak['rss_mb_end']:.0f} MiB "
        f"({soak['rss_growth_percent']:+.1f} %) | flat |",
        f"| soak: daemon CPU at {args.soak_scale:g}x (median) | "
        f"{soak['cpu_percent_median']:.0f} % | |",
        "| MCAP bytes per sim hour of patrol (1x run) | "
        f"{cpu['mcap_mb_per_sim_hour']:.1f} MiB/h | |",
        f"| MCAP bytes per sim hour (soak at {args.soak_scale:g}x) | "
        f"{soak['mcap_mb_per_sim_hour']:.1f} MiB/h | |",
    ]
    if "skipped" in stall:
        lines.append(
            "| pose stall during a warehouse_large replan | skipped (map absent) | < 100 ms |"
        )
    else:
        lines.append(
            f"| longest pose-handling stall during a background replan + swap of "
            f"warehouse_large ({stall['replan_wall_s']:.0f} s of planning, swapped: "
            f"{bool(stall['swapped'])}) | {stall['max_pose_latency_ms']:.0f} ms | < 100 ms |"
        )
    if args.quick or args.soak_sim_h < 24.0:
        lines += [
            "",
            f"The memory run was shortened to {args.soak_sim_h:g} sim hours "
            f"({soak_wall_s:.0f} s wall) on this shared machine; run without `--quick` for 24 h "
            "of sim time.",
        ]
    lines += [
        "",
        "MCAP per sim hour depends on the time scale only through the wall-clock-paced messages "
        "(status, revisit reports: fewer per sim hour at high scale); poses and goals scale "
        "with sim time. Single runs on a shared 2-core VM: orders of magnitude.",
        "",
    ]
    write_section("daemon", lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
