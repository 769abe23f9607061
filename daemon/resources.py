"""Files shipped with fare-patrol (its package data), found through ``importlib.resources``.

The example configs, the bundled map, the Zenoh json5 files and the Foxglove layout are the
package ``fare_patrol.configs`` (the ``configs/`` folder of a checkout), the systemd unit is
``fare_patrol.systemd``. They are found the same way from a checkout's editable install and
from an installed wheel, never through paths relative to the source tree, so ``fare-patrol
demo`` and ``fare-patrol plan`` work from any folder.
"""

from __future__ import annotations

from importlib import metadata, resources
from importlib.abc import Traversable
from pathlib import Path

DISTRIBUTION = "fare-patrol"
BUNDLED_MAP = "maps/recycling_yard.yaml"
DEFAULT_CONFIG = "default.yaml"
ROBOT_CONFIG = "robot.yaml"
FOXGLOVE_LAYOUT = "foxglove-layout.json"
UNIT = "fare-patrol.service"


class ResourceError(RuntimeError):
    """A shipped file is missing (a broken installation); the message names it."""


def version() -> str:
    """The installed fare-patrol version (``0+unknown`` when it is not installed)."""
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return "0+unknown"


def configs() -> Traversable:
    """The ``configs`` package data."""
    return resources.files("fare_patrol.configs")


def systemd() -> Traversable:
    """The ``systemd`` package data."""
    return resources.files("fare_patrol.systemd")


def path_of(item: Traversable) -> Path:
    """``item`` as a file-system path (installed packages are plain folders); a missing file
    is a ``ResourceError`` naming it."""
    if not isinstance(item, Path):
        raise ResourceError(f"{item}: fare-patrol must be installed as plain files (not zipped)")
    if not item.exists():
        raise ResourceError(f"{item}: not found in the installed fare-patrol (a broken install?)")
    return item


def config_path(name: str) -> Path:
    """``configs/<name>`` (e.g. ``default.yaml``, ``maps/recycling_yard.yaml``)."""
    item = configs()
    for part in name.split("/"):
        item = item / part
    return path_of(item)


def bundled_map() -> Path:
    """The bundled map's map_server YAML (the image lies beside it)."""
    return config_path(BUNDLED_MAP)


def default_config() -> Path:
    """The demo's config (``configs/default.yaml``)."""
    return config_path(DEFAULT_CONFIG)


def unit_path() -> Path:
    """The systemd unit (``systemd/fare-patrol.service``)."""
    return path_of(systemd() / UNIT)
