"""One executor interface for every batch command, and its local process-pool implementation.

A batch is a list of :class:`Task` objects.  A task names a *pure* work function by import path
(``"posekit.batch.train_tasks:render_view_batch"``) and gives it plain keyword arguments (paths,
numbers, config dicts, seeds), so its result depends on nothing but its inputs and is the same
whichever executor, worker or attempt computes it.  Functions are imported by name in the
worker; nothing is pickled to disk.

:class:`Executor` owns the retry loop: at most ``workers`` tasks are in flight; a task that
raises an unexpected exception, or whose worker process dies, is tried again up to ``retries``
more times; input errors (:class:`~posekit.errors.PosekitError`: a missing file, a malformed
log, a bad setting) are deterministic and are reported at once.  Implementations supply only
``_submit`` / ``_wait`` / ``_restart``.  :class:`LocalExecutor` (the default) runs a process pool
of this machine; :class:`posekit.batch.ray_executor.RayExecutor` runs the same tasks on a Ray
cluster.

Workers run with one BLAS/OpenMP thread each (``THREAD_ENV``): the parallelism is the pool's,
and single-threaded numerical kernels give bit-identical results everywhere.  Local workers ignore
Ctrl-C (the parent stops them) and end themselves when the parent dies, even by SIGKILL.
"""

from __future__ import annotations

import contextlib
import importlib
import logging
import os
import signal
import socket
import threading
import time
import traceback
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

from posekit.errors import ConfigError, PosekitError, clip_message

__all__ = ["THREAD_ENV", "BatchStatus", "Executor", "ExecutorError", "InlineExecutor", "LocalExecutor", "Task", "TaskOutcome",
           "execute_task", "make_executor"]

log = logging.getLogger(__name__)

THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "NUMEXPR_NUM_THREADS": "1", "OPENCV_FOR_THREADS_NUM": "1"}


class ExecutorError(PosekitError):
    """The execution engine itself failed: an unreachable cluster, a pool that cannot start."""


@dataclass(frozen=True)
class Task:
    """One unit of work: ``fn(**kwargs)`` where ``fn`` is ``"package.module:function"``.

    ``key`` is unique within the batch and safe as a file name (it names the stored result);
    ``label`` says in messages what the task works on (usually its input file); ``cost`` is
    the expected run time when known (:mod:`posekit.batch.history`): the executor starts the
    most expensive tasks first, so a long one does not run alone at the end.
    """

    key: str
    fn: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    label: str = ""
    cost: float | None = None

    def __post_init__(self) -> None:
        if not self.key or any(c in self.key for c in "/\\\0") or self.key.startswith("."):
            raise ConfigError(f"task key {self.key!r} must be a non-empty file name (no '/', no leading '.')")
        if ":" not in self.fn:
            raise ConfigError(f"task {self.key}: fn must be 'module:function', got {self.fn!r}")


@dataclass
class TaskOutcome:
    """What became of a task: its value, or the error of its last attempt."""

    task: Task
    value: Any = None
    error: str | None = None
    attempts: int = 0
    seconds: float = 0.0
    worker: str = ""

    @property
    def ok(self) -> bool:
        return self.error is None


@dataclass
class BatchStatus:
    """Counts for progress displays."""

    total: int
    done: int = 0
    running: int = 0
    failed: int = 0
    retried: int = 0
    resumed: int = 0


def resolve_function(ref: str) -> Callable[..., Any]:
    module, _, name = ref.partition(":")
    fn = getattr(importlib.import_module(module), name, None)
    if not callable(fn):
        raise ConfigError(f"{ref}: module {module} has no function {name}")
    return fn


def _resolve_shared(value: Any) -> Any:
    """Values shared through Ray's object store arrive as references; fetch them."""
    if type(value).__name__ == "ObjectRef" and type(value).__module__.startswith("ray"):
        import ray

        return ray.get(value)
    return value


def execute_task(fn: str, kwargs: dict[str, Any]) -> dict[str, Any]:
    """Run one task in a worker; never raises: errors come back as data.

    Returns ``{"value", "error", "input_error", "seconds", "worker"}``; ``input_error`` is true
    for a :class:`PosekitError` (deterministic, not worth retrying).
    """
    for k, v in THREAD_ENV.items():
        os.environ.setdefault(k, v)
    t0 = time.perf_counter()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    try:
        value = resolve_function(fn)(**{k: _resolve_shared(v) for k, v in kwargs.items()})
        return {"value": value, "error": None, "input_error": False, "seconds": time.perf_counter() - t0,
                "worker": worker}
    except PosekitError as exc:
        return {"value": None, "error": clip_message(f"{type(exc).__name__}: {exc}"), "input_error": True,
                "seconds": time.perf_counter() - t0, "worker": worker}
    except Exception as exc:  # noqa: BLE001 - the worker boundary: any failure of the work function is data
        tb = traceback.format_exc(limit=6)
        return {"value": None, "error": clip_message(f"{type(exc).__name__}: {exc}") + f"\n{tb}", "input_error": False,
                "seconds": time.perf_counter() - t0, "worker": worker}


