"""Benchmark of the daemon's ``nav2`` bridge -> benchmarks/results/nav2_bridge.md.

Against the fake Nav2 in a subprocess (``fare-patrol sim --face nav2-*``, listening on a unix
socket; this process connects), through the daemon's own code:

1. Goal sent -> accepted: ``Nav2Bridge.send_goal(goal)`` on the caller's thread until the
   bridge hands ``accepted`` to its sink (the lane thread, the SendGoal query, the fake's
   reply, decode, goal book); each goal is sent once the previous one is ``active`` (and
   preempts it). Median and p99 [ms] per run, both deployments; in the same run the bare
   query of ``bench_nav2_wire`` (our codec, no bridge) for the share of the bridge's code.
2. Feedback at 100 Hz, decoded and handled: a whole ``PatrolService`` (nav2 bridge, revisit
   monitor, recorder, jobs) patrols a room at 1x while the fake publishes feedback at 100 Hz,
   and, in the same run, at 1 Hz; this process's CPU time (every thread, Zenoh's included)
   over a window, as a share of one core. The difference is the feedback's cost.
3. A 4000 x 4000 OccupancyGrid received -> planning starts: a cached publisher in another
   session puts the grid on the daemon's map topic; the time until the service's replanner
   is handed the job (bridge decode + checks + conversion, the inbox, the loop, the map saved
   as map_server files). The decode and the conversion alone are timed too.

Each figure is the median of ``--runs`` runs. Run:
``.venv/bin/python benchmarks/bench_nav2_bridge.py [--runs 3] [--goals 200] [--window-s 15]``
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks._common import load_average, machine, percentile, write_section  # noqa: E402
from benchmarks.bench_nav2_wire import goal_round_trips  # noqa: E402
from fare_patrol.daemon.bridges.nav2 import Nav2Bridge  # noqa: E402
from fare_patrol.daemon.bridges.nav2_map import MapCheck  # noqa: E402
from fare_patrol.daemon.bus.zenoh import ZenohBus  # noqa: E402
from fare_patrol.daemon.bus.zenoh_config import ZenohSettings  # noqa: E402
from fare_patrol.daemon.clock import BridgeClock  # noqa: E402
from fare_patrol.daemon.commands.rig import DemoRig, nav2_overrides  # noqa: E402
from fare_patrol.daemon.config import Nav2BridgeConfig  # noqa: E402
from fare_patrol.daemon.protocol import Goal, GoalStatus  # noqa: E402
from fare_patrol.daemon.protocol.ros2 import Distro, Flavour, GridMessage, Pose3, codec  # noqa: E402
from fare_patrol.daemon.protocol.ros2.maps import to_planner_grid  # noqa: E402
from fare_patrol.daemon.service.service import PatrolService  # noqa: E402
from fare_patrol.planner.grid import OccupancyGrid  # noqa: E402
from fare_patrol.planner.map_io import save_map  # noqa: E402

MAP = ROOT / "configs" / "maps" / "recycling_yard.yaml"
FACES = {"ros2dds": "nav2-ros2dds", "rmw_zenoh": "nav2-rmw-zenoh"}


@contextmanager
def fake_nav2(flavour: str, map_path: Path, *extra: str) -> Iterator[str]:
    """A ``fare-patrol sim --face nav2-*`` subprocess; yields the endpoint to connect to."""
    with tempfile.TemporaryDirectory(prefix="fp-nav2b-") as directory:
        endpoint = f"unixsock-stream/{directory}/nav2.sock"
        proc = subprocess.Popen(
            [sys.executable, "-m", "fare_patrol.daemon.cli", "sim", "--map", str(map_path),
             "--face", FACES[flavour], "--namespace", "/bench", "--listen", endpoint, *extra],
            cwd=ROOT, env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        try:
            assert proc.stdout is not None and "ready" in proc.stdout.readline()
            yield endpoint
        finally:
            proc.terminate()
            proc.communicate(timeout=20)


class _Sink:
    """Times ``accepted`` statuses and waits for ``active`` ones."""

    def __init__(self) -> None:
        self.accepted: dict[str, float] = {}
        self.active: set[str] = set()
        self.changed = threading.Condition()

    def on_status(self, status: GoalStatus, topic: str | None) -> None:
        now = time.perf_counter()
        with self.changed:
            if status.state == "accepted":
                self.accepted.setdefault(status.goal_id, now)
            elif status.state == "active":
                self.active.add(status.goal_id)
            self.changed.notify_all()

    def on_pose(self, *args: Any) -> None: ...

    def on_presence(self, alive: bool) -> None: ...

    def on_conflict(self, detail: str) -> None: ...

    def on_alert(self, *args: Any) -> None: ...

    def on_map(self, *args: Any) -> None: ...


class _NoRecords:
    def publish(self, *args: Any) -> None: ...

    def record(self, *args: Any) -> None: ...


def goal_to_accepted(flavour: str, goals: int) -> list[float]:
    """Seconds from ``send_goal`` to the bridge's ``accepted``, ``goals`` times."""
    with fake_nav2(flavour, MAP) as endpoint:
        bus = ZenohBus.open(ZenohSettings(mode="peer", listen=(), connect=(endpoint,)))
        settings = Nav2BridgeConfig(flavour=flavour, namespace="/bench", use_sim_time=True)  # type: ignore[arg-type]
        bridge, sink = Nav2Bridge(bus, settings, _NoRecords()), _Sink()
        bridge.open(sink, BridgeClock())  # type: ignore[arg-type]
        try:
            deadline = time.monotonic() + 10.0
            while not bridge.present and time.monotonic() < deadline:
                time.sleep(0.01)
            times = []
            for index in range(goals + 5):
                goal_id = f"b-{index}"
                goal = Goal(
                    goal_id=goal_id, seq=index, plan_id="bench", x_m=30.0 + index % 2,
                    y_m=5.0, yaw_rad=0.0,
                )  # fmt: skip
                started = time.perf_counter()
                bridge.send_goal(goal)
                with sink.changed:
                    sink.changed.wait_for(
                        lambda g=goal_id: g in sink.active and g in sink.accepted,  # type: ignore[misc]
                        5.0,
                    )
                if goal_id not in sink.accepted:
                    raise RuntimeError(f"goal {index} not accepted: {bridge.stats()}")
                if index >= 5:  # the first few warm up the route
                    times.append(sink.accepted[goal_id] - started)
            return times
        finally:
            bridge.close()
            bus.close()


