"""Admittance gains: stiffness limits, per-step rate limiter, critical damping (paper Sec. III-B).

Notation (paper "Admittance Gains")
-----------------------------------
``K = diag(K^p, K^o)``
    Stiffness, six values per step: ``K^p`` (3,) translational in N/m for x, y, z and ``K^o`` (3,)
    rotational in Nm/rad about x, y, z, all in the TCP frame. The layout of every (6,) gain vector
    here is ``(Kx, Ky, Kz, Krx, Kry, Krz)``, the order of a wrench ``(Fx, Fy, Fz, Mx, My, Mz)``.
``K^p in [20, 2000]``, ``K^o in [1, 40]``
    The range "to maintain contact stability".
``|K^p_{t+1} - K^p_t| < 40``, ``|K^o_{t+1} - K^o_t| < 1``
    The maximum change per controller update.
``D = 2 zeta sqrt(M K)`` (the paper's damping equation, eq. 11 in the text)
    Damping from mass ``M`` and stiffness ``K``; ``zeta = 1`` is critical damping, ``zeta > 1``
    overdamping, ``zeta < 1`` underdamping.

Order of the two limits, and the strict inequality
--------------------------------------------------
:class:`GainLimiter` clips the *step* first, to ``[K_t - s, K_t + s]``, then the *range*,
``[K_min, K_max]``. Because the previous value ``K_t`` is always inside the range (``reset``
refuses a ``K0`` outside it, and every output is range-clipped), the two intervals intersect and
the composition of the two clips is exactly the clip to their intersection: the result is the
admissible value nearest to the request, and **both** invariants hold after every call,

    ``K_min <= K_{t+1} <= K_max``   and   ``|K_{t+1} - K_t| <= s``.

(The other order, range then step, gives the same value for the same reason; the range is the
last operation so that it holds bit-exactly, while the step bound holds up to one rounding of
``K_t + s``, i.e. to ~1e-13 at ``K = 2000``.)

The paper writes the rate limit with a strict ``<``. A strict bound has no largest admissible
step, so the bound itself is used as the maximum step, ``|dK| <= s``; anyone who needs the strict
inequality literally can pass ``max_step_p = 40 - 1e-9``. The difference is of measure zero.

A request containing NaN is an error (``ValueError``) rather than silently held, because a NaN
stiffness from a policy is a bug upstream; ``+-inf`` is a legitimate "as far as allowed" request.

Compiled kernels
----------------
:func:`limit_gains_kernel` and :func:`critical_damping_kernel` are numba kernels on preallocated
arrays for the 1 kHz loop (their pure-Python originals are ``.py_func``); :class:`GainLimiter` and
:func:`critical_damping` are the thin, validated Python interface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_skills.core.kernels import jit

__all__ = [
    "PAPER_LIMITS",
    "GainLimiter",
    "GainLimits",
    "critical_damping",
    "critical_damping_kernel",
    "limit_gains_kernel",
]


@dataclass(frozen=True)
class GainLimits:
    """Stiffness range and per-step rate limit; the defaults are the paper's.

    Parameters
    ----------
    kp_min, kp_max : float
        Range of the translational stiffness ``K^p`` in N/m (paper: 20, 2000).
    ko_min, ko_max : float
        Range of the rotational stiffness ``K^o`` in Nm/rad (paper: 1, 40).
    max_step_p : float
        Largest ``|K^p_{t+1} - K^p_t|`` per update in N/m (paper: 40, used as ``<=``).
    max_step_o : float
        Largest ``|K^o_{t+1} - K^o_t|`` per update in Nm/rad (paper: 1, used as ``<=``).
    """

    kp_min: float = 20.0
    kp_max: float = 2000.0
    ko_min: float = 1.0
    ko_max: float = 40.0
    max_step_p: float = 40.0
    max_step_o: float = 1.0

    def __post_init__(self) -> None:
        vals = (self.kp_min, self.kp_max, self.ko_min, self.ko_max,
                self.max_step_p, self.max_step_o)
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"gain limits must be finite, got {self}")
        if not (0.0 < self.kp_min <= self.kp_max) or not (0.0 < self.ko_min <= self.ko_max):
            raise ValueError(f"need 0 < min <= max for both stiffness ranges, got {self}")
        if self.max_step_p <= 0.0 or self.max_step_o <= 0.0:
            raise ValueError(f"max steps must be positive, got {self}")

    @property
    def lower(self) -> NDArray[np.float64]:
        """Lower bounds (6,): ``(kp_min,) * 3 + (ko_min,) * 3``."""
        return np.array([self.kp_min] * 3 + [self.ko_min] * 3)

    @property
    def upper(self) -> NDArray[np.float64]:
        """Upper bounds (6,): ``(kp_max,) * 3 + (ko_max,) * 3``."""
        return np.array([self.kp_max] * 3 + [self.ko_max] * 3)

    @property
    def max_step(self) -> NDArray[np.float64]:
        """Maximum per-update change (6,): ``(max_step_p,) * 3 + (max_step_o,) * 3``."""
        return np.array([self.max_step_p] * 3 + [self.max_step_o] * 3)

    def contains(self, K: ArrayLike) -> bool:
        """Whether the (6,) stiffness ``K`` lies inside the range (bounds included)."""
        K = np.asarray(K, dtype=float)
        return bool(np.all((K >= self.lower) & (K <= self.upper)))


PAPER_LIMITS = GainLimits()
"""The paper's limits: ``K^p in [20, 2000]``, ``K^o in [1, 40]``, steps 40 and 1."""


