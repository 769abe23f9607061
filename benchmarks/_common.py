"""What every benchmark script shares: the machine line, timing medians, writing a section.

Each ``benchmarks/bench_*.py`` puts the repository root on ``sys.path`` and imports from here
(``from benchmarks._common import machine, ...``), so it runs both as
``python benchmarks/bench_x.py`` and as ``python -m benchmarks.bench_x``.

* ``machine(*extra)``: ``"<CPU model>, <n> cores, Python <x.y.z>"`` plus ``extra`` parts.
* ``load_average()``: the 1/5/15-minute load averages as ``"a / b / c"``.
* ``median_s(work, runs)``: wall seconds of ``runs`` calls of ``work``: (median, each run).
* ``percentile(values, q)``: the nearest-rank ``q``-th percentile (no interpolation).
* ``write_section(name, lines)``: ``benchmarks/results/<name>.md`` (what ``run_all.py``
  assembles into RESULTS.md), echoed to stdout.
"""

from __future__ import annotations

import math
import os
import platform
import statistics
import time
from collections.abc import Callable, Iterable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS_DIR = ROOT / "benchmarks" / "results"


def machine(*extra: str) -> str:
    """The CPU model (``/proc/cpuinfo``), core count and Python version, then ``extra``."""
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return ", ".join(
        [cpu, f"{os.cpu_count()} cores", f"Python {platform.python_version()}", *extra]
    )


def load_average() -> str:
    try:
        return " / ".join(f"{value:.1f}" for value in os.getloadavg())
    except OSError:
        return "unknown"


def median_s(work: Callable[[], object], runs: int) -> tuple[float, list[float]]:
    """Call ``work`` ``runs`` times; the median and every run's wall time [s]."""
    times = []
    for _ in range(runs):
        started = time.perf_counter()
        work()
        times.append(time.perf_counter() - started)
    return statistics.median(times), times


def percentile(values: Iterable[float], q: float) -> float:
    """The smallest value with at least ``q`` % of ``values`` at or below it."""
    ordered = sorted(values)
    index = min(len(ordered) - 1, max(0, math.ceil(q / 100.0 * len(ordered)) - 1))
    return ordered[index]


def write_section(name: str, lines: Iterable[str], *, echo: bool = True) -> Path:
    """Write ``benchmarks/results/<name>.md`` (one trailing newline); print it when ``echo``."""
    text = "\n".join(lines).rstrip("\n") + "\n"
    path = RESULTS_DIR / f"{name}.md"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    if echo:
        print(text, end="")
    return path
