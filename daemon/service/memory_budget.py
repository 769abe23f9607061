"""Will planning this map fit in memory? An estimate from the map's cells, against what this
process may still get.

The planner's peak resident memory grows with the map. ``planning_peak_bytes(cells,
free_m2)`` is an envelope over the peaks measured on the real maps (../shared/maps), the bundled
map and ``planner.sitegen`` sites of 50-200 m (0.25-16 M cells; docs/reliability.md, *Map size
and memory*)::

    PLAN_BASE_BYTES + PLAN_BYTES_PER_CELL * cells + PLAN_BYTES_PER_FREE_M2 * min(free_m2, cap)

The per-cell term (grids and per-cell arrays; 200 B/cell covers the 16 M-cell site's 3.3 GB)
dominates large maps; the free-floor term (candidates, footprints, selection: about 1 GB on a
900 m^2 yard with a 2.5 m sensor range) stops growing at ``PLAN_FREE_M2_CAP`` because the
candidate lattice is capped (``planner.candidates.MAX_LATTICE_POSITIONS``). The envelope is
7-135 % above every peak measured: it errs on the side of refusing.

``available_bytes()`` is the smallest of what the machine and the process's limits leave:

* ``MemAvailable`` of ``/proc/meminfo`` (the kernel's estimate of memory available to new
  work without swapping);
* the memory cgroup's limit minus its usage less reclaimable file cache (cgroup v2
  ``memory.max`` / ``memory.current``, v1 ``memory.limit_in_bytes`` /
  ``memory.usage_in_bytes``), e.g. systemd's ``MemoryMax=``;
* the address-space limit (``RLIMIT_AS``, ``ulimit -v``, systemd's ``LimitAS=``) minus the
  process's current ``VmSize``.

Everything is read from ``/proc`` and ``/sys`` (no syscalls a sandbox might filter, no
dependency); a source that cannot be read sets no limit. ``check_memory_for(grid, where)``
raises ``PlanningMemoryError`` with one line giving the map's size, the estimate and what is
available (the replanner adds the map's path).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fare_patrol.planner.grid import FREE, OccupancyGrid

PLAN_BASE_BYTES = 100 * 2**20
"""The worker before planning: interpreter, numpy, OpenCV, scipy (84 MB measured)."""
PLAN_BYTES_PER_CELL = 200
"""Peak bytes per map cell (the 4000 x 4000 site: 3276 MB measured, 196 B/cell)."""
PLAN_BYTES_PER_FREE_M2 = 1_150_000
"""Peak bytes per m^2 of free floor, up to ``PLAN_FREE_M2_CAP`` (the bundled yard with a
2.5 m range: 1122 MB measured for 925 m^2)."""
PLAN_FREE_M2_CAP = 1125.0
"""Free floor beyond which the candidate-bound memory stops growing [m^2]."""
_GIB = 2**30
_UNLIMITED = 2**62


class PlanningMemoryError(MemoryError):
    """Planning the map would need more memory than is available (one-line message)."""


@dataclass(frozen=True, slots=True)
class Available:
    """What is left for planning [bytes] and which limit gives it."""

    bytes: int
    limited_by: str


def planning_peak_bytes(cells: int, free_m2: float = PLAN_FREE_M2_CAP) -> int:
    """The planner's estimated peak resident memory for a map of ``cells`` cells with
    ``free_m2`` of free floor (default: the cap, i.e. the most) [bytes]."""
    floor_m2 = min(max(0.0, free_m2), PLAN_FREE_M2_CAP)
    return int(
        PLAN_BASE_BYTES + PLAN_BYTES_PER_CELL * max(0, cells) + PLAN_BYTES_PER_FREE_M2 * floor_m2
    )


def _read(path: str | Path) -> str | None:
    try:
        return Path(path).read_text(encoding="ascii", errors="replace")
    except OSError:
        return None


def _field_kib(text: str | None, name: str) -> int | None:
    """``Name:   1234 kB`` lines of /proc/meminfo and /proc/self/status, in bytes."""
    for line in (text or "").splitlines():
        key, _, rest = line.partition(":")
        if key.strip() == name:
            parts = rest.split()
            if parts and parts[0].isdigit():
                return int(parts[0]) * 1024
    return None


def _number(text: str | None) -> int | None:
    value = (text or "").strip()
    return int(value) if value.isdigit() else None


def _stat(text: str | None, name: str) -> int:
    for line in (text or "").splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[0] == name and parts[1].isdigit():
            return int(parts[1])
    return 0


def _cgroup_headroom(proc: Path, sys_fs: Path) -> int | None:
    """Limit - (usage - inactive file cache) of this process's memory cgroup, if limited."""
    for line in (_read(proc / "self" / "cgroup") or "").splitlines():
        hierarchy, _, rest = line.partition(":")
        controllers, _, group = rest.partition(":")
        if hierarchy == "0" and controllers == "":
            base = sys_fs / "cgroup" / group.lstrip("/")
            limit = _number(_read(base / "memory.max"))  # "max" (no limit) is not a number
            usage = _number(_read(base / "memory.current"))
            cache = _stat(_read(base / "memory.stat"), "inactive_file")
        elif "memory" in controllers.split(","):
            base = sys_fs / "cgroup" / "memory" / group.lstrip("/")
            limit = _number(_read(base / "memory.limit_in_bytes"))
            usage = _number(_read(base / "memory.usage_in_bytes"))
            cache = _stat(_read(base / "memory.stat"), "total_inactive_file")
        else:
            continue
        if limit is not None and usage is not None and limit < _UNLIMITED:
            return max(0, limit - max(0, usage - cache))
    return None


def _address_space_headroom(proc: Path) -> int | None:
    """RLIMIT_AS (soft) minus the current VmSize, when the limit is set."""
    for line in (_read(proc / "self" / "limits") or "").splitlines():
        if line.startswith("Max address space"):
            parts = line[len("Max address space") :].split()
            if parts and parts[0].isdigit():
                size = _field_kib(_read(proc / "self" / "status"), "VmSize") or 0
                return max(0, int(parts[0]) - size)
    return None


def available_bytes(proc: str | Path = "/proc", sys_fs: str | Path = "/sys/fs") -> Available:
    """The memory this process can still get for planning (see the module docstring)."""
    proc_path, sys_path = Path(proc), Path(sys_fs)
    candidates = [
        (_field_kib(_read(proc_path / "meminfo"), "MemAvailable"), "MemAvailable"),
        (_cgroup_headroom(proc_path, sys_path), "the memory cgroup's limit"),
        (_address_space_headroom(proc_path), "RLIMIT_AS, the address-space limit"),
    ]
    known = [(value, name) for value, name in candidates if value is not None]
    if not known:
        return Available(_UNLIMITED, "nothing (no limit could be read)")
    value, name = min(known)
    return Available(value, name)


def check_memory_for(grid: OccupancyGrid, available: Available | None = None) -> None:
    """Raise ``PlanningMemoryError`` when planning ``grid`` would not fit in memory."""
    cells = grid.rows * grid.cols
    free_m2 = float(np.count_nonzero(grid.occupancy == FREE)) * grid.resolution_m**2
    needed = planning_peak_bytes(cells, free_m2)
    room = available if available is not None else available_bytes()
    if needed > room.bytes:
        raise PlanningMemoryError(
            f"{grid.cols} x {grid.rows} cells ({cells / 1e6:.1f} M) would need "
            f"~{needed / _GIB:.1f} GiB to plan, only {room.bytes / _GIB:.1f} GiB available "
            f"(limited by {room.limited_by}); use a coarser map or a machine with more memory"
        )
