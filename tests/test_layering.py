"""The layering check itself is tested: it passes on the tree and catches a violation."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _load_checker():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("check_layers", ROOT / ".ci" / "check_layers.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_tree_respects_layering() -> None:
    assert _load_checker().violations() == []


def test_checker_catches_planner_importing_zenoh(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    checker = _load_checker()
    for package in ("planner", "sim", "daemon"):
        (tmp_path / package).mkdir()
    (tmp_path / "planner" / "bad.py").write_text("import zenoh\nfrom fare_patrol.daemon import service\n")
    (tmp_path / "sim" / "bad.py").write_text("from fare_patrol.daemon.bus import ZenohBus\n")
    (tmp_path / "daemon" / "bad.py").write_text("import fare_patrol.sim.world\n")
    monkeypatch.setattr(checker, "ROOT", tmp_path)
    problems = checker.violations()
    assert any("planner must not import zenoh" in p for p in problems)
    assert any("planner must not import daemon" in p for p in problems)
    assert any("sim may import only daemon.protocol" in p for p in problems)
    assert any("only" in p and "may import sim" in p for p in problems)
