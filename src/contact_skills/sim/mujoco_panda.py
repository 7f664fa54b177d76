"""A simulated Franka Panda with a flange F/T sensor behind the Cartesian pose interface.

What the real robot does with a ``CartesianPose`` command, and what this class does instead
-------------------------------------------------------------------------------------------
- The FCI turns the commanded end-effector pose into joint targets and tracks them with its own
  joint-level controller. Here: damped-least-squares inverse kinematics, ``ik_iters`` Newton
  steps per 1 ms cycle warm-started from the previous solution, with a null-space pull toward the
  posture of the last reset (the redundancy; the real robot keeps its elbow), then a stiff joint
  impedance ``tau = Kp (q_d - q) + Kd (dq_d - dq) + c(q, dq) + g(q)`` (gravity and Coriolis from
  MuJoCo's ``qfrc_bias``), clipped to the robot's torque limits. ``Kp`` defaults to libfranka's
  example joint impedance ``(3000, 3000, 3000, 2500, 2500, 2000, 2000)`` Nm/rad
  (``setDefaultBehavior`` in libfranka's ``examples_common.cpp``); ``Kd`` is critically damped on
  the diagonal of the joint-space inertia at the rest posture. The PD is applied through MuJoCo
  actuators whose velocity gain equals ``Kd`` so that ``implicitfast`` integrates the damping
  implicitly (stable at 1 ms with any ``Kd``); ``ctrl`` is set so that the actuator force is exactly
  the clipped ``tau``.
- Joints are rigid by default, each rotor's reflected inertia lumped into its link
  (``armature``). ``joint_stiffness`` makes them elastic (a rotor per joint, coupled to its link
  by a spring-damper; the class docstring says how the joint impedance then acts). The rigid
  default is a declared choice (knob ``joint_elasticity``): the elastic model with the only
  Franka-published figures (``franka_description``'s K = 7000, D = 1) meets a first contact
  with less of the arm's mass, but it also adds a lightly damped drive resonance (about 20 Hz)
  that the real robot's torque-controlled joints damp with gains Franka does not publish.
- The joint targets ``q_d`` and their finite differences (velocity, acceleration, jerk) are what
  libfranka's motion-generator checks see. ``limit_checker`` (e.g.
  :class:`contact_skills.robot.limits.FCILimitChecker`) checks every cycle's command and IK
  target *before* it is executed; an error stops the robot (it holds the measured joint
  position, zero velocity target) and shows in ``state.error`` until
  :meth:`SimulatedPanda.reset` or :meth:`SimulatedPanda.recover`.
- The F/T sensor is a MuJoCo force/torque sensor at ``ft_site`` (the sensor's tool-side face):
  the interaction force between the tool subtree and the sensor body. The reading is turned into
  the wrench the *environment* exerts on the tool by removing the tool's weight at the current
  orientation (load compensation with the tool's modelled mass and centre of mass, as the F/T
  software of a real cell does with an identified load), and an offset captured at rest in free
  space (:meth:`SimulatedPanda.zero_ft`, run by :meth:`reset`) is subtracted. What is left is the
  contact forces plus the tool's inertial forces when it accelerates (as on a real sensor).
  It is expressed in the TCP frame with moments about the TCP. That true wrench, held over the
  cycle, goes through the sensor's own signal path (``ft_sensor``, an
  :class:`contact_skills.sim.ft_sensor.Axia80`: internal sampling, noise from a seeded
  ``numpy`` Generator, the optional on-board low-pass, latency in cycles); the gauge-side
  reading is clipped to the sensor's range before the load compensation. ``RobotState.wrench``
  is what the sensor delivers, the only wrench the layers above see. Without the sensor's
  latency, the wrench in ``read_state()`` after cycle ``k`` is the force MuJoCo computed in the
  last physics step of cycle ``k``, from the state at that step's start.

Timing: ``command()`` = libfranka's command path (one numba call), IK + torque (one numba call),
the limit check (Python, optional), ``mj_step2`` (finishes the step begun at the end of the
previous cycle), ``mj_step`` for the other sub-steps, ``mj_step1`` (positions and velocities of
the new state), measurement (one numba call). MuJoCo's sensors run in the last sub-step only, the
one whose F/T reading is measured (``_substeps``). No Python objects are allocated per cycle;
:meth:`read_state` returns the same :class:`RobotState` updated in place.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import mujoco
import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_skills.core.kernels import mat_to_quat as _mat_to_quat
from contact_skills.robot._layout import Layout
from contact_skills.robot.command_path import CommandPath
from contact_skills.robot.interface import DT, Robot, RobotState
from contact_skills.robot.lowpass_filter import K_DEFAULT_CUTOFF_FREQUENCY
from contact_skills.robot.models import FrankaLimits, robot_model
from contact_skills.sim import panda
from contact_skills.sim.ft_sensor import Axia80, deliver, saturate, shift_zero

__all__ = ["DEFAULT_KP", "LimitChecker", "SimulatedPanda"]

DEFAULT_KP = np.array([3000.0, 3000.0, 3000.0, 2500.0, 2500.0, 2000.0, 2000.0])
"""Joint stiffness (Nm/rad): libfranka's example ``setJointImpedance`` values."""

_NO_SENSORS = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)

_ONE_DOF_JOINTS = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))

LimitChecker = Callable[[np.ndarray, np.ndarray, np.ndarray], "str | None"]

jit = numba.njit(cache=True, fastmath=False, nogil=True)

