"""The apparent mass at the TCP (robot/dynamics.py) against MuJoCo's own forward dynamics."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from contact_skills.runtime import get_task
from contact_skills.sim.dynamics import apparent_mass
from contact_skills.sim.mujoco_panda import SimulatedPanda


@pytest.fixture(scope="module")
def robot() -> SimulatedPanda:
    task = get_task("peg-in-hole")
    r = SimulatedPanda(task.build_spec(), n_substeps=task.n_substeps)
    p, q = task.start_pose()
    r.reset_to_pose(p, q)
    return r


@pytest.mark.parametrize("u", [(0, 0, 1), (1, 0, 0), (0, 1, 0), (1, 1, 1)])
def test_apparent_mass_is_the_force_over_the_acceleration_it_causes(robot, u):
    """A force f u applied at the TCP of the arm at rest (gravity, actuators, constraints and
    passive forces off)
    accelerates the TCP by a with u.a = f / m_u: MuJoCo's forward dynamics agree with
    1 / (u^T J M^-1 J^T u)."""
    m, d = robot.model, mujoco.MjData(robot.model)
    d.qpos[:] = robot.data.qpos
    u = np.asarray(u, float) / np.linalg.norm(u)
    m_u = apparent_mass(m, d, u)
    saved = (m.opt.gravity.copy(), m.opt.disableflags)
    try:
        m.opt.gravity[:] = 0.0
        for flag in ("mjDSBL_CONSTRAINT", "mjDSBL_ACTUATION", "mjDSBL_SPRING", "mjDSBL_DAMPER"):
            m.opt.disableflags |= getattr(mujoco.mjtDisableBit, flag)
        d.qvel[:] = 0.0
        d.ctrl[:] = 0.0
        site = m.site("tcp").id
        mujoco.mj_forward(m, d)
        force = 2.0 * u
        torque_at_com = np.cross(d.site_xpos[site] - d.xipos[m.site_bodyid[site]], force)
        d.xfrc_applied[m.site_bodyid[site]] = np.concatenate([force, torque_at_com])
        mujoco.mj_forward(m, d)
        jac = np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jac, None, site)
        accel = jac @ d.qacc  # the TCP's acceleration at rest (no velocity terms)
    finally:
        m.opt.gravity[:], m.opt.disableflags = saved
    assert u @ accel == pytest.approx(2.0 / m_u, rel=1e-6)


def test_rotor_inertia_adds_to_the_apparent_mass(robot):
    """The reflected rotor inertia (armature) can only add mass, and along the peg's insertion
    axis the link-side mass is a few kilograms (the arm's own links)."""
    for u in ((0, 0, 1), (1, 0, 0), (0, 1, 0)):
        with_rotors = apparent_mass(robot.model, robot.data, u)
        links = apparent_mass(robot.model, robot.data, u, armature=False)
        assert 0.3 < links < with_rotors < 20.0
    with pytest.raises(ValueError, match="non-zero"):
        apparent_mass(robot.model, robot.data, (0, 0, 0))
