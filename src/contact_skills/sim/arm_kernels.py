"""The compiled 1 kHz cycle of :class:`~contact_skills.sim.mujoco_panda.SimulatedPanda` and the
flat buffers it runs on.

Each simulated arm owns two float64 arrays, laid out here by :class:`Layout` slots: ``b``, its
state (whose views become the :class:`~contact_skills.robot.interface.RobotState` arrays), work
and scratch, and ``c``, its constants (kinematic chain, gains, limits, the tool's load). The
kernels index them with the module-level offsets, which numba freezes into the compiled code:

- :func:`tcp_fk`, :func:`dls_solve`, :func:`ik_step`: the TCP's forward kinematics and Jacobian,
  and the damped-least-squares IK step with its null-space pull;
- :func:`joint_impedance`: the first half of a cycle, IK toward the command (or hold, or hand
  guiding) and the joint impedance torque, written into MuJoCo's ``ctrl``;
- :func:`measure`: the second half, the measured state and the F/T reading turned into the
  environment's wrench on the tool, through the sensor's signal path.

The offsets and the kernels that read them share this one file on purpose: numba's on-disk cache
(``cache=True``) is invalidated only by a change to the file that defines the compiled function,
and it keeps the module-level ints as they were at compile time, so an offset moved or resized
in another file would leave the cached kernels indexing the old layout.

Scalar loops over preallocated buffers: no BLAS calls and no heap allocation per cycle (at these
sizes a BLAS call or a small-array allocation costs more than the arithmetic).
"""

from __future__ import annotations

import math

from contact_skills.core.kernels import jit, mat_to_quat
from contact_skills.robot._layout import Layout
from contact_skills.sim.ft_sensor import deliver, saturate

# ---- one float64 buffer per robot: state (views become the RobotState arrays), work, scratch ----
_buf = Layout()
S_P = _buf.slot(3)  # measured TCP position
S_Q = _buf.slot(4)  # measured TCP quaternion
S_W = _buf.slot(6)  # F/T wrench
S_JP = _buf.slot(7)  # joint positions
S_JV = _buf.slot(7)  # joint velocities
S_QD = _buf.slot(7)  # joint targets
S_PC = _buf.slot(3)  # commanded TCP position
S_QC = _buf.slot(4)  # commanded TCP quaternion
S_TW = _buf.slot(6)  # measured TCP twist
S_N = _buf.size
W_QIK = _buf.slot(7)  # IK solution = joint target q_d
W_DQD = _buf.slot(7)  # target velocity
W_DDQD = _buf.slot(7)  # target acceleration
W_DDDQD = _buf.slot(7)  # target jerk
W_QPREV = _buf.slot(7)  # previous target
W_TAU = _buf.slot(7)  # commanded torque
W_FTOFF = _buf.slot(6)  # F/T zero offset in the TCP frame
W_RAW = _buf.slot(6)  # compensated wrench in the TCP frame, before the sensor signal path
W_X = _buf.slot(6)  # W_RAW minus the zero offset: the sensor's input
W_HOLD = _buf.slot(7)  # hold target
X_JAC = _buf.slot(42)  # scratch: Jacobian 6x7
X_Z = _buf.slot(21)  # joint axes 7x3
X_O = _buf.slot(21)  # joint origins 7x3
X_P = _buf.slot(3)  # FK position
X_R = _buf.slot(9)  # FK rotation 3x3
X_B = _buf.slot(48)  # right-hand sides 6x8
X_L = _buf.slot(36)  # Cholesky factor 6x6
X_V = _buf.slot(7)  # null-space vector
X_Q = _buf.slot(4)  # quaternion scratch
X_E = _buf.slot(12)  # misc
B_N = _buf.size
# ---- constants of one robot ----------------------------------------------------------------------
_const = Layout()
C_CP = _const.slot(21)  # chain positions 7x3
C_CR = _const.slot(63)  # chain rotations 7x3x3
C_TP = _const.slot(3)  # TCP position in link 7
C_TR = _const.slot(9)  # TCP rotation in link 7 (3x3)
C_KP = _const.slot(7)  # joint stiffness
C_KD = _const.slot(7)  # joint damping
C_TAU = _const.slot(7)  # torque limits
C_QREST = _const.slot(7)  # null-space posture
C_QMIN = _const.slot(7)  # joint position limits
C_QMAX = _const.slot(7)
C_RST = _const.slot(9)  # rotation of the TCP frame in the sensor frame (3x3)
C_DTS = _const.slot(3)  # sensor origin minus TCP, sensor frame
C_CS = _const.slot(3)  # tool centre of mass relative to the sensor origin, sensor frame
C_MT = _const.slot(1)  # tool mass
C_G = _const.slot(3)  # gravity in the base frame
C_DT = _const.slot(1)  # control period
C_LAM2 = _const.slot(1)  # IK damping squared
C_KNULL = _const.slot(1)  # null-space gain
C_NIT = _const.slot(1)  # IK iterations per cycle
C_GD = _const.slot(7)  # joint damping in hand-guiding mode
C_KINV = _const.slot(7)  # 1 / joint spring stiffness (0: rigid joints)
C_N = _const.size


