"""`fare-patrol plan --zones`: zoned plans from the command line, and one-line zone errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from fare_patrol.daemon.cli import main
from fare_patrol.planner.map_io import save_map
from tests.helpers.maps import zone_site, zone_site_room


@pytest.fixture(scope="module")
def map_yaml(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return save_map(zone_site(), tmp_path_factory.mktemp("site") / "site.yaml")


def test_plan_with_zones(
    map_yaml: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    zones = tmp_path / "zones.yaml"
    zones.write_text(
        yaml.safe_dump(
            {
                "zones": [
                    {"name": "hot", "polygon": zone_site_room(2), "revisit_deadline_s": 120},
                    {"name": "normal", "polygon": zone_site_room(0)},
                ],
                "keepout": [
                    {
                        "name": "corner",
                        "polygon": [[14.0, 0.1], [15.9, 0.1], [15.9, 0.6], [14.0, 0.6]],
                    }
                ],
            }
        )
    )
    out, png = tmp_path / "plan.json", tmp_path / "plan.png"
    code = main(
        [
            "plan",
            str(map_yaml),
            "--range-m",
            "3",
            "--zones",
            str(zones),
            "--out",
            str(out),
            "--png",
            str(png),
        ]
    )
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "zone hot" in captured.out and "deadline 120 s" in captured.out
    assert "zone normal" in captured.out
    data = json.loads(out.read_text())
    assert [z["name"] for z in data["zones"]["zones"]] == ["hot", "normal"]
    assert [z["name"] for z in data["zones"]["keepout"]] == ["corner"]
    hot = next(z for z in data["metrics"]["zones"] if z["name"] == "hot")
    assert hot["worst_revisit_s"] <= 120.0
    assert png.stat().st_size > 0


def test_bad_zones_file_is_one_line_and_exit_2(
    map_yaml: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    zones = tmp_path / "zones.yaml"
    zones.write_text(
        yaml.safe_dump({"zones": [{"name": "hot", "polygon": [[1, 1], [3, 3], [3, 1], [1, 3]]}]})
    )
    code = main(["plan", str(map_yaml), "--zones", str(zones), "--out", str(tmp_path / "p.json")])
    captured = capsys.readouterr()
    assert code == 2
    assert captured.err.count("\n") == 1
    assert "zones[0].polygon: self-intersecting polygon" in captured.err
    assert str(zones) in captured.err
    assert not (tmp_path / "p.json").exists()
