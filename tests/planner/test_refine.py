"""Cover refinement (planner/refine.py): ruin and recreate keeps the target, never lengthens."""

from __future__ import annotations

import math

import numpy as np

from fare_patrol.planner import refine, selection
from fare_patrol.planner.candidates import (
    compute_footprints,
    lattice_candidates,
    lattice_spacing_cells,
)
from fare_patrol.planner.free_space import compute_free_space
from fare_patrol.planner.grid import FREE, OCCUPIED, OccupancyGrid
from fare_patrol.planner.refine import CoverProblem, refine_cover
from fare_patrol.planner.types import FreeSpace, PlanOptions, SensorModel


def _rooms() -> FreeSpace:
    """Three 3 x 3 m rooms in a row (0.1 m cells), doors near the top of each wall."""
    occ = np.full((32, 92), FREE, dtype=np.int8)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = OCCUPIED
    for wall in (31, 61):
        occ[:, wall] = OCCUPIED
        occ[3:9, wall] = FREE
    occ[20:24, 14:18] = OCCUPIED  # a pillar in the first room
    return compute_free_space(OccupancyGrid(occ, 0.1), 0.15)


OPTIONS = PlanOptions(sensor=SensorModel.from_degrees(90.0, 2.5), coverage_target=0.9)


def _problem(free: FreeSpace, options: PlanOptions = OPTIONS) -> tuple[CoverProblem, int]:
    """The problem the lattice selection hands to the search, and its floor count."""
    context = selection._Context.create(free, options, None, None)
    spacing = lattice_spacing_cells(free, options.sensor)
    cells = lattice_candidates(free, spacing)
    footprints = compute_footprints(context.scoring, cells, context.headings, context.fov_rad)
    assert footprints is not None
    cells_of = [(int(r), int(c)) for r, c in footprints.cells.tolist()]
    need = math.ceil((options.coverage_target + selection.COVERAGE_MARGIN) * context.floor_total)
    problem = CoverProblem(
        footprints=footprints,
        scoring=context.scoring,
        view=lambda position: context.view(cells_of[position]),
        fov_rad=context.fov_rad,
        headings_rad=context.headings,
        floor_flat=context.floor_flat,
        grid_cols=free.grid.cols,
        need_cells=need,
        negligible_cells=selection._negligible_cells(context),
        graph=selection._lattice_graph(context, footprints.cells, spacing, octile=True),
        resolution_m=free.grid.resolution_m,
        v_lin_mps=options.robot.v_lin_mps,
        v_ang_radps=options.robot.v_ang_radps,
        stop_overhead_s=1.5 / options.robot.v_ang_radps,
        range_cells=context.range_cells,
    )
    return problem, context.floor_total


def _seen(problem: CoverProblem, stops: list[tuple[int, int]]) -> int:
    seen = np.zeros(problem.floor_flat.size, dtype=bool)
    for position, heading in stops:
        view = problem.view(position)
        seen[view.cells(float(problem.headings_rad[heading]), problem.fov_rad)] = True
    return int(np.count_nonzero(seen))


def _estimate(problem: CoverProblem, stops: list[tuple[int, int]]) -> float:
    return refine._Search(problem, stops).time_s()


def _greedy_cover(problem: CoverProblem) -> list[tuple[int, int]]:
    """Max-coverage greedy by exact gain, in the order picked (a poor loop on purpose)."""
    fp = problem.footprints
    seen = np.zeros(problem.floor_flat.size, dtype=bool)
    stops: list[tuple[int, int]] = []
    while int(np.count_nonzero(seen)) < problem.need_cells:
        best = (0, -1, -1)
        for position in range(fp.count):
            view = problem.view(position)
            for heading in range(problem.headings_rad.size):
                cells = view.cells(float(problem.headings_rad[heading]), problem.fov_rad)
                gain = int(np.count_nonzero(~seen[cells]))
                best = max(best, (gain, -position, -heading))
        assert best[0] > 0
        stops.append((-best[1], -best[2]))
        cells = problem.view(-best[1]).cells(float(problem.headings_rad[-best[2]]), problem.fov_rad)
        seen[cells] = True
    return stops


def test_refined_loop_keeps_the_target_and_is_never_longer() -> None:
    problem, _ = _problem(_rooms())
    start = _greedy_cover(problem)
    start = start[::2] + start[1::2]  # a zigzag order through the rooms
    refined = refine_cover(problem, start, window=3, max_ruins=40)
    assert _seen(problem, refined) >= problem.need_cells
    # the zigzag crosses the rooms back and forth; the refined loop does not
    assert _estimate(problem, refined) < 0.5 * _estimate(problem, start)
    assert len({p for p, _ in refined}) == len(refined)  # one stop per position


def test_a_redundant_stop_is_dropped() -> None:
    problem, _ = _problem(_rooms())
    start = _greedy_cover(problem)
    # a second stop at a neighbour of the first one, looking the same way: redundant
    position, heading = start[0]
    row, col = problem.footprints.cells[position]
    distance = np.hypot(*(problem.footprints.cells - (row, col)).T)
    distance[position] = np.inf
    twin = int(np.argmin(distance))
    padded = [start[0], (twin, heading), *start[1:]]
    refined = refine_cover(problem, padded, window=2, max_ruins=20)
    assert len(refined) < len(padded)
    assert _seen(problem, refined) >= problem.need_cells


def test_same_inputs_same_loop() -> None:
    problem, _ = _problem(_rooms())
    start = _greedy_cover(problem)
    assert refine_cover(problem, start, max_ruins=10) == refine_cover(problem, start, max_ruins=10)


def test_short_loops_and_loops_below_the_target_are_left_alone() -> None:
    problem, _ = _problem(_rooms())
    start = _greedy_cover(problem)
    assert refine_cover(problem, start[:2]) == start[:2]
    assert refine_cover(problem, start[:-1]) == start[:-1]  # misses the target
    assert refine_cover(problem, start, max_ruins=0) == start


def test_undo_restores_the_coverage_exactly() -> None:
    problem, _ = _problem(_rooms())
    search = refine._Search(problem, _greedy_cover(problem))
    count, weight, seen = search.count.copy(), search.weight.copy(), search.seen
    mark = search.mark()
    assert refine._ruin_and_recreate(search, 1, 2) in (True, False)
    search.undo(mark)
    assert np.array_equal(search.count, count)
    assert np.array_equal(search.weight, weight)
    assert search.seen == seen


def test_should_stop_ends_the_search_with_a_valid_loop() -> None:
    problem, _ = _problem(_rooms())
    start = _greedy_cover(problem)
    polls: list[int] = []

    def stop() -> bool:
        polls.append(1)
        return len(polls) > 1

    refined = refine_cover(problem, start, max_ruins=40, should_stop=stop)
    assert len(polls) == 2  # one ruin, then stopped
    assert _seen(problem, refined) >= problem.need_cells
