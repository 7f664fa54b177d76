"""Run episodes: the one runner, for the simulation and a real robot alike.

:func:`run_trial_sets` runs sets of trials (:class:`TrialSet`: a task, a DMP, a stiffness source,
trial indices, a seed and the trial options) on a rig (:mod:`~contact_skills.runtime.rig`;
default the simulation, :class:`~contact_skills.runtime.sim_rig.SimRig`) in one batch;
:func:`run_trials` is one set. Each trial becomes an
:class:`~contact_skills.runtime.episode.EpisodeSpec` here, where the run starts, and its
:class:`~contact_skills.runtime.episode.TrialResult` carries it back. The ``execute`` and
``reproduce`` commands, policy evaluation and the baselines' searches all go through it, with a
:class:`~contact_skills.runtime.stiffness.StiffnessSource` saying what sets the stiffness and an
:class:`~contact_skills.runtime.executor.Executor` saying where simulated trials run (a real
robot runs its episodes here, one at a time).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from contact_skills.dmp import ContactDMP
from contact_skills.runtime.engines import executor_for
from contact_skills.runtime.episode import (
    ERROR_IS_FAILURE,
    EpisodeSpec,
    TrialResult,
    failure_label,
)
from contact_skills.runtime.executor import Executor, SerialExecutor
from contact_skills.runtime.rig import Rig
from contact_skills.runtime.sim_rig import SimRig, Trial, shifted, start_trial, trial_rng
from contact_skills.runtime.stiffness import StiffnessSource
from contact_skills.runtime.task import Task

__all__ = ["ERROR_IS_FAILURE", "Trial", "TrialResult", "TrialSet", "compile_kernels",
           "failure_label", "run_trial", "run_trial_sets", "run_trials", "shifted", "start_trial",
           "trial_rng"]


def run_episode(rig: Rig, spec: EpisodeSpec) -> TrialResult:
    """Begin ``spec`` on ``rig``, run it to its end under the spec's source, and judge it; with
    the CPU time it took in this process (:attr:`TrialResult.cpu_seconds`)."""
    t0 = time.process_time()
    rig.begin(spec).run_with(spec.source)
    return replace(rig.end(), cpu_seconds=time.process_time() - t0)


def run_trial(task: Task, dmp: ContactDMP, source: StiffnessSource, *, seed: int, trial: int,
              keep_record: bool = True, **options: Any) -> TrialResult:
    """Execute ``dmp`` once on simulated trial ``(seed, trial)`` of ``task`` under ``source``
    (``options``: :func:`~contact_skills.runtime.sim_rig.start_trial`'s), judged by the task."""
    offset = options.pop("offset", (0.0, 0.0, 0.0))
    spec = EpisodeSpec(task, dmp, source, seed=seed, trial=trial,
                       offset=tuple(np.asarray(offset, dtype=float).reshape(3)), options=options)
    return run_episode(SimRig(keep_record), spec)


def compile_kernels(tasks: Iterable[Task]) -> None:
    """Run a 0.1 s trial of each task in this process, held at its start pose, so that numba
    compiles (or loads from its cache) the kernels of a trial here, once: processes forked
    afterwards (the executor's workers, a background training) inherit them compiled. In a
    fresh checkout every process otherwise compiled them itself, several at once on the same
    cores (the quick reproduce spent about 190 CPU-seconds so on 2 cores)."""
    from contact_skills.core.demonstration import Demonstration
    from contact_skills.runtime.stiffness import FixedStiffness

    for task in tasks:
        p, q = task.start_pose()
        n = 101
        held = Demonstration(t=np.arange(n) * 1e-3, positions=np.tile(p, (n, 1)),
                             quaternions=np.tile(q, (n, 1)), wrenches=np.zeros((n, 6)),
                             task=task.name, source="synthetic")
        run_trial(task, ContactDMP.fit(held, 10), FixedStiffness(task.stiffness), seed=0,
                  trial=0, keep_record=False)


@dataclass(frozen=True)
class TrialSet:
    """Trials ``trials`` (indices) of ``task`` with ``dmp`` under ``source``, seeded ``seed``;
    ``options`` are the trials' options (``offset`` among them; see :func:`run_trials`);
    ``dmp_id``, ``policy_id`` and ``condition`` go with each episode's spec, for the store.
    Several sets go to an executor together through :func:`run_trial_sets`."""

    task: Task
    dmp: ContactDMP
    source: StiffnessSource
    trials: tuple[int, ...]
    seed: int = 0
    options: Mapping[str, Any] = field(default_factory=dict)
    dmp_id: int | None = None
    policy_id: int | None = None
    condition: str = ""

    def merged_options(self) -> dict[str, Any]:
        """``options`` over the source's own :meth:`~StiffnessSource.trial_options`; an option
        both set to different values is an error (a policy runs with its training run's)."""
        merged = dict(self.source.trial_options())
        for key, value in self.options.items():
            if key in merged and merged[key] != value:
                raise ValueError(f"{self.source.label} runs with {key}={merged[key]!r} (its "
                                 f"training run's); cannot run it with {key}={value!r}")
            merged[key] = value
        return merged

    def specs(self) -> list[EpisodeSpec]:
        """One :class:`~contact_skills.runtime.episode.EpisodeSpec` per trial, in order."""
        indices = [int(i) for i in self.trials]
        if any(i < 0 for i in indices) or len(set(indices)) != len(indices):
            raise ValueError(f"trial indices must be distinct and >= 0, got {indices}")
        options = self.merged_options()
        offset = tuple(np.asarray(options.pop("offset", (0.0, 0.0, 0.0)), float).reshape(3))
        return [EpisodeSpec(self.task, self.dmp, self.source, seed=self.seed, trial=i,
                            offset=offset, options=options, dmp_id=self.dmp_id,
                            policy_id=self.policy_id, condition=self.condition)
                for i in indices]


@dataclass(frozen=True)
class _Job:
    which: int
    rig: Rig
    spec: EpisodeSpec


def _run_job(job: _Job) -> tuple[int, TrialResult]:
    """A job on a worker; the spec (its DMP can be megabytes) is not sent back: the caller
    has it."""
    return job.which, replace(run_episode(job.rig, job.spec), spec=None)


def run_trial_sets(sets: Sequence[TrialSet], *, rig: Rig | None = None,
                   workers: int | Executor = 1, keep_records: bool = True,
                   on_result: Callable[[int, TrialResult], None] | None = None
                   ) -> list[list[TrialResult]]:
    """The trials of every set of ``sets`` in one batch, on ``rig`` (default: the simulation).

    Simulated trials go to the executor together, so that many small sets (one-trial cells of a
    sweep) keep every worker busy and none waits for the slowest trial of a set before the next
    set starts. ``workers`` is a process count (1: this process) or an
    :class:`~contact_skills.runtime.executor.Executor`. Jobs are submitted set by set, in order
    (sets finish roughly in order). A rig that runs ``in_process`` (a real robot) runs them here,
    in order, inside ``with rig``, and takes no workers. ``keep_records``: whether simulated
    results keep their records. ``on_result(i, result)`` is called as each trial of set ``i``
    finishes; the returned lists (one per set) are sorted by trial. A trial's result depends only
    on its spec, not on what else is in the batch.
    """
    rig = SimRig(keep_records) if rig is None else rig
    jobs = [_Job(which, rig, spec) for which, s in enumerate(sets) for spec in s.specs()]
    results: list[list[TrialResult]] = [[] for _ in sets]

    def finished(which: int, r: TrialResult, spec: EpisodeSpec) -> None:
        r = replace(r, spec=replace(spec, rig=rig.name))  # the spec it ran, on this rig
        if on_result is not None:
            on_result(which, r)
        results[which].append(r)

    if rig.in_process:
        if not (workers == 1 or isinstance(workers, SerialExecutor)):
            raise ValueError(f"{rig.name} runs its episodes here, one at a time: workers must "
                             f"be 1, got {workers!r}")
        with rig:  # type: ignore[attr-defined]  (an in-process rig is a context manager)
            for job in jobs:
                finished(job.which, run_episode(rig, job.spec), job.spec)
    else:
        by_key = {(job.which, job.spec.trial): job.spec for job in jobs}
        with executor_for(workers) as executor:
            for which, r in executor.imap_unordered(_run_job, jobs):
                finished(which, r, by_key[which, r.trial])
    return [sorted(rs, key=lambda r: r.trial) for rs in results]


def run_trials(task: Task, dmp: ContactDMP, source: StiffnessSource, trials: Iterable[int], *,
               seed: int = 0, rig: Rig | None = None, workers: int | Executor = 1,
               keep_records: bool = True,
               on_result: Callable[[TrialResult], None] | None = None,
               dmp_id: int | None = None, policy_id: int | None = None, condition: str = "",
               **options: Any) -> list[TrialResult]:
    """Trials ``trials`` (indices) of ``task`` under ``source`` on ``rig`` (default: the
    simulation); ``options`` are the trials' options (for the simulation
    :func:`~contact_skills.runtime.sim_rig.start_trial`'s: ``offset``, ``wrench_cutoff``,
    ``nominal``, ``termination``, ``robot_options``, ``error_is_failure``, ``physics``).

    ``workers`` is a process count (1: this process) or an
    :class:`~contact_skills.runtime.executor.Executor`. The source's own
    :meth:`~contact_skills.runtime.stiffness.StiffnessSource.trial_options` apply unless
    ``options`` sets them to the same value; a different one is an error. Results come back
    sorted by trial; ``on_result`` is called as each one finishes (for progress bars and storing
    as you go, so an interrupted run keeps what it finished). ``dmp_id``, ``policy_id`` and
    ``condition`` go with each result's spec. One :class:`TrialSet` of :func:`run_trial_sets`.
    """
    trial_set = TrialSet(task, dmp, source, tuple(trials), int(seed), options, dmp_id=dmp_id,
                         policy_id=policy_id, condition=condition)
    (results,) = run_trial_sets([trial_set], rig=rig, workers=workers, keep_records=keep_records,
                                on_result=None if on_result is None
                                else lambda _, r: on_result(r))
    return results
