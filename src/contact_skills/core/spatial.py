"""Quaternion and pose math (paper eqs. 2-8, 10 and 30).

Conventions, stated once for the whole package
----------------------------------------------
- SI units everywhere: m, rad, s, N, Nm. The control period is ``dt = 1e-3`` s (1 kHz, as the
  Franka Control Interface).
- Quaternions are unit and **scalar first**, ``q = (w, x, y, z)``: the paper's ``v + u`` with
  scalar part ``v = w`` and vector part ``u = (x, y, z)``; MuJoCo uses the same order.
  SciPy's ``Rotation`` is scalar last, which is why tests convert explicitly.
- ``log(q) = arccos(w) u / |u|`` returns the *half* rotation vector (eq. 5), so a rotation by angle
  ``theta`` about unit axis ``n`` has ``log(q) = theta / 2 * n`` and ``exp(theta / 2 * n) = q``
  (eq. 6). Angular velocity between consecutive orientations is
  ``omega = 2 log(q_{t+1} * conj(q_t)) / dt`` (eq. 7), and its inverse
  ``q_{t+1} = exp(omega dt / 2) * q_t`` (eq. 8). ``omega`` is expressed in the frame in which the
  quaternions are expressed (left multiplication: a world-frame angular velocity for world-frame
  orientations).
- ``q`` and ``-q`` are the same rotation; sequences (demonstrations, references) are kept
  sign-continuous with :func:`quat_make_continuous`.
- A pose is ``(p, q)``: position ``p`` (3,) and orientation ``q`` (4,). Trajectories are arrays:
  positions (T, 3), quaternions (T, 4), wrenches (T, 6) ordered ``(Fx, Fy, Fz, Mx, My, Mz)``,
  time (T,).
- Frames: the robot base frame ``O`` and the tool centre point ``TCP``. The admittance deviation
  ``X_e`` and the wrenches ``F_ext``, ``F_d`` live in the TCP frame; the reference ``X_d`` and the
  command ``X_c`` live in the base frame, composed as ``X_c = X_d X_e`` (eq. 10).

Every function is vectorised over leading axes: a quaternion argument has shape (..., 4), a vector
(..., 3), and the leading axes broadcast.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "IDENTITY_QUAT",
    "angular_velocity",
    "integrate_orientation",
    "matrix_to_quat",
    "orientation_error",
    "pose_compose",
    "pose_inverse",
    "pose_to_transform",
    "quat_conj",
    "quat_exp",
    "quat_from_rotvec",
    "quat_log",
    "quat_make_continuous",
    "quat_mul",
    "quat_norm",
    "quat_normalize",
    "quat_rotate",
    "quat_to_matrix",
    "quat_to_rotvec",
    "transform_to_pose",
]

IDENTITY_QUAT = np.array([1.0, 0.0, 0.0, 0.0])
"""The identity rotation ``1 + [0, 0, 0]``."""

_SMALL = 1e-12


def _f(a: ArrayLike) -> NDArray[np.float64]:
    return np.asarray(a, dtype=float)


def quat_mul(q1: ArrayLike, q2: ArrayLike) -> NDArray[np.float64]:
    """Hamilton product ``q1 * q2`` (paper eq. 2).

    ``(v1 v2 - u1.u2) + (v1 u2 + v2 u1 + u1 x u2)``.
    """
    q1, q2 = _f(q1), _f(q2)
    v1, u1 = q1[..., :1], q1[..., 1:]
    v2, u2 = q2[..., :1], q2[..., 1:]
    v = v1 * v2 - np.sum(u1 * u2, axis=-1, keepdims=True)
    u = v1 * u2 + v2 * u1 + np.cross(u1, u2)
    return np.concatenate([v, u], axis=-1)


def quat_conj(q: ArrayLike) -> NDArray[np.float64]:
    """Conjugate ``v - u`` (paper eq. 3); the inverse of a unit quaternion."""
    q = _f(q)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_norm(q: ArrayLike) -> NDArray[np.float64]:
    """Norm ``sqrt(v^2 + |u|^2)`` (paper eq. 4)."""
    return np.linalg.norm(_f(q), axis=-1)


def quat_normalize(q: ArrayLike) -> NDArray[np.float64]:
    """Scale to unit norm. Raises ``ValueError`` for a (near) zero quaternion."""
    q = _f(q)
    n = quat_norm(q)[..., None]
    if np.any(n < _SMALL):
        raise ValueError("cannot normalise a zero quaternion")
    return q / n


def quat_log(q: ArrayLike) -> NDArray[np.float64]:
    """Quaternion logarithm ``S^3 -> R^3`` (paper eq. 5): ``arccos(v) u / |u|``, zero if ``u = 0``.

    Evaluated as ``atan2(|u|, v) u / |u|``, which equals ``arccos(v) u / |u|`` on the unit sphere
    but keeps full precision for rotations near zero. Returns the half rotation vector.
    """
    q = _f(q)
    v, u = q[..., 0], q[..., 1:]
    n = np.linalg.norm(u, axis=-1)
    angle = np.arctan2(n, v)
    # For |u| -> 0 and v > 0, atan2(n, v) / n -> 1 / v; at v = -1 the paper's "otherwise" gives 0.
    near = n <= _SMALL
    scale = np.where(near, np.where(v > 0, 1.0, 0.0) / np.where(v > 0, v, 1.0),
                     angle / np.where(near, 1.0, n))
    return u * scale[..., None]


def quat_exp(r: ArrayLike) -> NDArray[np.float64]:
    """Quaternion exponential ``R^3 -> S^3`` (paper eq. 6): ``cos|r| + sin|r| r / |r|``."""
    r = _f(r)
    n = np.linalg.norm(r, axis=-1)
    # sin(n) / n with its series near zero
    sinc = np.where(n > 1e-8, np.sin(n) / np.where(n > 1e-8, n, 1.0), 1.0 - n * n / 6.0)
    return np.concatenate([np.cos(n)[..., None], r * sinc[..., None]], axis=-1)


def quat_from_rotvec(rotvec: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion of a rotation vector ``theta n``: ``exp(theta n / 2)``."""
    return quat_exp(0.5 * _f(rotvec))


