"""Rendering: image size and scale, overlays land where the map frame says, PNG writing errors."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from planner.grid import FREE, OCCUPIED, UNKNOWN, Cell, OccupancyGrid, Pose
from planner.render import OCCUPIED_BGR, PATH_BGR, render_plan, write_png
from planner.types import SensorModel


def _grid() -> OccupancyGrid:
    cells = np.full((40, 60), FREE, dtype=np.int8)
    cells[0, :] = OCCUPIED
    cells[:, 0] = UNKNOWN
    return OccupancyGrid(cells, 0.1, Pose(-1.0, 2.0, 0.0))


def test_small_maps_are_upscaled_and_framed() -> None:
    image = render_plan(_grid(), title="tiny")
    assert image.dtype == np.uint8 and image.ndim == 3
    # 60 columns -> scale 17 -> 1020 px of map plus margins
    assert 1000 <= image.shape[1] <= 1100
    header = 34
    assert tuple(image[header + 5, 10 + 17 * 30]) == OCCUPIED_BGR  # top row is occupied


def test_path_is_drawn_in_the_map_frame() -> None:
    grid = _grid()
    start = grid.cell_to_world(Cell(20, 10))
    stop = grid.cell_to_world(Cell(20, 50))
    image = render_plan(grid, path_m=[start, stop], scale=4.0)
    row = 34 + 20 * 4 + 2
    colors = image[row, 10 + 12 * 4 : 10 + 48 * 4]
    assert (np.abs(colors.astype(int) - np.array(PATH_BGR)).sum(axis=1) < 60).mean() > 0.9


def test_all_overlays_and_heat_bar(tmp_path: Path) -> None:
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
    )
    plain = render_plan(grid, title="everything")
    assert image.shape[1] > plain.shape[1]  # the colour bar strip
    path = write_png(image, tmp_path / "deep" / "plan.png")
    loaded = cv2.imread(str(path), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(loaded, image)


def test_write_png_errors(tmp_path: Path) -> None:
    image = np.zeros((4, 4, 3), dtype=np.uint8)
    with pytest.raises(OSError, match=r"must end in \.png"):
        write_png(image, tmp_path / "x.jpg")
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(OSError, match="cannot"):
        write_png(image, blocker / "x.png")


def test_bad_overlay_shapes() -> None:
    with pytest.raises(ValueError, match="seen has shape"):
        render_plan(_grid(), seen=np.zeros((2, 2), dtype=bool))
    with pytest.raises(ValueError, match="heat has shape"):
        render_plan(_grid(), heat=np.zeros((2, 2)))
