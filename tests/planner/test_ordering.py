"""Ordering: exact move deltas, optimality on small cases, scaling machinery, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fare_patrol.planner import ordering
from fare_patrol.planner.ordering import neighbour_lists, order_tour, tour_cost, tour_time_s


def random_instance(n: int, seed: int, k_max: int = 3) -> ordering.TourCost:
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0, 20, (n, 2))
    diff = pts[None, :, :] - pts[:, None, :]
    dist = np.hypot(diff[..., 0], diff[..., 1])
    bearing = np.arctan2(diff[..., 1], diff[..., 0])
    arrive = bearing + rng.normal(0, 0.3, (n, n))
    depart = bearing + rng.normal(0, 0.3, (n, n))
    np.fill_diagonal(arrive, np.nan)
    np.fill_diagonal(depart, np.nan)
    options = [rng.uniform(-math.pi, math.pi, rng.integers(1, k_max + 1)) for _ in range(n)]
    return tour_cost(dist, arrive, depart, options, v_lin_mps=0.3, v_ang_radps=0.52)


def search_on(cost: ordering.TourCost, tour: np.ndarray, k: int) -> ordering._Search:
    turns = ordering._Turns(cost)
    search = ordering._Search(cost.leg_s, turns, neighbour_lists(cost.leg_s, k))
    search.set_tour(tour)
    return search


@pytest.mark.parametrize(("n", "k", "k_max"), [(8, 12, 3), (13, 12, 3), (150, 6, 9)])
def test_every_candidate_move_delta_is_exact(n: int, k: int, k_max: int) -> None:
    # n = 150 exercises the on-the-fly turn costs (no N^3 tensor) with ragged options
    cost = random_instance(n, seed=n, k_max=k_max)
    turns = ordering._Turns(cost)
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(4 if n > 20 else 10):
        tour = rng.permutation(n)
        search = search_on(cost, tour, k)
        base = ordering._tour_time(cost.leg_s, turns, tour)
        assert search.cost == pytest.approx(base)
        active = np.arange(n)
        kinds = [ordering._two_opt_moves(search, active)]
        for seg_len in (1, 2, 3):
            kinds.append(ordering._or_opt_moves(search, active, seg_len))
        segments = ordering._segment_moves(search, active, 40)
        if segments is not None:  # only the improving ones are kept: a random loop has many
            kinds.append(segments)
        for moves in kinds:
            picks = rng.choice(moves.delta.shape[0], min(25, moves.delta.shape[0]), replace=False)
            for m in picks:
                s = int(search.pos[moves.first[m]])
                if moves.lengths is not None:
                    length = int(moves.lengths[m])
                    assert int(tour[(s + length - 1) % n]) == int(moves.last[m])
                    q = int(search.pos[moves.after[m]])
                    moved = ordering._apply_or_opt(tour, s, length, q, False)
                elif moves.seg_len == 0:
                    length = (int(search.pos[moves.last[m]]) - s) % n + 1
                    moved = ordering._apply_two_opt(tour, s, length)
                else:
                    q = int(search.pos[moves.after[m]])
                    moved = ordering._apply_or_opt(
                        tour, s, moves.seg_len, q, bool(moves.reverse[m])
                    )
                assert sorted(moved.tolist()) == list(range(n))
                after = ordering._tour_time(cost.leg_s, turns, moved)
                assert after - base == pytest.approx(float(moves.delta[m]), abs=1e-9)
                checked += 1
    assert checked > 50


def test_segment_insertion_delta_is_exact_for_every_length() -> None:
    n = 70
    cost = random_instance(n, seed=21, k_max=4)
    turns = ordering._Turns(cost)
    rng = np.random.default_rng(4)
    tour = rng.permutation(n)
    search = search_on(cost, tour, 8)
    base = ordering._tour_time(cost.leg_s, turns, tour)
    for _ in range(300):
        s, length = int(rng.integers(n)), int(rng.integers(2, 41))
        q = (s + int(rng.integers(length + 1, n - 2))) % n
        delta = float(search.segment_delta(np.array([s]), np.array([length]), np.array([q]))[0])
        moved = ordering._apply_or_opt(tour, s, length, q, False)
        after = ordering._tour_time(cost.leg_s, turns, moved)
        assert after - base == pytest.approx(delta, abs=1e-9)


def test_segment_insertion_moves_a_whole_lane() -> None:
    # lanes of stops 1 m apart on x = 0, 1, 2, 3, each driven north or south; the camera
    # looks along the lane. Visiting them as 0, 2, 1, 3 costs long shifts that 1-3 stop
    # Or-opt cannot undo without turning stops around; moving lane 2 whole does it.
    lanes, stops = 4, 8
    pts, yaws = [], []
    for lane in range(lanes):
        up = lane % 2 == 0
        for k in range(stops):
            pts.append((float(lane), float(k if up else stops - 1 - k)))
            yaws.append(math.pi / 2 if up else -math.pi / 2)
    xy = np.array(pts)
    diff = xy[None] - xy[:, None]
    dist = np.hypot(diff[..., 0], diff[..., 1])
    bearing = np.arctan2(diff[..., 1], diff[..., 0])
    np.fill_diagonal(bearing, np.nan)
    cost = tour_cost(dist, bearing, bearing, [(y,) for y in yaws], v_lin_mps=0.3, v_ang_radps=0.52)
    lane_of = [list(range(k * stops, (k + 1) * stops)) for k in range(lanes)]
    bad = np.array(lane_of[0] + lane_of[2] + lane_of[1] + lane_of[3])
    search = search_on(cost, bad, 12)
    before = search.cost
    ordering._local_search(search, None, math.inf, None)
    good = np.concatenate(lane_of)
    assert search.cost < before
    assert search.cost <= tour_time_s(cost, good.tolist()) + 1e-9


def test_initial_order_is_a_construction_never_made_worse() -> None:
    for n, seed in ((30, 1), (90, 2)):
        cost = random_instance(n, seed=seed, k_max=3)
        initial = np.random.default_rng(seed).permutation(n)
        # a good loop to start from: a local optimum from another start
        search = search_on(cost, initial, 12)
        ordering._local_search(search, None, math.inf, None)
        hint = [int(v) for v in search.tour]
        quick = {"iterations": 4, "kicks": 20}
        tour = order_tour(
            cost, rng=np.random.default_rng(0), initial=hint, time_budget_s=60, **quick
        )
        assert tour.time_s <= tour_time_s(cost, hint) + 1e-9
        assert sorted(tour.order) == list(range(n))
        # even with no time at all the hint is still taken to its local optimum
        rushed = order_tour(cost, rng=np.random.default_rng(0), initial=hint, time_budget_s=0)
        assert rushed.time_s <= tour_time_s(cost, hint) + 1e-9
        if n > ordering._GRASP_MAX_N:
            # a large instance's own loop comes first; the greedy only within the budget
            assert rushed.iterations == 1
            assert rushed.stop_reason == "time_budget"
        again = order_tour(
            cost, rng=np.random.default_rng(0), initial=hint, time_budget_s=60, **quick
        )
        assert again == tour


def test_initial_order_must_be_a_permutation() -> None:
    cost = random_instance(10, seed=3)
    for bad in ([0, 1, 2], [0] * 10, list(range(1, 11))):
        with pytest.raises(ValueError, match="permutation"):
            order_tour(cost, rng=np.random.default_rng(0), initial=bad)


def test_turn_tables_agree_with_direct_trigonometry() -> None:
    for n, k_max in ((9, 3), (140, 2), (140, 12)):
        cost = random_instance(n, seed=3, k_max=k_max)
        turns = ordering._Turns(cost)
        rng = np.random.default_rng(1)
        p, w, s = (rng.integers(0, n, 500) for _ in range(3))
        got = turns(p, w, s)
        for m in range(500):
            opts = cost.options_rad[w[m]]
            arr, dep = cost.arrive_rad[p[m], w[m]], cost.depart_rad[w[m], s[m]]
            into = 0.0 if math.isnan(arr) else ordering.turn_angle(arr, opts)
            out = 0.0 if math.isnan(dep) else ordering.turn_angle(opts, dep)
            assert got[m] == pytest.approx(float(np.min(into + out)) / 0.52)


def test_local_search_reaches_a_local_optimum_and_keeps_the_cost_exact() -> None:
    cost = random_instance(200, seed=4, k_max=4)
    turns = ordering._Turns(cost)
    search = search_on(cost, np.random.default_rng(2).permutation(200), 10)
    start = search.cost
    cut = ordering._local_search(search, None, math.inf, None)
    assert not cut
    assert search.cost < 0.5 * start
    assert search.cost == pytest.approx(ordering._tour_time(cost.leg_s, turns, search.tour))
    # no improving neighbour-list move is left
    active = np.arange(200)
    deltas = [ordering._two_opt_moves(search, active).delta]
    for seg_len in (1, 2, 3):
        deltas.append(ordering._or_opt_moves(search, active, seg_len).delta)
    segments = ordering._segment_moves(search, active, ordering._SEGMENT_MAX)
    assert segments is not None and segments.delta.shape[0] == 0  # none improving is left
    assert np.concatenate(deltas).min() >= -1e-9


@pytest.mark.parametrize("n", [8, 9])
def test_grasp_finds_the_optimum_of_small_instances(n: int) -> None:
    cost = random_instance(n, seed=10 + n)
    turns = ordering._Turns(cost)
    exact = ordering._tour_time(cost.leg_s, turns, ordering._brute_force(cost.leg_s, turns, 0))
    tour = order_tour(cost, rng=np.random.default_rng(0), time_budget_s=30.0)
    assert tour.time_s == pytest.approx(exact)
    assert tour.order[0] == 0 and sorted(tour.order) == list(range(n))


def test_yaw_is_chosen_with_the_order() -> None:
    # a square: the camera should look along the travel direction, no turn at all
    pts = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    diff = pts[None] - pts[:, None]
    dist = np.hypot(diff[..., 0], diff[..., 1])
    bearing = np.arctan2(diff[..., 1], diff[..., 0])
    options = [(-math.pi / 2, 0.0, math.pi / 2, math.pi)] * 4
    cost = tour_cost(dist, bearing, bearing, options, v_lin_mps=0.3, v_ang_radps=0.52)
    tour = order_tour(cost, rng=np.random.default_rng(1))
    # four right-angle corners: at best pi/2 per waypoint, split between in and out
    assert tour.time_s == pytest.approx(40 / 0.3 + 4 * (math.pi / 2) / 0.52)
    assert tour_time_s(cost, tour.order) == pytest.approx(tour.time_s)


def test_final_yaws_are_the_best_for_the_final_order() -> None:
    cost = random_instance(40, seed=8, k_max=5)
    tour = order_tour(cost, rng=np.random.default_rng(3), time_budget_s=60, kicks=50)
    n = len(tour.order)
    total = 0.0
    for k, w in enumerate(tour.order):
        p, s = tour.order[k - 1], tour.order[(k + 1) % n]
        arr, dep = cost.arrive_rad[p, w], cost.depart_rad[w, s]
        costs = ordering.turn_angle(arr, cost.options_rad[w]) + ordering.turn_angle(
            cost.options_rad[w], dep
        )
        assert tour.yaw_rad[k] in cost.options_rad[w]
        chosen = float(
            ordering.turn_angle(arr, tour.yaw_rad[k]) + ordering.turn_angle(tour.yaw_rad[k], dep)
        )
        assert chosen == pytest.approx(float(costs.min()))
        total += cost.leg_s[w, s] + chosen / 0.52
    assert total == pytest.approx(tour.time_s)


def test_kicks_do_not_make_the_loop_worse() -> None:
    cost = random_instance(120, seed=9)
    plain = order_tour(cost, rng=np.random.default_rng(5), time_budget_s=60, kicks=0)
    kicked = order_tour(cost, rng=np.random.default_rng(5), time_budget_s=60, kicks=200)
    assert kicked.time_s <= plain.time_s + 1e-9
    assert sorted(kicked.order) == list(range(120))


def test_neighbour_lists_are_nearest_first() -> None:
    leg = np.array([[0, 3, 1, 2], [3, 0, 5, 4], [1, 5, 0, 6], [2, 4, 6, 0]], dtype=float)
    assert neighbour_lists(leg, 2).tolist() == [[2, 3], [0, 3], [0, 1], [0, 1]]
    assert neighbour_lists(leg, 10).shape == (4, 3)


def test_same_seed_same_tour_and_stop() -> None:
    cost = random_instance(30, seed=5)
    first = order_tour(cost, rng=np.random.default_rng(7), time_budget_s=60, iterations=4)
    second = order_tour(cost, rng=np.random.default_rng(7), time_budget_s=60, iterations=4)
    assert first == second
    stopped = order_tour(cost, rng=np.random.default_rng(7), should_stop=lambda: True)
    assert stopped.stop_reason == "should_stop" and len(stopped.order) == 30


def test_empty_and_single() -> None:
    empty = tour_cost(
        np.zeros((0, 0)), np.zeros((0, 0)), np.zeros((0, 0)), [], v_lin_mps=1, v_ang_radps=1
    )
    assert order_tour(empty, rng=np.random.default_rng(0)).order == ()
    one = tour_cost(
        np.zeros((1, 1)),
        np.full((1, 1), np.nan),
        np.full((1, 1), np.nan),
        [(0.3,)],
        v_lin_mps=1,
        v_ang_radps=1,
    )
    assert order_tour(one, rng=np.random.default_rng(0)).yaw_rad == (0.3,)