@jit
def tcp_fk(q, c, b):
    """TCP pose in the base frame (``b[X_P]``, row-major ``b[X_R]``) and its 6x7 geometric
    Jacobian (``b[X_JAC]``, rows v then w) at joint angles ``q``.

    Link ``i`` sits at ``(chain_pos[i], chain_rot[i])`` in link ``i-1`` and turns about its z.
    """
    # running transform (p, r), r row-major in locals
    px = py = pz = 0.0
    a00, a01, a02, a10, a11, a12, a20, a21, a22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    for i in range(7):
        cp = C_CP + 3 * i
        x, y, z = c[cp], c[cp + 1], c[cp + 2]
        px += a00 * x + a01 * y + a02 * z
        py += a10 * x + a11 * y + a12 * z
        pz += a20 * x + a21 * y + a22 * z
        k = C_CR + 9 * i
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
        zi = X_Z + 3 * i
        b[zi], b[zi + 1], b[zi + 2] = a02, a12, a22
        oi = X_O + 3 * i
        b[oi], b[oi + 1], b[oi + 2] = px, py, pz
    x, y, z = c[C_TP], c[C_TP + 1], c[C_TP + 2]
    tx = px + a00 * x + a01 * y + a02 * z
    ty = py + a10 * x + a11 * y + a12 * z
    tz = pz + a20 * x + a21 * y + a22 * z
    b[X_P], b[X_P + 1], b[X_P + 2] = tx, ty, tz
    k = C_TR
    for row in range(3):
        if row == 0:
            e0, e1, e2 = a00, a01, a02
        elif row == 1:
            e0, e1, e2 = a10, a11, a12
        else:
            e0, e1, e2 = a20, a21, a22
        for col in range(3):
            b[X_R + 3 * row + col] = e0 * c[k + col] + e1 * c[k + 3 + col] + e2 * c[k + 6 + col]
    for i in range(7):
        zi = X_Z + 3 * i
        oi = X_O + 3 * i
        zx, zy, zz = b[zi], b[zi + 1], b[zi + 2]
        dx, dy, dz = tx - b[oi], ty - b[oi + 1], tz - b[oi + 2]
        b[X_JAC + i] = zy * dz - zz * dy
        b[X_JAC + 7 + i] = zz * dx - zx * dz
        b[X_JAC + 14 + i] = zx * dy - zy * dx
        b[X_JAC + 21 + i] = zx
        b[X_JAC + 28 + i] = zy
        b[X_JAC + 35 + i] = zz


@jit
def dls_solve(b, lam2):
    """Overwrite the right-hand sides ``b[X_B]`` (6x8: ``e`` and ``J``) with ``A^-1`` times them,
    ``A = J J^T + lam2 I`` from ``b[X_JAC]``, by its Cholesky factor ``b[X_L]``."""
    B = X_B
    for i in range(6):
        for j in range(i + 1):
            acc = 0.0
            for k in range(7):
                acc += b[X_JAC + 7 * i + k] * b[X_JAC + 7 * j + k]
            if i == j:
                acc += lam2
            for k in range(j):
                acc -= b[X_L + 6 * i + k] * b[X_L + 6 * j + k]
            if i == j:
                b[X_L + 6 * i + i] = math.sqrt(acc)
            else:
                b[X_L + 6 * i + j] = acc / b[X_L + 6 * j + j]
    for col in range(8):
        for i in range(6):
            acc = b[B + 8 * i + col]
            for k in range(i):
                acc -= b[X_L + 6 * i + k] * b[B + 8 * k + col]
            b[B + 8 * i + col] = acc / b[X_L + 6 * i + i]
        for i in range(5, -1, -1):
            acc = b[B + 8 * i + col]
            for k in range(i + 1, 6):
                acc -= b[X_L + 6 * k + i] * b[B + 8 * k + col]
            b[B + 8 * i + col] = acc / b[X_L + 6 * i + i]


