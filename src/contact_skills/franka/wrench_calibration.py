"""The pose-dependent bias of the robot's external-wrench estimate: measured, fitted, removed.

libfranka's ``O_F_ext_hat_K`` is what remains of the joint torque sensors' reading once the
robot's dynamics model (its links, the end effector and the load set with ``setLoad``) is
subtracted. With no load it reads 1.4-1.7 N, and the reading changes with the pose (franka_ros
issue #404): the identified model is imperfect. Zeroing at the start pose
(:meth:`~contact_skills.franka.wrench_source.RobotWrench.zero`) removes the offset there, not its
change along a motion; this module models that change and
:class:`~contact_skills.franka.wrench_source.RobotWrench` subtracts it every cycle.

The model
---------
A mass error ``dm`` at a point ``r`` of the tool (TCP frame: the sensor, tool or flange the model
gets wrong) puts its weight on the tool as an external wrench: the force ``dm g_T`` and, about
the TCP, the moment ``r x dm g_T``, where ``g_T = R_OT^T (0, 0, -g)`` is gravity in the TCP
frame. With the first moment ``s = dm r`` and a constant ``(b_f, b_m)`` for what does not change
with the pose (the torque sensors' offsets, seen at the wrist),

    f_bias(g_T) = b_f + dm g_T,        m_bias(g_T) = b_m + s x g_T,

which is linear in ``theta = (b_f, b_m, dm, s)``: ten parameters, fitted by least squares
(:func:`fit_wrench_bias`) to the estimate averaged at rest in a few poses, six equations each.
The bias then depends on the pose only through the TCP's orientation, which the wrench source
has every cycle. It is the model of what a mass or centre-of-mass error produces, not of every
error: errors in the links above the wrist, or joint-dependent torque-sensor offsets, reach the
TCP through the Jacobian and depend on every joint. The fit's residual (per pose, and its RMS)
says how much of the drift such errors leave; poses within the calibration's range of
orientations are where the model has been tested.

Identifiability: ``dm`` needs gravity to point in at least two directions in the tool frame
(else it is confounded with ``b_f``), and ``s`` two non-parallel ones (``s x g`` loses the
component of ``s`` along ``g``). :data:`POSE_OFFSETS_DEG` tilts the tool both ways about two
axes and turns it about its own.

The routine
-----------
:func:`calibrate_wrench_bias` moves the unloaded arm (nothing in contact; the configured load
as it will be used) through :data:`POSE_OFFSETS_DEG` from where it stands with smooth joint
moves, waits in each pose for the arm to come to rest and :data:`SETTLE_TIME` more, averages
the estimate over :data:`AVERAGE_TIME`, fits, and returns to the start.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_skills.core.kernels import jit, qconj, qrotate
from contact_skills.franka.base import _seconds, check_joint_goal
from contact_skills.franka.wrench_source import robot_wrench_in_tcp

__all__ = [
    "AVERAGE_TIME",
    "GRAVITY",
    "MAX_REST_SPEED",
    "POSE_OFFSETS_DEG",
    "REST_BLOCK",
    "REST_ENTRY",
    "REST_TIMEOUT",
    "REST_WINDOW",
    "SETTLE_TIME",
    "CalibrationError",
    "CalibrationRun",
    "PoseSample",
    "WrenchBias",
    "bias_regressor",
    "calibrate_wrench_bias",
    "fit_wrench_bias",
    "gravity_in_tcp",
    "joint_travel",
    "load_wrench_bias",
]

GRAVITY = 9.81
"""Gravitational acceleration (m/s^2) of the model; its value only scales ``dm``."""
POSE_OFFSETS_DEG: tuple[tuple[float, ...], ...] = (
    (0, 0, 0, 0, 0, 0, 0),
    (0, 0, 0, 0, 0, 20, 0),
    (0, 0, 0, 0, 0, -20, 0),
    (0, 0, 0, 0, 20, 0, 0),
    (0, 0, 0, 0, -20, 0, 0),
    (0, 0, 0, 0, 0, -20, 60),
    (0, 0, 0, 0, 0, 0, 0),
)
"""Joint offsets (deg) from the start joints of the poses the calibration visits, in order.