@jit
def limit_gains_kernel(
    K_prev: np.ndarray,
    K_req: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    max_step: np.ndarray,
    out: np.ndarray,
) -> bool:
    """Rate-limit then range-limit ``K_req`` against ``K_prev``, writing the result into ``out``.

    ``out[i] = clip(clip(K_req[i], K_prev[i] - s[i], K_prev[i] + s[i]), lower[i], upper[i])``.
    ``out`` may be ``K_prev`` itself (element-wise, each ``K_prev[i]`` is read before it is
    written). Returns ``False``, leaving ``out`` untouched, if any request is NaN.
    """
    n = K_req.shape[0]
    for i in range(n):
        if K_req[i] != K_req[i]:  # NaN
            return False
    for i in range(n):
        k = K_req[i]
        lo = K_prev[i] - max_step[i]
        hi = K_prev[i] + max_step[i]
        if k < lo:
            k = lo
        elif k > hi:
            k = hi
        if k < lower[i]:
            k = lower[i]
        elif k > upper[i]:
            k = upper[i]
        out[i] = k
    return True


@jit
def critical_damping_kernel(M: np.ndarray, K: np.ndarray, zeta: float, out: np.ndarray) -> None:
    """``out[i] = 2 zeta sqrt(M[i] K[i])`` (paper eq. 11) into a preallocated array."""
    for i in range(K.shape[0]):
        out[i] = 2.0 * zeta * math.sqrt(M[i] * K[i])


def critical_damping(M: ArrayLike, K: ArrayLike, zeta: float = 1.0) -> NDArray[np.float64]:
    """Damping ``D = 2 zeta sqrt(M K)`` (paper eq. 11), element-wise for diagonal ``M`` and ``K``.

    Parameters
    ----------
    M : array_like
        Diagonal of the mass/inertia matrix, kg or kg m^2; must be positive.
    K : array_like
        Diagonal of the stiffness, N/m or Nm/rad; must be non-negative. Broadcasts with ``M``.
    zeta : float, default 1.0
        Damping ratio; 1 is critical damping (the paper's choice).

    Returns
    -------
    ndarray
        Diagonal of ``D`` in Ns/m or Nms/rad, the broadcast shape of ``M`` and ``K``.
    """
    M = np.asarray(M, dtype=float)
    K = np.asarray(K, dtype=float)
    if not (np.all(np.isfinite(M)) and np.all(M > 0.0)):
        raise ValueError(f"M must be finite and positive, got {M}")
    if not (np.all(np.isfinite(K)) and np.all(K >= 0.0)):
        raise ValueError(f"K must be finite and non-negative, got {K}")
    if not (math.isfinite(zeta) and zeta >= 0.0):
        raise ValueError(f"zeta must be finite and non-negative, got {zeta}")
    return 2.0 * zeta * np.sqrt(M * K)


