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

Timing: ``command()`` = libfranka's command path (one numba call), IK + torque (one numba call,
:func:`~contact_skills.sim.arm_kernels.joint_impedance`), the limit check (Python, optional),
``mj_step2`` (finishes the step begun at the end of the previous cycle), ``mj_step`` for the
other sub-steps, ``mj_step1`` (positions and velocities of the new state), measurement (one
numba call, :func:`~contact_skills.sim.arm_kernels.measure`). MuJoCo's sensors run in the last
sub-step only, the one whose F/T reading is measured (``_substeps``). No Python objects are
allocated per cycle; :meth:`read_state` returns the same :class:`RobotState` updated in place.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_skills.core.kernels import mat_to_quat
from contact_skills.robot.command_path import CommandPath
from contact_skills.robot.interface import DT, Robot, RobotState
from contact_skills.robot.lowpass_filter import K_DEFAULT_CUTOFF_FREQUENCY
from contact_skills.robot.models import FrankaLimits, robot_model
from contact_skills.sim import panda
from contact_skills.sim.arm_kernels import (
    B_N,
    C_CP,
    C_CR,
    C_CS,
    C_DT,
    C_DTS,
    C_G,
    C_GD,
    C_KD,
    C_KINV,
    C_KNULL,
    C_KP,
    C_LAM2,
    C_MT,
    C_N,
    C_NIT,
    C_QMAX,
    C_QMIN,
    C_QREST,
    C_RST,
    C_TAU,
    C_TP,
    C_TR,
    S_JP,
    S_JV,
    S_N,
    S_P,
    S_PC,
    S_Q,
    S_QC,
    S_QD,
    S_TW,
    S_W,
    W_DDDQD,
    W_DDQD,
    W_DQD,
    W_FTOFF,
    W_HOLD,
    W_QIK,
    W_QPREV,
    W_RAW,
    W_TAU,
    X_P,
    X_Q,
    X_R,
    ik_step,
    joint_impedance,
    measure,
    tcp_fk,
)
from contact_skills.sim.ft_sensor import Axia80, shift_zero

__all__ = ["DEFAULT_KP", "LimitChecker", "SimulatedPanda"]

DEFAULT_KP = np.array([3000.0, 3000.0, 3000.0, 2500.0, 2500.0, 2000.0, 2000.0])
"""Joint stiffness (Nm/rad): libfranka's example ``setJointImpedance`` values."""

_NO_SENSORS = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)

_ONE_DOF_JOINTS = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))

