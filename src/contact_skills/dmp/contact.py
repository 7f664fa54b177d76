"""ContactDMP: position, orientation and wrench DMPs on one phase and one basis (paper Sec. III-D).

Commissioning (:meth:`ContactDMP.fit`): phase (eq. 13), truncated basis (eqs. 11-12), targets of the
12 channels (3 position, eq. 14-16; 3 orientation, eqs. 17-18; 6 wrench, eq. 19), one banded ridge
solve of eq. 16 for all of them. Execution (:meth:`ContactDMP.rollout`): the basis at the rollout's
phases, the 12 regressed channels in one pass, then the position and quaternion integrators; with
``settle=True`` the integrators continue past the end, the forcing term faded out, until the
attractor has reached the goal (:mod:`contact_skills.dmp`, "Convergence").
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_skills.core.demonstration import Demonstration
from contact_skills.core.spatial import angular_velocity, quat_normalize
from contact_skills.dmp import orientation, position, wrench
from contact_skills.dmp.basis import (
    DEFAULT_RIDGE,
    GATE_WIDTH,
    Basis,
    fit_weights,
    forcing_gate,
    phase,
)

__all__ = [
    "MAX_ROLLOUT_SAMPLES",
    "SETTLE_ORIENTATION_TOL",
    "SETTLE_POSITION_TOL",
    "SETTLE_TIME_CONSTANTS",
    "ContactDMP",
    "Reference",
    "RegressionProblem",
    "regression_problem",
]

MAX_ROLLOUT_SAMPLES = 100_000_000
"""A rollout longer than this many samples is refused (a ``dt`` that small is a mistake)."""

SETTLE_POSITION_TOL = 1e-5
"""Default position tolerance (m) of a settled rollout: a tenth of the Franka Panda's specified
position repeatability (0.1 mm), so the settled reference is at the goal as far as the robot can
tell."""

SETTLE_ORIENTATION_TOL = 1e-4
"""Default orientation tolerance (rad) of a settled rollout: at a 0.1 m lever arm, the position
tolerance."""

SETTLE_TIME_CONSTANTS = 30.0
"""Default cap on settling, in attractor time constants ``tau / sqrt(alpha beta)`` after the end.

