"""Import-layering check (run by `make check`): the dependency directions of DESIGN.md.

* planner/ imports nothing of daemon/ or sim/, and never zenoh, mcap, apscheduler or threads.
* sim/ imports only daemon.protocol from daemon/.
* nothing imports sim/ except tests, benchmarks and the commands that start it
  (daemon/sim_command.py for `fare-patrol sim`, daemon/demo.py for `fare-patrol demo`).

Prints one line per violation (file:line: what) and exits 1 if there is any.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PLANNER_FORBIDDEN = {
    "daemon",
    "sim",
    "zenoh",
    "mcap",
    "apscheduler",
    "threading",
    "multiprocessing",
    "concurrent",
    "foxglove",
    "pydantic",
}
SIM_ALLOWED_DAEMON = {"daemon.protocol"}
SIM_IMPORTERS = {"daemon/cli.py", "daemon/demo.py", "daemon/sim_command.py"}


def imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.extend((node.lineno, alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.lineno, node.module))
            found.extend((node.lineno, f"{node.module}.{alias.name}") for alias in node.names)
    return found


def violations() -> list[str]:
    problems: list[str] = []
    for package in ("planner", "sim", "daemon"):
        for path in sorted((ROOT / package).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            for line, full_name in imports(path):
                if full_name.split(".")[0] in ("daemon", "planner", "sim"):
                    problems.append(f"{rel}:{line}: import fare_patrol.{full_name}, not {full_name}")
                    continue
                name = full_name.removeprefix("fare_patrol.")
                top = name.split(".")[0]
                if package == "planner" and top in PLANNER_FORBIDDEN:
                    problems.append(f"{rel}:{line}: planner must not import {name}")
                allowed = any(name == ok or name.startswith(ok + ".") for ok in SIM_ALLOWED_DAEMON)
                if package == "sim" and top == "daemon" and name != "daemon" and not allowed:
                    problems.append(
                        f"{rel}:{line}: sim may import only daemon.protocol, not {name}"
                    )
                if package == "daemon" and top == "sim" and rel not in SIM_IMPORTERS:
                    problems.append(
                        f"{rel}:{line}: only {sorted(SIM_IMPORTERS)} may import sim ({name})"
                    )
    return problems


def main() -> int:
    problems = violations()
    for problem in problems:
        print(problem)
    if problems:
        print(f"layering: {len(problems)} violation(s)")
        return 1
    print("layering: ok")
    return 0


if __name__ == "__main__":
    sys.exit(main())
