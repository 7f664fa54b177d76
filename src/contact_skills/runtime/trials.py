"""Run a task's trials: sample the variation, build the simulated robot, execute, judge.

Each trial ``i`` of a run with seed ``s`` draws everything random (fixture placement, friction,
start pose, sensor noise) from ``numpy.random.SeedSequence([s, i])``, so a trial's result depends
only on ``(s, i)`` and the stiffness source: the same whatever the executor, the number of worker
processes or the order they finish in, and a policy meets exactly the trials a fixed stiffness
meets.

:func:`run_trials` is the one runner (:func:`run_trial_sets` the same for several sets of
trials in one batch): the ``execute`` and ``reproduce`` commands and policy evaluation all go
through it, with a :class:`~contact_skills.runtime.stiffness.StiffnessSource`
saying what sets the stiffness and an :class:`~contact_skills.runtime.executor.Executor` saying
where the trials run.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from contact_skills.control.filters import DEFAULT_WRENCH_CUTOFF
from contact_skills.dmp import ContactDMP, Reference
from contact_skills.runtime.engines import executor_for
from contact_skills.runtime.execution import EpisodeRecord, Execution, Outcome, TerminationRule
from contact_skills.runtime.executor import Executor
from contact_skills.runtime.stiffness import StiffnessSource
from contact_skills.runtime.task import Task, TrialSample

if TYPE_CHECKING:
    from contact_skills.sim.physics import Physics

__all__ = ["ERROR_IS_FAILURE", "Trial", "TrialResult", "TrialSet", "compile_kernels",
           "failure_label", "run_trial", "run_trial_sets", "run_trials", "shifted", "start_trial",
           "trial_rng"]

ERROR_IS_FAILURE = True
"""Whether a trial that ended in a robot error fails, whatever the task's own criterion says (a
declared knob, ``error_is_failure``). The paper labels every episode finished, terminated or
error ("if an error such as joint discontinuity occurs and robot is stopped during moving, the
status is labeled as error", Sec. V, reward -100) and says of 10,000 basis functions that they
"can cause errors when used on the robot (joint acceleration discontinuity error)": its 50 % are
those errors, so an error is a failure. ``False`` is the peg's depth criterion read alone, the
earlier judge (the strip's own criterion already asks for a finished episode)."""


def failure_label(outcome: str | None, reason: str | None, success: bool,
                  verdict: str | None = None) -> str | None:
    """The one failure vocabulary: ``None`` for a success, else ``"<outcome>: <why>"``, e.g.
    ``"terminated: Fz"``, ``"error: cartesian_reflex"``, ``"finished: off strip"`` (the task's
    ``verdict``; ``"task not done"`` when it gives none)."""
    if success:
        return None
    if outcome == "finished":
        return f"finished: {verdict or 'task not done'}"
    return f"{outcome}: {reason}" if reason else str(outcome)


@dataclass
class TrialResult:
    """One trial: its index and seed, the outcome, the task's verdict and the record.

    ``info`` holds the task's measurements (:attr:`Judgement.measurements`), ``verdict`` the
    task's reason for a failed task (:attr:`Judgement.reason`), ``cpu_seconds`` the CPU time
    :func:`run_trial` took in the process that ran it (stored with the episode, so that a run
    that reuses the trial can still count its cost; ``None`` when not measured).
    """

    trial: int
    seed: int
    outcome: str | None
    reason: str | None
    success: bool
    info: dict[str, Any]
    verdict: str | None = None
    record: EpisodeRecord | None = field(default=None, repr=False)
    cpu_seconds: float | None = None

    @property
    def failure(self) -> str | None:
        """:func:`failure_label` of this result."""
        return failure_label(self.outcome, self.reason, self.success, self.verdict)


def trial_rng(seed: int, trial: int) -> np.random.Generator:
    """The random source of trial ``trial`` of a run seeded ``seed``."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(trial)]))


def shifted(reference: Reference, offset: ArrayLike) -> Reference:
    """``reference`` with its positions moved by ``offset`` (3,) in the base frame: the paper's
    shifted base coordinate system (Sec. VI-C)."""
    off = np.asarray(offset, dtype=float).reshape(3)
    return Reference(t=reference.t.copy(), positions=reference.positions + off,
                     quaternions=reference.quaternions.copy(), wrenches=reference.wrenches.copy())


@dataclass
class Trial:
    """A trial ready to execute: the task, this trial's sample, the simulated robot at the start
    pose and the execution of the reference rolled out from it."""

    task: Task
    sample: TrialSample
    seed: int
    trial: int
    robot: Any
    execution: Execution
    error_is_failure: bool = ERROR_IS_FAILURE

    def result(self, keep_record: bool = True) -> TrialResult:
        """The task's judgement of the execution so far, as a :class:`TrialResult`: a success
        if the task says so and, with ``error_is_failure``, the episode did not end in a robot
        error (:data:`ERROR_IS_FAILURE`). ``info`` carries the task's measurements, with
        ``task_done``: the task's criterion however the episode ended (so an error after the
        task was done is told from one before it). It is the judgement's success unless the
        task measures ``task_done`` itself, as a task whose own success asks for a finished
        episode must (the strip does)."""
        record = self.execution.record()
        verdict = self.task.judge(record, self.robot, self.sample)
        errored = self.error_is_failure and record.outcome is Outcome.ERROR
        return TrialResult(trial=self.trial, seed=self.seed,
                           outcome=None if record.outcome is None else record.outcome.value,
                           reason=record.reason, success=bool(verdict.success and not errored),
                           info={"task_done": bool(verdict.success), **verdict.measurements},
                           verdict=None if verdict.success else verdict.reason,
                           record=record if keep_record else None)


def start_trial(task: Task, dmp: ContactDMP, K0: ArrayLike, *, seed: int, trial: int,
                offset: ArrayLike = (0.0, 0.0, 0.0), nominal: bool = False,
                wrench_cutoff: float | None = DEFAULT_WRENCH_CUTOFF,
                termination: TerminationRule | None = None,
                robot_options: Mapping[str, Any] | None = None,
                goal_offset: ArrayLike | None = None,
                error_is_failure: bool = ERROR_IS_FAILURE,
                physics: Physics | None = None) -> Trial:
    """Sample trial ``(seed, trial)`` of ``task`` and make it ready to run at stiffness ``K0``.

    The robot is placed at the task's start pose (plus the trial's start-pose error and the
    offset) and the DMP is rolled out from where the robot actually is, so the reference begins
    without a jump. ``nominal`` disables the variation (sensor noise stays, seeded). The task's
    ``limits`` bound the stiffness; ``wrench_cutoff`` is the controller's wrench low-pass;
    ``termination`` replaces the task's rule; ``robot_options`` are keyword arguments of the
    simulated robot (its command path and sensor settings); ``goal_offset`` (3,) re-targets the
    DMP to a measured goal (:meth:`~contact_skills.dmp.ContactDMP.retarget`: the robot starts
    where the re-targeted movement starts). ``offset`` is the paper's shifted base frame: the
    reference and the robot's start move, the fixture does not. ``error_is_failure``: see
    :data:`ERROR_IS_FAILURE`. ``physics`` replaces the scene's numerical settings (sub-steps,
    integrator, solver; :class:`~contact_skills.sim.physics.Physics`); ``None`` keeps the
    task's.
    """
    from contact_skills.robot.limits import FCILimitChecker
    from contact_skills.sim.mujoco_panda import SimulatedPanda

    sample = task.sample_trial(trial_rng(seed, trial), nominal=nominal)
    off = np.asarray(offset, dtype=float).reshape(3)
    spec = task.build_spec(sample)
    if physics is not None:
        physics.apply(spec)
    robot = SimulatedPanda(spec, seed=sample.seed,
                           n_substeps=task.n_substeps if physics is None else physics.n_substeps,
                           limit_checker=FCILimitChecker(),
                           **dict(robot_options or {}))
    p0, q0 = task.start_pose()
    start_shift, goal = (np.zeros(3), None) if goal_offset is None else dmp.retarget(goal_offset)
    state = robot.reset_to_pose(p0 + off + start_shift + np.asarray(sample.start_offset), q0)
    reference = shifted(dmp.rollout(dt=robot.dt, start=(state.p - off, state.q.copy()),
                                    goal=goal), off)
    ex = Execution(robot, reference, K0, limits=task.limits, wrench_cutoff=wrench_cutoff,
                   termination=task.termination if termination is None else termination)
    return Trial(task=task, sample=sample, seed=int(seed), trial=int(trial), robot=robot,
                 execution=ex, error_is_failure=bool(error_is_failure))


def run_trial(task: Task, dmp: ContactDMP, source: StiffnessSource, *, seed: int, trial: int,
              keep_record: bool = True, **options: Any) -> TrialResult:
    """Execute ``dmp`` once on trial ``(seed, trial)`` of ``task`` under ``source``
    (:func:`start_trial` with ``options``, run to the end, judged by the task), with the CPU
    time it took (:attr:`TrialResult.cpu_seconds`)."""
    t0 = time.process_time()
    t = start_trial(task, dmp, source.initial(task), seed=seed, trial=trial, **options)
    t.execution.run_with(source)
    return replace(t.result(keep_record), cpu_seconds=time.process_time() - t0)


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
    ``options`` go to :func:`start_trial` (see :func:`run_trials`). Several sets go to an
    executor together through :func:`run_trial_sets`."""

    task: Task
    dmp: ContactDMP
    source: StiffnessSource
    trials: tuple[int, ...]
    seed: int = 0
    options: Mapping[str, Any] = field(default_factory=dict)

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


