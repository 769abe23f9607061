"""The `fare-patrol plan` command end to end, and its one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fare_patrol.daemon.cli import main
from fare_patrol.planner.grid import OCCUPIED, UNKNOWN, OccupancyGrid
from fare_patrol.planner.map_io import save_map
from tests.helpers.maps import two_rooms


@pytest.fixture(scope="module")
def map_yaml(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return save_map(two_rooms(), tmp_path_factory.mktemp("map") / "rooms.yaml")


def test_plan_end_to_end(
    map_yaml: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "plan.json"
    png = tmp_path / "plan.png"
    code = main(["plan", str(map_yaml), "--range-m", "3", "--out", str(out), "--png", str(png)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "revisit time" in captured.out and "start pose (default)" in captured.out
    assert captured.err == ""  # not a terminal: no progress bar
    data = json.loads(out.read_text())
    assert data["map"]["path"] == str(map_yaml.resolve())
    assert data["metrics"]["coverage"] >= 0.95
    assert png.stat().st_size > 0


def test_given_start_is_kept(
    map_yaml: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "plan.json"
    assert main(["plan", str(map_yaml), "--start", "0.5", "3.5", "0.0", "--out", str(out)]) == 0
    assert "start pose (default)" not in capsys.readouterr().out
    assert json.loads(out.read_text())["start"] == {"x": 0.5, "y": 3.5, "yaw": 0.0}


@pytest.mark.parametrize("rule", ["coverage", "paper"])
def test_frontier_stop_rule_is_chosen_and_recorded(
    map_yaml: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], rule: str
) -> None:
    out = tmp_path / "plan.json"
    args = ["plan", str(map_yaml), "--range-m", "2", "--strategy", "frontier"]
    args += ["--coverage-target", "0.97", "--frontier-stop", rule, "--out", str(out), "--quiet"]
    assert main(args) == 0, capsys.readouterr().err
    data = json.loads(out.read_text())
    assert data["options"]["frontier_stop"] == rule
    selection_note = next(n for n in data["notes"] if n.startswith("selection: frontier"))
    if rule == "coverage":
        assert data["metrics"]["coverage"] >= 0.97
        assert "coverage target 97.0% reached" in selection_note
    else:
        assert "coverage target" not in selection_note


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--fov-deg", "0"], "--fov-deg"),
        (["--coverage-target", "1.5"], "--coverage-target"),
        (["--refine-ruins", "-1"], "--refine-ruins"),
        (["--start", "-0.98", "2.02", "0"], "start"),
    ],
)
def test_bad_input_is_one_line(
    map_yaml: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    extra: list[str],
    message: str,
) -> None:
    code = main(["plan", str(map_yaml), "--out", str(tmp_path / "p.json"), *extra])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and message in err
    assert "Traceback" not in err


def test_missing_map(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["plan", str(tmp_path / "nope.yaml"), "--out", str(tmp_path / "p.json")])
    err = capsys.readouterr().err
    assert code == 2 and "nope.yaml" in err and len(err.strip().splitlines()) == 1


def test_report_writes_the_picture_and_a_metrics_table(
    map_yaml: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    report = tmp_path / "report"
    args = ["plan", str(map_yaml), "--range-m", "3", "--out", str(tmp_path / "p.json")]
    assert main([*args, "--report", str(report)]) == 0
    assert "plan.md" in capsys.readouterr().out
    assert (report / "plan.png").stat().st_size > 0
    text = (report / "plan.md").read_text()
    assert "| revisit time |" in text and "![plan](plan.png)" in text and str(map_yaml.name) in text


def test_a_map_with_greyed_walls_warns_on_stderr_even_when_quiet(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    grid = two_rooms()
    occupancy = np.array(grid.occupancy)
    occupancy[occupancy == OCCUPIED] = UNKNOWN  # every wall greyed out, as a blur does
    yaml_path = save_map(
        OccupancyGrid(occupancy, grid.resolution_m, grid.origin), tmp_path / "g.yaml"
    )
    out = tmp_path / "plan.json"
    code = main(["plan", str(yaml_path), "--range-m", "3", "--out", str(out), "--quiet"])
    captured = capsys.readouterr()
    assert code == 0 and captured.out == ""
    (line,) = captured.err.splitlines()
    assert line.startswith("fare-patrol plan: warning: ") and "unknown cells lie in gaps" in line
    warnings = json.loads(out.read_text())["warnings"]
    assert [w["kind"] for w in warnings] == ["see_through_unknown"]
    assert not any(n.startswith("warning: ") for n in json.loads(out.read_text())["notes"])
