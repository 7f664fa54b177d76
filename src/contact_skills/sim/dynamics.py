"""The arm's apparent (operational-space) mass at the TCP: what an impact at the tool meets.

For a contact at the TCP pushing along the unit direction ``u`` (base frame), with the arm
otherwise free, the mass the contact accelerates is (Khatib 1987, operational-space inertia)::

    m_u = 1 / (u^T J_v M(q)^-1 J_v^T u)

with ``J_v`` the translational Jacobian of the TCP point and ``M(q)`` the joint-space inertia.
``M`` of the simulated Panda includes each joint's reflected rotor inertia (MuJoCo's
``armature``), which is right for slow interaction, where the harmonic drives are stiff next to
the forces involved. At impact time scales the drives' elasticity lets the link move before the
rotor follows, so the link-side mass (``armature=False``) bounds the impact mass from below; the
rigid model with armature bounds it from above. A model with elastic joints
(:func:`contact_skills.sim.panda.add_joint_elasticity`) keeps the rotors on their own joints;
``armature=True`` then adds their inertia back onto the links, so that both models give the same
two bounds.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from contact_skills.sim.panda import JOINT_NAMES, ROTOR_NAMES

__all__ = ["apparent_mass"]


def apparent_mass(model: mujoco.MjModel, data: mujoco.MjData, direction: ArrayLike, *,
                  site: str = "tcp", armature: bool = True) -> float:
    """Apparent mass (kg) at ``site`` along the base-frame ``direction`` for the arm's joints
    (the first ``model.nv`` dofs that belong to the arm: hinge joints of bodies ``link1..7``) in
    the configuration of ``data`` (module docstring); ``armature=False`` leaves out the rotors'
    reflected inertia."""
    u = np.asarray(direction, dtype=float).reshape(3)
    norm = np.linalg.norm(u)
    if not norm > 0:
        raise ValueError(f"direction must be non-zero, got {u.tolist()}")
    u = u / norm
    mujoco.mj_forward(model, data)
    dofs = [model.jnt_dofadr[model.joint(name).id] for name in JOINT_NAMES]
    M = np.zeros((model.nv, model.nv))
    try:  # MuJoCo >= 3.4 takes the data, older versions its sparse qM
        mujoco.mj_fullM(model, data, M)
    except TypeError:
        mujoco.mj_fullM(model, M, data.qM)
    M = M[np.ix_(dofs, dofs)] - np.diag(model.dof_armature[dofs])  # links only
    if armature:
        rotors = dofs
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, ROTOR_NAMES[0]) >= 0:
            rotors = [model.jnt_dofadr[model.joint(name).id] for name in ROTOR_NAMES]
        M = M + np.diag(model.dof_armature[rotors])
    jac = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jac, None, model.site(site).id)
    Jv = jac[:, dofs]
    return float(1.0 / (u @ Jv @ np.linalg.solve(M, Jv.T) @ u))
