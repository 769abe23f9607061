"""Run every benchmark script and assemble benchmarks/RESULTS.md from benchmarks/results/*.md.

Each ``bench_*.py`` writes its own section to ``benchmarks/results/<name>.md`` (machine,
options, seed, medians). ``--assemble-only`` skips running and just rebuilds RESULTS.md.
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import sys
from datetime import UTC, datetime
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from benchmarks._common import RESULTS_DIR, machine  # noqa: E402

ORDER = [
    "planner",
    "zones",
    "visibility",
    "bridge",
    "daemon",
    "recorder",
    "report",
    "soak",
    "nav2_wire",
    "nav2_bridge",
]


def assemble() -> Path:
    sections = sorted(
        RESULTS_DIR.glob("*.md"),
        key=lambda p: (ORDER.index(p.stem) if p.stem in ORDER else 99, p.stem),
    )
    lines = [
        "# Benchmark results",
        "",
        "Written by `benchmarks/run_all.py` from the sections each `benchmarks/bench_*.py` writes",
        "into `benchmarks/results/`. The machine is a shared, noisy 2-core VM: figures are medians",
        "of several runs, and comparisons are ratios measured in the same run.",
        "",
        f"Assembled {datetime.now(UTC).strftime('%Y-%m-%d %H:%M UTC')} "
        f"on: {machine(platform.system())}",
        "",
    ]
    for section in sections:
        lines.append(section.read_text().rstrip())
        lines.append("")
    out = HERE / "RESULTS.md"
    out.write_text("\n".join(lines))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--assemble-only", action="store_true")
    parser.add_argument("--only", nargs="*", default=None, help="bench names, e.g. planner bridge")
    args = parser.parse_args()
    status = 0
    if not args.assemble_only:
        for script in sorted(HERE.glob("bench_*.py")):
            name = script.stem.removeprefix("bench_")
            if args.only and name not in args.only:
                continue
            print(f"== {script.name}", flush=True)
            status |= subprocess.call([sys.executable, str(script)])
    print(f"wrote {assemble()}")
    return status


if __name__ == "__main__":
    sys.exit(main())
