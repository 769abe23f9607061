"""Free space: exact inflation rule, reachable component, floor, default start and start errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from numpy.typing import NDArray
from scipy import ndimage

from fare_patrol.planner.errors import NoReachableFreeSpace, StartNotNavigable
from fare_patrol.planner.free_space import (
    SEE_THROUGH_GAP_CELLS,
    clearance_cells,
    compute_free_space,
    see_through_unknown,
    see_through_warning,
    start_pose,
)
from fare_patrol.planner.grid import FREE, OCCUPIED, UNKNOWN, Cell, OccupancyGrid, Pose
from fare_patrol.planner.map_io import load_map
from tests.helpers.maps import shared_map


def _grid(rows: list[str], resolution_m: float = 0.05) -> OccupancyGrid:
    """'.' free, '#' occupied, '?' unknown."""
    lookup = {".": FREE, "#": OCCUPIED, "?": UNKNOWN}
    cells = np.array([[lookup[ch] for ch in row] for row in rows], dtype=np.int8)
    return OccupancyGrid(cells, resolution_m)


def _two_rooms() -> OccupancyGrid:
    # two 9 x 9 rooms; a door of 7 cells in the middle wall; a closed closet on the right
    rows = ["#" * 30]
    for r in range(1, 20):
        wall = "." if 6 <= r <= 12 else "#"
        rows.append("#" + "." * 9 + wall + "." * 9 + "#" + "..." + "#" + "?" * 4 + "#")
    rows.append("#" * 30)
    return _grid(rows)


def test_clearance_is_exact_euclidean_with_outside_non_free() -> None:
    rng = np.random.default_rng(1)
    free = rng.random((40, 50)) > 0.05
    padded = np.pad(free, 1, constant_values=False)
    expected = ndimage.distance_transform_edt(padded)[1:-1, 1:-1]
    np.testing.assert_allclose(clearance_cells(free), expected, atol=1e-4)


def test_inflation_rule_strictly_farther_than_radius() -> None:
    grid = _grid(["#" * 9] + ["#" + "." * 7 + "#"] * 7 + ["#" * 9])
    # radius 3 cells: the centre cell is exactly 4 cells from every wall -> traversable;
    # cells 3 from a wall are not farther than the radius
    space = compute_free_space(grid, 0.15)
    assert space.traversable.sum() == 1 and space.traversable[4, 4]
    space = compute_free_space(grid, 0.1499)
    assert space.traversable.sum() == 9
    assert space.start == Cell(4, 4)
    assert math.isclose(float(space.clearance_m[4, 4]), 0.2, rel_tol=1e-6)


def test_unknown_counts_as_obstacle_and_reachable_is_start_component() -> None:
    grid = _two_rooms()
    space = compute_free_space(grid, 0.1)  # 2 cells: the door of 7 stays open
    assert space.reachable[10, 5] and space.reachable[10, 15]
    assert not space.reachable[10, 22]  # the closet is a separate component
    assert not space.traversable[:, 25:].any()  # unknown
    assert space.floor[10, 1] and space.floor[10, 15] and not space.floor[10, 22]
    assert space.floor.sum() == 9 * 19 * 2 + 7
    # narrower door closes at radius 0.2 m (4 cells): two components, start in the larger
    closed = compute_free_space(grid, 0.2)
    assert not (closed.reachable[:, 1:10].any() and closed.reachable[:, 11:20].any())
    for array in (space.traversable, space.reachable, space.floor, space.clearance_m):
        assert not array.flags.writeable


def test_start_pose_selects_component_and_default_start_pose() -> None:
    grid = _two_rooms()
    closet = grid.cell_to_world(Cell(10, 22))
    space = compute_free_space(grid, 0.0, Pose(closet.x_m, closet.y_m, 0.0))
    assert space.reachable.sum() == 19 * 3
    assert space.floor.sum() == 19 * 3
    pose = start_pose(space, 1.0)
    assert grid.world_to_cell((pose.x_m, pose.y_m)) == space.start == Cell(10, 22)
    assert pose.yaw_rad == 1.0


@pytest.mark.parametrize(
    ("cell", "message"),
    [
        (Cell(0, 0), "in an obstacle"),
        (Cell(10, 26), "in unknown space"),
        (Cell(1, 1), "in the inflated zone"),
    ],
)
def test_start_errors_say_why(cell: Cell, message: str) -> None:
    grid = _two_rooms()
    point = grid.cell_to_world(cell)
    with pytest.raises(StartNotNavigable, match=message) as caught:
        compute_free_space(grid, 0.1, Pose(point.x_m, point.y_m, 0.5))
    assert f"({point.x_m:.3f}, {point.y_m:.3f}, 0.500)" in str(caught.value)


def test_start_outside_map() -> None:
    with pytest.raises(StartNotNavigable, match="outside the map"):
        compute_free_space(_two_rooms(), 0.1, Pose(-1.0, 0.3, 0.0))
    with pytest.raises(StartNotNavigable, match="outside the map"):
        compute_free_space(_two_rooms(), 0.1, Pose(0.3, 99.0, 0.0))


def test_no_reachable_free_space() -> None:
    with pytest.raises(NoReachableFreeSpace, match="no free cell"):
        compute_free_space(_grid(["###", "#?#"]), 0.1)
    with pytest.raises(NoReachableFreeSpace, match="farther than the robot radius"):
        compute_free_space(_grid(["#####", "#...#", "#####"]), 0.1)
    with pytest.raises(ValueError, match="robot_radius_m"):
        compute_free_space(_two_rooms(), -1.0)


def test_house_default_start() -> None:
    grid = load_map(shared_map("house"))
    space = compute_free_space(grid, 0.15)
    assert space.reachable[space.start]
    assert space.reachable.sum() > 30_000
    assert space.floor.sum() >= space.reachable.sum()
    assert not (space.reachable & ~space.floor).any()


# --- unknown that sight passes through ------------------------------------------------------
def _rooms_with_wall(wall: int, width: int) -> NDArray[np.int8]:
    """Two free 20 x 20 rooms split by a ``width``-cell wall, rim and wall of state ``wall``."""
    occ = np.full((22, 42 + width), FREE, dtype=np.int8)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = wall
    occ[1:-1, 21 : 21 + width] = wall
    return occ


def test_a_clean_map_has_no_see_through_gaps_and_no_warning() -> None:
    occ = _rooms_with_wall(OCCUPIED, 2)
    gaps, wall_side = see_through_unknown(occ)
    assert gaps == 0 and wall_side > 0
    assert see_through_warning(OccupancyGrid(occ, 0.05, source="clean.yaml")) is None


@pytest.mark.parametrize("width", [1, 2, SEE_THROUGH_GAP_CELLS])
def test_a_wall_greyed_into_unknown_is_a_gap_and_warns(width: int) -> None:
    occ = _rooms_with_wall(UNKNOWN, width)
    gaps, _ = see_through_unknown(occ)
    assert gaps == 20 * width  # every cell of the greyed wall
    warning = see_through_warning(OccupancyGrid(occ, 0.05, source="grey.yaml"))
    assert warning is not None and warning.kind == "see_through_unknown"
    assert warning.message.startswith("grey.yaml: ")
    assert f"{20 * width} unknown cells" in warning.message


def test_unknown_wider_than_the_gap_limit_or_beside_a_wall_core_is_no_gap() -> None:
    wide = _rooms_with_wall(UNKNOWN, SEE_THROUGH_GAP_CELLS + 1)
    assert see_through_unknown(wide)[0] == 0
    # an anti-aliased wall: unknown fringes around an occupied core block nothing
    fringed = _rooms_with_wall(OCCUPIED, 3)
    fringed[1:-1, 21] = fringed[1:-1, 23] = UNKNOWN
    assert see_through_unknown(fringed)[0] == 0
    # a few greyed cells in a map of solid walls: counted, but no warning
    door = _rooms_with_wall(OCCUPIED, 2)
    door[10:12, 21:23] = UNKNOWN
    assert see_through_unknown(door)[0] == 4
    assert see_through_warning(OccupancyGrid(door, 0.05, source="door.yaml")) is None


def test_a_blurred_real_map_warns_and_the_original_does_not(tmp_path: Path) -> None:
    import cv2

    yaml_path = shared_map("house")
    assert see_through_warning(load_map(yaml_path)) is None
    image_name = yaml.safe_load(yaml_path.read_text())["image"]  # map.pgm, or house.pgm bundled
    image = cv2.imread(str(yaml_path.with_name(image_name)), cv2.IMREAD_GRAYSCALE)
    cv2.imwrite(str(tmp_path / image_name), cv2.GaussianBlur(image, (0, 0), 1.0))
    (tmp_path / "map.yaml").write_text(yaml_path.read_text())
    warning = see_through_warning(load_map(tmp_path / "map.yaml"))
    assert warning is not None and "map.yaml" in warning.message
