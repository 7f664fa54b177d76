"""Franka Control Interface (FCI) limit checks on the stream of commanded Cartesian poses.

The simulated Panda is driven, like the real one, through the FCI *Cartesian pose* interface at
1 kHz. What reaches these checks is the command after libfranka's own command path (its low-pass
and rate limiter, :mod:`contact_skills.robot.command_path`, on by default as in libfranka 0.9;
off for pylibfranka's active control). The robot differentiates consecutive commanded values at
``dt = 1 ms`` and aborts the motion with an error as soon as one of the *necessary conditions* is
broken. This module reproduces those
checks; it is where the paper's "joint acceleration discontinuity" errors come from.

What is checked, and how (Franka docs, "Robot and interface specifications"; libfranka
``include/franka/rate_limiting.h``, ``include/franka/errors.h``)
-----------------------------------------------------------------------------------------------
For every commanded pose ``(p_k, q_k)`` the robot forms backward differences at ``dt``::

    v_k = (p_k - p_{k-1}) / dt          omega_k = 2 log(q_k * conj(q_{k-1})) / dt   (paper eq. 7)
    a_k = (v_k - v_{k-1}) / dt          alpha_k = (omega_k - omega_{k-1}) / dt
    j_k = (a_k - a_{k-1}) / dt          jerk_k  = (alpha_k - alpha_{k-1}) / dt

(the shorter way round for ``omega``, as libfranka's angle-axis of ``R_k R_{k-1}^T``), and the same
three differences of the joint targets that inverse kinematics gives for the pose. The state is
the last commanded pose / joint target and their last velocity and acceleration: exactly the
information in the last three commanded values. A motion starts from rest at the current pose
(``reset``): the docs require ``p_c = p``, zero velocity and zero acceleration at the start.
Translational and rotational quantities are checked by their Euclidean norm (libfranka's
``limitRate`` limits norms; the norm bounds every component, so this is the conservative reading
of the docs' ``-p_max < p_c < p_max``). Joint quantities are checked per joint.

Error names are the member names of libfranka's ``franka::Errors``. Note libfranka's naming: a
*velocity discontinuity* is an acceleration over its limit (the velocity jumps), an *acceleration
discontinuity* is a jerk over its limit (the acceleration jumps).

Check order (the priority in which ``check`` reports the first violation)
-------------------------------------------------------------------------
The FCI raises every violated flag at once; libfranka's exception lists them all. ``check``
returns one name, the first of this fixed list, and :meth:`FCILimitChecker.violations` gives all
of the last cycle's flags in the same order.

1. ``cartesian_position_motion_generator_invalid_frame``: non-finite pose or a quaternion whose
   norm is off 1 by more than ``LimitSpec.frame_tolerance`` (libfranka's ``checkMatrix`` tests the
   rotation's column norms against 1e-5). It is reported alone: the command is rejected.
2. ``cartesian_motion_generator_acceleration_discontinuity``: translational or rotational jerk.
3. ``cartesian_motion_generator_velocity_discontinuity``: translational or rotational acceleration.
4. ``cartesian_motion_generator_velocity_limits_violation``: translational or rotational velocity.
5. ``cartesian_motion_generator_joint_position_limits_violation``: IK target outside
   ``[q_min, q_max]``.
6. ``cartesian_motion_generator_joint_acceleration_discontinuity``: joint jerk.
7. ``cartesian_motion_generator_joint_velocity_discontinuity``: joint acceleration.
8. ``cartesian_motion_generator_joint_velocity_limits_violation``: joint velocity.
9. ``cartesian_reflex``: measured external wrench over the collision threshold.

Cartesian before joint because the pose is checked before inverse kinematics. Within each chain
the highest derivative comes first because it is the most sensitive one: a one-cycle step of size
``s`` from rest has ``v = s/dt``, ``a = s/dt^2``, ``j = s/dt^3``, and with the Franka values the
jerk limit trips for the smallest step (Cartesian: 6.5 um against 13 um for the acceleration and
1.7 mm for the velocity; the same holds for every joint and for rotation). So a 1 mm jump in one
cycle (1 m/s, 1000 m/s^2, 1e6 m/s^3) reports
``cartesian_motion_generator_acceleration_discontinuity`` (and :meth:`~FCILimitChecker.violations`
adds the velocity discontinuity), and small high-frequency ripple, such as a 10,000-basis force fit
pushed through the admittance controller, first shows as the joint acceleration discontinuity the
paper reports.

Not modelled: the elbow (we command no elbow, so ``cartesian_motion_generator_elbow_*`` cannot
occur), ``cartesian_position_motion_generator_start_pose_invalid`` (Franka documents no tolerance;
a first command far from the current pose trips the discontinuity checks instead), torque, power
and communication limits.

One implementation
------------------
:class:`FCILimitChecker` (a stream, one command at a time, as the robot sees it) and
:func:`check_trajectory` (a whole trajectory, for the pre-flight check of
:mod:`contact_skills.runtime.check`) run the same compiled per-cycle kernel, so the two cannot drift
apart. libfranka's rate limiter, which the paper ran with switched off, is in
:mod:`.rate_limiting`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_skills.core.kernels import qconj, qlog, qmul
from contact_skills.robot._layout import Layout
from contact_skills.robot.interface import DT
from contact_skills.robot.models import PANDA, FrankaLimits, robot_model

__all__ = [
    "CARTESIAN_ACCELERATION_DISCONTINUITY",
    "CARTESIAN_INVALID_FRAME",
    "CARTESIAN_REFLEX",
    "CARTESIAN_VELOCITY_DISCONTINUITY",
    "CARTESIAN_VELOCITY_LIMITS_VIOLATION",
    "DT",
    "ERROR_NAMES",
    "JOINT_ACCELERATION_DISCONTINUITY",
    "JOINT_POSITION_LIMITS_VIOLATION",
    "JOINT_VELOCITY_DISCONTINUITY",
    "JOINT_VELOCITY_LIMITS_VIOLATION",
    "FCILimitChecker",
    "LimitSpec",
    "check_trajectory",
    "first_violation",
]

CARTESIAN_INVALID_FRAME = "cartesian_position_motion_generator_invalid_frame"
CARTESIAN_ACCELERATION_DISCONTINUITY = "cartesian_motion_generator_acceleration_discontinuity"
CARTESIAN_VELOCITY_DISCONTINUITY = "cartesian_motion_generator_velocity_discontinuity"
CARTESIAN_VELOCITY_LIMITS_VIOLATION = "cartesian_motion_generator_velocity_limits_violation"
JOINT_POSITION_LIMITS_VIOLATION = "cartesian_motion_generator_joint_position_limits_violation"
JOINT_ACCELERATION_DISCONTINUITY = "cartesian_motion_generator_joint_acceleration_discontinuity"
JOINT_VELOCITY_DISCONTINUITY = "cartesian_motion_generator_joint_velocity_discontinuity"
JOINT_VELOCITY_LIMITS_VIOLATION = "cartesian_motion_generator_joint_velocity_limits_violation"
CARTESIAN_REFLEX = "cartesian_reflex"

ERROR_NAMES: tuple[str, ...] = (
    CARTESIAN_INVALID_FRAME,
    CARTESIAN_ACCELERATION_DISCONTINUITY,
    CARTESIAN_VELOCITY_DISCONTINUITY,
    CARTESIAN_VELOCITY_LIMITS_VIOLATION,
    JOINT_POSITION_LIMITS_VIOLATION,
    JOINT_ACCELERATION_DISCONTINUITY,
    JOINT_VELOCITY_DISCONTINUITY,
    JOINT_VELOCITY_LIMITS_VIOLATION,
    CARTESIAN_REFLEX,
)
"""libfranka ``franka::Errors`` member names, in the priority order in which they are reported."""

_E_FRAME, _E_CJERK, _E_CACC, _E_CVEL, _E_JPOS, _E_JJERK, _E_JACC, _E_JVEL, _E_REFLEX = range(9)


@dataclass(frozen=True)
class LimitSpec:
    """Every limit the checker applies, SI units.

    Sources:

    - ``dt``: the FCI period, libfranka ``kDeltaT = 1e-3`` (:data:`DT`).
    - Cartesian and joint kinematic limits: the Panda's published ones,
      :data:`contact_skills.robot.models.PANDA` (its docstring gives the source), or another
      robot's with :meth:`for_robot`.
    - ``reflex_wrench`` (100, 100, 100 N, 30, 30, 30 Nm, per component of the measured external
      wrench): a project value. The FCI raises ``cartesian_reflex`` when the estimated external
      wrench exceeds the upper Cartesian thresholds of ``setCollisionBehavior``; libfranka's
      examples set 20 N / 25 Nm, which a pressed contact task exceeds at once, so contact
      applications raise them (100 N force thresholds are common). Set it per task.
    - ``frame_tolerance``: allowed ``| |q| - 1 |``; libfranka's ``isHomogeneousTransformation``
      allows 1e-5 on the rotation's column norms.

    The checker applies these datasheet values as they are: they are what the robot enforces.
    The rate limiter uses :func:`contact_skills.robot.rate_limiting.rate_limiter_limits`,
    libfranka's reduced values.
    """

    dt: float = DT
    max_translational_velocity: float = PANDA.max_translational_velocity
    max_translational_acceleration: float = PANDA.max_translational_acceleration
    max_translational_jerk: float = PANDA.max_translational_jerk
    max_rotational_velocity: float = PANDA.max_rotational_velocity
    max_rotational_acceleration: float = PANDA.max_rotational_acceleration
    max_rotational_jerk: float = PANDA.max_rotational_jerk
    q_min: tuple[float, ...] = PANDA.q_min
    q_max: tuple[float, ...] = PANDA.q_max
    max_joint_velocity: tuple[float, ...] = PANDA.dq_max
    max_joint_acceleration: tuple[float, ...] = PANDA.ddq_max
    max_joint_jerk: tuple[float, ...] = PANDA.dddq_max
    reflex_wrench: tuple[float, ...] = (100.0, 100.0, 100.0, 30.0, 30.0, 30.0)
    frame_tolerance: float = 1e-5

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple):
                n = 6 if f.name == "reflex_wrench" else 7
                if len(v) != n:
                    raise ValueError(f"{f.name} needs {n} values, got {len(v)}")
                object.__setattr__(self, f.name, tuple(float(x) for x in v))
        if self.dt <= 0:
            raise ValueError(f"dt must be positive, got {self.dt}")
        if any(lo >= hi for lo, hi in zip(self.q_min, self.q_max, strict=True)):
            raise ValueError("q_min must be below q_max for every joint")

    @classmethod
    def for_robot(cls, robot: str | FrankaLimits, **overrides: object) -> LimitSpec:
        """The checks of the robot ``robot`` (a name of
        :data:`~contact_skills.robot.models.ROBOT_MODELS`, e.g. ``"fr3"``, or a
        :class:`~contact_skills.robot.models.FrankaLimits`): its Cartesian and joint limits, the
        other fields at their defaults unless given in ``overrides``.

        The robot stops on its own limits, so a check meant to predict it must use the same
        robot's table; the FR3's differ from the Panda's in both directions.
        """
        r = robot_model(robot)
        values: dict[str, object] = {
            "max_translational_velocity": r.max_translational_velocity,
            "max_translational_acceleration": r.max_translational_acceleration,
            "max_translational_jerk": r.max_translational_jerk,
            "max_rotational_velocity": r.max_rotational_velocity,
            "max_rotational_acceleration": r.max_rotational_acceleration,
            "max_rotational_jerk": r.max_rotational_jerk,
            "q_min": r.q_min,
            "q_max": r.q_max,
            "max_joint_velocity": r.dq_max,
            "max_joint_acceleration": r.ddq_max,
            "max_joint_jerk": r.dddq_max,
        }
        values.update(overrides)
        return cls(**values)

    def packed(self) -> NDArray[np.float64]:
        """Flat float array in the layout the compiled kernels read (the ``_L_*`` offsets).

        The period is not in it: the kernel takes it per cycle, because a trajectory given by
        its time stamps has a period per sample.
        """
        out = np.empty(_L_SIZE)
        out[_L_TV] = self.max_translational_velocity
        out[_L_TA] = self.max_translational_acceleration
        out[_L_TJ] = self.max_translational_jerk
        out[_L_RV] = self.max_rotational_velocity
        out[_L_RA] = self.max_rotational_acceleration
        out[_L_RJ] = self.max_rotational_jerk
        out[_L_FTOL] = self.frame_tolerance
        out[_L_QMIN:_L_QMIN + 7] = self.q_min
        out[_L_QMAX:_L_QMAX + 7] = self.q_max
        out[_L_DQ:_L_DQ + 7] = self.max_joint_velocity
        out[_L_DDQ:_L_DDQ + 7] = self.max_joint_acceleration
        out[_L_DDDQ:_L_DDDQ + 7] = self.max_joint_jerk
        out[_L_WRENCH:_L_WRENCH + 6] = self.reflex_wrench
        return out


# ---- layout of the packed limits ---------------------------------------------------------------
_lim = Layout()
_L_TV = _lim.slot(1)
_L_TA = _lim.slot(1)
_L_TJ = _lim.slot(1)
_L_RV = _lim.slot(1)
_L_RA = _lim.slot(1)
_L_RJ = _lim.slot(1)
_L_FTOL = _lim.slot(1)
_L_QMIN = _lim.slot(7)
_L_QMAX = _lim.slot(7)
_L_DQ = _lim.slot(7)
_L_DDQ = _lim.slot(7)
_L_DDDQ = _lim.slot(7)
_L_WRENCH = _lim.slot(6)
_L_SIZE = _lim.size

# ---- layout of the checker state ---------------------------------------------------------------
_st = Layout()
_S_P = _st.slot(3)  # last commanded position
_S_V = _st.slot(3)  # its velocity
_S_A = _st.slot(3)  # and acceleration
_S_Q = _st.slot(4)  # last commanded quaternion
_S_W = _st.slot(3)  # angular velocity
_S_AL = _st.slot(3)  # angular acceleration
_S_J = _st.slot(7)  # last joint target
_S_JV = _st.slot(7)  # joint velocity
_S_JA = _st.slot(7)  # joint acceleration
_S_SIZE = _st.size

_jit = numba.njit(cache=True, fastmath=False, nogil=True)


@_jit
def _start(state, p, q, jq, use_joint):
    """Reset ``state`` to rest at pose ``(p, q)`` and, with ``use_joint``, joint target ``jq``."""
    state[:] = 0.0
    for i in range(3):
        state[_S_P + i] = p[i]
    for i in range(4):
        state[_S_Q + i] = q[i]
    if use_joint:
        for i in range(7):
            state[_S_J + i] = jq[i]


@_jit
def _cartesian_step(state, p, q, lim, dt):
    """Checks 2.-4.: backward differences of the pose against ``state`` (which holds v_{k-1},
    a_{k-1}); advances the Cartesian part of ``state`` and returns the violation bits."""
    dq = qmul(q, qconj(state[_S_Q:_S_Q + 4]))
    if dq[0] < 0.0:  # shorter way round: q and -q are the same rotation
        dq = -dq
    lg = qlog(dq)
    vn = 0.0
    an = 0.0
    jn = 0.0
    wn = 0.0
    aln = 0.0
    rjn = 0.0
    for i in range(3):
        v = (p[i] - state[_S_P + i]) / dt
        a = (v - state[_S_V + i]) / dt
        j = (a - state[_S_A + i]) / dt
        w = 2.0 * lg[i] / dt
        al = (w - state[_S_W + i]) / dt
        rj = (al - state[_S_AL + i]) / dt
        vn += v * v
        an += a * a
        jn += j * j
        wn += w * w
        aln += al * al
        rjn += rj * rj
        state[_S_P + i] = p[i]
        state[_S_V + i] = v
        state[_S_A + i] = a
        state[_S_W + i] = w
        state[_S_AL + i] = al
    for i in range(4):
        state[_S_Q + i] = q[i]
    mask = 0
    # "not (x < limit)" so that NaN counts as a violation; limits compared squared
    if not (jn < lim[_L_TJ] * lim[_L_TJ]) or not (rjn < lim[_L_RJ] * lim[_L_RJ]):
        mask |= 1 << _E_CJERK
    if not (an < lim[_L_TA] * lim[_L_TA]) or not (aln < lim[_L_RA] * lim[_L_RA]):
        mask |= 1 << _E_CACC
    if not (vn < lim[_L_TV] * lim[_L_TV]) or not (wn < lim[_L_RV] * lim[_L_RV]):
        mask |= 1 << _E_CVEL
    return mask


@_jit
def _joint_step(state, jq, lim, dt):
    """Checks 5.-8. on the joint targets after inverse kinematics; advances the joint part of
    ``state`` and returns the violation bits."""
    mask = 0
    for i in range(7):
        x = jq[i]
        v = (x - state[_S_J + i]) / dt
        a = (v - state[_S_JV + i]) / dt
        j = (a - state[_S_JA + i]) / dt
        if not (lim[_L_QMIN + i] < x < lim[_L_QMAX + i]):
            mask |= 1 << _E_JPOS
        if not (abs(j) < lim[_L_DDDQ + i]):
            mask |= 1 << _E_JJERK
        if not (abs(a) < lim[_L_DDQ + i]):
            mask |= 1 << _E_JACC
        if not (abs(v) < lim[_L_DQ + i]):
            mask |= 1 << _E_JVEL
        state[_S_J + i] = x
        state[_S_JV + i] = v
        state[_S_JA + i] = a
    return mask


@_jit
def _check_step(state, p, q, jq, use_joint, wrench, use_wrench, lim, dt, mask_out):
    """One FCI cycle of period ``dt``: flag the violations of command ``(p, q, jq)``, then
    advance ``state``.

    Returns the index (in ``ERROR_NAMES``) of the first violation, or -1; ``mask_out[0]`` gets the
    bit mask of all of them. An invalid frame is reported alone, but ``state`` still advances
    through it: a stream is stopped there anyway, and a whole trajectory
    (:func:`check_trajectory`, which does not latch) then differentiates the next samples
    against it rather than reporting the skipped sample as a jump.
    """
    mask = _cartesian_step(state, p, q, lim, dt)
    if use_joint:
        mask |= _joint_step(state, jq, lim, dt)
    # 9. Cartesian reflex on the measured external wrench
    if use_wrench:
        for i in range(6):
            if not (abs(wrench[i]) <= lim[_L_WRENCH + i]):
                mask |= 1 << _E_REFLEX
    # 1. frame validity, first in priority: such a command is rejected as a whole
    nq2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]
    finite = math.isfinite(nq2)
    for i in range(3):
        finite = finite and math.isfinite(p[i])
    if not finite or not abs(math.sqrt(nq2) - 1.0) <= lim[_L_FTOL]:
        mask = 1 << _E_FRAME
    mask_out[0] = mask
    if mask == 0:
        return -1
    first = 0
    while not (mask >> first) & 1:
        first += 1
    return first


@_jit
def _check_stream(dts, p, q, jq, use_joint, wrench, use_wrench, lim, masks):
    """``_start`` at sample 0, then ``_check_step`` for every sample ``k`` at period ``dts[k]``
    without latching: the bit mask of sample ``k`` into ``masks[k]``."""
    state = np.zeros(_S_SIZE)
    mask = np.zeros(1, dtype=np.int64)
    _start(state, p[0], q[0], jq[0], use_joint)
    for k in range(len(masks)):
        _check_step(state, p[k], q[k], jq[k], use_joint, wrench[k], use_wrench, lim, dts[k], mask)
        masks[k] = mask[0]


def _names_of(mask: int) -> tuple[str, ...]:
    return tuple(name for i, name in enumerate(ERROR_NAMES) if (mask >> i) & 1)


def _vec(x: ArrayLike, n: int, what: str) -> NDArray[np.float64]:
    a = np.ascontiguousarray(x, dtype=np.float64)
    if a.shape != (n,):
        raise ValueError(f"{what} must have shape ({n},), got {a.shape}")
    return a


class FCILimitChecker:
    """Stateful FCI check of a 1 kHz stream of poses as the robot receives them.

    Usage, per motion::

        checker.reset(p, q, joint_q)           # current pose: the motion starts from rest
        err = checker.check(p_c, q_c, joint_c, wrench)  # every cycle; None or an error name

    The first error is latched, as the robot stops: later calls return it without checking until
    the next :meth:`reset`. ``check`` does no allocation on the hot path: pass float64 ndarrays of
    shape (3,), (4,), (7,), (6,); anything else is converted (slower). Joint checks run when
    ``reset`` was given ``joint_q``; the wrench check when ``wrench`` is given.
    """

    def __init__(self, spec: LimitSpec | None = None) -> None:
        self.spec = spec if spec is not None else LimitSpec()
        self._lim = self.spec.packed()
        self._dt = float(self.spec.dt)
        self._state = np.zeros(_S_SIZE)
        self._mask = np.zeros(1, dtype=np.int64)
        self._zeros6 = np.zeros(6)
        self._zeros7 = np.zeros(7)
        self._use_joint = False
        self._started = False
        self.error: str | None = None
        """The latched error of the current motion, or None."""
        self.cycles = 0
        """Commands checked since the last reset."""

    def reset(self, p: ArrayLike, q: ArrayLike, joint_q: ArrayLike | None = None) -> None:
        """Start a motion at rest at the current pose ``(p, q)`` and joint positions ``joint_q``."""
        self._use_joint = joint_q is not None
        jq = _vec(joint_q, 7, "joint_q") if self._use_joint else self._zeros7
        _start(self._state, _vec(p, 3, "p"), _vec(q, 4, "q"), jq, self._use_joint)
        self._mask[0] = 0
        self.error = None
        self.cycles = 0
        self._started = True

    def check(
        self,
        p_cmd: NDArray[np.float64],
        q_cmd: NDArray[np.float64],
        joint_q: NDArray[np.float64] | None = None,
        wrench: NDArray[np.float64] | None = None,
    ) -> str | None:
        """Check one commanded pose; return the first violated error name (see module) or None."""
        if self.error is not None:
            return self.error
        if not self._started:
            raise RuntimeError("call reset() with the current pose before the first check()")
        if type(p_cmd) is not np.ndarray:
            p_cmd = _vec(p_cmd, 3, "p_cmd")
        if type(q_cmd) is not np.ndarray:
            q_cmd = _vec(q_cmd, 4, "q_cmd")
        if self._use_joint:
            if joint_q is None:
                raise ValueError("joint_q was given at reset(), so every check() needs it")
            if type(joint_q) is not np.ndarray:
                joint_q = _vec(joint_q, 7, "joint_q")
        else:
            joint_q = self._zeros7
        use_wrench = wrench is not None
        if not use_wrench:
            wrench = self._zeros6
        elif type(wrench) is not np.ndarray:
            wrench = _vec(wrench, 6, "wrench")
        code = _check_step(
            self._state, p_cmd, q_cmd, joint_q, self._use_joint, wrench, use_wrench, self._lim,
            self._dt, self._mask,
        )
        self.cycles += 1
        if code < 0:
            return None
        self.error = ERROR_NAMES[code]
        return self.error

    def violations(self) -> tuple[str, ...]:
        """Every error flagged by the last checked command, in priority order."""
        return _names_of(int(self._mask[0]))

    @property
    def velocity(self) -> NDArray[np.float64]:
        """Last commanded twist ``(v, omega)`` (6,) as the FCI differentiates it (a copy)."""
        s = self._state
        return np.concatenate([s[_S_V:_S_V + 3], s[_S_W:_S_W + 3]])

    @property
    def acceleration(self) -> NDArray[np.float64]:
        """Last commanded acceleration ``(a, alpha)`` (6,) (a copy)."""
        s = self._state
        return np.concatenate([s[_S_A:_S_A + 3], s[_S_AL:_S_AL + 3]])


# ---- whole trajectories -------------------------------------------------------------------------


def _rows(x: ArrayLike | None, n: int, width: int, what: str) -> NDArray[np.float64]:
    """``x`` as a C-contiguous float64 (n, width) array; zeros when ``x`` is None."""
    if x is None:
        return np.zeros((n, width))
    a = np.ascontiguousarray(x, dtype=np.float64)
    if a.shape != (n, width):
        raise ValueError(f"{what} must have shape ({n}, {width}), got {a.shape}")
    return a


def _periods(t_or_dt: float | ArrayLike, n: int) -> NDArray[np.float64]:
    """Period of every sample's backward differences, (n,). Sample 0 is the start pose, so its
    differences are zero at any positive period; it gets 1 s."""
    t = np.asarray(t_or_dt, dtype=float)
    dts = np.ones(n)
    if t.ndim == 0:
        dts[1:] = float(t)
    else:
        if t.shape != (n,):
            raise ValueError(f"time must have shape ({n},), got {t.shape}")
        dts[1:] = np.diff(t)
    if np.any(~(dts > 0)):
        raise ValueError("time steps must be positive")
    return dts


def _violation_masks(
    t_or_dt: float | ArrayLike,
    positions: ArrayLike,
    quaternions: ArrayLike,
    joint_positions: ArrayLike | None,
    wrenches: ArrayLike | None,
    spec: LimitSpec,
) -> NDArray[np.int64]:
    """Bit mask of every sample's violations, from the stateful checker's kernel."""
    p = np.ascontiguousarray(positions, dtype=np.float64)
    q = np.ascontiguousarray(quaternions, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or q.shape != (len(p), 4):
        raise ValueError(f"need positions (T, 3) and quaternions (T, 4), got {p.shape}, {q.shape}")
    n = len(p)
    dts = _periods(t_or_dt, n)
    jq = _rows(joint_positions, n, 7, "joint_positions")
    f = _rows(wrenches, n, 6, "wrenches")
    masks = np.zeros(n, dtype=np.int64)
    if n:
        _check_stream(dts, p, q, jq, joint_positions is not None, f, wrenches is not None,
                      spec.packed(), masks)
    return masks


def check_trajectory(
    t_or_dt: float | ArrayLike,
    positions: ArrayLike,
    quaternions: ArrayLike,
    joint_positions: ArrayLike | None = None,
    *,
    wrenches: ArrayLike | None = None,
    spec: LimitSpec | None = None,
    all_errors: bool = False,
) -> list[tuple[int, str]]:
    """Predict the FCI errors of streaming a whole commanded trajectory at its sampling period.

    ``t_or_dt`` is the period (s) or the time stamps (T,); positions (T, 3), quaternions (T, 4),
    optional IK joint targets (T, 7) and measured wrenches (T, 6). Sample 0 is the start pose,
    at rest: the result equals ``reset(x_0)`` followed by ``check(x_k)`` for every ``k``, except
    that nothing is latched. Returns ``(index, error_name)`` pairs in index order: the first
    violation (priority order of the module docstring) of every violating index, or every
    violation of every index with ``all_errors=True``.

    It runs the stateful checker's compiled kernel over the samples (one implementation of the
    checks), at each sample's own period when time stamps are given.
    """
    spec = spec if spec is not None else LimitSpec()
    masks = _violation_masks(t_or_dt, positions, quaternions, joint_positions, wrenches, spec)
    out: list[tuple[int, str]] = []
    for k in np.flatnonzero(masks):
        names = _names_of(int(masks[k]))
        if all_errors:
            out.extend((int(k), name) for name in names)
        else:
            out.append((int(k), names[0]))
    return out


def first_violation(
    t_or_dt: float | ArrayLike,
    positions: ArrayLike,
    quaternions: ArrayLike,
    joint_positions: ArrayLike | None = None,
    *,
    wrenches: ArrayLike | None = None,
    spec: LimitSpec | None = None,
) -> tuple[int, str] | None:
    """The error the robot would stop with, ``(index, error_name)``, or None if none: the first
    entry of :func:`check_trajectory`."""
    found = check_trajectory(t_or_dt, positions, quaternions, joint_positions, wrenches=wrenches,
                             spec=spec)
    return found[0] if found else None


