"""``fare-patrol sim``: the kinematic simulator as a standalone motion bridge over Zenoh.

``fare-patrol sim --map MAP.yaml [--robot-id sim] [--time-scale 10] [--zenoh-config F]
[--listen ENDPOINT] [--connect ENDPOINT] [--faults FAULTS.yaml]`` loads the map, opens a Zenoh
session (``daemon.zenoh_config`` rules: loopback only, no multicast scouting), starts
``sim.bridge.SimBridge`` and runs until SIGINT or SIGTERM (the handlers, installed before
anything is loaded, only set a flag; a signal during start-up ends it cleanly too, exit 0).
Without ``--zenoh-config`` the session is a peer listening on ``--listen`` (default
``tcp/127.0.0.1:7448``). It prints one ``ready`` line on stdout once its token is declared.
Bad input (map, config, faults, start pose) is one line on stderr and exit code 2.

``--face nav2-ros2dds | nav2-rmw-zenoh`` runs the fake Nav2 (``sim.nav2.FakeNav2``) instead:
NavigateToPose, ``/amcl_pose``, ``/tf``, ``/map`` and ``/clock`` as zenoh-bridge-ros2dds or
rmw_zenoh put them on the wire (``--distro``, ``--namespace``, ``--domain-id``,
``--feedback-rate``); its session has timestamping on (cached, transient-local publishers).
"""

from __future__ import annotations

import argparse
import gc
import signal
import sys
import threading
from collections.abc import Callable
from dataclasses import replace
from types import FrameType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from fare_patrol.daemon.bus.zenoh import ZenohBus
    from fare_patrol.planner.grid import OccupancyGrid
    from fare_patrol.sim.bridge import SimConfig
    from fare_patrol.sim.nav2 import FakeNav2

DEFAULT_LISTEN = "tcp/127.0.0.1:7448"
FACES = ("fare", "nav2-ros2dds", "nav2-rmw-zenoh")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--map", required=True, help="ROS map_server YAML of the map to drive on")
    parser.add_argument(
        "--robot-id",
        default="sim",
        help="robot id in fare/<id>/... (default sim: no daemon config uses it by accident)",
    )
    parser.add_argument(
        "--time-scale", type=float, default=1.0, help="sim seconds per wall second (1 to 50+)"
    )
    parser.add_argument("--zenoh-config", help="Zenoh json5 file (configs/zenoh/*.json5)")
    parser.add_argument(
        "--listen",
        action="append",
        help=f"listen endpoint (repeatable; default {DEFAULT_LISTEN} without --zenoh-config)",
    )
    parser.add_argument("--connect", action="append", help="connect endpoint (repeatable)")
    parser.add_argument(
        "--mode", choices=("peer", "client", "router"), help="Zenoh mode (overrides the file)"
    )
    parser.add_argument("--faults", help="fault injection YAML (configs/sim_faults.example.yaml)")
    parser.add_argument("--pose-rate", type=float, default=20.0, help="pose rate [Hz sim time]")
    parser.add_argument("--radius", type=float, default=0.15, help="robot radius [m]")
    parser.add_argument(
        "--start", type=float, nargs=3, metavar=("X", "Y", "YAW"), help="start pose [m m rad]"
    )
    parser.add_argument(
        "--face", choices=FACES, default="fare", help="wire face: fare (default) or a fake Nav2"
    )
    parser.add_argument(
        "--distro", choices=("humble", "jazzy", "kilted"), default="jazzy", help="Nav2 distro"
    )
    parser.add_argument("--namespace", default="/", help="ROS namespace of the Nav2 nodes")
    parser.add_argument("--domain-id", type=int, default=0, help="ROS domain id (rmw_zenoh)")
    parser.add_argument(
        "--feedback-rate", type=float, default=10.0, help="Nav2 feedback rate [Hz sim time]"
    )