class Executor(ABC):
    """Runs tasks with bounded retries; subclasses provide the engine.

    Use as a context manager; :meth:`run` yields one :class:`TaskOutcome` per task, in the order
    they finish.
    """

    name = "abstract"
    workers: int = 1

    # engine primitives ---------------------------------------------------------------------
    @abstractmethod
    def _submit(self, task: Task) -> Any:
        """Start ``task``; return a handle."""

    @abstractmethod
    def _wait(self, handles: list[Any], timeout: float) -> list[tuple[Any, dict[str, Any] | None, str | None]]:
        """Wait until at least one handle finished (or ``timeout``); return ``(handle, result, crash)``
        for each finished one: ``result`` from :func:`execute_task`, or ``crash`` (the worker died)."""

    def _restart(self) -> None:
        """Called after a worker crash, before new submissions (pools that break rebuild here)."""

    def put(self, value: Any) -> Any:
        """Share a large read-only value with the tasks; returns what to pass as a task argument."""
        return value

    def close(self) -> None:
        """Release the engine."""

    def __enter__(self) -> Executor:  # noqa: PYI034
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        if exc_type is not None and issubclass(exc_type, KeyboardInterrupt):
            self.abort()
        self.close()

    def abort(self) -> None:
        """Stop the tasks in flight now (Ctrl-C); finished results are already stored."""

    # the loop --------------------------------------------------------------------------------
    def run(self, tasks: Sequence[Task], *, retries: int = 2,
            on_update: Callable[[BatchStatus], None] | None = None) -> Iterator[TaskOutcome]:
        """Run ``tasks`` (at most :attr:`workers` at a time) and yield their outcomes as they end."""
        if retries < 0:
            raise ConfigError(f"retries must be >= 0, got {retries}")
        keys = [t.key for t in tasks]
        if len(set(keys)) != len(keys):
            dup = sorted({k for k in keys if keys.count(k) > 1})
            raise ConfigError(f"task keys must be unique; repeated: {dup[:5]}")
        status = BatchStatus(total=len(tasks))
        # longest first when costs are known (tasks of unknown cost first of all: they may be
        # long too); otherwise in the given order.  Outcomes are yielded as they finish anyway.
        order = sorted(tasks, key=lambda t: -(t.cost if t.cost is not None else float("inf"))) \
            if any(t.cost is not None for t in tasks) else list(tasks)
        queue = list(reversed(order))
        attempts: dict[str, int] = {}
        started: dict[str, float] = {}
        inflight: dict[Any, Task] = {}

        def notify() -> None:
            status.running = len(inflight)
            if on_update is not None:
                on_update(status)

        notify()
        while queue or inflight:
            while queue and len(inflight) < self.workers:
                task = queue.pop()
                attempts[task.key] = attempts.get(task.key, 0) + 1
                started.setdefault(task.key, time.perf_counter())
                inflight[self._submit(task)] = task
            notify()
            finished = self._wait(list(inflight), timeout=0.5)
            crashed = False
            for handle, result, crash in finished:
                task = inflight.pop(handle)
                n = attempts[task.key]
                if crash is not None:
                    crashed = True
                    error, input_error, seconds, worker = f"worker died: {crash}", False, 0.0, ""
                else:
                    assert result is not None
                    error, input_error = result["error"], result["input_error"]
                    seconds, worker = result["seconds"], result["worker"]
                if error is None:
                    status.done += 1
                    yield TaskOutcome(task, result["value"], None, n, seconds, worker)
                elif not input_error and n <= retries:
                    status.retried += 1
                    log.warning("task %s (%s) failed on attempt %d/%d, retrying: %s", task.key,
                                task.label or task.fn, n, retries + 1, error.splitlines()[0])
                    queue.append(task)
                else:
                    status.failed += 1
                    yield TaskOutcome(task, None, error, n, time.perf_counter() - started[task.key], worker)
            if crashed:
                self._restart()
            notify()


# ---------------------------------------------------------------------------------------------
#: How often (s) a local worker checks that the process that started it is still alive.
PARENT_CHECK_S = 0.5