@jit
def ik_step(b, c, qd):
    """One damped-least-squares Newton step of the TCP pose toward the command, in place on ``qd``
    (a view of ``b[W_QIK:]``).

    ``dq = J^T A^-1 e + (I - J^T A^-1 J) k_null (q_rest - q)``, ``A = J J^T + lam2 I``; ``e`` is
    the position error and the rotation vector of ``q_c conj(q)``. Clamped to the joint range.
    Returns ``|e|``.
    """
    tcp_fk(qd, c, b)
    mat_to_quat(b, X_R, X_Q)
    # dq = q_c * conj(q)
    cw, cx, cy, cz = b[S_QC], b[S_QC + 1], b[S_QC + 2], b[S_QC + 3]
    w, x, y, z = b[X_Q], -b[X_Q + 1], -b[X_Q + 2], -b[X_Q + 3]
    dw = cw * w - cx * x - cy * y - cz * z
    dx = cw * x + w * cx + cy * z - cz * y
    dy = cw * y + w * cy + cz * x - cx * z
    dz = cw * z + w * cz + cx * y - cy * x
    if dw < 0.0:
        dw, dx, dy, dz = -dw, -dx, -dy, -dz
    n = math.sqrt(dx * dx + dy * dy + dz * dz)
    s = 2.0 * math.atan2(n, dw) / n if n > 1e-12 else 2.0
    # right-hand sides: column 0 = e, columns 1..7 = J
    B = X_B
    b[B + 0] = b[S_PC] - b[X_P]
    b[B + 8] = b[S_PC + 1] - b[X_P + 1]
    b[B + 16] = b[S_PC + 2] - b[X_P + 2]
    b[B + 24] = s * dx
    b[B + 32] = s * dy
    b[B + 40] = s * dz
    err = 0.0
    for i in range(6):
        err += b[B + 8 * i] ** 2
        for j in range(7):
            b[B + 8 * i + 1 + j] = b[X_JAC + 7 * i + j]
    dls_solve(b, c[C_LAM2])
    # null-space vector v and (A^-1 J) v
    knull = c[C_KNULL]
    for i in range(7):
        b[X_V + i] = knull * (c[C_QREST + i] - qd[i])
    for i in range(6):
        acc = 0.0
        for j in range(7):
            acc += b[B + 8 * i + 1 + j] * b[X_V + j]
        b[X_E + i] = acc
    for j in range(7):
        acc = b[X_V + j]
        for i in range(6):
            acc += b[X_JAC + 7 * i + j] * (b[B + 8 * i] - b[X_E + i])
        qi = qd[j] + acc
        if qi < c[C_QMIN + j]:
            qi = c[C_QMIN + j]
        elif qi > c[C_QMAX + j]:
            qi = c[C_QMAX + j]
        qd[j] = qi
    return math.sqrt(err)


@jit
def joint_impedance(b, c, qpos, qvel, mpos, mvel, bias, ctrl, mode):
    """IK and joint impedance for one cycle; writes ``ctrl``. mode 0: track the command in
    ``b[S_PC:S_TW]``, 1: hold ``b[W_HOLD]``, 2: keep the targets (torque only), 3: hand
    guiding (gravity and Coriolis compensation and a light joint damping only; the targets follow
    the measured joints so that tracking resumes without a jump).

    The impedance acts on the actuated coordinates ``mpos``/``mvel``: the link joints themselves
    (rigid joints, ``c[C_KINV] = 0``), or the rotors of elastic joints, whose target is offset by
    the spring deflection that carries the gravity and Coriolis load, ``theta_d = q_d + K^-1 g``
    (:class:`~contact_skills.sim.mujoco_panda.SimulatedPanda`)."""
    dt = c[C_DT]
    qd = b[W_QIK : W_QIK + 7]
    if mode == 0:
        for _ in range(int(c[C_NIT])):
            ik_step(b, c, qd)
        for i in range(7):
            v = (qd[i] - b[W_QPREV + i]) / dt
            a = (v - b[W_DQD + i]) / dt
            b[W_DDDQD + i] = (a - b[W_DDQD + i]) / dt
            b[W_DDQD + i] = a
            b[W_DQD + i] = v
            b[W_QPREV + i] = qd[i]
    elif mode == 1:
        for i in range(7):
            qd[i] = b[W_HOLD + i]
            b[W_DQD + i] = 0.0
            b[W_DDQD + i] = 0.0
            b[W_DDDQD + i] = 0.0
            b[W_QPREV + i] = qd[i]
    elif mode == 3:
        for i in range(7):
            qd[i] = qpos[i]
            b[W_DQD + i] = qvel[i]
            b[W_DDQD + i] = 0.0
            b[W_DDDQD + i] = 0.0
            b[W_QPREV + i] = qpos[i]
            b[W_HOLD + i] = qpos[i]
    for i in range(7):
        kp = c[C_KP + i]
        kd = c[C_KD + i]
        tmax = c[C_TAU + i]
        if mode == 3:
            tau = bias[i] - c[C_GD + i] * mvel[i]
        else:
            target = qd[i] + bias[i] * c[C_KINV + i]
            tau = kp * (target - mpos[i]) + kd * (b[W_DQD + i] - mvel[i]) + bias[i]
        if tau > tmax:
            tau = tmax
        elif tau < -tmax:
            tau = -tmax
        b[W_TAU + i] = tau
        # actuator force = kp (ctrl - theta) - kd dtheta  ==  tau
        ctrl[i] = mpos[i] + (tau + kd * mvel[i]) / kp


