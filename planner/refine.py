"""Cover refinement: a ruin-and-recreate search of the selected poses on the loop time.

The lattice greedy (``planner.selection``) adds poses one at a time, each the one of most
new floor per second of loop time it adds, and never reconsiders a pose once taken: early
picks that later ones make half redundant, and detours to poses the loop would not need if
its neighbours stood elsewhere, stay. ``refine_cover`` takes the greedy's loop of poses,
orders it once, then repeatedly *ruins* a stretch of it (``window`` consecutive stops are
taken out) and *recreates* it: cost-benefit insertion (the greedy's rule, with the turns at
both ends of the insertion edge priced) refills the coverage up to the target from the
candidate positions within a sensor range of the ruined stops, scored by the fast pooled
kernel and the best few checked by the exact rule; then the stops near the change that the
others make redundant are dropped (largest saving of loop time first), and each of them turns
to the heading of least turning that still keeps the target. The new loop is kept when its
estimated time is shorter, otherwise the ruin is undone (a large neighbourhood search in the
sense of Shaw 1998 and of the ruin-and-recreate of Schrimpf et al. 2000).

The estimate is the evaluator's revisit time (``docs/metrics.md``) on the lattice graph of
the selection: travel along the graph's shortest paths over ``v_lin`` plus, at every stop,
the turns from the arrival heading to the camera yaw and on to the departure heading over
``v_ang``; a path's heading at a stop is the direction of its first hop on the graph (the
lattice is about as far apart as the evaluator's 0.5 m offset). The ordering stage orders
the result again on the exact geodesics; this stage chooses the stops and their yaws.

Deterministic: the stretches are tried in loop order (after a kept change the same place is
tried again), until a whole lap of the loop improves nothing or ``max_ruins`` stretches were
tried; a last pass drops every stop the others make redundant. Coverage is kept with the
exact rule throughout: the result sees at least ``CoverProblem.need_cells`` whenever the
given loop did, and every stop sees floor no other stop sees.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from fare_patrol.planner.candidates import Footprints, RestrictedFootprints, ScoringGrid

__all__ = ["CoverProblem", "ExactView", "refine_cover"]

_TWO_PI = 2.0 * math.pi
_UNCONNECTED_FACTOR = 4.0  # positions the graph does not join: this times the straight line
_CANDIDATE_RANGES = 1.0  # recreate from positions within this many ranges of a ruined stop
_TOP_CANDIDATES = 3  # scored candidates checked by the exact rule per insertion, at most ...
_LAZY_FACTOR = 0.95  # ... stopping once a checked one beats this share of the next score
_EXTRA_INSERTIONS = 3  # a recreate may add this many more stops than it took out
_EDGE_REACH = 6  # insertion edges within this many loop positions of the ruined stretch
_EPS_S = 1e-6


class ExactView(Protocol):
    """The floor cells one position sees in 360 deg, sorted by bearing (exact rule).

    ``ranges`` are the index ranges of ``flat`` within a sector, ``cells`` the flat cells
    (``planner.selection`` keeps one per position, cached).
    """

    @property
    def flat(self) -> NDArray[np.int64]: ...

    def ranges(self, heading_rad: float, fov_rad: float) -> list[tuple[int, int]]: ...

    def cells(self, heading_rad: float, fov_rad: float) -> NDArray[np.int64]: ...


@dataclass(frozen=True, slots=True, eq=False)
class CoverProblem:
    """What the search needs of a lattice selection.

    ``footprints`` score the candidate positions (pooled kernel on ``scoring``;
    ``footprints.cells`` are the positions, fine-grid cells); ``view(position)`` is a
    position's exact view and ``fov_rad`` the (conservative) FoV its sectors are cut with.
    ``floor_flat`` marks the floor cells (flat fine-grid indices, rows of ``grid_cols``);
    ``need_cells`` is the coverage to keep, ``negligible_cells`` the gain below which a pose
    is not worth a stop. ``graph`` is the lattice graph (``scipy.sparse`` CSR, metres, one
    triangle or both). Headings are grid-frame; ``range_cells`` is the sensor range in fine
    cells; ``stop_overhead_s`` the allowance per stop of the greedy's insertion rule.
    """

    footprints: Footprints
    scoring: ScoringGrid
    view: Callable[[int], ExactView]
    fov_rad: float
    headings_rad: NDArray[np.float64]
    floor_flat: NDArray[np.bool_]
    grid_cols: int
    need_cells: int
    negligible_cells: int
    graph: object
    resolution_m: float
    v_lin_mps: float
    v_ang_radps: float
    stop_overhead_s: float
    range_cells: float


def refine_cover(
    problem: CoverProblem,
    stops: Sequence[tuple[int, int]],
    *,
    window: int = 5,
    max_ruins: int = 20,
    should_stop: Callable[[], bool] | None = None,
) -> list[tuple[int, int]]:
    """The loop ``stops`` (``(position, heading index)`` in loop order) after the search.

    Returns the loop unchanged when it has fewer than three stops or does not see
    ``problem.need_cells``. ``window`` stops are ruined at a time (fewer on short loops); at
    most ``max_ruins`` ruins are tried. ``should_stop`` is polled before every ruin; when it
    says so, the best loop so far is returned.
    """
    if len(stops) < 3 or window < 1 or max_ruins < 1:
        return list(stops)
    search = _Search(problem, stops)
    if search.seen < problem.need_cells:
        return list(stops)
    _reorder(search)
    best_s = search.time_s()
    slot = 0
    unimproved = 0
    for _ in range(max_ruins):
        k = len(search.stops)
        if unimproved >= k or k < 3 or (should_stop is not None and should_stop()):
            break
        slot %= k
        mark = search.mark()
        if _ruin_and_recreate(search, slot, min(window, k - 2)):
            time_s = search.time_s()
            if time_s < best_s - _EPS_S:
                best_s = time_s
                unimproved = 0
                continue  # the same place again: the loop there changed
        search.undo(mark)
        unimproved += 1
        slot += 1
    # a ruin prunes near itself only: drop what the final loop makes redundant anywhere,
    # even a stop the estimate prices at nothing (it sees nothing the others do not)
    _prune(search, list(range(len(search.stops))), free_stops=True)
    return list(zip(search.stops, search.heads, strict=True))


# --- the lattice graph's shortest-path trees -------------------------------------------------


@dataclass(frozen=True, slots=True, eq=False)
class _Row:
    """Shortest paths from one position to every position of the lattice graph.

    ``dist_m`` their lengths; ``arrive_rad[q]`` the heading on arrival at ``q``;
    ``depart_rad[q]`` the heading leaving the source toward ``q`` (grid frame). Positions
    the graph does not reach get a straight line, ``_UNCONNECTED_FACTOR`` times as long.
    """

    dist_m: NDArray[np.float64]
    arrive_rad: NDArray[np.float64]
    depart_rad: NDArray[np.float64]


class _Trees:
    """The shortest-path trees of the lattice graph, one per source, computed on demand."""

    def __init__(self, graph: object, cells: NDArray[np.int32], resolution_m: float) -> None:
        from scipy.sparse import csr_matrix

        if not isinstance(graph, csr_matrix):
            raise TypeError("the lattice graph must be a scipy.sparse CSR matrix")
        self._graph = (graph + graph.T).tocsr()
        self._cells = cells.astype(np.float64)
        self._res = resolution_m
        self._rows: dict[int, _Row] = {}

    def heading(self, a: NDArray[np.int64], b: NDArray[np.int64]) -> NDArray[np.float64]:
        """Grid-frame heading from position ``a`` to position ``b`` (elementwise)."""
        ca, cb = self._cells[a], self._cells[b]
        result: NDArray[np.float64] = np.arctan2(
            -(cb[..., 0] - ca[..., 0]), cb[..., 1] - ca[..., 1]
        )
        return result

    def fetch(self, positions: Iterable[int]) -> None:
        """Compute the trees of ``positions`` not known yet (one Dijkstra call)."""
        from scipy.sparse.csgraph import dijkstra

        missing = sorted({int(p) for p in positions} - self._rows.keys())
        if not missing:
            return
        dist, pred = dijkstra(self._graph, directed=True, indices=missing, return_predecessors=True)
        dist = np.atleast_2d(dist)
        pred = np.atleast_2d(pred).astype(np.int64)
        nodes = np.arange(dist.shape[1], dtype=np.int64)
        for k, source in enumerate(missing):
            self._rows[source] = self._row(source, dist[k], pred[k], nodes)

    def _row(
        self,
        source: int,
        dist: NDArray[np.float64],
        pred: NDArray[np.int64],
        nodes: NDArray[np.int64],
    ) -> _Row:
        unconnected = ~np.isfinite(dist)
        pred = np.where(unconnected | (pred < 0), source, pred)
        # the first hop toward every node: climb the tree until the parent is the source
        first = nodes.copy()
        for _ in range(nodes.size):
            parent = pred[first]
            climb = parent != source
            if not climb.any():
                break
            first = np.where(climb, parent, first)
        first = np.where(unconnected, nodes, first)
        straight = np.hypot(*(self._cells - self._cells[source]).T) * self._res
        return _Row(
            dist_m=np.where(unconnected, _UNCONNECTED_FACTOR * straight, dist),
            arrive_rad=self.heading(pred, nodes),
            depart_rad=self.heading(np.full(nodes.size, source), first),
        )

    def __getitem__(self, position: int) -> _Row:
        row = self._rows.get(position)
        if row is None:
            self.fetch((position,))
            row = self._rows[position]
        return row


def _turn(a: NDArray[np.float64] | float, b: NDArray[np.float64] | float) -> NDArray[np.float64]:
    """|a -> b|, the smallest absolute rotation between headings, elementwise."""
    return np.abs((np.asarray(b) - a + math.pi) % _TWO_PI - math.pi)


# --- the loop under search ------------------------------------------------------------------


class _Search:
    """The loop under search: stops and heading indices in loop order, exact coverage counts.

    ``count`` is how many stops see each floor cell (exact rule); ``weight`` the pooled count
    of floor cells no stop sees (what the scorer scores). Every change to them is journaled
    so that a rejected ruin is undone exactly (``mark`` / ``undo``).
    """

    def __init__(self, problem: CoverProblem, stops: Sequence[tuple[int, int]]) -> None:
        self.p = problem
        self.trees = _Trees(problem.graph, problem.footprints.cells, problem.resolution_m)
        self.stops = [int(s) for s, _ in stops]
        self.heads = [int(h) for _, h in stops]
        self.trees.fetch(self.stops)
        self.count = np.zeros(problem.floor_flat.size, dtype=np.int32)
        self.weight = problem.scoring.weight.copy()
        self.seen = 0
        self._cells: dict[tuple[int, int], NDArray[np.int64]] = {}
        self._pooled_of: dict[int, tuple[NDArray[np.int64], NDArray[np.int64]]] = {}
        self._journal: list[tuple[NDArray[np.int64], int]] = []
        for s, h in zip(self.stops, self.heads, strict=True):
            self.add(self.cells(s, h))
        self._journal.clear()

    # -- coverage
    def cells(self, position: int, heading: int) -> NDArray[np.int64]:
        """The floor cells a pose sees (exact rule), cached per pose."""
        key = (position, heading)
        found = self._cells.get(key)
        if found is None:
            view = self.p.view(position)
            found = view.cells(float(self.p.headings_rad[heading]), self.p.fov_rad)
            self._cells[key] = found
        return found

    def unseen_in(self, position: int, heading: int) -> int:
        """How many floor cells the pose would add (exact rule), without building its cells."""
        view = self.p.view(position)
        spans = view.ranges(float(self.p.headings_rad[heading]), self.p.fov_rad)
        count = self.count
        total = sum(int(np.count_nonzero(count[view.flat[a:b]] == 0)) for a, b in spans)
        if self.p.fov_rad >= _TWO_PI:
            total = int(np.count_nonzero(count[view.cells(0.0, _TWO_PI)] == 0))
        return total

    def _pooled(self, cells: NDArray[np.int64]) -> NDArray[np.int64]:
        """The pooled cell of each fine cell of ``cells`` (an array the pose cache holds)."""
        key = id(cells)
        found = self._pooled_of.get(key)
        if found is None or found[0] is not cells:
            cols = self.p.grid_cols
            rc = np.stack((cells // cols, cells % cols), axis=1).astype(np.int32)
            found = (cells, self.p.scoring.flat_index(rc))
            self._pooled_of[key] = found
        return found[1]

    def add(self, cells: NDArray[np.int64]) -> None:
        self.count[cells] += 1
        new = self.count[cells] == 1
        self.seen += int(np.count_nonzero(new))
        np.subtract.at(self.weight, self._pooled(cells)[new], 1)
        self._journal.append((cells, 1))

    def remove(self, cells: NDArray[np.int64]) -> None:
        self.count[cells] -= 1
        gone = self.count[cells] == 0
        self.seen -= int(np.count_nonzero(gone))
        np.add.at(self.weight, self._pooled(cells)[gone], 1)
        self._journal.append((cells, -1))

    def mark(self) -> tuple[list[int], list[int], int]:
        return list(self.stops), list(self.heads), len(self._journal)

    def undo(self, mark: tuple[list[int], list[int], int]) -> None:
        self.stops, self.heads, length = mark
        while len(self._journal) > length:
            cells, sign = self._journal.pop()
            if sign > 0:
                self.remove(cells)
            else:
                self.add(cells)
            self._journal.pop()

    # -- the loop-time estimate
    def time_s(self) -> float:
        k = len(self.stops)
        if k < 2:
            return 0.0
        trees, stops = self.trees, self.stops
        nxt = stops[1:] + stops[:1]
        prv = stops[-1:] + stops[:-1]
        pairs = list(zip(stops, nxt, strict=True))
        dist = np.fromiter((trees[p].dist_m[b] for p, b in pairs), float, k)
        arrive = np.fromiter(
            (trees[a].arrive_rad[p] for a, p in zip(prv, stops, strict=True)), float, k
        )
        depart = np.fromiter((trees[p].depart_rad[b] for p, b in pairs), float, k)
        yaw = self.p.headings_rad[self.heads]
        turns = _turn(arrive, yaw) + _turn(yaw, depart)
        return float(dist.sum() / self.p.v_lin_mps + turns.sum() / self.p.v_ang_radps)

    def turns_at(self, slot: int) -> NDArray[np.float64]:
        """Turning [rad] at the stop in ``slot`` for every heading."""
        k = len(self.stops)
        a, p, b = self.stops[slot - 1], self.stops[slot], self.stops[(slot + 1) % k]
        headings = self.p.headings_rad
        arrive = self.trees[a].arrive_rad[p]
        depart = self.trees[p].depart_rad[b]
        return _turn(arrive, headings) + _turn(headings, depart)

    def slots_near(self, at: int, reach: int) -> list[int]:
        """Loop slots within ``reach`` positions of ``at`` (all of them on a short loop)."""
        k = len(self.stops)
        if k <= 2 * reach + 1:
            return list(range(k))
        return sorted({(at + d) % k for d in range(-reach, reach + 1)})


# --- the moves ----------------------------------------------------------------------------


def _reorder(search: _Search) -> None:
    """Order the stops by ``ordering.order_tour`` on the estimate (one construction each)."""
    from fare_patrol.planner.ordering import order_tour, tour_cost

    stops = search.stops
    k = len(stops)
    trees = search.trees
    dist = np.stack([trees[s].dist_m[stops] for s in stops])
    cost = tour_cost(
        dist,
        np.stack([trees[s].arrive_rad[stops] for s in stops]),
        np.stack([trees[s].depart_rad[stops] for s in stops]),
        [(float(y),) for y in search.p.headings_rad[search.heads]],
        v_lin_mps=search.p.v_lin_mps,
        v_ang_radps=search.p.v_ang_radps,
    )
    tour = order_tour(cost, rng=np.random.default_rng(0), iterations=1, initial=range(k))
    search.stops = [stops[i] for i in tour.order]
    search.heads = [search.heads[i] for i in tour.order]


def _ruin_and_recreate(search: _Search, slot: int, window: int) -> bool:
    """Take ``window`` stops out from ``slot`` on, refill to the target, prune, re-turn."""
    k = len(search.stops)
    taken = [(slot + j) % k for j in range(window)]
    removed = [search.stops[j] for j in taken]
    for j in sorted(taken, reverse=True):
        search.remove(search.cells(search.stops[j], search.heads[j]))
        del search.stops[j]
        del search.heads[j]
    # the stretch sat between the stops now in slots at - 1 and at
    at = min(taken) if max(taken) - min(taken) < window else 0
    if not _recreate(search, removed, at, window + _EXTRA_INSERTIONS):
        return False
    reach = window + _EXTRA_INSERTIONS + 1
    _prune(search, search.slots_near(at, reach))
    _reorient(search, search.slots_near(at, reach))
    return True


def _recreate(search: _Search, removed: list[int], at: int, max_adds: int) -> bool:
    """Cost-benefit insertion near ``at`` until the target; False if it cannot get there."""
    p = search.p
    cells = p.footprints.cells.astype(np.float64)
    gone = cells[np.asarray(removed, dtype=np.int64)]
    distance = np.hypot(cells[:, None, 0] - gone[None, :, 0], cells[:, None, 1] - gone[None, :, 1])
    candidates = np.flatnonzero(distance.min(axis=1) <= _CANDIDATE_RANGES * p.range_cells)
    candidates = candidates[~np.isin(candidates, search.stops)]
    if candidates.size == 0:
        return False
    # weights only fall while poses are added: score on the cells unseen now
    scores = p.footprints.restricted(candidates, search.weight)
    taken = np.zeros(candidates.size, dtype=bool)
    rows = _CandidateRows(search.trees, candidates)
    for _ in range(max_adds):
        if search.seen >= p.need_cells:
            return True
        edges = search.slots_near(at, _EDGE_REACH)
        choice = _best_insertion(search, scores, taken, edges, rows)
        if choice is None:
            return False
        row, heading, edge = choice
        position = int(candidates[row])
        taken[row] = True
        search.add(search.cells(position, heading))
        search.trees.fetch((position,))
        search.stops.insert(edge + 1, position)
        search.heads.insert(edge + 1, heading)
        if edge + 1 <= at:
            at += 1
    return search.seen >= p.need_cells


class _CandidateRows:
    """Per stop, its paths' (length, arrival, departure heading) to a recreate's candidates."""

    def __init__(self, trees: _Trees, candidates: NDArray[np.int64]) -> None:
        self._trees = trees
        self._candidates = candidates
        self._rows: dict[int, NDArray[np.float64]] = {}

    def __getitem__(self, stop: int) -> NDArray[np.float64]:
        found = self._rows.get(stop)
        if found is None:
            row = self._trees[stop]
            c = self._candidates
            found = np.stack((row.dist_m[c], row.arrive_rad[c], row.depart_rad[c]))
            self._rows[stop] = found
        return found


def _best_insertion(
    search: _Search,
    scores: RestrictedFootprints,
    taken: NDArray[np.bool_],
    edges: list[int],
    rows: _CandidateRows,
) -> tuple[int, int, int] | None:
    """The pose of most new floor per second of added loop time: ``(row, heading, edge)``.

    ``row`` indexes ``scores.positions`` (rows in ``taken`` are stops already); the pose
    goes between the stops in slots ``edge`` and ``edge + 1``. The added time is the detour
    over ``v_lin`` plus, over ``v_ang``, the turns at the pose and the change of the turns
    at the edge's two ends (they now leave toward / arrive from the pose), plus the stop
    allowance. The best few by scored gain are checked by the exact rule (lazily: while an
    unchecked one could still win).
    """
    p = search.p
    headings = p.headings_rad
    k = len(search.stops)
    trees = search.trees
    candidates = scores.positions
    gains = scores.gains(search.weight).astype(np.float64)
    gains[taken] = -1.0
    start_stops = [search.stops[e] for e in edges]
    end_stops = [search.stops[(e + 1) % k] for e in edges]
    # per stop: (length, arrival heading, departure heading) of its paths to the candidates
    into = np.stack([rows[q] for q in start_stops])
    back = np.stack([rows[q] for q in end_stops])
    span = np.array([trees[a].dist_m[b] for a, b in zip(start_stops, end_stops, strict=True)])
    inserted = into[:, 0] + back[:, 0] - span[:, None]
    best_edge = np.argmin(inserted, axis=0)
    columns = np.arange(candidates.size)
    arrive = into[best_edge, 1, columns]
    depart = back[best_edge, 1, columns] + math.pi
    new_a = into[best_edge, 2, columns]
    new_b = back[best_edge, 2, columns] + math.pi
    yaw_a = headings[[search.heads[e] for e in edges]][best_edge]
    yaw_b = headings[[search.heads[(e + 1) % k] for e in edges]][best_edge]
    pairs = list(zip(start_stops, end_stops, strict=True))
    old_a = np.array([trees[a].depart_rad[b] for a, b in pairs])
    old_b = np.array([trees[a].arrive_rad[b] for a, b in pairs])
    ends_turn = (
        _turn(yaw_a, new_a)
        - _turn(yaw_a, old_a[best_edge])
        + _turn(new_b, yaw_b)
        - _turn(old_b[best_edge], yaw_b)
    )
    turns = _turn(arrive[:, None], headings[None, :]) + _turn(headings[None, :], depart[:, None])
    added = np.maximum(
        inserted[best_edge, columns][:, None] / p.v_lin_mps
        + (turns + ends_turn[:, None]) / p.v_ang_radps
        + p.stop_overhead_s,
        1e-6,
    )
    ratio = np.where(gains >= p.negligible_cells, gains / added, -1.0).ravel()
    count = min(_TOP_CANDIDATES, ratio.size)
    top = np.argpartition(-ratio, count - 1)[:count]
    top = top[np.lexsort((top, -ratio[top]))]  # best first, ties by index
    best: tuple[float, int, int, int] | None = None
    for flat in top.tolist():
        row, heading = divmod(int(flat), headings.size)
        if ratio[flat] <= 0.0 or (best is not None and best[0] >= _LAZY_FACTOR * ratio[flat]):
            break
        gain = search.unseen_in(int(candidates[row]), heading)
        if gain < p.negligible_cells:
            continue
        score = gain / float(added.ravel()[flat])
        if best is None or score > best[0]:
            best = (score, row, heading, edges[int(best_edge[row])])
    return None if best is None else best[1:]


def _prune(search: _Search, slots: list[int], *, free_stops: bool = False) -> None:
    """Drop stops among ``slots`` the others make redundant, largest time saving first.

    Only stops whose removal saves time, or with ``free_stops`` any redundant one.
    """
    p = search.p
    while len(search.stops) > 2:
        k = len(search.stops)
        best: tuple[float, int] | None = None
        for slot in slots:
            if slot >= k:
                continue
            cells = search.cells(search.stops[slot], search.heads[slot])
            unique = int(np.count_nonzero(search.count[cells] == 1))
            if search.seen - unique < p.need_cells:
                continue
            saving = _removal_saving_s(search, slot)
            if best is None or saving > best[0]:
                best = (saving, slot)
        if best is None or (best[0] <= 0.0 and not free_stops):
            return
        slot = best[1]
        search.remove(search.cells(search.stops[slot], search.heads[slot]))
        del search.stops[slot]
        del search.heads[slot]
        slots = [s if s < slot else s - 1 for s in slots if s != slot]


def _removal_saving_s(search: _Search, slot: int) -> float:
    """Loop time [s] saved by taking the stop in ``slot`` out (its neighbours re-turn)."""
    p = search.p
    k = len(search.stops)
    trees = search.trees
    a, s, b = search.stops[slot - 1], search.stops[slot], search.stops[(slot + 1) % k]
    ya = p.headings_rad[search.heads[slot - 1]]
    yb = p.headings_rad[search.heads[(slot + 1) % k]]
    travel = trees[a].dist_m[s] + trees[s].dist_m[b] - trees[a].dist_m[b]
    here = float(search.turns_at(slot)[search.heads[slot]])
    before = here + _turn(ya, trees[a].depart_rad[s]) + _turn(trees[s].arrive_rad[b], yb)
    after = _turn(ya, trees[a].depart_rad[b]) + _turn(trees[a].arrive_rad[b], yb)
    return float(travel / p.v_lin_mps + (before - after) / p.v_ang_radps)


def _reorient(search: _Search, slots: list[int]) -> None:
    """Turn each stop in ``slots`` to the heading of least turning that keeps the target."""
    p = search.p
    for slot in slots:
        if slot >= len(search.stops):
            continue
        position, heading = search.stops[slot], search.heads[slot]
        turns = search.turns_at(slot)
        if turns[heading] <= float(turns.min()) + 1e-9:
            continue
        view = p.view(position)
        search.remove(search.cells(position, heading))
        unseen = np.concatenate(([0], np.cumsum(search.count[view.flat] == 0)))
        choice = heading
        for h in np.argsort(turns, kind="stable").tolist():
            if turns[h] >= turns[heading] - 1e-9:
                break
            spans = view.ranges(float(p.headings_rad[h]), p.fov_rad)
            if search.seen + sum(int(unseen[b] - unseen[a]) for a, b in spans) >= p.need_cells:
                choice = h
                break
        search.add(search.cells(position, choice))
        search.heads[slot] = choice
