"""Map loading: map_server value interpretation, image formats, orientation and every error."""

from __future__ import annotations

import hashlib
import math
import os
import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from fare_patrol.planner.errors import MapFormatError, MapTooLarge, NoReachableFreeSpace
from fare_patrol.planner.grid import FREE, OCCUPIED, UNKNOWN, Cell, OccupancyGrid, Pose
from fare_patrol.planner.map_io import (
    DEFAULT_MAX_CELLS,
    image_dimensions,
    load_map,
    load_map_bytes,
    max_image_bytes,
    save_map,
)
from tests.helpers.maps import shared_map

YAML = "image: {image}\nresolution: 0.05\norigin: [1.0, 2.0, 0.0]\n{extra}"


def _pgm(pixels: np.ndarray, maxval: int = 255, *, ascii_: bool = False) -> bytes:
    rows, cols = pixels.shape
    if ascii_:
        body = "\n".join(" ".join(str(int(v)) for v in row) for row in pixels)
        return f"P2\n# comment\n{cols} {rows}\n{maxval}\n{body}\n".encode()
    dtype = ">u2" if maxval > 255 else np.uint8
    return f"P5\n# c\n{cols} {rows}\n{maxval}\n".encode() + pixels.astype(dtype).tobytes()


def _write(tmp_path: Path, image_bytes: bytes, name: str = "m.pgm", extra: str = "") -> Path:
    (tmp_path / name).write_bytes(image_bytes)
    path = tmp_path / "m.yaml"
    path.write_text(YAML.format(image=name, extra=extra))
    return path


# a 2 x 3 map: top row free/unknown/occupied, bottom row free
PIXELS = np.array([[254, 205, 0], [254, 254, 254]], dtype=np.uint8)
EXPECTED = np.array([[FREE, UNKNOWN, OCCUPIED], [FREE, FREE, FREE]], dtype=np.int8)


def test_trinary_pgm_keeps_image_orientation_and_metadata(tmp_path: Path) -> None:
    data = _pgm(PIXELS)
    grid = load_map(_write(tmp_path, data))
    np.testing.assert_array_equal(grid.occupancy, EXPECTED)
    assert grid.resolution_m == 0.05
    assert grid.origin == Pose(1.0, 2.0, 0.0)
    assert grid.sha256 == hashlib.sha256(data).hexdigest()
    assert grid.source == str(tmp_path / "m.yaml")
    # the occupied pixel at the top right is the upper-right cell of the world
    x_m, y_m = grid.cell_to_world(Cell(0, 2))
    assert math.isclose(x_m, 1.0 + 2.5 * 0.05) and math.isclose(y_m, 2.0 + 1.5 * 0.05)


