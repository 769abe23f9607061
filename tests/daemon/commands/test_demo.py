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
