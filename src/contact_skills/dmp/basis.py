"""Phase, truncated normalised Gaussian basis and the banded least-squares solver
(paper eqs. 11-16).

Time units
----------
``t`` is time in **seconds** since the start of the movement and ``tau`` is in seconds; see
:mod:`contact_skills.dmp` for why.

Locality
--------
The Gaussians of eq. 11 are local in the phase: basis ``i`` at phase ``z`` is dropped wherever
``exp(-h_i (z - c_i)^2)`` is below :data:`TRUNCATION` (1e-12) times the largest Gaussian at that
``z``. Normalising by the sum over ``j`` (eq. 11) keeps each ``psi_i`` local, so every phase sample
touches one contiguous run of basis functions, ``Psi`` is a banded sparse matrix stored as
:class:`Rows`, ``Psi^T Psi`` is banded and eq. 16 is solved by a banded Cholesky factorisation
(:func:`scipy.linalg.solveh_banded`). The cost is ``O(T m^2 + N m^2)`` for ``T`` samples, ``N``
basis functions and ``m`` active functions per sample, against ``O(T N^2 + N^3)`` dense; memory is
``O(T m + N m)``. With the widths of eq. 12 the width-to-spacing ratio of the Gaussians grows as
``N^0.25``, so ``m`` does too (about 50 active functions at ``N = 100``, 170 at ``N = 10,000``).

Implementation: compiled loops (numba) lay out the exponents, numpy's vectorised ``exp`` evaluates
them, and ``Psi^T Psi`` and ``Psi^T F`` are accumulated with BLAS from dense blocks of ``B``
consecutive samples; a block touches about ``m + B N / T`` basis functions, and ``B`` is chosen so
that the drift ``B N / T`` is about ``m / 16`` (at least 16 samples).

Regularisation
--------------
The widths of eq. 12 make neighbouring Gaussians overlap heavily and ``Psi^T Psi`` numerically
singular for large ``N``, so eq. 16 is solved with a small ridge,
``w = (Psi^T Psi + lambda I)^-1 Psi^T F`` with ``lambda = ridge * mean(diag(Psi^T Psi))``: relative
to the Gram diagonal, so the same ``ridge`` means the same thing for any sample and basis count.
Smaller ridges fit every demonstration tried (ones that end at rest, one that ends moving, both
tasks' simulated teacher demonstrations) a little more closely, but the weights grow by orders of
magnitude (heavily overlapping neighbours cancel each other with large opposite weights) and the
banded and dense solutions drift apart. The default, 1e-6, keeps the weights within about two orders
of magnitude of the targets and the two solvers in close agreement, at an accuracy cost far below
the robot's repeatability; ``python bench/dmp_fit.py --ridge`` prints the trade-off. (A
demonstration that ends moving was where the ridge looked costly; that cost was the fit's former end
condition, not the ridge: :mod:`contact_skills.dmp.position`.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from contact_skills.core.kernels import jit

__all__ = [
    "DEFAULT_RIDGE",
    "GATE_WIDTH",
    "TRUNCATION",
    "Z0",
    "Basis",
    "Rows",
    "basis_rows",
    "centres",
    "design_dense",
    "fit_weights",
    "fit_weights_dense",
    "forcing_gate",
    "phase",
    "widths",
]

Z0 = 1.0
"""Initial phase ``z_0`` of eq. 13."""

TRUNCATION = 1e-12
"""A Gaussian below this fraction of the largest one at the same phase is treated as zero."""

DEFAULT_RIDGE = 1e-6
"""Default ridge of eq. 16, relative to the mean diagonal of ``Psi^T Psi``."""

GATE_WIDTH = 0.05
"""Length of the forcing term's fade-out after the end of the movement, in units of ``tau``.