def test_p2_ascii_and_16_bit_pgm(tmp_path: Path) -> None:
    grid = load_map(_write(tmp_path, _pgm(PIXELS, ascii_=True)))
    np.testing.assert_array_equal(grid.occupancy, EXPECTED)
    wide = (PIXELS.astype(np.uint32) * 65535 // 255).astype(np.uint16)
    grid = load_map(_write(tmp_path, _pgm(wide, 65535)))
    np.testing.assert_array_equal(grid.occupancy, EXPECTED)


def test_negate_and_thresholds(tmp_path: Path) -> None:
    inverted = 255 - PIXELS
    grid = load_map(_write(tmp_path, _pgm(inverted), extra="negate: 1\n"))
    np.testing.assert_array_equal(grid.occupancy, EXPECTED)
    # with free_thresh 0.2 the 205 pixel (p = 0.196) becomes free
    grid = load_map(_write(tmp_path, _pgm(PIXELS), extra="free_thresh: 0.2\n"))
    assert grid.occupancy[0, 1] == FREE


def test_png_grey_rgb_rgba_and_16_bit(tmp_path: Path) -> None:
    ok, grey = cv2.imencode(".png", PIXELS)
    assert ok
    np.testing.assert_array_equal(
        load_map(_write(tmp_path, grey.tobytes(), "m.png")).occupancy, EXPECTED
    )
    rgb = np.dstack([PIXELS, PIXELS, PIXELS])
    rgb[1, 0] = (254, 0, 254)  # average 169 -> p = 0.337: unknown
    ok, encoded = cv2.imencode(".png", rgb)
    grid = load_map(_write(tmp_path, encoded.tobytes(), "m.png"))
    assert grid.occupancy[1, 0] == UNKNOWN and grid.occupancy[0, 2] == OCCUPIED
    rgba = np.dstack([PIXELS, PIXELS, PIXELS, np.full_like(PIXELS, 255)])
    rgba[1, 1, 3] = 0  # fully transparent -> unknown
    rgba[1, 2, 3] = 128  # half transparent: ignored in trinary, unknown in scale
    ok, encoded = cv2.imencode(".png", rgba)
    grid = load_map(_write(tmp_path, encoded.tobytes(), "m.png"))
    assert grid.occupancy[1, 1] == UNKNOWN and grid.occupancy[1, 2] == FREE
    grid = load_map(_write(tmp_path, encoded.tobytes(), "m.png", "mode: scale\n"))
    assert grid.occupancy[1, 1] == UNKNOWN and grid.occupancy[1, 2] == UNKNOWN
    assert grid.occupancy[1, 0] == FREE
    wide = (PIXELS.astype(np.uint32) * 257).astype(np.uint16)
    ok, encoded = cv2.imencode(".png", wide)
    np.testing.assert_array_equal(
        load_map(_write(tmp_path, encoded.tobytes(), "m.png")).occupancy, EXPECTED
    )


def test_raw_mode(tmp_path: Path) -> None:
    raw = np.array([[0, 100, 255], [10, 50, 101]], dtype=np.uint8)
    grid = load_map(_write(tmp_path, _pgm(raw), extra="mode: raw\n"))
    expected = [[FREE, OCCUPIED, UNKNOWN], [FREE, UNKNOWN, UNKNOWN]]
    np.testing.assert_array_equal(grid.occupancy, np.array(expected, dtype=np.int8))


def test_save_map_round_trips(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    cells = rng.choice(np.array([FREE, OCCUPIED, UNKNOWN], dtype=np.int8), size=(7, 11))
    cells[0, 0] = FREE
    grid = OccupancyGrid(cells, 0.1, Pose(-3.5, 2.25, 0.3))
    path = save_map(grid, tmp_path / "sub" / "yard.yaml")
    assert (tmp_path / "sub" / "yard.pgm").exists()
    loaded = load_map(path)
    np.testing.assert_array_equal(loaded.occupancy, cells)
    assert loaded.resolution_m == 0.1 and loaded.origin == grid.origin


def test_load_map_bytes_matches_load_map(tmp_path: Path) -> None:
    data = _pgm(PIXELS)
    yaml_path = _write(tmp_path, data)
    from_bytes = load_map_bytes(yaml_path.read_text(), data, "upload")
    np.testing.assert_array_equal(from_bytes.occupancy, EXPECTED)
    assert from_bytes.source == "upload"
    assert from_bytes.sha256 == load_map(yaml_path).sha256


def _png_header_only(width: int, height: int) -> bytes:
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    chunk = struct.pack(">I", len(ihdr)) + b"IHDR" + ihdr
    return b"\x89PNG\r\n\x1a\n" + chunk + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))


def test_huge_dimensions_rejected_before_decoding(tmp_path: Path) -> None:
    with pytest.raises(MapTooLarge, match="exceeds the limit"):
        load_map(_write(tmp_path, b"P5\n100000 100000\n255\n", "m.pgm"))
    with pytest.raises(MapTooLarge):
        load_map(_write(tmp_path, _png_header_only(50_000, 50_000), "m.png"))
    with pytest.raises(MapTooLarge):
        load_map(_write(tmp_path, _pgm(PIXELS)), max_cells=5)
    assert image_dimensions(_png_header_only(7, 3), "x") == (3, 7)


