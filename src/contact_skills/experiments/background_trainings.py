"""The SAC trainings run beside the stages that do not need them (:class:`BackgroundTraining`):
in a process of their own (:class:`~contact_skills.runtime.background.BackgroundProcess`), or
as Ray tasks driven by a thread of this process
(:class:`~contact_skills.runtime.background.BackgroundThread`)."""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from contact_skills.experiments.dmps import sac_dmp
from contact_skills.experiments.ray_trainings import (
    TRAINING_CPUS,
    ray_job,
    store_ray_training,
    train_on_node,
)
from contact_skills.experiments.settings import BACKGROUND, Progress, SacVariant, Settings, quiet
from contact_skills.experiments.trainings import (
    TrainingPlan,
    find_run,
    plan_training,
    sac_trainings,
    trained_run,
)
from contact_skills.runtime.background import BackgroundProcess, BackgroundThread
from contact_skills.runtime.engines import make_executor
from contact_skills.runtime.executor import Executor, MeteredExecutor
from contact_skills.storage.store import Store

__all__ = ["BackgroundTraining"]


@dataclass(frozen=True)
class _Training:
    """One training of :func:`_train_all`, as a job: the store by path (a job opens its own
    connection, in whichever process runs it) and where its progress goes (a
    :class:`~contact_skills.runtime.background.QueueProgress`, so that a job in another process
    reports through it)."""

    db: str
    dmps: dict[str, Any]
    settings: Settings
    run_root: str
    task: str
    seed: int
    variant: SacVariant
    progress: Progress

    def run(self) -> None:
        with Store(self.db) as store:
            trained_run(store, self.dmps, self.settings, self.task, self.seed,
                        Path(self.run_root), variant=self.variant, progress=self.progress)


def _train_all(db: str, dmps: dict[str, Any], settings: Settings, run_root: str,
               progress: Progress) -> list[float | None]:
    """The work of :class:`BackgroundTraining`'s process: every training of
    :func:`~contact_skills.experiments.trainings.sac_trainings` to its end,
    ``settings.concurrent_trainings`` at a time (each in a process of its own; one: in this
    process, one after the other), each in a store connection of its own. Returns, per training
    whose run the store had already, the CPU-seconds stored with it (``None``: trained before
    they were kept)."""
    jobs = [_Training(db, dmps, settings, run_root, task, seed, variant, progress)
            for task, seed, variant in sac_trainings(settings)]
    with Store(db) as store:
        found = [find_run(store, j.task, sac_dmp(dmps, settings, j.task), settings, j.seed,
                          j.variant) for j in jobs]
    reused = [run["cpu_seconds"] for run in found if run is not None]
    with make_executor(settings.concurrent_trainings) as engine:
        for _ in engine.imap_unordered(_Training.run, jobs):
            pass
    return reused


def _in_background(progress: Progress) -> Progress:
    """``progress`` with every label prefixed by
    :data:`~contact_skills.experiments.settings.BACKGROUND`."""
    def report(label: str, done: int, total: int) -> None:
        progress(BACKGROUND + label, done, total)

    return report


