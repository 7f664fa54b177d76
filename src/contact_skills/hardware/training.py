"""SAC training on a real Franka: an environment whose episode is one episode on the robot.

:class:`RobotEnv` is the paper's environment (:class:`~contact_skills.rl.env.SkillEnv`: the same
state, action, reward, termination and step as the simulated
:class:`~contact_skills.rl.env.ContactSkillEnv`) on a robot's rig
(:class:`~contact_skills.runtime.franka_rig.FrankaRig`): a reset begins an episode (recovery
after a reflex, the smooth joint move back to the joints the arm had when training began, the
sensor zeroed at rest there, the DMP rolled out from the measured pose), and an ended episode is
brought to rest and handed to ``on_episode``. A reflex or a guard stop ends the episode as
``error``: terminated, with the paper's error reward, and the next reset recovers the robot, so
training goes on. There is no scene to judge by, so ``is_success`` is the outcome ``finished``.

:func:`train_on_robot` runs :func:`contact_skills.rl.train.train` with it, in this process (SAC
updates and checkpoints between episodes, never during one: see :mod:`contact_skills.rl.train`),
and stores every episode at full rate with the training run's id (``info["training_run"]``,
condition ``"SAC training"``), as ``execute --robot`` stores its own.

Ctrl-C (:class:`~contact_skills.core.interruption.Interruption`): during an episode the arm is
braked to rest and the episode, ended as ``error: interrupted``, is stored; between episodes (during
the move back, or while the learner updates) no new episode starts. Then the environment raises
:class:`~contact_skills.core.interruption.InterruptedAtRest` before the next episode, the run writes
its checkpoint and stops (:class:`~contact_skills.rl.train.TrainingInterrupted`); ``--resume``
continues it. The interrupted episode's last transition is not learnt from: its error reward
would be the operator's, not the skill's.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from contact_skills.core.interruption import Interruption
from contact_skills.dmp import ContactDMP
from contact_skills.rl.env import SkillEnv
from contact_skills.runtime.episode import EpisodeSpec, TrialResult
from contact_skills.runtime.execution import Execution
from contact_skills.runtime.franka_rig import FrankaRig
from contact_skills.runtime.stiffness import FixedStiffness
from contact_skills.runtime.task import Task

__all__ = ["ROBOT_SETTINGS", "TRAINING_CONDITION", "RobotEnv", "RobotTraining",
           "resolve_settings", "run_episode_count", "train_on_robot"]

TRAINING_CONDITION = "SAC training"
"""The condition a training episode is stored under."""
ROBOT_SETTINGS: dict[str, Any] = {"robot": None, "ft": "robot", "tcp": [0.0, 0.0, 0.0],
                                  "workspace": None, "max_force": None, "realtime": True}
"""The robot settings a training run keeps (``train --robot``'s options of the same names;
``realtime`` is ``--realtime/--no-realtime``), with a new run's defaults."""


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and bool(np.allclose(a, b, rtol=0.0, atol=1e-9))
    return a == b


def _as_option(key: str, value: Any) -> str:
    """Setting ``key`` at ``value`` as the option that gives it, e.g. ``--tcp 0,0,0.1``."""
    name = "--" + key.replace("_", "-")
    if isinstance(value, bool):
        return name if value else f"--no-{key}"
    if value is None:
        return f"no {name}"
    if isinstance(value, list | tuple):
        return f"{name} {','.join(f'{v:g}' for v in value)}"
    return f"{name} {value:g}" if isinstance(value, float) else f"{name} {value}"


def resolve_settings(given: dict[str, Any], kept: dict[str, Any] | None,
                     run_id: int | None = None) -> dict[str, Any]:
    """The robot settings (:data:`ROBOT_SETTINGS`) to run with: for a new run (``kept`` None)
    the options ``given`` (None where not given) over the defaults; for a resumed one, the run's
    own ``kept`` settings, each option given only confirming one. A run keeps its set-up: its
    TCP decides where the start check measures and its box and force limit what stops it, so a
    resume that silently took the defaults would run another experiment.

    Raises
    ------
    ValueError
        If a given option contradicts the run's (naming the option, both values and the run),
        or a new run has no robot.
    """
    if kept is None:
        out = {k: given[k] if given.get(k) is not None else d for k, d in ROBOT_SETTINGS.items()}
        if out["robot"] is None:
            raise ValueError("a training run on a robot needs --robot")
        return out
    out = {k: kept.get(k, given.get(k) if given.get(k) is not None else d)
           for k, d in ROBOT_SETTINGS.items()}
    for key, value in given.items():
        if value is not None and key in kept and not _same(value, kept[key]):
            raise ValueError(f"training run {run_id} was trained with "
                             f"{_as_option(key, kept[key])}; {_as_option(key, value)} "
                             "contradicts it (leave the option out to resume with the run's)")
    return out


def run_episode_count(store, dmp_id: int, run_id: int | None) -> int:
    """How many episodes of training run ``run_id`` the store holds."""
    return sum(e["metadata"].get("condition") == TRAINING_CONDITION
               and (e["metadata"].get("info") or {}).get("training_run") == run_id
               for e in store.list_episodes(dmp_id=dmp_id))


