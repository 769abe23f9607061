"""The distribution: every source package listed under the one namespace, the package data
found through importlib.resources, the version in one place."""

from __future__ import annotations

import tomllib
from pathlib import Path

from fare_patrol.daemon import resources
from fare_patrol.daemon.commands.init_robot import files_to_write
from tests.helpers.maps import ROOT

TOPS = ("configs", "daemon", "planner", "sim", "systemd")


def test_every_source_package_is_listed_once_under_the_namespace() -> None:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = config["packages"]
    assert len(listed) == len(set(listed))
    folders = sorted(
        "fare_patrol." + ".".join(init.parent.relative_to(ROOT).parts)
        for top in TOPS
        for init in (ROOT / top).rglob("__init__.py")
    )
    assert sorted(listed) == folders
    assert config["package-dir"] == {f"fare_patrol.{top}": top for top in TOPS}


def test_the_shipped_files_are_found_through_the_package() -> None:
    assert resources.bundled_map().with_suffix(".pgm").is_file()
    assert resources.default_config().name == "default.yaml"
    assert "Type=notify" in resources.unit_path().read_text()
    shipped = {target.name for _, target in files_to_write(Path("/prefix"))}
    assert {"robot.yaml", "fare-patrol.service", "foxglove-layout.json", "router.json5"} <= shipped
    assert all(source.is_file() for source, _ in files_to_write(Path("/prefix")))


def test_the_version_is_the_one_in_pyproject() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert resources.version() == project["version"]