class GainLimiter:
    """Keeps a stiffness sequence inside the range and the per-step rate limit.

    Every output ``K_{t+1}`` satisfies ``lower <= K_{t+1} <= upper`` exactly and
    ``|K_{t+1} - K_t| <= max_step`` (up to one rounding); see the module docstring for the order
    of the two clips.

    Parameters
    ----------
    limits : GainLimits, optional
        Range and rate limits; the paper's by default.
    K0 : array_like, optional
        Initial stiffness (6,), as for :meth:`reset`. Without it, :meth:`reset` must be called
        before the first :meth:`apply`.

    Examples
    --------
    >>> lim = GainLimiter(K0=[2000, 2000, 2000, 40, 40, 40])
    >>> lim([20, 2000, 5000, 40, 0, 40]).tolist()
    [1960.0, 2000.0, 2000.0, 40.0, 39.0, 40.0]
    """

    def __init__(self, limits: GainLimits | None = None, K0: ArrayLike | None = None) -> None:
        self.limits = PAPER_LIMITS if limits is None else limits
        # one array, rows K, lower, upper, max_step, so that a compiled loop can take the
        # limiter as a single argument (:attr:`buffer`)
        self._buf = np.empty((4, 6))
        self._buf[1], self._buf[2], self._buf[3] = (self.limits.lower, self.limits.upper,
                                                    self.limits.max_step)
        self._K, self._lower, self._upper, self._step = self._buf
        self._initialised = False
        if K0 is not None:
            self.reset(K0)

    def reset(self, K0: ArrayLike) -> NDArray[np.float64]:
        """Set the current stiffness to ``K0`` (6,), which must lie in the range; returns a copy.

        Raises ``ValueError`` for a ``K0`` outside the range rather than clipping it, so that a
        misconfigured initial stiffness is noticed.
        """
        K0 = np.asarray(K0, dtype=float)
        if K0.shape != (6,):
            raise ValueError(f"K0 must have shape (6,), got {K0.shape}")
        if not np.all(np.isfinite(K0)) or not self.limits.contains(K0):
            raise ValueError(
                f"K0 {K0.tolist()} outside the range {self._lower.tolist()}..{self._upper.tolist()}"
            )
        self._K[:] = K0
        self._initialised = True
        return self._K.copy()

    def apply(self, K_requested: ArrayLike) -> NDArray[np.float64]:
        """Limit the requested stiffness (6,) and make it the current one; returns a copy.

        Raises ``ValueError`` for a wrong shape or a NaN request (the state is then unchanged) and
        ``RuntimeError`` before the first :meth:`reset`.
        """
        if not self._initialised:
            raise RuntimeError("GainLimiter.apply before reset(K0): no previous stiffness")
        req = np.asarray(K_requested, dtype=np.float64)
        if req.shape != (6,):
            raise ValueError(f"K_requested must have shape (6,), got {req.shape}")
        if not limit_gains_kernel(self._K, req, self._lower, self._upper, self._step, self._K):
            raise ValueError(f"NaN in requested stiffness {req.tolist()}")
        return self._K.copy()

    __call__ = apply

    @property
    def buffer(self) -> NDArray[np.float64]:
        """The limiter's state as one (4, 6) array, rows ``K``, lower, upper, max step (a view:
        :func:`limit_gains_kernel` on its rows is :meth:`apply`)."""
        return self._buf

    @property
    def K(self) -> NDArray[np.float64]:
        """Current stiffness (6,) (a copy)."""
        if not self._initialised:
            raise RuntimeError("GainLimiter has no stiffness before reset(K0)")
        return self._K.copy()

    def __repr__(self) -> str:
        cur = self._K.tolist() if self._initialised else None
        return f"GainLimiter(limits={self.limits!r}, K={cur})"
