"""The systemd unit shipped with fare-patrol, as package data (``fare_patrol.systemd``):
``fare-patrol.service`` (docs/systemd.md). ``fare-patrol init-robot`` writes it out."""
