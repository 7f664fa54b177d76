"""What the libfranka backends share: configuration, the state they report, errors, the cycle log.

Two bindings drive a real Franka from Python: ``pylibfranka`` (libfranka >= 0.20, a Franka
Research 3 only; :mod:`.franka_fr3`) and ``panda_py.libfranka`` (panda-python, libfranka 0.9.2, a
Franka Emika Panda). Both expose libfranka's ``RobotState`` with the same field names, its
``franka::Errors`` and the same setters, so everything here serves both.

Frames
------
libfranka reports and takes the pose of its end-effector frame ``EE``: ``O_T_EE = O_T_F F_T_EE``
with ``F_T_EE = F_T_NE NE_T_EE``, where ``F_T_NE`` is the end effector configured in Desk and
``NE_T_EE`` is set with ``setEE``. The backends set ``NE_T_EE = F_T_NE^-1 F_T_TCP`` from
:attr:`FrankaConfig.tcp_pos`/``tcp_quat``, so that ``EE`` *is* this project's tool centre point
(as in the simulation, where ``O_T_EE`` is the TCP pose): libfranka's command path and the robot's
own limit checks then see the TCP pose exactly as :mod:`.command_path` and :mod:`.limits` do in
the simulation, and no per-cycle frame change is needed. The stiffness frame ``K`` is set to
``EE`` too (``setK`` identity), so ``O_F_ext_hat_K`` is the wrench about the TCP point.

Errors
------
A libfranka ``ControlException`` ends the motion. Its message lists the ``franka::Errors`` flags
that were set (``... aborted by reflex! ["cartesian_motion_generator_velocity_discontinuity"]``);
:func:`error_name` picks the one the simulation would report first (the priority of
:data:`~contact_skills.robot.limits.ERROR_NAMES`), so an episode's ``reason`` reads the same on
the robot and in simulation. Flags the simulation does not model (``joint_reflex``,
``communication_constraints_violation``, ...) keep their libfranka name.

The bindings are imported lazily (:func:`import_binding`): nothing here needs them, and a
missing one is reported with the extra to install.
"""

from __future__ import annotations

import importlib
import re
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_skills.core.kernels import jit, mat_to_quat, qnormalize
from contact_skills.core.spatial import pose_to_transform
from contact_skills.robot.limits import ERROR_NAMES, LimitSpec
from contact_skills.robot.loop_timing import LOST_IN_A_ROW_STOP, loop_timing
from contact_skills.robot.models import robot_model

__all__ = [
    "COMMUNICATION_CONSTRAINTS_VIOLATION",
    "FORCE_LIMIT_VIOLATION",
    "INTERRUPTED",
    "STREAM_ERRORS",
    "WORKSPACE_VIOLATION",
    "WRENCH_SOURCE_ERROR",
    "CollisionBehavior",
    "CycleLog",
    "FrankaConfig",
    "Guard",
    "Load",
    "RealtimeUnavailable",
    "column_major",
    "error_name",
    "flags_set",
    "import_binding",
    "pose_of",
]

_INSTALL = {"pylibfranka": "fr3", "panda_py": "panda"}


def import_binding(module: str) -> ModuleType:
    """Import a libfranka binding (``"pylibfranka"`` or ``"panda_py.libfranka"``).

    Raises
    ------
    ImportError
        Naming the package extra that installs it.
    """
    top = module.split(".")[0]
    try:
        return importlib.import_module(module)
    except ImportError as e:
        extra = _INSTALL.get(top, "")
        raise ImportError(
            f"{module} is not installed; install the robot's extra: "
            f"pip install 'contact-skills[{extra}]' ({e})"
        ) from e


@dataclass(frozen=True)
class Load:
    """What hangs on the flange beyond the robot's configured end effector: F/T sensor + tool.

    libfranka's ``setLoad`` takes it so that its gravity and dynamics model, and hence the
    external wrench estimate and the collision reflexes, do not read the load's weight as a push.
    """

    mass: float = 0.0
    """Mass (kg)."""
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Centre of mass in the flange frame F (m), libfranka's ``F_x_Cload``."""
    inertia: tuple[float, ...] = (0.0,) * 9
    """Inertia tensor about the centre of mass, 3x3 column-major (kg m^2)."""

    def __post_init__(self) -> None:
        if not self.mass >= 0 or len(self.com) != 3 or len(self.inertia) != 9:
            raise ValueError("a load needs mass >= 0, com (3,) and inertia (9,)")

    @classmethod
    def solid_cylinder(cls, mass: float, radius: float, length: float, com_z: float) -> Load:
        """A solid cylinder on the flange axis (sensor and tool lumped), centre ``com_z`` along
        the flange's z."""
        ir = mass * (3 * radius**2 + length**2) / 12
        iz = mass * radius**2 / 2
        return cls(mass, (0.0, 0.0, com_z), (ir, 0.0, 0.0, 0.0, ir, 0.0, 0.0, 0.0, iz))


