"""Zone input: the zones YAML, polygons and mask images, and one clear error per bad input."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from fare_patrol.planner.errors import ZoneFormatError
from fare_patrol.planner.grid import FREE, OCCUPIED, OccupancyGrid, Pose
from fare_patrol.planner.map_io import metadata_yaml
from fare_patrol.planner.pipeline import plan_patrol
from fare_patrol.planner.polygons import polygon_cells, self_intersection
from fare_patrol.planner.types import PlanOptions, SensorModel
from fare_patrol.planner.zones import decode_cells, encode_cells, write_keepout_mask
from fare_patrol.planner.zones_file import load_zones, read_zones
from tests.helpers.maps import BUNDLED_MAP, room_grid

# room_grid(): 60 x 40 cells of 0.1 m, origin (0, 0): x 0..6 m, y 0..4 m
ZONE_A = [[1.0, 1.0], [2.5, 1.0], [2.5, 3.0], [1.0, 3.0]]  # cols 10..24, y 1..3 m
ZONE_B = [[3.5, 0.5], [5.5, 0.5], [5.5, 1.5], [4.5, 1.5], [4.5, 3.5], [3.5, 3.5]]  # an L
LANE = [[2.8, 0.1], [3.2, 0.1], [3.2, 3.9], [2.8, 3.9]]


def _write(path: Path, document: Any) -> Path:
    path.write_text(yaml.safe_dump(document) if not isinstance(document, str) else document)
    return path


def _zones_doc(**extra: Any) -> dict[str, Any]:
    return {
        "zones": [
            {"name": "a", "polygon": ZONE_A, "revisit_deadline_s": 60, "weight": 2.0},
            {"name": "b", "polygon": ZONE_B},
        ],
        "keepout": [{"name": "lane", "polygon": LANE}],
        **extra,
    }


def _cells_by_hand(grid: OccupancyGrid, x0: float, x1: float, y0: float, y1: float) -> Any:
    """Cells whose centre lies in the axis-aligned box (the box edges on cell edges)."""
    mask = np.zeros(grid.shape, dtype=bool)
    res = grid.resolution_m
    c0, c1 = round(x0 / res), round(x1 / res)
    r0, r1 = grid.rows - round(y1 / res), grid.rows - round(y0 / res)
    mask[r0:r1, c0:c1] = True
    return mask


def _write_mask(directory: Path, grid: OccupancyGrid, values: Any, **meta: Any) -> Path:
    import cv2

    image = directory / "mask.pgm"
    cv2.imwrite(str(image), values.astype(np.uint8))
    text = metadata_yaml(grid, "mask.pgm")
    document = yaml.safe_load(text) | meta
    return _write(directory / "mask.yaml", document)


def _mask_values(grid: OccupancyGrid) -> Any:
    values = np.full(grid.shape, 255, dtype=np.uint8)
    values[_cells_by_hand(grid, 1.0, 2.5, 1.0, 3.0)] = 100
    values[_cells_by_hand(grid, 3.5, 5.5, 0.5, 1.5)] = 50
    values[_cells_by_hand(grid, 3.5, 4.5, 1.5, 3.5)] = 50
    values[_cells_by_hand(grid, 2.8, 3.2, 0.1, 3.9)] = 0
    return values


def test_polygon_cells_are_the_cells_whose_centre_is_inside() -> None:
    grid = room_grid()
    assert np.array_equal(polygon_cells(grid, ZONE_A), _cells_by_hand(grid, 1.0, 2.5, 1.0, 3.0))
    expected_l = _cells_by_hand(grid, 3.5, 5.5, 0.5, 1.5) | _cells_by_hand(grid, 3.5, 4.5, 1.5, 3.5)
    assert np.array_equal(polygon_cells(grid, ZONE_B), expected_l)
    # a triangle: every cell centre tested against the half-plane rule directly
    triangle = [[1.0, 0.5], [5.0, 0.5], [1.0, 3.5]]
    rows, cols = np.mgrid[0 : grid.rows, 0 : grid.cols]
    x, y = (cols + 0.5) * 0.1, (grid.rows - rows - 0.5) * 0.1
    inside = (x >= 1.0) & (y >= 0.5) & (3.0 * x + 4.0 * y <= 17.0 + 1e-9)
    assert np.array_equal(polygon_cells(grid, triangle), inside)


def test_polygon_cells_follow_a_rotated_origin() -> None:
    grid = OccupancyGrid(np.zeros((40, 60), np.int8), 0.1, Pose(2.0, -1.0, np.pi / 2))
    # map frame x = 2 - grid y, y = -1 + grid x: the grid box x 1..2.5, y 1..3 is this one
    rotated = [
        [2.0 - 1.0, -1.0 + 1.0],
        [2.0 - 1.0, -1.0 + 2.5],
        [2.0 - 3.0, -1.0 + 2.5],
        [2.0 - 3.0, 0.0],
    ]
    unrotated = room_grid()
    assert np.array_equal(polygon_cells(grid, rotated), polygon_cells(unrotated, ZONE_A))


def test_self_intersection_finds_crossing_touching_and_spikes() -> None:
    assert self_intersection(ZONE_A) is None
    assert self_intersection(ZONE_B) is None
    assert self_intersection([[0, 0], [2, 2], [2, 0], [0, 2]]) == (0, 2)  # bow tie
    assert self_intersection([[0, 0], [4, 0], [4, 4], [2, 0], [0, 4]]) is not None  # touches
    assert self_intersection([[0, 0], [4, 0], [2, 0], [2, 3]]) is not None  # folds back
    assert self_intersection([[0, 0], [1, 0], [1, 0], [0, 1]]) == (1, 1)  # repeated vertex


def test_read_zones_file(tmp_path: Path) -> None:
    zones = read_zones(_write(tmp_path / "zones.yaml", _zones_doc()))
    assert [z.name for z in zones.zones] == ["a", "b"]
    assert zones.zones[0].revisit_deadline_s == 60.0 and zones.zones[0].weight == 2.0
    assert zones.zones[1].revisit_deadline_s is None and zones.zones[1].weight == 1.0
    assert zones.keepout[0].kind == "keepout" and zones.keepout[0].polygon_m[0] == (2.8, 0.1)
    closed = _zones_doc()
    closed["zones"][0]["polygon"] = [*ZONE_A, list(ZONE_A[0])]  # a closed ring is fine
    assert read_zones(_write(tmp_path / "closed.yaml", closed)).zones[0].polygon_m == tuple(
        tuple(v) for v in ZONE_A
    )


def test_mask_and_polygons_give_the_same_zones_and_plans(tmp_path: Path) -> None:
    grid = room_grid()
    polygons = load_zones(_write(tmp_path / "polygons.yaml", _zones_doc()), grid)
    _write_mask(tmp_path, grid, _mask_values(grid))
    by_mask = load_zones(
        _write(
            tmp_path / "masked.yaml",
            {
                "mask": "mask.yaml",
                "zones": [
                    {"name": "a", "mask_value": 100, "revisit_deadline_s": 60, "weight": 2.0},
                    {"name": "b", "mask_value": 50},
                ],
                "keepout": [{"name": "lane", "mask_value": 0}],
            },
        ),
        grid,
    )
    for one, other in zip(
        (*polygons.zones, *polygons.keepout_zones),
        (*by_mask.zones, *by_mask.keepout_zones),
        strict=True,
    ):
        assert one.name == other.name
        assert np.array_equal(one.cells, other.cells)
        assert one.revisit_deadline_s == other.revisit_deadline_s
    assert np.array_equal(polygons.keepout, by_mask.keepout)
    options = PlanOptions(sensor=SensorModel.from_degrees(90.0, 3.0))
    first = plan_patrol(grid, options, zones=polygons)
    second = plan_patrol(grid, options, zones=by_mask)
    assert first.waypoints == second.waypoints
    assert np.array_equal(first.path_m, second.path_m)
    assert first.metrics.zones == second.metrics.zones


def test_cells_round_trip_and_keepout_mask_file(tmp_path: Path) -> None:
    grid = room_grid()
    zones = load_zones(_write(tmp_path / "zones.yaml", _zones_doc()), grid)
    for zone in zones.zones:
        assert np.array_equal(decode_cells(encode_cells(zone.cells), grid.shape), zone.cells)
    from fare_patrol.planner.map_io import load_map

    mask = load_map(write_keepout_mask(zones, grid, tmp_path / "keepout" / "mask.yaml"))
    assert mask.resolution_m == grid.resolution_m and mask.origin == grid.origin
    assert np.array_equal(mask.occupancy == OCCUPIED, zones.keepout)
    assert np.array_equal(mask.occupancy == FREE, ~zones.keepout)


BAD_DOCUMENTS = [
    (
        "bow tie",
        {"zones": [{"name": "x", "polygon": [[1, 1], [2, 2], [2, 1], [1, 2]]}]},
        "zones[0].polygon: self-intersecting polygon: edge 0-1 and edge 2-3 cross",
    ),
    (
        "outside",
        {"zones": [{"name": "x", "polygon": [[1, 1], [7, 1], [7, 2], [1, 2]]}]},
        "zones[0].polygon: vertex 1 (7.000, 1.000) of 'x' is outside the map",
    ),
    (
        "unknown key",
        {"zones": [{"name": "x", "polygon": ZONE_A, "deadline": 5}]},
        "zones[0]: unknown key 'deadline'",
    ),
    (
        "unknown top key",
        {"zones": [{"name": "x", "polygon": ZONE_A}], "zone": []},
        "<document>: unknown key 'zone'",
    ),
    (
        "keepout deadline",
        {"keepout": [{"name": "x", "polygon": ZONE_A, "revisit_deadline_s": 5}]},
        "keepout[0]: unknown key 'revisit_deadline_s'",
    ),
    (
        "duplicate",
        {"zones": [{"name": "x", "polygon": ZONE_A}], "keepout": [{"name": "x", "polygon": LANE}]},
        "keepout[0].name: duplicate name 'x' (also zones[0])",
    ),
    (
        "zero deadline",
        {"zones": [{"name": "x", "polygon": ZONE_A, "revisit_deadline_s": 0}]},
        "zones[0].revisit_deadline_s: must be positive, got 0",
    ),
    (
        "negative deadline",
        {"zones": [{"name": "x", "polygon": ZONE_A, "revisit_deadline_s": -5}]},
        "zones[0].revisit_deadline_s: must be positive, got -5",
    ),
    (
        "text deadline",
        {"zones": [{"name": "x", "polygon": ZONE_A, "revisit_deadline_s": "5 min"}]},
        "zones[0].revisit_deadline_s: must be a number",
    ),
    (
        "zero weight",
        {"zones": [{"name": "x", "polygon": ZONE_A, "weight": 0}]},
        "zones[0].weight: must be positive",
    ),
    (
        "both",
        {"mask": "m.yaml", "zones": [{"name": "x", "polygon": ZONE_A, "mask_value": 3}]},
        "zones[0]: 'x' needs exactly one of polygon and mask_value",
    ),
    ("neither", {"zones": [{"name": "x"}]}, "zones[0]: 'x' needs exactly one of polygon"),
    (
        "value without mask",
        {"zones": [{"name": "x", "mask_value": 3}]},
        "zones[0].mask_value: given, but the file names no mask",
    ),
    (
        "two vertices",
        {"zones": [{"name": "x", "polygon": [[1, 1], [2, 2]]}]},
        "zones[0].polygon: needs at least 3 vertices, got 2",
    ),
    (
        "flat",
        {"zones": [{"name": "x", "polygon": [[1, 1], [2, 1], [3, 1]]}]},
        "zones[0].polygon: self-intersecting polygon",
    ),
    ("no name", {"zones": [{"polygon": ZONE_A}]}, "zones[0].name: must be 1-64 letters"),
    (
        "on walls only",
        {"zones": [{"name": "x", "polygon": [[0, 0], [6, 0], [6, 0.1], [0, 0.1]]}]},
        "zones[0].polygon: 'x' covers no free cell of the map",
    ),
    ("empty", {"zones": []}, "<document>: no zones and no keepout areas"),
    ("list", ["zones"], "<document>: must be a mapping"),
    (
        "alias",
        "zones:\n  - &z {name: x, polygon: [[1, 1], [2, 1], [2, 2]]}\n  - *z\n",
        "<file>: YAML anchor (&name) is not allowed",
    ),
    ("bad yaml", "zones: [\n", "<file>: zones file is not valid YAML"),
]


@pytest.mark.parametrize(
    ("case", "document", "message"), BAD_DOCUMENTS, ids=[c[0] for c in BAD_DOCUMENTS]
)
def test_bad_zone_files_give_one_clear_error(
    case: str, document: Any, message: str, tmp_path: Path
) -> None:
    path = _write(tmp_path / "zones.yaml", document)
    with pytest.raises(ZoneFormatError) as caught:
        load_zones(path, room_grid())
    text = str(caught.value)
    assert text.startswith(f"{path}: ") and message in text, text
    assert "\n" not in text


@pytest.mark.parametrize(
    ("case", "change", "message"),
    [
        ("size", {"rows": 30}, "image is 60 x 30 pixels, the map 60 x 40 cells"),
        ("resolution", {"resolution": 0.2}, "resolution 0.2 m differs from the map's 0.1 m"),
        ("origin", {"origin": [0.5, 0.0, 0.0]}, "origin [0.5, 0.0, 0.0] differs from the map's"),
        ("value", {"value": 7}, "zones[0].mask_value: no pixel of the mask has value 7"),
        ("missing", {"missing": True}, "mask: mask YAML"),
    ],
)
def test_bad_masks_give_one_clear_error(
    case: str, change: dict[str, Any], message: str, tmp_path: Path
) -> None:
    grid = room_grid()
    values = _mask_values(grid)
    if "rows" in change:
        values = values[: change["rows"]]
    meta = {k: change[k] for k in ("resolution", "origin") if k in change}
    _write_mask(tmp_path, grid, values, **meta)
    if change.get("missing"):
        (tmp_path / "mask.yaml").unlink()
    zones = _write(
        tmp_path / "zones.yaml",
        {"mask": "mask.yaml", "zones": [{"name": "a", "mask_value": change.get("value", 100)}]},
    )
    with pytest.raises(ZoneFormatError) as caught:
        load_zones(zones, grid)
    assert message in str(caught.value), str(caught.value)
    assert str(caught.value).startswith(f"{zones}: ")


def test_missing_zones_file(tmp_path: Path) -> None:
    with pytest.raises(ZoneFormatError, match=r"zones file .* not found"):
        read_zones(tmp_path / "nope.yaml")


def test_bundled_zones_file_loads() -> None:
    from fare_patrol.planner.map_io import load_map

    grid = load_map(BUNDLED_MAP)
    zones = load_zones(BUNDLED_MAP.parent / "recycling_yard_zones.yaml", grid)
    assert [z.name for z in zones.zones] == ["battery_bays", "office"]
    assert [z.revisit_deadline_s for z in zones.zones] == [300.0, None]
    assert [z.name for z in zones.keepout_zones] == ["forklift_lane"]
    assert zones.keepout.any()
