"""Worker pools shared by the chain evaluation, the per-task protocol, collection and rendering.

A :class:`WorkerSpec` names how to build a worker (a callable object: ``worker(job) -> result``,
with an optional ``close()``); a :class:`Pool` runs jobs on such workers and yields the results
in job order, so what a caller writes does not depend on the number of workers.
:class:`InProcessPool` runs them here; :class:`ProcessPool` in ``spawn``-ed processes that
pin their math libraries to one thread, exit when the parent dies, and get one job at a time,
so the parent always knows which job each holds: a worker that dies mid-job is replaced and
its job rerun (jobs are deterministic, so nothing is lost or counted twice), and a job that
kills its worker ``max_deaths`` times ends the run with :class:`WorkerDiedError` naming it
(or becomes ``on_lost(job, exitcode)``, e.g. a failed record). :class:`nvs_envs.ray_pool.RayPool`
implements the same protocol on Ray actors; :func:`make_pool` picks one by :class:`Backend`.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import pickle
import threading
import time
import traceback
from collections import Counter, deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from typing import Any, Protocol, Self

MAX_JOB_DEATHS = 3  # a job that kills its worker this often ends the run
MAX_START_FAILURES = 3  # workers dying before they are ready: the set-up itself is broken
JOBS_PER_WORKER = 2  # jobs issued but not yet yielded, per worker: bounds the results held back for order
THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "LP_NUM_THREADS")
STOP_TIMEOUT_S = 10.0  # a stopping worker gets this long to finish before it is terminated
BACKENDS = ("local", "ray")


class WorkerDiedError(RuntimeError):
    """A job killed its worker process ``max_deaths`` times."""


class RemoteTraceback(Exception):
    """The traceback of an exception raised in a worker process (the ``__cause__`` of the re-raise)."""

    def __str__(self) -> str:
        return f"\n{self.args[0]}"


@dataclass(frozen=True)
class WorkerSpec:
    """How to build a worker: ``factory(*args)``, a module-level callable so spawned processes can import it."""

    factory: Callable[..., Callable[[Any], Any]]
    args: tuple[Any, ...] = ()

    def build(self) -> Callable[[Any], Any]:
        return self.factory(*self.args)


@dataclass(frozen=True)
class Backend:
    """Where the workers run: ``local`` processes, or ``ray`` actors on the cluster at ``address``
    (None: a Ray instance started for the run). Results do not depend on it."""

    name: str = "local"
    address: str | None = None

    def __post_init__(self) -> None:
        if self.name not in BACKENDS:
            raise ValueError(f"unknown backend {self.name!r}; valid: {', '.join(BACKENDS)}")
        if self.address is not None and self.name != "ray":
            raise ValueError(f"an address is for the ray backend, not {self.name!r}")


def add_backend_arguments(parser: argparse.ArgumentParser) -> None:
    """``--backend`` and ``--address``, the same in every command that runs a pool."""
    parser.add_argument("--backend", default="local", choices=BACKENDS,
                        help="local: worker processes here; ray: Ray actors (needs nvs-desk[ray]) (default: local)")
    parser.add_argument("--address", default=None,
                        help="ray backend: the cluster to join, e.g. 127.0.0.1:6379 from `ray start --head` "
                             "or auto for the one on this machine (default: start a Ray instance for the run)")


def backend_from(args: argparse.Namespace) -> Backend:
    """The :class:`Backend` of parsed ``--backend`` / ``--address`` (ValueError for an address without ray)."""
    return Backend(args.backend, args.address)


class Pool(Protocol):
    """Runs jobs on workers built from one :class:`WorkerSpec`; results come back in job order."""

    def map_ordered(self, jobs: Iterable[Any]) -> Iterator[Any]:
        """The result of each job, in job order; ``jobs`` is drawn lazily, only as workers have room."""
        ...

    def close(self) -> None:
        """Stop the workers (closing each that has ``close()``)."""
        ...

    def __enter__(self) -> Pool: ...

    def __exit__(self, *exc: object) -> None: ...


def single_thread_workers() -> None:
    """One math-library thread per worker process (unless the user set their own): several
    multi-threaded workers on few cores thrash. Call before the agent first imports torch."""
    for var in THREAD_VARS:
        os.environ.setdefault(var, "1")


def _close_worker(worker: Any) -> None:
    close = getattr(worker, "close", None)
    if close is not None:
        close()


class ClosingPool:
    """A pool's context manager: ``with`` closes it (its workers, its Ray instance) however it ends."""

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class InProcessPool(ClosingPool):
    """Runs the jobs one after the other in this process (no protection against a crash)."""

    def __init__(self, spec: WorkerSpec) -> None:
        self.spec = spec
        self._worker: Callable[[Any], Any] | None = None

    def map_ordered(self, jobs: Iterable[Any]) -> Iterator[Any]:
        for job in jobs:
            if self._worker is None:
                self._worker = self.spec.build()
            yield self._worker(job)

    def close(self) -> None:
        if self._worker is not None:
            _close_worker(self._worker)
            self._worker = None