def room_map(directory: Path) -> Path:
    occupancy = np.zeros((60, 90), np.int8)
    occupancy[0, :] = occupancy[-1, :] = occupancy[:, 0] = occupancy[:, -1] = 100
    occupancy[20:40, 40:50] = 100
    return save_map(OccupancyGrid(occupancy, 0.1), directory / "room.yaml")


def service_config(
    directory: Path, map_path: Path, flavour: str, endpoint: str, **nav2: Any
) -> Any:
    overrides = nav2_overrides(FACES[flavour], namespace="/bench", **nav2)
    overrides["zenoh"] = {"mode": "peer", "listen": [], "connect": [endpoint]}
    overrides["planner"] = {"time_budget_s": 0.3, "heading_step_deg": 30.0}
    overrides["sensor"] = {"range_m": 3.0}
    overrides["logging"] = {"mcap_dir": str(directory / "logs")}
    return DemoRig.config_for(directory, map_path, overrides)


def feedback_cpu(
    flavour: str, rate_hz: float, window_s: float, max_hz: float = 0.0
) -> tuple[float, float]:
    """(% of a core this process used, feedback messages decoded per s) while patrolling;
    ``max_hz``: the daemon's ``bridge.nav2.feedback_max_hz`` (0: no downsampling)."""
    with tempfile.TemporaryDirectory(prefix="fp-nav2c-") as name:
        directory = Path(name)
        map_path = room_map(directory)
        extra = ("--feedback-rate", f"{rate_hz:g}", "--radius", "0.15")
        with fake_nav2(flavour, map_path, *extra) as endpoint:
            config = service_config(directory, map_path, flavour, endpoint, feedback_max_hz=max_hz)
            service = PatrolService(config)
            service.start()
            loop = threading.Thread(target=service.run, daemon=True)
            loop.start()
            try:
                deadline = time.monotonic() + 30.0
                while service.patrol.goals_reached < 1 and time.monotonic() < deadline:
                    time.sleep(0.05)
                bridge: Any = service.bridge
                decoded0 = bridge.stats()["decoded"]["feedback"]
                cpu0, wall0 = time.process_time(), time.perf_counter()
                time.sleep(window_s)
                cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
                decoded = bridge.stats()["decoded"]["feedback"] - decoded0
            finally:
                service.request_stop()
                loop.join(timeout=5.0)
                service.stop()
        return 100.0 * cpu / wall, decoded / wall


