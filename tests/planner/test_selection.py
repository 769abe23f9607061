"""Waypoint selection: both strategies on hand-drawn maps, stopping rules, exact coverage."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fare_patrol.planner.errors import PlanningCancelled
from fare_patrol.planner.free_space import compute_free_space
from fare_patrol.planner.grid import FREE, OCCUPIED, OccupancyGrid, Pose
from fare_patrol.planner.map_io import load_map
from fare_patrol.planner.selection import select_viewpoints
from fare_patrol.planner.types import FreeSpace, PlanOptions, Selection, SensorModel
from fare_patrol.planner.visibility import seen_by_poses
from tests.helpers.maps import shared_map, walled_box


def open_room() -> FreeSpace:
    """3 x 3 m room at 0.1 m."""
    return compute_free_space(OccupancyGrid(walled_box(32, 32), 0.1), 0.15)


def two_rooms() -> FreeSpace:
    """Two 3 x 3 m rooms side by side, a 0.6 m door at the top of the wall between them."""
    occ = walled_box(32, 62)
    occ[:, 31] = OCCUPIED
    occ[2:8, 31] = FREE
    return compute_free_space(OccupancyGrid(occ, 0.1), 0.15)


def u_corridor() -> FreeSpace:
    """A 1 m corridor folded in two: a wall between the halves, open at the right end."""
    occ = walled_box(22, 62)
    occ[11, 0:52] = OCCUPIED
    return compute_free_space(OccupancyGrid(occ, 0.1), 0.15)


def _options(fov_deg: float, range_m: float, **kw: object) -> PlanOptions:
    return PlanOptions(sensor=SensorModel.from_degrees(fov_deg, range_m), **kw)  # type: ignore[arg-type]


def _recount(free: FreeSpace, sel: Selection, sensor: SensorModel) -> float:
    grid = free.grid
    poses = []
    for vp in sel.viewpoints:
        point = grid.cell_to_world(vp.cell)
        poses.append(Pose(point.x_m, point.y_m, vp.yaw_rad))
    seen = seen_by_poses(grid, poses, sensor)
    return int(np.count_nonzero(seen & free.floor)) / int(np.count_nonzero(free.floor))


def _check(free: FreeSpace, sel: Selection, options: PlanOptions) -> None:
    """Every viewpoint reachable; coverage is the exact recount of the reported poses."""
    for vp in sel.viewpoints:
        assert free.reachable[vp.cell]
        assert vp.gain_cells > 0
        assert any(math.isclose(vp.yaw_rad, y, abs_tol=1e-12) for y in vp.heading_options)
    assert sel.coverage == pytest.approx(_recount(free, sel, options.sensor), abs=1e-12)
    assert not sel.seen.flags.writeable


# --- lattice -------------------------------------------------------------------------


def test_open_room_needs_one_viewpoint_with_360_deg() -> None:
    free = open_room()
    options = _options(360.0, 5.0)
    sel = select_viewpoints(free, options)
    assert len(sel.viewpoints) == 1
    assert sel.coverage == 1.0
    assert sel.strategy == "lattice"
    assert sel.stop_reason.startswith("coverage target 95.0% reached")
    _check(free, sel, options)


def test_two_rooms_need_a_viewpoint_each() -> None:
    free = two_rooms()
    options = _options(360.0, 5.0)
    sel = select_viewpoints(free, options)
    assert len(sel.viewpoints) == 2
    assert sorted(vp.cell.col < 31 for vp in sel.viewpoints) == [False, True]
    assert sel.coverage >= 0.95
    _check(free, sel, options)


def test_corridor_halves_behind_a_wall_need_a_viewpoint_each() -> None:
    free = u_corridor()
    options = _options(360.0, 5.0)
    sel = select_viewpoints(free, options)
    assert len(sel.viewpoints) == 2
    assert sorted(vp.cell.row < 11 for vp in sel.viewpoints) == [False, True]
    _check(free, sel, options)


@pytest.mark.parametrize("fov_deg", [90.0, 120.0])
def test_narrow_fov_reaches_the_target_with_exact_coverage(fov_deg: float) -> None:
    free = two_rooms()
    options = _options(fov_deg, 2.0, heading_step_deg=30.0)
    sel = select_viewpoints(free, options)
    assert sel.coverage >= 0.95
    _check(free, sel, options)


def test_heading_options_each_keep_the_target() -> None:
    free = two_rooms()
    options = _options(90.0, 3.0, heading_step_deg=30.0, coverage_target=0.9)
    sel = select_viewpoints(free, options)
    grid = free.grid
    swapped = 0
    for i, vp in enumerate(sel.viewpoints):
        for yaw in vp.heading_options:
            poses = []
            for j, other in enumerate(sel.viewpoints):
                point = grid.cell_to_world(other.cell)
                poses.append(Pose(point.x_m, point.y_m, yaw if j == i else other.yaw_rad))
            seen = seen_by_poses(grid, poses, options.sensor)
            assert np.count_nonzero(seen & free.floor) >= 0.9 * np.count_nonzero(free.floor)
            swapped += 1
    assert swapped >= len(sel.viewpoints)


def test_short_narrow_sensor_sweeps_lanes_looking_along_them() -> None:
    """58.4 deg / 1.3 m in a 6 m x 2 m room: forward-looking lane stops, then the fill."""
    free = compute_free_space(OccupancyGrid(walled_box(42, 122), 0.05), 0.15)
    options = _options(58.4, 1.3, coverage_target=0.9)
    sel = select_viewpoints(free, options)
    assert "lane sweep" in sel.stop_reason
    assert sel.coverage >= 0.9
    _check(free, sel, options)
    along = [
        vp for vp in sel.viewpoints if min(abs(vp.yaw_rad), abs(abs(vp.yaw_rad) - math.pi)) < 1e-9
    ]
    # most stops look east or west, along the room's long side
    assert len(along) >= 0.7 * len(sel.viewpoints)


def test_lane_sweep_hands_its_loop_to_the_ordering() -> None:
    """The insertion loop (lanes in their chain, fills where cheapest) survives pruning."""
    free = compute_free_space(OccupancyGrid(walled_box(42, 122), 0.05), 0.15)
    sel = select_viewpoints(free, _options(58.4, 1.3, coverage_target=0.9))
    order = sel.initial_order
    assert order is not None
    assert sorted(order) == list(range(len(sel.viewpoints)))
    # consecutive stops on the loop are mostly one lane step apart (about 0.5 m)
    cells = np.array([sel.viewpoints[k].cell for k in order], dtype=float)
    steps = np.hypot(*(np.roll(cells, -1, axis=0) - cells).T) * 0.05
    assert np.median(steps) < 0.8


def test_frontier_suggests_no_order_and_lattice_always_does() -> None:
    lattice = select_viewpoints(two_rooms(), _options(90.0, 2.0))
    assert lattice.initial_order is not None
    assert sorted(lattice.initial_order) == list(range(len(lattice.viewpoints)))
    frontier = select_viewpoints(two_rooms(), _options(90.0, 2.0, strategy="frontier"))
    assert frontier.initial_order is None


def test_long_range_sensor_does_not_sweep_lanes() -> None:
    sel = select_viewpoints(two_rooms(), _options(90.0, 5.0))
    assert "lane sweep" not in sel.stop_reason


def test_unreachable_target_stops_on_negligible_gain() -> None:
    # a 1-cell slot runs 3 m away from the room: floor, but too narrow to enter and
    # beyond a 1 m range from anywhere the robot can stand
    occ = walled_box(32, 70)
    occ[:, 31:] = OCCUPIED
    occ[15, 31:69] = FREE
    free = compute_free_space(OccupancyGrid(occ, 0.1), 0.15)
    options = _options(360.0, 1.0, coverage_target=0.99)
    sel = select_viewpoints(free, options)
    assert 0.95 < sel.coverage < 0.99
    assert "unreachable" in sel.stop_reason
    _check(free, sel, options)


def test_same_inputs_same_selection() -> None:
    free = two_rooms()
    options = _options(90.0, 2.0)
    first = select_viewpoints(free, options)
    again = select_viewpoints(free, options)
    assert [(v.cell, v.yaw_rad, v.heading_options) for v in first.viewpoints] == [
        (v.cell, v.yaw_rad, v.heading_options) for v in again.viewpoints
    ]
    np.testing.assert_array_equal(first.seen, again.seen)


def test_cancel_before_any_viewpoint_raises() -> None:
    for strategy in ("lattice", "frontier"):
        with pytest.raises(PlanningCancelled):
            select_viewpoints(
                two_rooms(), _options(90.0, 2.0, strategy=strategy), should_stop=lambda: True
            )


def test_progress_is_reported_in_order_up_to_one() -> None:
    seen: list[float] = []
    select_viewpoints(two_rooms(), _options(90.0, 2.0), progress=seen.append)
    assert seen and seen[-1] == 1.0
    assert all(0.0 <= f <= 1.0 for f in seen)


def test_yaw_is_in_the_map_frame() -> None:
    occ = walled_box(32, 32)
    rotated = compute_free_space(OccupancyGrid(occ, 0.1, origin=Pose(1.0, 2.0, math.pi / 2)), 0.15)
    options = _options(90.0, 2.0, heading_step_deg=90.0)
    sel = select_viewpoints(rotated, options)
    _check(rotated, sel, options)


# --- frontier (the paper) ------------------------------------------------------------


def test_frontier_starts_at_the_start_and_stops_above_a_min() -> None:
    free = two_rooms()
    options = _options(
        90.0, 2.0, strategy="frontier", frontier_area_min_fraction=0.5, frontier_stop="paper"
    )
    sel = select_viewpoints(free, options)
    assert sel.strategy == "frontier"
    assert sel.viewpoints[0].cell == free.start
    assert sel.stop_reason.startswith("A_total > A_min")
    assert sel.coverage > 0.5
    _check(free, sel, options)


def test_frontier_start_yaw_is_the_given_one() -> None:
    free = two_rooms()
    point = free.grid.cell_to_world(free.start)
    start = Pose(point.x_m, point.y_m, math.pi / 2)
    options = _options(90.0, 2.0, strategy="frontier", start=start, heading_step_deg=90.0)
    sel = select_viewpoints(free, options)
    assert sel.viewpoints[0].yaw_rad == pytest.approx(math.pi / 2)


def test_frontier_stops_on_small_relative_gain() -> None:
    free = two_rooms()
    options = _options(90.0, 2.0, strategy="frontier", frontier_gain_eps=0.9, frontier_stop="paper")
    sel = select_viewpoints(free, options)
    assert len(sel.viewpoints) == 1
    assert sel.stop_reason.startswith("dA/A < eps")
    # the default rule ignores eps and goes on to the coverage target
    sel = select_viewpoints(free, _options(90.0, 2.0, strategy="frontier", frontier_gain_eps=0.9))
    assert len(sel.viewpoints) > 1
    assert sel.coverage >= 0.95
    assert sel.stop_reason.startswith("coverage target 95.0% reached")


@pytest.mark.parametrize("target", [0.5, 0.8, 0.97])
def test_frontier_stops_at_the_coverage_target(target: float) -> None:
    free = two_rooms()
    options = _options(90.0, 2.0, strategy="frontier", coverage_target=target)
    sel = select_viewpoints(free, options)
    assert sel.coverage >= target
    # one stop fewer would not have been enough: it stops at the target, not beyond
    fewer = select_viewpoints(
        free,
        _options(90.0, 2.0, strategy="frontier", coverage_target=sel.coverage - 1e-9),
    )
    assert len(fewer.viewpoints) == len(sel.viewpoints)
    _check(free, sel, options)


def test_frontier_stops_when_no_candidate_is_left() -> None:
    free = open_room()
    # A_min can never be exceeded and every gain counts: only running out of frontier ends it
    options = _options(
        360.0,
        5.0,
        strategy="frontier",
        frontier_area_min_fraction=1.0,
        frontier_gain_eps=0.0,
        frontier_stop="paper",
    )
    sel = select_viewpoints(free, options)
    assert len(sel.viewpoints) == 1
    assert sel.coverage == 1.0
    assert sel.stop_reason.startswith("no candidate left")


def test_frontier_is_deterministic_and_exact() -> None:
    free = u_corridor()
    options = _options(90.0, 3.0, strategy="frontier")
    first = select_viewpoints(free, options)
    again = select_viewpoints(free, options)
    assert [(v.cell, v.yaw_rad) for v in first.viewpoints] == [
        (v.cell, v.yaw_rad) for v in again.viewpoints
    ]
    _check(free, first, options)


# --- real maps -------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["lattice", "frontier"])
def test_house(strategy: str) -> None:
    free = compute_free_space(load_map(shared_map("house")), 0.15)
    options = _options(90.0, 5.0, strategy=strategy)
    sel = select_viewpoints(free, options)
    _check(free, sel, options)
    assert sel.coverage >= 0.95  # frontier too: it honours the coverage target
    assert len(sel.viewpoints) <= 40


def test_lattice_pairs_are_all_pairs_within_the_radius() -> None:
    from fare_patrol.planner.selection import _pairs_within

    rng = np.random.default_rng(5)
    for radius in (2.5, 7.5, 25.0):
        cells = rng.integers(0, 60, size=(300, 2)).astype(np.int32)
        found = {tuple(pair) for pair in _pairs_within(cells, radius).tolist()}
        d2 = ((cells[:, None, :].astype(np.int64) - cells[None, :, :]) ** 2).sum(axis=2)
        i, j = np.nonzero(np.triu(d2 <= radius * radius, 1))
        assert found == set(zip(i.tolist(), j.tolist(), strict=True))


def test_exact_views_are_the_visible_floor_sorted_by_bearing() -> None:
    from fare_patrol.planner import selection
    from fare_patrol.planner.visibility import visible_disk

    free = u_corridor()
    context = selection._Context.create(free, _options(90.0, 3.0), None, None)
    cols = free.grid.cols
    rows_, cols_ = np.nonzero(free.reachable)
    for row, col in [(int(r), int(c)) for r, c in zip(rows_[::37], cols_[::37], strict=True)]:
        view = context.view((row, col))
        window = visible_disk(free.grid.occupied, (row + 0.5, col + 0.5), context.range_cells)
        r0, c0 = window.row0, window.col0
        local_r, local_c = np.nonzero(
            window.mask & free.floor[r0 : r0 + window.shape[0], c0 : c0 + window.shape[1]]
        )
        cells = {(int(r) + r0, int(c) + c0) for r, c in zip(local_r, local_c, strict=True)}
        got = {(int(f) // cols, int(f) % cols) for f in np.concatenate((view.flat, view.centre))}
        assert got == cells  # the window near the map's edges is clipped: the slow path
        assert np.all(np.diff(view.bearing) >= 0.0)
        d_row = (view.flat // cols - row).astype(np.float64)
        expected = np.arctan2(-d_row, (view.flat % cols - col).astype(np.float64))
        np.testing.assert_array_equal(view.bearing, expected)
