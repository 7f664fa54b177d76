"""Where trials run: one interface, a serial, a process-pool and a Ray implementation.

:class:`Executor` maps a picklable job function over jobs and yields results as they finish
(not in job order: callers that store results as they come, and so lose nothing on an
interruption, want them early). Results must not depend on the executor: every trial draws its
randomness from its own ``(seed, trial)`` (:func:`contact_skills.runtime.trials.trial_rng`).

Process start method: ``fork`` is fast and needs no re-import of ``__main__`` (so it works from
``python -c`` and notebooks), but forking a process whose torch has started its thread pools can
deadlock the children; once torch is imported the pool uses ``forkserver`` instead.

The Ray executor (:class:`contact_skills.runtime.ray_executor.RayExecutor`, the optional ``ray``
extra) runs the jobs as tasks on a Ray cluster; :func:`contact_skills.runtime.engines.make_executor`
builds any of them by name. An executor holding resources (a local Ray instance) releases them on
:meth:`Executor.close`, or at the end of a ``with`` block.

CPU-seconds: :class:`MeteredExecutor` wraps any executor and counts the CPU time its jobs take in
the processes that run them (each job reports its own ``time.process_time()`` delta), so that a
caller can add it to its own and predict the time of the same work on ``N`` cores
(:class:`CpuUse`). The wall time of a run on this machine says little about a cluster's. Work a
resumed run takes from the store instead of running it (trials an earlier invocation ran) is
counted apart, from the CPU-seconds stored with it (:func:`count_reused`), so that the prediction
is that of the whole piece, not of what this invocation happened to redo.
"""

from __future__ import annotations

import abc
import contextlib
import os
import signal
import socket
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor as _Pool
from concurrent.futures import as_completed
from dataclasses import dataclass
from typing import Generic, TypeVar

__all__ = ["CpuUse", "Executor", "MeteredExecutor", "ProcessExecutor",
           "SerialExecutor", "count_reused", "default_sigterm", "process_tree_cpu_seconds"]


J = TypeVar("J")
R = TypeVar("R")


class Executor(abc.ABC):
    """Runs jobs and yields their results as they finish."""

    @abc.abstractmethod
    def imap_unordered(self, fn: Callable[[J], R], jobs: Iterable[J]) -> Iterator[R]:
        """``fn(job)`` for every job, in completion order."""

    def close(self) -> None:  # noqa: B027 (an optional hook: no-op unless overridden)
        """Release what the executor holds (nothing, unless it says otherwise)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SerialExecutor(Executor):
    """Every job in this process, in order."""

    def imap_unordered(self, fn: Callable[[J], R], jobs: Iterable[J]) -> Iterator[R]:
        return map(fn, jobs)


class ProcessExecutor(Executor):
    """A pool of ``workers`` processes (start method: module docstring), started at the first
    call that needs it and kept until :meth:`close`, so that a run of many small calls (one per
    condition) pays the workers' start-up (imports, numba's cache, a policy's load) once. Its
    workers were forked before torch was loaded, or started by the forkserver after, and so are
    safe to keep when the caller loads torch later."""

    def __init__(self, workers: int) -> None:
        if workers < 1:
            raise ValueError(f"need at least one worker, got {workers}")
        self.workers = int(workers)
        self._pool: _Pool | None = None

    def close(self) -> None:
        """Shut the pool down (its workers exit); the next call starts a new one."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    @staticmethod
    def start_method() -> str:
        if os.name != "posix":
            return "spawn"
        return "forkserver" if "torch" in sys.modules else "fork"

    def imap_unordered(self, fn: Callable[[J], R], jobs: Iterable[J]) -> Iterator[R]:
        import multiprocessing as mp

        jobs = list(jobs)
        if len(jobs) <= 1:
            yield from map(fn, jobs)
            return
        if self._pool is None:
            ctx = mp.get_context(self.start_method())
            self._pool = _Pool(max_workers=self.workers, mp_context=ctx,
                               initializer=_ignore_sigint)
        futures = [self._pool.submit(_Interruptible(fn), job) for job in jobs]
        try:
            for f in as_completed(futures):
                yield f.result()
        finally:  # an error, an interruption or a caller that stopped early: leave nothing running
            for f in futures:
                f.cancel()  # what has not started
            if not all(f.done() for f in futures):
                self._end_workers()

    def _end_workers(self) -> None:
        """End the workers at once, their running jobs unfinished (as Ray's forced cancel does),
        so that Ctrl-C does not wait for the trials in flight and the queued ones behind them: a
        worker that gets its own SIGINT only ends its current job, then takes the next. The next
        call starts a new pool. Python 3.14's ``terminate_workers`` does this (and the shutdown);
        before it, the pool's own (private) ``_processes`` are the only handle on them."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        if hasattr(pool, "terminate_workers"):
            pool.terminate_workers()
            return
        for process in list((getattr(pool, "_processes", None) or {}).values()):
            process.terminate()
        pool.shutdown(wait=True, cancel_futures=True)


def process_tree_cpu_seconds() -> float:
    """CPU-seconds (user and system) of this process, all its threads, and of its children
    that have ended and been waited for: a training's learner and, once its vectorised
    environment's ``close`` has joined them, its environment processes."""
    import resource

    return sum(u.ru_utime + u.ru_stime for u in (resource.getrusage(resource.RUSAGE_SELF),
                                                 resource.getrusage(resource.RUSAGE_CHILDREN)))


