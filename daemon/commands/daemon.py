"""``fare-patrol daemon --config F``: run the patrol service until SIGTERM/SIGINT (systemd's entry).

Exit codes: 0 after a clean stop (also when SIGTERM/SIGINT came during start-up planning: the
planner worker is killed and nothing is left behind), 2 for a bad config (the YAML and its
``zenoh`` section, checked before anything is planned), 1 when the service cannot start.

Signals: the handlers, installed before anything else, only set a flag (uvicorn style). The
start-up plan polls it (the service hands its stop flag to its ``Replanner``, whose
``plan_now`` kills the worker when it is set) and the loop notices it within one tick, so a
stop takes at most about ``stop_timeout_s`` even while a large map is being planned.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from pathlib import Path
from types import FrameType

from fare_patrol.daemon.config import ConfigError, DaemonConfig, load_config
from fare_patrol.daemon.service.service import PatrolService
from fare_patrol.daemon.service.startup import ServiceError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, type=Path, help="daemon YAML config file")
    parser.add_argument(
        "--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"]
    )


def check_config(path: Path) -> DaemonConfig:
    """Load the config and build its Zenoh session config (no session is opened), so every
    refusal comes before planning; raises ``ConfigError`` (one line)."""
    from fare_patrol.daemon.bus.zenoh_config import ZenohConfigError, build_config

    config = load_config(path)
    try:
        build_config(config.zenoh_settings())
    except ZenohConfigError as error:
        raise ConfigError(str(config.source), "zenoh", str(error)) from None
    return config


def run(args: argparse.Namespace) -> int:
    """Run the daemon until SIGTERM/SIGINT; 0 on a clean stop, 2 on a bad config, 1 otherwise."""
    stop = threading.Event()
    holder: list[PatrolService] = []

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stop.set()  # only flags: the start-up plan and the loop notice within one tick
        for service in holder:
            service.request_stop()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        return _serve(args, stop, holder)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _serve(args: argparse.Namespace, stop: threading.Event, holder: list[PatrolService]) -> int:
    logging.basicConfig(
        level=getattr(logging, args.log_level), format="%(levelname)s %(name)s: %(message)s"
    )
    try:
        config = check_config(args.config)
    except ConfigError as error:
        print(f"fare-patrol daemon: {error}", file=sys.stderr)
        return 2
    service = PatrolService(config)
    holder.append(service)
    if stop.is_set():  # a signal came while the config was read
        service.request_stop()
    try:
        try:
            service.start()
        except ServiceError as error:
            if stop.is_set():
                print("fare-patrol daemon: stopped during start-up", file=sys.stderr)
                return 0
            print(f"fare-patrol daemon: {error}", file=sys.stderr)
            return 1
        service.run()
        return 0
    finally:
        service.stop()
