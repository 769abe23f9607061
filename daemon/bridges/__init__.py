"""Motion bridges: the seam between the patrol service and a robot's navigation.

``base`` holds the ``MotionBridge`` and ``BridgeSink`` protocols; ``fare`` speaks the project's
JSON protocol (``daemon.protocol.fare``: the simulator and custom bridges). A second
implementation, Nav2's NavigateToPose over Zenoh, sits behind the same seam.
"""
