"""daemon.service.memory_budget: the planner's peak estimate and the memory left for it, read
from /proc and /sys trees laid out as the kernel does (cgroup v1 and v2, RLIMIT_AS)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fare_patrol.daemon.service.memory_budget import (
    Available,
    PlanningMemoryError,
    available_bytes,
    check_memory_for,
    planning_peak_bytes,
)
from fare_patrol.planner.grid import FREE, OCCUPIED, OccupancyGrid

MIB = 2**20
UNLIMITED_V1 = "9223372036854771712"


def _tree(
    root: Path,
    *,
    meminfo_kib: int | None = 8_000_000,
    cgroup: str = "0::/\n",
    files: dict[str, str] | None = None,
    address_limit: str = "unlimited",
    vmsize_kib: int = 1_000_000,
) -> tuple[Path, Path]:
    proc, sys_fs = root / "proc", root / "sys" / "fs"
    (proc / "self").mkdir(parents=True)
    if meminfo_kib is not None:
        lines = ["MemTotal:       16000000 kB", f"MemAvailable:   {meminfo_kib} kB"]
        (proc / "meminfo").write_text("\n".join(lines) + "\n")
    (proc / "self" / "cgroup").write_text(cgroup)
    (proc / "self" / "limits").write_text(
        "Limit                     Soft Limit           Hard Limit           Units     \n"
        "Max stack size            8388608              unlimited            bytes     \n"
        f"Max address space         {address_limit:<20} {address_limit:<20} bytes     \n"
    )
    (proc / "self" / "status").write_text(
        f"Name:\tpython\nVmPeak:\t 2000 kB\nVmSize:\t {vmsize_kib} kB\n"
    )
    for relative, text in (files or {}).items():
        path = sys_fs / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return proc, sys_fs


def test_mem_available_when_nothing_else_limits(tmp_path: Path) -> None:
    proc, sys_fs = _tree(tmp_path)
    assert available_bytes(proc, sys_fs) == Available(8_000_000 * 1024, "MemAvailable")


def test_a_cgroup_v2_limit_counts_usage_less_inactive_file_cache(tmp_path: Path) -> None:
    unit = "cgroup/system.slice/fare-patrol.service"
    files = {
        f"{unit}/memory.max": str(2048 * MIB),
        f"{unit}/memory.current": str(1024 * MIB),
        f"{unit}/memory.stat": f"anon 1\ninactive_file {512 * MIB}\n",
    }
    proc, sys_fs = _tree(tmp_path, cgroup="0::/system.slice/fare-patrol.service\n", files=files)
    room = available_bytes(proc, sys_fs)
    assert room.bytes == 1536 * MIB and "cgroup" in room.limited_by


def test_cgroup_v1_without_a_limit_and_v2_max_set_no_limit(tmp_path: Path) -> None:
    files = {
        "cgroup/memory/job/memory.limit_in_bytes": UNLIMITED_V1,
        "cgroup/memory/job/memory.usage_in_bytes": str(100 * MIB),
        "cgroup/unified/memory.max": "max",
    }
    proc, sys_fs = _tree(tmp_path, cgroup="4:memory:/job\n0::/\n", files=files)
    assert available_bytes(proc, sys_fs).limited_by == "MemAvailable"


def test_a_cgroup_v1_limit(tmp_path: Path) -> None:
    files = {
        "cgroup/memory/job/memory.limit_in_bytes": str(1024 * MIB),
        "cgroup/memory/job/memory.usage_in_bytes": str(300 * MIB),
        "cgroup/memory/job/memory.stat": f"cache 5\ntotal_inactive_file {100 * MIB}\n",
    }
    proc, sys_fs = _tree(tmp_path, cgroup="9:cpu:/\n4:memory:/job\n", files=files)
    assert available_bytes(proc, sys_fs).bytes == 824 * MIB


def test_the_address_space_limit_counts_what_is_mapped_already(tmp_path: Path) -> None:
    proc, sys_fs = _tree(tmp_path, address_limit=str(3 * 1024 * MIB), vmsize_kib=1024 * 1024)
    room = available_bytes(proc, sys_fs)
    assert room.bytes == 2 * 1024 * MIB and "RLIMIT_AS" in room.limited_by


def test_nothing_readable_means_no_limit(tmp_path: Path) -> None:
    proc, sys_fs = _tree(tmp_path, meminfo_kib=None)
    assert available_bytes(proc, sys_fs).bytes > 2**60


@pytest.mark.parametrize(
    ("cells", "free_m2", "measured_mb"),
    [
        (250_000, 158.0, 187),  # house (../shared/maps)
        (480_000, 925.0, 1122),  # the bundled yard with a 2.5 m range
        (1_000_000, 2063.0, 1276),  # a 50 m sitegen site
        (16_000_000, 33_900.0, 3276),  # the 4000 x 4000 site
    ],
)
def test_the_estimate_is_above_the_measured_peaks(
    cells: int, free_m2: float, measured_mb: int
) -> None:
    assert planning_peak_bytes(cells, free_m2) > measured_mb * MIB


def test_a_map_that_does_not_fit_is_refused_with_one_line() -> None:
    occupancy = np.full((2000, 3000), FREE, np.int8)
    occupancy[0, :] = OCCUPIED
    grid = OccupancyGrid(occupancy, 0.05)
    needed = planning_peak_bytes(6_000_000, 15_000.0)
    check_memory_for(grid, Available(needed + MIB, "MemAvailable"))  # fits: no error
    with pytest.raises(PlanningMemoryError) as caught:
        check_memory_for(grid, Available(needed - MIB, "MemAvailable"))
    text = str(caught.value)
    assert "\n" not in text
    assert text.startswith("3000 x 2000 cells (6.0 M) would need ~") and "GiB to plan" in text
    assert "limited by MemAvailable" in text
