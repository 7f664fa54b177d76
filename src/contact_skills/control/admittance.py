"""Six-axis admittance controller (paper Sec. III, eqs. 1, 7, 8, 10 and the damping equation 11).

Notation (the paper's, used once here and throughout the module)
-----------------------------------------------------------------
Eq. 1, per axis and diagonal in all six::

    M x_e'' + D x_e' + K x_e = F_ext - F_d

``x_e``
    Pose deviation from the planned trajectory ``x_d``, in the TCP frame: translation ``p_e``
    (3,) in m and orientation ``q_e`` (unit quaternion, scalar first). Its rotational "position"
    is the rotation vector ``2 log(q_e)`` (eq. 5 gives the *half* rotation vector), so the
    rotational spring ``K^o`` is in Nm/rad.
``x_e'``
    Deviation velocity: ``v_e`` (3,) m/s and angular velocity ``w_e`` (3,) rad/s, TCP frame.
``F_ext``, ``F_d``
    Measured external and desired wrench ``(Fx, Fy, Fz, Mx, My, Mz)``, TCP frame, same sign
    convention (``F_d`` comes from demonstrations recorded by the same F/T sensor).
``M = diag(M^p, M^o)``
    Virtual mass 5 kg and inertia 0.02 kg m^2 (paper).
``K = diag(K^p, K^o)``
    Stiffness, set online (:meth:`AdmittanceController.set_stiffness`), usually through a
    :class:`~contact_skills.control.gains.GainLimiter`.
``D = 2 zeta sqrt(M K)``
    Damping (eq. 11), recomputed whenever ``K`` changes; ``zeta = 1`` (critical).
``X_c = X_d X_e``
    Eq. 10: the commanded pose (base frame) is the planned pose (base frame) times the deviation
    (TCP frame), i.e. ``p_c = p_d + R(q_d) p_e`` and ``q_c = q_d * q_e``.

Which side eq. 8 multiplies on
------------------------------
With ``q_c = q_d * q_e``, ``q_e`` is the orientation of the commanded frame relative to the
planned TCP frame, *expressed in the planned TCP frame*; ``p_e``, ``v_e``, ``w_e`` and the wrenches
are coordinates in that same frame (the "TCP frame" of eq. 1). For an angular velocity expressed in
the frame in which the quaternion itself is expressed, the kinematics are
``dq_e/dt = 1/2 (0, w_e) * q_e``, whose exact one-step solution for constant ``w_e`` is the
**left** multiplication of eq. 8 as the paper writes it::

    q_{e,t+1} = exp(w_e dt / 2) * q_{e,t}

and it is the exact inverse of eq. 7 (``w = 2 log(q_{t+1} * conj(q_t)) / dt``, as implemented by
:func:`contact_skills.core.spatial.angular_velocity`; the tests check this). Right multiplication,
``q_{e,t} * exp(w dt / 2)``, would instead read ``w`` in the rotated (commanded) frame. The rotation
vector of ``q_e`` has the same coordinates in both frames (a rotation leaves its axis fixed), so the
spring torque ``-K^o 2 log(q_e)`` is frame-unambiguous; only ``w_e`` and the wrench depend on it.
The spring uses the shorter of ``q_e`` and ``-q_e``, so it always pulls back the short way; the
stored ``q_e`` is never sign-flipped, so ``q_c`` stays sign-continuous.

Discretisation and its stability
--------------------------------
Semi-implicit (symplectic) Euler, which is the paper's own recipe for the orientation ("solve for
angular acceleration, integrate to angular velocity, then eq. 8"), applied to all six axes::

    a       = M^-1 (F_ext - F_d - D x_e' - K x_e)
    x_e'   += dt a
    x_e    += dt x_e'          (rotation: q_e = exp(w_e dt / 2) * q_e, then renormalise)

Per axis, with ``c = D / M``, ``k = K / M`` and zero input, the state ``(x, x')`` evolves by::

    A = [[1 - dt^2 k, dt (1 - dt c)],
         [   -dt k,       1 - dt c ]],   det A = 1 - dt c,   tr A = 2 - dt c - dt^2 k.

The Jury conditions for both eigenvalues strictly inside the unit circle are ``dt^2 k > 0``,
``dt c < 2`` and ``2 dt c + dt^2 k < 4``. With ``c = 2 zeta w_n``, ``k = w_n^2`` and
``h = w_n dt`` they reduce to ``0 < h < 2 / (zeta + sqrt(1 + zeta^2))`` (0.828 for ``zeta = 1``).
The stiffest cases in the paper's range are ``K^p = 2000, M^p = 5`` (``w_n = 20`` rad/s,
``h = 0.020``) and ``K^o = 40, M^o = 0.02`` (``w_n = 44.7`` rad/s, ``h = 0.045``): a margin of 41x
and 18x at ``dt = 1 ms``, stable for every ``K`` in the range (``h`` grows with ``K``). For
``zeta >= 1`` the discriminant ``tr^2 - 4 det = h^2 (4 zeta^2 - 4 + 4 zeta h + h^2)`` is positive,
and for ``h < 1/2`` both eigenvalues are real and in ``(0, 1)``: the discrete system is (very
slightly) overdamped, so the free response does not ring. :meth:`AdmittanceController.set_stiffness`
checks the Jury conditions on every call and refuses a gain that would be unstable (e.g. a much
smaller custom ``M``). :func:`transition_matrix` returns ``A`` for tests and analysis.

Exact (zero-order-hold) discretisation per axis was considered: it is unconditionally stable, but
its matrix exponential must be recomputed at every gain change, and for the orientation it does
not compose with the quaternion update of eq. 8; at ``h <= 0.045`` the two agree to ``O(h^2)``.

Compiled kernels and state layout
---------------------------------
The controller state is one preallocated float64 array of :data:`STATE_SIZE` = 13 values,
``[p_e (0:3), v_e (3:6), q_e (6:10), w_e (10:13)]``, and the gains one (3, 6) array whose rows
are ``M``, ``D``, ``K``. :func:`admittance_step_kernel`, :func:`admittance_command_kernel`,
:func:`admittance_update_kernel` and :func:`set_stiffness_kernel` work in place on them; they are
numba kernels callable from other compiled loops, and their pure-Python originals are ``.py_func``.
:class:`AdmittanceController` is a thin validated wrapper.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_skills.control.gains import PAPER_LIMITS, GainLimiter
from contact_skills.core.kernels import jit, qexp, qlog, qmul, qnormalize, qrotate

__all__ = [
    "DEFAULT_K",
    "DEFAULT_M",
    "P_E",
    "Q_E",
    "STATE_SIZE",
    "V_E",
    "W_E",
    "AdmittanceController",
    "admittance_command_kernel",
    "admittance_step_kernel",
    "admittance_update_kernel",
    "max_stable_h",
    "set_stiffness_kernel",
    "transition_matrix",
]

STATE_SIZE = 13
"""Length of the controller state vector ``[p_e, v_e, q_e, w_e]``."""
P_E = slice(0, 3)
"""Translational deviation ``p_e`` (m) in the state vector."""
V_E = slice(3, 6)
"""Translational deviation velocity ``v_e`` (m/s) in the state vector."""
Q_E = slice(6, 10)
"""Orientation deviation ``q_e`` (unit quaternion, scalar first) in the state vector."""
W_E = slice(10, 13)
"""Angular deviation velocity ``w_e`` (rad/s) in the state vector."""

DEFAULT_M: tuple[float, ...] = (5.0, 5.0, 5.0, 0.02, 0.02, 0.02)
"""The paper's virtual mass (kg) and inertia (kg m^2)."""
DEFAULT_K: tuple[float, ...] = tuple(PAPER_LIMITS.upper.tolist())
"""Default stiffness: the stiffest allowed, (2000, 2000, 2000, 40, 40, 40): position control."""

