"""Per-axis position DMP (paper eqs. 9-10 and 14-16).

Transformation system (eq. 9), per axis::

    tau^2 xdd = alpha (beta (g - x) - tau xd) + f(z),    f(z) = s sum_i psi_i(z) w_i z   (eq. 10)

with ``s = g - x_0`` (eq. 10's shape-preserving scaling) or ``s = 1`` on a degenerate axis (below).

Discretisation, consistent between fit and rollout
--------------------------------------------------
The demonstration ``x_0 .. x_{T-1}``, sampled every ``dt``, has backward velocities
``v_k = (x_k - x_{k-1}) / dt`` for ``k = 1 .. T-1``, central accelerations
``a_k = (v_{k+1} - v_k) / dt`` and central velocities ``vhat_k = (v_k + v_{k+1}) / 2``; the forcing
target (eq. 14) is ``f_k = tau^2 a_k - alpha (beta (g - x_k) - tau vhat_k)`` at phase
``z_k = z(k dt)``: the ordinary second-order central differences. The integrator solves the same
equation for ``a_k`` from the state at the *start* of the step, with ``vhat_k = v_k + dt a_k / 2``,

    a_k = (alpha beta (g - x_k) - alpha tau v_k + f(z_k)) / (tau^2 + alpha tau dt / 2)
    v_{k+1} = v_k + dt a_k,        x_{k+1} = x_k + dt v_{k+1},

so that with ``f(z_k) = f_k`` it reproduces the demonstration exactly at the demonstration's rate;
at any other ``dt`` it is a second-order (Stormer-Verlet-like) scheme for eq. 9. (Sampling the
forcing at the end of the step instead, as the ``movement_primitives`` library does, leaves an error
floor.)

Boundary conditions (:func:`boundary_velocities`): the rollout starts at rest, so ``v_0 = 0``. At
the end the demonstration is continued with its own end velocity and acceleration,
``v_T = 2 v_{T-1} - v_{T-2}`` (``a_{T-1} = a_{T-2}``), not brought to rest: a demonstration that
ends while still moving would otherwise carry a spurious deceleration ``-v_{T-1} / dt`` in its last
target, a spike the basis cannot represent and the least-squares fit smears over the last basis
functions. For a demonstration that ends at rest both conditions give ``v_T = 0``. What happens
after the end (the forcing term faded out, the attractor settling at the goal) is defined
in :mod:`contact_skills.dmp`.

Degenerate axes
---------------
Eq. 16 divides the target by ``s = g - x_0``, which is ill-conditioned when an axis returns to where
it started (the peg goes down and back up): the weights blow up and a goal change rescales the whole
excursion by ``(g' - x_0) / (g - x_0)``. An axis is therefore scaled by ``g - x_0`` only if
``|g - x_0|`` is at least :data:`SCALE_FRACTION` of the axis' peak-to-peak excursion in the
demonstration and above an absolute floor; otherwise it uses unit scaling, ``s = 1``, and a goal
change on that axis moves the attractor only (the forcing term, the learnt shape, is unchanged). The
trajectory then shifts by the critically damped step response to ``g' - g``: with the default
``tau = T`` that covers ``1 - exp(-alpha/2) (1 + alpha/2)``, about 82 %, of the goal change by the
end of the movement (``alpha = 6.25``); a rollout with ``settle=True`` continues until the rest is
covered too (:meth:`contact_skills.dmp.ContactDMP.rollout`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from contact_skills.core.kernels import jit

__all__ = [
    "POSITION_FLOOR",
    "SCALE_FRACTION",
    "boundary_velocities",
    "forcing",
    "goal_scaling",
    "integrate",
    "regression_target",
    "remaining_excursion",
    "rollout",
    "run_integrator",
    "scale",
    "step",
    "transformation_target",
    "velocity_update",
]

SCALE_FRACTION = 0.1
"""``|g - x_0|`` below this fraction of an axis' excursion selects unit scaling."""

POSITION_FLOOR = 1e-4
"""``|g - x_0|`` below this (m) always selects unit scaling."""


