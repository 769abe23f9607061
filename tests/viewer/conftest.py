"""Fixtures of the real-viewer tests: the Lichtblick build extracted once per session."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.helpers.viewer import extract_viewer, require_viewer


@pytest.fixture(scope="session")
def viewer_web(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The viewer's web root (skips with a reason when Chromium/playwright/../shared lack)."""
    require_viewer()
    return extract_viewer(tmp_path_factory.mktemp("lichtblick"))
