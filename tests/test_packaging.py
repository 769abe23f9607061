"""The distribution's package list covers every source package (pyproject.toml, package-dir)."""

from __future__ import annotations

import tomllib

from tests.helpers.maps import ROOT


def test_every_source_package_is_listed_once_under_the_namespace() -> None:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = config["packages"]
    assert len(listed) == len(set(listed))
    folders = sorted(
        "fare_patrol." + ".".join(init.parent.relative_to(ROOT).parts)
        for top in ("daemon", "planner", "sim")
        for init in (ROOT / top).rglob("__init__.py")
    )
    assert sorted(listed) == folders
    assert config["package-dir"] == {
        f"fare_patrol.{top}": top for top in ("daemon", "planner", "sim")
    }