Without forcing, a critically damped error decays as ``(1 + w t) exp(-w t)``: 3e-12 after 30 time
constants, so the cap is reached only from an end state some 1e7 tolerances from the goal.
"""

_UNIFORM_TOLERANCE = 0.01  # allowed jitter of the demonstration's sample period, relative


@dataclass(frozen=True)
class Reference:
    """A rolled-out reference, sampled every ``dt`` from ``t = 0`` (read-only arrays).

    Attributes
    ----------
    t
        Time (T,) in s since the start of the movement.
    positions
        ``x_d`` (T, 3), base frame, m.
    quaternions
        ``q_d`` (T, 4), unit, scalar first, sign-continuous.
    wrenches
        ``F_d`` (T, 6), TCP frame, N and Nm.
    """

    t: NDArray[np.float64]
    positions: NDArray[np.float64]
    quaternions: NDArray[np.float64]
    wrenches: NDArray[np.float64]

    def __post_init__(self) -> None:
        for name in ("t", "positions", "quaternions", "wrenches"):
            getattr(self, name).flags.writeable = False

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True)
class RegressionProblem:
    """Eq. 16 for one demonstration: the basis, the phases ``z`` (T,) and the targets ``F`` (T, 12).

    Columns of ``targets``: 3 position (eq. 14-16), 3 orientation (eqs. 17-18), 6 wrench (eq. 19).
    ``position_scaled`` and ``orientation_scaled`` mark the axes with goal scaling.
    """

    basis: Basis
    z: NDArray[np.float64]
    targets: NDArray[np.float64]
    alpha: float
    beta: float
    position_scaled: NDArray[np.bool_]
    orientation_scaled: NDArray[np.bool_]


def regression_problem(
    demo: Demonstration,
    n_basis: int,
    *,
    alpha_z: float = 1.0,
    tau: float | None = None,
    alpha: float = 6.25,
    beta: float | None = None,
) -> RegressionProblem:
    """Phase, basis and the 12 regression targets of a demonstration
    (see :meth:`ContactDMP.fit`)."""
    beta = alpha / 4.0 if beta is None else beta
    t = np.asarray(demo.t, dtype=float)
    if len(t) < 3:
        raise ValueError(f"a demonstration needs at least 3 samples to fit a DMP, got {len(t)}")
    if isinstance(n_basis, bool) or not isinstance(n_basis, (int, np.integer)):
        raise ValueError(  # noqa: TRY004 - API says ValueError
            f"n_basis must be an integer, got {n_basis!r}"
        )
    if not 1 <= n_basis <= len(t):
        raise ValueError(
            f"n_basis must be between 1 and the number of samples ({len(t)}), got {n_basis}"
        )
    for name, value in (("alpha", alpha), ("beta", beta)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be positive and finite, got {value!r}")
    duration = float(t[-1] - t[0])
    dt = duration / (len(t) - 1)
    if not dt > 0 or np.max(np.abs(np.diff(t) - dt)) > _UNIFORM_TOLERANCE * dt:
        raise ValueError("the demonstration must be uniformly sampled in time; resample it first")
    basis = Basis(int(n_basis), duration, duration if tau is None else float(tau), float(alpha_z))
    tau = basis.tau

    x, q = demo.positions, demo.quaternions
    position_scaled = position.goal_scaling(
        x[-1] - x[0], np.ptp(x, axis=0), position.POSITION_FLOOR
    )
    orientation_scaled = position.goal_scaling(
        orientation.goal_error(q[-1], q[0]),
        np.ptp(orientation.goal_error(q, q[0]), axis=0),
        orientation.ORIENTATION_FLOOR,
    )
    z = phase(np.arange(len(t)) * dt, tau, basis.alpha_z)
    targets = np.hstack(
        [
            position.regression_target(x, dt, z, position_scaled, tau, alpha, beta),
            orientation.regression_target(q, dt, z, orientation_scaled, tau, alpha, beta),
            wrench.regression_target(demo.wrenches),
        ]
    )
    return RegressionProblem(
        basis=basis,
        z=z,
        targets=targets,
        alpha=float(alpha),
        beta=float(beta),
        position_scaled=position_scaled,
        orientation_scaled=orientation_scaled,
    )


@dataclass(frozen=True)
class ContactDMP:
    """A fitted contact DMP. Build it with :meth:`fit` or :meth:`from_arrays`.

    Time is in seconds and ``tau`` is in seconds (see :mod:`contact_skills.dmp`). Attributes are the
    scalar parameters of :meth:`fit`, the demonstration's start and goal poses ``x0, g, q0, g_o``,
    the goal-scaling masks of :mod:`~contact_skills.dmp.position` and the weights
    ``w_position`` (N, 3), ``w_orientation`` (N, 3), ``w_wrench`` (N, 6).
    """

    n_basis: int
    alpha_z: float
    tau: float
    alpha: float
    beta: float
    ridge: float
    duration: float
    x0: NDArray[np.float64]
    g: NDArray[np.float64]
    q0: NDArray[np.float64]
    g_o: NDArray[np.float64]
    position_scaled: NDArray[np.bool_]
    orientation_scaled: NDArray[np.bool_]
    w_position: NDArray[np.float64]
    w_orientation: NDArray[np.float64]
    w_wrench: NDArray[np.float64]

    @property
    def basis(self) -> Basis:
        """The phase basis (eqs. 11-13) the weights belong to."""
        return Basis(self.n_basis, self.duration, self.tau, self.alpha_z)

    @classmethod
    def fit(
        cls,
        demo: Demonstration,
        n_basis: int,
        *,
        alpha_z: float = 1.0,
        tau: float | None = None,
        alpha: float = 6.25,
        beta: float | None = None,
        ridge: float = DEFAULT_RIDGE,
    ) -> ContactDMP:
        """Fit all 12 channels of a demonstration (paper Sec. III-D, commissioning).

        Parameters
        ----------
        demo
            Uniformly sampled demonstration (at least 3 samples); its first pose is ``(x_0, q_0)``
            and its last the goal ``(g, g^o)``.
        n_basis
            ``N``, between 1 and the number of samples.
        alpha_z
            Phase decay of eq. 13 (paper: 1).
        tau
            Time constant in s of eqs. 9, 13 and 17; default: the demonstration's duration, so that
            the phase ends at ``exp(-alpha_z)`` whatever the duration and rate.
        alpha, beta
            Gains of eq. 9 (paper: 6.25); ``beta`` defaults to ``alpha / 4``, critical damping.
        ridge
            Ridge of eq. 16 relative to the mean diagonal of ``Psi^T Psi``
            (:mod:`contact_skills.dmp.basis`); the default 1e-6 keeps the weights moderate and the
            solve well conditioned, for an accuracy cost below the robot's repeatability (smaller
            ridges fit slightly closer with much larger weights). 0 is allowed but ill-posed for
            large ``n_basis``.

        Raises
        ------
        ValueError
            For out-of-range parameters or a demonstration that is too short or not uniformly
            sampled.
        """
        problem = regression_problem(
            demo, n_basis, alpha_z=alpha_z, tau=tau, alpha=alpha, beta=beta
        )
        if not (np.isfinite(ridge) and ridge >= 0):
            raise ValueError(f"ridge must be non-negative and finite, got {ridge!r}")
        basis = problem.basis
        w = fit_weights(basis.rows(problem.z), problem.targets, ridge)
        x, q = demo.positions, demo.quaternions
        return cls(
            n_basis=basis.n_basis,
            alpha_z=basis.alpha_z,
            tau=basis.tau,
            alpha=problem.alpha,
            beta=problem.beta,
            ridge=float(ridge),
            duration=basis.duration,
            x0=x[0].copy(),
            g=x[-1].copy(),
            q0=q[0].copy(),
            g_o=q[-1].copy(),
            position_scaled=problem.position_scaled,
            orientation_scaled=problem.orientation_scaled,
            w_position=w[:, :3].copy(),
            w_orientation=w[:, 3:6].copy(),
            w_wrench=w[:, 6:].copy(),
        )

    def retarget(self, offset: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Move the position goal by ``offset`` (3,) (e.g. to a measured hole or strip position):
        ``(start_shift, goal)``, where the robot should start at the demonstrated start plus
        ``start_shift`` and roll out with ``goal``.

        On an axis with goal scaling (eq. 10) the new goal alone keeps the path's shape, scaled
        by ``(g' - x_0) / (g - x_0)``: ``start_shift`` is 0 there. On a degenerate axis (the
        demonstration returns to its start, :mod:`contact_skills.dmp` "Goal scaling") a new goal
        only moves the attractor's target, which the trajectory reaches late (the attractor's
        time constant is a third of the movement); there the movement is translated instead,
        start and goal together, so the whole path (the insertion in the middle included) moves
        by the offset. Because eq. 9 is linear and the unscaled forcing term does not depend on
        the start, a translated start and goal translate the rollout exactly.
        """
        off = np.asarray(offset, dtype=float).reshape(3)
        if not np.all(np.isfinite(off)):
            raise ValueError(f"goal offset must be finite, got {off.tolist()}")
        start_shift = np.where(self.position_scaled, 0.0, off)
        return start_shift, self.g + off

    def rollout(
        self,
        dt: float = 1e-3,
        goal: ArrayLike | tuple[ArrayLike, ArrayLike] | None = None,
        tau: float | None = None,
        start: tuple[ArrayLike, ArrayLike] | None = None,
        *,
        settle: bool = False,
        settle_tol: tuple[float, float] = (SETTLE_POSITION_TOL, SETTLE_ORIENTATION_TOL),
        max_settle_time: float | None = None,
    ) -> Reference:
        """Integrate the DMP (paper Sec. III-D, execution) into a reference sampled every ``dt``.

        Parameters
        ----------
        dt
            Sample period in s (any rate: the phase is continuous in time).
        goal
            ``None`` (the demonstrated goal), a position goal (3,), or a pose ``(p, q)``. The shape
            is kept by the ``g - x_0`` scaling of eqs. 10 and 18 on non-degenerate axes.
        tau
            Time constant in s; default: the fitted one. The movement lasts
            ``duration * tau / self.tau``: a larger ``tau`` is slower, with the same path.
        start
            ``None`` (the demonstrated start ``(x_0, q_0)``) or the pose ``(p, q)`` the robot is
            actually at: the DMP starts there and converges to the goal (eqs. 9 and 17 with a new
            ``x_0``), so a reference never begins with a jump.
        settle
            ``False``: the reference ends with the movement, at ``duration * tau / self.tau`` (the
            paper's execution). ``True``: it continues on the same grid, the phase held and the
            forcing term faded out (:mod:`contact_skills.dmp`, "Convergence"), until the attractor
            has settled: the first sample, once the forcing term is zero, at which
            ``|g - x| + |xd| / w_n <= settle_tol[0]`` and the same for the rotation vector to
            ``g^o`` and ``omega`` with ``settle_tol[1]``
            (:func:`~contact_skills.dmp.position.remaining_excursion`). The wrench holds its value
            at the end of the movement.
        settle_tol
            Position (m) and orientation (rad) tolerances of ``settle``; defaults
            :data:`SETTLE_POSITION_TOL`, :data:`SETTLE_ORIENTATION_TOL`.
        max_settle_time
            Hard cap in s on the time after the end of the movement; default
            :data:`SETTLE_TIME_CONSTANTS` attractor time constants. A rollout that reaches it
            ends there with a ``RuntimeWarning``.

        Returns
        -------
        Reference
            ``t = 0, dt, ...`` up to the scaled duration (or the settled sample), positions,
            quaternions and wrenches.
        """
        tau, cap, tol = self._rollout_settings(dt, tau, settle_tol, max_settle_time)
        g, g_o = self._goal(goal)
        x0, q0 = (self.x0, self.q0) if start is None else self._pose(start, "start")
        span = self.duration * tau / self.tau
        n_tail = math.ceil(cap / dt - 1e-9) if settle else 0
        if (span + (cap if settle else 0.0)) / dt >= MAX_ROLLOUT_SAMPLES:
            raise ValueError(
                f"dt = {dt} gives more than {MAX_ROLLOUT_SAMPLES} samples over {span} s"
            )
        t = np.arange(int(np.floor(span / dt + 1e-9)) + 1) * dt
        z = phase(t, tau, self.alpha_z)
        weights = np.hstack([self.w_position, self.w_orientation, self.w_wrench])
        psi_w = self.basis.evaluate(z, weights)
        f_p = position.forcing(psi_w[:, :3], z, x0, g, self.position_scaled)
        f_o = orientation.forcing(psi_w[:, 3:6], z, q0, g_o, self.orientation_scaled)
        gains = (dt, tau, self.alpha, self.beta)
        x, v = position.rollout(f_p, x0, np.zeros(3), g, *gains)
        q, omega = orientation.rollout(f_o, q0, np.zeros(3), g_o, *gains)
        w = wrench.rollout(psi_w[:, 6:])
        if settle:
            # past the end: the phase held at z(span), the forcing term faded out by the gate
            z_end = phase(np.array([span]), tau, self.alpha_z)
            psi_end = self.basis.evaluate(z_end, weights)
            ends = (
                position.forcing(psi_end[:, :3], z_end, x0, g, self.position_scaled)[0],
                orientation.forcing(psi_end[:, 3:6], z_end, q0, g_o, self.orientation_scaled)[0],
            )
            x_tail, q_tail = _settle((x[-1], v, f_p[-1]), (q[-1], omega, f_o[-1]), ends,
                                     (g, g_o), len(t) - 1, span, n_tail, tol, gains)
            n = len(x_tail)
            t = np.concatenate([t, (len(t) + np.arange(n)) * dt])
            x, q = np.vstack([x, x_tail]), np.vstack([q, q_tail])
            w = np.vstack([w, np.repeat(wrench.rollout(psi_end[:, 6:]), n, axis=0)])
        return Reference(t=t, positions=x, quaternions=q, wrenches=w)

    def _rollout_settings(self, dt: float, tau: float | None, settle_tol: tuple[float, float],
                          max_settle_time: float | None) -> tuple[float, float, NDArray]:
        """``rollout``'s checked ``(tau, settle cap, settle tolerances)``."""
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be positive and finite, got {dt!r}")
        tau = self.tau if tau is None else float(tau)
        if not (np.isfinite(tau) and tau > 0):
            raise ValueError(f"tau must be positive and finite, got {tau!r}")
        time_constant = tau / math.sqrt(self.alpha * self.beta)
        cap = SETTLE_TIME_CONSTANTS * time_constant if max_settle_time is None else max_settle_time
        if not (np.isfinite(cap) and cap >= 0):
            raise ValueError(f"max_settle_time must be non-negative and finite, got {cap!r}")
        tol = np.asarray(settle_tol, dtype=float)
        if tol.shape != (2,) or not np.all(np.isfinite(tol) & (tol > 0)):
            raise ValueError(f"settle_tol must be two positive tolerances, got {settle_tol!r}")
        return tau, cap, tol

    def _goal(
        self, goal: ArrayLike | tuple[ArrayLike, ArrayLike] | None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if goal is None:
            return self.g, self.g_o
        if isinstance(goal, tuple) and len(goal) == 2:
            return self._pose(goal, "goal")
        return self._pose((goal, self.g_o), "goal")

    @staticmethod
    def _pose(
        pose: tuple[ArrayLike, ArrayLike], what: str
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        p, q = np.asarray(pose[0], dtype=float), np.asarray(pose[1], dtype=float)
        if q.shape != (4,) or not np.all(np.isfinite(q)):
            raise ValueError(
                f"{what} orientation must be a finite quaternion (4,), got shape {q.shape}"
            )
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"{what} position must be finite with shape (3,), got shape {p.shape}")
        return p, quat_normalize(q)

    def to_arrays(self) -> tuple[dict[str, Any], dict[str, NDArray[np.float64]]]:
        """JSON-able scalar parameters and the weight arrays; :meth:`from_arrays` inverts it
        exactly."""
        params: dict[str, Any] = {
            "n_basis": self.n_basis,
            "alpha_z": self.alpha_z,
            "tau": self.tau,
            "alpha": self.alpha,
            "beta": self.beta,
            "ridge": self.ridge,
            "duration": self.duration,
            "x0": self.x0.tolist(),
            "g": self.g.tolist(),
            "q0": self.q0.tolist(),
            "g_o": self.g_o.tolist(),
            "position_scaled": self.position_scaled.tolist(),
            "orientation_scaled": self.orientation_scaled.tolist(),
        }
        arrays = {
            "w_position": self.w_position.copy(),
            "w_orientation": self.w_orientation.copy(),
            "w_wrench": self.w_wrench.copy(),
        }
        return params, arrays

    @classmethod
    def from_arrays(cls, params: dict[str, Any], arrays: dict[str, ArrayLike]) -> ContactDMP:
        """Rebuild a DMP from :meth:`to_arrays` output; ``ValueError`` on missing keys or bad
        shapes."""
        missing = [k for k in ("n_basis", *_PARAM_SHAPES) if k not in params] + [
            k for k in _ARRAY_WIDTHS if k not in arrays
        ]
        if missing:
            raise ValueError(f"ContactDMP.from_arrays: missing {', '.join(missing)}")
        n_basis = params["n_basis"]
        Basis(n_basis, params["duration"], params["tau"], params["alpha_z"])  # validates
        vectors = {}
        for key, shape in _PARAM_SHAPES.items():
            dtype = bool if key.endswith("_scaled") else float
            value = np.asarray(params[key], dtype=dtype)
            if value.shape != shape:
                raise ValueError(
                    f"ContactDMP.from_arrays: {key} must have shape {shape}, got {value.shape}"
                )
            vectors[key] = value if shape else float(value)
        weights = {}
        for key, width in _ARRAY_WIDTHS.items():
            value = np.array(arrays[key], dtype=float)
            if value.shape != (n_basis, width):
                raise ValueError(
                    f"ContactDMP.from_arrays: {key} must have shape ({n_basis}, {width}), "
                    f"got {value.shape}"
                )
            weights[key] = value
        return cls(n_basis=int(n_basis), **vectors, **weights)


def _settle(
    pos: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]],
    rot: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]],
    ends: tuple[NDArray[np.float64], NDArray[np.float64]],
    goals: tuple[NDArray[np.float64], NDArray[np.float64]],
    k: int,
    span: float,
    n_tail: int,
    tol: NDArray[np.float64],
    gains: tuple[float, float, float, float],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Continue a rollout past the end of the movement until it has settled
    (``ContactDMP.rollout``).

    ``pos`` and ``rot`` are the state and forcing at the last sample ``k`` (``(x, v, f)``,
    ``(q, omega, f^o)``), ``ends`` the forcing terms at the held phase ``z(span)``, faded out by
    :func:`~contact_skills.dmp.basis.forcing_gate`. Integrates in chunks of one attractor time
    constant, at most ``n_tail`` samples, and returns the positions and quaternions after sample
    ``k`` up to and including the settled one.
    """
    dt, tau, alpha, beta = gains
    width = GATE_WIDTH * tau
    chunk = max(1, math.ceil(tau / math.sqrt(alpha * beta) / dt))
    (x, v, f_p), (q, omega, f_o) = pos, rot
    g, g_o = goals
    xs: list[NDArray[np.float64]] = []
    qs: list[NDArray[np.float64]] = []
    done = 0
    while done < n_tail:
        n = min(chunk, n_tail - done)
        t = (k + np.arange(n + 1)) * dt
        gate = forcing_gate(t, span, width)[:, None]
        fp, fo = gate * ends[0], gate * ends[1]
        if done == 0:  # the last sample of the movement keeps its own forcing
            fp[0], fo[0] = f_p, f_o
        x_c, v = position.rollout(fp, x, v, g, *gains)
        q_c, omega = orientation.rollout(fo, q, omega, g_o, *gains)
        left = np.maximum(
            position.remaining_excursion(g - x_c[1:], np.diff(x_c, axis=0) / dt, tau, alpha, beta)
            / tol[0],
            position.remaining_excursion(
                orientation.goal_error(g_o, q_c[1:]),
                angular_velocity(q_c[:-1], q_c[1:], dt),
                tau,
                alpha,
                beta,
            )
            / tol[1],
        )
        ok = np.flatnonzero((left <= 1.0) & (gate[1:, 0] == 0.0))
        stop = n if len(ok) == 0 else int(ok[0]) + 1
        xs.append(x_c[1 : stop + 1])
        qs.append(q_c[1 : stop + 1])
        done += stop
        if len(ok):
            return np.vstack(xs), np.vstack(qs)
        x, q, k = x_c[-1], q_c[-1], k + n
    warnings.warn(
        f"DMP rollout not settled within max_settle_time ({n_tail * dt:g} s after the end)",
        RuntimeWarning,
        stacklevel=3,
    )
    return (np.vstack(xs), np.vstack(qs)) if xs else (np.empty((0, 3)), np.empty((0, 4)))


_PARAM_SHAPES: dict[str, tuple[int, ...]] = {
    "alpha_z": (),
    "tau": (),
    "alpha": (),
    "beta": (),
    "ridge": (),
    "duration": (),
    "x0": (3,),
    "g": (3,),
    "q0": (4,),
    "g_o": (4,),
    "position_scaled": (3,),
    "orientation_scaled": (3,),
}
_ARRAY_WIDTHS = {"w_position": 3, "w_orientation": 3, "w_wrench": 6}
