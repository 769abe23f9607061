"""Periodic jobs: the scheduler seam and the default ``BackgroundScheduler`` (APScheduler 3).

Jobs run on the scheduler's threads and never raise into it (an exception is logged, the job
stays scheduled). A job that must touch the patrol hands its work to the loop through the
inbox; only cheap, self-contained work (a map file's stat + hash, the watchdog ping) runs in
the job thread itself. Defaults: coalesce missed runs, one instance per job, 5 s grace.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Protocol

log = logging.getLogger("fare-patrol")


class Scheduler(Protocol):
    """The part of APScheduler's ``BaseScheduler`` the service uses."""

    def add_job(self, func: Callable[[], None], trigger: str, *, seconds: float) -> object: ...

    def start(self) -> None: ...

    def shutdown(self, wait: bool = True) -> None: ...


def background_scheduler() -> Scheduler:
    """An APScheduler ``BackgroundScheduler`` with the service's job defaults."""
    from apscheduler.schedulers.background import BackgroundScheduler

    scheduler: Scheduler = BackgroundScheduler(
        job_defaults={"coalesce": True, "max_instances": 1, "misfire_grace_time": 5}
    )
    return scheduler


class Jobs:
    """Interval jobs on one scheduler; ``start`` once, ``stop`` without waiting."""

    def __init__(self, scheduler: Scheduler | None = None) -> None:
        self._scheduler = scheduler
        self._started = False

    def every(self, seconds: float, job: Callable[[], None]) -> None:
        """Run ``job`` every ``seconds`` (an exception is logged and the job stays)."""
        if self._scheduler is None:
            self._scheduler = background_scheduler()

        def guarded() -> None:
            try:
                job()
            except Exception:
                log.exception("job %s failed", getattr(job, "__name__", job))

        self._scheduler.add_job(guarded, "interval", seconds=seconds)

    def start(self) -> None:
        if self._scheduler is not None and not self._started:
            self._scheduler.start()
            self._started = True

    def stop(self) -> None:
        if self._scheduler is not None and self._started:
            try:
                self._scheduler.shutdown(wait=False)
            except Exception:  # noqa: BLE001 - stopping is best effort
                pass
            self._started = False