def _default_upper_torque() -> tuple[float, ...]:
    return tuple(robot_model("fr3").tau_max)


@dataclass(frozen=True)
class CollisionBehavior:
    """``setCollisionBehavior``: above a *lower* threshold the robot flags a contact, above an
    *upper* one it stops with a reflex (``joint_reflex``, ``cartesian_reflex``).

    Defaults (project choices, as the simulation's): the Cartesian upper thresholds are
    :class:`~contact_skills.robot.limits.LimitSpec`'s ``reflex_wrench`` (100 N, 30 Nm: libfranka's
    examples use 20 N / 25 Nm, which a pressed contact task exceeds at once); the joint upper
    thresholds are the joints' torque limits, so that the Cartesian reflex, the one the simulation
    models, is the one a contact trips; lower thresholds are half the upper ones.
    """

    upper_torque: tuple[float, ...] = field(default_factory=_default_upper_torque)
    upper_force: tuple[float, ...] = LimitSpec().reflex_wrench
    lower_torque: tuple[float, ...] | None = None
    """Default: half of ``upper_torque``."""
    lower_force: tuple[float, ...] | None = None
    """Default: half of ``upper_force``."""

    def __post_init__(self) -> None:
        if len(self.upper_torque) != 7 or len(self.upper_force) != 6:
            raise ValueError("collision thresholds need 7 joint and 6 Cartesian values")
        for name, upper in (("lower_torque", self.upper_torque), ("lower_force", self.upper_force)):
            lower = getattr(self, name)
            lower = tuple(x / 2 for x in upper) if lower is None else tuple(lower)
            if len(lower) != len(upper) or any(lo > hi
                                               for lo, hi in zip(lower, upper, strict=True)):
                raise ValueError(f"{name} must have {len(upper)} values below the upper ones")
            object.__setattr__(self, name, lower)


@dataclass(frozen=True)
class Guard:
    """Limits of this project's own, checked on every measured state: leaving the workspace box
    or exceeding the force limit stops the motion with ``workspace_violation`` or
    ``force_limit_violation``. They sit below the robot's reflexes, which stay armed.

    Defaults: no box, and the force limit is the simulation's Cartesian reflex threshold
    (:class:`~contact_skills.robot.limits.LimitSpec`'s ``reflex_wrench``); set both for a cell.
    """

    box_min: tuple[float, float, float] | None = None
    """Lower corner of the allowed TCP positions in the base frame (m)."""
    box_max: tuple[float, float, float] | None = None
    max_force: float = float(np.linalg.norm(LimitSpec().reflex_wrench[:3]))
    """Largest allowed norm of the measured force on the tool (N)."""

    def __post_init__(self) -> None:
        if (self.box_min is None) != (self.box_max is None):
            raise ValueError("give both corners of the workspace box, or neither")
        if self.box_min is not None and any(
                not lo < hi for lo, hi in zip(self.box_min, self.box_max, strict=False)):  # type: ignore[arg-type]
            raise ValueError(f"empty workspace box {self.box_min}..{self.box_max}")
        if not self.max_force > 0:
            raise ValueError("max_force must be positive")

    def violation(self, p: ArrayLike, wrench: ArrayLike) -> str | None:
        """The guard's error name for a measured TCP position and wrench, or None."""
        p, wrench = np.asarray(p, dtype=float), np.asarray(wrench, dtype=float)
        if self.box_min is not None and not (
                np.all(p >= self.box_min) and np.all(p <= self.box_max)):
            return WORKSPACE_VIOLATION
        if not np.linalg.norm(wrench[:3]) <= self.max_force:
            return FORCE_LIMIT_VIOLATION
        return None


WORKSPACE_VIOLATION = "workspace_violation"
FORCE_LIMIT_VIOLATION = "force_limit_violation"
WRENCH_SOURCE_ERROR = "wrench_source_error"
INTERRUPTED = "interrupted"
"""Error names of this project's own stops (not ``franka::Errors`` flags); ``interrupted`` is
the operator's (Ctrl-C, :meth:`~contact_skills.franka.backend.FrankaRobot.interrupt`)."""