Joints 6 and 5 tilt the tool by 20 deg both ways about two axes (gravity in the tool frame then
spans a cone of 40 deg, enough to identify ``dm`` and ``s``: the module docstring), and the sixth
pose turns a tilted tool by 60 deg about its own axis, so that the lateral component of gravity
points a third way. 20 deg moves the TCP by a few centimetres, not far from where a skill runs;
larger tilts would condition the fit better but take the arm out of the skill's range of
orientations, where the model is not needed. The start is visited first and last: the two
differ by the estimate's drift over the calibration (part of the residual)."""
SETTLE_TIME = 1.0
"""Seconds at rest in each pose before averaging: after a joint move stops, the joint impedance
controller rings out and the torque sensors relax for a few hundred milliseconds (a choice, a
few times that)."""
AVERAGE_TIME = 1.0
"""Seconds over which the estimate is averaged in each pose (1000 samples at 1 kHz): its
sample-to-sample noise, a few tenths of a newton, averages to about a hundredth."""
MAX_REST_SPEED = 5e-3
"""Fastest mean joint speed (rad/s) over a window that counts as at rest, there and while
averaging: the estimate subtracts the model's dynamic terms, whose errors would enter a moving
arm's reading."""
REST_WINDOW = 0.05
"""Window (s) over which a joint's travel judges rest: 50 cycles, so that the joint sensors'
resolution does not count as motion."""
REST_BLOCK = 10
"""Cycles whose mean joint positions are compared to measure travel (:func:`joint_travel`): a
reading that alternates from one cycle to the next is not motion. franka-sim's joint 7 does
that by about 0.16 mrad at rest, most of the 0.25 mrad a window allows."""
REST_ENTRY = 0.5
"""Fraction of :data:`MAX_REST_SPEED` a window's travel must stay under to start the rest, which
:data:`MAX_REST_SPEED` itself then bounds while the estimate is averaged: an arm still creeping
into its goal is not at rest. franka-sim's wrist joints creep the last few mrad at 4-6 mrad/s
for up to 1.5 s after a 20 deg move, about the bound, and an arm judged at rest at the bound
itself failed it in the next 50 ms (CI, session 5)."""
REST_TIMEOUT = 5.0
"""Longest wait (s) for the arm to come to rest after a move (it takes tens of milliseconds): an
arm still moving by then is being pushed or oscillating, and its reading is no calibration."""


class CalibrationError(RuntimeError):
    """The calibration could not measure: the robot stopped a move, or the arm was not at rest."""


@jit
def _gravity_kernel(q):
    g = np.zeros(3)
    g[2] = -GRAVITY
    return qrotate(qconj(q), g)


def gravity_in_tcp(q_O_TCP: ArrayLike) -> NDArray[np.float64]:
    """Gravity ``g_T`` (3,) in the TCP frame, for TCP orientation ``q_O_TCP`` (w, x, y, z)."""
    q = np.asarray(q_O_TCP, dtype=np.float64).reshape(4)
    return _gravity_kernel(q / np.linalg.norm(q))


@jit
def _predict_kernel(theta, q, out):
    """``out`` (6,) = the bias model of ``theta`` (10,) at orientation ``q`` (4,)."""
    g = _gravity_kernel(q)
    s = theta[7:10]
    for i in range(3):
        out[i] = theta[i] + theta[6] * g[i]
    out[3] = theta[3] + s[1] * g[2] - s[2] * g[1]
    out[4] = theta[4] + s[2] * g[0] - s[0] * g[2]
    out[5] = theta[5] + s[0] * g[1] - s[1] * g[0]