# set_stiffness_kernel return codes
_OK, _BAD_K, _UNSTABLE = 0, 1, 2


def _py(kernel):  # the pure-Python original, also under NUMBA_DISABLE_JIT=1
    return getattr(kernel, "py_func", kernel)


@jit
def set_stiffness_kernel(gains: np.ndarray, K: np.ndarray, zeta: float, dt: float) -> int:
    """Write ``K`` and ``D = 2 zeta sqrt(M K)`` into rows 2 and 1 of ``gains`` (rows: M, D, K).

    Returns 0 on success, 1 if a ``K`` is not finite and positive, 2 if the resulting discrete
    system would violate the Jury stability conditions (see the module docstring). On failure
    ``gains`` is left unchanged.
    """
    for i in range(6):
        k = K[i]
        if not (math.isfinite(k) and k > 0.0):
            return 1
        m = gains[0, i]
        c = 2.0 * zeta * math.sqrt(m * k) / m
        kk = k / m
        if not (dt * c < 2.0 and 2.0 * dt * c + dt * dt * kk < 4.0 and dt * c > 0.0):
            return 2
    for i in range(6):
        gains[2, i] = K[i]
        gains[1, i] = 2.0 * zeta * math.sqrt(gains[0, i] * K[i])
    return 0


@jit
def admittance_step_kernel(
    state: np.ndarray, gains: np.ndarray, f_ext: np.ndarray, f_d: np.ndarray, dt: float
) -> bool:
    """One semi-implicit Euler step of eq. 1 on all six axes, in place on ``state`` (13,).

    ``gains`` is (3, 6) with rows ``M``, ``D``, ``K``; ``f_ext`` and ``f_d`` are (6,) wrenches in
    the TCP frame. Returns ``False``, leaving ``state`` untouched, if a wrench is not finite.
    """
    for i in range(6):
        if not (math.isfinite(f_ext[i]) and math.isfinite(f_d[i])):
            return False
    # translation: a = M^-1 (F - D v - K p); v += dt a; p += dt v
    for i in range(3):
        a = (f_ext[i] - f_d[i] - gains[1, i] * state[3 + i] - gains[2, i] * state[i]) / gains[0, i]
        v = state[3 + i] + dt * a
        state[3 + i] = v
        state[i] += dt * v
    # rotation: spring on the rotation vector 2 log(q_e) of the shorter of +-q_e
    q = state[6:10]
    if q[0] >= 0.0:
        r = qlog(q)
    else:
        r = qlog(-q)
    half = np.empty(3)
    for j in range(3):
        i = 3 + j
        a = (
            f_ext[i] - f_d[i] - gains[1, i] * state[10 + j] - gains[2, i] * 2.0 * r[j]
        ) / gains[0, i]
        w = state[10 + j] + dt * a
        state[10 + j] = w
        half[j] = 0.5 * dt * w
    # eq. 8, left multiplication: w_e is expressed in the frame q_e is expressed in
    qn = qnormalize(qmul(qexp(half), q))
    for j in range(4):
        state[6 + j] = qn[j]
    return True