BAD_YAML = [
    ("image: [", "<yaml>"),
    ("- 1\n- 2\n", "<document>"),
    ("resolution: 0.05\norigin: [0, 0, 0]\n", "image"),
    ("image: m.pgm\norigin: [0, 0, 0]\n", "resolution"),
    ("image: m.pgm\nresolution: 0.05\n", "origin"),
    ("image: m.pgm\nresolution: 0\norigin: [0, 0, 0]\n", "resolution"),
    ("image: m.pgm\nresolution: -1\norigin: [0, 0, 0]\n", "resolution"),
    ("image: m.pgm\nresolution: fine\norigin: [0, 0, 0]\n", "resolution"),
    ("image: m.pgm\nresolution: 0.05\norigin: [0, 0]\n", "origin"),
    ("image: m.pgm\nresolution: 0.05\norigin: [0, a, 0]\n", "origin"),
    ("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 2\n", "negate"),
    (
        "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\noccupied_thresh: 1.5\n",
        "occupied_thresh",
    ),
    ("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nfree_thresh: -0.1\n", "free_thresh"),
    ("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nfree_thresh: 0.7\n", "free_thresh"),
    ("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nmode: fuzzy\n", "mode"),
    ("image: 3\nresolution: 0.05\norigin: [0, 0, 0]\n", "image"),
]


@pytest.mark.parametrize(("text", "field"), BAD_YAML)
def test_bad_yaml_names_file_and_field(tmp_path: Path, text: str, field: str) -> None:
    (tmp_path / "m.pgm").write_bytes(_pgm(PIXELS))
    path = tmp_path / "m.yaml"
    path.write_text(text)
    with pytest.raises(MapFormatError) as caught:
        load_map(path)
    assert caught.value.field == field
    assert str(caught.value).startswith(f"{path}: {field}: ")
    assert "\n" not in str(caught.value)


BAD_IMAGES = [
    (b"", "pixels"),
    (b"not an image at all", "image"),  # unknown format
    (b"P5\n3 2\n255\n\x00\x00", "pixels"),  # truncated data
    (b"P5\n3", "header"),  # truncated header
    (b"P5\n3 x\n255\n", "header"),
    (b"P5\n0 2\n255\n", "header"),
    (b"P2\n2 1\n255\n1\n", "pixels"),
    (b"P2\n2 1\n3\n1 9\n", "pixels"),  # value above maxval
    (b"\x89PNG\r\n\x1a\n\x00\x00", "header"),
    (_png_header_only(4, 4) + b"garbage", "pixels"),
]


@pytest.mark.parametrize(("data", "field"), BAD_IMAGES)
def test_bad_image_names_file_and_field(tmp_path: Path, data: bytes, field: str) -> None:
    with pytest.raises(MapFormatError) as caught:
        load_map(_write(tmp_path, data))
    assert caught.value.field == field
    assert caught.value.path == str(tmp_path / "m.pgm")


def test_missing_files(tmp_path: Path) -> None:
    with pytest.raises(MapFormatError, match="map YAML not found"):
        load_map(tmp_path / "nope.yaml")
    path = tmp_path / "m.yaml"
    path.write_text(YAML.format(image="absent.pgm", extra=""))
    with pytest.raises(MapFormatError, match=r"image: image file .*absent.pgm not found"):
        load_map(path)


def test_no_free_cell(tmp_path: Path) -> None:
    with pytest.raises(NoReachableFreeSpace, match="no free cell"):
        load_map(_write(tmp_path, _pgm(np.full((3, 3), 205, dtype=np.uint8))))


@pytest.mark.parametrize("name", ["house", "warehouse", "warehouse_large", "lab_ipa"])
def test_real_maps_load(name: str) -> None:
    grid = load_map(shared_map(name))
    assert grid.free.sum() > 10_000
    assert grid.occupied.any()


