"""``fare-patrol daemon`` with a bad zones file: one clear line and exit 2, before planning."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from fare_patrol.daemon.commands.daemon import check_config
from fare_patrol.daemon.config import ConfigError
from fare_patrol.planner.map_io import save_map
from tests.helpers.maps import ROOT, room_grid

SQUARE = [[0.5, 0.5], [2.5, 0.5], [2.5, 2.5], [0.5, 2.5]]


def _config(tmp_path: Path, zones: object, *, mask: bool = False) -> Path:
    save_map(room_grid(), tmp_path / "room.yaml")
    document = {"zones": zones} if not mask else {"mask": "mask.yaml", "zones": zones}
    (tmp_path / "zones.yaml").write_text(yaml.safe_dump(document))
    config = tmp_path / "daemon.yaml"
    config.write_text(
        "robot_id: r1\nmap: room.yaml\nzones: zones.yaml\nlogging:\n  enabled: false\n"
        f"state_dir: {tmp_path / 'state'}\n"
    )
    return config


@pytest.mark.parametrize(
    ("zones", "mask", "words"),
    [
        (
            [{"name": "x", "polygon": [[0.5, 0.5], [2.5, 2.5], [2.5, 0.5], [0.5, 2.5]]}],
            False,
            "zones[0].polygon: self-intersecting polygon",
        ),
        (
            [{"name": "x", "polygon": [[0.5, 0.5], [9.0, 0.5], [9.0, 2.5]]}],
            False,
            "outside the map",
        ),
        ([{"name": "x", "polygon": SQUARE, "deadline": 3}], False, "unknown key 'deadline'"),
        ([{"name": "x", "mask_value": 0}], True, "image is 30 x 20 pixels, the map 60 x 40"),
    ],
)
def test_bad_zones_are_refused_in_one_line_before_planning(
    tmp_path: Path, zones: object, mask: bool, words: str
) -> None:
    config = _config(tmp_path, zones, mask=mask)
    if mask:
        save_map(room_grid(cols=30, rows=20), tmp_path / "mask.yaml")
    with pytest.raises(ConfigError) as info:
        check_config(config)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{config}: zones: ")
    assert str(tmp_path / "zones.yaml") in message and words in message


def test_the_daemon_exits_2_on_bad_zones_before_it_plans(tmp_path: Path) -> None:
    config = _config(tmp_path, [{"name": "x", "polygon": SQUARE, "revisit_deadline_s": 0}])
    result = subprocess.run(
        [sys.executable, "-m", "fare_patrol.daemon.cli", "daemon", "--config", str(config)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
        env=dict(os.environ),
    )
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "zones[0].revisit_deadline_s: must be positive, got 0" in lines[0]
    assert not (tmp_path / "state" / "plan.json").exists()  # nothing was planned


def test_good_zones_pass_and_a_missing_map_is_left_to_the_service(tmp_path: Path) -> None:
    config = _config(tmp_path, [{"name": "x", "polygon": SQUARE, "revisit_deadline_s": 60}])
    assert check_config(config).zones == tmp_path / "zones.yaml"
    (tmp_path / "room.yaml").unlink()
    assert check_config(config).zones is not None  # the service may patrol its last good copy
