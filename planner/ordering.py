"""Visiting order and camera headings of the patrol loop: GRASP + 2-opt + Or-opt (paper Step 4).

The objective is the evaluator's revisit time of the closed loop (``docs/metrics.md``)::

    T = sum_k D[w_k, w_k+1] / v_lin + sum_k turn(w_k-1, w_k, w_k+1) / v_ang

where ``D`` is the geodesic distance matrix (:func:`planner.paths.geodesic_matrix`) and the
turn at a waypoint ``w`` between predecessor ``p`` and successor ``s`` is
``min over yaw in options(w) of |arrive[p, w] -> yaw| + |yaw -> depart[w, s]|``: for a fixed
order the best camera heading of each waypoint is a 1-D choice given its arrival and
departure headings, so choosing the order *is* choosing the headings, and every move below
re-chooses the headings of the waypoints it touches.

Because headings depend on the travel direction, the cost is not symmetric under reversing
a stretch of the loop: the 2-opt delta re-prices every turn inside the reversed segment
(prefix sums of the forward and backward turn costs make that O(1) per move), Or-opt
re-prices the moved segment (1-3 waypoints) in both orientations, segment insertion
(or-3opt: a stretch of 4-30 waypoints moved elsewhere in its own direction, e.g. a whole
lane of a sweep) re-prices only its two ends, and reversing the whole loop is a move of its
own. All deltas are exact (tested against full recomputation).

Scaling to hundreds of waypoints (the local search of Bentley's "fast algorithms for
geometric TSP", adapted to the turn costs):

* **neighbour lists** -- a move is only tried when it creates an edge from a waypoint to one
  of its ``k`` geodesically nearest waypoints (every move when ``N <= k + 1``);
* **don't-look bits** -- a round evaluates only the moves around *active* waypoints (at
  first all; then those whose loop neighbours changed), vectorised with numpy;
* **batched application** -- the improving moves of a round are applied best first, each one
  re-evaluated exactly on the current loop just before it is applied;
* the **constructions** are a greedy nearest neighbour on the revisit-time cost (travel
  plus the turn at the current waypoint) and, when given, the caller's ``initial`` loop
  (the selection's lane sweep with its fills); each is taken to a local optimum and the
  better seeds the rest: GRASP restarts (randomised greedy with a
  restricted candidate list, ``alpha``, after Feo & Resende) while ``N`` is small, and
  **iterated local search** (a segment-exchange "double bridge" kick near a random
  waypoint, local search around the kick, keep it when the loop got shorter) for the rest
  of the budget.

Deterministic for a given ``rng`` seed as long as neither ``time_budget_s`` nor
``should_stop`` cut the search short (both end it early and return the best loop so far).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from dataclasses import field as dataclass_field

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "Tour",
    "TourCost",
    "assignment_lower_bound_s",
    "default_kicks",
    "edge_cost_s",
    "neighbour_lists",
    "order_tour",
    "tour_cost",
    "tour_time_s",
    "turn_angle",
]

_TENSOR_MAX_N = 128  # precompute the N^3 turn tensor up to this many waypoints (16 MB)
_NEIGHBOURS = 12  # k of the neighbour lists
_GRASP_MAX_N = 60  # GRASP restarts only below this size; iterated local search above
_GRASP_STALE = 3  # GRASP ends after this many constructions in a row found nothing better
_SEGMENT_MAX = 30  # segment insertion moves stretches of 4 .. this many waypoints
_KICK_WINDOW = 30  # a kick exchanges two segments within this many loop positions
_KICK_STALE = 150  # default kicks end after this many in a row found nothing better ...
_KICK_PROGRESS = 1e-4  # ... by at least this fraction of the loop time
_EPS = 1e-9


def turn_angle(from_rad: NDArray[np.float64], to_rad: NDArray[np.float64]) -> NDArray[np.float64]:
    """|from -> to|: the smallest absolute rotation between two headings, in [0, pi]."""
    diff = np.mod(np.asarray(to_rad) - np.asarray(from_rad) + math.pi, 2.0 * math.pi) - math.pi
    return np.asarray(np.abs(diff))


@dataclass(frozen=True, slots=True, eq=False)
class TourCost:
    """Everything the revisit time of a loop over N waypoints depends on.

    ``leg_s[i, j]``: travel time i -> j (geodesic length / v_lin) [s]. ``arrive_rad[i, j]``
    and ``depart_rad[i, j]``: the evaluator's path headings (map frame; ``nan`` where there is
    no path direction, which costs no turn). ``options_rad[i]``: the camera yaws waypoint i
    may take (map frame, non-empty). ``v_ang_radps``: turn rate.
    """

    leg_s: NDArray[np.float64]
    arrive_rad: NDArray[np.float64]
    depart_rad: NDArray[np.float64]
    options_rad: tuple[NDArray[np.float64], ...]
    v_ang_radps: float

    @property
    def size(self) -> int:
        return int(self.leg_s.shape[0])


def tour_cost(
    dist_m: NDArray[np.float64],
    arrive_rad: NDArray[np.float64],
    depart_rad: NDArray[np.float64],
    options_rad: Sequence[Sequence[float]],
    *,
    v_lin_mps: float,
    v_ang_radps: float,
) -> TourCost:
    """Build a :class:`TourCost`; the distance matrix is symmetrised (geodesics are)."""
    dist = np.asarray(dist_m, dtype=np.float64)
    n = dist.shape[0]
    if dist.shape != (n, n) or len(options_rad) != n:
        raise ValueError("dist_m must be N x N with one options entry per waypoint")
    if not (v_lin_mps > 0 and v_ang_radps > 0):
        raise ValueError("speeds must be positive")
    sym = 0.5 * (dist + dist.T)
    if n and not np.isfinite(sym).all():
        raise ValueError("some waypoints are not connected to each other")
    options = tuple(np.asarray(o, dtype=np.float64).reshape(-1) for o in options_rad)
    if any(o.size == 0 for o in options):
        raise ValueError("every waypoint needs at least one heading option")
    return TourCost(
        sym / v_lin_mps,
        np.asarray(arrive_rad, dtype=np.float64),
        np.asarray(depart_rad, dtype=np.float64),
        options,
        float(v_ang_radps),
    )


class _Turns:
    """Vectorised turn cost ``turn(p, w, s)`` [s] and the yaw achieving it.

    The options of all waypoints are flattened into ``T`` yaws; ``into[p, t]`` is the turn
    from the arrival heading ``p -> owner(t)`` into yaw ``t`` and ``out[t, s]`` the turn
    from yaw ``t`` to the departure heading ``owner(t) -> s`` (both [s], 0 where there is
    no heading), so ``turn(p, w, s) = min over t of w of into[p, t] + out[t, s]``: two
    gathers per option instead of trigonometry. Small instances keep the whole N^3 tensor.
    """

    def __init__(self, cost: TourCost) -> None:
        n = cost.size
        counts = np.array([o.size for o in cost.options_rad], dtype=np.intp)
        self.counts = counts
        self.offsets = np.concatenate(([0], np.cumsum(counts))).astype(np.intp)
        flat = np.concatenate(cost.options_rad) if n else np.zeros(0)
        self.flat = flat
        owner = np.repeat(np.arange(n), counts)
        total = int(flat.shape[0])
        arr = cost.arrive_rad[:, owner]  # (n, T): arrive[p, owner(t)]
        dep = cost.depart_rad[owner, :]  # (T, n): depart[owner(t), s]
        with np.errstate(invalid="ignore"):
            into = np.where(np.isnan(arr), 0.0, turn_angle(arr, flat[None, :]))
            out = np.where(np.isnan(dep), 0.0, turn_angle(flat[:, None], dep))
        # column / row ``total`` is the padding sentinel: +inf in, 0 out
        self.into = np.concatenate((into, np.full((n, 1), np.inf)), axis=1) / cost.v_ang_radps
        self.out = np.concatenate((out, np.zeros((1, n))), axis=0) / cost.v_ang_radps
        k_max = int(counts.max()) if n else 1
        self.padded: NDArray[np.intp] | None = None
        if n and k_max <= max(4, 2 * float(counts.mean())):
            pad = np.full((n, k_max), total, dtype=np.intp)
            for w in range(n):
                pad[w, : counts[w]] = np.arange(self.offsets[w], self.offsets[w + 1])
            self.padded = pad
        # the cheapest turn into / out of each waypoint over its options: with one option a
        # turn is exactly in_min[p, w] + out_min[w, s], so ``edge_s`` is the cost of an
        # asymmetric TSP (with several options a lower bound of it)
        starts = self.offsets[:-1]
        if n:
            self.in_min = np.minimum.reduceat(self.into[:, :total], starts, axis=1)
            self.out_min = np.minimum.reduceat(self.out[:total, :], starts, axis=0)
        else:
            self.in_min = self.out_min = np.zeros((0, 0))
        self.tensor: NDArray[np.float64] | None = None
        if 0 < n <= _TENSOR_MAX_N:
            ws = np.arange(n)
            p_idx, w_idx, s_idx = np.meshgrid(ws, ws, ws, indexing="ij")
            self.tensor = self._compute(p_idx.ravel(), w_idx.ravel(), s_idx.ravel()).reshape(
                n, n, n
            )

    def _compute(
        self, p: NDArray[np.intp], w: NDArray[np.intp], s: NDArray[np.intp]
    ) -> NDArray[np.float64]:
        if p.shape[0] == 0:
            return np.zeros(0)
        if self.padded is not None:
            idx = self.padded[w]
            vals = self.into[p[:, None], idx] + self.out[idx, s[:, None]]
            return np.asarray(vals.min(axis=1))
        counts = self.counts[w]
        ends = np.cumsum(counts)
        starts = ends - counts
        t = np.arange(int(ends[-1])) + np.repeat(self.offsets[w] - starts, counts)
        vals = self.into[np.repeat(p, counts), t] + self.out[t, np.repeat(s, counts)]
        return np.asarray(np.minimum.reduceat(vals, starts))

    def __call__(
        self, p: NDArray[np.intp], w: NDArray[np.intp], s: NDArray[np.intp]
    ) -> NDArray[np.float64]:
        if self.tensor is not None:
            return np.asarray(self.tensor[p, w, s])
        if p.ndim == 1 and p.shape == w.shape == s.shape:
            return self._compute(p, w, s)
        shape = np.broadcast(p, w, s).shape
        p, w, s = (np.broadcast_to(a, shape).ravel() for a in (p, w, s))
        return self._compute(p, w, s).reshape(shape)

    def best_yaw(self, p: int, w: int, s: int) -> float:
        """The option of ``w`` achieving ``turn(p, w, s)`` (the first one on ties)."""
        t = np.arange(self.offsets[w], self.offsets[w + 1])
        index = int(np.argmin(self.into[p, t] + self.out[t, s]))
        return float(self.flat[t[index]])


def tour_time_s(cost: TourCost, order: Sequence[int]) -> float:
    """The revisit time [s] of the closed loop visiting ``order`` with the best yaws."""
    return _tour_time(cost.leg_s, _Turns(cost), np.asarray(order, dtype=np.intp))


def _tour_time(leg_s: NDArray[np.float64], turns: _Turns, tour: NDArray[np.intp]) -> float:
    n = tour.shape[0]
    if n <= 1:
        return 0.0
    nxt = np.roll(tour, -1)
    prv = np.roll(tour, 1)
    return float(leg_s[tour, nxt].sum() + turns(prv, tour, nxt).sum())


@dataclass(frozen=True, slots=True)
class Tour:
    """The chosen loop: ``order`` (waypoint indices) and ``yaw_rad[k]`` for ``order[k]``.

    ``iterations``: how many constructions (greedy, the ``initial`` loop, GRASP) were taken
    to a local optimum.

    ``lower_bound_s``: no loop over these waypoints is faster (the assignment bound, or the
    loop's own time when it was found by enumeration); ``nan`` when not computed.
    """

    order: tuple[int, ...]
    yaw_rad: tuple[float, ...]
    time_s: float
    iterations: int
    stop_reason: str
    lower_bound_s: float = math.nan


def edge_cost_s(cost: TourCost, turns: _Turns | None = None) -> NDArray[np.float64]:
    """``edge[i, j]``: travel i -> j plus the cheapest turn out of i toward j and into j [s].

    With one heading option per waypoint the loop time is exactly the sum of ``edge`` over
    the loop's edges (an asymmetric TSP); with more options it is a lower bound of it.
    """
    turns = _Turns(cost) if turns is None else turns
    return np.asarray(cost.leg_s + turns.out_min + turns.in_min)


def assignment_lower_bound_s(cost: TourCost, turns: _Turns | None = None) -> float:
    """A lower bound of the least loop time over all orders: the assignment relaxation.

    Every loop is an assignment of one successor to each waypoint, so the cheapest
    assignment under :func:`edge_cost_s` (scipy's ``linear_sum_assignment``) bounds every
    loop from below. Used to report how far the found order can be from optimal.
    """
    from scipy.optimize import linear_sum_assignment

    n = cost.size
    if n <= 1:
        return 0.0
    edge = edge_cost_s(cost, turns).copy()
    np.fill_diagonal(edge, np.inf)
    edge[~np.isfinite(edge)] = 1e12
    rows, cols = linear_sum_assignment(edge)
    return float(edge[rows, cols].sum())


def neighbour_lists(edge_s: NDArray[np.float64], k: int) -> NDArray[np.intp]:
    """Per waypoint its ``k`` nearest other waypoints by ``min(edge[i, j], edge[j, i])``.

    Symmetrised because the moves use a neighbour both as successor and as predecessor.
    """
    n = edge_s.shape[0]
    k = max(0, min(k, n - 1))
    if k == 0:
        return np.zeros((n, 0), dtype=np.intp)
    dist = np.minimum(edge_s, edge_s.T)
    np.fill_diagonal(dist, np.inf)
    part = np.argpartition(dist, k - 1, axis=1)[:, :k]
    order = np.argsort(np.take_along_axis(dist, part, axis=1), axis=1, kind="stable")
    return np.asarray(np.take_along_axis(part, order, axis=1), dtype=np.intp)


# --- the local search state ---------------------------------------------------------------
class _Search:
    """A loop under local search: order, positions, per-position turn costs and prefix sums.

    ``r_fwd[k]`` is the turn at position k in the loop's direction, ``r_bwd[k]`` the turn
    there if the loop ran the other way; ``c_fwd`` / ``c_bwd`` their cumulative sums over
    the loop doubled (so a cyclic stretch is one subtraction).
    """

    def __init__(
        self, leg_s: NDArray[np.float64], turns: _Turns, neighbours: NDArray[np.intp]
    ) -> None:
        self.leg = leg_s
        self.turns = turns
        self.nbr = neighbours
        self.n = int(leg_s.shape[0])
        self.tour = np.arange(self.n, dtype=np.intp)
        self.pos = np.arange(self.n, dtype=np.intp)
        self.cost = 0.0

    def set_tour(self, tour: NDArray[np.intp]) -> None:
        self.tour = np.asarray(tour, dtype=np.intp).copy()
        self.pos = np.empty(self.n, dtype=np.intp)
        self.pos[self.tour] = np.arange(self.n)
        self.refresh()

    def refresh(self) -> None:
        tour = self.tour
        prv, nxt = np.roll(tour, 1), np.roll(tour, -1)
        self.r_fwd = self.turns(prv, tour, nxt)
        self.r_bwd = self.turns(nxt, tour, prv)
        self.c_fwd = np.concatenate(([0.0], np.cumsum(np.concatenate((self.r_fwd, self.r_fwd)))))
        self.c_bwd = np.concatenate(([0.0], np.cumsum(np.concatenate((self.r_bwd, self.r_bwd)))))
        self.cost = float(self.leg[tour, nxt].sum() + self.r_fwd.sum())

    # -- 2-opt: reverse the cyclic stretch of ``length`` positions starting at position i --
    def two_opt_delta(self, i: NDArray[np.intp], length: NDArray[np.intp]) -> NDArray[np.float64]:
        """Exact change of the loop time; valid for 2 <= length <= N - 2."""
        n, tour, leg, turns, r_fwd = self.n, self.tour, self.leg, self.turns, self.r_fwd
        j = i + length - 1
        a2, a, b, b1 = tour[(i - 2) % n], tour[(i - 1) % n], tour[i % n], tour[(i + 1) % n]
        c1, c, d, d2 = tour[(j - 1) % n], tour[j % n], tour[(j + 1) % n], tour[(j + 2) % n]
        lo, hi = i + 1, j  # interior i+1 .. j-1 in the doubled cumulative sums
        old = (
            leg[a, b]
            + leg[c, d]
            + r_fwd[(i - 1) % n]
            + r_fwd[i % n]
            + r_fwd[j % n]
            + r_fwd[(j + 1) % n]
            + (self.c_fwd[hi] - self.c_fwd[lo])
        )
        new = (
            leg[a, c]
            + leg[b, d]
            + turns(a2, a, c)
            + turns(b1, b, d)
            + turns(a, c, c1)
            + turns(b, d, d2)
            + (self.c_bwd[hi] - self.c_bwd[lo])
        )
        return np.asarray(new - old)

    def apply_two_opt(self, i: int, length: int) -> None:
        idx = (i + np.arange(length)) % self.n
        self.tour[idx] = self.tour[idx[::-1]]
        self.pos[self.tour[idx]] = idx
        self.refresh()

    # -- Or-opt: move the segment of seg_len at position s to between positions q and q+1 --
    def or_opt_delta(
        self,
        s: NDArray[np.intp],
        seg_len: int,
        q: NDArray[np.intp],
        reverse: NDArray[np.bool_] | bool,
    ) -> NDArray[np.float64]:
        """Exact change; valid when ``(q - s) mod N`` is in ``[seg_len + 1, N - 3]``.

        ``reverse`` (per move or for all) inserts the segment the other way round.
        """
        n, tour, leg, turns, r_fwd = self.n, self.tour, self.leg, self.turns, self.r_fwd
        pp, p = tour[(s - 2) % n], tour[(s - 1) % n]
        nx, nn_ = tour[(s + seg_len) % n], tour[(s + seg_len + 1) % n]
        uu, u, v, vv = tour[(q - 1) % n], tour[q % n], tour[(q + 1) % n], tour[(q + 2) % n]
        seg = [tour[(s + k) % n] for k in range(seg_len)]
        old_seg = sum(r_fwd[(s + k) % n] for k in range(seg_len))
        delta = (
            leg[p, nx]
            - leg[p, seg[0]]
            - leg[seg[-1], nx]
            - leg[u, v]
            + turns(pp, p, nx)
            - r_fwd[(s - 1) % n]
            + turns(p, nx, nn_)
            - r_fwd[(s + seg_len) % n]
            - r_fwd[q % n]
            - r_fwd[(q + 1) % n]
            - old_seg
        )
        flip = np.broadcast_to(np.asarray(reverse, dtype=bool), np.shape(s))
        ys = [np.where(flip, seg[seg_len - 1 - k], seg[k]) for k in range(seg_len)]
        delta = delta + leg[u, ys[0]] + leg[ys[-1], v]
        delta = delta + turns(uu, u, ys[0]) + turns(ys[-1], v, vv)
        for k in range(seg_len):
            before = u if k == 0 else ys[k - 1]
            after = v if k == seg_len - 1 else ys[k + 1]
            delta = delta + turns(before, ys[k], after)
        return np.asarray(delta)

    # -- segment insertion (or-3opt): move a stretch of any length, direction kept --
    def segment_delta(
        self, s: NDArray[np.intp], length: NDArray[np.intp], q: NDArray[np.intp]
    ) -> NDArray[np.float64]:
        """Exact change of moving ``length`` positions from ``s`` to between ``q`` and ``q+1``.

        The stretch keeps its direction, so only the turns at its two ends and at the four
        waypoints around the two gaps change (O(1) per move whatever the length; inserting
        it reversed was tried and never paid on lanes, whose stops look along them). Valid
        for ``length >= 2`` when ``(q - s) mod N`` is in ``[length + 1, N - 3]``.
        """
        n, tour, leg, turns, r_fwd = self.n, self.tour, self.leg, self.turns, self.r_fwd
        e = s + length - 1
        pp, p = tour[(s - 2) % n], tour[(s - 1) % n]
        x0, x1 = tour[s % n], tour[(s + 1) % n]
        y1, y0 = tour[(e - 1) % n], tour[e % n]
        nx, nn_ = tour[(e + 1) % n], tour[(e + 2) % n]
        uu, u, v, vv = tour[(q - 1) % n], tour[q % n], tour[(q + 1) % n], tour[(q + 2) % n]
        old = (
            leg[p, x0]
            + leg[y0, nx]
            + leg[u, v]
            + r_fwd[(s - 1) % n]
            + r_fwd[(e + 1) % n]
            + r_fwd[q % n]
            + r_fwd[(q + 1) % n]
            + r_fwd[s % n]
            + r_fwd[e % n]
        )
        new = (
            leg[p, nx]
            + leg[u, x0]
            + leg[y0, v]
            + turns(pp, p, nx)
            + turns(p, nx, nn_)
            + turns(uu, u, x0)
            + turns(y0, v, vv)
            + turns(u, x0, x1)
            + turns(y1, y0, v)
        )
        return np.asarray(new - old)

    def apply_or_opt(self, s: int, seg_len: int, q: int, reverse: bool) -> None:
        self.set_tour(_apply_or_opt(self.tour, s, seg_len, q, reverse))

    def reverse(self) -> None:
        self.set_tour(self.tour[::-1])


def _apply_two_opt(tour: NDArray[np.intp], i: int, length: int) -> NDArray[np.intp]:
    n = tour.shape[0]
    idx = (i + np.arange(length)) % n
    out = tour.copy()
    out[idx] = tour[idx[::-1]]
    return out


def _apply_or_opt(
    tour: NDArray[np.intp], s: int, seg_len: int, q: int, reverse: bool
) -> NDArray[np.intp]:
    n = tour.shape[0]
    seg_pos = (s + np.arange(seg_len)) % n
    seg = tour[seg_pos]
    if reverse:
        seg = seg[::-1]
    after_node = tour[q]
    rest = np.delete(tour, seg_pos)
    at = int(np.nonzero(rest == after_node)[0][0])
    return np.concatenate((rest[: at + 1], seg, rest[at + 1 :]))


# --- one round of the neighbour-list local search -----------------------------------------
@dataclass(frozen=True, slots=True)
class _Moves:
    """Candidate moves of one kind, in node terms (positions change as moves are applied)."""

    delta: NDArray[np.float64]
    first: NDArray[np.intp]  # 2-opt: node at the stretch start; Or-opt: first segment node
    last: NDArray[np.intp]  # 2-opt: node at the stretch end; Or-opt: last segment node
    after: NDArray[np.intp]  # Or-opt: insert after this node (2-opt: unused, -1)
    seg_len: int  # 0 for 2-opt, -1 for segment insertion (lengths in ``lengths``)
    reverse: NDArray[np.bool_]  # Or-opt: insert the segment reversed
    lengths: NDArray[np.intp] | None = None  # segment insertion: per-move stretch length


def _two_opt_moves(search: _Search, active: NDArray[np.intp]) -> _Moves:
    n, pos, nbr, tour = search.n, search.pos, search.nbr, search.tour
    k = nbr.shape[1]
    src = np.repeat(active, k)
    cand = nbr[active].ravel()
    # new edge src -> cand (stretch after src up to cand) and cand-side twin (b -> d)
    i = np.concatenate(((pos[src] + 1) % n, pos[src]))
    j = np.concatenate((pos[cand], (pos[cand] - 1) % n))
    length = (j - i) % n + 1
    # the complement stretch: the same pair of new edges, loop direction the other way
    i = np.concatenate((i, (j + 1) % n))
    length = np.concatenate((length, n - length))
    ok = (length >= 2) & (length <= n - 2)
    i, length = i[ok], length[ok]
    delta = search.two_opt_delta(i, length)
    empty = np.full(i.shape, -1, dtype=np.intp)
    return _Moves(delta, tour[i], tour[(i + length - 1) % n], empty, 0, empty >= 0)


def _or_opt_moves(search: _Search, active: NDArray[np.intp], seg_len: int) -> _Moves | None:
    n, pos, nbr, tour = search.n, search.pos, search.nbr, search.tour
    if n < seg_len + 5:
        return None
    starts = np.unique(np.concatenate([(pos[active] - off) % n for off in range(seg_len)]))
    x0, xl = tour[starts], tour[(starts + seg_len - 1) % n]
    k = nbr.shape[1]
    s_rep = np.repeat(starts, k)
    near0, near_l = nbr[x0].ravel(), nbr[xl].ravel()
    prev = tour[(pos - 1) % n]  # predecessor of every node
    combos = [(near0, False), (prev[near0], True)]  # u -> x0 ... / ... x0 -> v
    if seg_len > 1:
        combos += [(near_l, True), (prev[near_l], False)]
    after = np.concatenate([c[0] for c in combos])
    reverse = np.concatenate([np.full(c[0].shape, c[1] and seg_len > 1) for c in combos])
    s_all = np.tile(s_rep, len(combos))
    q = pos[after]
    offset = (q - s_all) % n
    ok = (offset >= seg_len + 1) & (offset <= n - 3)
    s_ok, q_ok, rev_ok = s_all[ok], q[ok], reverse[ok]
    delta = search.or_opt_delta(s_ok, seg_len, q_ok, rev_ok)
    last = tour[(s_ok + seg_len - 1) % n]
    return _Moves(delta, tour[s_ok], last, tour[q_ok], seg_len, rev_ok)


def _segment_moves(search: _Search, active: NDArray[np.intp], max_len: int) -> _Moves | None:
    """Segment insertion (or-3opt) of stretches of 4 .. ``max_len`` waypoints, direction kept.

    A stretch starting at an active waypoint ``x`` is inserted after a neighbour ``u`` of
    ``x`` (new edge ``u -> x``), a stretch ending at an active ``y`` before a neighbour ``v``
    of ``y`` (new edge ``y -> v``). This moves whole lanes of a sweep, which 1-3 waypoint
    Or-opt cannot, and without the turn cost a 2-opt reversal of a lane pays.
    """
    n, pos, nbr, tour = search.n, search.pos, search.nbr, search.tour
    max_len = min(max_len, n - 5)
    if max_len < 4 or active.shape[0] == 0:
        return None
    k = nbr.shape[1]
    lengths = np.arange(4, max_len + 1, dtype=np.intp)
    node = np.repeat(pos[active], k)  # position of the active waypoint
    near = pos[nbr[active].ravel()]  # position of its neighbour
    here = np.repeat(node, lengths.size)
    there = np.repeat(near, lengths.size)
    ell = np.tile(lengths, node.shape[0])
    # (stretch start, insert after): the active waypoint first of the stretch with the new
    # edge u -> first (u the neighbour), or last of it with last -> v (v the neighbour)
    s_all = np.concatenate((here, here - ell + 1)) % n
    q_all = np.concatenate((there, there - 1)) % n
    l_all = np.tile(ell, 2)
    offset = (q_all - s_all) % n
    ok = (offset >= l_all + 1) & (offset <= n - 3)
    s_ok, q_ok, l_ok = s_all[ok], q_all[ok], l_all[ok]
    delta = search.segment_delta(s_ok, l_ok, q_ok)
    keep = delta < -_EPS  # only improving ones matter; keeps the round's arrays small
    s_ok, q_ok, l_ok, delta = s_ok[keep], q_ok[keep], l_ok[keep], delta[keep]
    last = tour[(s_ok + l_ok - 1) % n]
    never = np.zeros(s_ok.shape, dtype=bool)
    return _Moves(delta, tour[s_ok], last, tour[q_ok], -1, never, l_ok)


def _improve_round(search: _Search, active: NDArray[np.intp]) -> NDArray[np.intp]:
    """Evaluate the moves around ``active``, apply the improving ones; return touched nodes."""
    n = search.n
    kinds = [_two_opt_moves(search, active)]
    for seg_len in (1, 2, 3):
        moves = _or_opt_moves(search, active, seg_len)
        if moves is not None:
            kinds.append(moves)
    segments = _segment_moves(search, active, _SEGMENT_MAX)
    if segments is not None:
        kinds.append(segments)
    flat_delta = np.concatenate([m.delta for m in kinds])
    kind_of = np.concatenate([np.full(m.delta.shape, k) for k, m in enumerate(kinds)])
    index_of = np.concatenate([np.arange(m.delta.shape[0]) for m in kinds])
    improving = np.nonzero(flat_delta < -_EPS)[0]
    if improving.shape[0] == 0:
        return np.zeros(0, dtype=np.intp)
    improving = improving[np.argsort(flat_delta[improving], kind="stable")]
    touched = np.zeros(n, dtype=bool)
    for flat in improving:
        moves = kinds[int(kind_of[flat])]
        m = int(index_of[flat])
        first, last = int(moves.first[m]), int(moves.last[m])
        pos, tour = search.pos, search.tour
        if moves.seg_len == 0:
            i = int(pos[first])
            length = (int(pos[last]) - i) % n + 1
            a, d = int(tour[(i - 1) % n]), int(tour[(i + length) % n])
            keys: tuple[int, ...] = (a, first, last, d)
            if touched[list(keys)].any() or not 2 <= length <= n - 2:
                continue
            delta = float(search.two_opt_delta(np.array([i]), np.array([length]))[0])
            if delta >= -_EPS:
                continue
            search.apply_two_opt(i, length)
        else:
            seg_len, after = moves.seg_len, int(moves.after[m])
            if moves.lengths is not None:
                seg_len = int(moves.lengths[m])
            s = int(pos[first])
            if int(tour[(s + seg_len - 1) % n]) != last:
                continue  # the segment was broken up by an earlier move
            q = int(pos[after])
            offset = (q - s) % n
            if not seg_len + 1 <= offset <= n - 3:
                continue
            keys = (
                int(tour[(s - 1) % n]),
                first,
                last,
                int(tour[(s + seg_len) % n]),
                after,
                int(tour[(q + 1) % n]),
            )
            if touched[list(keys)].any():
                continue
            reverse = bool(moves.reverse[m])
            if moves.lengths is not None:
                delta = float(
                    search.segment_delta(np.array([s]), np.array([seg_len]), np.array([q]))[0]
                )
            else:
                delta = float(
                    search.or_opt_delta(np.array([s]), seg_len, np.array([q]), reverse)[0]
                )
            if delta >= -_EPS:
                continue
            search.apply_or_opt(s, seg_len, q, reverse)
        touched[list(keys)] = True
    hit = np.nonzero(touched)[0]
    # their loop neighbours' turns changed too
    around = np.concatenate([search.tour[(search.pos[hit] + off) % n] for off in (-2, -1, 0, 1, 2)])
    return np.unique(around)


def _local_search(
    search: _Search,
    active: NDArray[np.intp] | None,
    deadline: float,
    should_stop: Callable[[], bool] | None,
    *,
    verify: bool = True,
) -> bool:
    """Neighbour-list 2-opt + Or-opt + whole-loop reversal to a local optimum.

    ``active`` is the set of waypoints whose moves to look at first (``None``: all). Turns
    make a move's delta depend on more than its end points, so the don't-look bits can miss
    a move; with ``verify`` a final round over all waypoints makes the result a true local
    optimum of the neighbour-list moves. Returns whether the search was cut short by the
    deadline or ``should_stop``.
    """
    n = search.n
    if n < 5:
        return False
    current = np.arange(n, dtype=np.intp) if active is None else np.unique(active)
    max_rounds = 50 * n + 100  # every applied move strictly improves; a safety net
    clean = False  # the last round looked at every waypoint and found nothing
    for _ in range(max_rounds):
        if time.perf_counter() > deadline or (should_stop is not None and should_stop()):
            return True
        if current.shape[0] == 0:
            if float(search.r_bwd.sum()) < float(search.r_fwd.sum()) - _EPS:
                search.reverse()
                current = np.arange(n, dtype=np.intp)
                continue
            if clean or not verify:
                return False
            current = np.arange(n, dtype=np.intp)
        full = current.shape[0] == n
        current = _improve_round(search, current)
        clean = full and current.shape[0] == 0
    return False


# --- constructions and kicks ----------------------------------------------------------------
def _grasp_construct(
    leg_s: NDArray[np.float64],
    turns: _Turns,
    first: int,
    rng: np.random.Generator,
    alpha: float,
) -> NDArray[np.intp]:
    """Randomised greedy: from the last node pick among the cheapest next steps (RCL).

    The cost of a step is its travel time plus the turn it causes at the current waypoint;
    ``alpha = 0`` is the plain greedy nearest neighbour (no random draw).
    """
    n = leg_s.shape[0]
    tour = [first]
    left = np.ones(n, dtype=bool)
    left[first] = False
    prev = first
    for _ in range(n - 1):
        cur = tour[-1]
        cand = np.nonzero(left)[0]
        score = leg_s[cur, cand]
        if len(tour) >= 2:
            score = score + turns(np.full(cand.shape, prev), np.full(cand.shape, cur), cand)
        if alpha <= 0:
            pick = int(cand[int(np.argmin(score))])
        else:
            lo, hi = float(score.min()), float(score.max())
            rcl = cand[score <= lo + alpha * (hi - lo) + _EPS]
            pick = int(rcl[int(rng.integers(rcl.shape[0]))])
        prev = cur
        tour.append(pick)
        left[pick] = False
    return np.asarray(tour, dtype=np.intp)


def _double_bridge(
    tour: NDArray[np.intp], rng: np.random.Generator, window: int
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Exchange two adjacent stretches near a random position (A B C D -> A C B D).

    Keeps every stretch's direction (cheap under direction-dependent turns). Returns the
    kicked loop and the waypoints next to the three cuts (to look at first).
    """
    n = tour.shape[0]
    start = int(rng.integers(n))
    rolled = np.roll(tour, -start)
    span = max(3, min(n - 1, window))
    o1, o2, o3 = sorted(int(v) for v in rng.choice(np.arange(1, span + 1), 3, replace=False))
    kicked = np.concatenate((rolled[:o1], rolled[o2:o3], rolled[o1:o2], rolled[o3:]))
    cuts = np.array([o1 - 1, o1, o2 - 1, o2, o3 - 1, o3 % n, n - 1, 0])
    return kicked, np.unique(rolled[cuts])


def _brute_force(leg_s: NDArray[np.float64], turns: _Turns, first: int) -> NDArray[np.intp]:
    n = leg_s.shape[0]
    others = [k for k in range(n) if k != first]
    best_t, best = math.inf, np.arange(n)
    for perm in itertools.permutations(others):
        tour = np.asarray((first, *perm), dtype=np.intp)
        value = _tour_time(leg_s, turns, tour)
        if value < best_t - _EPS:
            best_t, best = value, tour
    return best


def default_kicks(n: int) -> int:
    """How many iterated-local-search kicks ``order_tour`` tries by default for N waypoints.

    None while GRASP restarts run (small N: they find the same loops faster); above that
    ``20 N``, ending early after ``_KICK_STALE`` kicks in a row that did not shorten the
    loop by ``_KICK_PROGRESS`` of its time, and in practice often bounded by the budget.
    """
    return 0 if n <= _GRASP_MAX_N else 20 * n


@dataclass(slots=True, eq=False)
class _Run:
    """One ``order_tour`` search: the loop under local search, the best loop so far.

    ``reason`` is why the search ended (``None`` while it goes on); ``done`` counts the
    constructions taken to a local optimum.
    """

    search: _Search
    rng: np.random.Generator
    first: int
    deadline: float
    should_stop: Callable[[], bool] | None
    best: NDArray[np.intp] = dataclass_field(default_factory=lambda: np.zeros(0, np.intp))
    best_t: float = math.inf
    done: int = 0
    reason: str | None = None

    def stopped(self) -> str | None:
        if time.perf_counter() > self.deadline:
            return "time_budget"
        if self.should_stop is not None and self.should_stop():
            return "should_stop"
        return None

    def optimise(self, tour: NDArray[np.intp], deadline: float) -> bool:
        """Take ``tour`` to a local optimum (within ``deadline``); keep it if best; cut?"""
        self.search.set_tour(tour)
        cut = _local_search(self.search, None, deadline, self.should_stop)
        self.done += 1
        if self.search.cost < self.best_t - _EPS:
            self.best, self.best_t = self.search.tour.copy(), self.search.cost
        return cut

    def greedy(self, alpha: float) -> NDArray[np.intp]:
        search = self.search
        return _grasp_construct(search.leg, search.turns, self.first, self.rng, alpha)


def _first_optima(run: _Run, start_tour: NDArray[np.intp] | None) -> None:
    """The local optima of the greedy loop and of ``start_tour`` (the selection's loop).

    Above ``_GRASP_MAX_N`` waypoints with a loop of its own (a lane sweep, a
    cheapest-insertion loop), that loop's local optimum comes first and is always reached;
    the greedy loop's gets what is left of the budget (it rarely wins on such instances and
    its local search costs as much as the budget). Otherwise the greedy loop's local optimum
    is always reached (a greedy loop alone can be far from it, and the local search is
    fast: < 1 s for N = 850), then ``start_tour``'s. Only ``should_stop`` cuts them.
    """
    if start_tour is not None and run.search.n > _GRASP_MAX_N:
        cut = run.optimise(start_tour, math.inf)
        run.reason = "should_stop" if cut else run.stopped()
        if run.reason is None and run.optimise(run.greedy(0.0), run.deadline):
            run.reason = run.stopped() or "time_budget"
        return
    cut = run.optimise(run.greedy(0.0), math.inf)
    if start_tour is not None:
        if cut:  # counted, never searched: the caller asked to stop
            run.search.set_tour(start_tour)
            run.done += 1
            if run.search.cost < run.best_t - _EPS:
                run.best, run.best_t = run.search.tour.copy(), run.search.cost
        else:
            cut = run.optimise(start_tour, math.inf)
    run.reason = "should_stop" if cut else None


def _grasp_restarts(run: _Run, restarts: int, alpha: float) -> None:
    """GRASP: randomised greedy constructions, each to a local optimum, until stale."""
    stale = 0
    for _ in range(max(0, restarts)):
        run.reason = run.reason or run.stopped()
        if run.reason or stale >= _GRASP_STALE:
            break
        stale += 1
        best_t = run.best_t
        cut = run.optimise(run.greedy(alpha), run.deadline)
        if run.best_t < best_t:
            stale = 0
        if cut:
            run.reason = run.stopped() or "time_budget"


def _kick_rounds(run: _Run, kicks: int, stall_rule: bool) -> None:
    """Iterated local search from the best loop: double-bridge kicks near a random place.

    A kick is kept when the loop got shorter; with ``stall_rule`` the kicks end after
    ``_KICK_STALE`` in a row that did not shorten it by ``_KICK_PROGRESS``.
    """
    search = run.search
    search.set_tour(run.best)
    stale = 0
    for _ in range(kicks):
        run.reason = run.reason or run.stopped()
        if run.reason or (stall_rule and stale >= _KICK_STALE):
            break
        stale += 1
        kicked, around = _double_bridge(search.tour, run.rng, _KICK_WINDOW)
        search.set_tour(kicked)
        cut = _local_search(search, around, run.deadline, run.should_stop, verify=False)
        if search.cost < run.best_t - _EPS:
            if search.cost < run.best_t * (1.0 - _KICK_PROGRESS):
                stale = 0
            run.best, run.best_t = search.tour.copy(), search.cost
        else:
            search.set_tour(run.best)
        if cut:
            run.reason = run.stopped() or "time_budget"


def order_tour(
    cost: TourCost,
    *,
    rng: np.random.Generator,
    should_stop: Callable[[], bool] | None = None,
    time_budget_s: float = 1.0,
    alpha: float = 0.3,
    iterations: int = 32,
    first: int = 0,
    kicks: int | None = None,
    initial: Sequence[int] | None = None,
) -> Tour:
    """The loop of least revisit time found by GRASP / iterated local search, with its yaws.

    ``order[0] == first`` (the loop is rotated so). Up to 7 waypoints are solved exactly by
    enumeration. Otherwise the greedy loop is taken to its local optimum (always, unless
    ``should_stop`` says so); up to ``_GRASP_MAX_N`` waypoints and without ``initial``,
    ``iterations - 1`` more GRASP constructions each get a local search (ending after
    ``_GRASP_STALE`` in a row that found nothing better); then ``kicks`` (default
    :func:`default_kicks`) iterated-local-search kicks refine the best loop.
    ``initial`` (a permutation of the waypoints, e.g. a selection's lane sweep) is one more
    construction: it is also taken to its local optimum (never cut by the budget) and the
    better of the two local optima seeds the rest. Above ``_GRASP_MAX_N`` waypoints the
    ``initial`` loop goes first and the greedy loop's local search counts against the
    budget (on such instances the selection's loop was the better start, and the greedy's
    local search alone took about the whole budget). Every move the search applies shortens
    the loop, so the result is never slower than ``initial`` with its best yaws.
    ``time_budget_s`` bounds everything after the first local optimum and ``should_stop``
    everything; both end the search with the best loop so far (``stop_reason`` says which).
    """
    n = cost.size
    if n == 0:
        return Tour((), (), 0.0, 0, "empty", 0.0)
    if not 0 <= first < n:
        raise ValueError(f"first waypoint {first} out of range for {n} waypoints")
    start_tour: NDArray[np.intp] | None = None
    if initial is not None:
        start_tour = np.asarray(list(initial), dtype=np.intp).reshape(-1)
        if start_tour.shape[0] != n or not np.array_equal(np.sort(start_tour), np.arange(n)):
            raise ValueError(f"initial order must be a permutation of the {n} waypoints")
    deadline = time.perf_counter() + max(0.0, time_budget_s)
    turns = _Turns(cost)
    leg_s = cost.leg_s
    search = _Search(leg_s, turns, neighbour_lists(edge_cost_s(cost, turns), _NEIGHBOURS))
    run = _Run(search, rng, first, deadline, should_stop)
    if n <= 7:
        run.best, run.done, run.reason = _brute_force(leg_s, turns, first), 1, "exact"
    else:
        _first_optima(run, start_tour)
        # GRASP restarts only without a loop of the caller's: after the two local optima
        # (the greedy's and the selection's) they never found a better loop on the
        # benchmark cases, and they cost more than both
        restarts = iterations - 1 if n <= _GRASP_MAX_N and start_tour is None else 0
        _grasp_restarts(run, restarts, alpha)
        _kick_rounds(run, default_kicks(n) if kicks is None else kicks, kicks is None)
    best = run.best
    stop_reason = run.reason or "iterations"
    done = run.done
    # rotate so that `first` leads (the loop is cyclic; direction is kept)
    shift = int(np.nonzero(best == first)[0][0])
    best = np.roll(best, -shift)
    yaws = tuple(
        turns.best_yaw(int(best[k - 1]), int(best[k]), int(best[(k + 1) % n])) for k in range(n)
    )
    time_s = _tour_time(leg_s, turns, best)
    bound = math.nan  # small loops: not worth importing scipy.optimize for
    if stop_reason == "exact":
        bound = time_s
    elif n > _GRASP_MAX_N:
        bound = assignment_lower_bound_s(cost, turns)
    return Tour(tuple(int(v) for v in best), yaws, time_s, done, stop_reason, bound)
