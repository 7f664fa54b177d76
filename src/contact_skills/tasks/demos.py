"""Record a simulated demonstration of a task (paper Sec. II, stage 1: kinesthetic teaching).

The task's robot is built from its scene, put at the task's start pose, and the simulated person
of :mod:`contact_skills.tasks.teacher` hand-guides it through the task's waypoints while the
robot records its TCP pose and flange wrench at 1 kHz. Everything random (the person's speed and
tremor, the F/T sensor noise) comes from one seed.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from contact_skills.core.demonstration import Demonstration
from contact_skills.runtime.task import Task, get_task
from contact_skills.tasks.teacher import HumanArm

__all__ = ["make_demonstration"]


def make_demonstration(task: str | Task, seed: int = 0, *, arm: HumanArm | None = None,
                       progress: Callable[[int, int], None] | None = None) -> Demonstration:
    """A simulated teacher's demonstration of ``task``.

    Parameters
    ----------
    task
        A :class:`~contact_skills.runtime.task.Task` or a registered task's name
        (:func:`~contact_skills.runtime.task.get_task`).
    seed
        Seeds ``numpy.random.SeedSequence(seed)``, whose two children drive the person (speed
        variation, tremor) and the F/T sensor noise: the same seed gives the same demonstration.
    arm
        The person's arm (default: the task's ``teacher_arm``); a different one is recorded in
        the demonstration's ``meta["teacher"]``, so that it can be found again.
    progress
        ``progress(i, n)``, called every 500 samples (for progress bars).

    Returns
    -------
    Demonstration
        At the robot's 1 kHz, ``source="simulated teacher"``, ``meta={"seed": seed}`` (and
        ``"teacher"`` for a non-default arm).
    """
    from contact_skills.sim.mujoco_panda import SimulatedPanda
    from contact_skills.tasks.teacher import GuidingPlan, record_demonstration

    task = get_task(task)
    person, sensor = np.random.SeedSequence(int(seed)).spawn(2)
    robot = SimulatedPanda(task.build_spec(), seed=int(sensor.generate_state(1)[0]),
                           n_substeps=task.n_substeps)
    p0, q0 = task.start_pose()
    robot.reset_to_pose(p0, q0)
    plan = GuidingPlan.from_waypoints(p0, q0, task.demonstration_waypoints(),
                                      np.random.default_rng(person),
                                      arm=task.teacher_arm if arm is None else arm)
    demo = record_demonstration(robot, plan, task=task.name, progress=progress,
                                notes=f"simulated teacher, seed {seed}")
    demo.meta["seed"] = int(seed)
    if arm is not None and arm != task.teacher_arm:
        demo.meta["teacher"] = dataclasses.asdict(arm)
    return demo
