"""`fare-patrol demo` as scripts run it: a relative --out gets DIR/*.mcap and DIR/trajectory.png."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from fare_patrol.daemon.cli import main
from fare_patrol.daemon.recording.logread import read_logs
from tests.helpers.maps import write_room

pytestmark = pytest.mark.integration


def test_demo_writes_its_files_under_a_relative_out_dir(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    room = write_room(tmp_path / "maps")
    monkeypatch.chdir(tmp_path)
    argv = ["demo", "--map", str(room), "--loops", "1", "--time-scale", "40", "--out", "run"]
    assert main([*argv, "--quiet", "--max-wall-s", "120"]) == 0
    out = tmp_path / "run"
    logs = sorted(out.glob("*.mcap"))
    assert logs, sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*.mcap"))
    assert (out / "trajectory.png").stat().st_size > 0
    topics = {record.topic for record in read_logs(logs).records}
    assert {"/map", "/plan", "/robot/pose"} <= topics
    assert "loops completed: 1" in capsys.readouterr().out
    assert os.getcwd() == str(tmp_path)


@pytest.mark.parametrize("bridge", ["nav2-ros2dds", "nav2-rmw-zenoh"])
def test_demo_through_the_fake_nav2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], bridge: str
) -> None:
    room = write_room(tmp_path / "maps")
    out = tmp_path / "run"
    argv = ["demo", "--map", str(room), "--loops", "1", "--time-scale", "40", "--out", str(out)]
    assert main([*argv, "--bridge", bridge, "--quiet", "--max-wall-s", "120"]) == 0
    printed = capsys.readouterr().out
    assert "loops completed: 1" in printed and "alerts raised: 0" in printed
    flavour = "ros2dds" if bridge == "nav2-ros2dds" else "rmw_zenoh"
    assert f"nav2 ({flavour}, jazzy): " in printed
    topics = {record.topic for record in read_logs(sorted(out.glob("*.mcap"))).records}
    assert {"/nav2/goal", "/nav2/result", "/nav2/feedback", "/robot/pose"} <= topics
