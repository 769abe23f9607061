"""Priority patrol cycles: zones with a revisit deadline are visited several times per cycle.

Problem. The plain loop (``planner/pipeline.py``) visits each of its N stops once per cycle
of period ``T``, so a place seen from one stop waits ``T`` to be seen again. A zone with a
deadline ``D < T`` (``planner/zones.py``) needs more sightings per cycle: the cycle becomes a
closed *sequence* of stops in which a stop may appear several times; every stop keeps its
position and camera yaw (so coverage is the plain loop's) and every visit is a sighting.
Goal: every zone's worst per-place revisit period (``planner/zone_metrics.py``, the metrics'
rule) within its deadline; when that is impossible, least worst *weighted excess lateness*
``max_z w_z (worst_z / D_z - 1)+`` (with unit weights: the least worst lateness ratio among
the zones that miss), then the least total excess, then the shortest period. Zones without
a deadline only ever gain sightings.

Algorithm (``schedule_visits``, pure over a cost matrix; constructions + local moves):

1. **Blocks.** Per zone, the stops that see it, thinned by a cost-aware greedy set cover
   (most newly covered cells per second of travel from the stops already taken) to those
   that together see all of its seen cells, in their plain-loop order (small blocks: the
   cheapest open path by enumeration).
2. **Constructions.** The plain loop, and per zone with a deadline its *petal cycle* (route
   first, cluster second: the block, a petal of the other stops, the block again, ...; the
   petals are cut from the plain loop's order by an exact split of least total time whose
   every block + petal fits the deadline; ``_petal_state``), in both block directions.
3. **Insertion.** While some zone is late: for the late zones in order of weighted excess,
   insert the zone's block (either direction) after the position that lowers the score
   most, trying the positions inside that zone's worst gap first and every position when
   none of those helps; stop when no insertion lowers ``(max excess, total excess)``.
4. **Relocation.** Each inserted block is taken out and put back at its best position in
   its zone's worst gap while that lowers the score (evens out repeated visits).
5. **Pruning.** Inserted blocks whose removal does not raise the excess are dropped.

Steps 3-5 refine every construction; the best by (excess, total excess, period) wins.

Times come from ``edge_s[i, j]``: travel plus the turns out of ``i`` and into ``j`` with the
stops' fixed yaws (``ordering.edge_cost_s`` with one heading option each), the same
decomposition as ``PlanMetrics.leg_times_s``. ``planner/zoned.py`` builds the plan from
it: geodesic estimates for unknown pairs, exact times for the plain loop's legs; after each
schedule the legs it uses are computed exactly and the schedule is redone with their exact
times (at most ``ROUNDS`` rounds, the best exact result kept), so the reported figures are
exact.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from fare_patrol.planner.zone_metrics import ZoneSightings, zone_periods

__all__ = ["ROUNDS", "Schedule", "ZoneDemand", "schedule_visits", "score_sequence", "zone_blocks"]

_EPS = 1e-9
#: ``zoned.plan_with_zones`` schedules at most this often (estimate, exact legs, again)
ROUNDS = 3
_BLOCK_ENUMERATE = 7  # blocks up to this many stops get their cheapest open path
_COVER_TRAVEL_S = 5.0  # set cover: newly seen cells per (this + travel seconds)
_RELOCATE_PASSES = 3


@dataclass(frozen=True, slots=True, eq=False)
class ZoneDemand:
    """A zone as the scheduler sees it: deadline (``None``: none), weight, and which of its
    units (cells or classes of cells, ``zone_metrics.compress``) each stop sees."""

    name: str
    deadline_s: float | None
    weight: float
    sightings: ZoneSightings


@dataclass(frozen=True, slots=True)
class Schedule:
    """A closed sequence of stops and its estimated figures.

    ``worst_s[z]``: worst per-place revisit period of demand ``z`` (0 when it sees nothing);
    ``excess``: the largest weighted excess lateness (0: every deadline met); ``inserted``:
    how many block visits were added to the base loop.
    """

    sequence: tuple[int, ...]
    period_s: float
    worst_s: tuple[float, ...]
    excess: float
    inserted: int
    stop_reason: str


@dataclass(frozen=True, slots=True)
class _Score:
    excess: float
    total: float
    period_s: float

    def better(self, other: _Score) -> bool:
        """Lexicographically smaller in (excess, total excess, period), with a tolerance."""
        for mine, theirs in (
            (self.excess, other.excess),
            (self.total, other.total),
            (self.period_s, other.period_s),
        ):
            if mine < theirs - _EPS * max(1.0, abs(theirs)):
                return True
            if mine > theirs + _EPS * max(1.0, abs(theirs)):
                return False
        return False

    def lowers_excess(self, other: _Score) -> bool:
        """Smaller in (excess, total excess), whatever the period."""
        return _Score(self.excess, self.total, 0.0).better(_Score(other.excess, other.total, 0.0))


class _Evaluator:
    """Times and scores of sequences (``zone_periods`` on each demand's compressed units)."""

    def __init__(self, edge_s: NDArray[np.float64], demands: Sequence[ZoneDemand]) -> None:
        self.edge_s = edge_s
        self.demands = tuple(demands)
        self.evaluations = 0
        # member[z][stop, unit]: does the stop see the unit (for the worst-gap windows)
        self.member = []
        for demand in self.demands:
            table = np.zeros((len(demand.sightings.per_kind), demand.sightings.units), bool)
            for stop, ids in enumerate(demand.sightings.per_kind):
                table[stop, ids] = True
            self.member.append(table)

    def times(self, sequence: Sequence[int]) -> tuple[NDArray[np.float64], float]:
        seq = np.asarray(sequence, dtype=np.intp)
        if seq.size < 2:
            return np.zeros(seq.size), 0.0
        legs = self.edge_s[seq, np.concatenate((seq[1:], seq[:1]))]
        times = np.concatenate(([0.0], np.cumsum(legs[:-1])))
        return times, float(legs.sum())

    def worst(
        self, sequence: Sequence[int]
    ) -> tuple[list[float], list[NDArray[np.float64]], float]:
        times, period = self.times(sequence)
        worst, periods = [], []
        for demand in self.demands:
            per_unit = zone_periods(demand.sightings, sequence, times, period)
            periods.append(per_unit)
            finite = per_unit[np.isfinite(per_unit)]
            worst.append(float(finite.max()) if finite.size else 0.0)
        return worst, periods, period

    def score(self, sequence: Sequence[int]) -> _Score:
        self.evaluations += 1
        worst, _, period = self.worst(sequence)
        excess = [
            d.weight * max(0.0, w / d.deadline_s - 1.0)
            for d, w in zip(self.demands, worst, strict=True)
            if d.deadline_s is not None
        ]
        return _Score(max(excess, default=0.0), float(sum(excess)), period)

    def excesses(self, sequence: Sequence[int]) -> list[float]:
        worst, _, _ = self.worst(sequence)
        return [
            d.weight * max(0.0, w / d.deadline_s - 1.0) if d.deadline_s is not None else 0.0
            for d, w in zip(self.demands, worst, strict=True)
        ]

    def worst_gap_positions(self, sequence: Sequence[int], z: int) -> list[int]:
        """Insertion positions (insert after ``p``) inside demand ``z``'s worst gap."""
        _, periods, _ = self.worst(sequence)
        per_unit = periods[z]
        if not np.isfinite(per_unit).any():
            return []
        unit = int(np.nanargmax(per_unit))
        seen_at = np.flatnonzero(self.member[z][np.asarray(sequence, dtype=np.intp), unit]).tolist()
        times, period = self.times(sequence)
        best_gap, best_from, best_to = -1.0, 0, 0
        for a, b in zip(seen_at, [*seen_at[1:], seen_at[0]], strict=True):
            gap = (times[b] - times[a]) % period if b != a else period
            if gap > best_gap:
                best_gap, best_from, best_to = gap, a, b
        m = len(sequence)
        span = (best_to - best_from) % m or m
        return [(best_from + k) % m for k in range(span)]


def score_sequence(
    edge_s: NDArray[np.float64], demands: Sequence[ZoneDemand], sequence: Sequence[int]
) -> tuple[float, float, float]:
    """``(max weighted excess, total weighted excess, period)`` of a sequence, the order in
    which schedules compare (smaller is better)."""
    score = _Evaluator(np.asarray(edge_s, dtype=np.float64), demands).score(sequence)
    return (score.excess, score.total, score.period_s)


def zone_blocks(
    edge_s: NDArray[np.float64], demands: Sequence[ZoneDemand], base: Sequence[int]
) -> list[list[int]]:
    """Per demand the block of stops to repeat (see the module docstring, step 1)."""
    position = {stop: k for k, stop in enumerate(base)}
    blocks: list[list[int]] = []
    for demand in demands:
        sightings = demand.sightings
        counts = sightings.counts
        seen = np.zeros(sightings.units, dtype=bool)
        for ids in sightings.per_kind:
            seen[ids] = True
        covered = ~seen  # units nobody sees need no cover
        chosen: list[int] = []
        while not covered.all():
            best, best_ratio = -1, 0.0
            for stop, ids in enumerate(sightings.per_kind):
                if stop in chosen or ids.size == 0:
                    continue
                gain = float(counts[ids][~covered[ids]].sum())
                if gain <= 0:
                    continue
                travel = min((float(edge_s[c, stop]) for c in chosen), default=0.0)
                ratio = gain / (_COVER_TRAVEL_S + travel)
                if ratio > best_ratio:
                    best, best_ratio = stop, ratio
            if best < 0:
                break
            chosen.append(best)
            covered[sightings.per_kind[best]] = True
        chosen.sort(key=lambda stop: position.get(stop, stop))
        blocks.append(_cheapest_open_path(edge_s, chosen))
    return blocks


def _cheapest_open_path(edge_s: NDArray[np.float64], stops: list[int]) -> list[int]:
    if len(stops) <= 2 or len(stops) > _BLOCK_ENUMERATE:
        return stops

    def cost(order: Sequence[int]) -> float:
        return float(sum(edge_s[a, b] for a, b in itertools.pairwise(order)))

    best = min(itertools.permutations(stops), key=cost)
    return list(best) if cost(best) < cost(stops) - _EPS else stops


@dataclass(slots=True)
class _State:
    sequence: list[int]
    tags: list[int]  # per position: -1 for the base loop, else the inserted block's id
    score: _Score
    next_tag: int = 0
    zone_of: dict[int, int] = field(default_factory=dict)  # tag -> demand index


def _insert(
    state: _State, after: int, block: Sequence[int], tag: int
) -> tuple[list[int], list[int]]:
    seq = state.sequence[: after + 1] + list(block) + state.sequence[after + 1 :]
    tags = state.tags[: after + 1] + [tag] * len(block) + state.tags[after + 1 :]
    return seq, tags


def _best_insertion(
    state: _State, block: Sequence[int], positions: Sequence[int], evaluator: _Evaluator, tag: int
) -> tuple[_Score, list[int], list[int]] | None:
    m = len(state.sequence)
    best: tuple[_Score, list[int], list[int]] | None = None
    orientations = [list(block)] if len(block) == 1 else [list(block), list(block)[::-1]]
    for after in positions:
        for oriented in orientations:
            if (
                state.sequence[after] == oriented[0]
                or state.sequence[(after + 1) % m] == oriented[-1]
            ):
                continue  # a leg from a stop to itself
            seq, tags = _insert(state, after, oriented, tag)
            score = evaluator.score(seq)
            if best is None or score.better(best[0]):
                best = (score, seq, tags)
    return best


def _without(state: _State, tag: int) -> tuple[list[int], list[int]]:
    keep = [k for k, t in enumerate(state.tags) if t != tag]
    return [state.sequence[k] for k in keep], [state.tags[k] for k in keep]


def _relocate(state: _State, evaluator: _Evaluator, out_of_time: Callable[[], bool]) -> None:
    """Step 4: move each inserted block to its best position in its zone's worst gap (once
    the block is taken out) while that lowers the score."""
    for _ in range(_RELOCATE_PASSES):
        moved = False
        for tag in sorted({t for t in state.tags if t >= 0}):
            if out_of_time():
                return
            positions = [k for k, t in enumerate(state.tags) if t == tag]
            if positions != list(range(positions[0], positions[-1] + 1)):
                continue  # another block went inside this one
            block = [state.sequence[k] for k in positions]
            seq, tags = _without(state, tag)
            rest = _State(seq, tags, evaluator.score(seq))
            # the block's zone's worst gap once it is gone: where a visit helps most
            window = evaluator.worst_gap_positions(seq, state.zone_of[tag])
            found = _best_insertion(rest, block, window, evaluator, tag)
            if found is not None and found[0].better(state.score):
                state.score, state.sequence, state.tags = found
                moved = True
        if not moved:
            return


def _prune(state: _State, evaluator: _Evaluator) -> None:
    """Step 5: drop inserted blocks whose removal does not raise the excess."""
    changed = True
    while changed:
        changed = False
        options = []
        for tag in sorted({t for t in state.tags if t >= 0}):
            seq, tags = _without(state, tag)
            score = evaluator.score(seq)
            if not state.score.lowers_excess(score):
                options.append((score, seq, tags))
        if options:
            best = min(options, key=lambda o: (o[0].excess, o[0].total, o[0].period_s))
            state.score, state.sequence, state.tags = best
            changed = True


def _next_insertion(
    state: _State, blocks: Sequence[list[int]], evaluator: _Evaluator
) -> tuple[tuple[_Score, list[int], list[int]], int] | None:
    """Step 3: the block insertion that lowers the score most, latest zone first.

    The late zones are tried in order of excess; for each, the positions in its worst gap
    first, then every position. Returns the insertion and its zone, ``None`` when no
    insertion lowers (excess, total excess).
    """
    excesses = evaluator.excesses(state.sequence)
    late = sorted((z for z, e in enumerate(excesses) if e > 0.0), key=lambda z: -excesses[z])
    for z in late:
        if not blocks[z] or len(state.sequence) < 2:
            continue
        window = evaluator.worst_gap_positions(state.sequence, z)
        for positions in (window, range(len(state.sequence))):
            found = _best_insertion(state, blocks[z], positions, evaluator, state.next_tag)
            if found is not None and found[0].lowers_excess(state.score):
                return found, z
    return None


def _petal_state(
    edge_s: NDArray[np.float64],
    base: Sequence[int],
    block: Sequence[int],
    zone: int,
    deadline_s: float,
    evaluator: _Evaluator,
) -> _State:
    """Step 2, the second construction: the block, then a *petal* of the other stops, the
    block again, ... (route first, cluster second).

    The stops not in the block keep their plain-loop order (started just after the block's
    place in it) and are cut into petals, each leaving the block's last stop and returning to
    its first, by an exact split (dynamic programme over the cut points) of least total time
    such that block + petal fits the deadline (a petal of one stop is always allowed). The
    first block visit stands for the plain loop's; the others are inserted visits (tagged,
    so pruning may drop them).
    """
    in_block = set(block)
    last = max(k for k, stop in enumerate(base) if stop in in_block)
    rest = [s for s in (*base[last + 1 :], *base[: last + 1]) if s not in in_block]
    entry, exit_ = block[0], block[-1]
    block_s = float(sum(edge_s[a, b] for a, b in itertools.pairwise(block)))
    capacity = deadline_s - block_s
    m = len(rest)
    along = np.concatenate(([0.0], np.cumsum([edge_s[a, b] for a, b in itertools.pairwise(rest)])))
    best = np.full(m + 1, np.inf)
    best[0] = 0.0
    cut = np.zeros(m + 1, dtype=np.intp)
    for i in range(m):
        if not np.isfinite(best[i]):
            continue
        for j in range(i, m):
            out = float(edge_s[exit_, rest[i]] + along[j] - along[i])
            if j > i and out > capacity:
                break  # the outward part only grows with j
            petal_s = out + float(edge_s[rest[j], entry])
            if j > i and petal_s > capacity:
                continue
            total = best[i] + block_s + petal_s
            if total < best[j + 1]:
                best[j + 1], cut[j + 1] = total, i
    petals: list[list[int]] = []
    j = m
    while j > 0:
        petals.append(rest[cut[j] : j])
        j = int(cut[j])
    petals.reverse()
    sequence: list[int] = []
    tags: list[int] = []
    for k, petal in enumerate(petals or [[]]):
        sequence += [*block, *petal]
        tags += [k - 1 if k else -1] * len(block) + [-1] * len(petal)
    first = sequence.index(base[0])
    sequence = sequence[first:] + sequence[:first]
    tags = tags[first:] + tags[:first]
    tag_count = max(0, len(petals) - 1)
    return _State(
        sequence,
        tags,
        evaluator.score(sequence),
        next_tag=tag_count,
        zone_of=dict.fromkeys(range(tag_count), zone),
    )


def _refine(
    state: _State,
    blocks: Sequence[list[int]],
    evaluator: _Evaluator,
    out_of_time: Callable[[], bool],
    limit: int,
) -> str:
    """Steps 3-5 on ``state`` (changed in place); returns why the insertion stopped."""
    reason = "every deadline met"
    inserted = 0
    while state.score.excess > 0.0:
        if out_of_time():
            reason = "time budget spent"
            break
        if inserted >= limit:
            reason = f"visit limit ({limit}) reached"
            break
        found = _next_insertion(state, blocks, evaluator)
        if found is None:
            reason = "no further visit lowers the lateness"
            break
        (state.score, state.sequence, state.tags), state.zone_of[state.next_tag] = found
        state.next_tag += 1
        inserted += 1
    _relocate(state, evaluator, out_of_time)
    _prune(state, evaluator)
    return "every deadline met" if state.score.excess <= 0.0 else reason


def schedule_visits(
    edge_s: NDArray[np.float64],
    demands: Sequence[ZoneDemand],
    base: Sequence[int],
    *,
    max_inserted: int | None = None,
    time_budget_s: float = 2.0,
    should_stop: Callable[[], bool] | None = None,
) -> Schedule:
    """The closed sequence of stops (starting with ``base[0]``) that meets the demands'
    deadlines with the fewest extra visits found, or least late (module docstring).

    ``edge_s[i, j]``: time from stop ``i`` to ``j`` with both yaws fixed [s]; ``base``: the
    plain loop (every stop once). Constructions: the plain loop, and per zone with a
    deadline its petal cycle in both block directions; each is refined (insertion,
    relocation, pruning) and the best by ``(excess, total excess, period)`` is returned.
    ``max_inserted`` bounds the block visits each refinement adds (default ``4 len(base)``);
    ``time_budget_s`` and ``should_stop`` end the search early (the best sequence so far is
    returned, ``stop_reason`` says so). Deterministic otherwise.
    """
    evaluator = _Evaluator(np.asarray(edge_s, dtype=np.float64), demands)
    base = list(base)
    limit = 4 * len(base) if max_inserted is None else max_inserted
    started = time.perf_counter()

    def out_of_time() -> bool:
        if should_stop is not None and should_stop():
            return True
        return time.perf_counter() - started > time_budget_s

    blocks = zone_blocks(evaluator.edge_s, demands, base)
    starts = [("plain loop", _State(list(base), [-1] * len(base), evaluator.score(base)))]
    if starts[0][1].score.excess > 0.0:
        for z, (demand, block) in enumerate(zip(demands, blocks, strict=True)):
            if demand.deadline_s is None or not block or len(block) == len(base):
                continue
            for oriented in (block, block[::-1]) if len(block) > 1 else (block,):
                petal = _petal_state(
                    evaluator.edge_s, base, oriented, z, demand.deadline_s, evaluator
                )
                starts.append((f"petals around {demand.name}", petal))
    best: tuple[_State, str] | None = None
    for name, state in starts:
        if best is not None and out_of_time():
            break
        reason = _refine(state, blocks, evaluator, out_of_time, limit)
        if best is None or state.score.better(best[0].score):
            best = (state, f"{name}: {reason}")
    assert best is not None
    state, reason = best
    worst, _, period = evaluator.worst(state.sequence)
    added = len(state.sequence) - len(base)
    return Schedule(tuple(state.sequence), period, tuple(worst), state.score.excess, added, reason)
