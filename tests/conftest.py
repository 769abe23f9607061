"""Shared fixtures: the real maps in ../shared/maps and the bundled map (skipped with a reason
when absent). Helpers that tests import live in ``tests/helpers/``."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.helpers.maps import BUNDLED_MAP, shared_map


@pytest.fixture
def house_map() -> Path:
    return shared_map("house")


@pytest.fixture
def bundled_map() -> Path:
    if not BUNDLED_MAP.exists():
        pytest.skip(f"bundled map {BUNDLED_MAP} not generated yet")
    return BUNDLED_MAP