@jit
def admittance_command_kernel(
    state: np.ndarray, p_d: np.ndarray, q_d: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Commanded pose ``X_c = X_d X_e`` (eq. 10): ``(p_d + R(q_d) p_e, q_d * q_e)``, new arrays."""
    p_c = p_d + qrotate(q_d, state[0:3])
    q_c = qmul(q_d, state[6:10])
    return p_c, q_c


@jit
def admittance_update_kernel(
    state: np.ndarray,
    gains: np.ndarray,
    f_ext: np.ndarray,
    f_d: np.ndarray,
    p_d: np.ndarray,
    q_d: np.ndarray,
    dt: float,
) -> tuple[bool, np.ndarray, np.ndarray]:
    """:func:`admittance_step_kernel` then :func:`admittance_command_kernel`: ``(ok, p_c, q_c)``."""
    ok = admittance_step_kernel(state, gains, f_ext, f_d, dt)
    p_c, q_c = admittance_command_kernel(state, p_d, q_d)
    return ok, p_c, q_c


def transition_matrix(M: ArrayLike, K: ArrayLike, zeta: float, dt: float) -> NDArray[np.float64]:
    """Per-axis discrete transition matrices ``A`` (..., 2, 2) of the step on ``(x_e, x_e')``.

    ``A = [[1 - dt^2 k, dt (1 - dt c)], [-dt k, 1 - dt c]]`` with ``k = K/M``,
    ``c = 2 zeta sqrt(K/M)``; the free (zero-input) semi-implicit Euler step of eq. 1.
    """
    M = np.asarray(M, dtype=float)
    K = np.asarray(K, dtype=float)
    k = K / M
    c = 2.0 * zeta * np.sqrt(k)
    a = np.empty(np.broadcast_shapes(M.shape, K.shape) + (2, 2))
    a[..., 0, 0] = 1.0 - dt * dt * k
    a[..., 0, 1] = dt * (1.0 - dt * c)
    a[..., 1, 0] = -dt * k
    a[..., 1, 1] = 1.0 - dt * c
    return a


def max_stable_h(zeta: float = 1.0) -> float:
    """Supremum of the stable ``h = w_n dt``: ``2 / (zeta + sqrt(1 + zeta^2))`` (exclusive)."""
    return 2.0 / (zeta + math.sqrt(1.0 + zeta * zeta))


def _vec(a: ArrayLike, n: int, name: str) -> NDArray[np.float64]:
    a = np.asarray(a, dtype=np.float64)
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    return a


class AdmittanceController:
    """Admittance control ``M x_e'' + D x_e' + K x_e = F_ext - F_d`` (eq. 1) on six axes.

    Parameters
    ----------
    M : sequence of 6 floats, default ``(5, 5, 5, 0.02, 0.02, 0.02)``
        Diagonal virtual mass (kg) and inertia (kg m^2).
    K : sequence of 6 floats, default ``(2000, 2000, 2000, 40, 40, 40)``
        Initial diagonal stiffness (N/m, Nm/rad). With a ``limiter`` it must lie in its range.
    zeta : float, default 1.0
        Damping ratio of ``D = 2 zeta sqrt(M K)`` (eq. 11); must be positive.
    dt : float, default 1e-3
        Control period in s.
    limiter : GainLimiter, optional
        If given, every :meth:`set_stiffness` goes through it (range and rate limits), and
        :meth:`reset` with a ``K`` resets it.
    compiled : bool, default True
        Use the numba kernels; ``False`` runs their pure-Python originals (same results, slow).

    Notes
    -----
    Per control period: call :meth:`step` with the measured wrench (or :meth:`update`, which also
    returns the command), then :meth:`command` with the planned pose. State arrays are
    preallocated; outputs are fresh arrays, safe to keep.
    """

    def __init__(
        self,
        M: Sequence[float] | ArrayLike = DEFAULT_M,
        K: Sequence[float] | ArrayLike = DEFAULT_K,
        zeta: float = 1.0,
        dt: float = 1e-3,
        limiter: GainLimiter | None = None,
        compiled: bool = True,
    ) -> None:
        M = _vec(M, 6, "M")
        if not (np.all(np.isfinite(M)) and np.all(M > 0.0)):
            raise ValueError(f"M must be finite and positive, got {M.tolist()}")
        if not (math.isfinite(zeta) and zeta > 0.0):
            raise ValueError(f"zeta must be finite and positive, got {zeta}")
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be finite and positive, got {dt}")
        self.zeta = float(zeta)
        self.dt = float(dt)
        self.limiter = limiter
        self.compiled = bool(compiled)
        self._gains = np.zeros((3, 6))
        self._gains[0] = M
        self._state = np.zeros(STATE_SIZE)
        self._state[6] = 1.0
        k = _py if not compiled else (lambda f: f)
        self._set = k(set_stiffness_kernel)
        self._step = k(admittance_step_kernel)
        self._command = k(admittance_command_kernel)
        self._update = k(admittance_update_kernel)
        self.reset(K)

    # -- gains ----------------------------------------------------------------------------------
    def _write_gains(self, K: NDArray[np.float64]) -> None:
        code = self._set(self._gains, K, self.zeta, self.dt)
        if code == _BAD_K:
            raise ValueError(f"stiffness must be finite and positive, got {K.tolist()}")
        if code == _UNSTABLE:
            raise ValueError(
                f"stiffness {K.tolist()} with M {self.M.tolist()}, zeta {self.zeta}, dt {self.dt} "
                f"is unstable for the discretisation (need w_n dt < {max_stable_h(self.zeta):.3f})"
            )

    def set_stiffness(self, K: ArrayLike) -> NDArray[np.float64]:
        """Set the stiffness (6,) and recompute ``D = 2 zeta sqrt(M K)``; returns the ``K`` applied.

        With a limiter the request is limited first (so the applied ``K`` may differ). Raises
        ``ValueError`` for a non-positive, non-finite or discretely unstable stiffness.
        """
        K = _vec(K, 6, "K")
        if self.limiter is not None:
            K = self.limiter.apply(K)
        self._write_gains(K)
        return self._gains[2].copy()

    # -- loop -----------------------------------------------------------------------------------
    def step(
        self, F_ext: ArrayLike, F_d: ArrayLike | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Advance eq. 1 by ``dt`` with measured wrench ``F_ext`` and desired wrench ``F_d``.

        Parameters
        ----------
        F_ext, F_d : array_like (6,)
            ``(Fx, Fy, Fz, Mx, My, Mz)`` in N and Nm, TCP frame; ``F_d`` defaults to zero.

        Returns
        -------
        p_e : ndarray (3,)
            Translational deviation in m, TCP frame.
        q_e : ndarray (4,)
            Orientation deviation, unit quaternion, scalar first.
        """
        f = _vec(F_ext, 6, "F_ext")
        fd = np.zeros(6) if F_d is None else _vec(F_d, 6, "F_d")
        if not self._step(self._state, self._gains, f, fd, self.dt):
            raise ValueError(f"non-finite wrench: F_ext={f.tolist()}, F_d={fd.tolist()}")
        return self._state[0:3].copy(), self._state[6:10].copy()

    def command(
        self, p_d: ArrayLike, q_d: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Commanded pose ``X_c = X_d X_e`` (eq. 10) for the planned pose ``(p_d, q_d)`` (base).

        Returns ``(p_c, q_c)``: ``p_d + R(q_d) p_e`` and ``q_d * q_e``.
        """
        return self._command(self._state, _vec(p_d, 3, "p_d"), _vec(q_d, 4, "q_d"))

    def update(
        self, F_ext: ArrayLike, F_d: ArrayLike, p_d: ArrayLike, q_d: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`step` then :meth:`command` in one compiled call; returns ``(p_c, q_c)``."""
        f = _vec(F_ext, 6, "F_ext")
        fd = _vec(F_d, 6, "F_d")
        ok, p_c, q_c = self._update(
            self._state, self._gains, f, fd, _vec(p_d, 3, "p_d"), _vec(q_d, 4, "q_d"), self.dt
        )
        if not ok:
            raise ValueError(f"non-finite wrench: F_ext={f.tolist()}, F_d={fd.tolist()}")
        return p_c, q_c

    def reset(self, K: ArrayLike | None = None) -> None:
        """Zero the deviation (``p_e = v_e = w_e = 0``, ``q_e = 1``); optionally set a new ``K``.

        A ``K`` given here is applied directly (no rate limit) and, with a limiter, resets it.
        """
        if K is not None:
            K = _vec(K, 6, "K")
            if self.limiter is not None:
                self.limiter.reset(K)
            self._write_gains(K)
        self._state[:] = 0.0
        self._state[6] = 1.0

    # -- state (copies) -------------------------------------------------------------------------
    @property
    def buffers(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The controller's own arrays ``(state (13,), gains (3, 6))`` (views, not copies), for a
        compiled loop that steps the controller in place with the kernels of this module."""
        return self._state, self._gains

    @property
    def state(self) -> NDArray[np.float64]:
        """The state ``[p_e, v_e, q_e, w_e]`` (13,), a copy."""
        return self._state.copy()

    @property
    def p_e(self) -> NDArray[np.float64]:
        """Translational deviation (3,) in m, TCP frame."""
        return self._state[P_E].copy()

    @property
    def v_e(self) -> NDArray[np.float64]:
        """Translational deviation velocity (3,) in m/s, TCP frame."""
        return self._state[V_E].copy()

    @property
    def q_e(self) -> NDArray[np.float64]:
        """Orientation deviation (4,), unit quaternion, scalar first."""
        return self._state[Q_E].copy()

    @property
    def w_e(self) -> NDArray[np.float64]:
        """Angular deviation velocity (3,) in rad/s, TCP frame."""
        return self._state[W_E].copy()

    @property
    def x_e(self) -> NDArray[np.float64]:
        """Deviation as six numbers ``(p_e, 2 log(q_e))``: m and rotation vector in rad."""
        q = self._state[Q_E]
        q = q if q[0] >= 0.0 else -q
        return np.concatenate([self._state[P_E], 2.0 * qlog(q)])

    @property
    def M(self) -> NDArray[np.float64]:
        """Diagonal mass/inertia (6,)."""
        return self._gains[0].copy()

    @property
    def D(self) -> NDArray[np.float64]:
        """Diagonal damping (6,), ``2 zeta sqrt(M K)``."""
        return self._gains[1].copy()

    @property
    def K(self) -> NDArray[np.float64]:
        """Diagonal stiffness (6,)."""
        return self._gains[2].copy()

    def __repr__(self) -> str:
        return (
            f"AdmittanceController(M={self.M.tolist()}, K={self.K.tolist()}, zeta={self.zeta}, "
            f"dt={self.dt})"
        )
