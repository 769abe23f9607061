"""The planner on maps it was never tuned on (benchmarks/bench_generality.py), judged independently.

Each case derives a map at run time into ``tmp_path`` (image formats, anti-aliasing, SLAM-like
noise, other generated sites, drawn layouts), runs ``fare-patrol plan`` with the default options
as a subprocess and checks it with ``benchmarks/judge.py``: >= 95 % coverage (or a stated
unattainable target), every waypoint reachable, every leg an existing path, the smoothed path
on reachable cells, a reasonable wall time. A handful of small synthetic variants run in the
fast suite (~20 s); the rest, including every variant of ../shared/maps, are marked slow.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from tests.helpers.maps import ROOT


def _load_bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "bench_generality", ROOT / "benchmarks" / "bench_generality.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_generality"] = module
    spec.loader.exec_module(module)
    return module


bench = _load_bench()
VARIANTS = bench.variants()
FAST = [v for v in VARIANTS if v.fast]
SLOW = [v for v in VARIANTS if not v.fast and v.family != "reference"]


def _check(variant: Any, tmp_path: Path, reference: dict[str, Any] | None = None) -> None:
    if variant.needs_shared and not bench.MAPS.exists():
        pytest.skip(f"real maps {bench.MAPS} not present (../shared/maps is outside the repo)")
    row = bench.run_variant(variant, tmp_path, reference=reference)
    assert row.ok, f"{variant.name}: {row.verdict()}"


@pytest.mark.parametrize("variant", FAST, ids=[v.name for v in FAST])
def test_fast_variant_plans_fully(variant: Any, tmp_path: Path) -> None:
    _check(variant, tmp_path)


def test_format_transforms_keep_every_cell(tmp_path: Path) -> None:
    from fare_patrol.planner.map_io import load_map

    grid = bench.office(rooms=2)
    grey = bench.trinary(grid.occupancy)
    images = {
        "rgb": (bench.tinted_bgr(grey), "png", 0),
        "rgba": (bench.bgra(grey, transparent_unknown=False), "png", 0),
        "rgba_transparent": (bench.bgra(grey, transparent_unknown=True), "png", 0),
        "pgm16": (grey.astype(np.uint16) * 257, "pgm", 0),
        "negate": ((255 - grey).astype(np.uint8), "pgm", 1),
    }
    for name, (image, ext, negate) in images.items():
        path = bench.write_map(
            tmp_path / name, image, 0.05, (1.0, -2.0, 0.0), ext=ext, negate=negate
        )
        loaded = load_map(path)
        assert np.array_equal(loaded.occupancy, grid.occupancy), name


_REFERENCES: dict[str, Any] = {}  # real map name -> the row of its original (module cache)


@pytest.mark.slow
@pytest.mark.extended  # ~8 min: the full set runs in benchmarks/bench_generality.py
@pytest.mark.parametrize("variant", SLOW, ids=[v.name for v in SLOW])
def test_slow_variant_plans_fully(variant: Any, tmp_path: Path) -> None:
    name = variant.same_cells_as
    if name is not None and bench.MAPS.exists() and name not in _REFERENCES:
        original = next(v for v in VARIANTS if v.name == f"{name}/original")
        row = bench.run_variant(original, tmp_path / "reference")
        assert row.ok, row.verdict()
        _REFERENCES[name] = row
    _check(variant, tmp_path, reference=_REFERENCES)
