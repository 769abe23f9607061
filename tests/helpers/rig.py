"""Rigs for the daemon tests: a ``DemoRig`` on a small room, and the daemon as a child process.

``make_rig(...)`` returns a configured ``DemoRig``
(daemon + simulator over real Zenoh on a unix socket in tmp_path) at a high time scale;
``make_nav2_rig(tmp_path, bridge, ...)`` the same with the fake Nav2 of ``bridge``
(``nav2-ros2dds`` or ``nav2-rmw-zenoh``) as the robot and the daemon's ``nav2`` bridge;
``spawn_daemon(config, log)`` starts ``fare-patrol daemon`` as a child process.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import IO, Any

from fare_patrol.daemon.commands.rig import DemoRig, nav2_overrides
from fare_patrol.sim.faults import SimFaults
from tests.helpers.maps import ROOT, write_room

TIME_SCALE = 20.0


FAST_OVERRIDES: dict[str, Any] = {
    "sensor": {"range_m": 2.5, "fov_deg": 90.0},
    "planner": {"time_budget_s": 0.3, "heading_step_deg": 30.0},
    "bridge": {"lost_after_s": 4.0, "lost_after_wall_s": 1.0},
}


def make_rig(
    tmp_path: Path,
    map_path: Path | None = None,
    overrides: dict[str, Any] | None = None,
    *,
    time_scale: float = TIME_SCALE,
    faults: SimFaults | None = None,
) -> DemoRig:
    """A configured (not started) rig on a room map (or ``map_path``)."""
    if map_path is None:
        map_path = write_room(tmp_path / "maps")
    merged = {**FAST_OVERRIDES, **(overrides or {})}
    config = DemoRig.config_for(tmp_path, map_path, merged)
    return DemoRig(config, time_scale=time_scale, faults=faults)


NAV2_BRIDGES = ("nav2-ros2dds", "nav2-rmw-zenoh")


def make_nav2_rig(
    tmp_path: Path,
    bridge: str,
    map_path: Path | None = None,
    overrides: dict[str, Any] | None = None,
    *,
    nav2: dict[str, Any] | None = None,
    time_scale: float = TIME_SCALE,
    faults: SimFaults | None = None,
    feedback_rate_hz: float = 10.0,
) -> DemoRig:
    """A configured (not started) rig on the fake Nav2 of ``bridge``; ``nav2`` overrides
    ``bridge.nav2`` settings, ``overrides`` the rest as in ``make_rig``."""
    if map_path is None:
        map_path = write_room(tmp_path / "maps")
    merged = {**FAST_OVERRIDES, **(overrides or {})}
    merged["bridge"] = {
        **FAST_OVERRIDES["bridge"],
        **(overrides or {}).get("bridge", {}),
        **nav2_overrides(bridge, **(nav2 or {}))["bridge"],
    }
    config = DemoRig.config_for(tmp_path, map_path, merged)
    return DemoRig(config, time_scale=time_scale, faults=faults, feedback_rate_hz=feedback_rate_hz)


def spawn_daemon(
    config_path: Path, log: IO[bytes], env: dict[str, str] | None = None
) -> subprocess.Popen[bytes]:
    """``fare-patrol daemon --config config_path`` run from the repository root
    (``PYTHONPATH`` set to it) with stdout and stderr to ``log``; ``env`` defaults to ours."""
    return subprocess.Popen(
        [sys.executable, "-m", "fare_patrol.daemon.cli", "daemon", "--config", str(config_path)],
        cwd=ROOT,
        env=dict(os.environ if env is None else env),
        stdout=log,
        stderr=subprocess.STDOUT,
    )
