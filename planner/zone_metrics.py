"""Per-zone revisit periods: one definition for the priority optimiser and the metrics.

The rule is the metrics' per-place revisit period (``docs/metrics.md``): a cell is sighted
at the moment the robot faces the yaw of a waypoint that sees it; its period is the longest
cyclic gap between consecutive sightings in a loop of period ``T``. A loop may visit a stop
several times (``planner/priority.py``); each visit is a sighting of its own.

:class:`ZoneSightings` lists, per *visit kind* (a distinct stop, or a loop position), the
zone's cells it sees as local ids ``0 .. units - 1``. :func:`zone_periods` gives each unit's
period for a sequence of visits and their times, by one stable sort of the (unit, time)
pairs: gaps between consecutive sightings of a unit, and the wrap-around gap
``first + T - last``. Cells that every visit kind sees or misses alike have the same period,
so :func:`compress` merges them into classes with a count (the optimiser evaluates
thousands of sequences on the classes; the report evaluates the cells themselves; both call
:func:`zone_periods`). :func:`zone_figures` turns the periods into ``ZoneMetrics``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from fare_patrol.planner.types import ZoneMetrics
from fare_patrol.planner.visibility import Window
from fare_patrol.planner.zones import Zone

__all__ = ["ZoneSightings", "compress", "zone_figures", "zone_periods", "zone_sightings"]

IntArray = NDArray[np.intp]


@dataclass(frozen=True, slots=True, eq=False)
class ZoneSightings:
    """Which units (cells or classes of cells) of one zone each visit kind sees.

    ``per_kind[k]``: sorted unique unit ids seen by visit kind ``k``. ``counts[u]``: how
    many cells unit ``u`` stands for (all ones for cells). ``flat``/``offsets``: the same
    lists concatenated (kind ``k``'s ids are ``flat[offsets[k]:offsets[k + 1]]``).
    """

    per_kind: tuple[IntArray, ...]
    counts: NDArray[np.int64]
    flat: IntArray = field(init=False)
    offsets: IntArray = field(init=False)

    def __post_init__(self) -> None:
        sizes = np.array([ids.size for ids in self.per_kind], dtype=np.intp)
        offsets = np.concatenate(([0], np.cumsum(sizes))).astype(np.intp)
        flat = (
            np.concatenate(self.per_kind).astype(np.intp)
            if self.per_kind
            else np.zeros(0, dtype=np.intp)
        )
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "flat", flat)

    @property
    def units(self) -> int:
        return int(self.counts.shape[0])


def zone_sightings(cells: NDArray[np.bool_], windows: Sequence[Window]) -> ZoneSightings:
    """Per window (one visit kind each), the cells of the grid-shaped mask ``cells`` it sees.

    Units are the ``True`` cells of ``cells`` in row-major order.
    """
    cols = cells.shape[1]
    flat = np.flatnonzero(cells)
    local = np.full(cells.size, -1, dtype=np.intp)
    local[flat] = np.arange(flat.size)
    per_kind: list[IntArray] = []
    for window in windows:
        rows_w, cols_w = window.shape
        box = cells[window.row0 : window.row0 + rows_w, window.col0 : window.col0 + cols_w]
        hit_r, hit_c = np.nonzero(window.mask & box)
        ids = local[(hit_r + window.row0) * cols + hit_c + window.col0]
        per_kind.append(np.sort(ids))
    return ZoneSightings(tuple(per_kind), np.ones(flat.size, dtype=np.int64))


def compress(sightings: ZoneSightings) -> tuple[ZoneSightings, IntArray]:
    """Merge units seen by exactly the same visit kinds; returns the classes and, per
    original unit, its class (units seen by no kind form a class of their own too)."""
    kinds = len(sightings.per_kind)
    member = np.zeros((sightings.units, max(1, kinds)), dtype=bool)
    for k, ids in enumerate(sightings.per_kind):
        member[ids, k] = True
    _, first, inverse = np.unique(member, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    counts = np.bincount(inverse, weights=sightings.counts).astype(np.int64)
    per_kind = tuple(
        np.flatnonzero(member[first, k]).astype(np.intp) if kinds else np.zeros(0, np.intp)
        for k in range(kinds)
    )
    return ZoneSightings(per_kind, counts), inverse.astype(np.intp)


def zone_periods(
    sightings: ZoneSightings,
    visits: Sequence[int] | IntArray,
    times_s: Sequence[float] | NDArray[np.float64],
    period_s: float,
) -> NDArray[np.float64]:
    """Each unit's longest cyclic gap between sightings [s]; ``nan`` for units never seen.

    ``visits[p]`` is the visit kind at loop position ``p``, sighted at ``times_s[p]``
    (non-decreasing, within ``[0, period_s]``). A unit sighted once has period ``period_s``.
    """
    visits = np.asarray(visits, dtype=np.intp)
    times = np.asarray(times_s, dtype=np.float64)
    result = np.full(sightings.units, np.nan)
    if visits.size == 0 or sightings.units == 0:
        return result
    begin = sightings.offsets[visits]
    lengths = sightings.offsets[visits + 1] - begin
    total = int(lengths.sum())
    if total == 0:
        return result
    # every visit's slice of ``flat``, gathered in position order without a Python loop
    run_start = np.cumsum(lengths) - lengths
    index = np.arange(total, dtype=np.intp) + np.repeat(begin - run_start, lengths)
    units = sightings.flat[index]
    stamps = np.repeat(times, lengths)
    order = np.argsort(units, kind="stable")  # positions are in time order already
    units, stamps = units[order], stamps[order]
    starts = np.flatnonzero(np.concatenate(([True], units[1:] != units[:-1])))
    ends = np.concatenate((starts[1:], [units.size])) - 1
    gaps = np.concatenate(([0.0], np.diff(stamps)))
    gaps[starts] = 0.0
    inner = np.maximum.reduceat(gaps, starts)
    wrap = stamps[starts] + period_s - stamps[ends]
    result[units[starts]] = np.maximum(inner, wrap)
    return result


def zone_figures(
    zones: Sequence[Zone],
    windows: Sequence[Window],
    times_s: Sequence[float],
    period_s: float,
    floor: NDArray[np.bool_],
) -> tuple[ZoneMetrics, ...]:
    """``ZoneMetrics`` of each zone for a loop whose position ``p`` sees ``windows[p]``
    (already restricted to the floor) at ``times_s[p]``; zone cells off the floor are left
    out."""
    out: list[ZoneMetrics] = []
    for zone in zones:
        cells = np.asarray(zone.cells) & floor
        sightings = zone_sightings(cells, windows)
        periods = zone_periods(sightings, np.arange(len(windows)), times_s, period_s)
        seen = periods[np.isfinite(periods)]
        worst = float(seen.max()) if seen.size else 0.0
        deadline = zone.revisit_deadline_s
        lateness = worst / deadline if deadline is not None and seen.size else None
        out.append(
            ZoneMetrics(
                name=zone.name,
                revisit_deadline_s=deadline,
                weight=zone.weight,
                floor_cells=int(cells.sum()),
                seen_cells=int(seen.size),
                worst_revisit_s=worst,
                mean_revisit_s=float(seen.mean()) if seen.size else 0.0,
                lateness=lateness,
                miss_s=max(0.0, worst - deadline) if deadline is not None else 0.0,
                sightings_per_cycle=sum(1 for ids in sightings.per_kind if ids.size),
            )
        )
    return tuple(out)
