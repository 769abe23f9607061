"""Background replanning: plan in a separate process so pose handling never stalls.

``Replanner`` owns one ``concurrent.futures.ProcessPoolExecutor`` (``spawn`` context, one
worker, kept warm between jobs). A job (``PlanRequest``) loads a map (a map_server YAML on
disk, or an uploaded YAML + image held in memory), checks that planning it fits in the memory
the worker may use (``daemon.service.memory_budget``), plans it with ``plan_patrol`` and
returns a ``PlanResult`` (the grid, the plan, a fresh ``plan_id`` and the map's sha256) or the
one-line error that stopped it; the job itself never raises. The parent only unpickles the
result (on the executor's own thread; ~32 MB and ~60 ms for a 4000 x 4000 map) and hands it
to ``on_result``. At most one job runs; triggers that arrive meanwhile coalesce into one
queued job (the newest wins).

Process hygiene (no worker outlives the daemon, however the daemon dies):

* The worker is spawned by a *keeper* thread that lives exactly as long as its executor, and
  sets ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` (Linux) in its initializer: the kernel kills it
  when the keeper thread ends, i.e. when the daemon dies (even by SIGKILL) or retires the
  executor. (The death signal follows the *thread* that forked the worker, hence a thread
  of our own rather than whichever thread happened to submit first.)
* A portable fallback thread in the worker exits it when ``os.getppid()`` changes (the
  parent died and the worker was re-parented).
* The worker ignores SIGINT (a Ctrl-C reaches the whole process group; the parent decides).
* multiprocessing's resource tracker holds the pipe both processes write to; it exits by
  itself once the daemon and the worker are gone.

Stopping is bounded: ``plan_now(should_stop=...)`` polls its future and kills the worker as
soon as ``should_stop()`` is true; ``close()`` SIGKILLs a busy worker and waits at most
``KILL_WAIT_S`` for the executor's thread. A worker that died (killed, OOM) is replaced by a
fresh executor for the next job.

Uploaded maps are validated in the worker with ``planner.map_io.load_map_bytes`` and, when
they plan, saved as map_server files at a path the parent chose inside the state directory
(``daemon.service.uploads.upload_path`` refuses anything else).
"""

from __future__ import annotations

import ctypes
import hashlib
import importlib
import multiprocessing
import os
import secrets
import signal
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass

from fare_patrol.daemon.service.map_watch import map_digest
from fare_patrol.daemon.service.memory_budget import check_memory_for
from fare_patrol.planner.grid import OccupancyGrid
from fare_patrol.planner.types import PatrolPlan, PlanOptions

DEFAULT_PLANNER = "fare_patrol.planner.pipeline:plan_patrol"
UPLOAD_MAX_CELLS = 50_000_000
POLL_S = 0.05
"""How often ``plan_now`` looks at ``should_stop`` while it waits [s]."""
PARENT_WATCH_S = 0.25
"""How often the worker's fallback thread compares ``os.getppid()`` [s]."""
KILL_WAIT_S = 2.0
"""How long ``close`` waits for the executor's thread after killing the worker [s]."""
_PR_SET_PDEATHSIG = 1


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
    """What a job produced: a plan, or ``error`` (one line) and no plan. ``stopped``: the
    job was abandoned because the caller asked to stop (``plan_now(should_stop=...)``)."""

    request: PlanRequest
    plan_id: str = ""
    map_sha256: str = ""
    content_digest: str = ""
    grid: OccupancyGrid | None = None
    plan: PatrolPlan | None = None
    map_path: str | None = None
    error: str = ""
    compute_s: float = 0.0
    stopped: bool = False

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


