"""CPU accounting of :func:`~contact_skills.experiments.reproduction.reproduce`: each stage's
CPU-seconds (here, in the executor's workers and in the background trainings) as the report gives
them, with the stage's wall time predicted on :data:`PREDICT_CORES` cores."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

from contact_skills.runtime.background import Progress
from contact_skills.runtime.executor import CpuUse, MeteredExecutor

__all__ = ["PREDICT_CORES", "Timed", "background_cpu", "cpu_summary", "stage_timer"]

PREDICT_CORES = (1, 2, 8, 32)
"""Core counts the report predicts each stage's wall time for (:meth:`CpuUse.predict`)."""


def cpu_summary(use: CpuUse, beside: float = 0.0,
                beside_reused: Sequence[float | None] = (), chains: int = 1
                ) -> dict[str, float]:
    """A stage's CPU-seconds as the report gives them: in all (this process and the workers), in
    executor jobs (what more cores share), the longest job, the stored CPU-seconds of the trials
    reused from the store (and how many had none stored), and the predicted wall seconds of the
    stage from scratch on each of :data:`PREDICT_CORES` cores. ``beside``: the CPU-seconds of the
    trainings that ran beside it
    (:class:`~contact_skills.experiments.background_trainings.BackgroundTraining`), counted as
    ``chains`` more jobs (the trainings run at once, each chain an equal share), with
    ``beside_reused`` the stored CPU-seconds of the trainings it took from the store
    (:attr:`~contact_skills.experiments.background_trainings.BackgroundTraining.reused`), a part of
    them."""
    if beside or beside_reused:
        known = [float(f) for f in beside_reused if f is not None]
        use = replace(use, jobs=use.jobs + beside, elsewhere=use.elsewhere + beside,
                      longest=max(use.longest, (beside + sum(known)) / chains),
                      n_jobs=use.n_jobs + chains,
                      reused=use.reused + sum(known), n_reused=use.n_reused + len(beside_reused),
                      n_unknown=use.n_unknown + len(beside_reused) - len(known))
    return {"cpu_seconds": use.total, "job_seconds": use.jobs, "serial_seconds": use.serial,
            "longest_job": use.longest, "jobs": use.n_jobs, "reused_seconds": use.reused,
            "reused_jobs": use.n_reused, "unknown_jobs": use.n_unknown,
            "predicted": {str(n): use.predict(n) for n in PREDICT_CORES}}


def background_cpu(seconds: float, reused: Sequence[float | None] = (),
                   chains: int = 1) -> dict[str, float]:
    """The report's CPU entry of
    :class:`~contact_skills.experiments.background_trainings.BackgroundTraining`: ``chains`` serial
    chains of trainings (those run at once), its prediction on ``n`` cores the CPU-seconds spent
    now plus those stored with the trainings it reused, shared by ``min(chains, n)`` (the
    trainings taken as alike: a lower estimate)."""
    known = [float(f) for f in reused if f is not None]
    whole = seconds + sum(known)
    return {"cpu_seconds": seconds, "job_seconds": 0.0, "serial_seconds": seconds,
            "longest_job": whole / chains, "jobs": 0, "reused_seconds": sum(known),
            "reused_jobs": len(reused), "unknown_jobs": len(reused) - len(known),
            "predicted": {str(n): whole / min(chains, n) for n in PREDICT_CORES}}


Timed = Callable[[str, Callable[[], Any]], Any]
"""``timed(name, fn)``: ``fn()`` run as the stage ``name`` (:func:`stage_timer`)."""


def stage_timer(progress: Progress, engine: MeteredExecutor, timings: dict[str, float],
                cpu: dict[str, dict[str, float]]) -> Timed:
    """The stage runner of ``reproduce`` and of the studies: it announces each stage to
    ``progress`` (the ``"stage: "`` events the stage bars group by), keeps its wall seconds in
    ``timings`` and its CPU-seconds, here and in ``engine``'s workers, in ``cpu``
    (:func:`cpu_summary`)."""
    def timed(name: str, fn: Callable[[], Any]) -> Any:
        t0 = time.perf_counter()
        progress(f"stage: {name}", 0, 1)
        with engine.measure() as use:
            value = fn()
        timings[name] = time.perf_counter() - t0
        cpu[name] = cpu_summary(use)
        progress(f"stage: {name}", 1, 1)
        return value

    return timed