def goal_scaling(
    offset: NDArray[np.float64], excursion: NDArray[np.float64], floor: float
) -> NDArray[np.bool_]:
    """Axes on which the forcing term is scaled by the goal offset (module docstring).

    Parameters
    ----------
    offset
        ``g - x_0`` per axis (for orientation: ``2 log(g^o * conj(q_0))``).
    excursion
        Peak-to-peak range of the demonstration per axis.
    floor
        Absolute threshold on ``|offset|``.

    Returns
    -------
    ndarray of bool
        True where ``|offset| >= max(floor, SCALE_FRACTION * excursion)``.
    """
    return np.abs(offset) >= np.maximum(floor, SCALE_FRACTION * np.asarray(excursion))


def scale(offset: NDArray[np.float64], scaled: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Per-axis factor ``s`` of eq. 10: ``g - x_0`` on scaled axes, 1 on degenerate ones."""
    return np.where(scaled, offset, 1.0)


def boundary_velocities(inner: NDArray[np.float64]) -> NDArray[np.float64]:
    """Backward velocities ``v_0 .. v_T`` (T + 1, n) from the demonstrated
    ``v_1 .. v_{T-1}`` (T - 1, n).

    ``v_0 = 0`` (the rollout starts at rest) and ``v_T = 2 v_{T-1} - v_{T-2}`` (the demonstrated end
    velocity and acceleration carried on; module docstring). Needs ``T >= 3``.
    """
    inner = np.asarray(inner, dtype=float)
    return np.concatenate([np.zeros_like(inner[:1]), inner, 2.0 * inner[-1:] - inner[-2:-1]])


def transformation_target(
    error: NDArray[np.float64],
    v: NDArray[np.float64],
    dt: float,
    tau: float,
    alpha: float,
    beta: float,
) -> NDArray[np.float64]:
    """Forcing target of eq. 14 from goal errors and backward velocities.

    ``f_k = tau^2 (v_{k+1} - v_k) / dt - alpha (beta e_k - tau (v_k + v_{k+1}) / 2)``.

    Parameters
    ----------
    error
        Goal error ``e_k`` (T, n): ``g - x_k`` (or ``2 log(g^o * conj(q_k))``, eq. 17).
    v
        Backward velocities ``v_0 .. v_T`` (T + 1, n).
    """
    return tau**2 * np.diff(v, axis=0) / dt - alpha * (beta * error - tau * 0.5 * (v[:-1] + v[1:]))


def regression_target(
    x: NDArray[np.float64],
    dt: float,
    z: NDArray[np.float64],
    scaled: NDArray[np.bool_],
    tau: float,
    alpha: float,
    beta: float,
) -> NDArray[np.float64]:
    """``F`` of eq. 16 for positions ``x`` (T, 3): ``f_tar(t) / (s z(t))``, goal ``g = x_{T-1}``."""
    v = boundary_velocities(np.diff(x, axis=0) / dt)
    f = transformation_target(x[-1] - x, v, dt, tau, alpha, beta)
    return f / (scale(x[-1] - x[0], scaled) * z[:, None])


@jit
def velocity_update(error, v, f, dt, tau, alpha, beta):  # type: ignore[no-untyped-def]
    """One velocity step of eq. 9 with the forcing sampled at the start of the step.

    ``v + dt (alpha beta e - alpha tau v + f) / (tau^2 + alpha tau dt / 2)`` (module docstring).
    """
    return v + dt * (alpha * beta * error - alpha * tau * v + f) / (
        tau * tau + 0.5 * alpha * tau * dt
    )


@jit
def step(x, v, f, g, dt, tau, alpha, beta):  # type: ignore[no-untyped-def]
    """One integration step of eq. 9: ``(x_k, v_k) -> (x_{k+1}, v_{k+1})`` for forcing
    ``f = f(z_k)``.

    Scalars or arrays (per axis).
    """
    v_next = velocity_update(g - x, v, f, dt, tau, alpha, beta)
    return x + dt * v_next, v_next


@jit
def integrate(x0, v0, g, forcing, dt, tau, alpha, beta, out):  # type: ignore[no-untyped-def]
    """Integrate eq. 9 from ``(x0, v0)``, writing ``x_k`` into ``out`` (T, n); returns ``v_{T-1}``.

    Step ``k`` uses ``forcing[k]`` (T, n); the last row is not used (it drives the step after).
    """
    v_end = np.empty(x0.shape[0])
    for j in range(x0.shape[0]):
        x = x0[j]
        v = v0[j]
        out[0, j] = x
        for k in range(out.shape[0] - 1):
            x, v = step(x, v, forcing[k, j], g[j], dt, tau, alpha, beta)
            out[k + 1, j] = x
        v_end[j] = v
    return v_end


def forcing(
    psi_w: NDArray[np.float64],
    z: NDArray[np.float64],
    x0: NDArray[np.float64],
    g: NDArray[np.float64],
    scaled: NDArray[np.bool_],
) -> NDArray[np.float64]:
    """Forcing term ``f(z) = s sum_i psi_i(z) w_i z`` of eq. 10 (T, 3).

    Parameters
    ----------
    psi_w
        ``sum_i psi_i(z_k) w_i`` (T, 3) at the phases ``z`` (T,).
    x0, g
        Start and goal of the movement: ``s = g - x0`` on the ``scaled`` axes, so a new ``g`` or
        ``x0`` rescales the shape (eq. 10), and 1 on degenerate ones.
    """
    return np.ascontiguousarray(scale(np.asarray(g) - x0, scaled) * psi_w * np.asarray(z)[:, None])


def rollout(
    f: NDArray[np.float64],
    x: NDArray[np.float64],
    v: NDArray[np.float64],
    g: NDArray[np.float64],
    dt: float,
    tau: float,
    alpha: float,
    beta: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Positions (T, 3) of eq. 9 from the state ``(x, v)`` towards ``g``, every ``dt`` s.

    ``f`` (T, 3) is the forcing term at the samples (:func:`forcing`); returns the positions (the
    first is ``x``) and the velocity at the last one, from which a rollout can be continued.
    """
    return run_integrator(integrate, 3, f, x, v, g, dt, tau, alpha, beta)


def run_integrator(kernel, width: int, f: NDArray[np.float64], x: NDArray[np.float64],
                   rate: NDArray[np.float64], g: NDArray[np.float64], dt: float, tau: float,
                   alpha: float, beta: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Run a compiled ``integrate(x0, rate0, g, forcing, dt, tau, alpha, beta, out)`` kernel
    (this module's or the quaternion DMP's) into a new (T, ``width``) array: ``(out, rate at
    the last sample)``."""
    out = np.empty((len(f), width))
    rate_end = kernel(np.asarray(x, dtype=float), np.asarray(rate, dtype=float),
                      np.asarray(g, dtype=float), np.ascontiguousarray(f, dtype=float), dt, tau,
                      alpha, beta, out)
    return out, rate_end


def remaining_excursion(
    error: NDArray[np.float64], velocity: NDArray[np.float64], tau: float, alpha: float, beta: float
) -> NDArray[np.float64]:
    """``|e| + |v| tau / sqrt(alpha beta)`` per sample: how far eq. 9 may still go without forcing.

    ``error`` and ``velocity`` are (T, n) (goal errors and velocities; for orientation the rotation
    vector ``2 log(g^o * conj(q))`` and ``omega``). Without forcing eq. 9 is a linear spring with
    natural frequency ``w_n = sqrt(alpha beta) / tau``; critically damped (``beta = alpha / 4``),
    its error from ``(e, v)`` stays below ``|e| + |e + v / w_n| / e_1`` (``e_1`` = Euler's number),
    at most ``1 + 1 / e_1`` times this measure, and decays to zero. The rollout stops settling once
    it is below the tolerance (:meth:`contact_skills.dmp.ContactDMP.rollout`).
    """
    omega_n = np.sqrt(alpha * beta) / tau
    return np.linalg.norm(error, axis=-1) + np.linalg.norm(velocity, axis=-1) / omega_n
