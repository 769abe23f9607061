"""Which motion bridge the daemon speaks: ``bridge.kind`` in the config (``fare`` by default).

``fare``: the project's JSON protocol (the simulator, custom bridges; ``daemon.bridges.fare``).
``nav2``: a Nav2 robot's NavigateToPose over Zenoh, as zenoh-bridge-ros2dds or rmw_zenoh put
it on the wire (``daemon.bridges.nav2``; settings in ``bridge.nav2``).
"""

from __future__ import annotations

from fare_patrol.daemon.bridges.base import MotionBridge, Outbox
from fare_patrol.daemon.bridges.fare import FareBridge
from fare_patrol.daemon.bus.base import Bus
from fare_patrol.daemon.clock import Clock
from fare_patrol.daemon.config import DaemonConfig
from fare_patrol.daemon.protocol import Keys


def open_bridge(config: DaemonConfig, bus: Bus, outbox: Outbox, wall: Clock) -> MotionBridge:
    """The configured bridge on ``bus`` (not yet opened)."""
    if config.bridge.kind == "nav2":
        from fare_patrol.daemon.bridges.nav2 import Nav2Bridge

        return Nav2Bridge(bus, config.bridge.nav2, outbox, wall)
    return FareBridge(bus, Keys(config.robot_id), outbox, wall)