def bias_regressor(g_T: ArrayLike) -> NDArray[np.float64]:
    """The (6, 10) matrix ``A`` with ``bias = A theta`` at gravity ``g_T`` (module docstring):
    ``theta = (b_f, b_m, dm, s)``; ``s x g = -[g]_x s``."""
    g = np.asarray(g_T, dtype=float).reshape(3)
    A = np.zeros((6, 10))
    A[:3, :3] = np.eye(3)
    A[3:, 3:6] = np.eye(3)
    A[:3, 6] = g
    A[3:, 7:] = -np.array([[0.0, -g[2], g[1]], [g[2], 0.0, -g[0]], [-g[1], g[0], 0.0]])
    return A


@dataclass(frozen=True)
class WrenchBias:
    """The fitted bias of the robot's wrench estimate (module docstring), in the TCP frame.

    ``robot`` and ``tcp`` name what it was measured with: the moment part holds about that TCP
    only.
    """

    force_offset: tuple[float, float, float]
    """``b_f`` (N)."""
    moment_offset: tuple[float, float, float]
    """``b_m`` (Nm)."""
    mass: float
    """``dm`` (kg): the weight on the tool the robot's model does not account for (negative: it
    accounts for more than there is)."""
    first_moment: tuple[float, float, float]
    """``s = dm r`` (kg m), TCP frame."""
    residual_rms: tuple[float, float] = (0.0, 0.0)
    """RMS of the fit's residual over the poses' force and moment components (N, Nm)."""
    condition: float = 1.0
    """Condition number of the fit's (column-scaled) regressor: large means poorly identified."""
    poses: int = 0
    robot: str | None = None
    tcp: tuple[float, float, float] | None = None
    _theta: NDArray[np.float64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        theta = np.array([*self.force_offset, *self.moment_offset, self.mass,
                          *self.first_moment], dtype=float)
        if theta.shape != (10,) or not np.all(np.isfinite(theta)):
            raise ValueError("a wrench bias needs finite force_offset (3), moment_offset (3), "
                             "mass and first_moment (3)")
        object.__setattr__(self, "_theta", theta)

    @property
    def com(self) -> tuple[float, float, float] | None:
        """Where the unmodelled mass sits (``s / dm``, m, TCP frame), or None when it is too
        small (under 1 g) for the ratio to mean anything."""
        if abs(self.mass) < 1e-3:
            return None
        return tuple(float(x) / self.mass for x in self.first_moment)  # type: ignore[return-value]

    def predict(self, q_O_TCP: ArrayLike) -> NDArray[np.float64]:
        """The bias (6,) at TCP orientation ``q_O_TCP`` (called every cycle: compiled)."""
        out = np.empty(6)
        _predict_kernel(self._theta, np.asarray(q_O_TCP, dtype=np.float64), out)
        return out

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("_theta", None)
        d["com"] = self.com
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> WrenchBias:
        """The inverse of :meth:`to_dict`.

        Raises
        ------
        ValueError
            If a field is missing or malformed.
        """
        try:
            tcp = d.get("tcp")
            return cls(tuple(d["force_offset"]), tuple(d["moment_offset"]), float(d["mass"]),
                       tuple(d["first_moment"]), tuple(d.get("residual_rms", (0.0, 0.0))),
                       float(d.get("condition", 1.0)), int(d.get("poses", 0)), d.get("robot"),
                       None if tcp is None else tuple(float(x) for x in tcp))
        except (KeyError, TypeError) as e:
            raise ValueError(f"not a wrench bias: {e}") from None


def fit_wrench_bias(q_O_TCP: ArrayLike, wrenches: ArrayLike, *, robot: str | None = None,
                    tcp: Sequence[float] | None = None) -> WrenchBias:
    """Least-squares fit of the bias model (module docstring) to wrenches measured at rest.

    Parameters
    ----------
    q_O_TCP
        The TCP orientation of each pose, (n, 4).
    wrenches
        The estimate averaged in each pose, TCP frame (n, 6).
    robot, tcp
        Recorded in the result (what it was measured with).

    Raises
    ------
    ValueError
        If the shapes disagree, a value is not finite, or the poses do not identify the model
        (fewer than two gravity directions in the tool frame that are not parallel).
    """
    Q = np.asarray(q_O_TCP, dtype=float)
    W = np.asarray(wrenches, dtype=float)
    if Q.ndim != 2 or Q.shape[1] != 4 or W.shape != (len(Q), 6):
        raise ValueError(f"need orientations (n, 4) and wrenches (n, 6), got {Q.shape} and "
                         f"{W.shape}")
    if not (np.all(np.isfinite(Q)) and np.all(np.isfinite(W))):
        raise ValueError("orientations and wrenches must be finite")
    A = np.vstack([bias_regressor(gravity_in_tcp(q)) for q in Q])
    b = W.reshape(-1)
    scale = np.linalg.norm(A, axis=0)  # columns of g (9.81) and of 1 on one footing
    scale[scale == 0.0] = 1.0  # a column gravity never excites (s along g, in every pose)
    As = A / scale
    sv = np.linalg.svd(As, compute_uv=False)
    if len(sv) < 10 or sv[-1] < 1e-6 * sv[0]:
        raise ValueError(f"{len(Q)} pose(s) do not identify the bias model: gravity must point "
                         "in at least two non-parallel directions in the tool frame (tilt the "
                         "tool about two axes)")
    theta = np.linalg.lstsq(As, b, rcond=None)[0] / scale
    r = (b - A @ theta).reshape(-1, 6)
    rms = (float(np.sqrt(np.mean(r[:, :3] ** 2))), float(np.sqrt(np.mean(r[:, 3:] ** 2))))
    theta = [float(x) for x in theta]
    return WrenchBias(tuple(theta[:3]), tuple(theta[3:6]), theta[6], tuple(theta[7:]),
                      rms, float(sv[0] / sv[-1]), len(Q), robot,
                      None if tcp is None else tuple(float(x) for x in tcp))


@dataclass(frozen=True)
class PoseSample:
    """One pose of a calibration: where the arm stood and what the estimate read there."""

    joints: tuple[float, ...]
    q_O_TCP: tuple[float, float, float, float]
    wrench: tuple[float, ...]
    """The estimate's mean over the averaging window, TCP frame (N, Nm)."""
    wrench_std: tuple[float, ...]
    """Its standard deviation over the window (the noise the mean averages)."""


@dataclass(frozen=True)
class CalibrationRun:
    """What :func:`calibrate_wrench_bias` measured and fitted."""

    bias: WrenchBias
    samples: tuple[PoseSample, ...]

    def residuals(self) -> NDArray[np.float64]:
        """Measured less fitted wrench in each pose, (n, 6)."""
        return np.array([np.asarray(s.wrench) - self.bias.predict(s.q_O_TCP)
                         for s in self.samples])

    def to_json(self) -> str:
        return json.dumps({"wrench_bias": self.bias.to_dict(),
                           "samples": [asdict(s) for s in self.samples]}, indent=1)


def load_wrench_bias(text: str) -> WrenchBias:
    """The bias in a calibration file's text (:meth:`CalibrationRun.to_json`).

    Raises
    ------
    ValueError
        If it is not one.
    """
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"not a calibration file (invalid JSON: {e})") from None
    if not isinstance(d, dict) or "wrench_bias" not in d:
        raise ValueError("not a calibration file: no 'wrench_bias' (write one with "
                         "'contact-skills robot calibrate')")
    return WrenchBias.from_dict(d["wrench_bias"])


