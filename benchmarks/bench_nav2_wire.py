"""Benchmark of the Nav2 wire contract and the fake Nav2 -> benchmarks/results/nav2_wire.md.

1. Goal sent -> accepted: a ``fare-patrol sim --face nav2-*`` subprocess (peer listening on a
   unix socket) and this process (peer connecting): ``SendGoal`` query with our CDR (and the
   rmw_zenoh attachment) -> the reply decoded here, ``--goals`` goals with fresh UUIDs, each
   sent once the previous one is EXECUTING (and preempting it). Median and p99 [ms].
2. Feedback decode: ``CdrDecoder(decode_feedback)`` per message [us], and what 100 Hz of it
   costs as a share of one core (the daemon's decode share of the issue's < 3 % target).
3. OccupancyGrid 4000 x 4000: encode, decode (``decode_grid``) and conversion to the
   planner's grid [ms] (the issue's decode < 50 ms target).

Each figure is the median of ``--runs`` runs. Run:
``.venv/bin/python benchmarks/bench_nav2_wire.py [--runs 3] [--goals 200]``
"""

from __future__ import annotations

import argparse
import functools
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks._common import load_average, machine, percentile, write_section  # noqa: E402
from fare_patrol.daemon.bus.base import Consolidation, QueryTarget, Sample  # noqa: E402
from fare_patrol.daemon.bus.zenoh import ZenohBus  # noqa: E402
from fare_patrol.daemon.bus.zenoh_config import ZenohSettings  # noqa: E402
from fare_patrol.daemon.protocol.ros2 import (  # noqa: E402
    CdrDecoder,
    Distro,
    Feedback,
    Flavour,
    GoalStatusCode,
    GridMessage,
    Nav2Wire,
    Pose3,
    PoseStamped,
    SequenceCounter,
    codec,
    gid_of,
    new_goal_id,
)
from fare_patrol.daemon.protocol.ros2.maps import to_planner_grid  # noqa: E402

MAP = ROOT / "configs" / "maps" / "recycling_yard.yaml"


