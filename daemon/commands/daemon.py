"""``fare-patrol daemon --config F``: run the patrol service until SIGTERM/SIGINT (systemd's entry).

Exit codes: 0 after a clean stop, 2 for a bad config, 1 when the service cannot start.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from pathlib import Path

from fare_patrol.daemon.config import ConfigError, load_config
from fare_patrol.daemon.service.service import PatrolService
from fare_patrol.daemon.service.startup import ServiceError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, type=Path, help="daemon YAML config file")
    parser.add_argument(
        "--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"]
    )


def run(args: argparse.Namespace) -> int:
    """Run the daemon until SIGTERM/SIGINT; 0 on a clean stop, 2 on a bad config, 1 otherwise."""
    logging.basicConfig(
        level=getattr(logging, args.log_level), format="%(levelname)s %(name)s: %(message)s"
    )
    try:
        config = load_config(args.config)
    except ConfigError as error:
        print(f"fare-patrol daemon: {error}", file=sys.stderr)
        return 2
    service = PatrolService(config)

    def on_signal(signum: int, _frame: object) -> None:
        service.request_stop()  # only a flag: the loop notices within one tick

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        try:
            service.start()
        except ServiceError as error:
            print(f"fare-patrol daemon: {error}", file=sys.stderr)
            service.stop()
            return 1
        service.run()
        return 0
    finally:
        service.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
