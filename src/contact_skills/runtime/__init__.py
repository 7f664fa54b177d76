"""The runtime layer: one way to run a trial, between the robot/control floors and
rl/experiments/cli.

- :mod:`~contact_skills.runtime.task`: the :class:`Task` contract, :class:`Judgement`, the task
  registry (:func:`get_task`);
- :mod:`~contact_skills.runtime.execution`: the 1 kHz loop (:class:`Execution`), its outcomes and
  the termination rule;
- :mod:`~contact_skills.runtime.stiffness`: what sets the stiffness (:class:`StiffnessSource`,
  :class:`FixedStiffness`; the trained policy is :class:`contact_skills.rl.policy.PolicyStiffness`);
- :mod:`~contact_skills.runtime.schedule`: the hand-written baseline schedule
  (:class:`ThresholdSchedule`: stiff in free space, compliant once the force passes a threshold);
- :mod:`~contact_skills.runtime.episode`: what decides an episode (:class:`EpisodeSpec`) and
  what came of it (:class:`TrialResult`);
- :mod:`~contact_skills.runtime.rig`: where an episode runs (:class:`Rig`: the simulation,
  :class:`~contact_skills.runtime.sim_rig.SimRig`, with its seeded trials; a real Franka,
  :class:`~contact_skills.runtime.franka_rig.FrankaRig`);
- :mod:`~contact_skills.runtime.trials`: the one runner, :func:`run_trials` (several
  :class:`TrialSet` in one batch: :func:`run_trial_sets`);
- :mod:`~contact_skills.runtime.check`: the pre-flight check of a DMP against the FCI's limits;
- :mod:`~contact_skills.runtime.executor`: where simulated trials run (serial, process pool;
  Ray in :mod:`~contact_skills.runtime.ray_executor`, an optional extra; by name:
  :mod:`~contact_skills.runtime.engines`).

Nothing here imports MuJoCo or torch at import time; a trial builds its simulated robot when it
starts.
"""

from __future__ import annotations

from contact_skills.runtime.episode import EpisodeSpec, TrialResult, failure_label
from contact_skills.runtime.execution import (
    EpisodeRecord,
    Execution,
    Outcome,
    TerminationRule,
)
from contact_skills.runtime.executor import Executor, ProcessExecutor, SerialExecutor
from contact_skills.runtime.rig import Rig
from contact_skills.runtime.schedule import ThresholdSchedule
from contact_skills.runtime.sim_rig import SimRig, Trial, start_trial
from contact_skills.runtime.stiffness import FixedStiffness, StiffnessSource, stiffness_source
from contact_skills.runtime.task import TASKS, Judgement, SceneView, Task, get_task, task_names
from contact_skills.runtime.trials import TrialSet, run_trial, run_trial_sets, run_trials

__all__ = ["TASKS", "EpisodeRecord", "EpisodeSpec", "Execution", "Executor", "FixedStiffness",
           "Judgement", "Outcome", "ProcessExecutor", "Rig", "SceneView", "SerialExecutor",
           "SimRig", "StiffnessSource", "Task", "TerminationRule", "ThresholdSchedule", "Trial",
           "TrialResult", "TrialSet", "failure_label", "get_task", "run_trial", "run_trial_sets",
           "run_trials", "start_trial", "stiffness_source", "task_names"]
