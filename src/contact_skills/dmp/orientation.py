"""Quaternion DMP (paper eqs. 17-18, after Ude, Nemec, Petric and Morimoto, ICRA 2014).

Transformation system::

    tau^2 omega_dot = alpha (beta 2 log(g^o * conj(q)) - tau omega) + f^o(z)             (eq. 17)
    f^o(z) = D_o sum_i psi_i(z) w^o_i z,     D_o = diag(2 log(g^o * conj(q_0)))           (eq. 18)
    q_{k+1} = exp(dt omega_{k+1} / 2) * q_k                                               (eq. 8)

Two readings of the paper follow Ude et al.: the damping term is ``tau omega`` (Ude's ``eta``; the
paper's eq. 17 drops the ``tau`` that eq. 9 has), and ``D_o`` uses the *initial* orientation
``q_0``, the quaternion counterpart of ``g - x_0`` (eq. 18's ``conj(q)``). The factor 2 makes
``D_o`` the rotation vector from ``q_0`` to ``g^o``, matching the attractor term. Logarithms of
``g^o * conj(q)`` take the shorter way round (``q`` and ``-q`` are the same rotation).

The discretisation is that of :mod:`contact_skills.dmp.position` with angular velocities in place of
velocities: backward angular velocities ``omega_k = 2 log(q_k * conj(q_{k-1})) / dt`` (eq. 7), with
the same boundary conditions (``omega_0 = 0``, ``omega_T = 2 omega_{T-1} - omega_{T-2}``), give the
target; the integrator applies the same velocity update and then
eq. 8, so a rollout at the demonstration's rate reproduces it exactly. A degenerate axis of ``D_o``
(small net rotation about it compared with the excursion) uses unit scaling, as for positions.

Unlike eq. 9 the quaternion system is not linear, so the ``D_o`` rescaling keeps the shape only
approximately, and a new goal is not reached exactly at the end of the movement; with the forcing
term faded out after the end, eq. 17 is the rotational spring of Ude et al., which converges to
``g^o`` from any orientation less than 180 degrees from it (``settle=True`` of
:meth:`contact_skills.dmp.ContactDMP.rollout`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from contact_skills.core.kernels import jit, qconj, qexp, qlog, qmul, qnormalize
from contact_skills.core.spatial import angular_velocity, quat_conj, quat_mul, quat_to_rotvec
from contact_skills.dmp.position import (
    boundary_velocities,
    run_integrator,
    scale,
    transformation_target,
    velocity_update,
)

__all__ = [
    "ORIENTATION_FLOOR",
    "forcing",
    "goal_error",
    "integrate",
    "regression_target",
    "rollout",
    "step",
]

ORIENTATION_FLOOR = 1e-3
"""A net rotation below this (rad) about an axis always selects unit scaling."""


def goal_error(g: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
    """``2 log(g * conj(q))`` (..., 3), the shorter way round: the attractor error of eq. 17."""
    return quat_to_rotvec(quat_mul(g, quat_conj(q)))


def regression_target(
    q: NDArray[np.float64],
    dt: float,
    z: NDArray[np.float64],
    scaled: NDArray[np.bool_],
    tau: float,
    alpha: float,
    beta: float,
) -> NDArray[np.float64]:
    """``F`` of eq. 16 for quaternions ``q`` (T, 4): ``f^o_tar / (D_o z)``, goal
    ``g^o = q_{T-1}``."""
    omega = boundary_velocities(angular_velocity(q[:-1], q[1:], dt))
    f = transformation_target(goal_error(q[-1], q), omega, dt, tau, alpha, beta)
    return f / (scale(goal_error(q[-1], q[0]), scaled) * z[:, None])


@jit
def step(q, omega, f, g, dt, tau, alpha, beta):  # type: ignore[no-untyped-def]
    """One integration step of eqs. 17 and 8: ``(q_k, omega_k) -> (q_{k+1}, omega_{k+1})``."""
    dq = qmul(g, qconj(q))
    if dq[0] < 0.0:  # the shorter way round
        dq = -dq
    half_error = qlog(dq)
    omega_next = np.empty(3)
    for j in range(3):
        omega_next[j] = velocity_update(2.0 * half_error[j], omega[j], f[j], dt, tau, alpha, beta)
    return qnormalize(qmul(qexp(0.5 * dt * omega_next), q)), omega_next


@jit
def integrate(q0, omega0, g, forcing, dt, tau, alpha, beta, out):  # type: ignore[no-untyped-def]
    """Integrate eq. 17 from ``(q0, omega0)``, writing ``q_k`` into ``out`` (T, 4); returns the last
    ``omega``. Step ``k`` uses ``forcing[k]`` (T, 3); the last row is not used."""
    q = q0.copy()
    omega = omega0.copy()
    out[0] = q
    for k in range(out.shape[0] - 1):
        q, omega = step(q, omega, forcing[k], g, dt, tau, alpha, beta)
        out[k + 1] = q
    return omega


def forcing(
    psi_w: NDArray[np.float64],
    z: NDArray[np.float64],
    q0: NDArray[np.float64],
    g: NDArray[np.float64],
    scaled: NDArray[np.bool_],
) -> NDArray[np.float64]:
    """Forcing term ``f^o(z) = D_o sum_i psi_i(z) w^o_i z`` of eq. 18 (T, 3).

    ``psi_w`` is ``sum_i psi_i(z_k) w^o_i`` (T, 3) at the phases ``z`` (T,); ``D_o`` is computed
    from the start ``q0`` and the goal ``g``, as ``g - x_0`` is for positions.
    """
    d_o = scale(goal_error(g, q0), scaled)
    return np.ascontiguousarray(d_o * psi_w * np.asarray(z)[:, None])


def rollout(
    f: NDArray[np.float64],
    q: NDArray[np.float64],
    omega: NDArray[np.float64],
    g: NDArray[np.float64],
    dt: float,
    tau: float,
    alpha: float,
    beta: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Unit, sign-continuous quaternions (T, 4) of eq. 17 from ``(q, omega)`` towards ``g``.

    ``f`` (T, 3) is the forcing term at the samples (:func:`forcing`); returns the quaternions (the
    first is ``q``) and the angular velocity at the last one, from which a rollout can be continued.
    """
    return run_integrator(integrate, 4, f, q, omega, g, dt, tau, alpha, beta)