def _load(request: PlanRequest) -> tuple[OccupancyGrid, str, str | None]:
    """The request's grid, its content digest and its map path (``None`` for an upload)."""
    from fare_patrol.planner.map_io import load_map, load_map_bytes

    if request.map_path is not None:
        digest = map_digest(request.map_path)
        return load_map(request.map_path), digest, request.map_path
    if request.yaml_text is None or request.image is None:
        raise ValueError("an upload needs yaml_text and image")
    digest = hashlib.sha256(request.yaml_text.encode() + b"\0" + request.image).hexdigest()
    grid = load_map_bytes(
        request.yaml_text, request.image, request.label, max_cells=UPLOAD_MAX_CELLS
    )
    return grid, digest, None


def plan_job(request: PlanRequest) -> PlanResult:
    """Run one request (in the worker process); never raises."""
    from fare_patrol.planner.map_io import save_map

    started = time.perf_counter()
    where = request.map_path or request.label
    try:
        grid, digest, map_path = _load(request)
        check_memory_for(grid)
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
        return PlanResult(
            request,
            error=f"{type(error).__name__}: {_one_line(error)} ({where})",
            compute_s=time.perf_counter() - started,
        )


# --- the worker process's side ----------------------------------------------------------------
def _worker_init(parent_pid: int) -> None:
    """Initializer of every worker: die with the parent, leave SIGINT to the parent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass  # no prctl: the thread below still notices
    if os.getppid() != parent_pid:  # the parent died before the death signal was armed
        os._exit(0)
    watcher = threading.Thread(
        target=_exit_when_orphaned, args=(parent_pid,), name="parent-watch", daemon=True
    )
    watcher.start()


def _exit_when_orphaned(parent_pid: int) -> None:
    while os.getppid() == parent_pid:
        time.sleep(PARENT_WATCH_S)
    os._exit(0)


def _worker_pid() -> int:
    return os.getpid()


# --- the parent's side ------------------------------------------------------------------------
class _Worker:
    """One executor with one worker process, spawned by a keeper thread that lives until
    ``retire()`` (the worker's death signal is tied to that thread, see the module docstring).
    """

    def __init__(self, max_workers: int) -> None:
        self._release = threading.Event()
        self._ready = threading.Event()
        self.executor: ProcessPoolExecutor | None = None
        self.error: BaseException | None = None
        self._keeper = threading.Thread(
            target=self._keep, args=(max_workers,), name="replanner-keeper", daemon=True
        )
        self._keeper.start()
        self._ready.wait()
        if self.error is not None:
            raise self.error

    def _keep(self, max_workers: int) -> None:
        try:
            self.executor = ProcessPoolExecutor(
                max_workers=max_workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_worker_init,
                initargs=(os.getpid(),),
            )
            for _ in range(max_workers):  # spawn the workers now, from this thread
                self.executor.submit(_worker_pid)
        except BaseException as error:  # noqa: BLE001 - reported to the constructor
            self.error = error
        finally:
            self._ready.set()
        self._release.wait()

    def pids(self) -> list[int]:
        processes = getattr(self.executor, "_processes", None) or {}
        return [process.pid for process in list(processes.values()) if process.pid]

    def retire(self, *, kill: bool, join: bool = True) -> None:
        """Stop the executor; ``kill``: SIGKILL its workers first (bounded, never waits for a
        job). The keeper thread ends with it, which also fires the workers' death signal.
        ``join``: wait (bounded) for the executor's thread to clean up."""
        executor = self.executor
        if executor is None:
            self._release.set()
            return
        if kill:
            processes = getattr(executor, "_processes", None) or {}
            for process in list(processes.values()):
                try:
                    process.kill()
                except (OSError, ValueError, AttributeError):
                    pass  # already gone
        executor.shutdown(wait=not kill, cancel_futures=True)
        self._release.set()
        if not join:
            return
        self._keeper.join(timeout=KILL_WAIT_S)
        manager = getattr(executor, "_executor_manager_thread", None)
        if isinstance(manager, threading.Thread) and manager is not threading.current_thread():
            manager.join(timeout=KILL_WAIT_S)  # it notices the dead worker and cleans up


class Replanner:
    """Runs ``PlanRequest``s in one worker process; ``on_result`` gets every ``PlanResult``.

    ``on_result`` runs on the executor's result thread: it must only hand the result over
    (e.g. put it on a queue). ``plan_now`` plans synchronously (start-up) and can be stopped:
    by its ``should_stop`` or, for every call, by ``stopping`` (the owner's stop flag, set
    e.g. by a signal handler). ``close`` kills a running job; after it nothing is reported.
    """

    def __init__(
        self,
        on_result: Callable[[PlanResult], None] | None = None,
        stopping: threading.Event | None = None,
        *,
        max_workers: int = 1,
    ) -> None:
        self._on_result = on_result
        self._stopping = stopping
        self._max_workers = max_workers
        self._lock = threading.Lock()
        self._worker: _Worker | None = _Worker(max_workers)
        self._running: Future[PlanResult] | None = None
        self._queued: PlanRequest | None = None
        self._running_request = PlanRequest(-1, PlanOptions(), "none")
        self._closed = False
        self.submitted = 0
        self.completed = 0
        self.coalesced = 0
        self.workers_replaced = 0

    @property
    def busy(self) -> bool:
        with self._lock:
            return self._running is not None

    @property
    def worker_pids(self) -> list[int]:
        """Process ids of the live worker(s) (empty after ``close``)."""
        with self._lock:
            return self._worker.pids() if self._worker is not None else []

    def _executor(self) -> ProcessPoolExecutor:
        """The current executor; a broken one (its worker died) is replaced first. Lock held."""
        worker = self._worker
        if worker is not None and worker.executor is not None:
            if not getattr(worker.executor, "_broken", False):
                return worker.executor
            worker.retire(kill=True, join=False)  # the lock is held: no waiting here
            self.workers_replaced += 1
        self._worker = _Worker(self._max_workers)
        assert self._worker.executor is not None
        return self._worker.executor

    def plan_now(
        self,
        request: PlanRequest,
        timeout_s: float | None = None,
        *,
        should_stop: Callable[[], bool] | None = None,
    ) -> PlanResult:
        """Plan in the worker and wait for the result (start-up; nothing else is running).

        The wait is polled every ``POLL_S``: when ``should_stop()`` turns true or ``stopping``
        is set, or after ``timeout_s``, the worker is killed (a fresh one serves the next job)
        and the result is an error (``stopped`` set for a stop)."""
        with self._lock:
            if self._closed:
                return PlanResult(request, error="the replanner is closed", stopped=True)
            future = self._executor().submit(plan_job, request)
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        stopping = self._stopping
        while True:
            if (should_stop is not None and should_stop()) or (stopping and stopping.is_set()):
                self._kill_worker()
                return PlanResult(request, error="stopped before the plan was ready", stopped=True)
            if deadline is not None and time.monotonic() >= deadline:
                self._kill_worker()
                return PlanResult(request, error=f"planner timed out after {timeout_s:g} s")
            try:
                return future.result(timeout=POLL_S)
            except FutureTimeout:
                continue
            except Exception as error:  # noqa: BLE001 - the worker died: report it
                return PlanResult(request, error=f"planner process failed: {_one_line(error)}")

    def _kill_worker(self) -> None:
        with self._lock:
            worker, self._worker = self._worker, None
        if worker is not None:
            worker.retire(kill=True)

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
        future = self._executor().submit(plan_job, request)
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
            closed = self._closed
            if queued is not None and not closed:
                self._start(queued)
        if self._on_result is not None and not future.cancelled() and not closed:
            self._on_result(result)

    def close(self, wait: bool = False) -> None:
        """Stop accepting jobs; a running job is killed (bounded) unless ``wait``."""
        with self._lock:
            self._closed = True
            self._queued = None
            worker, self._worker = self._worker, None
        if worker is not None:
            worker.retire(kill=not wait)
