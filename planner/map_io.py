"""ROS map_server map files (YAML + PGM/PNG) <-> ``OccupancyGrid``.

Implements the map_server "Value Interpretation" of the ROS wiki
(http://wiki.ros.org/map_server) reduced to the planner's three cell states:

* YAML keys: ``image`` (relative to the YAML's folder, or absolute), ``resolution`` [m/cell],
  ``origin`` [x, y, yaw] (pose of the lower-left pixel), and the optional ``negate``
  (default 0), ``occupied_thresh`` (0.65), ``free_thresh`` (0.196), ``mode`` (``trinary``).
* A pixel's lightness ``v`` in [0, 1] (8-bit / 255, 16-bit / 65535, PGM / maxval; colour
  images average their colour channels) gives ``p = 1 - v`` (``p = v`` with ``negate``).
* ``trinary`` and ``scale``: occupied if ``p > occupied_thresh``, free if ``p < free_thresh``,
  else unknown. ``scale`` differs only in that any transparency (alpha < max) is unknown,
  and its in-between grades collapse to unknown because the planner has three states.
  In ``trinary`` a fully transparent pixel (alpha = 0) is unknown, other alpha is ignored.
* ``raw``: the pixel value is the nav_msgs occupancy itself (8-bit value, ``negate`` ignored):
  ``0..100`` is scaled to ``q = value / 100`` and thresholded like ``p``; ``>= 101`` is unknown.

Images: PGM (P2 ASCII, P5 binary, 8 and 16 bit, any maxval), PPM (P3, P6) and PNG (grey, grey +
alpha, RGB, RGBA, palette; 8 and 16 bit), recognised by their magic bytes; anything else (BMP,
JPEG, TIFF ...) is refused, because those decoders allocate by a header nobody checked.
Image row 0 is the top of the map and stays row 0 of ``OccupancyGrid.occupancy``. Width and
height are read from the PGM/PPM header or the PNG IHDR chunk *before* any pixel is decoded, so
an oversized image raises ``MapTooLarge`` without allocating it.

Hostile input is bounded before work is done: YAML anchors and aliases are refused (an alias
bomb expands 600 bytes into 10^9 nodes), files must be regular files no larger than
``max_image_bytes(max_cells)`` (``image: /dev/zero`` would read forever), and any value quoted in
an error is cut to one short line.

Every failure is a ``MapFormatError`` (or subclass) naming the file and the field, or
``NoReachableFreeSpace`` when the map has no free cell.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import reprlib
import stat
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray

from fare_patrol.planner.errors import MapFormatError, MapTooLarge, NoReachableFreeSpace
from fare_patrol.planner.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, Pose

__all__ = [
    "DEFAULT_MAX_CELLS",
    "MAX_YAML_BYTES",
    "MapMetadata",
    "decode_image",
    "image_dimensions",
    "interpret_pixels",
    "load_map",
    "load_map_bytes",
    "max_image_bytes",
    "parse_metadata",
    "save_map",
]

# Loading peaks at ~14-18 bytes per cell (image, float lightness, raw values, occupancy), so
# 50 M cells stay under ~1 GB; real sites are far smaller (the 100 m site at 5 cm is 4 M).
DEFAULT_MAX_CELLS = 50_000_000
MAX_YAML_BYTES = 1 << 20  # map_server YAMLs are a few hundred bytes
# The largest image file of max_cells pixels: 8 bytes per pixel covers 16-bit RGB(A) PNG and
# P5/P6 and 8-bit ASCII P2 ("254 " is 4 bytes); the slack covers headers and PNG chunks.
_IMAGE_BYTES_PER_CELL = 8
_IMAGE_SLACK_BYTES = 1 << 20
Mode = Literal["trinary", "scale", "raw"]

# map_saver's trinary encoding, used by save_map
_PGM_FREE = 254
_PGM_UNKNOWN = 205
_PGM_OCCUPIED = 0

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNM_MAGICS = (b"P2", b"P3", b"P5", b"P6")


@dataclass(frozen=True, slots=True)
class MapMetadata:
    """The validated contents of a map_server YAML file."""

    image: str
    resolution_m: float
    origin: Pose
    negate: bool = False
    occupied_thresh: float = 0.65
    free_thresh: float = 0.196
    mode: Mode = "trinary"


@dataclass(frozen=True, slots=True)
class _Pixels:
    """Decoded image: lightness in [0, 1] (row 0 = top), opacity in [0, 1], raw 8-bit values."""

    lightness: NDArray[np.float32]
    alpha: NDArray[np.float32] | None
    raw: NDArray[np.int32]


# --- YAML --------------------------------------------------------------------------------
_SHOWN = reprlib.Repr()  # Python 3.11's Repr takes no keyword arguments
_SHOWN.maxlevel = 2
_SHOWN.maxstring = _SHOWN.maxother = 40
_SHOWN.maxlist = _SHOWN.maxtuple = _SHOWN.maxdict = _SHOWN.maxset = 4
_SHOWN_CHARS = 80


def _show(value: object) -> str:
    """A bounded one-line repr for error messages (a hostile value may be enormous)."""
    text = " ".join(_SHOWN.repr(value).split())
    return text if len(text) <= _SHOWN_CHARS else text[: _SHOWN_CHARS - 3] + "..."


class _AliasRefused(yaml.YAMLError):
    """A map YAML used an anchor (``&name``) or alias (``*name``)."""

    def __init__(self, kind: str, mark: Any) -> None:
        super().__init__(kind)
        self.kind = kind
        self.problem_mark = mark


class _MapYamlLoader(yaml.SafeLoader):
    """``SafeLoader`` that refuses anchors and aliases: map files never need them, and an
    alias bomb ("billion laughs") expands a few hundred bytes into 10^9 nodes."""

    def compose_node(self, parent: Any, index: Any) -> Any:
        event = self.peek_event()  # type: ignore[no-untyped-call]
        if isinstance(event, yaml.AliasEvent):
            raise _AliasRefused("alias (*name)", event.start_mark)
        if getattr(event, "anchor", None) is not None:
            raise _AliasRefused("anchor (&name)", event.start_mark)
        return super().compose_node(parent, index)


def _number(meta: Mapping[str, Any], key: str, path: str) -> float:
    value = meta[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise MapFormatError(path, key, f"must be a number, got {_show(value)}")
    result = float(value)
    if not math.isfinite(result):
        raise MapFormatError(path, key, f"must be finite, got {_show(value)}")
    return result


def parse_metadata(meta: object, path: str) -> MapMetadata:
    """Validate a parsed map YAML document; ``path`` names the file in errors."""
    if not isinstance(meta, Mapping):
        raise MapFormatError(path, "<document>", "must be a YAML mapping of map_server keys")
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise MapFormatError(path, key, "required key is missing")
    image = meta["image"]
    if not isinstance(image, str) or not image.strip():
        raise MapFormatError(path, "image", f"must be a file name, got {_show(image)}")
    resolution = _number(meta, "resolution", path)
    if resolution <= 0.0:
        raise MapFormatError(path, "resolution", f"must be positive, got {resolution}")
    origin_raw = meta["origin"]
    if not isinstance(origin_raw, list | tuple) or len(origin_raw) != 3:
        raise MapFormatError(path, "origin", f"must be a list [x, y, yaw], got {_show(origin_raw)}")
    origin_values: list[float] = []
    for value in origin_raw:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise MapFormatError(path, "origin", f"entries must be numbers, got {_show(value)}")
        if not math.isfinite(float(value)):
            raise MapFormatError(path, "origin", f"entries must be finite, got {_show(value)}")
        origin_values.append(float(value))
    negate_raw = meta.get("negate", 0)
    if negate_raw in (0, 1) and not isinstance(negate_raw, float):
        negate = bool(negate_raw)
    else:
        raise MapFormatError(path, "negate", f"must be 0 or 1, got {_show(negate_raw)}")
    thresholds: dict[str, float] = {}
    for key, default in (("occupied_thresh", 0.65), ("free_thresh", 0.196)):
        value = _number(meta, key, path) if key in meta else default
        if not 0.0 <= value <= 1.0:
            raise MapFormatError(path, key, f"must lie in [0, 1], got {value}")
        thresholds[key] = value
    if thresholds["free_thresh"] >= thresholds["occupied_thresh"]:
        raise MapFormatError(
            path,
            "free_thresh",
            f"must be below occupied_thresh ({thresholds['free_thresh']} >= "
            f"{thresholds['occupied_thresh']})",
        )
    mode = meta.get("mode", "trinary")
    if mode not in ("trinary", "scale", "raw"):
        raise MapFormatError(path, "mode", f"must be trinary, scale or raw, got {_show(mode)}")
    return MapMetadata(
        image=image,
        resolution_m=resolution,
        origin=Pose(*origin_values),
        negate=negate,
        occupied_thresh=thresholds["occupied_thresh"],
        free_thresh=thresholds["free_thresh"],
        mode=mode,
    )


def _parse_yaml_text(text: str, path: str) -> MapMetadata:
    try:
        document = yaml.load(text, Loader=_MapYamlLoader)  # _MapYamlLoader is a SafeLoader
    except _AliasRefused as error:
        at = f" at line {error.problem_mark.line + 1}" if error.problem_mark is not None else ""
        raise MapFormatError(
            path, "<yaml>", f"YAML {error.kind}{at} is not allowed in a map file"
        ) from None
    except yaml.YAMLError as error:
        where = getattr(error, "problem_mark", None)
        at = f" at line {where.line + 1}" if where is not None else ""
        raise MapFormatError(path, "<yaml>", f"not valid YAML{at}") from None
    except (ValueError, TypeError, OverflowError) as error:
        # PyYAML's constructors raise these for e.g. the impossible date 2001-02-30
        reason = _show(str(error)).strip("'\"")
        raise MapFormatError(path, "<yaml>", f"not valid YAML ({reason})") from None
    except RecursionError:
        raise MapFormatError(path, "<yaml>", "not valid YAML (nested too deeply)") from None
    return parse_metadata(document, path)


# --- image headers -----------------------------------------------------------------------
_PNM_TOKEN = re.compile(rb"(?:\s|#[^\n\r]*)*([^\s#]+)")


def _pnm_header(data: bytes, path: str) -> tuple[bytes, int, int, int, int]:
    """Parse a PNM header: ``(magic, width, height, maxval, offset of the pixel data)``."""
    magic = data[:2]
    position = 2
    values: list[int] = []
    while len(values) < 3:
        match = _PNM_TOKEN.match(data, position)
        if match is None:
            raise MapFormatError(path, "header", f"{magic.decode()} header is truncated")
        token = match.group(1)
        if not token.isdigit():
            raise MapFormatError(path, "header", f"{magic.decode()} header has {token[:20]!r}")
        values.append(int(token))
        position = match.end()
    width, height, maxval = values
    at_end = position >= len(data)
    if (at_end and magic in (b"P5", b"P6")) or not (
        at_end or data[position : position + 1].isspace()
    ):
        raise MapFormatError(path, "header", f"{magic.decode()} header is truncated")
    if width <= 0 or height <= 0:
        raise MapFormatError(path, "header", f"image size {width} x {height} is empty")
    if not 0 < maxval < 65536:
        raise MapFormatError(path, "header", f"maxval {maxval} outside 1..65535")
    return magic, width, height, maxval, position + 1


def image_dimensions(data: bytes, path: str) -> tuple[int, int] | None:
    """``(rows, cols)`` from a PGM/PPM header or PNG IHDR without decoding; None if unknown."""
    if data[:2] in _PNM_MAGICS:
        _, width, height, _, _ = _pnm_header(data, path)
        return height, width
    if data[:8] == _PNG_SIGNATURE:
        if len(data) < 33 or data[12:16] != b"IHDR":
            raise MapFormatError(path, "header", "PNG has no IHDR chunk (truncated or corrupt)")
        width, height = struct.unpack(">II", data[16:24])
        if width == 0 or height == 0:
            raise MapFormatError(path, "header", f"image size {width} x {height} is empty")
        return int(height), int(width)
    return None


# --- decoding ----------------------------------------------------------------------------
def _decode_pnm(data: bytes, path: str) -> _Pixels:
    magic, width, height, maxval, offset = _pnm_header(data, path)
    channels = 3 if magic in (b"P3", b"P6") else 1
    count = width * height * channels
    values: NDArray[Any]
    if magic in (b"P5", b"P6"):
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype(np.uint8)
        needed = count * dtype.itemsize
        if len(data) - offset < needed:
            raise MapFormatError(
                path,
                "pixels",
                f"{magic.decode()} data is truncated ({len(data) - offset} of {needed} bytes)",
            )
        values = np.frombuffer(data, dtype=dtype, count=count, offset=offset)
    else:
        tokens = data[offset:].split()
        if len(tokens) < count:
            raise MapFormatError(
                path, "pixels", f"{magic.decode()} data is truncated ({len(tokens)} of {count})"
            )
        try:
            values = np.array(tokens[:count], dtype=np.int64)
        except ValueError:
            raise MapFormatError(path, "pixels", f"{magic.decode()} data is not integers") from None
    if int(values.max(initial=0)) > maxval:
        raise MapFormatError(path, "pixels", f"pixel value above maxval {maxval}")
    values = values.reshape(height, width, channels)
    grey = values.mean(axis=2) if channels == 3 else values[:, :, 0]
    lightness = (grey / float(maxval)).astype(np.float32)
    raw = np.rint(lightness * 255.0).astype(np.int32) if maxval != 255 else grey.astype(np.int32)
    return _Pixels(lightness, None, raw)


def _decode_cv2(data: bytes, path: str) -> _Pixels:
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise MapFormatError(path, "pixels", "image is corrupt or in an unsupported format")
    if image.dtype == np.uint8:
        full = 255.0
    elif image.dtype == np.uint16:
        full = 65535.0
    else:
        raise MapFormatError(path, "pixels", f"unsupported pixel type {image.dtype}")
    alpha: NDArray[np.float32] | None = None
    if image.ndim == 2:
        grey = image.astype(np.float32)
    elif image.shape[2] == 1:
        grey = image[:, :, 0].astype(np.float32)
    elif image.shape[2] == 2:  # grey + alpha
        grey = image[:, :, 0].astype(np.float32)
        alpha = (image[:, :, 1].astype(np.float32) / full).astype(np.float32)
    elif image.shape[2] == 3:
        grey = image.astype(np.float32).mean(axis=2)
    elif image.shape[2] == 4:
        grey = image[:, :, :3].astype(np.float32).mean(axis=2)
        alpha = (image[:, :, 3].astype(np.float32) / full).astype(np.float32)
    else:
        raise MapFormatError(path, "pixels", f"unsupported channel count {image.shape[2]}")
    lightness = (grey / full).astype(np.float32)
    raw = np.rint(lightness * 255.0).astype(np.int32)
    return _Pixels(lightness, alpha, raw)


_OTHER_FORMATS = (
    (b"BM", "BMP"),
    (b"GIF8", "GIF"),
    (b"\xff\xd8\xff", "JPEG"),
    (b"II*\x00", "TIFF"),
    (b"MM\x00*", "TIFF"),
    (b"RIFF", "RIFF/WebP"),
    (b"\x00\x00\x00\x0cjP  ", "JPEG 2000"),
    (b"\xff\x4f\xff\x51", "JPEG 2000"),
    (b"#?RADIANCE", "Radiance HDR"),
    (b"\x76\x2f\x31\x01", "OpenEXR"),
    (b"P1", "PBM"),
    (b"P4", "PBM"),
    (b"P7", "PAM"),
)


def _format_name(data: bytes) -> str:
    """What an unsupported image looks like, for the error message."""
    for magic, name in _OTHER_FORMATS:
        if data.startswith(magic):
            return name
    return f"unknown, starts with {_show(data[:8])}"


def max_image_bytes(max_cells: int = DEFAULT_MAX_CELLS) -> int:
    """The largest image file accepted for ``max_cells``: 8 bytes per cell + 1 MiB slack."""
    return max_cells * _IMAGE_BYTES_PER_CELL + _IMAGE_SLACK_BYTES


def decode_image(data: bytes, path: str, *, max_cells: int = DEFAULT_MAX_CELLS) -> _Pixels:
    """Check format and header dimensions against ``max_cells``, then decode the pixels.

    Only PGM/PPM (P2, P3, P5, P6) and PNG are accepted, recognised by their magic bytes, so
    every image's size is known from a header parsed here before a decoder allocates.
    """
    if not data:
        raise MapFormatError(path, "pixels", "image file is empty")
    if data[:2] not in _PNM_MAGICS and data[:8] != _PNG_SIGNATURE:
        raise MapFormatError(
            path,
            "image",
            f"unsupported image format ({_format_name(data)}); use PGM (P2/P5), PPM or PNG",
        )
    if len(data) > max_image_bytes(max_cells):
        raise MapTooLarge(
            path,
            "image",
            f"image of {len(data)} bytes exceeds {max_image_bytes(max_cells)} "
            f"(max_cells {max_cells})",
        )
    dims = image_dimensions(data, path)
    if dims is not None and dims[0] * dims[1] > max_cells:
        raise MapTooLarge(
            path,
            "pixels",
            f"{dims[1]} x {dims[0]} = {dims[0] * dims[1]} cells exceeds the limit {max_cells}",
        )
    pixels = _decode_pnm(data, path) if data[:2] in _PNM_MAGICS else _decode_cv2(data, path)
    rows, cols = pixels.lightness.shape
    if rows * cols > max_cells:  # defence in depth: the headers were checked above
        raise MapTooLarge(
            path, "pixels", f"{cols} x {rows} = {rows * cols} cells exceeds the limit {max_cells}"
        )
    return pixels


def interpret_pixels(pixels: _Pixels, meta: MapMetadata) -> NDArray[np.int8]:
    """Apply the map_server value interpretation (see the module docstring)."""
    occupancy = np.full(pixels.lightness.shape, UNKNOWN, dtype=np.int8)
    if meta.mode == "raw":
        raw = pixels.raw
        q = raw.astype(np.float32) / 100.0
        valid = raw <= 100
        occupancy[valid & (q < meta.free_thresh)] = FREE
        occupancy[valid & (q > meta.occupied_thresh)] = OCCUPIED
    else:
        p = pixels.lightness if meta.negate else 1.0 - pixels.lightness
        occupancy[p < meta.free_thresh] = FREE
        occupancy[p > meta.occupied_thresh] = OCCUPIED
    if pixels.alpha is not None:
        transparent = pixels.alpha < 1.0 if meta.mode == "scale" else pixels.alpha <= 0.0
        occupancy[transparent] = UNKNOWN
    return occupancy


def _grid_from(
    meta: MapMetadata, data: bytes, image_label: str, source: str, max_cells: int
) -> OccupancyGrid:
    pixels = decode_image(data, image_label, max_cells=max_cells)
    occupancy = interpret_pixels(pixels, meta)
    if not (occupancy == FREE).any():
        raise NoReachableFreeSpace(
            f"{image_label}: pixels: no free cell (free_thresh {meta.free_thresh}, "
            f"negate {int(meta.negate)}, mode {meta.mode})"
        )
    return OccupancyGrid(
        occupancy=occupancy,
        resolution_m=meta.resolution_m,
        origin=meta.origin,
        source=source,
        sha256=hashlib.sha256(data).hexdigest(),
    )


# --- public API --------------------------------------------------------------------------
def load_map(yaml_path: str | Path, *, max_cells: int = DEFAULT_MAX_CELLS) -> OccupancyGrid:
    """Load a map_server YAML and its image into an ``OccupancyGrid``.

    ``grid.source`` is the YAML path, ``grid.sha256`` the digest of the image file.
    Raises ``MapFormatError`` / ``MapTooLarge`` / ``NoReachableFreeSpace``.
    """
    path = Path(yaml_path)
    label = str(path)
    try:
        raw = _read_regular_file(path, MAX_YAML_BYTES)
    except FileNotFoundError:
        raise MapFormatError(label, "<file>", "map YAML not found") from None
    except IsADirectoryError:
        raise MapFormatError(label, "<file>", "is a directory, not a map YAML") from None
    except _NotRegular as error:
        raise MapFormatError(label, "<file>", f"map YAML {error}") from None
    except OSError as error:
        raise MapFormatError(label, "<file>", f"cannot read map YAML ({error.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise MapFormatError(label, "<file>", "map YAML is not UTF-8 text") from None
    meta = _parse_yaml_text(text, label)
    image_path = Path(meta.image).expanduser()
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    try:
        data = _read_regular_file(image_path, max_image_bytes(max_cells))
    except FileNotFoundError:
        raise MapFormatError(label, "image", f"image file {image_path} not found") from None
    except IsADirectoryError:
        raise MapFormatError(label, "image", f"image {image_path} is a directory") from None
    except _NotRegular as error:
        raise MapFormatError(label, "image", f"image {image_path} {error}") from None
    except OSError as error:
        raise MapFormatError(
            label, "image", f"cannot read image file {image_path} ({error.strerror})"
        ) from None
    return _grid_from(meta, data, str(image_path), label, max_cells)


class _NotRegular(Exception):
    """The path is a device, FIFO or socket, or larger than allowed; the text says which."""


def _read_regular_file(path: Path, max_bytes: int) -> bytes:
    """Read a regular file of at most ``max_bytes``; never blocks on a FIFO or reads a device.

    The type is checked on the opened descriptor (``O_NONBLOCK`` so opening a FIFO does not
    wait for a writer) and the read stops after ``max_bytes + 1``, so a file swapped or grown
    after the check still cannot make the read unbounded.
    """
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    with os.fdopen(fd, "rb") as handle:
        info = os.fstat(handle.fileno())
        if stat.S_ISDIR(info.st_mode):
            raise IsADirectoryError(21, "Is a directory", str(path))
        if not stat.S_ISREG(info.st_mode):
            raise _NotRegular("is not a regular file (a device, FIFO or socket)")
        if info.st_size > max_bytes:
            raise _NotRegular(f"is {info.st_size} bytes, more than the limit {max_bytes}")
        data = handle.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise _NotRegular(f"is more than the limit of {max_bytes} bytes")
    return data


def load_map_bytes(
    yaml_text: str | bytes,
    image_bytes: bytes,
    label: str = "<uploaded map>",
    *,
    max_cells: int = DEFAULT_MAX_CELLS,
) -> OccupancyGrid:
    """Load a map from memory (e.g. received over the bus); same rules as ``load_map``.

    The YAML's ``image`` key is validated but only used in messages; the image format is
    detected from its bytes. ``label`` names the map in errors and becomes ``grid.source``.
    """
    if isinstance(yaml_text, bytes):
        try:
            yaml_text = yaml_text.decode("utf-8")
        except UnicodeDecodeError:
            raise MapFormatError(label, "<yaml>", "map YAML is not UTF-8 text") from None
    meta = _parse_yaml_text(yaml_text, label)
    return _grid_from(meta, bytes(image_bytes), f"{label} ({meta.image})", label, max_cells)


def encode_pgm(grid: OccupancyGrid) -> bytes:
    """The grid as a map_saver trinary P5 PGM (254 free, 205 unknown, 0 occupied)."""
    pixels = np.full(grid.shape, _PGM_UNKNOWN, dtype=np.uint8)
    pixels[grid.occupancy == FREE] = _PGM_FREE
    pixels[grid.occupancy == OCCUPIED] = _PGM_OCCUPIED
    header = (
        f"P5\n# CREATOR: fare-patrol {grid.resolution_m:.3f} m/pix\n{grid.cols} {grid.rows}\n255\n"
    )
    return header.encode("ascii") + pixels.tobytes()


def metadata_yaml(grid: OccupancyGrid, image_name: str) -> str:
    """The map_server YAML text describing ``grid`` stored in ``image_name``."""
    origin = ", ".join(repr(float(v)) for v in grid.origin)
    return (
        f"image: {image_name}\n"
        f"resolution: {grid.resolution_m!r}\n"
        f"origin: [{origin}]\n"
        "negate: 0\n"
        "occupied_thresh: 0.65\n"
        "free_thresh: 0.196\n"
        "mode: trinary\n"
    )


def save_map(grid: OccupancyGrid, yaml_path: str | Path, image_name: str | None = None) -> Path:
    """Write ``grid`` as map_server YAML + trinary PGM beside it; returns the YAML path.

    ``load_map`` of the result gives back the same cells, resolution and origin.
    """
    path = Path(yaml_path)
    name = image_name if image_name is not None else path.with_suffix(".pgm").name
    image_path = path.parent / name
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        image_path.write_bytes(encode_pgm(grid))
        path.write_text(metadata_yaml(grid, name), encoding="utf-8")
    except OSError as error:
        raise MapFormatError(str(path), "<file>", f"cannot write map ({error.strerror})") from None
    return path