def _fail(message: str) -> int:
    print(f"fare-patrol sim: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    """The simulator until SIGINT/SIGTERM (exit 0); 2 on bad input."""
    stop = threading.Event()

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        return _simulate(args, stop)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _simulate(args: argparse.Namespace, stop: threading.Event) -> int:
    import zenoh

    from fare_patrol.daemon.bus.zenoh import ZenohBus
    from fare_patrol.daemon.bus.zenoh_config import (
        ZenohConfigError,
        ZenohSettings,
        build_config,
        zenoh_error_text,
    )
    from fare_patrol.planner.errors import PlanningError
    from fare_patrol.planner.grid import Pose
    from fare_patrol.planner.map_io import load_map
    from fare_patrol.sim.bridge import SimBridge, SimConfig
    from fare_patrol.sim.faults import FaultConfigError, SimFaults, load_faults

    try:
        grid = load_map(args.map)
        faults = load_faults(args.faults) if args.faults else SimFaults()
        if args.zenoh_config:
            settings = ZenohSettings(file=args.zenoh_config)
        else:
            settings = ZenohSettings(mode="peer", listen=(DEFAULT_LISTEN,), connect=())
        settings = settings.with_overrides(
            mode=args.mode,
            listen=tuple(args.listen) if args.listen else None,
            connect=tuple(args.connect) if args.connect else None,
        )
        if args.face != "fare":  # cached (transient-local) publishers need timestamps
            settings = replace(settings, options={**settings.options, "timestamping/enabled": True})
        zconfig = build_config(settings)
        start = Pose(*args.start) if args.start else None
        config = SimConfig(
            time_scale=args.time_scale,
            pose_rate_hz=args.pose_rate,
            robot_radius_m=args.radius,
            start=start,
            faults=faults,
        )
    except (PlanningError, ZenohConfigError, FaultConfigError, ValueError) as error:
        return _fail(" ".join(str(error).split()))

    def open_bus() -> ZenohBus:
        return ZenohBus.open(zconfig)

    try:
        bus = open_bus()
    except zenoh.ZError as error:
        return _fail(f"cannot open the Zenoh session: {zenoh_error_text(error)}")
    try:
        if args.face == "fare":
            bridge: Any = SimBridge(bus, grid, args.robot_id, config, bus_factory=open_bus)
        else:
            bridge = _fake_nav2(args, bus, grid, config, open_bus)
    except (PlanningError, ValueError) as error:
        bus.close()
        return _fail(" ".join(str(error).split()))

    # this process is a latency-sensitive bridge: a bus callback waiting for the GIL while
    # the sim loop runs Python would otherwise wait up to the default 5 ms switch interval
    sys.setswitchinterval(0.0005)
    # everything loaded so far (map, graph, libraries: ~54k objects) lives for the whole run:
    # keep it out of the cyclic collector, whose full pass over it took 23 ms here
    gc.collect()
    gc.freeze()
    if stop.is_set():  # a signal came while loading
        bus.close()
        return 0
    try:
        bridge.start()
        pose = bridge.state
        face = "" if args.face == "fare" else f" face={args.face} distro={args.distro}"
        print(
            f"fare-patrol sim: ready robot={args.robot_id} map={args.map} "
            f"time_scale={config.time_scale:g} start=({pose.x_m:.2f}, {pose.y_m:.2f}, "
            f"{pose.yaw_rad:.2f}) zid={bus.zid}{face}",
            flush=True,
        )
        while not stop.wait(0.5):
            pass
    finally:
        bridge.stop()
    stats = bridge.stats()
    goals = stats.get("goals_received", stats.get("goals_accepted", 0))
    print(
        f"fare-patrol sim: stopped at sim t={stats['sim_time_s']:.1f} s, {goals} goals", flush=True
    )
    return 0


def _fake_nav2(
    args: argparse.Namespace,
    bus: ZenohBus,
    grid: OccupancyGrid,
    config: SimConfig,
    open_bus: Callable[[], ZenohBus],
) -> FakeNav2:
    """The fake Nav2 of ``--face`` with the simulator settings of ``config`` (typed, so mypy
    checks that ``ZenohBus`` satisfies the fake's ``Nav2Bus`` protocol)."""
    from fare_patrol.daemon.protocol.ros2 import Distro, Flavour
    from fare_patrol.sim.nav2 import FakeNav2, Nav2SimConfig

    flavour = Flavour.ROS2DDS if args.face == "nav2-ros2dds" else Flavour.RMW_ZENOH
    nav2_config = Nav2SimConfig(
        flavour=flavour,
        distro=Distro(args.distro),
        namespace=args.namespace,
        domain_id=args.domain_id,
        time_scale=config.time_scale,
        dt_s=min(config.dt_s, 1.0 / args.feedback_rate) if args.feedback_rate > 0 else config.dt_s,
        feedback_rate_hz=args.feedback_rate,
        robot_radius_m=config.robot_radius_m,
        start=config.start,
        blocked=tuple(config.faults.blocked),
    )
    return FakeNav2(bus, grid, nav2_config, bus_factory=open_bus)
