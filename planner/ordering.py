"""Visiting order and camera headings of the patrol loop: GRASP + 2-opt + Or-opt (paper Step 4).

The objective is the evaluator's revisit time of the closed loop (``docs/metrics.md``)::

    T = sum_k D[w_k, w_k+1] / v_lin + sum_k turn(w_k-1, w_k, w_k+1) / v_ang

where ``D`` is the geodesic distance matrix (:func:`planner.paths.geodesic_matrix`) and the
turn at a waypoint ``w`` between predecessor ``p`` and successor ``s`` is
``min over yaw in options(w) of |arrive[p, w] -> yaw| + |yaw -> depart[w, s]|``: for a fixed
order the best camera heading of each waypoint is a 1-D choice given its arrival and
departure headings, so choosing the order *is* choosing the headings, and the local search
optimises both together.

Because headings depend on the travel direction, the cost is not symmetric under reversing
a stretch of the tour: the 2-opt delta re-prices every turn inside the reversed segment
(prefix sums of the forward and backward turn costs make that O(1) per move) and Or-opt
re-prices the moved segment in both orientations. Deltas are evaluated for all moves of a
kind at once with numpy; the best improving move is applied until none is left.

GRASP: ``iterations`` randomised greedy constructions (restricted candidate list: the
candidates within ``alpha`` of the cheapest next step, after Feo & Resende), each followed by
the local search; the best tour wins. Deterministic for a given ``rng`` seed as long as
neither ``time_budget_s`` nor ``should_stop`` cut the search short (both end it early and
return the best tour so far).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

__all__ = ["Tour", "TourCost", "order_tour", "tour_cost", "tour_time_s", "turn_angle"]

_TENSOR_MAX_N = 160  # precompute the N^3 turn tensor up to this many waypoints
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
    """Vectorised turn cost ``turn(p, w, s)`` [s] and the yaw achieving it."""

    def __init__(self, cost: TourCost) -> None:
        n = cost.size
        k_max = max((o.size for o in cost.options_rad), default=1)
        opts = np.full((n, k_max), np.nan)
        for i, o in enumerate(cost.options_rad):
            opts[i, : o.size] = o
        self.opts = opts
        self.arrive = cost.arrive_rad
        self.depart = cost.depart_rad
        self.v_ang = cost.v_ang_radps
        self.tensor: NDArray[np.float64] | None = None
        if 0 < n <= _TENSOR_MAX_N:
            ws = np.arange(n)
            p_idx, w_idx, s_idx = np.meshgrid(ws, ws, ws, indexing="ij")
            self.tensor = self._compute(p_idx.ravel(), w_idx.ravel(), s_idx.ravel())[0].reshape(
                n, n, n
            )

    def _compute(
        self, p: NDArray[np.intp], w: NDArray[np.intp], s: NDArray[np.intp]
    ) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
        arr = self.arrive[p, w][:, None]
        dep = self.depart[w, s][:, None]
        opts = self.opts[w]
        into = np.where(np.isnan(arr), 0.0, turn_angle(arr, opts))
        out = np.where(np.isnan(dep), 0.0, turn_angle(opts, dep))
        total = np.where(np.isnan(opts), np.inf, into + out)
        best = np.argmin(total, axis=1)
        return total[np.arange(total.shape[0]), best] / self.v_ang, best

    def __call__(
        self, p: NDArray[np.intp], w: NDArray[np.intp], s: NDArray[np.intp]
    ) -> NDArray[np.float64]:
        if self.tensor is not None:
            return np.asarray(self.tensor[p, w, s])
        shape = np.broadcast(p, w, s).shape
        p, w, s = (np.broadcast_to(a, shape).ravel() for a in (p, w, s))
        return self._compute(p, w, s)[0].reshape(shape)

    def best_yaw(self, p: int, w: int, s: int) -> float:
        index = self._compute(np.array([p]), np.array([w]), np.array([s]))[1][0]
        return float(self.opts[w, index])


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
    """The chosen loop: ``order`` (waypoint indices) and ``yaw_rad[k]`` for ``order[k]``."""

    order: tuple[int, ...]
    yaw_rad: tuple[float, ...]
    time_s: float
    iterations: int
    stop_reason: str


# --- local search -------------------------------------------------------------------------
@dataclass(frozen=True, slots=True, eq=False)
class _MoveIndex:
    """Tour positions touched by every 2-opt and Or-opt move of an N-waypoint loop (mod N)."""

    two_opt: dict[str, NDArray[np.intp]]
    or_opt: tuple[dict[str, NDArray[np.intp]], ...]


@lru_cache(maxsize=8)
def _move_index(n: int) -> _MoveIndex:
    two: dict[str, NDArray[np.intp]] = {}
    if n >= 4:
        i_grid, len_grid = np.meshgrid(np.arange(n), np.arange(2, n - 1), indexing="ij")
        i, length = i_grid.ravel(), len_grid.ravel()
        j = i + length - 1
        two = {
            "i": i,
            "length": length,
            "a2": (i - 2) % n,
            "a": (i - 1) % n,
            "b": i % n,
            "b1": (i + 1) % n,
            "c1": (j - 1) % n,
            "c": j % n,
            "d": (j + 1) % n,
            "d2": (j + 2) % n,
            # interior i+1 .. j-1 in the doubled cumulative-sum array
            "lo": i + 1,
            "hi": j,
        }
    ors: list[dict[str, NDArray[np.intp]]] = []
    for seg_len in (1, 2, 3):
        count = n - seg_len - 3
        if count < 1:
            ors.append({})
            continue
        s_grid, m_grid = np.meshgrid(np.arange(n), np.arange(count), indexing="ij")
        s, m = s_grid.ravel(), m_grid.ravel()
        q = s + seg_len + 1 + m  # insertion after position q (q + 1 <= s - 2 + n)
        entry = {
            "s": s,
            "q": q % n,
            "pp": (s - 2) % n,
            "p": (s - 1) % n,
            "nx": (s + seg_len) % n,
            "nn": (s + seg_len + 1) % n,
            "uu": (q - 1) % n,
            "u": q % n,
            "v": (q + 1) % n,
            "vv": (q + 2) % n,
        }
        for k in range(seg_len):
            entry[f"x{k}"] = (s + k) % n
        ors.append(entry)
    return _MoveIndex(two, tuple(ors))


def _best_two_opt(
    leg_s: NDArray[np.float64],
    turns: _Turns,
    tour: NDArray[np.intp],
    r_fwd: NDArray[np.float64],
    r_bwd: NDArray[np.float64],
) -> tuple[float, int, int]:
    """Best 2-opt move: reverse the cyclic segment of ``length`` starting at position i."""
    n = tour.shape[0]
    if n < 4:
        return 0.0, -1, -1
    ix = _move_index(n).two_opt
    c_fwd = np.concatenate(([0.0], np.cumsum(np.concatenate((r_fwd, r_fwd)))))
    c_bwd = np.concatenate(([0.0], np.cumsum(np.concatenate((r_bwd, r_bwd)))))
    a2, a, b, b1 = tour[ix["a2"]], tour[ix["a"]], tour[ix["b"]], tour[ix["b1"]]
    c1, c, d, d2 = tour[ix["c1"]], tour[ix["c"]], tour[ix["d"]], tour[ix["d2"]]
    old = (
        leg_s[a, b]
        + leg_s[c, d]
        + r_fwd[ix["a"]]
        + r_fwd[ix["b"]]
        + r_fwd[ix["c"]]
        + r_fwd[ix["d"]]
        + (c_fwd[ix["hi"]] - c_fwd[ix["lo"]])
    )
    new = (
        leg_s[a, c]
        + leg_s[b, d]
        + turns(a2, a, c)
        + turns(b1, b, d)
        + turns(a, c, c1)
        + turns(b, d, d2)
        + (c_bwd[ix["hi"]] - c_bwd[ix["lo"]])
    )
    delta = new - old
    k = int(np.argmin(delta))
    return float(delta[k]), int(ix["i"][k]), int(ix["length"][k])


def _apply_two_opt(tour: NDArray[np.intp], i: int, length: int) -> NDArray[np.intp]:
    n = tour.shape[0]
    idx = (i + np.arange(length)) % n
    out = tour.copy()
    out[idx] = tour[idx[::-1]]
    return out


def _best_or_opt(
    leg_s: NDArray[np.float64],
    turns: _Turns,
    tour: NDArray[np.intp],
    r_fwd: NDArray[np.float64],
) -> tuple[float, int, int, int, bool]:
    """Best Or-opt move: segment (start s, length 1-3) moved between q and q + 1, maybe reversed."""
    n = tour.shape[0]
    best: tuple[float, int, int, int, bool] = (0.0, -1, -1, -1, False)
    for seg_len, ix in zip((1, 2, 3), _move_index(n).or_opt, strict=True):
        if not ix:
            continue
        pp, p, nx, nn_ = tour[ix["pp"]], tour[ix["p"]], tour[ix["nx"]], tour[ix["nn"]]
        uu, u, v, vv = tour[ix["uu"]], tour[ix["u"]], tour[ix["v"]], tour[ix["vv"]]
        seg = [tour[ix[f"x{k}"]] for k in range(seg_len)]
        old_seg_r = sum(r_fwd[ix[f"x{k}"]] for k in range(seg_len))
        common = (
            leg_s[p, nx]
            - leg_s[p, seg[0]]
            - leg_s[seg[-1], nx]
            - leg_s[u, v]
            + turns(pp, p, nx)
            - r_fwd[ix["p"]]
            + turns(p, nx, nn_)
            - r_fwd[ix["nx"]]
            - r_fwd[ix["u"]]
            - r_fwd[ix["v"]]
            - old_seg_r
        )
        for reverse in (False, True) if seg_len > 1 else (False,):
            ys = seg[::-1] if reverse else seg
            delta = common + leg_s[u, ys[0]] + leg_s[ys[-1], v]
            delta = delta + turns(uu, u, ys[0]) + turns(ys[-1], v, vv)
            for k in range(seg_len):
                before = u if k == 0 else ys[k - 1]
                after = v if k == seg_len - 1 else ys[k + 1]
                delta = delta + turns(before, ys[k], after)
            k_best = int(np.argmin(delta))
            if delta[k_best] < best[0]:
                best = (
                    float(delta[k_best]),
                    int(ix["s"][k_best]),
                    seg_len,
                    int(ix["q"][k_best]),
                    reverse,
                )
    return best


def _apply_or_opt(
    tour: NDArray[np.intp], s: int, seg_len: int, q: int, reverse: bool
) -> NDArray[np.intp]:
    n = tour.shape[0]
    seg_pos = [(s + k) % n for k in range(seg_len)]
    seg = [int(tour[k]) for k in seg_pos]
    if reverse:
        seg.reverse()
    after_node = int(tour[q])
    rest = [int(tour[k]) for k in range(n) if k not in seg_pos]
    at = rest.index(after_node)
    return np.asarray(rest[: at + 1] + seg + rest[at + 1 :], dtype=np.intp)


def _local_search(
    leg_s: NDArray[np.float64],
    turns: _Turns,
    tour: NDArray[np.intp],
    deadline: float,
    should_stop: Callable[[], bool] | None,
) -> tuple[NDArray[np.intp], bool]:
    """2-opt + Or-opt (best improvement) and whole-loop reversal until a local optimum.

    Returns the tour and whether the search was cut short by the deadline or should_stop.
    """
    n = tour.shape[0]
    max_moves = 50 * n + 100  # bound: every move strictly improves, this is a safety net
    for _ in range(max_moves):
        if time.perf_counter() > deadline or (should_stop is not None and should_stop()):
            return tour, True
        prv, nxt = np.roll(tour, 1), np.roll(tour, -1)
        r_fwd = turns(prv, tour, nxt)
        r_bwd = turns(nxt, tour, prv)
        d2, i, length = _best_two_opt(leg_s, turns, tour, r_fwd, r_bwd)
        d3, s, seg_len, q, reverse = _best_or_opt(leg_s, turns, tour, r_fwd)
        if min(d2, d3) >= -_EPS:
            reversed_tour = tour[::-1].copy()
            if _tour_time(leg_s, turns, reversed_tour) < _tour_time(leg_s, turns, tour) - _EPS:
                tour = reversed_tour
                continue
            return tour, False
        if d2 <= d3:
            tour = _apply_two_opt(tour, i, length)
        else:
            tour = _apply_or_opt(tour, s, seg_len, q, reverse)
    return tour, False


def _grasp_construct(
    leg_s: NDArray[np.float64],
    turns: _Turns,
    first: int,
    rng: np.random.Generator,
    alpha: float,
) -> NDArray[np.intp]:
    """Randomised greedy: from the last node pick among the cheapest next steps (RCL)."""
    n = leg_s.shape[0]
    tour = [first]
    left = np.ones(n, dtype=bool)
    left[first] = False
    prev = first
    while left.any():
        cur = tour[-1]
        cand = np.nonzero(left)[0]
        score = leg_s[cur, cand]
        if len(tour) >= 2:
            score = score + turns(np.full(cand.shape, prev), np.full(cand.shape, cur), cand)
        lo, hi = float(score.min()), float(score.max())
        rcl = cand[score <= lo + alpha * (hi - lo) + _EPS]
        pick = int(rcl[int(rng.integers(rcl.shape[0]))]) if alpha > 0 else int(cand[0])
        if alpha <= 0:
            pick = int(cand[int(np.argmin(score))])
        prev = cur
        tour.append(pick)
        left[pick] = False
    return np.asarray(tour, dtype=np.intp)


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


def order_tour(
    cost: TourCost,
    *,
    rng: np.random.Generator,
    should_stop: Callable[[], bool] | None = None,
    time_budget_s: float = 1.0,
    alpha: float = 0.3,
    iterations: int = 32,
    first: int = 0,
) -> Tour:
    """The loop of least revisit time found by GRASP + 2-opt + Or-opt, with its camera yaws.

    ``order[0] == first`` (the loop is rotated so). Up to 7 waypoints are solved exactly by
    enumeration. ``time_budget_s`` and ``should_stop`` end the search early with the best
    tour so far (``stop_reason`` says which); at least one construction is always finished.
    """
    n = cost.size
    if n == 0:
        return Tour((), (), 0.0, 0, "empty")
    if not 0 <= first < n:
        raise ValueError(f"first waypoint {first} out of range for {n} waypoints")
    started = time.perf_counter()
    deadline = started + max(0.0, time_budget_s)
    turns = _Turns(cost)
    leg_s = cost.leg_s
    stop_reason = "iterations"
    done = 0
    if n <= 7:
        best = _brute_force(leg_s, turns, first)
        done, stop_reason = 1, "exact"
    else:
        best = _grasp_construct(leg_s, turns, first, rng, 0.0)
        best, cut = _local_search(leg_s, turns, best, math.inf if n <= 12 else deadline, None)
        best_t = _tour_time(leg_s, turns, best)
        done = 1
        for _ in range(max(0, iterations - 1)):
            if time.perf_counter() > deadline:
                stop_reason = "time_budget"
                break
            if should_stop is not None and should_stop():
                stop_reason = "should_stop"
                break
            tour = _grasp_construct(leg_s, turns, first, rng, alpha)
            tour, cut = _local_search(leg_s, turns, tour, deadline, should_stop)
            value = _tour_time(leg_s, turns, tour)
            done += 1
            if value < best_t - _EPS:
                best, best_t = tour, value
            if cut:
                stop_reason = "time_budget" if time.perf_counter() > deadline else "should_stop"
                break
    # rotate so that `first` leads (the loop is cyclic; direction is kept)
    shift = int(np.nonzero(best == first)[0][0])
    best = np.roll(best, -shift)
    yaws = tuple(
        turns.best_yaw(int(best[k - 1]), int(best[k]), int(best[(k + 1) % n])) for k in range(n)
    )
    return Tour(
        tuple(int(v) for v in best), yaws, _tour_time(leg_s, turns, best), done, stop_reason
    )
