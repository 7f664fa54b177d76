"""Compiled scalar kernels of :mod:`contact_skills.core.spatial` for the 1 kHz inner loops.

The vectorised functions in :mod:`contact_skills.core.spatial` are the reference; these are the same
equations on single (4,) quaternions and (3,) vectors, compiled with numba so that a loop over
20,000 steps costs microseconds per step. Every kernel keeps its pure-Python original as
``kernel.py_func`` (numba's convention); ``tests/test_kernels.py`` checks both against the
vectorised reference. Setting ``NUMBA_DISABLE_JIT=1`` runs everything in pure Python.
"""

from __future__ import annotations

import math

import numba
import numpy as np

jit = numba.njit(cache=True, fastmath=False, nogil=True)


@jit
def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` (paper eq. 2)."""
    out = np.empty(4)
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + b[0] * a[1] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] + b[0] * a[2] + a[3] * b[1] - a[1] * b[3]
    out[3] = a[0] * b[3] + b[0] * a[3] + a[1] * b[2] - a[2] * b[1]
    return out


@jit
def qconj(q: np.ndarray) -> np.ndarray:
    """Conjugate (paper eq. 3)."""
    out = np.empty(4)
    out[0] = q[0]
    out[1] = -q[1]
    out[2] = -q[2]
    out[3] = -q[3]
    return out


@jit
def qlog(q: np.ndarray) -> np.ndarray:
    """Logarithm (paper eq. 5), half rotation vector, ``atan2`` form as in ``spatial.quat_log``."""
    out = np.zeros(3)
    n = math.sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if n > 1e-12:
        s = math.atan2(n, q[0]) / n
    elif q[0] > 0.0:
        s = 1.0 / q[0]
    else:
        s = 0.0
    out[0] = q[1] * s
    out[1] = q[2] * s
    out[2] = q[3] * s
    return out


@jit
def qexp(r: np.ndarray) -> np.ndarray:
    """Exponential (paper eq. 6)."""
    out = np.empty(4)
    n = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    s = math.sin(n) / n if n > 1e-8 else 1.0 - n * n / 6.0
    out[0] = math.cos(n)
    out[1] = r[0] * s
    out[2] = r[1] * s
    out[3] = r[2] * s
    return out


@jit
def qrotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vector ``v`` by unit quaternion ``q``."""
    tx = 2.0 * (q[2] * v[2] - q[3] * v[1])
    ty = 2.0 * (q[3] * v[0] - q[1] * v[2])
    tz = 2.0 * (q[1] * v[1] - q[2] * v[0])
    out = np.empty(3)
    out[0] = v[0] + q[0] * tx + q[2] * tz - q[3] * ty
    out[1] = v[1] + q[0] * ty + q[3] * tx - q[1] * tz
    out[2] = v[2] + q[0] * tz + q[1] * ty - q[2] * tx
    return out


@jit
def qnormalize(q: np.ndarray) -> np.ndarray:
    """Unit-norm copy of ``q``."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return q / n


@jit
def mat_to_quat(b, r0, q0):
    """Unit quaternion (w >= 0) of the row-major 3x3 rotation ``b[r0:r0+9]`` into ``b[q0:q0+4]``
    (Shepperd's method)."""
    r00, r01, r02 = b[r0], b[r0 + 1], b[r0 + 2]
    r10, r11, r12 = b[r0 + 3], b[r0 + 4], b[r0 + 5]
    r20, r21, r22 = b[r0 + 6], b[r0 + 7], b[r0 + 8]
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        w, x, y, z = 0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        w, x, y, z = (r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        w, x, y, z = (r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        w, x, y, z = (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0.0:
        n = -n
    b[q0], b[q0 + 1], b[q0 + 2], b[q0 + 3] = w / n, x / n, y / n, z / n