@dataclass(frozen=True)
class _Job:
    which: int
    task: Task
    dmp: ContactDMP
    source: StiffnessSource
    seed: int
    trial: int
    keep_record: bool
    options: dict[str, Any]


def _run_job(job: _Job) -> tuple[int, TrialResult]:
    return job.which, run_trial(job.task, job.dmp, job.source, seed=job.seed, trial=job.trial,
                                keep_record=job.keep_record, **job.options)


def run_trial_sets(sets: Sequence[TrialSet], *, workers: int | Executor = 1,
                   keep_records: bool = True,
                   on_result: Callable[[int, TrialResult], None] | None = None
                   ) -> list[list[TrialResult]]:
    """The trials of every set of ``sets`` in one batch to the executor, so that many small sets
    (one-trial cells of a sweep) keep every worker busy and none waits for the slowest trial of a
    set before the next set starts.

    ``workers`` is a process count (1: this process) or an
    :class:`~contact_skills.runtime.executor.Executor`. Jobs are submitted set by set, in order
    (sets finish roughly in order). ``on_result(i, result)`` is called as each trial of set ``i``
    finishes; the returned lists (one per set) are sorted by trial. A trial's result depends only
    on its set and ``(seed, trial)``, not on what else is in the batch.
    """
    jobs = []
    for which, s in enumerate(sets):
        indices = [int(i) for i in s.trials]
        if any(i < 0 for i in indices) or len(set(indices)) != len(indices):
            raise ValueError(f"trial indices must be distinct and >= 0, got {indices}")
        options = s.merged_options()
        jobs += [_Job(which, s.task, s.dmp, s.source, int(s.seed), i, keep_records, options)
                 for i in indices]
    results: list[list[TrialResult]] = [[] for _ in sets]
    with executor_for(workers) as executor:
        for which, r in executor.imap_unordered(_run_job, jobs):
            if on_result is not None:
                on_result(which, r)
            results[which].append(r)
    return [sorted(rs, key=lambda r: r.trial) for rs in results]


