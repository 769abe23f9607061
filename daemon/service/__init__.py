"""The patrol service: ``service`` (start / run / stop and the dispatch of its typed inbox) and
the rooms it delegates to (replanner, map watch, uploads, systemd)."""