class RobotEnv(SkillEnv):
    """One episode of ``dmp`` on a real robot per episode (module docstring), begun and ended by
    a :class:`~contact_skills.runtime.franka_rig.FrankaRig`.

    Parameters
    ----------
    robot
        A connected :class:`~contact_skills.franka.backend.FrankaRobot`, the arm where
        the skill starts.
    task, dmp
        The task (its gain limits, termination rule and initial stiffness) and the skill.
    robot_kind
        The rig's name, kept with every episode (``"fr3"`` or ``"panda"``).
    interruption
        The entered :class:`~contact_skills.core.interruption.Interruption` whose Ctrl-C stops the
        training between episodes.
    on_episode
        Called with each ended episode's :class:`~contact_skills.runtime.episode.TrialResult`;
        returns its store id (reported in the last step's ``info["episode_id"]``) or ``None``.
    first_episode
        Index of the first episode (a resumed run counts on).
    dmp_id
        The skill's id in the store, for the episodes' specs.
    K0, policy_period, rate_limit, wrench_cutoff, extra_observations, reward_params, reward_scale,
    completion
        As :class:`~contact_skills.rl.env.SkillEnv` (``K0`` default: the task's stiffness). A
        robot has no judge of the task but the outcome (a finished episode is a success), so
        the ``"task"`` completion rewards as the paper's does.
    """

    def __init__(self, robot, task: Task, dmp: ContactDMP, *, robot_kind: str,
                 interruption: Interruption,
                 on_episode: Callable[[TrialResult], int | None] | None = None,
                 first_episode: int = 0, dmp_id: int | None = None, K0: ArrayLike | None = None,
                 **settings: Any) -> None:
        super().__init__(task, K0, **settings)
        self.task, self.dmp, self.dmp_id = task, dmp, dmp_id
        self.rig = FrankaRig(robot, robot_kind, interruption=interruption)
        self.interruption = interruption
        self.on_episode = on_episode
        self.index = int(first_episode) - 1
        """The running (or last) episode's index."""

    def _begin(self, seed: int | None, options: dict[str, Any] | None
               ) -> tuple[Execution, dict[str, Any]]:
        spec = EpisodeSpec(self.task, self.dmp, FixedStiffness(self.K0), trial=self.index + 1,
                           options={"wrench_cutoff": self.wrench_cutoff}, dmp_id=self.dmp_id,
                           condition=TRAINING_CONDITION)
        ex = self.rig.begin(spec)  # Ctrl-C before or during the move back: no episode
        self.index += 1
        return ex, {"episode": self.index}

    def step(self, action: ArrayLike):
        """:meth:`SkillEnv.step`; Ctrl-C pressed before the episode's first step (while the
        learner updated) stops the run with the arm at rest, before it moves."""
        if self.execution is not None and self.execution.k == 0:
            self.interruption.check()
        return super().step(action)

    def _judge(self) -> dict[str, Any]:
        result = self.rig.end()
        episode_id = self.on_episode(result) if self.on_episode is not None else None
        return {"outcome": result.outcome, "reason": result.reason,
                "is_success": result.success, "episode": self.index,
                "episode_id": episode_id, "timing": result.info["timing"]}


class RobotTraining:
    """The :data:`~contact_skills.rl.train.EnvFactory` of a training run on ``robot``: makes its
    :class:`RobotEnv` and stores each episode in ``store`` (full rate, the run's id in its
    ``info``, numbered on from the run's episodes already stored, the interrupted one of a
    resumed run included). ``episode_ids`` collects the ids stored."""

    def __init__(self, robot, task: Task, store, dmp_id: int, robot_kind: str,
                 interruption: Interruption) -> None:
        self.robot, self.task, self.store, self.dmp_id = robot, task, store, int(dmp_id)
        self.robot_kind, self.interruption = robot_kind, interruption
        self.episode_ids: list[int] = []

    def __call__(self, config: dict[str, Any], dmp: ContactDMP) -> RobotEnv:
        from contact_skills.storage.persistence import save

        settings = {k: v for k, v in config["env"].items() if k != "offset"}
        if np.any(np.asarray(config["env"].get("offset", (0.0, 0.0, 0.0)), float) != 0.0):
            raise ValueError("a real robot's set-up is where it is: no offset")
        run_id = config.get("run_id")
        stored = run_episode_count(self.store, self.dmp_id, run_id)
        def keep(result: TrialResult) -> int:
            result.info["training_run"] = run_id
            episode_id = save(self.store, result)
            self.episode_ids.append(episode_id)
            return episode_id

        return RobotEnv(self.robot, self.task, dmp, robot_kind=self.robot_kind,
                        interruption=self.interruption, on_episode=keep, first_episode=stored,
                        dmp_id=self.dmp_id, **settings)


def train_on_robot(robot, task: Task, store, dmp_id: int, robot_kind: str,
                   settings: dict[str, Any], **train_kwargs: Any):
    """Train (or resume, ``run_id``) SAC on ``robot`` (module docstring); ``settings`` are the
    robot's, kept with the run (JSON values), ``train_kwargs`` go to
    :func:`~contact_skills.rl.train.train` (``steps``, ``seed``, ``run_dir``, ``run_id``,
    ``checkpoint_every``, ``progress``, ``env_kwargs``). Returns its
    :class:`~contact_skills.rl.train.RunInfo` and the ids of the episodes stored.

    Raises
    ------
    TrainingInterrupted
        After Ctrl-C, with the checkpoint written; its ``episode_ids`` attribute lists the
        episodes stored.
    KeyboardInterrupt
        After a second Ctrl-C, once the arm is at rest, with no checkpoint written; its
        ``episode_ids`` too.
    """
    from contact_skills.rl.train import train

    with Interruption(robot.interrupt, robot.abort) as interruption:
        factory = RobotTraining(robot, task, store, dmp_id, robot_kind, interruption)
        resume = train_kwargs.get("run_id") is not None
        try:
            info = train(None if resume else task.name, None if resume else dmp_id,
                         store=store, robot_env=factory, robot=settings, **train_kwargs)
        except KeyboardInterrupt as e:  # TrainingInterrupted, or a second Ctrl-C's
            e.episode_ids = factory.episode_ids  # type: ignore[attr-defined]
            raise
    return info, factory.episode_ids
