"""The robot install, as a new user does it: build the sdist and the wheel, check them, install
the wheel into a fresh venv outside the checkout and run the main jobs from a temporary folder.

``make test-install`` runs this (``.ci/run`` calls it after ``make test``); it needs the
package index (or pip's cache) for the dependencies. Marked ``install``, so ``make test``
leaves it out.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

import pytest

from tests.helpers.maps import ROOT

pytestmark = pytest.mark.install
EPOCH = "1765929600"  # 2025-12-17: builds are reproducible for a fixed SOURCE_DATE_EPOCH


def build(out: Path) -> dict[str, str]:
    """``python -m build`` into ``out`` and the sdist normalised, as ``make dist`` does;
    file name -> sha256."""
    env = {**os.environ, "SOURCE_DATE_EPOCH": EPOCH}
    subprocess.run(
        [sys.executable, "-m", "build", "--sdist", "--wheel", "--outdir", str(out), str(ROOT)],
        check=True,
        capture_output=True,
        env=env,
        timeout=600,
    )
    (sdist,) = out.glob("*.tar.gz")
    normalize = ROOT / ".ci" / "normalize_sdist.py"
    subprocess.run([sys.executable, str(normalize), str(sdist)], check=True, env=env, timeout=120)
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(out.iterdir())}


def run(command: list[str], cwd: Path, timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run(
        command, cwd=cwd, capture_output=True, text=True, env=env, timeout=timeout
    )


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, dict[str, str]]:
    """(the venv's bin folder, a work folder outside the checkout, the built files)."""
    base = tmp_path_factory.mktemp("install")
    first = build(base / "dist1")
    second = build(base / "dist2")
    assert first == second, "two builds of the same tree differ"
    dist = base / "dist1"
    check = subprocess.run(
        [sys.executable, "-m", "twine", "check", "--strict", *map(str, dist.iterdir())],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert check.returncode == 0, check.stdout + check.stderr
    env_dir = base / "venv"
    venv.create(env_dir, with_pip=True)
    bin_dir = env_dir / "bin"
    (wheel,) = dist.glob("*.whl")
    pip = run([str(bin_dir / "pip"), "install", "--quiet", str(wheel)], base, timeout=900)
    assert pip.returncode == 0, pip.stderr[-2000:]
    work = base / "work"
    work.mkdir()
    return bin_dir, work, first


def test_the_built_files_are_a_wheel_and_an_sdist(
    installed: tuple[Path, Path, dict[str, str]],
) -> None:
    _, _, files = installed
    assert sorted(name.rsplit(".", 1)[-1] for name in files) == ["gz", "whl"]


def test_the_installed_package_has_one_namespace(
    installed: tuple[Path, Path, dict[str, str]],
) -> None:
    bin_dir, work, _ = installed
    python = str(bin_dir / "python")
    for name in ("daemon", "planner", "sim", "configs"):
        probe = run([python, "-c", f"import {name}"], work)
        assert probe.returncode != 0 and "ModuleNotFoundError" in probe.stderr, name
    version = run([str(bin_dir / "fare-patrol"), "--version"], work)
    assert version.returncode == 0 and version.stdout.startswith("fare-patrol 0.")


def test_plan_demo_report_and_init_robot_from_the_installed_wheel(
    installed: tuple[Path, Path, dict[str, str]],
) -> None:
    bin_dir, work, _ = installed
    fare = str(bin_dir / "fare-patrol")
    plan = run([fare, "plan", "--out", "plan.json", "--png", "plan.png", "--quiet"], work)
    assert plan.returncode == 0, plan.stderr
    assert (work / "plan.json").stat().st_size > 1000 and (work / "plan.png").is_file()
    demo = run(
        [fare, "demo", "--loops", "1", "--time-scale", "60", "--out", "demo", "--quiet"], work
    )
    assert demo.returncode == 0, demo.stdout + demo.stderr
    assert "loops completed: 1" in demo.stdout
    logs = sorted((work / "demo").glob("*.mcap"))
    assert logs
    report = run([fare, "report", *map(str, logs), "--out", "report"], work)
    assert report.returncode == 0, report.stderr
    assert "Loops completed: **1**" in (work / "report" / "report.md").read_text()
    robot = run([fare, "init-robot", "--prefix", str(work / "etc")], work)
    assert robot.returncode == 0 and (work / "etc" / "fare-patrol.service").is_file()