Past the end the phase is held and the forcing term is faded to zero by :func:`forcing_gate`
(see :mod:`contact_skills.dmp`). Scaled by ``tau`` so that temporal scaling keeps the path past the
end as well. Long enough that the reference's acceleration changes over many 1 kHz control periods
(50 for ``tau = 1`` s) instead of jumping; short against the attractor's time constant
``tau / sqrt(alpha beta)`` (0.32 ``tau`` with the paper's gains), which then governs the settling.
"""

_LOG_TRUNCATION = -math.log(TRUNCATION)


def phase(t: NDArray[np.float64], tau: float, alpha_z: float) -> NDArray[np.float64]:
    """Phase ``z = z_0 exp(-alpha_z t / tau)`` (eq. 13), ``t`` and ``tau`` in s."""
    return Z0 * np.exp(-alpha_z / tau * np.asarray(t, dtype=float))


def forcing_gate(t: NDArray[np.float64], end: float, width: float) -> NDArray[np.float64]:
    """Gate on the forcing term: 1 up to ``end``, a C2 fade-out over ``width`` s, 0 beyond.

    ``G(t) = 1 - S((t - end) / width)`` with the quintic smooth step
    ``S(u) = u^3 (10 - 15 u + 6 u^2)`` on ``[0, 1]``: ``G`` and its first two derivatives are
    continuous, so the reference's acceleration and jerk do not jump when the forcing term goes.
    ``width = 0`` switches it off at ``end``. Within the movement (``t <= end``) ``G = 1``: the
    paper's eqs. 9-19 are unchanged there (see :mod:`contact_skills.dmp`).
    """
    t = np.asarray(t, dtype=float)
    if width == 0.0:
        return np.where(t <= end, 1.0, 0.0)
    u = np.clip((t - end) / width, 0.0, 1.0)
    return 1.0 - u**3 * (10.0 - 15.0 * u + 6.0 * u**2)


def centres(n_basis: int, duration: float, tau: float, alpha_z: float) -> NDArray[np.float64]:
    """Centres ``c_i = z_0 exp(-alpha_z / tau * i T / N)``, ``i = 1 .. N`` (eq. 12), decreasing.

    ``T`` is the demonstration's ``duration`` in s, so the centres are evenly spaced in time over
    the movement, the last one at its end.
    """
    i = np.arange(1, n_basis + 1, dtype=float)
    return phase(i * (duration / n_basis), tau, alpha_z)


def widths(c: NDArray[np.float64], alpha_z: float) -> NDArray[np.float64]:
    """Bandwidths ``h_i = N^1.5 / (c_i alpha_z)`` (eq. 12), ``N = len(c)``."""
    return len(c) ** 1.5 / (c * alpha_z)


@dataclass(frozen=True)
class Rows:
    """The truncated, normalised basis ``psi_i(z_k)`` (eq. 11) of ``T`` phase samples, row by row.

    Row ``k`` holds ``psi_i(z_k)`` for ``i = lo[k] .. lo[k] + count[k] - 1`` in
    ``values[k, :count[k]]`` (zero beyond); every other ``psi_i(z_k)`` is zero (below
    :data:`TRUNCATION`). ``lo`` and ``lo + count`` are non-decreasing for decreasing phases.
    """

    lo: NDArray[np.int64]
    count: NDArray[np.int64]
    values: NDArray[np.float64]
    n_basis: int

    def dot(self, weights: NDArray[np.float64]) -> NDArray[np.float64]:
        """``Psi w`` for weights (N, C): the regressed channels ``sum_i psi_i(z_k) w_i`` (T, C)."""
        weights = np.ascontiguousarray(weights, dtype=float)
        if weights.ndim != 2 or weights.shape[0] != self.n_basis:
            raise ValueError(f"weights must have shape ({self.n_basis}, C), got {weights.shape}")
        out = np.empty((len(self.lo), weights.shape[1]))
        _rows_dot(self.lo, self.count, self.values, weights, out)
        return out


@dataclass(frozen=True)
class Basis:
    """``N`` Gaussians in the phase, laid out over a movement of ``duration`` s (eqs. 11-13).

    Parameters
    ----------
    n_basis
        ``N`` >= 1.
    duration
        ``T`` of eq. 12 in s: the centres are evenly spaced in time over ``[T / N, T]``.
    tau, alpha_z
        Time constant (s) and phase decay rate of eq. 13 with which the centres are placed.
    """

    n_basis: int
    duration: float
    tau: float
    alpha_z: float

    def __post_init__(self) -> None:
        n = self.n_basis
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n_basis must be an integer >= 1, got {n!r}")
        for name in ("duration", "tau", "alpha_z"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive and finite, got {value!r}")

    @property
    def c(self) -> NDArray[np.float64]:
        """Centres (N,) of eq. 12, decreasing."""
        return centres(self.n_basis, self.duration, self.tau, self.alpha_z)

    @property
    def h(self) -> NDArray[np.float64]:
        """Bandwidths (N,) of eq. 12."""
        return widths(self.c, self.alpha_z)

    def rows(self, z: NDArray[np.float64]) -> Rows:
        """The truncated normalised basis at phases ``z``: :func:`basis_rows`."""
        return basis_rows(z, self.c, self.alpha_z)

    def evaluate(self, z: NDArray[np.float64], weights: NDArray[np.float64]) -> NDArray[np.float64]:
        """Regressed channels ``sum_i psi_i(z_k) w_i`` (T, C) for weights (N, C)
        (eqs. 10, 18, 19)."""
        return self.rows(z).dot(weights)

    def dense(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """The full ``Psi`` (T, N) at phases ``z``: :func:`design_dense`."""
        c = self.c
        return design_dense(z, c, widths(c, self.alpha_z))


def basis_rows(z: NDArray[np.float64], c: NDArray[np.float64], alpha_z: float) -> Rows:
    """Evaluate the normalised basis of eq. 11 at phases ``z``, keeping only non-negligible terms.

    Basis ``i`` is kept at ``z`` iff ``h_i (z - c_i)^2 <= m + ln(1 / TRUNCATION)``, where ``m`` is
    the smallest exponent at ``z``. With ``h_i = N^1.5 / (c_i alpha_z)`` (eq. 12) that is
    ``(z - c_i)^2 <= k c_i`` with ``k = (m + ln(1/TRUNCATION)) alpha_z / N^1.5``: an interval of
    ``c`` with closed-form ends, hence a contiguous run of indices. Exponents are taken relative to
    ``m``, so phases outside the centres' range do not underflow.

    Parameters
    ----------
    z
        Phases (T,).
    c
        Centres (N,) of eq. 12, decreasing.
    alpha_z
        Phase decay rate; sets the bandwidths ``h_i`` of eq. 12.
    """
    z = np.ascontiguousarray(z, dtype=float)
    n = len(c)
    h = widths(c, alpha_z)
    rc = c[::-1]  # increasing
    # (z - c)^2 / c is decreasing for c < z and increasing for c > z, so the smallest exponent is at
    # one of the two centres that bracket z.
    j = np.searchsorted(rc, z)
    near = np.stack([n - 1 - np.clip(j - 1, 0, n - 1), n - 1 - np.clip(j, 0, n - 1)])
    expo = h[near] * (z - c[near]) ** 2
    m = expo.min(axis=0)
    nearest = np.where(expo[0] <= expo[1], near[0], near[1])
    k = (m + _LOG_TRUNCATION) * alpha_z / n**1.5
    root = np.sqrt(z * k + 0.25 * k * k)
    lo = n - np.searchsorted(rc, z + 0.5 * k + root, side="right")
    hi = n - np.searchsorted(rc, z + 0.5 * k - root, side="left")
    lo = np.minimum(lo, nearest).astype(np.int64)  # guard against rounding at the interval's ends
    count = (np.maximum(hi, nearest + 1) - lo).astype(np.int64)
    values = np.empty((len(z), int(count.max(initial=1))))
    _exponents(z, lo, count, c, h, m, values)
    np.exp(values, out=values)
    values /= values.sum(axis=1, keepdims=True)
    return Rows(lo=lo, count=count, values=values, n_basis=n)


def fit_weights(
    rows: Rows, targets: NDArray[np.float64], ridge: float = DEFAULT_RIDGE
) -> NDArray[np.float64]:
    """Banded ridge least squares for eq. 16: ``w = (Psi^T Psi + lambda I)^-1 Psi^T F``.

    Parameters
    ----------
    rows
        The truncated basis at the demonstration's phases (:func:`basis_rows`).
    targets
        ``F`` (T, C): one column per regressed channel; all share one factorisation.
    ridge
        ``lambda`` relative to the mean diagonal of ``Psi^T Psi`` (module docstring).

    Returns
    -------
    ndarray
        Weights (N, C).
    """
    targets = np.ascontiguousarray(targets, dtype=float)
    if targets.ndim != 2 or targets.shape[0] != len(rows.lo):
        raise ValueError(f"targets must have shape ({len(rows.lo)}, C), got {targets.shape}")
    n = rows.n_basis
    band = np.zeros(
        (n, rows.values.shape[1])
    )  # band[j, d] = (Psi^T Psi)[j + d, j]: LAPACK lower band, transposed
    rhs = np.zeros((n, targets.shape[1]))
    block = max(16, int(band.shape[1] / 16 * len(rows.lo) / n))
    _normal_equations(rows.lo, rows.count, rows.values, targets, block, band, rhs)
    band[:, 0] += ridge * band[:, 0].mean()
    try:
        return scipy.linalg.solveh_banded(
            band.T, rhs, lower=True, overwrite_ab=True, overwrite_b=True, check_finite=False
        )
    except np.linalg.LinAlgError as exc:
        raise ValueError(
            f"Psi^T Psi + ridge I is not positive definite ({exc}); use a positive ridge or fewer "
            "basis functions than samples"
        ) from exc


def design_dense(
    z: NDArray[np.float64], c: NDArray[np.float64], h: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The full, untruncated ``Psi`` (T, N) of eq. 11: the dense reference for tests and
    benchmarks."""
    expo = -h * (np.asarray(z, dtype=float)[:, None] - c) ** 2
    psi = np.exp(expo - expo.max(axis=1, keepdims=True))
    return psi / psi.sum(axis=1, keepdims=True)


def fit_weights_dense(
    basis: Basis,
    z: NDArray[np.float64],
    targets: NDArray[np.float64],
    ridge: float = DEFAULT_RIDGE,
    chunk: int = 2048,
) -> NDArray[np.float64]:
    """Dense reference for :func:`fit_weights`: the same ridge problem, every ``psi_i`` everywhere.

    Accumulates ``Psi^T Psi`` and ``Psi^T F`` over chunks of ``chunk`` samples (to bound memory, not
    work: ``O(T N^2)``) and solves with a dense Cholesky factorisation.
    """
    n = basis.n_basis
    gram = np.zeros((n, n))
    rhs = np.zeros((n, targets.shape[1]))
    for s in range(0, len(z), chunk):
        psi = basis.dense(z[s : s + chunk])
        gram += psi.T @ psi
        rhs += psi.T @ targets[s : s + chunk]
    gram[np.diag_indices(n)] += ridge * np.trace(gram) / n
    return scipy.linalg.solve(gram, rhs, assume_a="pos")


@jit
def _exponents(z, lo, count, c, h, m, out):  # pragma: no cover - compiled
    """``out[k, a] = m_k - h_i (z_k - c_i)^2`` for ``i = lo_k + a``, ``a < count_k``; ``-inf``
    beyond."""
    for k in range(z.shape[0]):
        for a in range(count[k]):
            d = z[k] - c[lo[k] + a]
            out[k, a] = m[k] - h[lo[k] + a] * d * d
        for a in range(count[k], out.shape[1]):
            out[k, a] = -np.inf


@jit
def _normal_equations(lo, count, values, targets, block, band, rhs):  # pragma: no cover - compiled
    """Accumulate ``Psi^T Psi`` (lower band, transposed) and ``Psi^T F`` block by block with
    BLAS."""
    width = band.shape[1]
    for start in range(0, lo.shape[0], block):
        stop = min(start + block, lo.shape[0])
        first = lo[start]
        span = 0
        for k in range(start, stop):
            span = max(span, lo[k] + count[k] - first)
        dense = np.zeros((stop - start, span))
        for k in range(start, stop):
            for a in range(count[k]):
                dense[k - start, lo[k] - first + a] = values[k, a]
        gram = np.dot(dense.T, dense)
        proj = np.dot(dense.T, targets[start:stop])
        for a in range(span):
            # gram is symmetric; entries beyond the band are exactly zero (never both active)
            for d in range(min(span - a, width)):
                band[first + a, d] += gram[a, a + d]
            for ch in range(rhs.shape[1]):
                rhs[first + a, ch] += proj[a, ch]


@jit
def _rows_dot(lo, count, values, weights, out):  # pragma: no cover - compiled
    """``out[k] = sum_a values[k, a] weights[lo_k + a]``."""
    acc = np.zeros(weights.shape[1])  # local accumulator: numba cannot rule out aliasing with out
    for k in range(lo.shape[0]):
        acc[:] = 0.0
        for a in range(count[k]):
            p = values[k, a]
            w = weights[lo[k] + a]
            for ch in range(acc.shape[0]):
                acc[ch] += p * w[ch]
        out[k] = acc