def run_trials(task: Task, dmp: ContactDMP, source: StiffnessSource, trials: Iterable[int], *,
               seed: int = 0, workers: int | Executor = 1, keep_records: bool = True,
               on_result: Callable[[TrialResult], None] | None = None,
               **options: Any) -> list[TrialResult]:
    """Trials ``trials`` (indices) of ``task`` under ``source``; ``options`` go to
    :func:`start_trial` (``offset``, ``wrench_cutoff``, ``nominal``, ``termination``,
    ``robot_options``, ``error_is_failure``).

    ``workers`` is a process count (1: this process) or an
    :class:`~contact_skills.runtime.executor.Executor`. The source's own
    :meth:`~contact_skills.runtime.stiffness.StiffnessSource.trial_options` apply unless
    ``options`` sets them to the same value; a different one is an error. Results come back
    sorted by trial; ``on_result`` is called as each one finishes (for progress bars and storing
    as you go, so an interrupted run keeps what it finished). One :class:`TrialSet` of
    :func:`run_trial_sets`.
    """
    trial_set = TrialSet(task, dmp, source, tuple(trials), int(seed), options)
    (results,) = run_trial_sets([trial_set], workers=workers, keep_records=keep_records,
                                on_result=None if on_result is None
                                else lambda _, r: on_result(r))
    return results
