"""The arm's apparent mass at each task's start, which the report gives beside the tables: the
mass a first contact meets."""

from __future__ import annotations

from typing import Any

from contact_skills.experiments.settings import PEG, STRIP

__all__ = ["apparent_masses"]


def apparent_masses() -> dict[str, Any]:
    """The arm's apparent mass (kg) at each task's start pose along base x, y and z, with and
    without the rotors' reflected inertia (:mod:`contact_skills.sim.dynamics`): the mass a
    first contact meets, bounded above by the rigid model and below by the links alone."""
    from contact_skills.runtime import get_task
    from contact_skills.sim.dynamics import apparent_mass
    from contact_skills.sim.mujoco_panda import SimulatedPanda

    out = {}
    for name in (PEG, STRIP):
        task = get_task(name)
        robot = SimulatedPanda(task.build_spec(), n_substeps=task.n_substeps)
        robot.reset_to_pose(*task.start_pose())
        out[name] = {which: {axis: apparent_mass(robot.model, robot.data, u, armature=arm)
                             for axis, u in (("x", (1, 0, 0)), ("y", (0, 1, 0)), ("z", (0, 0, 1)))}
                     for which, arm in (("with rotors", True), ("links only", False))}
    return out