# ---- one float64 buffer per robot: state (views become the RobotState arrays), work, scratch ----
_buf = Layout()
_S_P = _buf.slot(3)  # measured TCP position
_S_Q = _buf.slot(4)  # measured TCP quaternion
_S_W = _buf.slot(6)  # F/T wrench
_S_JP = _buf.slot(7)  # joint positions
_S_JV = _buf.slot(7)  # joint velocities
_S_QD = _buf.slot(7)  # joint targets
_S_PC = _buf.slot(3)  # commanded TCP position
_S_QC = _buf.slot(4)  # commanded TCP quaternion
_S_TW = _buf.slot(6)  # measured TCP twist
_S_N = _buf.size
_W_QIK = _buf.slot(7)  # IK solution = joint target q_d
_W_DQD = _buf.slot(7)  # target velocity
_W_DDQD = _buf.slot(7)  # target acceleration
_W_DDDQD = _buf.slot(7)  # target jerk
_W_QPREV = _buf.slot(7)  # previous target
_W_TAU = _buf.slot(7)  # commanded torque
_W_FTOFF = _buf.slot(6)  # F/T zero offset in the TCP frame
_W_RAW = _buf.slot(6)  # compensated wrench in the TCP frame, before the sensor signal path
_W_X = _buf.slot(6)  # _W_RAW minus the zero offset: the sensor's input
_W_HOLD = _buf.slot(7)  # hold target
_X_JAC = _buf.slot(42)  # scratch: Jacobian 6x7
_X_Z = _buf.slot(21)  # joint axes 7x3
_X_O = _buf.slot(21)  # joint origins 7x3
_X_P = _buf.slot(3)  # FK position
_X_R = _buf.slot(9)  # FK rotation 3x3
_X_B = _buf.slot(48)  # right-hand sides 6x8
_X_L = _buf.slot(36)  # Cholesky factor 6x6
_X_V = _buf.slot(7)  # null-space vector
_X_Q = _buf.slot(4)  # quaternion scratch
_X_E = _buf.slot(12)  # misc
_B_N = _buf.size
# ---- constants of one robot ----------------------------------------------------------------------
_const = Layout()
_C_CP = _const.slot(21)  # chain positions 7x3
_C_CR = _const.slot(63)  # chain rotations 7x3x3
_C_TP = _const.slot(3)  # TCP position in link 7
_C_TR = _const.slot(9)  # TCP rotation in link 7 (3x3)
_C_KP = _const.slot(7)  # joint stiffness
_C_KD = _const.slot(7)  # joint damping
_C_TAU = _const.slot(7)  # torque limits
_C_QREST = _const.slot(7)  # null-space posture
_C_QMIN = _const.slot(7)  # joint position limits
_C_QMAX = _const.slot(7)
_C_RST = _const.slot(9)  # rotation of the TCP frame in the sensor frame (3x3)
_C_DTS = _const.slot(3)  # sensor origin minus TCP, sensor frame
_C_CS = _const.slot(3)  # tool centre of mass relative to the sensor origin, sensor frame
_C_MT = _const.slot(1)  # tool mass
_C_G = _const.slot(3)  # gravity in the base frame
_C_DT = _const.slot(1)  # control period
_C_LAM2 = _const.slot(1)  # IK damping squared
_C_KNULL = _const.slot(1)  # null-space gain
_C_NIT = _const.slot(1)  # IK iterations per cycle
_C_GD = _const.slot(7)  # joint damping in hand-guiding mode
_C_KINV = _const.slot(7)  # 1 / joint spring stiffness (0: rigid joints)
_C_N = _const.size


# ================================ compiled kernels ================================================
# Scalar loops over preallocated buffers: no BLAS calls and no heap allocation per cycle (at these
# sizes a BLAS call or a small-array allocation costs more than the arithmetic).
@jit
def _fk(q, c, b):
    """TCP pose in the base frame (``b[_X_P]``, row-major ``b[_X_R]``) and its 6x7 geometric
    Jacobian (``b[_X_JAC]``, rows v then w) at joint angles ``q``.

    Link ``i`` sits at ``(chain_pos[i], chain_rot[i])`` in link ``i-1`` and turns about its z.
    """
    # running transform (p, r), r row-major in locals
    px = py = pz = 0.0
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    for i in range(7):
        cp = _C_CP + 3 * i
        x, y, z = c[cp], c[cp + 1], c[cp + 2]
        px += a00 * x + a01 * y + a02 * z
        py += a10 * x + a11 * y + a12 * z
        pz += a20 * x + a21 * y + a22 * z
        k = _C_CR + 9 * i
        b00 = a00 * c[k] + a01 * c[k + 3] + a02 * c[k + 6]
        b01 = a00 * c[k + 1] + a01 * c[k + 4] + a02 * c[k + 7]
        b02 = a00 * c[k + 2] + a01 * c[k + 5] + a02 * c[k + 8]
        b10 = a10 * c[k] + a11 * c[k + 3] + a12 * c[k + 6]
        b11 = a10 * c[k + 1] + a11 * c[k + 4] + a12 * c[k + 7]
        b12 = a10 * c[k + 2] + a11 * c[k + 5] + a12 * c[k + 8]
        b20 = a20 * c[k] + a21 * c[k + 3] + a22 * c[k + 6]
        b21 = a20 * c[k + 1] + a21 * c[k + 4] + a22 * c[k + 7]
        b22 = a20 * c[k + 2] + a21 * c[k + 5] + a22 * c[k + 8]
        co, si = math.cos(q[i]), math.sin(q[i])
        # r = r @ RotZ(q): columns 0, 1 rotate, column 2 stays
        a00, a01, a02 = co * b00 + si * b01, -si * b00 + co * b01, b02
        a10, a11, a12 = co * b10 + si * b11, -si * b10 + co * b11, b12
        a20, a21, a22 = co * b20 + si * b21, -si * b20 + co * b21, b22
        zi = _X_Z + 3 * i
        b[zi], b[zi + 1], b[zi + 2] = a02, a12, a22
        oi = _X_O + 3 * i
        b[oi], b[oi + 1], b[oi + 2] = px, py, pz
    x, y, z = c[_C_TP], c[_C_TP + 1], c[_C_TP + 2]
    tx = px + a00 * x + a01 * y + a02 * z
    ty = py + a10 * x + a11 * y + a12 * z
    tz = pz + a20 * x + a21 * y + a22 * z
    b[_X_P], b[_X_P + 1], b[_X_P + 2] = tx, ty, tz
    k = _C_TR
    for row in range(3):
        if row == 0:
            e0, e1, e2 = a00, a01, a02
        elif row == 1:
            e0, e1, e2 = a10, a11, a12
        else:
            e0, e1, e2 = a20, a21, a22
        for col in range(3):
            b[_X_R + 3 * row + col] = e0 * c[k + col] + e1 * c[k + 3 + col] + e2 * c[k + 6 + col]
    for i in range(7):
        zi = _X_Z + 3 * i
        oi = _X_O + 3 * i
        zx, zy, zz = b[zi], b[zi + 1], b[zi + 2]
        dx, dy, dz = tx - b[oi], ty - b[oi + 1], tz - b[oi + 2]
        b[_X_JAC + i] = zy * dz - zz * dy
        b[_X_JAC + 7 + i] = zz * dx - zx * dz
        b[_X_JAC + 14 + i] = zx * dy - zy * dx
        b[_X_JAC + 21 + i] = zx
        b[_X_JAC + 28 + i] = zy
        b[_X_JAC + 35 + i] = zz