@jit
def measure(b, c, qpos, qvel, sens, fsp, fsz, noise, idx):
    """Measured joints, TCP pose and twist, and the F/T wrench into the state part of ``b``.

    The wrench: the gauge-side reading ``sens`` clipped to the sensor's range, turned into the
    environment's wrench on the tool (TCP frame, moments about the TCP, zero offset removed),
    then through the sensor's signal path (:func:`contact_skills.sim.ft_sensor.deliver` on the
    sensor's parameters ``fsp`` and state ``fsz``). Returns the next unused noise row."""
    for i in range(7):
        b[S_JP + i] = qpos[i]
        b[S_JV + i] = qvel[i]
        b[S_QD + i] = b[W_QIK + i]
    tcp_fk(qpos, c, b)
    mat_to_quat(b, X_R, X_Q)
    # keep the measured quaternion on the commanded one's hemisphere
    dot = 0.0
    for i in range(4):
        dot += b[X_Q + i] * b[S_QC + i]
    sg = -1.0 if dot < 0.0 else 1.0
    for i in range(3):
        b[S_P + i] = b[X_P + i]
    for i in range(4):
        b[S_Q + i] = sg * b[X_Q + i]
    for i in range(6):
        acc = 0.0
        for j in range(7):
            acc += b[X_JAC + 7 * i + j] * qvel[j]
        b[S_TW + i] = acc
    # gravity in the TCP frame, g_t = R^T g_base, then in the sensor frame g_s = R_st g_t
    g0, g1, g2 = c[C_G], c[C_G + 1], c[C_G + 2]
    gt0 = b[X_R] * g0 + b[X_R + 3] * g1 + b[X_R + 6] * g2
    gt1 = b[X_R + 1] * g0 + b[X_R + 4] * g1 + b[X_R + 7] * g2
    gt2 = b[X_R + 2] * g0 + b[X_R + 5] * g1 + b[X_R + 8] * g2
    R = C_RST
    m = c[C_MT]
    fg0 = m * (c[R] * gt0 + c[R + 1] * gt1 + c[R + 2] * gt2)
    fg1 = m * (c[R + 3] * gt0 + c[R + 4] * gt1 + c[R + 5] * gt2)
    fg2 = m * (c[R + 6] * gt0 + c[R + 7] * gt1 + c[R + 8] * gt2)
    # environment on tool, sensor frame, about the sensor origin:
    # F_env = -F_sensor - m g,  M_env = -M_sensor - c_s x m g
    cs0, cs1, cs2 = c[C_CS], c[C_CS + 1], c[C_CS + 2]
    s0, s1, s2 = saturate(sens[0], fsp, 0), saturate(sens[1], fsp, 1), saturate(sens[2], fsp, 2)
    f0, f1, f2 = -s0 - fg0, -s1 - fg1, -s2 - fg2
    m0 = -saturate(sens[3], fsp, 3) - (cs1 * fg2 - cs2 * fg1)
    m1 = -saturate(sens[4], fsp, 4) - (cs2 * fg0 - cs0 * fg2)
    m2 = -saturate(sens[5], fsp, 5) - (cs0 * fg1 - cs1 * fg0)
    # about the TCP: M_tcp = M_s + (p_s - p_tcp) x F
    d0, d1, d2 = c[C_DTS], c[C_DTS + 1], c[C_DTS + 2]
    m0 += d1 * f2 - d2 * f1
    m1 += d2 * f0 - d0 * f2
    m2 += d0 * f1 - d1 * f0
    # into the TCP frame: v_t = R_st^T v_s
    for i in range(3):
        ft = c[R + i] * f0 + c[R + 3 + i] * f1 + c[R + 6 + i] * f2
        mt = c[R + i] * m0 + c[R + 3 + i] * m1 + c[R + 6 + i] * m2
        b[W_RAW + i] = ft
        b[W_RAW + 3 + i] = mt
        b[W_X + i] = ft - b[W_FTOFF + i]
        b[W_X + 3 + i] = mt - b[W_FTOFF + 3 + i]
    return deliver(b[W_X : W_X + 6], fsp, fsz, noise, idx, b[S_W : S_W + 6])


