"""Soak: a long sim-time patrol at a high time scale with random faults from the fault suite.

The daemon runs as a subprocess (``fare-patrol daemon``, MCAP on), the simulator and
a monitor session in this process. Faults are drawn from one seed over the whole run: bridge
deaths (token gone, 30-120 s), silences (token alive, no pose, 20-60 s), stalls mid-leg
(30-90 s), about one per sim hour, plus 2 % dropped bridge messages and 10 % of messages
delayed 200 ms throughout.

Checked (``SoakResult.failures`` lists what broke):

* no crash: the daemon is alive at the end and exits 0 on SIGTERM;
* memory: daemon RSS at the end vs after warm-up (the first 10 % of the run) grows < 10 %;
* revisit: every ``waypoint_overdue`` alert raised outside an *outage window* counts as a
  missed deadline (an outage window is an injected fault from its start to its end plus the
  bridge-loss delay, one revisit deadline and one planned loop: the time the daemon needs to
  notice, recover and come round again); there must be none;
* MCAP: after the clean stop every file reads back complete (indexed, nothing salvaged).

Time scale: wall-clock latencies (the daemon's tick, goal hand-over, Zenoh) are multiplied by
the time scale in sim time. With arrival by status only they lengthened every loop on this
machine (100x: 63 s loops for a 49 s plan and overdue alerts with no fault at all; 60x: +20 %);
with arrival from the pose stream the fastest loop at 60x matches the plan. The soak runs at
60x with a 10 ms tick.

Run: ``.venv/bin/python benchmarks/bench_soak.py [--sim-hours 24] [--time-scale 60]``;
writes benchmarks/results/soak.md. tests/reliability/test_soak.py runs a short version.
"""

from __future__ import annotations

import argparse
import os
import platform
import random
import signal
import statistics
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import psutil
import yaml

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from fare_patrol.daemon.bus.zenoh import ZenohBus  # noqa: E402
from fare_patrol.daemon.protocol import Alert, Keys, PatrolEvent, PatrolStatus  # noqa: E402
from fare_patrol.daemon.recording.logread import read_all  # noqa: E402
from fare_patrol.planner.map_io import load_map  # noqa: E402
from fare_patrol.sim.bridge import SimBridge, SimConfig  # noqa: E402
from fare_patrol.sim.faults import Death, Silence, SimFaults, Stall  # noqa: E402
from fare_patrol.sim.kinematics import Limits  # noqa: E402
from tests.helpers.maps import write_room  # noqa: E402
from tests.helpers.zenoh import listener  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "soak.md"
ROBOT = "soak"
LOST_AFTER_S = 5.0
V_LIN_MPS, V_ANG_RADPS = 0.3, 0.52


@dataclass
class SoakResult:
    sim_hours: float
    time_scale: float
    seed: int
    wall_s: float
    faults: SimFaults
    outages: list[tuple[float, float]]
    loops: int = 0
    goals_reached: int = 0
    goals_skipped: int = 0
    overdue_in_outage: int = 0
    overdue_outside: list[Alert] = field(default_factory=list)
    bridge_lost_alerts: int = 0
    rss_mb_warm: float = 0.0
    rss_mb_end: float = 0.0
    rss_mb_max: float = 0.0
    rss_samples: list[tuple[float, float]] = field(default_factory=list)
    exit_code: int | None = None
    alive_at_end: bool = False
    mcap_files: int = 0
    mcap_records: int = 0
    mcap_complete: bool = False
    mcap_mb: float = 0.0
    planned_revisit_s: float = 0.0
    loop_times_s: list[float] = field(default_factory=list)
    goals_resent: int = 0
    goals_reached_by_pose: int = 0
    pose_rate_hz: float = 20.0
    arrival_from_pose: bool = True
    failures: list[str] = field(default_factory=list)

    @property
    def rss_growth_percent(self) -> float:
        return 100.0 * (self.rss_mb_end - self.rss_mb_warm) / max(self.rss_mb_warm, 1e-9)


