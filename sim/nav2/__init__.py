"""A faithful fake Nav2: NavigateToPose, /amcl_pose, /tf, /map and /clock over Zenoh.

``server.FakeNav2`` drives ``sim.world.World`` (the robot really moves on the map) and speaks
the keys and CDR of zenoh-bridge-ros2dds or rmw_zenoh (``face.Nav2Face``), with Nav2's goal
behaviour (``goals.GoalTable``: preemption, expiry, duplicates, lifecycle) and AMCL-like
localization (``localization``). Like the rest of ``sim`` it imports only the wire contract
of ``daemon`` (``daemon.protocol``, here ``daemon.protocol.ros2``); the bus it is handed
satisfies ``bus.Nav2Bus``.
"""

from fare_patrol.sim.nav2.server import FakeNav2, Nav2SimConfig

__all__ = ["FakeNav2", "Nav2SimConfig"]