def _init_local_worker(parent_pid: int | None = None) -> None:
    """Worker set-up: one thread per BLAS; Ctrl-C ignored (the terminal sends it to the whole
    process group: the parent stops the pool, and a worker's own ``KeyboardInterrupt`` traceback
    would only clutter the screen); exit when the parent dies (SIGKILL leaves no orphans at work)."""
    for k, v in THREAD_ENV.items():
        os.environ[k] = v
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent_pid is not None:
        threading.Thread(target=_exit_with_parent, args=(parent_pid,), name="posekit-parent-watch",
                         daemon=True).start()


def _exit_with_parent(parent_pid: int) -> None:
    """End this worker at once when its parent is gone (re-parented: ``getppid`` changes)."""
    while os.getppid() == parent_pid:
        time.sleep(PARENT_CHECK_S)
    os._exit(1)


@contextlib.contextmanager
def _thread_env() -> Iterator[None]:
    """``THREAD_ENV`` in this process's environment while worker processes are launched.

    A ``spawn`` worker imports the main module (and with it numpy and its BLAS) before any pool
    initializer runs, so the thread limits must already be in the environment it starts with;
    without them two workers on two cores run four BLAS threads and go slower than one.
    """
    saved = {k: os.environ.get(k) for k in THREAD_ENV}
    os.environ.update(THREAD_ENV)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class LocalExecutor(Executor):
    """A pool of ``workers`` processes on this machine (``spawn`` start: no state is inherited).

    A worker that dies (killed, out of memory) breaks a :class:`concurrent.futures.ProcessPoolExecutor`
    for every task in flight; the pool is rebuilt and those tasks are retried like any failure.
    """

    name = "local"

    def __init__(self, workers: int | None = None) -> None:
        n = workers if workers is not None else (os.cpu_count() or 1)
        if n < 1:
            raise ConfigError(f"--workers must be >= 1, got {n}")
        self.workers = n
        self._pool: ProcessPoolExecutor | None = None
        self._start()

    def _start(self) -> None:
        import multiprocessing

        self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                                         initializer=_init_local_worker, initargs=(os.getpid(),))

    def _submit(self, task: Task) -> Any:
        assert self._pool is not None
        with _thread_env():  # the pool starts its processes on demand, inside submit
            return self._pool.submit(execute_task, task.fn, task.kwargs)

    def _wait(self, handles, timeout):
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        done, _ = wait(handles, timeout=timeout, return_when=FIRST_COMPLETED)
        if any(isinstance(f.exception(), BrokenProcessPool) for f in done):
            # a dead worker breaks the whole pool: every task in flight comes back as crashed
            wait(handles, timeout=10.0)
            return [(f, None, "a worker process terminated abruptly") for f in handles]
        out: list[tuple[Any, Any, str | None]] = []
        for fut in done:
            try:
                out.append((fut, fut.result(), None))
            except Exception as exc:  # noqa: BLE001 - the engine failed to deliver (e.g. an unpicklable result)
                out.append((fut, None, f"{type(exc).__name__}: {exc}"))
        return out

    def _restart(self) -> None:
        log.warning("a worker process died; restarting the local pool")
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
        self._start()

    def abort(self) -> None:
        if self._pool is not None:
            for proc in list(getattr(self._pool, "_processes", {}).values()):
                proc.terminate()
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class InlineExecutor(Executor):
    """Runs each task in this process, one at a time: for debugging (a debugger and prints see
    the task) and for a batch nested inside another batch's task (a sweep trial)."""

    name = "inline"

    def __init__(self) -> None:
        self.workers = 1

    class _Done:
        def __init__(self, result: dict[str, Any]) -> None:
            self.result = result

    def _submit(self, task: Task) -> Any:
        return InlineExecutor._Done(execute_task(task.fn, task.kwargs))

    def _wait(self, handles, timeout):
        return [(h, h.result, None) for h in handles]


def make_executor(kind: str = "local", *, workers: int | None = None, address: str | None = None) -> Executor:
    """``local`` (process pool) or ``ray`` (``address``: ``auto``, ``HOST:PORT``, ``ray://…``, or
    ``None`` for ``RAY_ADDRESS`` / a new local cluster)."""
    if kind == "inline":
        return InlineExecutor()
    if kind == "local":
        if address:
            raise ConfigError("--address is for --executor ray; the local executor runs on this machine")
        return LocalExecutor(workers)
    if kind == "ray":
        from posekit.batch.ray_executor import RayExecutor

        return RayExecutor(address=address, workers=workers)
    raise ConfigError(f"unknown executor {kind!r}; choose local, ray or inline")
