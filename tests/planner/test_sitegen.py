"""Site generator: deterministic, one connected free space, loads back through map_io."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from fare_patrol.planner.free_space import compute_free_space
from fare_patrol.planner.grid import FREE, OCCUPIED, UNKNOWN
from fare_patrol.planner.map_io import load_map
from fare_patrol.planner.sitegen import generate_site, main


def _free_components(cells: np.ndarray) -> int:
    count, _ = cv2.connectedComponents((cells == FREE).astype(np.uint8), connectivity=8)
    return int(count) - 1


def test_deterministic_per_seed() -> None:
    first = generate_site(30.0, 20.0, 0.05, seed=3)
    again = generate_site(30.0, 20.0, 0.05, seed=3)
    other = generate_site(30.0, 20.0, 0.05, seed=4)
    np.testing.assert_array_equal(first.occupancy, again.occupancy)
    assert not np.array_equal(first.occupancy, other.occupancy)
    assert first.shape == (400, 600)


@pytest.mark.parametrize(
    ("width_m", "height_m", "seed"), [(40.0, 30.0, 7), (24.0, 20.0, 1), (55.0, 35.0, 11)]
)
def test_free_space_is_one_component_and_navigable(
    width_m: float, height_m: float, seed: int
) -> None:
    grid = generate_site(width_m, height_m, 0.05, seed)
    assert _free_components(grid.occupancy) == 1
    states = set(np.unique(grid.occupancy).tolist())
    assert states == {FREE, OCCUPIED, UNKNOWN}
    assert (grid.occupancy[0] == UNKNOWN).all()  # unknown band outside the fence
    space = compute_free_space(grid, 0.15)
    # doors and aisles are wide enough for the robot: almost all the floor is reachable
    assert space.reachable.sum() > 0.85 * space.floor.sum()
    assert space.floor.sum() == (grid.occupancy == FREE).sum()


def test_cli_writes_a_loadable_map(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "yard"
    assert main(["--seed", "5", "--out", str(out), "--width-m", "26", "--height-m", "21"]) == 0
    assert "wrote" in capsys.readouterr().out
    grid = load_map(tmp_path / "yard.yaml")
    np.testing.assert_array_equal(grid.occupancy, generate_site(26.0, 21.0, 0.05, 5).occupancy)
    assert main(["--out", str(out), "--width-m", "5"]) == 2
    assert "at least" in capsys.readouterr().err


def test_bundled_map_is_the_generated_default(bundled_map: Path) -> None:
    grid = load_map(bundled_map)
    np.testing.assert_array_equal(grid.occupancy, generate_site(40.0, 30.0, 0.05, 7).occupancy)


def test_large_site_is_connected() -> None:
    grid = generate_site(100.0, 100.0, 0.05, seed=3)
    assert grid.shape == (2000, 2000)
    assert _free_components(grid.occupancy) == 1
