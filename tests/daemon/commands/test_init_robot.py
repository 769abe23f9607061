"""``fare-patrol init-robot``: a robot's files from the package, never overwritten by accident."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import yaml

from fare_patrol.daemon.config import config_from_mapping

COMMAND = [sys.executable, "-m", "fare_patrol.daemon.cli", "init-robot"]


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*COMMAND, *args], capture_output=True, text=True, timeout=60)


def test_init_robot_writes_the_robot_files_and_keeps_existing_ones(tmp_path: Path) -> None:
    prefix = tmp_path / "etc" / "fare-patrol"
    first = run("--prefix", str(prefix))
    assert first.returncode == 0, first.stderr
    written = sorted(p.relative_to(prefix).as_posix() for p in prefix.rglob("*") if p.is_file())
    assert "robot.yaml" in written and "fare-patrol.service" in written
    assert "zenoh/secure-router.json5" in written and "zenoh/credentials.example.txt" in written
    assert "systemctl enable --now fare-patrol" in first.stdout
    robot = yaml.safe_load((prefix / "robot.yaml").read_text())
    assert config_from_mapping(robot, "robot.yaml").robot_id == "r1"  # a valid config
    (prefix / "robot.yaml").write_text("robot_id: edited\n")
    again = run("--prefix", str(prefix))
    assert again.returncode == 2 and "exists (use --force" in again.stderr
    assert (prefix / "robot.yaml").read_text() == "robot_id: edited\n"  # kept
    forced = run("--prefix", str(prefix), "--force")
    assert forced.returncode == 0 and "robot_id: r1" in (prefix / "robot.yaml").read_text()


def test_init_robot_into_a_place_it_cannot_write_is_one_line(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    result = run("--prefix", str(blocker / "sub"))
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1


def test_version_is_printed() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "fare_patrol.daemon.cli", "--version"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0 and result.stdout.startswith("fare-patrol ")