@jit
def _dls_solve(b, lam2):
    """Overwrite the right-hand sides ``b[_X_B]`` (6x8: ``e`` and ``J``) with ``A^-1`` times them,
    ``A = J J^T + lam2 I`` from ``b[_X_JAC]``, by its Cholesky factor ``b[_X_L]``."""
    B = _X_B
    for i in range(6):
        for j in range(i + 1):
            acc = 0.0
            for k in range(7):
                acc += b[_X_JAC + 7 * i + k] * b[_X_JAC + 7 * j + k]
            if i == j:
                acc += lam2
            for k in range(j):
                acc -= b[_X_L + 6 * i + k] * b[_X_L + 6 * j + k]
            if i == j:
                b[_X_L + 6 * i + i] = math.sqrt(acc)
            else:
                b[_X_L + 6 * i + j] = acc / b[_X_L + 6 * j + j]
    for col in range(8):
        for i in range(6):
            acc = b[B + 8 * i + col]
            for k in range(i):
                acc -= b[_X_L + 6 * i + k] * b[B + 8 * k + col]
            b[B + 8 * i + col] = acc / b[_X_L + 6 * i + i]
        for i in range(5, -1, -1):
            acc = b[B + 8 * i + col]
            for k in range(i + 1, 6):
                acc -= b[_X_L + 6 * k + i] * b[B + 8 * k + col]
            b[B + 8 * i + col] = acc / b[_X_L + 6 * i + i]


@jit
def _ik_step(b, c, qd):
    """One damped-least-squares Newton step of the TCP pose toward the command, in place on ``qd``
    (a view of ``b[_W_QIK:]``).

    ``dq = J^T A^-1 e + (I - J^T A^-1 J) k_null (q_rest - q)``, ``A = J J^T + lam2 I``; ``e`` is
    the position error and the rotation vector of ``q_c conj(q)``. Clamped to the joint range.
    Returns ``|e|``.
    """
    _fk(qd, c, b)
    _mat_to_quat(b, _X_R, _X_Q)
    # dq = q_c * conj(q)
    cw, cx, cy, cz = b[_S_QC], b[_S_QC + 1], b[_S_QC + 2], b[_S_QC + 3]
    w, x, y, z = b[_X_Q], -b[_X_Q + 1], -b[_X_Q + 2], -b[_X_Q + 3]
    dw = cw * w - cx * x - cy * y - cz * z
    dx = cw * x + w * cx + cy * z - cz * y
    dy = cw * y + w * cy + cz * x - cx * z
    dz = cw * z + w * cz + cx * y - cy * x
    if dw < 0.0:
        dw, dx, dy, dz = -dw, -dx, -dy, -dz
    n = math.sqrt(dx * dx + dy * dy + dz * dz)
    s = 2.0 * math.atan2(n, dw) / n if n > 1e-12 else 2.0
    # right-hand sides: column 0 = e, columns 1..7 = J
    B = _X_B
    b[B + 0] = b[_S_PC] - b[_X_P]
    b[B + 8] = b[_S_PC + 1] - b[_X_P + 1]
    b[B + 16] = b[_S_PC + 2] - b[_X_P + 2]
    b[B + 24] = s * dx
    b[B + 32] = s * dy
    b[B + 40] = s * dz
    err = 0.0
    for i in range(6):
        err += b[B + 8 * i] ** 2
        for j in range(7):
            b[B + 8 * i + 1 + j] = b[_X_JAC + 7 * i + j]
    _dls_solve(b, c[_C_LAM2])
    # null-space vector v and (A^-1 J) v
    knull = c[_C_KNULL]
    for i in range(7):
        b[_X_V + i] = knull * (c[_C_QREST + i] - qd[i])
    for i in range(6):
        acc = 0.0
        for j in range(7):
            acc += b[B + 8 * i + 1 + j] * b[_X_V + j]
        b[_X_E + i] = acc
    for j in range(7):
        acc = b[_X_V + j]
        for i in range(6):
            acc += b[_X_JAC + 7 * i + j] * (b[B + 8 * i] - b[_X_E + i])
        qi = qd[j] + acc
        if qi < c[_C_QMIN + j]:
            qi = c[_C_QMIN + j]
        elif qi > c[_C_QMAX + j]:
            qi = c[_C_QMAX + j]
        qd[j] = qi
    return math.sqrt(err)


@jit
def _pre(b, c, qpos, qvel, mpos, mvel, bias, ctrl, mode):
    """IK and joint impedance for one cycle; writes ``ctrl``. mode 0: track the command in
    ``b[_S_PC:_S_TW]``, 1: hold ``b[_W_HOLD]``, 2: keep the targets (torque only), 3: hand
    guiding (gravity and Coriolis compensation and a light joint damping only; the targets follow
    the measured joints so that tracking resumes without a jump).

    The impedance acts on the actuated coordinates ``mpos``/``mvel``: the link joints themselves
    (rigid joints, ``c[_C_KINV] = 0``), or the rotors of elastic joints, whose target is offset by
    the spring deflection that carries the gravity and Coriolis load, ``theta_d = q_d + K^-1 g``
    (the class docstring)."""
    dt = c[_C_DT]
    qd = b[_W_QIK : _W_QIK + 7]
    if mode == 0:
        for _ in range(int(c[_C_NIT])):
            _ik_step(b, c, qd)
        for i in range(7):
            v = (qd[i] - b[_W_QPREV + i]) / dt
            a = (v - b[_W_DQD + i]) / dt
            b[_W_DDDQD + i] = (a - b[_W_DDQD + i]) / dt
            b[_W_DDQD + i] = a
            b[_W_DQD + i] = v
            b[_W_QPREV + i] = qd[i]
    elif mode == 1:
        for i in range(7):
            qd[i] = b[_W_HOLD + i]
            b[_W_DQD + i] = 0.0
            b[_W_DDQD + i] = 0.0
            b[_W_DDDQD + i] = 0.0
            b[_W_QPREV + i] = qd[i]
    elif mode == 3:
        for i in range(7):
            qd[i] = qpos[i]
            b[_W_DQD + i] = qvel[i]
            b[_W_DDQD + i] = 0.0
            b[_W_DDDQD + i] = 0.0
            b[_W_QPREV + i] = qpos[i]
            b[_W_HOLD + i] = qpos[i]
    for i in range(7):
        kp = c[_C_KP + i]
        kd = c[_C_KD + i]
        tmax = c[_C_TAU + i]
        if mode == 3:
            tau = bias[i] - c[_C_GD + i] * mvel[i]
        else:
            target = qd[i] + bias[i] * c[_C_KINV + i]
            tau = kp * (target - mpos[i]) + kd * (b[_W_DQD + i] - mvel[i]) + bias[i]
        if tau > tmax:
            tau = tmax
        elif tau < -tmax:
            tau = -tmax
        b[_W_TAU + i] = tau
        # actuator force = kp (ctrl - theta) - kd dtheta  ==  tau
        ctrl[i] = mpos[i] + (tau + kd * mvel[i]) / kp


