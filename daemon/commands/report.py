"""``fare-patrol report LOG.mcap ...``: report.md, PNGs and (``--json``) report.json.

Exit codes: 0 when written (a salvaged file is named on stderr), 2 for a log that is not a
readable fare-patrol MCAP, 1 for an output problem.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fare_patrol.daemon.recording.logread import LogFormatError
from fare_patrol.daemon.report.analyse import (
    DEFAULT_GAP_FACTOR,
    DEFAULT_SAMPLE_STEP_M,
    DEFAULT_STALL_MIN_S,
    build_report,
)
from fare_patrol.daemon.report.markdown import write_report


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("logs", nargs="+", type=Path, metavar="LOG.mcap", help="MCAP file(s)")
    parser.add_argument("--out", type=Path, default=Path("report"), help="output directory")
    parser.add_argument("--json", action="store_true", help="also write report.json")
    parser.add_argument(
        "--gap-factor",
        type=float,
        default=DEFAULT_GAP_FACTOR,
        help="a pose gap is a stamp step > this x the nominal period (default %(default)s)",
    )
    parser.add_argument(
        "--stall-min-s",
        type=float,
        default=DEFAULT_STALL_MIN_S,
        help="shortest standstill with a goal outstanding reported as a stall",
    )
    parser.add_argument(
        "--sample-step-m",
        type=float,
        default=DEFAULT_SAMPLE_STEP_M,
        help="evaluate the sensor model every this much motion (default %(default)s m)",
    )


def run(args: argparse.Namespace) -> int:
    try:
        report, data, arrays = build_report(
            args.logs,
            gap_factor=args.gap_factor,
            stall_min_s=args.stall_min_s,
            sample_step_m=args.sample_step_m,
        )
        written = write_report(report, data, arrays, args.out, write_json=args.json)
    except LogFormatError as error:
        print(f"fare-patrol report: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(
            f"fare-patrol report: {error.filename or args.out}: {error.strerror}", file=sys.stderr
        )
        return 1
    for line in report.files:
        if not line["complete"]:
            print(f"fare-patrol report: {line['summary']}", file=sys.stderr)
    print(f"wrote {', '.join(str(path) for path in written)}")
    return 0