def random_faults(sim_hours: float, seed: int, drop: float = 0.02) -> SimFaults:
    """Deaths, silences and stalls, about one per sim hour (none in the first 10 % of the run)."""
    rng = random.Random(seed)
    horizon_s = sim_hours * 3600.0
    deaths: list[Death] = []
    silences: list[Silence] = []
    stalls: list[Stall] = []
    spacing_s = min(3600.0, horizon_s / 4.0)  # one fault per hour (closer in short runs)
    at_s = min(600.0, 0.1 * horizon_s)
    while True:
        at_s += rng.uniform(0.5, 1.5) * spacing_s
        if at_s > horizon_s - min(900.0, 0.15 * horizon_s):
            break
        kind = rng.choice(("death", "silence", "stall"))
        if kind == "death":
            deaths.append(Death(at_s=at_s, down_s=rng.uniform(30.0, 120.0)))
        elif kind == "silence":
            silences.append(Silence(at_s=at_s, duration_s=rng.uniform(20.0, 60.0)))
        else:
            stalls.append(Stall(at_s=at_s, duration_s=rng.uniform(30.0, 90.0)))
    return SimFaults(
        seed=seed,
        drop_outgoing=drop,
        drop_incoming=drop,
        delay_ms=200.0,
        delay_fraction=0.1,
        deaths=deaths,
        silences=silences,
        stalls=stalls,
    )


def _spans(faults: SimFaults) -> list[tuple[float, float]]:
    spans = [(d.at_s, d.at_s + d.down_s) for d in faults.deaths]
    spans += [(s.at_s, s.at_s + s.duration_s) for s in faults.silences]
    spans += [(s.at_s or 0.0, (s.at_s or 0.0) + s.duration_s) for s in faults.stalls]
    return sorted(spans)


def _config(work: Path, map_path: Path, endpoint: str, *, arrival_from_pose: bool = True) -> Path:
    data = {
        "robot_id": ROBOT,
        "map": str(map_path),
        "sensor": {"range_m": 2.5, "fov_deg": 90.0},
        "robot": {"v_lin_mps": V_LIN_MPS, "v_ang_radps": V_ANG_RADPS},
        "planner": {"time_budget_s": 0.5, "heading_step_deg": 30.0},
        "patrol": {"arrival_from_pose": arrival_from_pose},
        "zenoh": {"mode": "peer", "listen": [], "connect": [endpoint], "lease_ms": 1000},
        "logging": {
            "mcap_dir": str(work / "logs"),
            "flush_interval_s": 1.0,
            "rotate_s": 600.0,  # wall seconds: several files per run
        },
        "state_dir": str(work / "state"),
        "bridge": {"lost_after_s": LOST_AFTER_S, "lost_after_wall_s": 0.3},
        "status_interval_s": 1.0,
        "revisit": {"check_interval_s": 0.5},
        # at 100x a 50 ms tick is 5 s of sim time added to every goal hand-over
        "tick_interval_s": 0.01,
    }
    path = work / "soak.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _wait(condition: Any, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.05)
    return True