def quat_to_rotvec(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation vector ``2 log(q)`` of the shorter of ``q`` and ``-q`` (angle in [0, pi])."""
    q = _f(q)
    q = np.where(q[..., :1] < 0.0, -q, q)
    return 2.0 * quat_log(q)


def _shortest(q: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.where(q[..., :1] < 0.0, -q, q)


def angular_velocity(q_t: ArrayLike, q_next: ArrayLike, dt: float) -> NDArray[np.float64]:
    """Angular velocity that rotates ``q_t`` into ``q_next`` in ``dt`` seconds (paper eq. 7).

    ``omega = 2 log(q_next * conj(q_t)) / dt``, taking the shorter way round (``q_next`` and
    ``-q_next`` give the same ``omega``), so a sign flip in a sequence is not a full turn.
    """
    if dt <= 0:
        raise ValueError(f"dt must be positive, got {dt}")
    dq = _shortest(quat_mul(q_next, quat_conj(q_t)))
    return 2.0 * quat_log(dq) / dt


def integrate_orientation(q_t: ArrayLike, omega: ArrayLike, dt: float) -> NDArray[np.float64]:
    """Rotate ``q_t`` by angular velocity ``omega`` for ``dt`` seconds (paper eq. 8).

    ``q_next = exp(omega dt / 2) * q_t``; the inverse of :func:`angular_velocity`.
    """
    return quat_mul(quat_exp(0.5 * dt * _f(omega)), q_t)


def orientation_error(q: ArrayLike, q_d: ArrayLike) -> NDArray[np.float64]:
    """Orientation error ``e^o`` of the paper's reward and termination (eq. 30).

    ``2 |log(q * conj(q_d))|``, and ``2 pi`` where ``q * conj(q_d) = -1``. With the ``atan2`` form
    of the logarithm both cases are the single expression ``2 atan2(|u|, v)``, continuous at
    ``-1``. As in the paper the error is not sign-invariant: ``q_d`` and ``-q_d`` are ``2 pi``
    apart, which is why references and measurements are kept on the same hemisphere.
    """
    dq = quat_mul(q, quat_conj(q_d))
    return 2.0 * np.arctan2(np.linalg.norm(dq[..., 1:], axis=-1), dq[..., 0])


def quat_make_continuous(q: ArrayLike) -> NDArray[np.float64]:
    """Flip signs along the first axis so that consecutive quaternions have a positive dot product.

    ``q`` has shape (T, 4); the first sample keeps its sign.
    """
    q = _f(q).copy()
    if q.ndim != 2 or q.shape[1] != 4:
        raise ValueError(f"expected a (T, 4) quaternion sequence, got shape {q.shape}")
    if len(q) < 2:
        return q
    dots = np.sum(q[1:] * q[:-1], axis=1)
    flips = np.concatenate([[1.0], np.cumprod(np.where(dots < 0.0, -1.0, 1.0))])
    return q * flips[:, None]


def quat_to_matrix(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix (..., 3, 3) of unit quaternion(s) (..., 4)."""
    q = _f(q)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = np.empty(q.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - w * z)
    r[..., 0, 2] = 2 * (x * z + w * y)
    r[..., 1, 0] = 2 * (x * y + w * z)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - w * x)
    r[..., 2, 0] = 2 * (x * z - w * y)
    r[..., 2, 1] = 2 * (y * z + w * x)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def matrix_to_quat(r: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion (..., 4), with ``w >= 0``, of rotation matrix (..., 3, 3).

    Shepperd's method: pick the largest of ``w, x, y, z`` to divide by, for accuracy everywhere.
    """
    r = _f(r)
    # Four candidate formulas, each dividing by 4x one component; keep the best conditioned.
    w4 = 1.0 + r[..., 0, 0] + r[..., 1, 1] + r[..., 2, 2]
    x4 = 1.0 + r[..., 0, 0] - r[..., 1, 1] - r[..., 2, 2]
    y4 = 1.0 - r[..., 0, 0] + r[..., 1, 1] - r[..., 2, 2]
    z4 = 1.0 - r[..., 0, 0] - r[..., 1, 1] + r[..., 2, 2]
    a = r[..., 2, 1] - r[..., 1, 2]  # 4 w x
    b = r[..., 0, 2] - r[..., 2, 0]  # 4 w y
    c = r[..., 1, 0] - r[..., 0, 1]  # 4 w z
    d = r[..., 0, 1] + r[..., 1, 0]  # 4 x y
    e = r[..., 0, 2] + r[..., 2, 0]  # 4 x z
    f = r[..., 1, 2] + r[..., 2, 1]  # 4 y z
    cands = np.stack(
        [
            np.stack([w4, a, b, c], -1),
            np.stack([a, x4, d, e], -1),
            np.stack([b, d, y4, f], -1),
            np.stack([c, e, f, z4], -1),
        ],
        axis=-2,
    )
    k = np.argmax(np.stack([w4, x4, y4, z4], -1), axis=-1)
    q = np.take_along_axis(cands, k[..., None, None], axis=-2)[..., 0, :]
    return quat_normalize(_shortest(q))


def quat_rotate(q: ArrayLike, v: ArrayLike) -> NDArray[np.float64]:
    """Rotate vector(s) ``v`` (..., 3) by unit quaternion(s) ``q``: ``q * (0 + v) * conj(q)``."""
    q, v = _f(q), _f(v)
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def pose_to_transform(p: ArrayLike, q: ArrayLike) -> NDArray[np.float64]:
    """4x4 homogeneous transform(s) (..., 4, 4) of pose(s) ``(p, q)``."""
    p, q = _f(p), _f(q)
    shape = np.broadcast_shapes(p.shape[:-1], q.shape[:-1])
    t = np.zeros(shape + (4, 4))
    t[..., :3, :3] = quat_to_matrix(q)
    t[..., :3, 3] = p
    t[..., 3, 3] = 1.0
    return t


def transform_to_pose(t: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pose ``(p, q)`` of 4x4 transform(s); ``q`` has ``w >= 0``."""
    t = _f(t)
    return t[..., :3, 3].copy(), matrix_to_quat(t[..., :3, :3])


def pose_compose(
    p1: ArrayLike, q1: ArrayLike, p2: ArrayLike, q2: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pose product ``X1 X2``: ``(p1 + R(q1) p2, q1 * q2)``.

    With ``X1 = X_d`` (base frame) and ``X2 = X_e`` (TCP frame) this is the commanded pose
    ``X_c = X_d X_e`` of paper eq. 10.
    """
    return _f(p1) + quat_rotate(q1, p2), quat_mul(q1, q2)


def pose_inverse(p: ArrayLike, q: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Inverse pose ``X^-1 = (-R^T p, conj(q))``."""
    qc = quat_conj(q)
    return -quat_rotate(qc, p), qc