def big_grid(size: int) -> GridMessage:
    rng = np.random.default_rng(7)
    data = rng.choice(np.array([-1, 0, 100], np.int8), size=(size, size), p=[0.2, 0.7, 0.1])
    return GridMessage(data.astype(np.int8), 0.05, Pose3.planar(-10.0, -10.0, 0.0))


def map_to_planning(flavour: str, size: int) -> float:
    """Seconds from the put of a ``size`` x ``size`` map to the replanner's job."""
    with tempfile.TemporaryDirectory(prefix="fp-nav2m-") as name:
        directory = Path(name)
        map_path = room_map(directory)
        endpoint = f"unixsock-stream/{directory}/pub.sock"
        options = {"timestamping/enabled": True}
        publisher_bus = ZenohBus.open(
            ZenohSettings(mode="peer", listen=(endpoint,), connect=(), options=options)
        )
        config = service_config(directory, map_path, flavour, endpoint, max_map_cells=size * size)
        service = PatrolService(config)
        try:
            service.start()
            submitted: list[float] = []
            assert service.replans.replanner is not None
            service.replans.replanner.submit = lambda request: submitted.append(  # type: ignore[method-assign]
                time.perf_counter()
            )
            loop = threading.Thread(target=service.run, daemon=True)
            loop.start()
            bridge: Any = service.bridge
            key = bridge.topics["map"].key
            payload = codec.encode_grid(Distro.JAZZY, big_grid(size))
            cache = publisher_bus.declare_cached_publisher(key, history=1)
            time.sleep(1.0)  # the daemon's subscriber has matched
            started = time.perf_counter()
            cache.put(payload)
            deadline = time.monotonic() + 30.0
            while not submitted and time.monotonic() < deadline:
                time.sleep(0.002)
            service.request_stop()
            loop.join(timeout=5.0)
            if not submitted:
                raise RuntimeError(f"no replan: {service.decoders}")
            return submitted[0] - started
        finally:
            service.stop()
            publisher_bus.close()


def decode_convert_ms(size: int) -> tuple[float, float]:
    payload = codec.encode_grid(Distro.JAZZY, big_grid(size))
    check = MapCheck(Distro.JAZZY, "map", size * size, "bench")
    started = time.perf_counter()
    message = check.decoder.decode(payload)
    decoded = time.perf_counter()
    assert message is not None
    to_planner_grid(message)
    converted = time.perf_counter()
    return (decoded - started) * 1e3, (converted - decoded) * 1e3


