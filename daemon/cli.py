"""The ``fare-patrol`` command: one sub-command per job, each in the module that owns it.

Every sub-command module exposes ``add_arguments(parser)`` and ``run(args) -> int``; this
module only dispatches (imports are lazy, so ``fare-patrol plan`` never loads Zenoh).
Expected failures print one line on stderr and exit non-zero; they never show a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

COMMANDS: dict[str, str] = {
    "plan": "plan a patrol loop from a ROS map (plan.json, PNG, metrics)",
    "sim": "run the kinematic simulator as a motion bridge over Zenoh",
    "daemon": "run the patrol daemon (systemd service entry point)",
    "demo": "daemon + simulator over real Zenoh on the bundled map",
    "monitor": "live terminal view of patrolling robots over Zenoh",
    "report": "report (markdown, PNGs, JSON) from recorded MCAP files",
    "init-robot": "write a robot's config, Zenoh configs and systemd unit from the package",
}
"""Sub-command -> its help; the command lives in ``fare_patrol.daemon.commands.<name>``
(``-`` in a name is ``_`` in the module's)."""


class _Version(argparse.Action):
    """``--version``, looked up only when asked for (the metadata lookup costs milliseconds)."""

    def __init__(self, option_strings: list[str], dest: str, **kwargs: object) -> None:
        super().__init__(option_strings, dest, nargs=0, help=str(kwargs.get("help", "")))

    def __call__(self, parser: argparse.ArgumentParser, *_args: object, **_kw: object) -> None:
        from fare_patrol.daemon.resources import version

        print(f"fare-patrol {version()}")
        parser.exit()


def main(argv: Sequence[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="fare-patrol", description="Fast-revisit camera patrol.")
    parser.add_argument("--version", action=_Version, help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    chosen = args_list[0] if args_list else None
    for name, help_text in COMMANDS.items():
        module_name = f"fare_patrol.daemon.commands.{name.replace('-', '_')}"
        command_parser = sub.add_parser(name, help=help_text, description=help_text)
        command_parser.set_defaults(_module=module_name)
        if name == chosen:
            importlib.import_module(module_name).add_arguments(command_parser)
    args = parser.parse_args(args_list)
    module = importlib.import_module(args._module)
    try:
        return int(module.run(args))
    except KeyboardInterrupt:
        print("fare-patrol: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