def joint_travel(joint_pos: NDArray[np.float64]) -> float:
    """Largest range (rad) of any joint's position over ``joint_pos`` (one row per cycle), the
    positions first averaged over blocks of :data:`REST_BLOCK` cycles."""
    q = np.asarray(joint_pos, dtype=float)
    blocks = len(q) // REST_BLOCK
    if blocks:
        q = q[:blocks * REST_BLOCK].reshape(blocks, REST_BLOCK, q.shape[1]).mean(axis=1)
    return float(np.max(np.ptp(q, axis=0)))


def _sample_at_rest(robot: Any, settle: float, average: float) -> PoseSample:
    """Wait for the arm to come to rest (a joint move ends with the arm still catching up with
    its target), then ``settle`` s of robot time, then average the estimate over ``average`` s.

    Rest is judged on the joints' travel over a window (:data:`REST_WINDOW`), not on the
    reported joint velocities: a protocol simulator may report a velocity the arm does not have.
    """
    state = robot.read_state()
    t_first = window_start = rest_at = None
    window: list[NDArray[np.float64]] = []
    averaged: list[NDArray[np.float64]] = []
    w: list[NDArray[np.float64]] = []
    for fs in robot.idle_states():
        t = _seconds(fs.time)
        q = state.joint_pos.copy()
        if t_first is None:
            t_first = window_start = t
        if rest_at is None:
            window.append(q)
            if t - window_start >= REST_WINDOW:
                if joint_travel(np.array(window)) <= REST_ENTRY * MAX_REST_SPEED * REST_WINDOW:
                    rest_at = t
                elif t - t_first > REST_TIMEOUT:
                    raise CalibrationError(f"the arm did not come to rest within "
                                           f"{REST_TIMEOUT} s: is something touching it?")
                window_start, window = t, [q]
            continue
        if t - rest_at < settle:
            continue
        if t - rest_at >= settle + average and w:
            break
        averaged.append(q)
        w.append(robot_wrench_in_tcp(fs.O_F_ext_hat_K, state.q))
    travel = joint_travel(np.array(averaged))
    if travel > MAX_REST_SPEED * max(average, REST_WINDOW):
        raise CalibrationError(f"the arm moved by {travel * 1e3:.2f} mrad while the estimate "
                               "was averaged: is something touching it?")
    W = np.array(w)
    return PoseSample(tuple(state.joint_pos.tolist()), tuple(state.q.tolist()),
                      tuple(W.mean(axis=0).tolist()), tuple(W.std(axis=0).tolist()))