def run_soak(
    work: Path,
    *,
    sim_hours: float,
    time_scale: float,
    seed: int = 1,
    pose_rate_hz: float = 20.0,
    drop: float = 0.02,
    arrival_from_pose: bool = True,
    rss_limit_percent: float = 10.0,
) -> SoakResult:
    """One soak run in ``work`` (see the module docstring); never raises on a failed check.

    ``rss_limit_percent``: the RSS growth after warm-up that fails the run.
    """
    work.mkdir(parents=True, exist_ok=True)
    faults = random_faults(sim_hours, seed, drop)
    map_path = write_room(work / "maps")
    endpoint = f"unixsock-stream/{work / 'hub.sock'}"
    if len(endpoint) > 100:
        import tempfile

        endpoint = f"unixsock-stream/{tempfile.mkdtemp(prefix='soak-')}/hub.sock"
    config_path = _config(work, map_path, endpoint, arrival_from_pose=arrival_from_pose)
    result = SoakResult(
        sim_hours,
        time_scale,
        seed,
        0.0,
        faults,
        [],
        pose_rate_hz=pose_rate_hz,
        arrival_from_pose=arrival_from_pose,
    )
    keys = Keys(ROBOT)
    lock = threading.Lock()
    alerts: list[Alert] = []
    counts = {"loop_completed": 0, "goal_reached": 0, "goal_skipped": 0}
    statuses: list[PatrolStatus] = []
    loop_times: list[float] = []

    bus = ZenohBus.open(listener(endpoint))

    def on_event(_key: str, payload: bytes) -> None:
        event = PatrolEvent.model_validate_json(payload)
        with lock:
            if event.kind in counts:
                counts[event.kind] += 1
            if event.kind == "loop_completed":
                loop_times.append(float(event.data.get("loop_time_s", 0.0)))

    def on_alert(_key: str, payload: bytes) -> None:
        with lock:
            alerts.append(Alert.model_validate_json(payload))

    def on_status(_key: str, payload: bytes) -> None:
        with lock:
            statuses[:] = [PatrolStatus.model_validate_json(payload)]

    bus.subscribe(keys.patrol_event, on_event)
    bus.subscribe(keys.patrol_alert, on_alert)
    bus.subscribe(keys.patrol_status, on_status)
    daemon_alive = threading.Event()

    def on_daemon_token(_key: str, alive: bool) -> None:
        if alive:
            daemon_alive.set()

    bus.watch_liveliness(keys.alive_daemon, on_daemon_token)
    log = (work / "daemon.log").open("wb")
    daemon = subprocess.Popen(
        [sys.executable, "-m", "fare_patrol.daemon.cli", "daemon", "--config", str(config_path)],
        cwd=ROOT,
        env=dict(os.environ),
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    started = time.monotonic()
    # the bridge starts once the daemon is up (see docs/reliability.md: a daemon started
    # while the bridge clock is far from 0 raises false overdue alerts at first)
    _wait(lambda: daemon_alive.is_set() or daemon.poll() is not None, 120.0)
    limits = Limits(max_speed_mps=V_LIN_MPS, max_turn_rate_radps=V_ANG_RADPS)
    sim = SimConfig(time_scale=time_scale, limits=limits, pose_rate_hz=pose_rate_hz, faults=faults)
    bridge = SimBridge(bus, load_map(map_path), ROBOT, sim).start()
    try:
        process = psutil.Process(daemon.pid)
        if not _wait(lambda: counts["goal_reached"] > 0 or daemon.poll() is not None, 120.0):
            result.failures.append("the daemon never reached a goal")
        sim0 = bridge.time_s
        horizon_s = sim0 + sim_hours * 3600.0
        rss: list[tuple[float, float]] = []
        while bridge.time_s < horizon_s and daemon.poll() is None:
            time.sleep(0.5)
            rss.append((bridge.time_s, process.memory_info().rss / 2**20))
        result.alive_at_end = daemon.poll() is None
        result.rss_samples = rss
        warm = [mb for t_s, mb in rss if t_s >= sim0 + 0.1 * sim_hours * 3600.0]
        if warm:
            # medians of the first and the last tenth: a leak moves both windows, a passing
            # burst (a replan, a backlog on a starved core) moves neither
            tenth = max(1, len(warm) // 10)
            result.rss_mb_warm = statistics.median(warm[:tenth])
            result.rss_mb_end = statistics.median(warm[-tenth:])
            result.rss_mb_max = max(warm)
    finally:
        if daemon.poll() is None:
            daemon.send_signal(signal.SIGTERM)
        try:
            result.exit_code = daemon.wait(timeout=60)
        except subprocess.TimeoutExpired:
            daemon.kill()
            result.exit_code = daemon.wait(timeout=10)
        log.close()
        bridge.stop()
        bus.close()
    result.wall_s = time.monotonic() - started
    with lock:
        result.loops = counts["loop_completed"]
        result.goals_reached = counts["goal_reached"]
        result.goals_skipped = counts["goal_skipped"]
        result.loop_times_s = list(loop_times)
        if statuses:
            result.planned_revisit_s = statuses[-1].planned_revisit_s
            result.goals_resent = statuses[-1].goals_resent
            result.goals_reached_by_pose = statuses[-1].goals_reached_by_pose
        deadline_s = statuses[-1].deadline_s if statuses else 0.0
        raised = [a for a in alerts if a.active]
    margin_s = LOST_AFTER_S + deadline_s + result.planned_revisit_s
    result.outages = [(start, end + margin_s) for start, end in _spans(faults)]
    for alert in raised:
        if alert.kind != "waypoint_overdue":
            result.bridge_lost_alerts += alert.kind == "bridge_lost"
            continue
        if any(start <= alert.stamp_s <= end for start, end in result.outages):
            result.overdue_in_outage += 1
        else:
            result.overdue_outside.append(alert)
    files = sorted((work / "logs").glob("*.mcap"))
    result.mcap_files = len(files)
    result.mcap_mb = sum(f.stat().st_size for f in files) / 2**20
    try:
        records, read = read_all(files)
        result.mcap_records = len(records)
        result.mcap_complete = bool(files) and not read.salvaged and not read.errors
    except Exception as error:  # a reader failure is a failed check, not a crash
        result.failures.append(f"MCAP unreadable: {error}")
    if not result.alive_at_end:
        result.failures.append(f"daemon died (exit {result.exit_code}); see {work}/daemon.log")
    if result.exit_code != 0:
        result.failures.append(f"daemon exit code {result.exit_code} on SIGTERM")
    if result.rss_growth_percent >= rss_limit_percent:
        result.failures.append(f"RSS grew {result.rss_growth_percent:.1f} % after warm-up")
    if result.overdue_outside:
        first = result.overdue_outside[0]
        result.failures.append(
            f"{len(result.overdue_outside)} overdue alerts outside outages "
            f"(first at {first.stamp_s:.0f} s: {first.message})"
        )
    if not result.mcap_complete:
        result.failures.append("MCAP files incomplete after a clean stop")
    if result.loops < 1:
        result.failures.append("no loop completed")
    return result


def _loop_figures(result: SoakResult) -> str:
    times = sorted(result.loop_times_s)
    if not times:
        return "-"

    def at(q: float) -> float:
        return times[min(len(times) - 1, int(q * len(times)))]

    return f"{times[0]:.1f} / {at(0.5):.1f} / {at(0.9):.1f} / {times[-1]:.1f} s"


def report(result: SoakResult) -> str:
    faults = result.faults
    lines = [
        f"## Soak (benchmarks/bench_soak.py): {result.sim_hours:g} sim h at "
        f"{result.time_scale:g}x, drops {100 * faults.drop_outgoing:g} %",
        "",
        f"Machine: {platform.machine()}, {psutil.cpu_count()} cores, Python "
        f"{platform.python_version()}; shared and noisy. Map: hand-drawn 6 x 4 m room "
        f"(tests/integration/daemon_harness.py), sensor 2.5 m / 90 deg, planner budget 0.5 s. "
        f"Seed {result.seed}; daemon subprocess, simulator in-process at "
        f"{result.time_scale:g}x with {result.pose_rate_hz:g} Hz (sim) poses; one run "
        "(a soak is not repeated).",
        "",
        f"Faults injected: {len(faults.deaths)} bridge deaths, {len(faults.silences)} silences, "
        f"{len(faults.stalls)} stalls, {100 * faults.drop_outgoing:g} % drops each way, "
        "10 % of messages delayed 200 ms. Goal arrival: "
        + ("status or pose, whichever first" if result.arrival_from_pose else "status only")
        + ".",
        "",
        "| figure | value | target |",
        "|---|---|---|",
        f"| sim time | {result.sim_hours:g} h in {result.wall_s:.0f} s wall | 24 h |",
        f"| loops / goals reached / skipped | {result.loops} / {result.goals_reached} / "
        f"{result.goals_skipped} | |",
        f"| planned revisit period | {result.planned_revisit_s:.1f} s | |",
        f"| loop time min / median / p90 / max | {_loop_figures(result)} | |",
        f"| goals re-sent / reached by pose first | {result.goals_resent} / "
        f"{result.goals_reached_by_pose} | |",
        f"| overdue alerts outside outages | {len(result.overdue_outside)} | 0 |",
        f"| overdue alerts inside outage windows | {result.overdue_in_outage} | (expected) |",
        f"| daemon RSS after warm-up -> end (max) | {result.rss_mb_warm:.0f} -> "
        f"{result.rss_mb_end:.0f} MiB ({result.rss_mb_max:.0f}), "
        f"{result.rss_growth_percent:+.1f} % | < +10 % |",
        f"| daemon alive at end / exit code on SIGTERM | {result.alive_at_end} / "
        f"{result.exit_code} | True / 0 |",
        f"| MCAP files / records / size / complete | {result.mcap_files} / "
        f"{result.mcap_records} / {result.mcap_mb:.1f} MiB / {result.mcap_complete} | complete |",
        "",
        "Result: " + ("PASS" if not result.failures else "FAIL: " + "; ".join(result.failures)),
        "",
    ]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sim-hours", type=float, default=24.0)
    parser.add_argument("--time-scale", type=float, default=60.0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--drop", type=float, default=0.02, help="message drop fraction")
    parser.add_argument("--append", action="store_true", help="append to soak.md")
    parser.add_argument("--work", type=Path, default=Path("/tmp/fare-soak"))
    parser.add_argument(
        "--status-only",
        action="store_true",
        help="patrol.arrival_from_pose off: a goal counts as reached only by its status",
    )
    parser.add_argument("--no-write", action="store_true", help="print, do not write soak.md")
    args = parser.parse_args()
    result = run_soak(
        args.work,
        sim_hours=args.sim_hours,
        time_scale=args.time_scale,
        seed=args.seed,
        drop=args.drop,
        arrival_from_pose=not args.status_only,
    )
    text = report(result)
    print(text)
    if not args.no_write:
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        previous = RESULTS.read_text() if args.append and RESULTS.exists() else ""
        RESULTS.write_text(previous + ("\n" if previous else "") + text)
    return 0 if not result.failures else 1


if __name__ == "__main__":
    raise SystemExit(main())
