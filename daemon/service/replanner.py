"""Background replanning: plan in a separate process so pose handling never stalls.

``Replanner`` owns one ``concurrent.futures.ProcessPoolExecutor`` (``spawn`` context, one
worker, kept warm between jobs). A job (``PlanRequest``) loads a map (a map_server YAML on
disk, or an uploaded YAML + image held in memory), plans it with ``plan_patrol`` and returns
a ``PlanResult`` (the grid, the plan, a fresh ``plan_id`` and the map's sha256) or the
one-line error that stopped it; the job itself never raises. The parent only unpickles the
result (on the executor's own thread) and hands it to ``on_result``. At most one job runs;
triggers that arrive meanwhile coalesce into one queued job (the newest wins).

Uploaded maps are validated in the worker with ``planner.map_io.load_map_bytes`` and, when
they plan, saved as map_server files at a path the parent chose inside the state directory
(``daemon.service.uploads.upload_path`` refuses anything else).
"""

from __future__ import annotations

import hashlib
import importlib
import multiprocessing
import secrets
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass

from fare_patrol.daemon.service.map_watch import map_digest
from fare_patrol.planner.grid import OccupancyGrid
from fare_patrol.planner.types import PatrolPlan, PlanOptions

DEFAULT_PLANNER = "fare_patrol.planner.pipeline:plan_patrol"
UPLOAD_MAX_CELLS = 50_000_000


@dataclass(frozen=True, slots=True)
class PlanRequest:
    """One planning job: a map file (``map_path``) or an upload (``yaml_text`` + ``image``)."""

    request_id: int
    options: PlanOptions
    reason: str
    map_path: str | None = None
    yaml_text: str | None = None
    image: bytes | None = None
    label: str = "<uploaded map>"
    save_to: str | None = None
    planner: str = DEFAULT_PLANNER


@dataclass(frozen=True, slots=True, eq=False)
class PlanResult:
    """What a job produced: a plan, or ``error`` (one line) and no plan."""

    request: PlanRequest
    plan_id: str = ""
    map_sha256: str = ""
    content_digest: str = ""
    grid: OccupancyGrid | None = None
    plan: PatrolPlan | None = None
    map_path: str | None = None
    error: str = ""
    compute_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.plan is not None and not self.error


def _one_line(error: BaseException) -> str:
    text = " ".join(str(error).split()) or type(error).__name__
    return text[:400]


def new_plan_id(map_sha256: str) -> str:
    """``<first 8 hex of the map sha256>-<6 random hex>``: unique across restarts."""
    return f"{(map_sha256 or 'nomap')[:8]}-{secrets.token_hex(3)}"


def _planner(spec: str) -> Callable[[OccupancyGrid, PlanOptions], PatrolPlan]:
    module_name, _, attr = spec.partition(":")
    function: Callable[[OccupancyGrid, PlanOptions], PatrolPlan] = getattr(
        importlib.import_module(module_name), attr
    )
    return function


def plan_job(request: PlanRequest) -> PlanResult:
    """Run one request (in the worker process); never raises."""
    from fare_patrol.planner.map_io import load_map, load_map_bytes, save_map

    started = time.perf_counter()
    try:
        if request.map_path is not None:
            digest = map_digest(request.map_path)
            grid = load_map(request.map_path)
            map_path: str | None = request.map_path
        else:
            if request.yaml_text is None or request.image is None:
                raise ValueError("an upload needs yaml_text and image")
            digest = hashlib.sha256(request.yaml_text.encode() + b"\0" + request.image).hexdigest()
            grid = load_map_bytes(
                request.yaml_text, request.image, request.label, max_cells=UPLOAD_MAX_CELLS
            )
            map_path = None
        plan = _planner(request.planner)(grid, request.options)
        if request.save_to is not None:
            map_path = str(save_map(grid, request.save_to))
        sha = grid.sha256 or digest
        return PlanResult(
            request,
            plan_id=new_plan_id(sha),
            map_sha256=sha,
            content_digest=digest,
            grid=grid,
            plan=plan,
            map_path=map_path,
            compute_s=time.perf_counter() - started,
        )
    except Exception as error:  # noqa: BLE001 - a job reports, never raises
        where = request.map_path or request.label
        return PlanResult(
            request,
            error=f"{type(error).__name__}: {_one_line(error)} ({where})",
            compute_s=time.perf_counter() - started,
        )


class Replanner:
    """Runs ``PlanRequest``s in one worker process; ``on_result`` gets every ``PlanResult``.

    ``on_result`` runs on the executor's result thread: it must only hand the result over
    (e.g. put it on a queue). ``plan_now`` plans synchronously (start-up).
    """

    def __init__(
        self, on_result: Callable[[PlanResult], None] | None = None, *, max_workers: int = 1
    ) -> None:
        self._on_result = on_result
        self._executor = ProcessPoolExecutor(
            max_workers=max_workers, mp_context=multiprocessing.get_context("spawn")
        )
        self._lock = threading.Lock()
        self._running: Future[PlanResult] | None = None
        self._queued: PlanRequest | None = None
        self._running_request = PlanRequest(-1, PlanOptions(), "none")
        self._closed = False
        self.submitted = 0
        self.completed = 0
        self.coalesced = 0

    @property
    def busy(self) -> bool:
        with self._lock:
            return self._running is not None

    def plan_now(self, request: PlanRequest, timeout_s: float | None = None) -> PlanResult:
        """Plan in the worker and wait for the result (start-up; nothing else is running)."""
        try:
            return self._executor.submit(plan_job, request).result(timeout=timeout_s)
        except Exception as error:  # noqa: BLE001 - worker died or timed out: report it
            return PlanResult(request, error=f"planner process failed: {_one_line(error)}")

    def submit(self, request: PlanRequest) -> None:
        """Plan in the background; while a job runs, keep only the newest request queued."""
        with self._lock:
            if self._closed:
                return
            if self._running is not None:
                if self._queued is not None:
                    self.coalesced += 1
                self._queued = request
                return
            self._start(request)

    def _start(self, request: PlanRequest) -> None:
        self.submitted += 1
        future = self._executor.submit(plan_job, request)
        self._running = future
        self._running_request = request
        future.add_done_callback(self._done)

    def _done(self, future: Future[PlanResult]) -> None:
        try:
            result = future.result()
        except Exception as error:  # noqa: BLE001 - the worker died (e.g. killed by the OOM killer)
            request = self._running_request
            result = PlanResult(request, error=f"planner process failed: {_one_line(error)}")
        with self._lock:
            self.completed += 1
            self._running = None
            queued, self._queued = self._queued, None
            if queued is not None and not self._closed:
                self._start(queued)
        if self._on_result is not None and not future.cancelled():
            self._on_result(result)

    def close(self, wait: bool = False) -> None:
        """Stop accepting jobs; a running job is abandoned unless ``wait``."""
        with self._lock:
            self._closed = True
            self._queued = None
        if not wait:
            # a long plan must not hold the daemon's exit: end the worker now
            processes = getattr(self._executor, "_processes", None) or {}
            for process in list(processes.values()):
                try:
                    process.terminate()
                except Exception:  # noqa: BLE001 - already gone
                    pass
        self._executor.shutdown(wait=wait, cancel_futures=True)