def _watch_parent(parent: int) -> None:
    """Exit this process once ``parent`` is gone: a killed run must not leave workers behind."""
    while os.getppid() == parent:
        time.sleep(1.0)
    os._exit(1)


def _portable(exc: BaseException) -> BaseException:
    """``exc`` if it survives pickling, else a RuntimeError with its type and message."""
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:  # noqa: BLE001 - any exception may fail to pickle
        return RuntimeError(f"{type(exc).__name__}: {exc}")


def _worker_main(spec_bytes: bytes, parent: int, conn: Connection) -> None:
    """A worker process: pin threads, watch the parent, build the worker, then run the jobs sent.

    The spec arrives pickled so that its modules (an agent's torch, say) are imported only
    after the thread pinning.
    """
    single_thread_workers()
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    try:
        worker = pickle.loads(spec_bytes).build()
    except BaseException as exc:  # noqa: BLE001 - reported to the parent, which raises it
        conn.send(("error", (_portable(exc), traceback.format_exc())))
        return
    conn.send(("ready", None))
    while True:
        try:
            job = conn.recv()
        except EOFError:
            break
        if job is None:
            break
        try:
            result = worker(job)
        except BaseException as exc:  # noqa: BLE001
            conn.send(("error", (_portable(exc), traceback.format_exc())))
            return
        conn.send(("done", result))
    _close_worker(worker)


@dataclass
class _Process:
    proc: mp.process.BaseProcess
    conn: Connection
    ready: bool = False
    job: tuple[int, Any] | None = None  # (position in the map, job) it is running


@dataclass
class _Map:
    """The bookkeeping of one map_ordered call, whatever the backend: jobs issued at most ``ahead``
    of the next result, results handed out in job order, and the deaths of each job."""

    source: Iterator[Any]
    ahead: int
    queued: deque[tuple[int, Any]] = field(default_factory=deque)  # issued, waiting for a worker
    done: dict[int, Any] = field(default_factory=dict)  # finished, waiting for the earlier ones
    deaths: Counter[int] = field(default_factory=Counter)
    issued: int = 0
    next_out: int = 0
    exhausted: bool = False

    def next_results(self) -> Iterator[Any]:
        """The finished results that come next in job order; then queue more jobs."""
        while self.next_out in self.done:
            yield self.done.pop(self.next_out)
            self.next_out += 1
        while not self.exhausted and self.issued - self.next_out < self.ahead:
            try:
                self.queued.append((self.issued, next(self.source)))
                self.issued += 1
            except StopIteration:
                self.exhausted = True

    @property
    def finished(self) -> bool:
        return self.exhausted and self.next_out == self.issued

    def lost(self, job: tuple[int, Any], max_deaths: int, on_lost: Callable[[Any, Any], Any] | None,
             cause: Any, message: str) -> None:
        """A worker died running ``job``: queue it again, or after ``max_deaths`` deaths take
        ``on_lost(job, cause)`` as its result, or raise WorkerDiedError(message)."""
        position, payload = job
        self.deaths[position] += 1
        if self.deaths[position] < max_deaths:
            self.queued.appendleft(job)
        elif on_lost is not None:
            self.done[position] = on_lost(payload, cause)
        else:
            raise WorkerDiedError(message)