def goal_round_trips(flavour: Flavour, goals: int) -> list[float]:
    """Seconds from SendGoal query to decoded reply, ``goals`` times, against a subprocess."""
    face = "nav2-ros2dds" if flavour is Flavour.ROS2DDS else "nav2-rmw-zenoh"
    with tempfile.TemporaryDirectory(prefix="fp-nav2-") as directory:
        endpoint = f"unixsock-stream/{directory}/nav2.sock"
        proc = subprocess.Popen(
            [sys.executable, "-m", "fare_patrol.daemon.cli", "sim", "--map", str(MAP),
             "--face", face, "--listen", endpoint],
            cwd=ROOT, env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        try:
            assert proc.stdout is not None and "ready" in proc.stdout.readline()
            bus = ZenohBus.open(ZenohSettings(mode="peer", listen=(), connect=(endpoint,)))
            try:
                return _send_goals(bus, Nav2Wire(flavour, Distro.JAZZY), goals)
            finally:
                bus.close()
        finally:
            proc.terminate()
            proc.communicate(timeout=20)


def _send_goals(bus: ZenohBus, wire: Nav2Wire, goals: int) -> list[float]:
    """Each goal is sent once the previous one is EXECUTING (planned), as bench_bridge does."""
    counter = SequenceCounter(gid_of(f"@ros2_lv/0/{bus.zid}/9/901/SC/bench"))
    executing: set[bytes] = set()
    changed = threading.Condition()

    def on_status(sample: Sample) -> None:
        entries = codec.decode_status_array(wire.distro, sample.payload)
        with changed:
            executing.update(e.goal_id for e in entries if e.status == GoalStatusCode.EXECUTING)
            changed.notify_all()

    bus.subscribe_samples(wire.status.key, on_status, history=1)
    targets = [PoseStamped(Pose3.planar(30.0 + (k % 2), 5.0, 0.0)) for k in range(goals + 5)]
    times = []
    for index, target in enumerate(targets):
        goal_id = new_goal_id()
        payload = codec.encode_send_goal(wire.distro, goal_id, target)
        attachment = None
        if wire.flavour is Flavour.RMW_ZENOH:
            attachment = counter.next(time.time_ns()).to_bytes()
        started = time.perf_counter()
        result = bus.query(
            wire.send_goal.key, payload, attachment=attachment, timeout_s=5.0,
            target=QueryTarget.ALL_COMPLETE, consolidation=Consolidation.NONE,
        )  # fmt: skip
        elapsed = time.perf_counter() - started
        if not result.ok:
            raise RuntimeError(f"goal {index}: no reply after {elapsed:.3f} s: {result}")
        reply = codec.decode_send_goal_reply(wire.distro, result.ok[0].payload)
        assert reply.accepted
        if index >= 5:  # the first few warm up the route
            times.append(elapsed)
        with changed:
            changed.wait_for(functools.partial(set.__contains__, executing, goal_id), 5.0)
    return times


def feedback_decode_us(messages: int) -> float:
    payload = codec.encode_feedback(
        Distro.JAZZY, Feedback(new_goal_id(), PoseStamped(Pose3.planar(1, 2, 0.3)), 1, 2, 0, 3)
    )
    decoder = CdrDecoder("feedback", lambda raw: codec.decode_feedback(Distro.JAZZY, raw))
    started = time.perf_counter()
    for _ in range(messages):
        decoder.decode(payload)
    return (time.perf_counter() - started) / messages * 1e6


def grid_ms(size: int) -> tuple[float, float, float]:
    rng = np.random.default_rng(7)
    data = rng.choice(np.array([-1, 0, 100], np.int8), size=(size, size), p=[0.2, 0.7, 0.1])
    grid = GridMessage(data.astype(np.int8), 0.05, Pose3.planar(-10.0, -10.0, 0.0))
    started = time.perf_counter()
    payload = codec.encode_grid(Distro.JAZZY, grid)
    encoded = time.perf_counter()
    decoded = codec.decode_grid(Distro.JAZZY, payload)
    decoded_at = time.perf_counter()
    to_planner_grid(decoded)
    converted = time.perf_counter()
    return (encoded - started) * 1e3, (decoded_at - encoded) * 1e3, (converted - decoded_at) * 1e3


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--goals", type=int, default=200)
    args = parser.parse_args()
    lines = [
        "## Nav2 wire contract and fake Nav2 (`benchmarks/bench_nav2_wire.py`)",
        "",
        f"Machine: {machine()}; load average before: {load_average()}; runs: {args.runs}, "
        f"goals per run: {args.goals}; map {MAP.name}; distro jazzy.",
        "",
        "| measure | median of runs | each run | target |",
        "|---|---|---|---|",
    ]
    for flavour in (Flavour.ROS2DDS, Flavour.RMW_ZENOH):
        runs = [goal_round_trips(flavour, args.goals) for _ in range(args.runs)]
        medians = [statistics.median(run) * 1e3 for run in runs]
        p99s = [percentile(run, 99) * 1e3 for run in runs]
        lines.append(
            f"| goal -> accepted, {flavour.value}: median / p99 [ms] | "
            f"{statistics.median(medians):.2f} / {statistics.median(p99s):.2f} | "
            + ", ".join(f"{m:.2f}/{p:.2f}" for m, p in zip(medians, p99s, strict=True))
            + " | p99 < 5 ms |"
        )
    decode = [feedback_decode_us(20_000) for _ in range(args.runs)]
    share = statistics.median(decode) * 100 / 1e6 * 100
    lines.append(
        f"| feedback decode [us/msg] (100 Hz = % of a core) | {statistics.median(decode):.1f} "
        f"({share:.2f} %) | " + ", ".join(f"{d:.1f}" for d in decode) + " | < 3 % of a core |"
    )
    grids = [grid_ms(4000) for _ in range(args.runs)]
    for index, name in enumerate(("encode", "decode", "to planner grid")):
        values = [g[index] for g in grids]
        target = "< 50 ms" if name == "decode" else ""
        lines.append(
            f"| OccupancyGrid 4000 x 4000 {name} [ms] | {statistics.median(values):.1f} | "
            + ", ".join(f"{v:.1f}" for v in values)
            + f" | {target} |"
        )
    lines += [
        "",
        "Goal round trip: query, the fake's decode, goal-table update and world accept, reply "
        "encode, both ways over a unix socket between two processes (planning and the status "
        "publish run on the fake's loop, off the reply's path, as in Nav2). The machine is "
        "shared: see the load average; p99 follows it.",
    ]
    write_section("nav2_wire", lines)
    return 0


if __name__ == "__main__":
    sys.exit(main())
