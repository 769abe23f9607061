"""Which motion bridge the daemon speaks: ``bridge.kind`` in the config (``fare`` by default)."""

from __future__ import annotations

from fare_patrol.daemon.bridges.base import MotionBridge, Outbox
from fare_patrol.daemon.bridges.fare import FareBridge
from fare_patrol.daemon.bus.base import Bus
from fare_patrol.daemon.clock import Clock
from fare_patrol.daemon.config import DaemonConfig
from fare_patrol.daemon.protocol import Keys


def open_bridge(config: DaemonConfig, bus: Bus, outbox: Outbox, wall: Clock) -> MotionBridge:
    """The configured bridge on ``bus`` (not yet opened)."""
    return FareBridge(bus, Keys(config.robot_id), outbox, wall)
