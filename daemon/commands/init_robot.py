"""``fare-patrol init-robot [--prefix /etc/fare-patrol] [--force]``: a robot's files from the
installed package, so a robot needs no checkout.

Writes into PREFIX: ``robot.yaml`` (the example robot config: edit ``map`` and ``zenoh``),
``zenoh/`` (the loopback router and client configs, the secure router and client with ACLs,
``credentials.example.txt``), ``fare-patrol.service`` (the systemd unit, to install with the
printed command) and ``foxglove-layout.json`` (a viewer layout). Existing files are kept
unless ``--force``; the command lists what it wrote and what to do next. Exit 0, or 2 when
a file exists (without ``--force``) or PREFIX cannot be written.
"""

from __future__ import annotations

import argparse
import sys
from importlib.abc import Traversable
from pathlib import Path

from fare_patrol.daemon import resources

DEFAULT_PREFIX = Path("/etc/fare-patrol")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--prefix",
        type=Path,
        default=DEFAULT_PREFIX,
        help=f"where to write (default {DEFAULT_PREFIX})",
    )
    parser.add_argument("--force", action="store_true", help="overwrite files that exist")


def files_to_write(prefix: Path) -> list[tuple[Traversable, Path]]:
    """``(shipped file, target)`` for everything init-robot writes."""
    configs = resources.configs()
    zenoh = configs / "zenoh"
    pairs: list[tuple[Traversable, Path]] = [
        (configs / resources.ROBOT_CONFIG, prefix / "robot.yaml"),
        (configs / resources.FOXGLOVE_LAYOUT, prefix / "foxglove-layout.json"),
        (resources.systemd() / resources.UNIT, prefix / resources.UNIT),
    ]
    pairs += [
        (item, prefix / "zenoh" / item.name)
        for item in sorted(zenoh.iterdir(), key=lambda item: item.name)
        if item.name.endswith((".json5", ".txt"))
    ]
    return pairs


def run(args: argparse.Namespace) -> int:
    prefix: Path = args.prefix
    pairs = files_to_write(prefix)
    existing = [target for _, target in pairs if target.exists()]
    if existing and not args.force:
        names = ", ".join(str(target) for target in existing)
        print(
            f"fare-patrol init-robot: {names}: exists (use --force to overwrite)", file=sys.stderr
        )
        return 2
    try:
        for source, target in pairs:
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(source.read_bytes())
            print(f"wrote {target}")
    except OSError as error:
        print(
            f"fare-patrol init-robot: {error.filename or prefix}: {error.strerror}", file=sys.stderr
        )
        return 2
    print(
        "next: edit robot.yaml (map, zenoh), then\n"
        f"  install -Dm644 {prefix / resources.UNIT} /etc/systemd/system/{resources.UNIT}\n"
        "  systemctl daemon-reload && systemctl enable --now fare-patrol"
    )
    return 0
