"""The zones YAML and its mask image: reading and validation (``docs/zones.md``).

Format::

    mask: yard_zones_mask.yaml          # optional: map_server YAML + image aligned with the map
    zones:
      - name: battery_bays               # unique among zones and keepout areas
        polygon: [[3.2, 1.1], [11.0, 1.1], [11.0, 6.0], [3.2, 6.0]]   # map frame [m]
        revisit_deadline_s: 300          # optional (absent or null: no deadline), > 0
        weight: 1.0                      # optional, > 0 (default 1)
        coverage_target: 0.95            # optional: add camera poses until this share is seen
      - name: office
        mask_value: 100                  # instead of polygon: the mask's pixels of this value
    keepout:
      - name: forklift_lane
        polygon: [[29.4, 12.6], [39.0, 12.6], [39.0, 13.8], [29.4, 13.8]]

The mask follows Nav2's costmap filter masks: a map_server YAML (``image``, ``resolution``,
``origin``; the other keys are accepted and ignored) whose image has the map's size,
resolution and origin; ``mask_value`` selects the pixels of that 8-bit grey value (colour
images averaged to grey, 16-bit scaled to 8 bit, as map_server reads lightness; thresholds
and ``mode`` do not apply). Relative paths are relative to the zones file.

Every problem is one ``ZoneFormatError`` naming the file, the entry and what is wrong:
unknown keys, a missing or duplicate name, both or neither of ``polygon`` and
``mask_value``, a polygon of fewer than 3 vertices, without area or self-intersecting, a
non-positive deadline or weight, a mask of another size, resolution or origin than the map,
a vertex outside the map, an entry that covers no free cell. Files are bounded (1 MiB, 256
entries, 1000 vertices a polygon) and YAML anchors/aliases are refused, as for map files.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from fare_patrol.planner.errors import MapFormatError, ZoneFormatError
from fare_patrol.planner.grid import OccupancyGrid
from fare_patrol.planner.zones import ZoneKind, ZoneMap, ZonesFile, ZoneSpec, rasterize_zones

__all__ = [
    "MAX_ENTRIES",
    "MAX_VERTICES",
    "MAX_ZONES_BYTES",
    "load_zones",
    "parse_zones",
    "read_mask_values",
    "read_zones",
]

MAX_ZONES_BYTES = 1 << 20
MAX_ENTRIES = 256
MAX_VERTICES = 1000
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\- ]{0,63}$")
_TOP_KEYS = ("mask", "zones", "keepout")
_KEYS: dict[ZoneKind, tuple[str, ...]] = {
    "zone": ("name", "polygon", "mask_value", "revisit_deadline_s", "weight", "coverage_target"),
    "keepout": ("name", "polygon", "mask_value"),
}
_SECTION: dict[ZoneKind, str] = {"zone": "zones", "keepout": "keepout"}


def _show(value: object) -> str:
    from fare_patrol.planner.map_io import _show as show_bounded

    return show_bounded(value)


def _number(value: object, source: str, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ZoneFormatError(source, field, f"must be a number, got {_show(value)}")
    result = float(value)
    if not math.isfinite(result):
        raise ZoneFormatError(source, field, f"must be finite, got {_show(value)}")
    return result


def _polygon(raw: object, source: str, field: str) -> tuple[tuple[float, float], ...]:
    from fare_patrol.planner.polygons import polygon_area_m2, self_intersection

    if not isinstance(raw, list):
        raise ZoneFormatError(source, field, f"must be a list of [x, y] vertices, got {_show(raw)}")
    if len(raw) > MAX_VERTICES + 1:
        raise ZoneFormatError(source, field, f"has {len(raw)} vertices, at most {MAX_VERTICES}")
    vertices: list[tuple[float, float]] = []
    for k, vertex in enumerate(raw):
        if not isinstance(vertex, list | tuple) or len(vertex) != 2:
            raise ZoneFormatError(source, f"{field}[{k}]", f"must be [x, y], got {_show(vertex)}")
        vertices.append(
            (
                _number(vertex[0], source, f"{field}[{k}]"),
                _number(vertex[1], source, f"{field}[{k}]"),
            )
        )
    if len(vertices) >= 2 and vertices[0] == vertices[-1]:
        vertices.pop()  # a closed ring: the closing vertex repeats the first
    if len(vertices) < 3:
        raise ZoneFormatError(source, field, f"needs at least 3 vertices, got {len(vertices)}")
    crossing = self_intersection(vertices)
    if crossing is not None:
        i, j = crossing
        n = len(vertices)
        what = (
            f"vertex {i} repeats the next one"
            if i == j
            else f"edge {i}-{(i + 1) % n} and edge {j}-{(j + 1) % n} cross or touch"
        )
        raise ZoneFormatError(source, field, f"self-intersecting polygon: {what}")
    if polygon_area_m2(vertices) <= 0.0:
        raise ZoneFormatError(source, field, "polygon has no area")
    return tuple(vertices)


def _entry(raw: object, kind: ZoneKind, index: int, source: str) -> ZoneSpec:
    where = f"{_SECTION[kind]}[{index}]"
    if not isinstance(raw, dict):
        raise ZoneFormatError(source, where, f"must be a mapping, got {_show(raw)}")
    allowed = _KEYS[kind]
    for key in raw:
        if key not in allowed:
            raise ZoneFormatError(
                source, where, f"unknown key {_show(key)} (allowed: {', '.join(allowed)})"
            )
    name = raw.get("name")
    if not isinstance(name, str) or not _NAME.match(name):
        raise ZoneFormatError(
            source,
            f"{where}.name",
            f"must be 1-64 letters, digits, spaces or _.- starting with a letter or digit, "
            f"got {_show(name)}",
        )
    has_polygon, has_value = "polygon" in raw, "mask_value" in raw
    if has_polygon == has_value:
        raise ZoneFormatError(
            source, where, f"{name!r} needs exactly one of polygon and mask_value"
        )
    polygon: tuple[tuple[float, float], ...] = ()
    mask_value: int | None = None
    if has_polygon:
        polygon = _polygon(raw["polygon"], source, f"{where}.polygon")
    else:
        value = raw["mask_value"]
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 255:
            raise ZoneFormatError(
                source, f"{where}.mask_value", f"must be an integer 0-255, got {_show(value)}"
            )
        mask_value = value
    deadline: float | None = None
    if raw.get("revisit_deadline_s") is not None:
        deadline = _number(raw["revisit_deadline_s"], source, f"{where}.revisit_deadline_s")
        if deadline <= 0.0:
            raise ZoneFormatError(
                source, f"{where}.revisit_deadline_s", f"must be positive, got {deadline:g}"
            )
    weight = 1.0
    if "weight" in raw:
        weight = _number(raw["weight"], source, f"{where}.weight")
        if weight <= 0.0:
            raise ZoneFormatError(source, f"{where}.weight", f"must be positive, got {weight:g}")
    coverage: float | None = None
    if raw.get("coverage_target") is not None:
        coverage = _number(raw["coverage_target"], source, f"{where}.coverage_target")
        if not 0.0 < coverage <= 1.0:
            raise ZoneFormatError(
                source, f"{where}.coverage_target", f"must be in (0, 1], got {coverage:g}"
            )
    return ZoneSpec(name, kind, polygon, mask_value, deadline, weight, where, coverage)


def parse_zones(document: object, source: str, *, base_dir: Path | None = None) -> ZonesFile:
    """Validate a parsed zones YAML document; ``source`` names the file in errors.

    ``base_dir`` resolves a relative ``mask`` path (default: the current directory).
    """
    if not isinstance(document, dict):
        raise ZoneFormatError(source, "<document>", "must be a mapping with zones and/or keepout")
    for key in document:
        if key not in _TOP_KEYS:
            raise ZoneFormatError(
                source, "<document>", f"unknown key {_show(key)} (allowed: {', '.join(_TOP_KEYS)})"
            )
    specs: dict[ZoneKind, list[ZoneSpec]] = {"zone": [], "keepout": []}
    seen: dict[str, str] = {}
    for kind in ("zone", "keepout"):
        section = _SECTION[kind]
        entries = document.get(section, [])
        if entries is None:
            entries = []
        if not isinstance(entries, list):
            raise ZoneFormatError(source, section, f"must be a list, got {_show(entries)}")
        if len(entries) > MAX_ENTRIES:
            raise ZoneFormatError(source, section, f"{len(entries)} entries, at most {MAX_ENTRIES}")
        for index, raw in enumerate(entries):
            spec = _entry(raw, kind, index, source)
            if spec.name in seen:
                raise ZoneFormatError(
                    source,
                    f"{spec.where}.name",
                    f"duplicate name {spec.name!r} (also {seen[spec.name]})",
                )
            seen[spec.name] = spec.where
            specs[kind].append(spec)
    if not seen:
        raise ZoneFormatError(source, "<document>", "no zones and no keepout areas")
    mask_source = ""
    if document.get("mask") is not None:
        mask = document["mask"]
        if not isinstance(mask, str) or not mask.strip():
            raise ZoneFormatError(source, "mask", f"must be a file name, got {_show(mask)}")
        mask_path = Path(mask).expanduser()
        if not mask_path.is_absolute() and base_dir is not None:
            mask_path = base_dir / mask_path
        mask_source = str(mask_path)
    elif any(s.mask_value is not None for s in (*specs["zone"], *specs["keepout"])):
        first = next(s for s in (*specs["zone"], *specs["keepout"]) if s.mask_value is not None)
        raise ZoneFormatError(
            source, f"{first.where}.mask_value", "given, but the file names no mask"
        )
    return ZonesFile(source, tuple(specs["zone"]), tuple(specs["keepout"]), mask_source)


def _load_yaml(path: Path, what: str, source: str, field: str) -> Any:
    from fare_patrol.planner.map_io import (
        _AliasRefused,
        _MapYamlLoader,
        _NotRegular,
        _read_regular_file,
    )

    try:
        text = _read_regular_file(path, MAX_ZONES_BYTES).decode("utf-8")
    except FileNotFoundError:
        raise ZoneFormatError(source, field, f"{what} {path} not found") from None
    except IsADirectoryError:
        raise ZoneFormatError(source, field, f"{what} {path} is a directory") from None
    except _NotRegular as error:
        raise ZoneFormatError(source, field, f"{what} {path} {error}") from None
    except UnicodeDecodeError:
        raise ZoneFormatError(source, field, f"{what} {path} is not UTF-8 text") from None
    except OSError as error:
        raise ZoneFormatError(
            source, field, f"cannot read {what} {path} ({error.strerror})"
        ) from None
    try:
        return yaml.load(text, Loader=_MapYamlLoader)  # a SafeLoader refusing aliases
    except _AliasRefused as error:
        raise ZoneFormatError(source, field, f"YAML {error.kind} is not allowed") from None
    except (yaml.YAMLError, ValueError, TypeError, OverflowError, RecursionError) as error:
        where = getattr(error, "problem_mark", None)
        at = f" at line {where.line + 1}" if where is not None else ""
        raise ZoneFormatError(source, field, f"{what} is not valid YAML{at}") from None


def read_zones(path: str | Path) -> ZonesFile:
    """Read and validate a zones YAML (the mask is only named here; see :func:`load_zones`)."""
    source = Path(path)
    document = _load_yaml(source, "zones file", str(source), "<file>")
    return parse_zones(document, str(source), base_dir=source.parent)


def read_mask_values(zones_file: ZonesFile, grid: OccupancyGrid) -> NDArray[np.int32]:
    """The mask image's 8-bit values, checked to have the map's size, resolution and origin."""
    from fare_patrol.planner.map_io import (
        _NotRegular,
        _read_regular_file,
        decode_image,
        max_image_bytes,
        parse_metadata,
    )

    source, mask = zones_file.source, Path(zones_file.mask_source)
    document = _load_yaml(mask, "mask YAML", source, "mask")
    try:
        meta = parse_metadata(document, str(mask))
    except MapFormatError as error:
        raise ZoneFormatError(source, "mask", str(error)) from None
    image = Path(meta.image).expanduser()
    if not image.is_absolute():
        image = mask.parent / image
    try:
        data = _read_regular_file(image, max_image_bytes())
        pixels = decode_image(data, str(image))
    except (OSError, _NotRegular) as error:
        raise ZoneFormatError(source, "mask", f"cannot read mask image {image} ({error})") from None
    except MapFormatError as error:
        raise ZoneFormatError(source, "mask", f"mask image: {error}") from None
    where = f"mask {mask}"
    if not math.isclose(meta.resolution_m, grid.resolution_m, rel_tol=1e-9, abs_tol=0.0):
        raise ZoneFormatError(
            source,
            "mask",
            f"{where}: resolution {meta.resolution_m:g} m differs from the map's "
            f"{grid.resolution_m:g} m",
        )
    if any(abs(a - b) > 1e-6 for a, b in zip(meta.origin, grid.origin, strict=True)):
        raise ZoneFormatError(
            source,
            "mask",
            f"{where}: origin {list(meta.origin)} differs from the map's {list(grid.origin)}",
        )
    rows, cols = pixels.raw.shape
    if (rows, cols) != grid.shape:
        raise ZoneFormatError(
            source,
            "mask",
            f"{where}: image is {cols} x {rows} pixels, the map {grid.cols} x {grid.rows} cells",
        )
    return np.asarray(pixels.raw, dtype=np.int32)


def load_zones(path: str | Path, grid: OccupancyGrid) -> ZoneMap:
    """Read a zones YAML (and its mask) and rasterise it onto ``grid``; ``ZoneFormatError``."""
    zones_file = read_zones(path)
    values = read_mask_values(zones_file, grid) if zones_file.mask_source else None
    return rasterize_zones(zones_file, grid, values)
