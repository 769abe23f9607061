"""Import-layering check (run by ``make check`` inside ``make test``): DESIGN.md's directions.

Rules are about folders (packages) of the ``fare_patrol`` namespace; every import counts,
including the lazy ones inside functions (only ``if TYPE_CHECKING:`` blocks are left out):

* ``planner/`` imports nothing of ``daemon`` or ``sim``, and never zenoh, mcap, apscheduler,
  pydantic, foxglove or threads.
* ``sim/`` imports of ``daemon`` only the wire contract, ``daemon/protocol/``.
* only ``daemon/commands/`` imports ``sim`` (the commands that start the simulator).
* code imports the namespace (``fare_patrol.daemon...``), never a bare ``daemon``, ``planner``
  or ``sim``.
* no import cycle: neither between modules nor between packages (a package's own modules,
  without its sub-packages, are one node).
* tests import shared helpers from ``tests/helpers/`` only, never another test module.

Prints one line per violation (``file:line: what``) and exits 1 if there is any.
"""

from __future__ import annotations

import ast
import sys
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
NAMESPACE = "fare_patrol"
TOP_PACKAGES = ("planner", "sim", "daemon")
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
WIRE_CONTRACT = "daemon.protocol"
SIM_IMPORTERS = "daemon.commands"


def _type_checking_lines(tree: ast.AST) -> set[int]:
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for child in node.body:
                lines.update(range(child.lineno, (child.end_lineno or child.lineno) + 1))
    return lines


def imports(path: Path) -> list[tuple[int, str]]:
    """``(line, dotted name)`` of every import in ``path`` (``from a import b`` gives ``a``
    and ``a.b``), outside ``TYPE_CHECKING`` blocks."""
    tree = ast.parse(path.read_text(), filename=str(path))
    skip = _type_checking_lines(tree)
    found: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if getattr(node, "lineno", 0) in skip:
            continue
        if isinstance(node, ast.Import):
            found.extend((node.lineno, alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.lineno, node.module))
            found.extend((node.lineno, f"{node.module}.{alias.name}") for alias in node.names)
    return found


def _sources() -> Iterator[tuple[Path, str]]:
    """Every source file with its module name inside the namespace (``daemon.bus.zenoh``)."""
    for package in TOP_PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            yield path, ".".join(parts)


def _within(name: str, package: str) -> bool:
    return name == package or name.startswith(package + ".")


def _rule_problems(rel: str, module: str, line: int, name: str) -> list[str]:
    top = name.split(".")[0]
    problems = []
    if module.startswith("planner") and top in PLANNER_FORBIDDEN:
        problems.append(f"{rel}:{line}: planner must not import {name}")
    wire = _within(name, WIRE_CONTRACT) or name == "daemon"
    if module.startswith("sim") and top == "daemon" and not wire:
        problems.append(f"{rel}:{line}: sim may import only {WIRE_CONTRACT}, not {name}")
    if module.startswith("daemon") and top == "sim" and not _within(module, SIM_IMPORTERS):
        problems.append(f"{rel}:{line}: only {SIM_IMPORTERS} may import sim ({name})")
    return problems


def _graph() -> tuple[dict[str, set[str]], list[str]]:
    """Module import graph inside the namespace, and the rule violations found on the way."""
    modules = dict((module, path) for path, module in _sources())
    graph: dict[str, set[str]] = {module: set() for module in modules}
    problems: list[str] = []
    for module, path in modules.items():
        rel = path.relative_to(ROOT).as_posix()
        for line, full_name in imports(path):
            if full_name.split(".")[0] in TOP_PACKAGES:
                problems.append(f"{rel}:{line}: import {NAMESPACE}.{full_name}, not {full_name}")
                continue
            if not full_name.startswith(NAMESPACE + "."):
                problems.extend(_rule_problems(rel, module, line, full_name))
                continue
            name = full_name.removeprefix(NAMESPACE + ".")
            problems.extend(_rule_problems(rel, module, line, name))
            target = name
            while target and target not in modules:
                target = target.rpartition(".")[0]
            if target and target != module and not _within(module, target):
                graph[module].add(target)
    return graph, problems


def _package_of(module: str, packages: set[str]) -> str:
    return module if module in packages else module.rpartition(".")[0]


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    found: list[list[str]] = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            advanced = False
            for child in children:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                    advanced = True
                    break
                if child in on_stack:
                    low[node] = min(low[node], index[child])
            if advanced:
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def package_graph(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """The module graph collapsed to packages (a package's own modules are one node)."""
    packages = {
        module.rpartition(".")[0] if not (ROOT / module.replace(".", "/")).is_dir() else module
        for module in graph
    }
    collapsed: dict[str, set[str]] = {package: set() for package in packages}
    for module, targets in graph.items():
        source = _package_of(module, packages)
        for target in targets:
            destination = _package_of(target, packages)
            if destination != source:
                collapsed.setdefault(source, set()).add(destination)
    return collapsed


def _test_problems() -> list[str]:
    problems: list[str] = []
    for path in sorted((ROOT / "tests").rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        for line, name in imports(path):
            if _within(name, "tests") and not _within(name, "tests.helpers") and name != "tests":
                problems.append(f"{rel}:{line}: import test helpers from tests.helpers, not {name}")
    return problems


def violations() -> list[str]:
    graph, problems = _graph()
    problems += _test_problems()
    for component in cycles(graph):
        problems.append(f"import cycle between modules: {' <-> '.join(component)}")
    for component in cycles(package_graph(graph)):
        problems.append(f"import cycle between packages: {' <-> '.join(component)}")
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
