"""The layering check itself is tested: it passes on the tree and catches each kind of violation."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _load_checker() -> ModuleType:
    spec = importlib.util.spec_from_file_location("check_layers", ROOT / ".ci" / "check_layers.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _tree(tmp_path: Path, files: dict[str, str]) -> None:
    for package in ("planner", "sim", "daemon"):
        (tmp_path / package).mkdir(exist_ok=True)
    for name, text in files.items():
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def test_tree_respects_layering() -> None:
    assert _load_checker().violations() == []


def test_checker_catches_forbidden_imports(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    checker = _load_checker()
    _tree(
        tmp_path,
        {
            "planner/bad.py": "import zenoh\nfrom fare_patrol.daemon import service\n",
            "sim/bad.py": "from fare_patrol.daemon.bus.zenoh import ZenohBus\n",
            "sim/good.py": "from fare_patrol.daemon.protocol.fare import Goal\n",
            "daemon/bad.py": "def later():\n    import fare_patrol.sim.world\n",
            "daemon/commands/ok.py": "from fare_patrol.sim import world\n",
            "daemon/bare.py": "from planner.grid import OccupancyGrid\n",
        },
    )
    monkeypatch.setattr(checker, "ROOT", tmp_path)
    problems = checker.violations()
    assert any("planner must not import zenoh" in p for p in problems)
    assert any("planner must not import daemon" in p for p in problems)
    assert any("sim/bad.py" in p and "may import only daemon.protocol" in p for p in problems)
    assert not any("sim/good.py" in p for p in problems)
    assert any("daemon/bad.py" in p and "may import sim" in p for p in problems)
    assert not any("daemon/commands/ok.py" in p for p in problems)
    assert any("import fare_patrol.planner.grid, not planner.grid" in p for p in problems)


def test_checker_catches_module_and_package_cycles(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    checker = _load_checker()
    _tree(
        tmp_path,
        {
            "daemon/a.py": "from fare_patrol.daemon import b\n",
            "daemon/b.py": "def f():\n    from fare_patrol.daemon.a import x\n",
            "daemon/report/one.py": "from fare_patrol.daemon.recording.two import y\n",
            "daemon/recording/two.py": "from fare_patrol.daemon.report.three import z\n",
            "daemon/report/three.py": "z = 1\n",
            "daemon/typed.py": (
                "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                "    from fare_patrol.daemon.c import q\n"
            ),
            "daemon/c.py": "from fare_patrol.daemon.typed import TYPE_CHECKING\n",
        },
    )
    monkeypatch.setattr(checker, "ROOT", tmp_path)
    problems = checker.violations()
    assert "import cycle between modules: daemon.a <-> daemon.b" in problems
    assert "import cycle between packages: daemon.recording <-> daemon.report" in problems
    assert not any("daemon.c" in p or "daemon.typed" in p for p in problems)


def test_checker_catches_a_test_importing_another_test(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    checker = _load_checker()
    _tree(
        tmp_path,
        {
            "tests/a/test_one.py": "from tests.a.test_two import helper\n",
            "tests/a/test_two.py": "from tests.helpers.maps import ROOT\n",
        },
    )
    monkeypatch.setattr(checker, "ROOT", tmp_path)
    problems = checker.violations()
    assert any("tests/a/test_one.py" in p and "tests.a.test_two" in p for p in problems)
    assert not any("test_two.py" in p for p in problems)


def test_the_architecture_picture_and_page_name_every_package(tmp_path: Path) -> None:
    spec = importlib.util.spec_from_file_location("import_graph", ROOT / ".ci" / "import_graph.py")
    assert spec and spec.loader
    graph = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(graph)
    edges, _modules = graph.package_edges()
    assert graph.main(["import_graph", str(tmp_path / "g.png")]) == 0
    page = (ROOT / "docs" / "architecture.md").read_text()
    for package in edges:
        folder = package.replace(".", "/").removeprefix("daemon/") + "/"
        assert package in ("daemon", "planner", "sim") or folder in page, package
    # the committed picture is the code's graph now (``make docs`` redraws it)
    drawn = graph.render(*graph.package_edges())
    committed = graph.cv2.imread(str(ROOT / "docs" / "architecture-imports.png"))
    assert committed is not None and committed.shape == drawn.shape
    assert (committed == drawn).all(), "docs/architecture-imports.png is stale: run make docs"