# --- hostile input: refused before any unbounded work ------------------------------------
@pytest.mark.parametrize(("ext", "name"), [(".bmp", "BMP"), (".jpg", "JPEG"), (".tiff", "TIFF")])
def test_formats_other_than_pgm_ppm_png_are_refused(tmp_path: Path, ext: str, name: str) -> None:
    ok, encoded = cv2.imencode(ext, PIXELS)
    assert ok
    with pytest.raises(MapFormatError) as caught:
        load_map(_write(tmp_path, encoded.tobytes(), "m" + ext))
    assert caught.value.field == "image" and name in str(caught.value)
    assert caught.value.path == str(tmp_path / ("m" + ext))


@pytest.mark.parametrize(
    "text",
    [
        "image: &i m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n",
        "o: &o [0, 0, 0]\nimage: m.pgm\nresolution: 0.05\norigin: *o\n",
        "image: m.pgm\nresolution: 0.05\norigin: *nowhere\n",
    ],
)
def test_yaml_anchors_and_aliases_are_refused(text: str) -> None:
    with pytest.raises(MapFormatError, match=r"not allowed|not valid YAML") as caught:
        load_map_bytes(text, _pgm(PIXELS), "a.yaml")
    assert caught.value.field == "<yaml>" and str(caught.value).startswith("a.yaml: ")


def test_yaml_constructor_errors_and_deep_nesting_are_map_format_errors() -> None:
    for text in (
        "image: m.pgm\nresolution: 2001-02-30\norigin: [0, 0, 0]\n",
        "image: m.pgm\nresolution: " + "[" * 3000 + "]" * 3000 + "\norigin: [0, 0, 0]\n",
    ):
        with pytest.raises(MapFormatError) as caught:
            load_map_bytes(text, _pgm(PIXELS), "d.yaml")
        assert caught.value.field == "<yaml>" and "d.yaml" in str(caught.value)


def test_values_quoted_in_errors_are_short_one_liners() -> None:
    huge = "[" + ", ".join(['"' + "x" * 500 + '"'] * 200) + "]"
    for key, text in (
        ("resolution", f"image: m.pgm\nresolution: {huge}\norigin: [0, 0, 0]\n"),
        ("origin", f"image: m.pgm\nresolution: 0.05\norigin: {huge}\n"),
        ("image", f"image: {{a: {huge}}}\nresolution: 0.05\norigin: [0, 0, 0]\n"),
        ("mode", f"image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nmode: '{'y' * 900}'\n"),
    ):
        with pytest.raises(MapFormatError) as caught:
            load_map_bytes(text, _pgm(PIXELS), "v.yaml")
        assert caught.value.field == key
        assert len(caught.value.problem) <= 120 and "\n" not in str(caught.value), key


def test_image_and_yaml_must_be_regular_files(tmp_path: Path) -> None:
    path = tmp_path / "m.yaml"
    path.write_text(YAML.format(image=os.devnull, extra=""))
    with pytest.raises(MapFormatError, match="not a regular file") as caught:
        load_map(path)
    assert caught.value.field == "image"
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)  # opening it must not wait for a writer
    path.write_text(YAML.format(image="pipe", extra=""))
    with pytest.raises(MapFormatError, match="not a regular file"):
        load_map(path)
    with pytest.raises(MapFormatError, match="map YAML is not a regular file"):
        load_map(fifo)


def test_image_file_size_is_bounded_by_max_cells(tmp_path: Path) -> None:
    assert max_image_bytes(10) < 2 * 2**20
    data = _pgm(PIXELS) + bytes(max_image_bytes(10))
    with pytest.raises(MapFormatError, match="more than the limit") as caught:
        load_map(_write(tmp_path, data), max_cells=10)
    assert caught.value.field == "image"
    with pytest.raises(MapTooLarge):
        load_map_bytes(YAML.format(image="m.pgm", extra=""), data, "big", max_cells=10)


def test_default_cell_limit_leaves_room_for_real_sites() -> None:
    # ~14-18 bytes per cell while loading: 50 M cells stay under ~1 GB, 12x the 100 m site
    assert 10 * 4_000_000 <= DEFAULT_MAX_CELLS <= 50_000_000