class BackgroundTraining:
    """:func:`~contact_skills.experiments.sac.stage_sac`'s trainings, started in a process of
    their own as soon as the DMPs exist, so that they run beside the stages that do not need
    them (every stage but the SAC stage and the offset sweep) instead of after them: a training
    is one serial learner, which otherwise left the other cores idle for its whole length
    (issue 15). They write to the store as any training does (SQLite in WAL mode);
    :func:`~contact_skills.experiments.sac.stage_sac` then finds them finished and only chooses
    and evaluates the checkpoints. ``settings.concurrent_trainings`` of them run at once, each
    in a process of its own. Results are those of the serial order: a training draws only its
    own seeds. Each logs TensorBoard events into its run directory when the package is there
    (:func:`~contact_skills.experiments.trainings.tensorboard_dir`).

    On Ray (``executor`` a :class:`~contact_skills.runtime.ray_executor.RayExecutor`) every
    training is a Ray task instead
    (:data:`~contact_skills.experiments.ray_trainings.TRAINING_CPUS` CPUs,
    ``concurrent_trainings`` in flight), placed by the cluster's scheduler on any node, driven
    by a thread of this process, which alone opens the store and keeps what the tasks return
    (:mod:`contact_skills.experiments.ray_trainings`). A training's progress shows at its start
    and its end only.

    A thread of this process relays the trainings' progress to ``progress`` (their labels
    prefixed with :data:`~contact_skills.experiments.settings.BACKGROUND`) while the other
    stages run, so it must be thread-safe.

    Use as a context manager around those stages, and :meth:`wait` before
    :func:`~contact_skills.experiments.sac.stage_sac`. Leaving the block early (an error,
    Ctrl-C) stops the process; an interrupted training resumes from its last checkpoint on the
    next run. On Ray, leaving it cancels the tasks in flight, whose work since their start (or
    resumed checkpoint) is lost; every training that had finished is in the store already and
    is reused.
    """

    def __init__(self, db: str | Path, dmps: dict[str, Any], settings: Settings,
                 run_root: Path, progress: Progress = quiet,
                 executor: Executor | None = None) -> None:
        from contact_skills.runtime.ray_executor import RayExecutor

        while isinstance(executor, MeteredExecutor):
            executor = executor.inner
        self.wall_seconds = float("nan")
        """Wall seconds from the start to the end of the trainings (after :meth:`wait`)."""
        self.cpu_seconds = float("nan")
        """CPU-seconds of the trainings, learner and environment processes (after
        :meth:`wait`)."""
        self.reused: list[float | None] = []
        """Per training resumed or taken from the store: the CPU-seconds stored with its run
        (``None``: not stored), after :meth:`wait`."""
        self.chains = max(1, min(settings.concurrent_trainings, len(sac_trainings(settings))))
        """Trainings that run at once: ``concurrent_trainings``, at most their number."""
        self.hosts: list[str] = []
        """On Ray: the host each training that ran now ran on, as they finished."""
        self._t0 = time.perf_counter()
        report = _in_background(progress)
        self._work: BackgroundProcess | BackgroundThread
        if isinstance(executor, RayExecutor):
            executor.cpus()  # connect here, not in two threads at once
            self._work = BackgroundThread(
                functools.partial(self._train_on_ray, executor, str(db), dmps, settings,
                                  Path(run_root), report),
                name="sac-training-on-ray", what="SAC training")
        else:
            self._work = BackgroundProcess(
                functools.partial(_train_all, str(db), dmps, settings, str(run_root)), report,
                name="sac-training", what="SAC training")

    def _train_on_ray(self, executor: Any, db: str, dmps: dict[str, Any], settings: Settings,
                      run_root: Path, progress: Progress, stop: Any
                      ) -> tuple[float, list[float | None]]:
        """The work of the Ray trainings' thread (class docstring): each training of
        :func:`~contact_skills.experiments.trainings.sac_trainings` the store has not finished
        becomes a task, each task's result is stored as it arrives, until the last or ``stop``.
        Returns the tasks' CPU-seconds and, per training whose run the store had already, the
        CPU-seconds stored with it."""
        cpu, reused = 0.0, []
        with Store(db) as store:
            plans, jobs = [], []
            for task, seed, variant in sac_trainings(settings):
                run = find_run(store, task, sac_dmp(dmps, settings, task), settings, seed,
                               variant)
                if run is not None:
                    reused.append(run["cpu_seconds"])
                plan = plan_training(store, dmps, settings, task, seed, run_root, variant)
                if isinstance(plan, TrainingPlan):
                    progress(plan.label, plan.start, plan.total)
                    jobs.append(ray_job(store, plan, len(plans)))
                    plans.append(plan)
            for done in executor.imap_unordered(
                    train_on_node, jobs, cpus=TRAINING_CPUS,
                    window=settings.concurrent_trainings, stop=stop):
                plan = plans[done.index]
                store_ray_training(store, plan, done)
                cpu += done.cpu_seconds
                self.hosts.append(done.host)
                progress(plan.label, plan.total, plan.total)
        return cpu, reused

    def wait(self) -> None:
        """Block until every training has finished.

        Raises
        ------
        RuntimeError
            If a training failed, with its traceback.
        """
        try:
            cpu, reused = self._work.wait()
        finally:
            self.wall_seconds = time.perf_counter() - self._t0
        self.cpu_seconds, self.reused = float(cpu), list(reused)

    def close(self) -> None:
        """Stop the process if it still runs; on Ray, cancel the tasks in flight, after the
        thread has stored a result it was storing."""
        self._work.close()

    def __enter__(self) -> BackgroundTraining:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
