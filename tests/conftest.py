"""Shared fixtures: paths to the real maps in ../shared/maps (skipped with a reason when absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SHARED_MAPS = ROOT.parent / "shared" / "maps"
BUNDLED_MAP = ROOT / "configs" / "maps" / "recycling_yard.yaml"


def shared_map(name: str) -> Path:
    """``../shared/maps/<name>/map.yaml``, or skip the test with a reason."""
    path = SHARED_MAPS / name / "map.yaml"
    if not path.exists():
        pytest.skip(f"real map {path} not present (../shared/maps is outside the repo)")
    return path


@pytest.fixture
def house_map() -> Path:
    return shared_map("house")


@pytest.fixture
def bundled_map() -> Path:
    if not BUNDLED_MAP.exists():
        pytest.skip(f"bundled map {BUNDLED_MAP} not generated yet")
    return BUNDLED_MAP