def calibrate_wrench_bias(robot: Any, offsets_deg: Sequence[Sequence[float]] = POSE_OFFSETS_DEG,
                          *, settle: float = SETTLE_TIME,
                          average: float = AVERAGE_TIME) -> CalibrationRun:
    """Measure and fit the estimate's bias (module docstring) on a
    :class:`~contact_skills.franka.backend.FrankaRobot` standing unloaded, out of contact.

    Every pose is checked against the joint limits before the arm moves. The arm ends back at
    its start joints. The robot's own wrench source is not used: the estimate is read raw.

    Raises
    ------
    ValueError
        If a pose lies outside the joint limits (start from a posture further from them), or the
        poses do not identify the model.
    CalibrationError
        If the robot stops a move (the arm stays where it stopped; recover it before the next
        command), or the arm is not at rest in a pose.
    """
    if not (settle >= 0 and average > 0):
        raise ValueError("settle must be >= 0 s and average > 0 s")
    start = robot.read_state().joint_pos.copy()
    goals = []
    for k, off in enumerate(offsets_deg):
        off = np.radians(np.asarray(off, dtype=float).reshape(7))
        try:
            goals.append(check_joint_goal(start + off, robot.robot_name))
        except ValueError as e:
            raise ValueError(f"calibration pose {k} ({np.degrees(off).round(1).tolist()} deg "
                             f"from the start): {e}; start from a posture further from the "
                             "limits") from None
    samples = []
    for k, goal in enumerate([*goals, start]):
        try:
            robot.move_to_joint_positions(goal)
        except RuntimeError as e:
            where = f"pose {k}" if k < len(goals) else "the start"
            raise CalibrationError(f"the move to {where} stopped: {e}") from e
        if k < len(goals):
            samples.append(_sample_at_rest(robot, settle, average))
    bias = fit_wrench_bias([s.q_O_TCP for s in samples], [s.wrench for s in samples],
                           robot=robot.robot_name, tcp=robot.config.tcp_pos)
    return CalibrationRun(bias, tuple(samples))
