"""Malformed and hostile map files against ``planner.map_io`` (local files and uploads).

The contract: every bad map is a ``PlanningError`` (``MapFormatError``, ``MapTooLarge`` or
``NoReachableFreeSpace``) whose message is one line naming the file and the field, and an
image whose declared size is over the cell limit is refused *before* its pixels are
allocated. tests/planner/test_map_io.py covers the ordinary cases; here are the hostile ones:
memory measured with tracemalloc (numpy allocations) or, for code paths inside OpenCV, in a
child process under an address-space limit and a timeout, so a regression cannot take the
shared machine down.
"""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import textwrap
import tracemalloc
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from fare_patrol.planner.errors import MapFormatError, MapTooLarge, PlanningError
from fare_patrol.planner.grid import OccupancyGrid
from fare_patrol.planner.map_io import load_map, load_map_bytes
from tests.helpers.maps import ROOT

YAML_OK = "image: m.pgm\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\n"
PGM_OK = b"P5\n4 3\n255\n" + bytes([254] * 12)
SMALL_PEAK_BYTES = 4 * 2**20  # "allocated nothing big": a few MiB at most
UPLOAD_MAX_CELLS = 1_000_000
FUZZ = settings(
    max_examples=150,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def _png(width: int, height: int, body: bytes | None = None) -> bytes:
    """A grey 8-bit PNG; ``body`` None = all-zero rows, zlib-compressed (a tiny file)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
        )

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    if body is None:
        packer = zlib.compressobj(9)
        row = bytes(width + 1)  # filter byte + pixels
        parts = [packer.compress(row) for _ in range(height)]
        body = b"".join(parts) + packer.flush()
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", body) + chunk(b"IEND", b"")


def _rle8_bmp(width: int, height: int) -> bytes:
    """An 8-bit run-length-encoded BMP whose pixel data is just "end of bitmap": ~1 KiB."""
    palette = b"".join(bytes((i, i, i, 0)) for i in range(256))
    offset = 14 + 40 + len(palette)
    info = struct.pack("<IiiHHIIiiII", 40, width, height, 1, 8, 1, 2, 2835, 2835, 256, 0)
    return b"BM" + struct.pack("<IHHI", offset + 2, 0, 0, offset) + info + palette + b"\x00\x01"


def _peak_bytes(action: Any) -> tuple[BaseException | None, int]:
    tracemalloc.start()
    try:
        action()
    except BaseException as error:  # returned to the caller
        caught: BaseException | None = error
    else:
        caught = None
    finally:
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    return caught, peak


def _one_line_naming(error: BaseException, label: str) -> None:
    text = str(error)
    assert "\n" not in text, text[:200]
    assert label in text, text[:200]
    assert len(text) < 400, f"message of {len(text)} chars: {text[:120]}..."


# --- huge declared dimensions: refused before allocation ----------------------------------
@pytest.mark.parametrize(
    ("name", "image"),
    [
        ("pgm-100k-square", b"P5\n100000 100000\n255\n"),
        ("pgm-ascii-100k-square", b"P2\n100000 100000\n255\n0 0 0\n"),
        ("ppm-100k-square", b"P6\n100000 100000\n255\n"),
        ("png-50k-square", _png(50_000, 50_000, body=b"x")),
        ("png-2^31-wide", _png(2**31 - 1, 1, body=b"x")),
    ],
)
def test_huge_declared_dimensions_rejected_before_allocating(name: str, image: bytes) -> None:
    error, peak = _peak_bytes(lambda: load_map_bytes(YAML_OK, image, name))
    assert isinstance(error, MapTooLarge), repr(error)
    assert error.field == "pixels"
    _one_line_naming(error, name)
    assert peak < SMALL_PEAK_BYTES, f"peak {peak / 2**20:.1f} MiB before refusing"


def test_truncated_image_under_the_limit_is_refused_before_allocating() -> None:
    # 7000 x 7000 = 49 M cells is under the default limit, but the data is missing
    error, peak = _peak_bytes(lambda: load_map_bytes(YAML_OK, b"P5\n7000 7000\n255\n\0\0", "t"))
    assert isinstance(error, MapFormatError) and error.field == "pixels", repr(error)
    assert "truncated" in str(error)
    assert peak < SMALL_PEAK_BYTES


def test_png_decompression_bomb_refused_by_its_header() -> None:
    bomb = _png(10_000, 10_000)  # 100 M pixels (~2 GB once decoded) in a ~100 KiB file
    assert len(bomb) < 200_000
    error, peak = _peak_bytes(
        lambda: load_map_bytes(YAML_OK, bomb, "bomb", max_cells=UPLOAD_MAX_CELLS)
    )
    assert isinstance(error, MapTooLarge), repr(error)
    assert peak < SMALL_PEAK_BYTES + len(bomb)


# --- bad YAML values -----------------------------------------------------------------------
@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("image: m.pgm\nresolution: .nan\norigin: [0, 0, 0]\n", "resolution"),
        ("image: m.pgm\nresolution: .inf\norigin: [0, 0, 0]\n", "resolution"),
        ("image: m.pgm\nresolution: 0.05\norigin: [0, .nan, 0]\n", "origin"),
        ("image: m.pgm\nresolution: 0.05\norigin: [0, 0, -.inf]\n", "origin"),
        ("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: .nan\n", "negate"),
        ("image: m.pgm\nresolution: '0.05'\norigin: [0, 0, 0]\n", "resolution"),
        ("image: m.pgm\nresolution: true\norigin: [0, 0, 0]\n", "resolution"),
        ("image: m.pgm\nresolution: [0.05]\norigin: [0, 0, 0]\n", "resolution"),
        ("image: m.pgm\nresolution: 0.05\norigin: {x: 0}\n", "origin"),
        ("image: m.pgm\nresolution: 0.05\norigin: 0\n", "origin"),
        ("image: [m.pgm]\nresolution: 0.05\norigin: [0, 0, 0]\n", "image"),
        ("image: ''\nresolution: 0.05\norigin: [0, 0, 0]\n", "image"),
        (
            "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\noccupied_thresh: .nan\n",
            "occupied_thresh",
        ),
        ("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nmode: {a: 1}\n", "mode"),
        ("42\n", "<document>"),
        ("", "<document>"),
        ("!!python/object/apply:os.system ['true']\n", "<yaml>"),  # safe_load refuses tags
    ],
)
def test_bad_yaml_values_give_one_line_naming_the_field(text: str, field: str) -> None:
    with pytest.raises(MapFormatError) as caught:
        load_map_bytes(text, PGM_OK, "bad.yaml")
    assert caught.value.field == field
    _one_line_naming(caught.value, "bad.yaml")


def test_impossible_yaml_date_is_a_map_format_error() -> None:
    with pytest.raises(MapFormatError):
        load_map_bytes("image: m.pgm\nresolution: 2001-02-30\norigin: [0, 0, 0]\n", PGM_OK)


def test_missing_image_and_directory_image_name_the_yaml(tmp_path: Path) -> None:
    path = tmp_path / "m.yaml"
    path.write_text("image: nowhere.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    with pytest.raises(MapFormatError) as caught:
        load_map(path)
    assert caught.value.field == "image" and "not found" in str(caught.value)
    _one_line_naming(caught.value, str(path))
    path.write_text(f"image: {tmp_path}\nresolution: 0.05\norigin: [0, 0, 0]\n")
    with pytest.raises(MapFormatError) as caught:
        load_map(path)
    assert caught.value.field == "image"


# --- hostile inputs that need a child process (OpenCV / unbounded work) ------------------
_CHILD = textwrap.dedent(
    """
    import json, resource, sys, time
    resource.setrlimit(resource.RLIMIT_AS, ({limit}, {limit}))
    sys.path.insert(0, {root!r})
    from fare_patrol.planner.errors import PlanningError
    from fare_patrol.planner.map_io import load_map, load_map_bytes
    args = json.loads(sys.stdin.read())
    start = time.perf_counter()
    try:
        {call}
        outcome, message, field = "loaded", "", ""
    except PlanningError as error:
        outcome, message, field = type(error).__name__, str(error), getattr(error, "field", "")
    except MemoryError:
        outcome, message, field = "MemoryError", "", ""
    seconds = time.perf_counter() - start
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({{"outcome": outcome, "message": message[:400], "length": len(message),
                      "field": field, "seconds": seconds, "rss_mb": rss_mb}}))
    """
)


def _isolated(
    call: str, args: dict[str, Any], *, limit_mb: int = 1024, timeout_s: float = 10.0
) -> dict[str, Any]:
    """Run ``call`` (using ``args``) in a child limited to ``limit_mb`` of address space."""
    code = _CHILD.format(limit=limit_mb * 2**20, root=str(ROOT), call=call)
    try:
        done = subprocess.run(
            [sys.executable, "-c", code],
            input=json.dumps(args),
            capture_output=True,
            text=True,
            timeout=timeout_s,
            check=False,
        )
    except subprocess.TimeoutExpired:
        return {"outcome": "timeout", "seconds": timeout_s, "rss_mb": -1, "length": -1}
    lines = done.stdout.strip().splitlines()
    assert lines, f"child failed: {done.stderr[-500:]}"
    result: dict[str, Any] = json.loads(lines[-1])
    return result


def _billion_laughs(levels: int, key: str) -> str:
    lines = [
        'l0: &l0 ["xxxxxxxx", "xxxxxxxx", "xxxxxxxx", "xxxxxxxx", "xxxxxxxx",'
        ' "xxxxxxxx", "xxxxxxxx", "xxxxxxxx", "xxxxxxxx", "xxxxxxxx"]'
    ]
    for level in range(1, levels):
        lines.append(f"l{level}: &l{level} [" + ", ".join([f"*l{level - 1}"] * 10) + "]")
    document = {
        "image": "m.pgm",
        "resolution": "0.05",
        "origin": "[0, 0, 0]",
        key: f"*l{levels - 1}",
    }
    return "\n".join(lines + [f"{k}: {v}" for k, v in document.items()]) + "\n"


def test_billion_laughs_yaml_fits_in_an_upload() -> None:
    text = _billion_laughs(9, "image")
    assert len(text) < 1024  # far below MapUpload.yaml_text's 16 KiB
    assert yaml.safe_load(text)["l8"][0][0][0][0][0][0][0][0][0] == "xxxxxxxx"  # 10^9 leaves


@pytest.mark.parametrize("key", ["image", "origin"])
def test_billion_laughs_yaml_is_rejected_quickly_with_a_short_message(key: str) -> None:
    result = _isolated(
        "load_map_bytes(args['yaml'], bytes.fromhex(args['pgm']), 'laughs.yaml')",
        {"yaml": _billion_laughs(9, key), "pgm": PGM_OK.hex()},
        timeout_s=4.0,
    )
    assert result["outcome"] == "MapFormatError", result
    assert result["length"] < 400 and result["seconds"] < 1.0, result


def test_bmp_decompression_bomb_refused_before_allocating() -> None:
    result = _isolated(
        "load_map_bytes(args['yaml'], bytes.fromhex(args['bmp']), 'bomb.bmp', max_cells=10**6)",
        {"yaml": YAML_OK, "bmp": _rle8_bmp(15_000, 15_000).hex()},
        limit_mb=1536,
    )
    assert result["outcome"] in ("MapTooLarge", "MapFormatError"), result
    # compare with a child that loads a tiny valid map in the same run: the bomb (which
    # would decode to 225 M pixels) may cost at most 100 MiB more than the imports do
    baseline = _isolated(
        "load_map_bytes(args['yaml'], bytes.fromhex(args['pgm']), 'ok.pgm')",
        {"yaml": YAML_OK, "pgm": PGM_OK.hex()},
    )
    assert baseline["outcome"] == "loaded", baseline
    assert result["rss_mb"] < baseline["rss_mb"] + 100, (result, baseline)


def test_small_rle8_bmp_still_loads_or_is_refused_cleanly() -> None:
    # the BMP builder itself is sound: at 100 x 100 the same file decodes (all-black, no free)
    result = _isolated(
        "load_map_bytes(args['yaml'], bytes.fromhex(args['bmp']), 'small.bmp')",
        {"yaml": YAML_OK, "bmp": _rle8_bmp(100, 100).hex()},
    )
    assert result["outcome"] in ("NoReachableFreeSpace", "MapFormatError", "loaded"), result


def test_image_that_is_not_a_regular_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "zero.yaml"
    path.write_text("image: /dev/zero\nresolution: 0.05\norigin: [0, 0, 0]\n")
    result = _isolated("load_map(args['path'])", {"path": str(path)}, limit_mb=768, timeout_s=5.0)
    assert result["outcome"] == "MapFormatError", result


# --- fuzz: random bytes as images, random YAML documents ----------------------------------
def _loads_or_refuses(yaml_text: str | bytes, image: bytes, label: str) -> None:
    try:
        grid = load_map_bytes(yaml_text, image, label, max_cells=UPLOAD_MAX_CELLS)
    except PlanningError as error:
        assert "\n" not in str(error)
        assert label in str(error)
    else:
        assert isinstance(grid, OccupancyGrid)
        assert grid.occupancy.size <= UPLOAD_MAX_CELLS


def _mutate(data: bytes, cut: int, flips: list[tuple[int, int]]) -> bytes:
    buffer = bytearray(data[: max(1, cut)])
    for position, value in flips:
        buffer[position % len(buffer)] = value
    return bytes(buffer)


VALID_IMAGES = [
    PGM_OK,
    b"P2\n3 2\n255\n254 254 0\n205 254 254\n",
    _png(6, 5),
    b"P5\n2 2\n65535\n" + np.full(4, 65000, dtype=">u2").tobytes(),
]


@FUZZ
@seed(11)
@given(
    st.sampled_from([b"", b"P5", b"P2", b"P6", b"P3", b"\x89PNG\r\n\x1a\n", b"BM", b"GIF89a"]),
    st.binary(max_size=300),
)
def test_random_bytes_as_images_are_refused_cleanly(prefix: bytes, body: bytes) -> None:
    _loads_or_refuses(YAML_OK, prefix + body, "fuzz-image")


@FUZZ
@seed(12)
@given(
    st.sampled_from(VALID_IMAGES),
    st.integers(min_value=0, max_value=400),
    st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 255)), max_size=4),
)
def test_mutated_valid_images_are_refused_cleanly(
    image: bytes, cut: int, flips: list[tuple[int, int]]
) -> None:
    _loads_or_refuses(YAML_OK, _mutate(image, cut, flips), "fuzz-mutated")


yaml_scalars = (
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**40), max_value=2**40)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=12)
)
yaml_values = st.recursive(
    yaml_scalars,
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=3)
    ),
    max_leaves=8,
)
MAP_KEYS = ["image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode"]


@FUZZ
@seed(13)
@given(st.dictionaries(st.sampled_from(MAP_KEYS), yaml_values, max_size=7))
def test_random_yaml_documents_are_refused_cleanly(replacements: dict[str, Any]) -> None:
    document: dict[str, Any] = {"image": "m.pgm", "resolution": 0.05, "origin": [0.0, 0.0, 0.0]}
    document.update(replacements)
    _loads_or_refuses(yaml.safe_dump(document), PGM_OK, "fuzz-yaml")


@FUZZ
@seed(14)
@given(st.binary(max_size=200) | st.text(max_size=200).map(str.encode))
def test_random_yaml_bytes_are_refused_cleanly(raw: bytes) -> None:
    _loads_or_refuses(raw, PGM_OK, "fuzz-yaml-bytes")
