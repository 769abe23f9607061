"""``fare-patrol monitor``: the live terminal view of every robot's patrol (``daemon.monitor``).

``--once`` prints one plain snapshot and exits; otherwise a ``rich`` live table (a plain
snapshot per change when stdout is not a terminal) until ``--timeout-s`` or Ctrl-C.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from fare_patrol.daemon.monitor import MonitorState, attach, render_rich, render_text
from fare_patrol.daemon.protocol import Keys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot-id", default="*", help="robot to watch, or '*' for every robot")
    parser.add_argument("--zenoh-config", default=None, help="Zenoh json5 config file")
    parser.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="endpoint of the daemon (e.g. tcp/127.0.0.1:7447 or unixsock-stream/PATH); repeatable",
    )
    parser.add_argument("--once", action="store_true", help="print one snapshot and exit")
    parser.add_argument(
        "--timeout-s",
        type=float,
        default=None,
        help="--once: how long to wait for data (default 2 s); live: stop after this long",
    )


def _open_bus(args: argparse.Namespace) -> Any:
    from fare_patrol.daemon.bus.zenoh import ZenohBus
    from fare_patrol.daemon.bus.zenoh_config import ZenohSettings

    if args.connect:
        base = ZenohSettings(file=args.zenoh_config) if args.zenoh_config else ZenohSettings()
        settings = base.with_overrides(mode="peer", listen=(), connect=tuple(args.connect))
        return ZenohBus.open(settings)
    return ZenohBus.open(args.zenoh_config)


def _wait_once(state: MonitorState, robot_id: str, timeout_s: float) -> None:
    """Bounded wait until every known robot has a status (or the deadline)."""
    deadline = time.monotonic() + timeout_s
    settle = time.monotonic() + min(0.3, timeout_s)  # let liveliness history arrive
    while time.monotonic() < deadline:
        views = state.views()
        complete = views and all(v.status is not None or v.lost for v in views)
        if complete and time.monotonic() >= settle:
            break
        state.changed.wait(0.05)
        state.changed.clear()
    if robot_id != "*":
        state.mark_absent(robot_id)


def run(args: argparse.Namespace) -> int:
    from fare_patrol.daemon.bus.zenoh_config import ZenohConfigError

    try:
        Keys(args.robot_id)
    except ValueError as error:
        print(f"fare-patrol monitor: --robot-id: {error}", file=sys.stderr)
        return 2
    try:
        bus = _open_bus(args)
    except ZenohConfigError as error:
        print(f"fare-patrol monitor: {error}", file=sys.stderr)
        return 2
    except Exception as error:  # noqa: BLE001 - zenoh.ZError and friends: one line, no traceback
        print(
            f"fare-patrol monitor: cannot open Zenoh: {' '.join(str(error).split())}",
            file=sys.stderr,
        )
        return 1
    state = MonitorState()
    try:
        attach(bus, state, args.robot_id)
        if args.once:
            _wait_once(state, args.robot_id, 2.0 if args.timeout_s is None else args.timeout_s)
            sys.stdout.write(render_text(state))
            sys.stdout.flush()
            return 0
        return _live(state, args)
    finally:
        bus.close()


def _live(state: MonitorState, args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.live import Live

    console = Console()
    if not console.is_terminal:
        # not a TTY: print a plain snapshot whenever something changes, no ANSI
        deadline = None if args.timeout_s is None else time.monotonic() + args.timeout_s
        while deadline is None or time.monotonic() < deadline:
            if state.changed.wait(1.0):
                state.changed.clear()
                sys.stdout.write(render_text(state) + "\n")
                sys.stdout.flush()
        return 0
    deadline = None if args.timeout_s is None else time.monotonic() + args.timeout_s
    with Live(render_rich(state), console=console, refresh_per_second=4) as live:
        while deadline is None or time.monotonic() < deadline:
            state.changed.wait(0.25)
            state.changed.clear()
            live.update(render_rich(state))
    return 0
