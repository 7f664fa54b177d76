"""Executors by name: :func:`make_executor` builds the process pool or the Ray executor.

Kept apart from :mod:`.executor` (the interface and the local executors) so that the Ray
executor, which subclasses that interface, and the factory that chooses it import in one
direction only.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from contact_skills.runtime.executor import Executor, ProcessExecutor, SerialExecutor

__all__ = ["ENGINES", "executor_for", "make_executor"]

ENGINES = ("processes", "ray")
"""The names :func:`make_executor` knows: local worker processes, or Ray tasks."""


@contextlib.contextmanager
def executor_for(workers: int | Executor = 1) -> Iterator[Executor]:
    """:func:`make_executor` of ``workers`` for a ``with`` block, closed at its end only if it
    was made here: a caller's own executor (its pool kept for the next call) stays open."""
    executor = make_executor(workers)
    try:
        yield executor
    finally:
        if executor is not workers:
            executor.close()


def make_executor(workers: int | Executor = 1, *, engine: str = "processes",
                  address: str | None = None) -> Executor:
    """An executor by name, or ``workers`` itself if it is one.

    ``engine="processes"``: ``workers`` processes (1: serial, in this process). ``engine="ray"``:
    Ray tasks on the cluster at ``address``, or without one on a local Ray instance of
    ``workers`` CPUs (with an address the cluster's nodes say how many CPUs there are).
    """
    if isinstance(workers, Executor):
        return workers
    if int(workers) < 1:
        raise ValueError(f"need workers >= 1, got {workers}")
    if engine not in ENGINES:
        raise ValueError(f"unknown executor {engine!r}; choose one of {', '.join(ENGINES)}")
    if engine == "ray":
        from contact_skills.runtime.ray_executor import RayExecutor

        return RayExecutor(address, num_cpus=None if address is not None else int(workers))
    if address is not None:
        raise ValueError(f"a Ray address ({address}) needs the Ray executor")
    return SerialExecutor() if int(workers) == 1 else ProcessExecutor(int(workers))