def count_reused(executor: int | Executor, figures: Iterable[float | None]) -> None:
    """Tell ``executor``, if it is a :class:`MeteredExecutor`, of jobs whose results a caller took
    from the store instead of running them, with their stored CPU-seconds (``None``: not stored);
    any other executor (or a worker count) has nothing to count them in."""
    if isinstance(executor, MeteredExecutor):
        executor.count_reused(figures)


def default_sigterm() -> None:
    """Let SIGTERM end this process at once, whatever handler the process it was forked from had
    (a fork inherits them): for helper processes that their parent ends with ``terminate``."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _ignore_sigint() -> None:
    """A pool worker's start: Ctrl-C reaches the whole process group, and an idle worker has
    nothing to stop (its traceback would only clutter the terminal); the parent ends it, with
    SIGTERM at once (:meth:`ProcessExecutor._end_workers`, :func:`default_sigterm`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    default_sigterm()


@dataclass(frozen=True)
class _Interruptible(Generic[J, R]):
    """``fn`` run in a pool worker with Ctrl-C raising ``KeyboardInterrupt`` while it runs (a
    training job marks its run interrupted), ignored again after."""

    fn: Callable[[J], R]

    def __call__(self, job: J) -> R:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        try:
            return self.fn(job)
        finally:
            signal.signal(signal.SIGINT, signal.SIG_IGN)


def _process_id() -> str:
    """``host:pid`` of this process: a job's result says where it ran (a pid alone may repeat on
    another node of a cluster)."""
    return f"{socket.gethostname()}:{os.getpid()}"


@dataclass(frozen=True)
class _Timed(Generic[J, R]):
    """``fn`` that also reports the CPU-seconds it took and the process it ran in (picklable when
    ``fn`` is, so it runs wherever ``fn`` would)."""

    fn: Callable[[J], R]

    def __call__(self, job: J) -> tuple[R, float, str]:
        t0 = time.process_time()
        value = self.fn(job)
        return value, time.process_time() - t0, _process_id()


@dataclass
class CpuUse:
    """CPU-seconds of a piece of work run through a :class:`MeteredExecutor`
    (:meth:`MeteredExecutor.measure`).

    Attributes
    ----------
    own
        This process's CPU time over the piece (all its threads), the jobs it ran itself included.
    jobs
        CPU time of every job, wherever it ran.
    elsewhere
        CPU time of the jobs that ran in other processes (workers, Ray nodes).
    longest
        The longest job's CPU time (of those run and those reused): no number of cores
        finishes the piece sooner.
    n_jobs
        How many jobs ran.
    reused
        The stored CPU-seconds of jobs whose results were taken from the store instead of run
        (an earlier invocation ran them): not spent now, but part of the piece's work.
    n_reused
        How many jobs were reused.
    n_unknown
        How many of those had no stored CPU-seconds (stored before they were kept): ``reused``
        and the prediction leave them out, so with any the prediction is short.
    """

    own: float = 0.0
    jobs: float = 0.0
    elsewhere: float = 0.0
    longest: float = 0.0
    n_jobs: int = 0
    reused: float = 0.0
    n_reused: int = 0
    n_unknown: int = 0

    @property
    def total(self) -> float:
        """Every CPU-second the piece took: this process's and the other processes' jobs."""
        return self.own + self.elsewhere

    @property
    def serial(self) -> float:
        """The CPU time outside jobs (fits, training, storing): more cores do not shorten it."""
        return max(0.0, self.total - self.jobs)

    def predict(self, cores: int) -> float:
        """Wall seconds of the piece on ``cores`` cores, run from scratch, by Amdahl's rule: the
        serial part plus the jobs (those run now and the ``reused`` ones) shared out evenly, but
        no less than the longest job. It ignores the start-up of the workers, waits between
        dependent batches and the storing of reused results, so it is a lower estimate."""
        if cores < 1:
            raise ValueError(f"need at least one core, got {cores}")
        return self.serial + max((self.jobs + self.reused) / cores, self.longest)


class MeteredExecutor(Executor):
    """Another executor's jobs, counted: each job reports the CPU time it took in its own process
    (module docstring), added to every :meth:`measure` block open when its result arrives."""

    def __init__(self, inner: Executor) -> None:
        self.inner = inner
        self._open: list[CpuUse] = []
        self._here = _process_id()

    def imap_unordered(self, fn: Callable[[J], R], jobs: Iterable[J]) -> Iterator[R]:
        for value, seconds, where in self.inner.imap_unordered(_Timed(fn), jobs):
            for use in self._open:
                use.jobs += seconds
                use.elsewhere += 0.0 if where == self._here else seconds
                use.longest = max(use.longest, seconds)
                use.n_jobs += 1
            yield value

    def count_reused(self, figures: Iterable[float | None]) -> None:
        """Add jobs reused from the store, one stored CPU-seconds figure each (``None``: not
        stored), to every open :meth:`measure` block."""
        figures = list(figures)
        known = [float(f) for f in figures if f is not None]
        for use in self._open:
            use.reused += sum(known)
            use.longest = max([use.longest, *known])
            use.n_reused += len(figures)
            use.n_unknown += len(figures) - len(known)

    @contextlib.contextmanager
    def measure(self) -> Iterator[CpuUse]:
        """A :class:`CpuUse` that counts what runs until the block ends (blocks may nest)."""
        use = CpuUse()
        self._open.append(use)
        t0 = time.process_time()
        try:
            yield use
        finally:
            use.own = time.process_time() - t0
            self._open.remove(use)

    def close(self) -> None:
        """Close the wrapped executor."""
        self.inner.close()