def main() -> int:
    """Long because: three measures, each a few lines of runs and one table row per figure."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--goals", type=int, default=200)
    parser.add_argument("--window-s", type=float, default=15.0)
    parser.add_argument("--grid", type=int, default=4000)
    parser.add_argument(
        "--parts", default="goals,feedback,map", help="which measures (comma-separated)"
    )
    args = parser.parse_args()
    parts = set(args.parts.split(","))
    load = load_average()
    lines = [
        "## Nav2 bridge of the daemon (`benchmarks/bench_nav2_bridge.py`)",
        "",
        f"Machine: {machine()}; load average before: {load}; runs: {args.runs}, goals per "
        f"run: {args.goals}, CPU window {args.window_s:g} s, grid {args.grid} x {args.grid}; "
        "distro jazzy; the fake Nav2 in a subprocess on a unix socket.",
        "",
        "| measure | median of runs | each run | target |",
        "|---|---|---|---|",
    ]
    for flavour in FACES if "goals" in parts else ():
        pairs = [
            (goal_to_accepted(flavour, args.goals), goal_round_trips(Flavour(flavour), args.goals))
            for _ in range(args.runs)
        ]
        for index, label in ((0, "through the bridge"), (1, "raw query, same run")):
            runs = [pair[index] for pair in pairs]
            medians = [statistics.median(run) * 1e3 for run in runs]
            p99s = [percentile(run, 99) * 1e3 for run in runs]
            lines.append(
                f"| goal sent -> accepted {label}, {flavour}: median / p99 [ms] | "
                f"{statistics.median(medians):.2f} / {statistics.median(p99s):.2f} | "
                + ", ".join(f"{m:.2f}/{p:.2f}" for m, p in zip(medians, p99s, strict=True))
                + (" | p99 < 5 ms |" if index == 0 else " | |")
            )
    for flavour in FACES if "feedback" in parts else ():
        triples = [
            (
                feedback_cpu(flavour, 100.0, args.window_s),
                feedback_cpu(flavour, 100.0, args.window_s, max_hz=20.0),
                feedback_cpu(flavour, 1.0, args.window_s),
            )
            for _ in range(args.runs)
        ]
        cpu = [[run[k][0] for run in triples] for k in range(3)]
        rates = [[run[k][1] for run in triples] for k in range(3)]
        lines.append(
            f"| daemon process CPU, feedback 100 Hz / 100 Hz with feedback_max_hz 20 / 1 Hz, "
            f"{flavour} [% of a core] | "
            + " / ".join(f"{statistics.median(values):.1f}" for values in cpu)
            + " | "
            + ", ".join("/".join(f"{run[k][0]:.1f}" for k in range(3)) for run in triples)
            + " | |"
        )
        for index, label in ((0, "all 100 Hz decoded"), (1, "feedback_max_hz 20 (default)")):
            extra = [run[index][0] - run[2][0] for run in triples]
            lines.append(
                f"| of which the feedback, {label}: {statistics.median(rates[index]):.0f} msg/s "
                f"decoded, {flavour} [% of a core] | {statistics.median(extra):.1f} | "
                + ", ".join(f"{e:.1f}" for e in extra)
                + " | < 3 % |"
            )
    for flavour in FACES if "map" in parts else ():
        times = [map_to_planning(flavour, args.grid) * 1e3 for _ in range(args.runs)]
        lines.append(
            f"| OccupancyGrid {args.grid} x {args.grid} put -> planning starts, {flavour} [ms] | "
            f"{statistics.median(times):.0f} | "
            + ", ".join(f"{t:.0f}" for t in times)
            + " | < 500 ms |"
        )
    pieces = [decode_convert_ms(args.grid) for _ in range(args.runs if "map" in parts else 0)]
    for index, name in enumerate(("decode (CdrDecoder)", "conversion to the planner grid")):
        values = [piece[index] for piece in pieces]
        if not values:
            break
        target = "< 50 ms" if index == 0 else ""
        lines.append(
            f"| OccupancyGrid {args.grid} x {args.grid} {name} [ms] | "
            f"{statistics.median(values):.1f} | "
            + ", ".join(f"{v:.1f}" for v in values)
            + f" | {target} |"
        )
    lines += [
        "",
        "The CPU figures include every thread of the daemon's process (Zenoh's receive threads,",
        "the bridge's callbacks and ticker, the patrol loop, the revisit monitor, the MCAP",
        "recorder, the jobs); the fake Nav2 and the planner worker are other processes. The",
        "daemon hands poses on at the bridge's `pose_rate_hz` (10 Hz), whatever the feedback",
        "rate. Most of a delivered message's cost is Zenoh's receive path into Python (about",
        "0.4 ms of CPU per message at 100 Hz, measured with a bare subscriber; the bridge's",
        "decode and handling is ~45 us), so `feedback_max_hz` drops the excess in Zenoh's",
        "ingress downsampling, before Python. The map figure includes the 16 MB transfer",
        "between the two sessions and saving the map as map_server files.",
        f"Load average after: {load_average()}.",
    ]
    write_section("nav2_bridge", lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
