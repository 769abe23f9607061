"""The revisit monitor: when was each waypoint and each coverage cell last actually seen.

``monitor`` (``RevisitMonitor``: last-seen bookkeeping, idleness figures, overdue alerts),
``sight`` (what the camera sees from a pose, fast) and ``snapshot`` (the cell history in a
persisted snapshot).
"""

from fare_patrol.daemon.revisit.monitor import ALERT_KIND, SNAPSHOT_VERSION, RevisitMonitor

__all__ = ["ALERT_KIND", "SNAPSHOT_VERSION", "RevisitMonitor"]
