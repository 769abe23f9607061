"""The patrol report from MCAP logs: ``extract`` (stream a log into ``LogData``) -> ``analyse``
(the figures: ``Report``) -> ``markdown`` (report.md, ``write_report``) and ``pictures``
(trajectory, idleness and timeline PNGs). ``fare-patrol report`` is
``daemon.commands.report``."""