class ProcessPool(ClosingPool):
    """``workers`` spawned processes; see the module docstring for what happens when one dies.

    ``label(job)`` names a job in errors; ``on_lost(job, exitcode)``, when given, is the result
    of a job that killed its worker ``max_deaths`` times instead of a :class:`WorkerDiedError`.
    """

    def __init__(self, spec: WorkerSpec, workers: int, *, max_deaths: int = MAX_JOB_DEATHS,
                 on_lost: Callable[[Any, int | None], Any] | None = None,
                 label: Callable[[Any], str] = repr) -> None:
        if workers < 1:
            raise ValueError(f"a process pool needs at least 1 worker, got {workers}")
        self.workers, self.max_deaths, self.on_lost, self.label = int(workers), int(max_deaths), on_lost, label
        self._spec_bytes = pickle.dumps(spec)
        self._ctx = mp.get_context("spawn")
        self._procs: list[_Process] = []
        self._start_failures = 0

    def map_ordered(self, jobs: Iterable[Any]) -> Iterator[Any]:
        state = _Map(iter(jobs), JOBS_PER_WORKER * self.workers)
        try:
            while True:
                yield from state.next_results()
                if state.finished:
                    return
                busy = sum(p.job is not None for p in self._procs)
                while len(self._procs) < min(self.workers, busy + len(state.queued)):
                    self._start()
                for p in self._procs:
                    if p.ready and p.job is None and state.queued:
                        p.job = state.queued.popleft()
                        p.conn.send(p.job[1])
                wait([p.conn for p in self._procs] + [p.proc.sentinel for p in self._procs], timeout=5.0)
                self._collect(state)
        finally:
            for p in [p for p in self._procs if p.job is not None]:  # running jobs nobody will read
                self._procs.remove(p)
                p.proc.terminate()
                p.proc.join()
                p.conn.close()

    def _start(self) -> None:
        parent, child = self._ctx.Pipe()
        proc = self._ctx.Process(target=_worker_main, args=(self._spec_bytes, os.getpid(), child), daemon=True)
        proc.start()
        child.close()
        self._procs.append(_Process(proc, parent))

    def _collect(self, state: _Map) -> None:
        """Take the workers' messages; replace the dead ones, requeueing (or giving up on) their jobs."""
        for p in list(self._procs):
            for kind, payload in self._messages(p):
                if kind == "error":
                    exc, tb = payload
                    raise exc from RemoteTraceback(tb)
                if kind == "ready":
                    p.ready = True
                else:
                    state.done[p.job[0]] = payload
                    p.job = None
            if p.proc.is_alive():
                continue
            p.proc.join()
            self._procs.remove(p)
            p.conn.close()
            code = p.proc.exitcode
            if not p.ready:
                self._start_failures += 1
                if self._start_failures >= MAX_START_FAILURES:
                    raise RuntimeError(f"{self._start_failures} worker processes died while starting "
                                       f"(last exit code {code})")
            if p.job is not None:
                state.lost(p.job, self.max_deaths, self.on_lost, code,
                           f"{self.label(p.job[1])} killed its worker process {self.max_deaths} times "
                           f"(last exit code {code})")

    @staticmethod
    def _messages(p: _Process) -> list[tuple[str, Any]]:
        """What ``p`` has sent so far (a pipe broken by its death ends the list)."""
        messages = []
        try:
            while p.conn.poll():
                messages.append(p.conn.recv())
        except (EOFError, OSError):
            pass
        return messages

    def close(self) -> None:
        for p in self._procs:
            try:
                p.conn.send(None)
            except (OSError, ValueError):
                pass
        for p in self._procs:
            p.proc.join(timeout=STOP_TIMEOUT_S)
            if p.proc.is_alive():
                p.proc.terminate()
                p.proc.join()
            p.conn.close()
        self._procs.clear()


def make_pool(spec: WorkerSpec, workers: int, backend: Backend = Backend(), *, in_process: bool = False,
              max_deaths: int = MAX_JOB_DEATHS, on_lost: Callable[[Any, int | None], Any] | None = None,
              label: Callable[[Any], str] = repr) -> Pool:
    """The pool of ``backend``: an :class:`InProcessPool` where ``in_process`` (local backend
    only; Ray always runs jobs in actors), else ``workers`` processes or Ray actors."""
    if backend.name == "ray":
        from nvs_envs.ray_pool import RayPool

        return RayPool(spec, workers, address=backend.address, max_deaths=max_deaths, on_lost=on_lost, label=label)
    if in_process:
        return InProcessPool(spec)
    return ProcessPool(spec, workers, max_deaths=max_deaths, on_lost=on_lost, label=label)
