"""The simulation as a rig: seeded trials of a task on the simulated Panda.

Each trial ``i`` of a run with seed ``s`` draws everything random (fixture placement, friction,
start pose, sensor noise) from ``numpy.random.SeedSequence([s, i])`` (:func:`trial_rng`), so a
trial's result depends only on ``(s, i)`` and the stiffness source: the same whatever the
executor, the number of worker processes or the order they finish in, and a policy meets
exactly the trials a fixed stiffness meets.

:func:`start_trial` builds one trial (the scene for its sample, the robot at the start pose, the
DMP rolled out from where the robot is); :class:`SimRig` is the
:class:`~contact_skills.runtime.rig.Rig` that begins an
:class:`~contact_skills.runtime.episode.EpisodeSpec` with it and judges it by the task.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from contact_skills.control.filters import DEFAULT_WRENCH_CUTOFF
from contact_skills.dmp import ContactDMP, Reference
from contact_skills.runtime.episode import ERROR_IS_FAILURE, SIMULATED, EpisodeSpec, TrialResult
from contact_skills.runtime.execution import Execution, Outcome, TerminationRule
from contact_skills.runtime.rig import begin_execution
from contact_skills.runtime.task import Task, TrialSample

if TYPE_CHECKING:
    from contact_skills.sim.physics import Physics

__all__ = ["SimRig", "Trial", "shifted", "start_trial", "trial_rng"]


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
        error (:data:`~contact_skills.runtime.episode.ERROR_IS_FAILURE`). ``info`` carries the
        task's measurements, with ``task_done``: the task's criterion however the episode ended
        (so an error after the task was done is told from one before it). It is the judgement's
        success unless the task measures ``task_done`` itself, as a task whose own success asks
        for a finished episode must (the strip does)."""
        record = self.execution.record()
        verdict = self.task.judge(record, self.robot, self.sample)
        errored = self.error_is_failure and record.outcome is Outcome.ERROR
        return TrialResult(trial=self.trial, seed=self.seed,
                           outcome=None if record.outcome is None else record.outcome.value,
                           reason=record.reason, success=bool(verdict.success and not errored),
                           info={"task_done": bool(verdict.success), **verdict.measurements},
                           verdict=None if verdict.success else verdict.reason,
                           record=record if keep_record else None, sample=self.sample)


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
    :data:`~contact_skills.runtime.episode.ERROR_IS_FAILURE`. ``physics`` replaces the scene's
    numerical settings (sub-steps, integrator, solver;
    :class:`~contact_skills.sim.physics.Physics`); ``None`` keeps the task's.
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
    ex = begin_execution(robot, reference, task, K0, wrench_cutoff=wrench_cutoff,
                         termination=termination)
    return Trial(task=task, sample=sample, seed=int(seed), trial=int(trial), robot=robot,
                 execution=ex, error_is_failure=bool(error_is_failure))


class SimRig:
    """The simulation (module docstring): :meth:`begin` is :func:`start_trial` of the spec (its
    source's initial stiffness, its offset and options), :meth:`end` the task's judgement
    (:meth:`Trial.result`; the record kept unless ``keep_record`` is false)."""

    name = SIMULATED
    in_process = False

    def __init__(self, keep_record: bool = True) -> None:
        self.keep_record = bool(keep_record)
        self.trial: Trial | None = None
        """The running (or last) trial."""
        self._spec: EpisodeSpec | None = None

    def begin(self, spec: EpisodeSpec) -> Execution:
        try:
            self.trial = start_trial(spec.task, spec.dmp, spec.source.initial(spec.task),
                                     seed=spec.seed, trial=spec.trial, offset=spec.offset,
                                     **spec.options)
        except TypeError as e:  # an option start_trial does not take
            raise ValueError(f"a simulated trial cannot take the options "
                             f"{sorted(spec.options)}: {e}") from None
        self._spec = spec
        return self.trial.execution

    def end(self) -> TrialResult:
        if self.trial is None or self._spec is None:
            raise RuntimeError("end() before begin(): no trial is running")
        return replace(self.trial.result(self.keep_record), spec=replace(self._spec,
                                                                         rig=self.name))

    def __getstate__(self) -> dict[str, Any]:  # to a worker: the settings, not a running trial
        return {"keep_record": self.keep_record, "trial": None, "_spec": None}
