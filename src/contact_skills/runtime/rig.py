"""The rig boundary: where an episode runs, behind one protocol for the simulation and a robot.

A :class:`Rig` begins an episode from its :class:`~contact_skills.runtime.episode.EpisodeSpec`
(puts the arm at the start, rolls the DMP out from where the arm is) and hands back the
:class:`~contact_skills.runtime.execution.Execution` to run; once the execution has ended,
:meth:`Rig.end` brings the arm to rest and judges the episode as a
:class:`~contact_skills.runtime.episode.TrialResult`. The runner
(:func:`~contact_skills.runtime.trials.run_trial_sets`) and both Gymnasium environments drive
every episode through a rig:

- :class:`~contact_skills.runtime.sim_rig.SimRig`: a seeded trial of the task on the simulated
  Panda; picklable, so its episodes run on worker processes;
- :class:`~contact_skills.runtime.franka_rig.FrankaRig`: an episode on a real Franka, one at a
  time in this process (``in_process``), recovered and moved back to its start in between.

:func:`begin_execution` is where an episode's execution is made, for both rigs: the task's gain
limits and termination rule, the initial stiffness of the spec's source. (The pre-flight check's
replay and the robot doctor's hold run an execution too, but no episode: they make their own.)
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from contact_skills.dmp import Reference
    from contact_skills.robot.interface import Robot
    from contact_skills.runtime.episode import EpisodeSpec, TrialResult
    from contact_skills.runtime.execution import Execution, TerminationRule
    from contact_skills.runtime.task import Task

__all__ = ["Rig", "begin_execution"]


class Rig(Protocol):
    """Where episodes run (module docstring)."""

    name: str
    """Where an episode ran, kept with it: ``"simulated"`` or the robot's name."""

    in_process: bool
    """Whether episodes must run here, one at a time (a real arm; the rig is then a context
    manager around the run), rather than on an executor's workers."""

    def begin(self, spec: EpisodeSpec) -> Execution:
        """Put the arm at the episode's start and return its execution, not yet run."""
        ...

    def end(self) -> TrialResult:
        """Bring the arm to rest and judge the episode that :meth:`begin` began."""
        ...


def begin_execution(robot: Robot, reference: Reference, task: Task, K0: ArrayLike, *,
                    wrench_cutoff: float | None,
                    termination: TerminationRule | None = None) -> Execution:
    """The execution of ``reference`` on ``robot`` for an episode of ``task`` from the stiffness
    ``K0`` (6,): the task's gain limits and termination rule (``termination`` replaces the rule),
    the controller's wrench low-pass at ``wrench_cutoff`` (Hz; ``None``: off)."""
    from contact_skills.runtime.execution import Execution

    return Execution(robot, reference, K0, limits=task.limits, wrench_cutoff=wrench_cutoff,
                     termination=task.termination if termination is None else termination)