@jit
def _post(b, c, qpos, qvel, sens, fsp, fsz, noise, idx):
    """Measured joints, TCP pose and twist, and the F/T wrench into the state part of ``b``.

    The wrench: the gauge-side reading ``sens`` clipped to the sensor's range, turned into the
    environment's wrench on the tool (TCP frame, moments about the TCP, zero offset removed),
    then through the sensor's signal path (:func:`contact_skills.sim.ft_sensor.deliver` on the
    sensor's parameters ``fsp`` and state ``fsz``). Returns the next unused noise row."""
    for i in range(7):
        b[_S_JP + i] = qpos[i]
        b[_S_JV + i] = qvel[i]
        b[_S_QD + i] = b[_W_QIK + i]
    _fk(qpos, c, b)
    _mat_to_quat(b, _X_R, _X_Q)
    # keep the measured quaternion on the commanded one's hemisphere
    dot = 0.0
    for i in range(4):
        dot += b[_X_Q + i] * b[_S_QC + i]
    sg = -1.0 if dot < 0.0 else 1.0
    for i in range(3):
        b[_S_P + i] = b[_X_P + i]
    for i in range(4):
        b[_S_Q + i] = sg * b[_X_Q + i]
    for i in range(6):
        acc = 0.0
        for j in range(7):
            acc += b[_X_JAC + 7 * i + j] * qvel[j]
        b[_S_TW + i] = acc
    # gravity in the TCP frame, g_t = R^T g_base, then in the sensor frame g_s = R_st g_t
    g0, g1, g2 = c[_C_G], c[_C_G + 1], c[_C_G + 2]
    gt0 = b[_X_R] * g0 + b[_X_R + 3] * g1 + b[_X_R + 6] * g2
    gt1 = b[_X_R + 1] * g0 + b[_X_R + 4] * g1 + b[_X_R + 7] * g2
    gt2 = b[_X_R + 2] * g0 + b[_X_R + 5] * g1 + b[_X_R + 8] * g2
    R = _C_RST
    m = c[_C_MT]
    fg0 = m * (c[R] * gt0 + c[R + 1] * gt1 + c[R + 2] * gt2)
    fg1 = m * (c[R + 3] * gt0 + c[R + 4] * gt1 + c[R + 5] * gt2)
    fg2 = m * (c[R + 6] * gt0 + c[R + 7] * gt1 + c[R + 8] * gt2)
    # environment on tool, sensor frame, about the sensor origin:
    # F_env = -F_sensor - m g,  M_env = -M_sensor - c_s x m g
    cs0, cs1, cs2 = c[_C_CS], c[_C_CS + 1], c[_C_CS + 2]
    s0, s1, s2 = saturate(sens[0], fsp, 0), saturate(sens[1], fsp, 1), saturate(sens[2], fsp, 2)
    f0, f1, f2 = -s0 - fg0, -s1 - fg1, -s2 - fg2
    m0 = -saturate(sens[3], fsp, 3) - (cs1 * fg2 - cs2 * fg1)
    m1 = -saturate(sens[4], fsp, 4) - (cs2 * fg0 - cs0 * fg2)
    m2 = -saturate(sens[5], fsp, 5) - (cs0 * fg1 - cs1 * fg0)
    # about the TCP: M_tcp = M_s + (p_s - p_tcp) x F
    d0, d1, d2 = c[_C_DTS], c[_C_DTS + 1], c[_C_DTS + 2]
    m0 += d1 * f2 - d2 * f1
    m1 += d2 * f0 - d0 * f2
    m2 += d0 * f1 - d1 * f0
    # into the TCP frame: v_t = R_st^T v_s
    for i in range(3):
        ft = c[R + i] * f0 + c[R + 3 + i] * f1 + c[R + 6 + i] * f2
        mt = c[R + i] * m0 + c[R + 3 + i] * m1 + c[R + 6 + i] * m2
        b[_W_RAW + i] = ft
        b[_W_RAW + 3 + i] = mt
        b[_W_X + i] = ft - b[_W_FTOFF + i]
        b[_W_X + 3 + i] = mt - b[_W_FTOFF + 3 + i]
    return deliver(b[_W_X : _W_X + 6], fsp, fsz, noise, idx, b[_S_W : _S_W + 6])


