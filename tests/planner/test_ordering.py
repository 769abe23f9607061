"""GRASP + 2-opt + Or-opt: exact deltas, optimality on small cases, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner import ordering
from planner.ordering import order_tour, tour_cost, tour_time_s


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


@pytest.mark.parametrize("n", [8, 9, 13])
def test_move_deltas_are_exact(n: int) -> None:
    cost = random_instance(n, seed=n)
    turns = ordering._Turns(cost)
    rng = np.random.default_rng(0)
    for _ in range(20):
        tour = rng.permutation(n)
        base = ordering._tour_time(cost.leg_s, turns, tour)
        prv, nxt = np.roll(tour, 1), np.roll(tour, -1)
        r_fwd, r_bwd = turns(prv, tour, nxt), turns(nxt, tour, prv)
        d2, i, length = ordering._best_two_opt(cost.leg_s, turns, tour, r_fwd, r_bwd)
        moved = ordering._apply_two_opt(tour, i, length)
        assert ordering._tour_time(cost.leg_s, turns, moved) - base == pytest.approx(d2)
        d3, s, seg_len, q, rev = ordering._best_or_opt(cost.leg_s, turns, tour, r_fwd)
        if s >= 0:
            moved = ordering._apply_or_opt(tour, s, seg_len, q, rev)
            assert sorted(moved.tolist()) == list(range(n))
            assert ordering._tour_time(cost.leg_s, turns, moved) - base == pytest.approx(d3)


def test_turn_tensor_and_on_the_fly_agree() -> None:
    cost = random_instance(9, seed=3)
    turns = ordering._Turns(cost)
    assert turns.tensor is not None
    p, w, s = np.meshgrid(np.arange(9), np.arange(9), np.arange(9), indexing="ij")
    direct = turns._compute(p.ravel(), w.ravel(), s.ravel())[0]
    assert np.allclose(turns.tensor.ravel(), direct)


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
