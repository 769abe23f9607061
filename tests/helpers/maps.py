"""Maps for tests: the real maps in ../shared/maps (skipped with a reason when absent), the
bundled map, and small hand-drawn grids (planning them takes well under a second)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fare_patrol.planner.free_space import compute_free_space
from fare_patrol.planner.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, Pose
from fare_patrol.planner.map_io import save_map
from fare_patrol.planner.types import FreeSpace

ROOT = Path(__file__).resolve().parents[2]
SHARED_MAPS = ROOT.parent / "shared" / "maps"
BUNDLED_MAP = ROOT / "configs" / "maps" / "recycling_yard.yaml"


BUNDLED_HOUSE = ROOT / "configs" / "maps" / "house.yaml"


def shared_map(name: str) -> Path:
    """``../shared/maps/<name>/map.yaml``, or skip the test with a reason; the house map is
    also bundled (MIT-0, ``configs/maps/house.yaml``), so its tests run from a fresh clone."""
    path = SHARED_MAPS / name / "map.yaml"
    if not path.exists() and name == "house":
        return BUNDLED_HOUSE
    if not path.exists():
        pytest.skip(f"real map {path} not present (../shared/maps is outside the repo)")
    return path


def room_grid(cols: int = 60, rows: int = 40, pillar: bool = True) -> OccupancyGrid:
    """A walled room of ``cols x rows`` cells at 0.1 m with an optional pillar in the middle."""
    occupancy = np.zeros((rows, cols), np.int8)
    occupancy[0, :] = occupancy[-1, :] = occupancy[:, 0] = occupancy[:, -1] = 100
    if pillar:
        occupancy[rows // 2 - 6 : rows // 2 + 6, cols // 2 - 2 : cols // 2 + 2] = 100
    return OccupancyGrid(occupancy, 0.1)


def walled_box(rows: int, cols: int) -> np.ndarray:
    """Occupancy values of an empty ``rows x cols`` room: free inside a one-cell wall."""
    occupancy = np.full((rows, cols), FREE, dtype=np.int8)
    occupancy[0, :] = occupancy[-1, :] = occupancy[:, 0] = occupancy[:, -1] = OCCUPIED
    return occupancy


def free_space_of(
    occupancy: np.ndarray, resolution_m: float = 0.1, radius_m: float = 0.15
) -> FreeSpace:
    """The planner's free space of an occupancy array (the start: the largest component)."""
    return compute_free_space(OccupancyGrid(occupancy, resolution_m), radius_m)


def write_room(directory: Path, name: str = "room", **kwargs: Any) -> Path:
    """``room_grid(**kwargs)`` saved as ``<directory>/<name>.yaml`` (map_server files)."""
    directory.mkdir(parents=True, exist_ok=True)
    return save_map(room_grid(**kwargs), directory / f"{name}.yaml")


def two_rooms() -> OccupancyGrid:
    """Two 4 m x 3 m rooms joined by a 1 m door, 0.05 m cells."""
    occ = np.full((64, 164), FREE, dtype=np.int8)
    occ[:2, :] = occ[-2:, :] = occ[:, :2] = occ[:, -2:] = OCCUPIED
    occ[:, 81:83] = OCCUPIED
    occ[22:42, 81:83] = FREE  # the door
    return OccupancyGrid(occ, 0.05, Pose(-1.0, 2.0, 0.0))


ROOMS = [
    "##########################",
    "#...........#.......#....#",
    "#...........#.......#....#",
    "#...........#.......#....#",
    "#...........#.......#....#",
    "#...................#....#",
    "#...................#....#",
    "#...................#....#",
    "#...........#.......#....#",
    "#...........#.......#????#",
    "#...........#.......#????#",
    "##########################",
]


def grid_of(rows: list[str], resolution_m: float = 0.1) -> OccupancyGrid:
    """A grid drawn as text: ``#`` occupied, ``.`` free, ``?`` unknown (row 0 is the top)."""
    table = {"#": OCCUPIED, ".": FREE, "?": UNKNOWN}
    occupancy = np.array([[table[ch] for ch in row] for row in rows], dtype=np.int8)
    return OccupancyGrid(occupancy, resolution_m)


def zone_site() -> OccupancyGrid:
    """A 16 m x 6 m site at 0.1 m: five 3.2 m rooms along the top, each with a 1 m door onto
    a 1.8 m corridor along the bottom (``zone_site_room`` gives a room's polygon). With a
    90 deg / 3 m camera the plain loop takes about 210 s and the middle room, seen only from
    inside, waits that long; visiting it twice per cycle brings it under 120 s."""
    rows, cols = 60, 160
    occupancy = np.zeros((rows, cols), np.int8)
    occupancy[0, :] = occupancy[-1, :] = occupancy[:, 0] = occupancy[:, -1] = OCCUPIED
    wall_row = rows - 20
    occupancy[wall_row, :] = OCCUPIED
    width = (cols - 2) / 5
    for k in range(1, 5):
        occupancy[:wall_row, round(1 + k * width)] = OCCUPIED
    for k in range(5):
        door = round(1 + (k + 0.5) * width)
        occupancy[wall_row, door - 5 : door + 5] = FREE
    return OccupancyGrid(occupancy, 0.1)


def zone_site_room(k: int) -> list[list[float]]:
    """The map-frame polygon of room ``k`` (0 = west) of ``zone_site`` (inside its walls)."""
    width = (160 - 2) / 5
    x0, x1 = (1 + k * width) * 0.1, (1 + (k + 1) * width) * 0.1
    y0, y1 = 2.0, 5.9
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]


def keepout_room() -> OccupancyGrid:
    """A walled 10 m x 6 m hall at 0.1 m with two pillars; a keepout lane across its middle
    (``KEEPOUT_LANE``) leaves a 1.5 m gap at the bottom to drive through."""
    rows, cols = 60, 100
    occupancy = np.zeros((rows, cols), np.int8)
    occupancy[0, :] = occupancy[-1, :] = occupancy[:, 0] = occupancy[:, -1] = OCCUPIED
    occupancy[15:22, 20:27] = OCCUPIED
    occupancy[38:45, 72:79] = OCCUPIED
    return OccupancyGrid(occupancy, 0.1)


#: x 4.6-5.4 m from the top wall down to y = 1.6 m (map frame) in ``keepout_room``.
KEEPOUT_LANE = [[4.6, 1.6], [5.4, 1.6], [5.4, 6.0], [4.6, 6.0]]
