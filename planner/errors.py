"""Typed planning failures, each with a one-line message that names the file and field.

Tree::

    PlanningError                   anything the planner refuses to do
    +-- MapFormatError              a map YAML or image is missing, unreadable or invalid
    |   +-- MapTooLarge             image dimensions beyond the configured cell limit
    +-- NoReachableFreeSpace        no free cell at all, or none left after inflation
    +-- StartNotNavigable           start pose outside the map, in an obstacle or unknown space
    +-- PlanningCancelled           ``should_stop`` asked the planner to give up
    +-- ZoneFormatError             a zones YAML, a zone polygon or a zone mask is invalid

The CLI prints ``str(error)`` on one line of stderr and exits non-zero; it never shows a
traceback for these.
"""

from __future__ import annotations


class PlanningError(Exception):
    """Base class of every failure the planner reports to its caller."""


class MapFormatError(PlanningError):
    """A map file or one of its fields is missing or invalid.

    ``path`` is the file at fault and ``field`` the YAML key or image property
    (``"image"``, ``"resolution"``, ``"occupied_thresh"``, ``"pixels"`` ...).
    """

    def __init__(self, path: str, field: str, problem: str) -> None:
        self.path = path
        self.field = field
        self.problem = problem
        super().__init__(f"{path}: {field}: {problem}")


class MapTooLarge(MapFormatError):
    """The image would exceed the cell limit; raised before any pixel is allocated."""


class NoReachableFreeSpace(PlanningError):
    """The map has no free cell, or none remains navigable after inflation."""


class StartNotNavigable(PlanningError):
    """The start pose is outside the map, inside an obstacle or in unknown space."""


class PlanningCancelled(PlanningError):
    """Planning was stopped by the caller's ``should_stop`` before a plan existed."""


class ZoneFormatError(PlanningError):
    """A zones file, one of its entries or its mask image is invalid (``docs/zones.md``).

    ``path`` is the file at fault and ``field`` the entry (``"zones[1].polygon"``,
    ``"keepout[0].name"``, ``"mask"`` ...).
    """

    def __init__(self, path: str, field: str, problem: str) -> None:
        self.path = path
        self.field = field
        self.problem = problem
        super().__init__(f"{path}: {field}: {problem}")