class RealtimeUnavailable(RuntimeError):
    """libfranka refused to run its loop without real-time scheduling (its
    ``RealtimeException``), said in what it means and what lifts it."""

    def __init__(self, detail: str) -> None:
        super().__init__(
            f"libfranka needs a real-time kernel and real-time priority for this user ({detail}):"
            " boot a PREEMPT_RT kernel and allow the priority (Franka's installation guide), or,"
            " for a simulator or a first look only, lift the check with --no-realtime "
            "(FrankaConfig(..., realtime=False) from Python)")


@dataclass(frozen=True)
class FrankaConfig:
    """How to drive one Franka (both backends).

    ``limit_rate`` and ``cutoff_frequency`` are libfranka's ``Robot::control`` arguments with
    its 0.9.2 defaults (:class:`~contact_skills.robot.command_path.CommandPath`): the Panda's
    libfranka applies them itself; pylibfranka applies neither, so the FR3 backend runs the same
    :class:`~contact_skills.robot.command_path.CommandPath` the simulation runs.
    """

    host: str
    """The robot's FCI address."""
    tcp_pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Tool centre point in the flange frame F (m)."""
    tcp_quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    """TCP orientation in F (w, x, y, z)."""
    load: Load = Load()
    collision: CollisionBehavior = CollisionBehavior()
    limit_rate: bool = True
    cutoff_frequency: float = 100.0
    realtime: bool = True
    """Require a real-time kernel (libfranka's ``RealtimeConfig::kEnforce``); False ignores it,
    for a simulator or a first test."""
    joint_speed: float = 0.2
    """Fraction of the joint velocity and acceleration limits a joint move may use."""
    joint_move_retries: int = 1
    """How often a joint move that a stream error (:data:`STREAM_ERRORS`) stopped is recovered
    and made again from where the arm stopped. A positioning move is free-space motion to a
    fixed goal, so making it again is what the operator would do; 0 reports the first stop."""
    guard: Guard = Guard()
    harden_loop: bool = True
    """During a motion: Python's collector frozen and off, the loop's thread at ``SCHED_FIFO``
    and on one CPU, where the system allows (:mod:`~contact_skills.franka.host`); False
    leaves the host as it is (``robot doctor --no-harden``, to compare)."""

    def __post_init__(self) -> None:
        if not self.host:
            raise ValueError("a robot address (host) is required")
        if len(self.tcp_pos) != 3 or len(self.tcp_quat) != 4:
            raise ValueError("tcp_pos needs 3 values and tcp_quat 4")
        if abs(np.linalg.norm(self.tcp_quat) - 1.0) > 1e-6:
            raise ValueError(f"tcp_quat must be a unit quaternion, got {self.tcp_quat}")
        if not 0 < self.joint_speed <= 1:
            raise ValueError("joint_speed is a fraction of the velocity limits, in (0, 1]")
        if self.joint_move_retries < 0:
            raise ValueError(f"joint_move_retries must be >= 0, got {self.joint_move_retries}")

    @property
    def F_T_TCP(self) -> NDArray[np.float64]:
        """The TCP in the flange frame, 4x4."""
        return pose_to_transform(self.tcp_pos, self.tcp_quat)


@jit
def _pose_kernel(m, q_ref, out):
    """``out[:3]`` position, ``out[3:7]`` quaternion of column-major 4x4 ``m`` (16,), the
    quaternion on ``q_ref``'s side (``q . q_ref >= 0``); ``out[7:16]`` is scratch."""
    for i in range(3):
        out[i] = m[12 + i]
        for j in range(3):
            out[7 + 3 * i + j] = m[4 * j + i]  # row-major R
    mat_to_quat(out, 7, 3)
    d = 0.0
    for i in range(4):
        d += out[3 + i] * q_ref[i]
    if d < 0.0:
        for i in range(4):
            out[3 + i] = -out[3 + i]


@jit
def _column_major_kernel(p, q, m):
    """Column-major 4x4 ``m`` (16,) of pose ``(p, q)`` (``q`` normalised first)."""
    qn = qnormalize(q)
    w, x, y, z = qn[0], qn[1], qn[2], qn[3]
    m[0] = 1 - 2 * (y * y + z * z)
    m[1] = 2 * (x * y + w * z)
    m[2] = 2 * (x * z - w * y)
    m[4] = 2 * (x * y - w * z)
    m[5] = 1 - 2 * (x * x + z * z)
    m[6] = 2 * (y * z + w * x)
    m[8] = 2 * (x * z + w * y)
    m[9] = 2 * (y * z - w * x)
    m[10] = 1 - 2 * (x * x + y * y)
    m[3] = m[7] = m[11] = 0.0
    m[12], m[13], m[14], m[15] = p[0], p[1], p[2], 1.0


_IDENTITY_Q = np.array([1.0, 0.0, 0.0, 0.0])


def pose_of(col_major: ArrayLike, q_ref: NDArray[np.float64] = _IDENTITY_Q,
            ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(p, q)`` of libfranka's column-major 4x4 (16,) pose, ``q`` on ``q_ref``'s side (by
    default ``w >= 0``): consecutive measurements stay sign-continuous, as the execution loop's
    orientation error needs."""
    out = np.empty(16)
    _pose_kernel(np.asarray(col_major, dtype=np.float64), q_ref, out)
    return out[:3], out[3:7]


def column_major(p: ArrayLike, q: ArrayLike) -> list[float]:
    """libfranka's column-major 4x4 (16 floats) of pose ``(p, q)``."""
    m = np.empty(16)
    _column_major_kernel(np.asarray(p, dtype=np.float64), np.asarray(q, dtype=np.float64), m)
    return m.tolist()


def flags_set(errors: Any) -> list[str]:
    """Names of the flags set in a binding's ``franka::Errors`` object."""
    return [n for n in dir(errors) if not n.startswith("_") and getattr(errors, n) is True]


_QUOTED = re.compile(r'"([a-z0-9_]+)"')


def error_name(message: str, flags: list[str] | tuple[str, ...] = ()) -> str:
    """The error name to report for a libfranka exception ``message`` (module docstring).

    ``flags`` adds names read from the robot state's ``last_motion_errors``, for a message that
    lists none. Returns the first name in the simulation's priority order, else the first
    listed, else ``"control_exception"``.
    """
    names = _QUOTED.findall(message) + [f for f in flags if f]
    for known in ERROR_NAMES:
        if known in names:
            return known
    return names[0] if names else "control_exception"


_LOG_FIELDS = {  # name: width
    "time": 1,  # robot time (s)
    "wall": 1,  # host monotonic clock at the state's arrival (s)
    "sent": 1,  # host monotonic clock when the command before this state was written (s)
    "period": 1,  # robot time since the previous state (s): > 1 ms means lost cycles
    "q": 7,
    "dq": 7,
    "q_d": 7,
    "O_T_EE_c": 16,
    "O_F_ext_hat_K": 6,
    "success_rate": 1,  # control_command_success_rate
}


class CycleLog:
    """Every cycle's libfranka state fields this project keeps, beside the :class:`RobotState`.

    One preallocated block that doubles when full, so appending at 1 kHz allocates rarely.
    :meth:`arrays` gives the fields by name; :meth:`timing` summarises the loop's health (the
    summary the episodes store and ``contact-skills robot doctor`` judges).
    """

    def __init__(self, capacity: int = 16_384) -> None:
        self._cols: dict[str, slice] = {}
        at = 0
        for name, width in _LOG_FIELDS.items():
            self._cols[name] = slice(at, at + width)
            at += width
        self._data = np.zeros((int(capacity), at))
        self.n = 0
        self._unlogged_runs: list[int] = []

    def clear(self) -> None:
        self.n = 0
        self._unlogged_runs.clear()

    def stopped(self, error: str) -> None:
        """The robot stopped the motion with ``error``. For
        ``communication_constraints_violation`` that is after
        :data:`~contact_skills.robot.loop_timing.LOST_IN_A_ROW_STOP` lost commands in a row
        (FCI documentation), whose states the log never received: the timing counts them."""
        if error == COMMUNICATION_CONSTRAINTS_VIOLATION:
            self._unlogged_runs.append(LOST_IN_A_ROW_STOP)

    def reserve(self, capacity: int) -> None:
        """Make room for ``capacity`` cycles now, so that a long motion (a recording) never
        doubles the block inside the loop, where the copy would cost cycles."""
        if capacity > len(self._data):
            grown = np.zeros((int(capacity), self._data.shape[1]))
            grown[: self.n] = self._data[: self.n]
            self._data = grown

    def append(self, fs: Any, wall: float, period: float, sent: float = float("nan")) -> None:
        """Add one cycle from a binding's ``RobotState`` ``fs`` that arrived at host time
        ``wall``, ``period`` of robot time after the previous state, in answer to the command
        written at host time ``sent``."""
        if self.n == len(self._data):
            self._data = np.concatenate([self._data, np.zeros_like(self._data)])
        row = self._data[self.n]
        c = self._cols
        row[c["time"]] = _seconds(fs.time)
        row[c["wall"]] = wall
        row[c["sent"]] = sent
        row[c["period"]] = period
        row[c["q"]] = fs.q
        row[c["dq"]] = fs.dq
        row[c["q_d"]] = fs.q_d
        row[c["O_T_EE_c"]] = fs.O_T_EE_c
        row[c["O_F_ext_hat_K"]] = fs.O_F_ext_hat_K
        row[c["success_rate"]] = fs.control_command_success_rate
        self.n += 1

    def arrays(self, first: int | None = None) -> dict[str, NDArray[np.float64]]:
        """The logged cycles by field (copies), or the ``first`` ones only; widths 1 come out as
        (n,)."""
        n = self.n if first is None else min(int(first), self.n)
        out = {}
        for name, s in self._cols.items():
            a = self._data[:n, s].copy()
            out[name] = a[:, 0] if a.shape[1] == 1 else a
        return out

    def timing(self, late: float = 1.5e-3, first: int | None = None) -> dict[str, object]:
        """Loop health (:func:`~contact_skills.robot.loop_timing.loop_timing`) of the logged
        cycles (or the ``first`` ones): host periods (percentiles, histogram, cycles later than
        ``late``), response times, lost cycles, the command success rate."""
        a = self.arrays(first)
        return loop_timing(a["wall"], a["sent"], a["period"], a["success_rate"], late,
                           tuple(self._unlogged_runs))


def _seconds(duration: Any) -> float:
    """A binding's ``Duration`` (or a float) in seconds."""
    to_sec = getattr(duration, "to_sec", None)
    return float(to_sec()) if to_sec is not None else float(duration)


COMMUNICATION_CONSTRAINTS_VIOLATION = "communication_constraints_violation"
"""The robot's stop after :data:`~contact_skills.robot.loop_timing.LOST_IN_A_ROW_STOP` lost
commands in a row."""
STREAM_ERRORS: frozenset[str] = frozenset({
    "joint_motion_generator_velocity_discontinuity",
    "joint_motion_generator_acceleration_discontinuity",
    COMMUNICATION_CONSTRAINTS_VIOLATION,
})
"""The reflexes that stop a joint move for the timing of its command stream rather than for the
arm's situation. When the host misses cycles the robot extrapolates the missed commands, and
libfranka warns that such drops "could trigger discontinuity errors even when your source
signals conform with the interface specification" (``docs/overview.rst``); 20 lost in a row stop
the motion with ``communication_constraints_violation``. franka-sim reproduces the
discontinuities when the host stalls in the middle of a joint move
(``tests/test_franka_backend.py``, the stalled joint move)."""


def joint_move_duration(q0: ArrayLike, q1: ArrayLike, robot: str, speed: float) -> float:
    """Duration (s) of a quintic joint move ``q0 -> q1`` that keeps every joint within
    ``speed`` times its velocity and acceleration limits (at least 0.1 s).

    A quintic ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` starts and ends at rest with zero
    acceleration; its peak velocity is ``1.875 d / T`` and its peak acceleration
    ``5.774 d / T^2`` for a joint travelling ``d``.
    """
    lim = robot_model(robot)
    d = np.abs(np.asarray(q1, float) - np.asarray(q0, float))
    t_vel = 1.875 * d / (speed * np.asarray(lim.dq_max))
    t_acc = np.sqrt(5.774 * d / (speed * np.asarray(lim.ddq_max)))
    return float(max(0.1, t_vel.max(), t_acc.max()))


def check_joint_goal(q: ArrayLike, robot: str) -> NDArray[np.float64]:
    """``q`` as (7,), if it lies strictly inside the robot's joint limits."""
    lim = robot_model(robot)
    q = np.asarray(q, dtype=float).reshape(7)
    if not (np.all(q > lim.q_min) and np.all(q < lim.q_max)):
        raise ValueError(f"joint goal {np.round(q, 4).tolist()} is outside the {lim.name}'s "
                         "joint limits")
    return q
