"""The example configs shipped with fare-patrol, as package data (``fare_patrol.configs``).

``default.yaml`` (the demo), ``robot.yaml`` (a real robot under systemd), ``warehouse.yaml``,
``sim_faults.example.yaml``, ``foxglove-layout.json`` (a Foxglove / Lichtblick layout),
``maps/`` (the bundled generated map) and ``zenoh/`` (loopback-only Zenoh configs, the secure
router and client with an example credentials file). Found through
``fare_patrol.daemon.resources``, never through paths relative to the source tree.
"""
