"""The Ray backend of :mod:`nvs_envs.pool`: the same :class:`~nvs_envs.pool.Pool` on Ray actors.

Each actor builds its worker from the pickled :class:`~nvs_envs.pool.WorkerSpec` (after pinning
its math libraries to one thread) and holds one job at a time, so the driver knows which job a
dead actor held: the actor is replaced and the job resubmitted, and a job that kills its actor
``max_deaths`` times ends the run with :class:`~nvs_envs.pool.WorkerDiedError` naming it (or
becomes ``on_lost(job, None)``). Results come back in job order, as with the local pools.
Ray is imported only here, so the local backend needs no Ray.
"""

from __future__ import annotations

import os
import pickle
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

from nvs_envs.pool import (
    JOBS_PER_WORKER, MAX_JOB_DEATHS, MAX_START_FAILURES, STOP_TIMEOUT_S, ClosingPool, RemoteTraceback, WorkerSpec,
    _close_worker, _Map, single_thread_workers,
)

RAY_EXTRA = "pip install 'nvs-desk[ray]'"
WAIT_S = 5.0  # the longest the driver waits for a result before looking again


def import_ray() -> Any:
    """The ``ray`` module, or an ImportError that names the extra to install."""
    try:
        import ray
    except ImportError as exc:
        raise ImportError(f"the ray backend needs Ray, which is not installed: {RAY_EXTRA}") from exc
    return ray


class _Actor:
    """A worker as a Ray actor; the spec arrives pickled so that its imports follow the thread pinning."""

    def __init__(self, spec_bytes: bytes) -> None:
        single_thread_workers()
        self.worker = pickle.loads(spec_bytes).build()

    def ready(self) -> int:
        return os.getpid()

    def run(self, job: Any) -> Any:
        return self.worker(job)

    def close(self) -> None:
        _close_worker(self.worker)


@dataclass
class _Slot:
    actor: Any  # the actor handle
    ready: Any  # the ref of its ready() call, resolved once the worker is built; None after that
    job: tuple[int, Any] | None = None  # (position in the map, job) it is running
    ref: Any = None  # the ref of that job's result


class RayPool(ClosingPool):
    """``workers`` Ray actors (one CPU each) on the cluster at ``address``; see the module docstring.

    Ray is started on the first map (``ray.init(address=address)``; None: a new local instance,
    even where a cluster runs: ``"auto"`` joins that) unless it already is, and shut down on
    :meth:`close` if it was started here. ``label`` and ``on_lost`` are as for
    :class:`~nvs_envs.pool.ProcessPool` (an actor has no exit code: ``on_lost`` gets None).
    A job goes to an actor only once it is built, so a death while starting is told apart.
    """

    def __init__(self, spec: WorkerSpec, workers: int, *, address: str | None = None,
                 max_deaths: int = MAX_JOB_DEATHS, on_lost: Callable[[Any, int | None], Any] | None = None,
                 label: Callable[[Any], str] = repr) -> None:
        if workers < 1:
            raise ValueError(f"a Ray pool needs at least 1 worker, got {workers}")
        self.ray = import_ray()
        self.workers, self.max_deaths, self.on_lost, self.label = int(workers), int(max_deaths), on_lost, label
        self.address = address
        self._owns_ray = False
        self._actor_cls = self.ray.remote(_Actor).options(num_cpus=1, max_restarts=0, max_task_retries=0)
        self._spec_bytes = pickle.dumps(spec)
        self._slots: list[_Slot] = []
        self._start_failures = 0

    def _connect(self) -> None:
        """Start or join Ray, on the first map: making a pool is cheap and cannot fail on the cluster."""
        if not self.ray.is_initialized():
            self.ray.init(address=self.address or "local", **({} if self.address else {"include_dashboard": False}))
            self._owns_ray = True

    def map_ordered(self, jobs: Iterable[Any]) -> Iterator[Any]:
        self._connect()
        state = _Map(iter(jobs), JOBS_PER_WORKER * self.workers)
        try:
            while True:
                yield from state.next_results()
                if state.finished:
                    return
                busy = sum(s.job is not None for s in self._slots)
                while len(self._slots) < min(self.workers, busy + len(state.queued)):
                    actor = self._actor_cls.remote(self._spec_bytes)
                    self._slots.append(_Slot(actor, actor.ready.remote()))
                for s in self._slots:
                    if s.ready is None and s.job is None and state.queued:
                        s.job = state.queued.popleft()
                        s.ref = s.actor.run.remote(s.job[1])
                refs = [r for r in (s.ref if s.ready is None else s.ready for s in self._slots) if r is not None]
                done, _ = self.ray.wait(refs, num_returns=1, timeout=WAIT_S)
                if done:
                    done, _ = self.ray.wait(refs, num_returns=len(refs), timeout=0)
                self._collect(state, set(done))
        finally:
            for s in [s for s in self._slots if s.job is not None]:  # running jobs nobody will read
                self._slots.remove(s)
                self.ray.kill(s.actor, no_restart=True)

    def _collect(self, state: _Map, done: set[Any]) -> None:
        """Take the finished results; replace the dead actors, resubmitting (or giving up on) their jobs."""
        exceptions = self.ray.exceptions
        for s in [s for s in self._slots if s.ready in done]:
            try:
                self.ray.get(s.ready)
            except exceptions.RayError as err:  # it died building the worker
                self._slots.remove(s)
                self.ray.kill(s.actor, no_restart=True)
                self._start_failures += 1
                if self._start_failures >= MAX_START_FAILURES:
                    raise RuntimeError(f"{self._start_failures} Ray actors died while starting "
                                       f"(last: {_first_line(err)})") from err
                continue
            s.ready = None
        for s in [s for s in self._slots if s.ref is not None and s.ref in done]:
            try:
                result = self.ray.get(s.ref)
            except exceptions.RayActorError as err:
                self._replace(s, state, err)
                continue
            except exceptions.RayTaskError as err:
                cause = getattr(err, "cause", None)
                raise (cause if isinstance(cause, BaseException) else err) from RemoteTraceback(str(err))
            state.done[s.job[0]] = result
            s.job, s.ref = None, None

    def _replace(self, s: _Slot, state: _Map, err: Exception) -> None:
        self._slots.remove(s)
        self.ray.kill(s.actor, no_restart=True)
        state.lost(s.job, self.max_deaths, self.on_lost, None,
                   f"{self.label(s.job[1])} killed its Ray actor {self.max_deaths} times (last: {_first_line(err)})")

    def close(self) -> None:
        closing = [s.actor.close.remote() for s in self._slots]
        if closing:
            self.ray.wait(closing, num_returns=len(closing), timeout=STOP_TIMEOUT_S)
        for s in self._slots:
            self.ray.kill(s.actor, no_restart=True)
        self._slots.clear()
        if self._owns_ray and self.ray.is_initialized():
            self.ray.shutdown()
            self._owns_ray = False


def _first_line(err: BaseException) -> str:
    """The first line of Ray's (long) message for ``err``."""
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__
