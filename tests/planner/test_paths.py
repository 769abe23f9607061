"""Shortest paths, smoothing and geodesics on tiny hand-drawn masks (exact values)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fare_patrol.planner.grid import Cell
from fare_patrol.planner.paths import (
    geodesic_matrix,
    path_length_cells,
    segment_cells,
    segment_is_clear,
    shortest_path,
    smooth_path,
)

SQRT2 = math.sqrt(2.0)


def mask_from(text: str) -> np.ndarray:
    """'.' = traversable, '#' = blocked."""
    return np.array([[ch == "." for ch in line] for line in text.strip().splitlines()])


OPEN_ROOM = mask_from("\n".join(["." * 6] * 5))
WALLED = mask_from(
    """
.......
.......
.#####.
.......
"""
)
# the wall separates the top row from the bottom row except at the right end
CORRIDOR = mask_from(
    """
.......
######.
.......
"""
)


def test_open_room_octile_distance() -> None:
    path = shortest_path(OPEN_ROOM, Cell(0, 0), Cell(4, 5))
    assert path is not None
    assert path[0] == (0, 0) and path[-1] == (4, 5)
    assert path_length_cells(path) == pytest.approx(4 * SQRT2 + 1)


def test_corridor_goes_around_the_wall() -> None:
    path = shortest_path(CORRIDOR, Cell(0, 0), Cell(2, 0))
    assert path is not None
    # right along the top (5), diagonal down-right... the wall forces a detour via column 6
    assert path_length_cells(path) == pytest.approx(5 + 2 * SQRT2 + 5)
    assert all(CORRIDOR[c] for c in path)


def test_unreachable_and_blocked_ends_give_none() -> None:
    split = mask_from("...\n###\n...")
    assert shortest_path(split, Cell(0, 0), Cell(2, 2)) is None
    assert shortest_path(split, Cell(1, 0), Cell(2, 2)) is None


def test_same_cell() -> None:
    assert shortest_path(OPEN_ROOM, Cell(1, 1), Cell(1, 1)) == [Cell(1, 1)]


def test_segment_cells_through_corner_skips_side_cells() -> None:
    rows, cols = segment_cells(Cell(0, 0), Cell(2, 2))
    assert list(zip(rows.tolist(), cols.tolist(), strict=True)) == [(0, 0), (1, 1), (2, 2)]
    squeeze = mask_from(".#\n#.")
    assert segment_is_clear(squeeze, Cell(0, 0), Cell(1, 1))


def test_segment_cells_shallow_line() -> None:
    rows, cols = segment_cells(Cell(0, 0), Cell(1, 3))
    assert list(zip(rows.tolist(), cols.tolist(), strict=True)) == [(0, 0), (0, 1), (1, 2), (1, 3)]


def test_smooth_path_shortcuts_and_stays_clear() -> None:
    path = shortest_path(WALLED, Cell(1, 0), Cell(3, 3))
    assert path is not None
    smoothed = smooth_path(WALLED, path)
    assert smoothed[0] == path[0] and smoothed[-1] == path[-1]
    assert len(smoothed) <= len(path)
    for a, b in itertools.pairwise(smoothed):
        assert segment_is_clear(WALLED, a, b)
    assert path_length_cells(smoothed) <= path_length_cells(path) + 1e-9


def test_geodesic_matrix_goes_around_the_wall() -> None:
    cells = [Cell(0, 0), Cell(2, 0), Cell(0, 6)]
    geo = geodesic_matrix(CORRIDOR, cells, resolution_m=0.5, factor=1)
    assert geo.dist_m[0, 1] == pytest.approx((10 + 2 * SQRT2) * 0.5)
    assert geo.dist_m[0, 2] == pytest.approx(3.0)
    assert np.allclose(geo.dist_m, geo.dist_m.T)
    # leaving (0, 0) toward (0, 6): east; arriving at (0, 6) from (0, 0): east
    assert geo.depart_rad[0, 2] == pytest.approx(0.0)
    assert geo.arrive_rad[0, 2] == pytest.approx(0.0)
    # arriving at (2, 0) from (0, 0) along the bottom row: westward
    assert abs(geo.arrive_rad[0, 1]) == pytest.approx(math.pi)


def test_geodesic_matrix_rejects_cells_off_the_mask() -> None:
    with pytest.raises(ValueError, match="not on the reachable mask"):
        geodesic_matrix(CORRIDOR, [Cell(1, 0)], resolution_m=1.0)


@settings(max_examples=40, deadline=None)
@given(
    st.integers(min_value=0, max_value=2**32 - 1),
    st.floats(min_value=0.0, max_value=0.45),
)
def test_paths_never_cross_a_blocked_cell(seed: int, density: float) -> None:
    rng = np.random.default_rng(seed)
    mask = rng.random((18, 22)) > density
    free_cells = np.argwhere(mask)
    if free_cells.shape[0] < 2:
        return
    a, b = (Cell(*map(int, free_cells[k])) for k in rng.choice(free_cells.shape[0], 2))
    path = shortest_path(mask, a, b)
    if path is None:
        return
    assert all(mask[c] for c in path)
    for p, q in itertools.pairwise(path):
        assert max(abs(p[0] - q[0]), abs(p[1] - q[1])) == 1
    smoothed = smooth_path(mask, path)
    for p, q in itertools.pairwise(smoothed):
        rows, cols = segment_cells(p, q)
        assert mask[rows, cols].all()


def rooms_mask(seed: int, size: int = 120) -> np.ndarray:
    """A bigger random map: walls with gaps, so that legs detour and crops matter."""
    rng = np.random.default_rng(seed)
    mask = np.ones((size, size), dtype=bool)
    for _ in range(14):
        if rng.random() < 0.5:
            row = int(rng.integers(5, size - 5))
            mask[row, :] = False
            for gap in rng.integers(0, size - 4, 2):
                mask[row, gap : gap + 4] = True
        else:
            col = int(rng.integers(5, size - 5))
            mask[:, col] = False
            for gap in rng.integers(0, size - 4, 2):
                mask[gap : gap + 4, col] = True
    return mask


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_cropped_shortest_paths_are_as_short_as_whole_map_ones(seed: int) -> None:
    from scipy.sparse.csgraph import connected_components

    from fare_patrol.planner.paths import build_graph

    mask = rooms_mask(seed)
    graph = build_graph(mask)
    _, label = connected_components(graph.matrix, directed=False)
    main = np.bincount(label).argmax()
    cells = np.argwhere(mask)[label == main]
    rng = np.random.default_rng(seed)
    from scipy.sparse.csgraph import dijkstra

    for _ in range(6):
        a, b = (Cell(*map(int, cells[k])) for k in rng.choice(cells.shape[0], 2, replace=False))
        exact = dijkstra(graph.matrix, indices=int(graph.node_of[a]))[int(graph.node_of[b])]
        for hint in (None, 0.2 * exact, exact):  # a bad hint only costs retries
            path = shortest_path(mask, a, b, length_hint_cells=hint)
            assert path is not None and path[0] == a and path[-1] == b
            assert all(mask[c] for c in path)
            assert path_length_cells(path) == pytest.approx(exact)


def test_limited_geodesic_matrix_is_exact_near_and_an_upper_bound_far() -> None:
    mask = rooms_mask(4, 160)
    rng = np.random.default_rng(0)
    from scipy.sparse.csgraph import connected_components

    from fare_patrol.planner.paths import build_graph

    graph = build_graph(mask)
    _, label = connected_components(graph.matrix, directed=False)
    main = np.argwhere(mask)[label == np.bincount(label).argmax()]
    cells = [Cell(*map(int, main[k])) for k in rng.choice(main.shape[0], 60, replace=False)]
    full = geodesic_matrix(mask, cells, factor=1, max_work=1e12)
    local = geodesic_matrix(mask, cells, factor=1, max_work=1.0)  # force local searches
    assert np.isfinite(local.dist_m).all()
    assert (local.dist_m >= full.dist_m - 1e-9).all()
    exact = np.isclose(local.dist_m, full.dist_m)
    assert exact.mean() > 0.5
    assert (local.dist_m <= 1.5 * full.dist_m + 1e-9).all()
    # where the distance is exact the headings mostly agree (ties between equally short
    # paths and chains through a waypoint may give another, equally short, path)
    off = ~np.eye(60, dtype=bool)
    both = exact & exact.T & off
    diff = np.abs(np.mod(local.arrive_rad - full.arrive_rad + math.pi, 2 * math.pi) - math.pi)
    assert (diff[both] < 1e-6).mean() > 0.8