LimitChecker = Callable[[np.ndarray, np.ndarray, np.ndarray], "str | None"]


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

        self._b = np.zeros(B_N)
        b = self._b
        self._state = RobotState(
            p=b[S_P:S_Q], q=b[S_Q:S_W], wrench=b[S_W:S_JP], joint_pos=b[S_JP:S_JV],
            joint_vel=b[S_JV:S_QD], q_d=b[S_QD:S_PC], p_c=b[S_PC:S_QC], q_c=b[S_QC:S_TW],
            twist=b[S_TW:S_N],
        )
        self._p_c, self._q_c = b[S_PC:S_QC], b[S_QC:S_TW]
        self.q_d = b[W_QIK : W_QIK + 7]
        """Joint targets of the current cycle (the IK solution), updated in place."""
        self.dq_d = b[W_DQD : W_DQD + 7]
        """Finite-difference velocity of ``q_d`` (rad/s); ``ddq_d``, ``dddq_d`` likewise."""
        self.ddq_d = b[W_DDQD : W_DDQD + 7]
        self.dddq_d = b[W_DDDQD : W_DDDQD + 7]
        self.tau = b[W_TAU : W_TAU + 7]
        """Joint torques commanded in the last cycle (after clipping to the torque limits)."""
        self._c = np.zeros(C_N)
        self._noise = np.empty((4096, 6))
        self._noise_i = 0
        self._k = 0
        self._error: str | None = None
        self._wrench = b[S_W:S_JP]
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
            c[C_CP + 3 * i : C_CP + 3 * i + 3] = body.pos
            r = np.empty(9)
            mujoco.mju_quat2Mat(r, body.quat)
            c[C_CR + 9 * i : C_CR + 9 * i + 9] = r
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
        c[C_TP : C_TP + 3] = tcp_pos
        c[C_TR : C_TR + 9] = tcp_rot.ravel()
        c[C_RST : C_RST + 9] = (ft_rot.T @ tcp_rot).ravel()
        c[C_DTS : C_DTS + 3] = ft_rot.T @ (ft_pos - tcp_pos)
        c[C_CS : C_CS + 3] = ft_rot.T @ (com - ft_pos)
        c[C_MT] = m.body_subtreemass[tool]
        c[C_G : C_G + 3] = base_rot.T @ m.opt.gravity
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
            c[C_KINV : C_KINV + 7] = 1.0 / k
        else:
            c[C_KINV : C_KINV + 7] = 0.0
        c[C_KP : C_KP + 7] = kp_actuated
        c[C_KD : C_KD + 7] = self.kd
        c[C_TAU : C_TAU + 7] = self.robot.tau_max
        c[C_QMIN : C_QMIN + 7] = self.robot.q_min
        c[C_QMAX : C_QMAX + 7] = self.robot.q_max
        c[C_GD : C_GD + 7] = self.guide_damping
        c[C_DT], c[C_LAM2], c[C_KNULL], c[C_NIT] = (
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
        self._c[C_QREST : C_QREST + 7] = q0
        self._qpos[:] = q0
        if self.elastic:  # rotors where the springs carry the arm's weight: at rest from the start
            mujoco.mj_step1(m, d)
            self._mpos[:] = q0 + self._bias * self._c[C_KINV : C_KINV + 7]
        b[:] = 0.0
        for k in (W_QIK, W_QPREV, W_HOLD):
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
        joint_impedance(self._b, self._c, self._qpos, self._qvel, self._mpos, self._mvel,
                        self._bias, self._ctrl, mode)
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
        self._noise_i = measure(self._b, self._c, self._qpos, self._qvel, self._sens, self._fsp,
                              self._fsz, self._noise, self._noise_i)

    def _refill_noise(self) -> None:
        self.rng.standard_normal(out=self._noise)
        self._noise_i = 0

    def _stop(self, err: str) -> None:
        """Stop on ``err``: hold the measured joint position from this cycle on."""
        self._error = err
        self._state.error = err
        self._b[W_HOLD : W_HOLD + 7] = self._qpos
        joint_impedance(self._b, self._c, self._qpos, self._qvel, self._mpos, self._mvel,
                        self._bias, self._ctrl, 1)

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
        joint_impedance(self._b, self._c, self._qpos, self._qvel, self._mpos, self._mvel,
                        self._bias, self._ctrl, 3)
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
        b = np.zeros(B_N)
        c = self._c.copy()
        c[C_TP : C_TP + 3] = [0.0, 0.0, panda.PANDA_FLANGE_D]
        c[C_TR : C_TR + 9] = np.eye(3).ravel()
        tcp_fk(self._qpos.copy(), c, b)
        return b[X_R : X_R + 9].reshape(3, 3).copy(), b[X_P : X_P + 3].copy(), None

    def recover(self) -> None:
        """Clear the error (libfranka's ``automaticErrorRecovery``). The robot stays where it is;
        send commands from its current pose on."""
        self._error = None
        self._state.error = None
        b = self._b
        b[W_QIK : W_QIK + 7] = b[W_HOLD : W_HOLD + 7]
        self._path.reset(self._state.p, self._state.q)
        self._reset_checker()

    def zero_ft(self) -> None:
        """Take the current noise-free (load-compensated) reading as the sensor's zero offset,
        as one zeroes a real sensor at rest in free space. The sensor's filter and delay line
        move with the offset, so zeroing itself starts no transient."""
        b = self._b
        old = b[W_FTOFF : W_FTOFF + 6].copy()
        b[W_FTOFF : W_FTOFF + 6] = b[W_RAW : W_RAW + 6]
        shift_zero(self._fsz, b[S_W:S_JP], old, b[W_FTOFF : W_FTOFF + 6])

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
        b = np.zeros(B_N)
        tcp_fk(np.asarray(joint_pos, float), self._c, b)
        mat_to_quat(b, X_R, X_Q)
        return b[X_P : X_P + 3].copy(), b[X_Q : X_Q + 4].copy()

    def solve_ik(self, p: ArrayLike, q: ArrayLike, joint_init: ArrayLike | None = None, *,
                 iters: int = 500, tol: float = 1e-10) -> np.ndarray:
        """Joint angles that put the TCP at pose ``(p, q)`` (base frame), by the robot's own
        damped-least-squares steps from ``joint_init`` (default ``q_rest``), with the null-space
        pull toward ``joint_init``. Raises ``ValueError`` if the pose is not reached to 1e-6."""
        b = np.zeros(B_N)
        c = self._c.copy()
        q0 = np.array(self.q_rest if joint_init is None else joint_init, float)
        c[C_QREST : C_QREST + 7] = q0
        b[S_PC:S_QC] = np.asarray(p, float)
        b[S_QC:S_TW] = np.asarray(q, float)
        qd = b[W_QIK : W_QIK + 7]
        qd[:] = q0
        err = np.inf
        for _ in range(iters):
            err = ik_step(b, c, qd)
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