class SimulatedPanda(Robot):
    """A Panda in MuJoCo behind the Cartesian pose interface (see the module docstring).

    Parameters
    ----------
    model_or_spec
        A compiled ``MjModel`` or an ``MjSpec`` from :func:`contact_skills.sim.panda.build_scene`
        (any scene with its bodies, joints ``joint1..7``, sites ``tcp``/``ft_site``, sensors
        ``ft_force``/``ft_torque`` and actuators ``act1..7``). The model is modified in place
        (actuator gains).
    seed
        Seeds the F/T noise generator (``numpy.random.default_rng(seed)``).
    ft_sensor
        The F/T sensor's signal path; ``None``: :class:`~contact_skills.sim.ft_sensor.Axia80`
        at its documented defaults (see that module for each setting's source).
    kp, kd
        Joint stiffness (Nm/rad) and damping (Nms/rad); ``kd=None``: critically damped on the
        joint-space inertia's diagonal at ``q_rest``.
    q_rest
        Default posture for :meth:`reset`. The IK's null-space pull goes to the posture of the
        last reset.
    ik_iters, ik_damping, null_gain
        DLS Newton steps per cycle, damping ``lambda`` (``lambda^2`` is added to ``J J^T``), and
        the null-space pull per cycle (fraction of ``q_rest - q`` per step).
    limit_checker
        ``None``, an ``FCILimitChecker``-like object or a callable; see :attr:`limit_checker`.
    guide_damping
        Joint damping (Nms/rad) of the hand-guiding mode (:meth:`hand_guide_step`).
    n_substeps
        MuJoCo steps per 1 ms cycle (the model's timestep must be ``1e-3 / n_substeps``); the
        torque is held over the sub-steps, as a 1 kHz controller's would be.
    limit_rate, cutoff_frequency
        The command path, declared knobs with libfranka's names: ``Robot::control``'s
        ``limit_rate`` and ``cutoff_frequency`` arguments, with their libfranka 0.9.2 defaults
        ``true`` and ``kDefaultCutoffFrequency = 100`` Hz (``include/franka/robot.h`` lines
        374-378, ``include/franka/lowpass_filter.h`` line 21). They are what a libfranka 0.9 user
        of ``Robot::control(cartesian_pose_callback)`` gets, and what franka_ros 0.8-0.9 ships
        (``rate_limiting: true``, ``cutoff_frequency: 100``). Each command goes through the
        low-pass (off from 1000 Hz, ``kMaxCutoffFrequency``), then the rate limiter
        (:class:`~contact_skills.robot.command_path.CommandPath`); the result is what the IK,
        the limit checker and ``RobotState.p_c``/``q_c`` (libfranka's ``O_T_EE_c``) see.
        ``limit_rate=False, cutoff_frequency=1000`` sends commands as they are (pylibfranka's
        active control). Changed attributes take effect at :meth:`reset`.
    joint_stiffness, joint_damping
        ``None`` (default): rigid joints, each rotor's inertia lumped into its link joint as
        MuJoCo's ``armature``. Otherwise (Nm/rad and Nm s/rad, 7 values each; damping ``None``:
        :data:`~contact_skills.sim.panda.PANDA_JOINT_DAMPING`) the joints are made elastic by
        :func:`~contact_skills.sim.panda.add_joint_elasticity` before compiling (so
        ``model_or_spec`` must be an ``MjSpec``); a compiled model that already has rotors is
        elastic with its own springs. With elastic joints the joint impedance acts on the rotors
        (motor-side PD with the gravity-compensating offset ``theta_d = q_d + K^-1 g(q)``, De
        Luca, Siciliano, Zollo, "PD control with on-line gravity compensation for robots with
        elastic joints", Automatica 41, 2005), with its stiffness raised to
        ``kp K / (K - kp)`` so that the static stiffness of motor PD and spring in series is
        ``kp`` at the link, as with rigid joints (the joint-level form of the stiffness scaling
        in Ott, Albu-Schaeffer, Kugi, Hirzinger, "On the passivity-based impedance control of
        flexible joint robots", IEEE T-RO 24(2), 2008); the damping ``kd`` stays the rigid
        model's. As ``K`` grows the model tends to the rigid one. The measured joints
        (``RobotState.joint_pos``, libfranka's link-side ``q``) are the links'.
    robot
        Which Franka robot this is: a name of :data:`~contact_skills.robot.models.ROBOT_MODELS`
        (default ``"panda"``, the paper's) or a
        :class:`~contact_skills.robot.models.FrankaLimits`. Its joint limits clamp the IK and its
        torque limits clip the commanded torque; the scene must have been built for the same
        robot (``build_scene(robot=...)``), which is checked on the joint ranges, so that the
        simulated arm cannot quietly move beyond the limits it reports. The command path stays
        libfranka 0.9.2's (the Panda's library); libfranka >= 0.10, the FR3's, switches the rate
        limiter off by default, i.e. ``limit_rate=False``.
    """

    dt = DT

    def __init__(
        self,
        model_or_spec: mujoco.MjModel | mujoco.MjSpec,
        *,
        seed: int | None = 0,
        ft_sensor: Axia80 | None = None,
        kp: Sequence[float] | None = None,
        kd: Sequence[float] | None = None,
        q_rest: Sequence[float] | None = None,
        ik_iters: int = 2,
        ik_damping: float = 1e-3,
        null_gain: float = 2e-3,
        limit_checker: LimitChecker | None = None,
        n_substeps: int = 1,
        guide_damping: Sequence[float] = (2.0, 2.0, 2.0, 2.0, 0.5, 0.5, 0.5),
        limit_rate: bool = True,
        cutoff_frequency: float = K_DEFAULT_CUTOFF_FREQUENCY,
        robot: str | FrankaLimits = "panda",
        joint_stiffness: Sequence[float] | None = None,
        joint_damping: Sequence[float] | None = None,
    ) -> None:
        self.robot = robot_model(robot)
        """The robot's published limits (:class:`~contact_skills.robot.models.FrankaLimits`)."""
        if joint_stiffness is not None:
            if not isinstance(model_or_spec, mujoco.MjSpec):
                raise ValueError("joint_stiffness needs an MjSpec (the rotors are added to the "
                                 "scene before it is compiled)")
            panda.add_joint_elasticity(model_or_spec, joint_stiffness, joint_damping)
        elif joint_damping is not None:
            raise ValueError("joint_damping without joint_stiffness")
        m = model_or_spec.compile() if isinstance(model_or_spec, mujoco.MjSpec) else model_or_spec
        self.model = m
        self.data = mujoco.MjData(m)
        self.n_substeps = int(n_substeps)
        if self.n_substeps < 1 or abs(m.opt.timestep * self.n_substeps - DT) > 1e-12:
            raise ValueError(f"timestep {m.opt.timestep} x n_substeps {n_substeps} must be {DT} s")
        self._checker = None
        self._check = None
        self.rng = np.random.default_rng(seed)
        self.ft_sensor = Axia80() if ft_sensor is None else ft_sensor
        """The F/T sensor's settings; a new one takes effect at the next :meth:`reset`."""
        self.q_rest = np.array(panda.PANDA_Q_REST if q_rest is None else q_rest, float)
        self.kp = np.array(DEFAULT_KP if kp is None else kp, float)
        self._kd_given = None if kd is None else np.array(kd, float)
        self.ik_iters = int(ik_iters)
        self.ik_damping = float(ik_damping)
        self.null_gain = float(null_gain)
        self.guide_damping = np.array(guide_damping, float)
        self.limit_rate = bool(limit_rate)
        self.cutoff_frequency = float(cutoff_frequency)

        self._bind_arm()

        self._b = np.zeros(_B_N)
        b = self._b
        self._state = RobotState(
            p=b[_S_P:_S_Q], q=b[_S_Q:_S_W], wrench=b[_S_W:_S_JP], joint_pos=b[_S_JP:_S_JV],
            joint_vel=b[_S_JV:_S_QD], q_d=b[_S_QD:_S_PC], p_c=b[_S_PC:_S_QC], q_c=b[_S_QC:_S_TW],
            twist=b[_S_TW:_S_N],
        )
        self._p_c, self._q_c = b[_S_PC:_S_QC], b[_S_QC:_S_TW]
        self.q_d = b[_W_QIK : _W_QIK + 7]
        """Joint targets of the current cycle (the IK solution), updated in place."""
        self.dq_d = b[_W_DQD : _W_DQD + 7]
        """Finite-difference velocity of ``q_d`` (rad/s); ``ddq_d``, ``dddq_d`` likewise."""
        self.ddq_d = b[_W_DDQD : _W_DDQD + 7]
        self.dddq_d = b[_W_DDDQD : _W_DDDQD + 7]
        self.tau = b[_W_TAU : _W_TAU + 7]
        """Joint torques commanded in the last cycle (after clipping to the torque limits)."""
        self._c = np.zeros(_C_N)
        self._noise = np.empty((4096, 6))
        self._noise_i = 0
        self._k = 0
        self._error: str | None = None
        self._wrench = b[_S_W:_S_JP]
        self._setup_geometry()
        self._checker = limit_checker
        self.limit_checker = limit_checker  # (reset() below resets it)
        self.reset()

    def _bind_arm(self) -> None:
        """Find the arm's joints, actuators and F/T sensor in the scene and keep views of their
        slices of ``mjData`` (its memory does not move): no attribute look-ups per cycle."""
        m = self.model
        jids = [m.joint(n).id for n in panda.JOINT_NAMES]
        qadr, vadr = m.jnt_qposadr[jids], m.jnt_dofadr[jids]
        if not (np.all(np.diff(qadr) == 1) and np.all(np.diff(vadr) == 1)):
            raise ValueError("the arm's joints must be contiguous in qpos/qvel")
        aids = [m.actuator(f"act{i}").id for i in range(1, 8)]
        if not np.all(np.diff(aids) == 1):
            raise ValueError("actuators act1..act7 must be contiguous")
        self._qa, self._va, self._aa = int(qadr[0]), int(vadr[0]), int(aids[0])
        ranges = m.jnt_range[jids]
        if not (np.array_equal(ranges[:, 0], self.robot.q_min)
                and np.array_equal(ranges[:, 1], self.robot.q_max)):
            raise ValueError(
                f"the scene's joint ranges are not the {self.robot.name}'s position limits: "
                "build the scene for the same robot (build_scene(robot=...))"
            )
        d = self.data
        self._qpos = d.qpos[self._qa : self._qa + 7]
        self._qvel = d.qvel[self._va : self._va + 7]
        self._bias = d.qfrc_bias[self._va : self._va + 7]
        self._ctrl = d.ctrl[self._aa : self._aa + 7]
        fa, ta = m.sensor("ft_force").adr[0], m.sensor("ft_torque").adr[0]
        if ta != fa + 3:
            raise ValueError("sensor ft_torque must follow ft_force")
        self._sens = d.sensordata[fa : fa + 6]
        self.elastic = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, panda.ROTOR_NAMES[0]) >= 0
        """Whether the joints are elastic (rotors coupled to the links by springs)."""
        if self.elastic:
            rids = [m.joint(n).id for n in panda.ROTOR_NAMES]
            rq, rv = m.jnt_qposadr[rids], m.jnt_dofadr[rids]
            if not (np.all(np.diff(rq) == 1) and np.all(np.diff(rv) == 1)):
                raise ValueError("the rotor joints must be contiguous in qpos/qvel")
            self._ra, self._rva = int(rq[0]), int(rv[0])
            self._mpos = d.qpos[self._ra : self._ra + 7]
            self._mvel = d.qvel[self._rva : self._rva + 7]
            tids = [m.tendon(f"spring{i}").id for i in range(1, 8)]
            self.joint_stiffness = np.array(m.tendon_stiffness[tids], float).reshape(7)
            """Spring stiffness K per joint (Nm/rad); ``None`` with rigid joints."""
        else:
            self._mpos, self._mvel = self._qpos, self._qvel
            self.joint_stiffness = None
        self._link7 = m.body("link7").id  # hand guiding pushes here
        self._xfrc7 = d.xfrc_applied[self._link7]
        self._xipos7 = d.xipos[self._link7]

    # ------------------------------------------------------------------ limit checker hook
    @property
    def limit_checker(self):
        """The FCI limit check run every cycle before a command is executed, or None.

        Either an object with ``check(p_c, q_c, q_d, wrench) -> None | name`` and
        ``reset(p, q, joint_q)`` (:class:`contact_skills.robot.limits.FCILimitChecker`), or a
        callable ``f(p_c, q_c, q_d) -> None | name`` (with an optional ``reset(p, q, joint_q)``).
        ``reset`` is called with the measured pose and joints on :meth:`reset`, :meth:`recover`
        and when the checker is set. Arguments are views into the robot's buffers: copy what you
        keep. ``wrench`` is the measured F/T wrench (for ``cartesian_reflex``).
        """
        return self._checker

    @limit_checker.setter
    def limit_checker(self, checker) -> None:
        self._checker = checker
        if checker is None:
            self._check = None
        elif hasattr(checker, "check") and callable(checker.check):
            self._check = checker.check
        else:
            self._check = lambda p, q, qd, w: checker(p, q, qd)
        if checker is not None and hasattr(self, "_b"):
            self._reset_checker()

    def _reset_checker(self) -> None:
        c = self._checker
        if c is not None and callable(getattr(c, "reset", None)):
            s = self._state
            c.reset(s.p.copy(), s.q.copy(), self.q_d.copy())

    # ------------------------------------------------------------------ set-up
    def _setup_geometry(self) -> None:
        """Kinematic chain, TCP and sensor frames and the tool's load, from the compiled model."""
        m, c = self.model, self._c
        for i in range(7):
            body = m.body(f"link{i + 1}")
            c[_C_CP + 3 * i : _C_CP + 3 * i + 3] = body.pos
            r = np.empty(9)
            mujoco.mju_quat2Mat(r, body.quat)
            c[_C_CR + 9 * i : _C_CR + 9 * i + 9] = r
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        l0, l7 = m.body("link0").id, m.body("link7").id
        base_pos, base_rot = d.xpos[l0].copy(), d.xmat[l0].reshape(3, 3).copy()
        r7, p7 = d.xmat[l7].reshape(3, 3), d.xpos[l7]
        tcp, fts, tool = m.site("tcp").id, m.site("ft_site").id, m.body("tool").id
        tcp_pos = r7.T @ (d.site_xpos[tcp] - p7)
        tcp_rot = r7.T @ d.site_xmat[tcp].reshape(3, 3)
        ft_pos = r7.T @ (d.site_xpos[fts] - p7)
        ft_rot = r7.T @ d.site_xmat[fts].reshape(3, 3)
        com = r7.T @ (d.subtree_com[tool] - p7)
        c[_C_TP : _C_TP + 3] = tcp_pos
        c[_C_TR : _C_TR + 9] = tcp_rot.ravel()
        c[_C_RST : _C_RST + 9] = (ft_rot.T @ tcp_rot).ravel()
        c[_C_DTS : _C_DTS + 3] = ft_rot.T @ (ft_pos - tcp_pos)
        c[_C_CS : _C_CS + 3] = ft_rot.T @ (com - ft_pos)
        c[_C_MT] = m.body_subtreemass[tool]
        c[_C_G : _C_G + 3] = base_rot.T @ m.opt.gravity
        self._base_pos, self._base_rot = base_pos, base_rot
        # the compiled chain must reproduce MuJoCo's TCP (at the current qpos0 configuration)
        q0 = d.qpos[self._qa : self._qa + 7].copy()
        p, _ = self.fk(q0)
        if np.linalg.norm(base_pos + base_rot @ p - d.site_xpos[tcp]) > 1e-9:
            raise RuntimeError("the kinematic chain does not reproduce the model's TCP")

    def _setup_gains(self) -> None:
        m, c = self.model, self._c
        if self._kd_given is None:
            d = mujoco.MjData(m)
            d.qpos[self._qa : self._qa + 7] = self.q_rest
            mujoco.mj_forward(m, d)
            full = np.zeros((m.nv, m.nv))
            mujoco.mj_fullM(m, d, full)
            mii = np.diag(full)[self._va : self._va + 7]
            if self.elastic:  # the rotor's inertia, as the rigid model lumps it into M
                mii = mii + np.diag(full)[self._rva : self._rva + 7]
            self.kd = 2.0 * np.sqrt(self.kp * mii)
        else:
            self.kd = self._kd_given.copy()
        kp_actuated = self.kp
        if self.elastic:
            k = self.joint_stiffness
            if np.any(k <= self.kp):
                raise ValueError(f"joint springs {k.tolist()} Nm/rad must be stiffer than the "
                                 f"joint impedance {self.kp.tolist()} to keep it at the link")
            kp_actuated = self.kp * k / (k - self.kp)
            c[_C_KINV : _C_KINV + 7] = 1.0 / k
        else:
            c[_C_KINV : _C_KINV + 7] = 0.0
        c[_C_KP : _C_KP + 7] = kp_actuated
        c[_C_KD : _C_KD + 7] = self.kd
        c[_C_TAU : _C_TAU + 7] = self.robot.tau_max
        c[_C_QMIN : _C_QMIN + 7] = self.robot.q_min
        c[_C_QMAX : _C_QMAX + 7] = self.robot.q_max
        c[_C_GD : _C_GD + 7] = self.guide_damping
        c[_C_DT], c[_C_LAM2], c[_C_KNULL], c[_C_NIT] = (
            DT, self.ik_damping**2, self.null_gain, self.ik_iters)
        # actuator force = kp (ctrl - q) - kd dq: implicitfast integrates the -kd dq implicitly
        a = slice(self._aa, self._aa + 7)
        m.actuator_gainprm[a, 0] = kp_actuated
        m.actuator_biasprm[a, 0] = 0.0
        m.actuator_biasprm[a, 1] = -kp_actuated
        m.actuator_biasprm[a, 2] = -self.kd

    # ------------------------------------------------------------------ interface
    def reset(self, joint_pos: ArrayLike | None = None, *, settle_cycles: int = 2) -> RobotState:
        """Put the arm at rest at ``joint_pos`` (default ``q_rest``), clear errors, zero the F/T
        sensor (so reset in free space), and return the first state (time 0).

        The rest of the scene goes back to the model's initial state (``mj_resetData``). Gains,
        the F/T sensor (``ft_sensor``, which restarts settled) and ``ik_*`` attributes changed
        since construction take effect here.
        """
        m, d, b = self.model, self.data, self._b
        self._setup_gains()
        self._fsp = self.ft_sensor.params()
        self._fsz = self.ft_sensor.new_state()
        self._noise_rows = self.ft_sensor.noise_rows_per_cycle
        mujoco.mj_resetData(m, d)
        q0 = np.array(self.q_rest if joint_pos is None else joint_pos, float)
        # the IK's null space pulls toward the posture of the reset (the real robot keeps its
        # elbow): a pull toward any other posture would start with a joint-velocity step
        self._c[_C_QREST : _C_QREST + 7] = q0
        self._qpos[:] = q0
        if self.elastic:  # rotors where the springs carry the arm's weight: at rest from the start
            mujoco.mj_step1(m, d)
            self._mpos[:] = q0 + self._bias * self._c[_C_KINV : _C_KINV + 7]
        b[:] = 0.0
        for k in (_W_QIK, _W_QPREV, _W_HOLD):
            b[k : k + 7] = q0
        self._error = None
        self._state.error = None
        self._refill_noise()
        mujoco.mj_step1(m, d)
        self._measure()
        self._p_c[:], self._q_c[:] = self._state.p, self._state.q
        for _ in range(settle_cycles):  # hold still, then zero the sensor on what it reads
            self._cycle(1)
        self.zero_ft()
        # the command path (libfranka's O_T_EE_c is the robot's p_c, q_c) starts at rest here
        self._path = CommandPath(self.limit_rate, self.cutoff_frequency, p_c=self._p_c,
                                 q_c=self._q_c)
        self._path.reset(self._state.p, self._state.q)
        self._k = 0
        self._state.time = 0.0
        self._reset_checker()
        return self._state

    def read_state(self) -> RobotState:
        """The state at the start of the current cycle (the same object every call, updated in
        place by :meth:`command`; ``.copy()`` it to keep it)."""
        return self._state

    def command(self, p: ArrayLike, q: ArrayLike) -> None:
        """Run one 1 ms cycle toward the commanded TCP pose ``(p, q)`` (base frame O).

        ``p`` (3,) and ``q`` (4,) (any hemisphere), through the command path (``limit_rate``,
        ``cutoff_frequency``). Ignored, the robot holding, once an error is set. Raises
        ``ValueError`` where libfranka's filter or limiter throws (non-finite pose).
        """
        if self._error is None:
            self._path(p, q)
            self._cycle(0)
        else:
            self._cycle(1)

    def _cycle(self, mode: int) -> None:
        _pre(self._b, self._c, self._qpos, self._qvel, self._mpos, self._mvel, self._bias,
             self._ctrl, mode)
        if mode == 0 and self._check is not None:
            err = self._check(self._p_c, self._q_c, self.q_d, self._wrench)
            if err is not None:
                self._stop(err)
        self._substeps()
        mujoco.mj_step1(self.model, self.data)
        self._measure()
        self._k += 1
        self._state.time = self._k * DT

    def _substeps(self) -> None:
        """The cycle's sub-steps: ``mj_step2`` (finishing the step begun by the previous cycle's
        ``mj_step1``), then ``mj_step`` for the rest (the caller runs ``mj_step1`` of the new
        state).

        Only the last sub-step's F/T reading is read (by :meth:`_measure`), and the model's
        sensors feed nothing back into the dynamics, so the sensors (and the post-constraint
        force pass they need, ``mj_rnePostConstraint``) are computed in the last sub-step only:
        with ``mjDSBL_SENSOR`` set MuJoCo leaves ``sensordata`` as it is. The states are
        bit-identical to computing them in every sub-step."""
        m, d, n = self.model, self.data, self.n_substeps
        if n == 1:
            mujoco.mj_step2(m, d)
        else:
            opt = m.opt
            flags = opt.disableflags
            opt.disableflags = flags | _NO_SENSORS
            try:
                mujoco.mj_step2(m, d)
                if n > 2:
                    mujoco.mj_step(m, d, n - 2)
            finally:
                opt.disableflags = flags
            mujoco.mj_step(m, d)

    def _measure(self) -> None:
        if self._noise_i + self._noise_rows > len(self._noise):
            self._refill_noise()
        self._noise_i = _post(self._b, self._c, self._qpos, self._qvel, self._sens, self._fsp,
                              self._fsz, self._noise, self._noise_i)

    def _refill_noise(self) -> None:
        self.rng.standard_normal(out=self._noise)
        self._noise_i = 0

    def _stop(self, err: str) -> None:
        """Stop on ``err``: hold the measured joint position from this cycle on."""
        self._error = err
        self._state.error = err
        self._b[_W_HOLD : _W_HOLD + 7] = self._qpos
        _pre(self._b, self._c, self._qpos, self._qvel, self._mpos, self._mvel, self._bias,
             self._ctrl, 1)

    # ------------------------------------------------------------------ extras
    def hand_guide_step(self, wrench: ArrayLike, point: ArrayLike | None = None) -> RobotState:
        """One 1 ms cycle of hand guiding (the demonstration mode of the paper, section II).

        The robot is in its guiding mode: gravity and Coriolis compensation and a light joint
        damping (``guide_damping``), no stiffness. A person's ``wrench`` (force N, moment Nm, in
        the base frame O, moment about ``point`` in O; default the flange origin) is applied to
        link 7, i.e. on the robot side of the F/T sensor, so the sensor sees only the
        environment. The joint targets follow the measured joints, so :meth:`command` can take
        over from the current pose. The limit checker is not consulted (no motion generator
        runs). Returns the state (updated in place).
        """
        if self._error is not None:
            self._cycle(1)
            return self._state
        w = np.asarray(wrench, float)
        rot, pos = self._base_rot, self._base_pos
        f = rot @ w[:3]
        if point is None:
            _, r, _ = self._flange_pose()
            pt = pos + rot @ r
        else:
            pt = pos + rot @ np.asarray(point, float)
        mom = rot @ w[3:] + np.cross(pt - self._xipos7, f)  # moment about link 7's centre of mass
        self._xfrc7[:3] = f
        self._xfrc7[3:] = mom
        _pre(self._b, self._c, self._qpos, self._qvel, self._mpos, self._mvel, self._bias,
             self._ctrl, 3)
        self._substeps()
        self._xfrc7[:] = 0.0
        mujoco.mj_step1(self.model, self.data)
        self._measure()
        self._path.reset(self._state.p, self._state.q)
        self._k += 1
        self._state.time = self._k * DT
        return self._state

    def _flange_pose(self):
        """Flange origin in the base frame, at the measured joints: (rotation, origin, None)."""
        b = np.zeros(_B_N)
        c = self._c.copy()
        c[_C_TP : _C_TP + 3] = [0.0, 0.0, panda.PANDA_FLANGE_D]
        c[_C_TR : _C_TR + 9] = np.eye(3).ravel()
        _fk(self._qpos.copy(), c, b)
        return b[_X_R : _X_R + 9].reshape(3, 3).copy(), b[_X_P : _X_P + 3].copy(), None

    def recover(self) -> None:
        """Clear the error (libfranka's ``automaticErrorRecovery``). The robot stays where it is;
        send commands from its current pose on."""
        self._error = None
        self._state.error = None
        b = self._b
        b[_W_QIK : _W_QIK + 7] = b[_W_HOLD : _W_HOLD + 7]
        self._path.reset(self._state.p, self._state.q)
        self._reset_checker()

    def zero_ft(self) -> None:
        """Take the current noise-free (load-compensated) reading as the sensor's zero offset,
        as one zeroes a real sensor at rest in free space. The sensor's filter and delay line
        move with the offset, so zeroing itself starts no transient."""
        b = self._b
        old = b[_W_FTOFF : _W_FTOFF + 6].copy()
        b[_W_FTOFF : _W_FTOFF + 6] = b[_W_RAW : _W_RAW + 6]
        shift_zero(self._fsz, b[_S_W:_S_JP], old, b[_W_FTOFF : _W_FTOFF + 6])

    def set_contact_params(self, **kw) -> None:
        """:func:`contact_skills.sim.panda.set_contact_params` on this robot's model."""
        panda.set_contact_params(self.model, **kw)

    def joint_positions(self, names: Sequence[str]) -> NDArray[np.float64]:
        """Positions of the named one-degree-of-freedom scene joints (hinge: rad, slide: m).

        The read-only view of the scene for task judges (e.g. how far the adhesive strip's
        segments' stages ``strip_seg<i>_<k>`` are pressed in), so that task code needs neither
        MuJoCo's model nor its data. Returns a copy, in the order of ``names``.

        Raises
        ------
        ValueError
            For a name that is not a joint of the scene (the message lists the known ones), or a
            free or ball joint (several position coordinates).
        """
        m = self.model
        known = [m.joint(i).name for i in range(m.njnt)]
        adr = []
        for name in names:
            if name not in known:
                raise ValueError(f"unknown joint {name!r}; the scene's joints are {known}")
            j = m.joint(name)
            if int(j.type[0]) not in _ONE_DOF_JOINTS:
                raise ValueError(f"joint {name!r} is not a hinge or slide joint")
            adr.append(int(j.qposadr[0]))
        return self.data.qpos[adr]  # fancy indexing: a copy

    def fk(self, joint_pos: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """TCP pose ``(p, q)`` in the base frame for joint angles ``joint_pos`` (same chain as the
        robot's IK and measurement)."""
        b = np.zeros(_B_N)
        _fk(np.asarray(joint_pos, float), self._c, b)
        _mat_to_quat(b, _X_R, _X_Q)
        return b[_X_P : _X_P + 3].copy(), b[_X_Q : _X_Q + 4].copy()

    def solve_ik(self, p: ArrayLike, q: ArrayLike, joint_init: ArrayLike | None = None, *,
                 iters: int = 500, tol: float = 1e-10) -> np.ndarray:
        """Joint angles that put the TCP at pose ``(p, q)`` (base frame), by the robot's own
        damped-least-squares steps from ``joint_init`` (default ``q_rest``), with the null-space
        pull toward ``joint_init``. Raises ``ValueError`` if the pose is not reached to 1e-6."""
        b = np.zeros(_B_N)
        c = self._c.copy()
        q0 = np.array(self.q_rest if joint_init is None else joint_init, float)
        c[_C_QREST : _C_QREST + 7] = q0
        b[_S_PC:_S_QC] = np.asarray(p, float)
        b[_S_QC:_S_TW] = np.asarray(q, float)
        qd = b[_W_QIK : _W_QIK + 7]
        qd[:] = q0
        err = np.inf
        for _ in range(iters):
            err = _ik_step(b, c, qd)
            if err < tol:
                break
        p_got, q_got = self.fk(qd)
        ang = 2 * np.arccos(min(1.0, abs(float(np.dot(q_got, np.asarray(q, float))))))
        if np.linalg.norm(p_got - np.asarray(p, float)) > 1e-6 or ang > 1e-6:
            raise ValueError(f"pose p={np.round(p, 4).tolist()} is out of the arm's reach "
                             f"(IK residual {np.linalg.norm(p_got - p):.2e} m, {ang:.2e} rad)")
        return qd.copy()

    def reset_to_pose(self, p: ArrayLike, q: ArrayLike, **kw) -> RobotState:
        """:meth:`reset` at the joint angles of :meth:`solve_ik` for TCP pose ``(p, q)``."""
        return self.reset(self.solve_ik(p, q), **kw)

    @property
    def error(self) -> str | None:
        return self._error
