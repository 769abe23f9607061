"""``fare-patrol sim`` bad input: one line on stderr, exit 2, never a traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

from fare_patrol.daemon.cli import main
from fare_patrol.planner.map_io import save_map
from tests.helpers.maps import ROOMS, grid_of


@pytest.fixture
def rooms_yaml(tmp_path: Path) -> Path:
    return save_map(grid_of(ROOMS), tmp_path / "rooms.yaml")


def run_sim(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    code = main(["sim", *args])
    err = capsys.readouterr().err
    return code, err


def test_bad_inputs_give_one_line(
    tmp_path: Path, rooms_yaml: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    multicast = tmp_path / "z.json5"
    multicast.write_text(
        '{mode: "peer", listen: {endpoints: []}, scouting: {multicast: {enabled: true}}}'
    )
    faults = tmp_path / "f.yaml"
    faults.write_text("drop_outgoing: 3\n")
    cases = [
        (["--map", str(tmp_path / "none.yaml")], "map YAML not found"),
        (["--map", str(rooms_yaml), "--faults", str(faults)], "drop_outgoing"),
        (["--map", str(rooms_yaml), "--zenoh-config", str(multicast)], "multicast"),
        (["--map", str(rooms_yaml), "--listen", "tcp/0.0.0.0:7447"], "not loopback"),
        (["--map", str(rooms_yaml), "--time-scale", "0"], "time_scale"),
        (["--map", str(rooms_yaml), "--start", "1.25", "1.0", "0"], "obstacle"),
    ]
    for args, expect in cases:
        code, err = run_sim(capsys, *args)
        assert code == 2, (args, err)
        assert err.startswith("fare-patrol sim: ") and err.count("\n") == 1, err
        assert expect in err, err
        assert "Traceback" not in err
