"""Rendering: crop and scale, overlays at the right pixels, options, layout fits, PNG errors.

Pixel checks use ``frame=False`` (the bare map panel: pixel ``(x, y)`` is continuous grid
image coordinate ``(col0 + x / scale, row0 + y / scale)``) so they do not depend on the frame.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from fare_patrol.planner.figures import write_png
from fare_patrol.planner.grid import FREE, OCCUPIED, UNKNOWN, Cell, OccupancyGrid, Pose
from fare_patrol.planner.render import (
    CHEVRON_BGR,
    OCCUPIED_BGR,
    PATH_BGR,
    START_BGR,
    TEXT_BGR,
    UNKNOWN_BGR,
    _scale_bar_m,
    content_bounds,
    plan_figures,
    render_patrol_plan,
    render_plan,
)
from fare_patrol.planner.types import SensorModel, Waypoint

Image = NDArray[np.uint8]


def _grid() -> OccupancyGrid:
    cells = np.full((40, 60), FREE, dtype=np.int8)
    cells[0, :] = OCCUPIED
    cells[:, 0] = UNKNOWN
    return OccupancyGrid(cells, 0.1, Pose(-1.0, 2.0, 0.0))


def _island() -> OccupancyGrid:
    """100 x 120 cells, unknown except a known block at rows 30..59, cols 40..89."""
    cells = np.full((100, 120), UNKNOWN, dtype=np.int8)
    cells[30:60, 40:90] = FREE
    cells[30, 40:90] = OCCUPIED
    return OccupancyGrid(cells, 0.1, Pose(0.0, 0.0, 0.0))


def _walled_room() -> OccupancyGrid:
    """A 60 x 60 free room (0.1 m cells) with a wall at columns 30..31, rows 5..54."""
    cells = np.full((60, 60), FREE, dtype=np.int8)
    cells[5:55, 30:32] = OCCUPIED
    return OccupancyGrid(cells, 0.1, Pose(0.0, 0.0, 0.0))


def _near(image: Image, color: tuple[int, int, int], tolerance: int = 40) -> NDArray[np.bool_]:
    return np.asarray(np.abs(image.astype(int) - np.array(color)).sum(axis=2) < tolerance)


# --- crop and scale -----------------------------------------------------------------------
def test_content_bounds_is_the_known_box_plus_margin() -> None:
    grid = _island()
    assert content_bounds(grid, margin_cells=0) == (30, 60, 40, 90)
    assert content_bounds(grid, margin_cells=5) == (25, 65, 35, 95)
    assert content_bounds(grid) == (28, 62, 38, 92)  # default: 2 % of 50 cells -> 2 cells
    assert content_bounds(grid, margin_cells=500) == (0, 100, 0, 120)  # clipped to the grid


def test_content_bounds_takes_overlay_points_and_empty_maps() -> None:
    grid = _island()
    # (1.05 m, 8.95 m) is the centre of cell (row 10, col 10); outside points are ignored
    point = grid.cell_to_world(Cell(10, 10))
    bounds = content_bounds(grid, points_m=[point, (-50.0, -50.0)], margin_cells=0)
    assert bounds == (10, 60, 10, 90)
    unknown = OccupancyGrid(np.full((10, 20), UNKNOWN, dtype=np.int8), 0.1)
    assert content_bounds(unknown) == (0, 10, 0, 20)
    with pytest.raises(ValueError, match="margin_cells"):
        content_bounds(grid, margin_cells=-1)


def test_picture_is_cropped_to_the_content() -> None:
    grid = _island()
    panel = render_plan(grid, scale=3.0, margin_cells=0, frame=False)
    assert panel.shape == (30 * 3, 50 * 3, 3)
    assert (panel[:3] == OCCUPIED_BGR).all()  # the wall row is the first row drawn
    assert not (panel == UNKNOWN_BGR).all(axis=2).any()  # no unknown border left
    full = render_plan(grid, scale=3.0, crop=False, frame=False)
    assert full.shape == (100 * 3, 120 * 3, 3)
    assert (full[0, 0] == UNKNOWN_BGR).all()


def test_default_scale_fits_the_cropped_content() -> None:
    grid = _island()  # crop 34 x 54 cells -> 1000 / 54 = 18.5 -> 19 px per cell
    panel = render_plan(grid, frame=False)
    assert panel.shape[:2] == (34 * 19, 54 * 19)
    small = render_plan(_grid(), title="tiny")
    assert 1000 <= small.shape[1] <= 1100  # 60 columns -> 17 px per cell plus margins


def test_large_maps_are_downscaled_without_losing_thin_walls() -> None:
    cells = np.full((600, 2000), FREE, dtype=np.int8)
    cells[:, 1001] = OCCUPIED  # a one-cell wall
    grid = OccupancyGrid(cells, 0.05)
    panel = render_plan(grid, frame=False)
    assert panel.shape[1] == 1000
    assert (panel[:, 500] == OCCUPIED_BGR).all()


def test_scale_bar_is_a_1_2_5_length_within_its_room() -> None:
    assert _scale_bar_m(160.0, 40.0) == 2.0  # 4 m would be 160 px: 2 m (80 px) is the 1-2-5
    assert _scale_bar_m(160.0, 20.0) == 5.0
    assert _scale_bar_m(100.0, 1.0) == 100.0
    assert _scale_bar_m(99.0, 1.0) == 50.0
    assert _scale_bar_m(50.0, 1000.0) == 0.05


def test_scale_bar_in_the_legend_matches_the_final_pixels() -> None:
    # 0.1 m cells at 4 px per cell = 40 px/m; width 240 px -> room min(160, 60) -> 1 m = 40 px
    grid = OccupancyGrid(np.full((50, 60), FREE, dtype=np.int8), 0.1)
    image = render_plan(grid, scale=4.0, margin_cells=0)
    footer = image[-40:]
    dark = np.all(footer == TEXT_BGR, axis=2)
    longest = 0
    for row in dark:
        run = 0
        for value in row:
            run = run + 1 if value else 0
            longest = max(longest, run)
    assert longest == 40 + 3  # the 40 px bar drawn 2 px thick reaches 1 px beyond each end


# --- overlays -----------------------------------------------------------------------------
def test_path_is_drawn_in_the_map_frame() -> None:
    grid = _grid()
    start = grid.cell_to_world(Cell(20, 10))
    stop = grid.cell_to_world(Cell(20, 50))
    panel = render_plan(grid, path_m=[start, stop], scale=4.0, chevrons=False, frame=False)
    row0, _, col0, _ = content_bounds(grid, points_m=[start, stop])
    y = round((20.5 - row0) * 4)
    xs = slice(round((12 - col0) * 4), round((48 - col0) * 4))
    assert _near(panel[y : y + 1, xs], PATH_BGR).mean() > 0.9


def test_chevrons_show_the_direction_of_the_loop() -> None:
    grid = OccupancyGrid(np.full((20, 200), FREE, dtype=np.int8), 0.1)
    path = [grid.cell_to_world(Cell(10, 5)), grid.cell_to_world(Cell(10, 195))]
    with_chevrons = render_plan(grid, path_m=path, scale=5.0, frame=False)
    without = render_plan(grid, path_m=path, scale=5.0, chevrons=False, frame=False)
    assert not _near(without, CHEVRON_BGR, 20).any()
    marks = _near(with_chevrons, CHEVRON_BGR, 20)
    columns = np.flatnonzero(marks.any(axis=0))
    assert len(columns) > 0
    groups = np.split(columns, np.flatnonzero(np.diff(columns) > 1) + 1)
    assert len(groups) >= 3  # several chevrons along a 19 m leg
    # pointing east (+x): each chevron is wider (taller) at its back, i.e. at its left end
    first = groups[0]
    height_left = marks[:, first[: len(first) // 3]].sum()
    height_right = marks[:, first[-(len(first) // 3) :]].sum()
    assert height_left > height_right


def test_visible_footprint_stops_at_walls_and_sector_does_not() -> None:
    grid = _walled_room()
    waypoint = Pose(*grid.cell_to_world(Cell(30, 20)), 0.0)  # looks east at the wall
    sensor = SensorModel.from_degrees(90.0, 2.5)

    def panel(wedges: str) -> Image:
        return render_plan(
            grid,
            waypoints=[waypoint],
            sensor=sensor,
            wedges=wedges,  # type: ignore[arg-type]
            number_waypoints=False,
            scale=4.0,
            crop=False,
            frame=False,
        )

    none, visible, sector = panel("none"), panel("visible"), panel("sector")
    behind = (slice(10 * 4, 50 * 4), slice(33 * 4, 60 * 4))  # east of the wall
    in_front = (slice(20 * 4, 40 * 4), slice(23 * 4, 29 * 4))
    assert (visible[behind] == none[behind]).all()
    assert (sector[behind] != none[behind]).any()
    assert (visible[in_front] != none[in_front]).any()


def test_waypoints_are_numbered_from_first_number_and_the_start_is_marked() -> None:
    grid = _walled_room()
    waypoints = [Waypoint(1.0, 1.0, math.pi / 2), Waypoint(2.0, 1.0, math.pi / 2)]
    zero = render_plan(grid, waypoints=waypoints, scale=4.0, frame=False)
    one = render_plan(grid, waypoints=waypoints, first_number=1, scale=4.0, frame=False)
    assert (zero != one).any()
    # the label goes opposite the heading arrow (north): dark text just south of the dot
    dot_row = round((grid.rows - 1.0 / 0.1) * 4)
    dot_col = round(1.0 / 0.1 * 4)
    south = zero[dot_row + 8 : dot_row + 30, dot_col - 12 : dot_col + 12]
    north_beyond_arrow = zero[dot_row - 60 : dot_row - 35, dot_col - 12 : dot_col + 12]
    assert _near(south, TEXT_BGR, 60).any()
    assert not _near(north_beyond_arrow, TEXT_BGR, 60).any()
    start = Pose(4.0, 3.0, 0.0)
    marked = render_plan(grid, start=start, scale=4.0, frame=False)
    x, y = round(4.0 / 0.1 * 4), round((grid.rows - 3.0 / 0.1) * 4)
    assert tuple(marked[y, x]) == START_BGR


def test_bad_options_and_overlay_shapes() -> None:
    grid = _grid()
    with pytest.raises(ValueError, match="seen has shape"):
        render_plan(grid, seen=np.zeros((2, 2), dtype=bool))
    with pytest.raises(ValueError, match="heat has shape"):
        render_plan(grid, heat=np.zeros((2, 2)))
    with pytest.raises(ValueError, match="wedges must be one of"):
        render_plan(grid, wedges="cones")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="first_number must be 0 or 1"):
        render_plan(grid, first_number=2)
    with pytest.raises(ValueError, match="2 colours for 1 waypoints"):
        render_plan(grid, waypoints=[Pose(1.0, 3.0, 0.0)], waypoint_colors_bgr=[(0, 0, 0)] * 2)
    with pytest.raises(ValueError, match="scale must be positive"):
        render_plan(grid, scale=0.0)


# --- frame --------------------------------------------------------------------------------
def test_long_titles_wrap_and_the_colour_bar_label_fits() -> None:
    grid = _grid()
    heat = np.where(grid.occupancy == FREE, np.linspace(0, 1300, grid.cols)[None, :], np.nan)
    title = "; ".join(["demo: driven trajectory, plan 5234aa92-a3c4e5"] * 4)
    short = render_plan(grid, scale=8.0, title="x")
    image = render_plan(
        grid, scale=8.0, title=title, heat=heat, heat_label="longest time unseen [s]"
    )
    assert image.shape[0] > short.shape[0] + 40  # the title took several lines
    assert image.shape[1] > short.shape[1]  # the colour bar panel
    # nothing drawn in the right and bottom margins: no text was cut at an edge
    assert (image[:, -8:] == 255).all()
    assert (image[-3:] == 255).all()


def test_all_overlays_together_and_png_round_trip(tmp_path: Path) -> None:
    grid = _grid()
    seen = np.zeros(grid.shape, dtype=bool)
    seen[10:20, 10:30] = True
    heat = np.where(grid.occupancy == FREE, np.linspace(0, 120, grid.cols)[None, :], np.nan)
    waypoints = [Pose(1.0, 4.0, 0.0), Pose(3.0, 4.5, math.pi / 2)]
    image = render_plan(
        grid,
        seen=seen,
        waypoints=waypoints,
        path_m=np.array([[1.0, 4.0], [3.0, 4.5], [1.0, 4.0]]),
        trajectory_m=np.array([[1.0, 4.1], [3.0, 4.4]]),
        waypoint_colors_bgr=[(0, 0, 255), (0, 255, 0)],
        sensor=SensorModel.from_degrees(90, 1.5),
        heat=heat,
        title="everything",
        figures="2 waypoints; coverage 50 %",
        start=Pose(0.5, 3.5, 0.0),
        legend=[("as planned", (0, 255, 0)), ("late", (0, 0, 255))],
    )
    path = write_png(image, tmp_path / "deep" / "plan.png")
    loaded = cv2.imread(str(path), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(loaded, image)


def test_render_patrol_plan_titles_a_real_plan() -> None:
    from fare_patrol.planner.pipeline import plan_patrol
    from fare_patrol.planner.types import PlanOptions
    from tests.helpers.maps import two_rooms

    plan = plan_patrol(two_rooms(), PlanOptions(sensor=SensorModel.from_degrees(90.0, 3.0)))
    figures = plan_figures(plan)
    assert figures.startswith(f"{len(plan.waypoints)} waypoints; coverage ")
    assert "camera 90 deg / 3 m" in figures
    image = render_patrol_plan(plan, first_number=1)
    assert image.ndim == 3 and image.shape[1] > 1000


def test_write_png_errors(tmp_path: Path) -> None:
    image = np.zeros((4, 4, 3), dtype=np.uint8)
    with pytest.raises(OSError, match=r"must end in \.png"):
        write_png(image, tmp_path / "x.jpg")
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(OSError, match="cannot create the folder"):
        write_png(image, blocker / "x.png")


def test_degenerate_maps_still_give_a_full_frame() -> None:
    for shape in ((1, 1), (2, 300)):
        grid = OccupancyGrid(np.zeros(shape, dtype=np.int8), 0.05)
        image = render_plan(
            grid,
            heat=np.ones(shape),
            waypoints=[Pose(0.025, 0.025, 0.0)],
            sensor=SensorModel(),
            path_m=[[0.0, 0.0], [0.05, 0.05]],
            start=Pose(0.02, 0.02, 1.0),
            title="t",
        )
        assert image.shape[0] >= 160 and (image[:, -8:] == 255).all()
