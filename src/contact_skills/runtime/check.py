"""Pre-flight check: predict from a DMP's reference alone which FCI limits a run would break.

Before anything runs on a robot, :func:`check_dmp` rolls the DMP out at the FCI's 1 kHz, turns the
reference into the stream of commanded poses the execution loop would send, solves inverse
kinematics along it and hands both to :func:`contact_skills.robot.limits.check_trajectory` (the
same libfranka checks the simulated robot applies), with every kinematic limit scaled by
``margin`` (default 0.8: a command that uses more than 80 % of a limit is flagged).

The commanded pose
------------------
Without a stiffness the command is the reference itself, ``X_c = X_d``: the assumption
``F_ext = F_d`` (the environment returns exactly the demonstrated force, so eq. 1 leaves
``x_e = 0``). With a stiffness ``K`` the admittance of eq. 1 (``M = 5`` kg / 0.02 kg m^2,
``D`` by eq. 11 with ``zeta = 1``) is integrated offline with the execution loop's discretisation,
driven by ``F_ext - F_d`` and composed by eq. 10, ``X_c = X_d X_e``. ``F_ext`` is unknown before a
run; ``f_ext`` states the assumption:

- ``"zero"`` (default): ``F_ext = 0``, free space. Every change of ``F_d`` then reaches the
  commanded acceleration as ``-dF_d / M``: the response to the reference's force steps. It
  bounds the jerk a sharp ``F_d`` causes in contact only as far as the measured force cannot
  follow ``F_d``'s fast ripple; the mean deviation, ``F_d / K``, is that of free space (larger
  than in contact).
- an array (T, 6): a recorded wrench, e.g. the demonstration's own (the automatic basis count of
  :mod:`contact_skills.experiments.auto_basis` replays it), low-passed at ``wrench_cutoff`` Hz as
  the execution loop does.

The commands come from the execution loop itself
(:class:`~contact_skills.runtime.execution.Execution`, with its admittance controller, gain
limiter and wrench filter) run on a :class:`~contact_skills.sim.replay.ReplayRobot` that tracks
every command and reads the assumed ``F_ext``, with termination off: the same code, so the same
commands, as an execution on a robot that measured that wrench.

Joint targets
-------------
:meth:`SimulatedPanda.solve_ik` in the task's scene, from the posture of the start pose, warm
started sample to sample (the FCI's own IK also continues from the last joint target). It
converges each sample fully, where the simulated robot takes two damped Newton steps per cycle:
equal up to sub-micro-radian residuals for the smooth paths it can follow. Every sample is
solved, because a subsampled chain would hide the jerk, which lives at the 1 ms scale.

Which robot
-----------
A robot stops on its own limits, so the check applies the limits of the robot that will run the
motion (``robot``: ``"panda"``, the paper's and the default, or ``"fr3"``): its FCI table
(:meth:`~contact_skills.robot.limits.LimitSpec.for_robot`), its libfranka's rate limits in the
command path (:class:`~contact_skills.robot.command_path.CommandPath`) and its joint ranges in
the IK. The two robots share their kinematics (:mod:`contact_skills.sim.panda`), and their
limits differ both ways (:data:`contact_skills.robot.models.FR3`), so a motion one passes the
other can refuse.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_skills.control.filters import DEFAULT_WRENCH_CUTOFF
from contact_skills.control.gains import PAPER_LIMITS, GainLimits
from contact_skills.core.spatial import angular_velocity
from contact_skills.dmp import ContactDMP
from contact_skills.robot import limits as fci
from contact_skills.robot.command_path import CommandPath
from contact_skills.robot.lowpass_filter import K_DEFAULT_CUTOFF_FREQUENCY, K_MAX_CUTOFF_FREQUENCY
from contact_skills.robot.models import robot_model
from contact_skills.runtime.execution import Execution, TerminationRule
from contact_skills.runtime.stiffness import parse_stiffness
from contact_skills.runtime.task import Task, get_task
from contact_skills.sim.replay import ReplayRobot

__all__ = ["DEFAULT_MARGIN", "CheckResult", "check_dmp", "check_stiffness_range",
           "commanded_poses", "joint_targets", "scaled_spec"]

DEFAULT_MARGIN = 0.8
"""Fraction of each FCI limit a checked command may use."""

# error name -> (quantity in CheckResult.rates, LimitSpec attribute(s)); joint quantities are
# compared per joint, the worst joint's value and limit are reported.
_QUANTITY = {
    fci.CARTESIAN_VELOCITY_LIMITS_VIOLATION: (("v", "max_translational_velocity"),
                                              ("omega", "max_rotational_velocity")),
    fci.CARTESIAN_VELOCITY_DISCONTINUITY: (("a", "max_translational_acceleration"),
                                           ("alpha", "max_rotational_acceleration")),
    fci.CARTESIAN_ACCELERATION_DISCONTINUITY: (("j", "max_translational_jerk"),
                                               ("rot_jerk", "max_rotational_jerk")),
    fci.JOINT_VELOCITY_LIMITS_VIOLATION: (("dq", "max_joint_velocity"),),
    fci.JOINT_VELOCITY_DISCONTINUITY: (("ddq", "max_joint_acceleration"),),
    fci.JOINT_ACCELERATION_DISCONTINUITY: (("dddq", "max_joint_jerk"),),
}
_UNITS = {"v": "m/s", "a": "m/s^2", "j": "m/s^3", "omega": "rad/s", "alpha": "rad/s^2",
          "rot_jerk": "rad/s^3", "dq": "rad/s", "ddq": "rad/s^2", "dddq": "rad/s^3",
          "q": "rad"}


@dataclass
class CheckResult:
    """What :func:`check_dmp` predicts.

    Attributes
    ----------
    verdict
        One line: ``"OK: ..."`` or ``"FAIL: ..."``.
    violations
        ``(time s, error name, value, limit)`` per run of consecutive violating samples of one
        error: its start, the run's peak value and the (margin-scaled) limit, SI units (joint
        quantities: the worst joint).
    t, positions, quaternions, joints
        The checked command stream (T,), (T, 3), (T, 4) and its IK joint targets (T, 7).
    rates
        Backward differences of the stream as the FCI forms them: ``v, a, j`` (translational
        norms), ``omega, alpha, rot_jerk`` (rotational norms), each (T,); ``dq, ddq, dddq``
        (T, 7).
    limits
        The margin-scaled :class:`~contact_skills.robot.limits.LimitSpec` applied.
    margin, stiffness, assumption
        The check's settings, ``assumption`` in words.
    robot
        The robot whose limits were applied (a name of
        :data:`~contact_skills.robot.models.ROBOT_MODELS`).
    """

    verdict: str
    violations: list[tuple[float, str, float, float]]
    t: NDArray[np.float64]
    positions: NDArray[np.float64]
    quaternions: NDArray[np.float64]
    joints: NDArray[np.float64]
    rates: dict[str, NDArray[np.float64]]
    limits: fci.LimitSpec
    margin: float
    stiffness: list[float] | None
    assumption: str
    meta: dict[str, Any] = field(default_factory=dict)
    robot: str = "panda"

    @property
    def ok(self) -> bool:
        return not self.violations

    def utilisation(self) -> dict[str, NDArray[np.float64]]:
        """Each quantity over its *unscaled* FCI limit (1 = the robot's limit), per sample
        (joint quantities: the worst joint), for plots."""
        full = fci.LimitSpec.for_robot(self.robot)
        out = {}
        for pairs in _QUANTITY.values():
            for name, attr in pairs:
                lim = np.asarray(getattr(full, attr), float)
                x = np.abs(self.rates[name]) / lim
                out[name] = x.max(axis=1) if x.ndim == 2 else x
        return out

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (no arrays)."""
        return {"verdict": self.verdict, "ok": self.ok, "robot": self.robot,
                "margin": self.margin,
                "stiffness": self.stiffness, "assumption": self.assumption,
                "violations": [list(v) for v in self.violations], **self.meta}


def scaled_spec(margin: float, spec: fci.LimitSpec | None = None) -> fci.LimitSpec:
    """``spec`` (default: the Franka datasheet's) with every velocity, acceleration and jerk limit
    times ``margin`` and the joint ranges shrunk about their middles by the same factor."""
    if not 0 < margin <= 1:
        raise ValueError(f"margin must be in (0, 1], got {margin}")
    s = spec if spec is not None else fci.LimitSpec()
    lo, hi = np.array(s.q_min), np.array(s.q_max)
    mid, half = (lo + hi) / 2, (hi - lo) / 2 * margin
    scaled = {f: margin * getattr(s, f) for f in (
        "max_translational_velocity", "max_translational_acceleration", "max_translational_jerk",
        "max_rotational_velocity", "max_rotational_acceleration", "max_rotational_jerk")}
    scaled.update({f: tuple(margin * np.array(getattr(s, f))) for f in (
        "max_joint_velocity", "max_joint_acceleration", "max_joint_jerk")})
    return replace(s, q_min=tuple(mid - half), q_max=tuple(mid + half), **scaled)


NO_TERMINATION = TerminationRule(position=math.inf, orientation=math.inf, force=math.inf,
                                 moment=math.inf)
"""The check replays the whole reference: no state element terminates it."""


def commanded_poses(reference, stiffness: ArrayLike | None = None,
                    f_ext: str | ArrayLike = "zero",
                    wrench_cutoff: float | None = DEFAULT_WRENCH_CUTOFF,
                    limits: GainLimits = PAPER_LIMITS, toward: ArrayLike | None = None,
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64], str]:
    """The commanded poses ``X_c`` (T, 3), (T, 4) for a reference and the assumption in words.

    ``stiffness=None``: ``X_c = X_d`` (``F_ext = F_d``). Otherwise the execution loop at
    ``K = stiffness`` (inside ``limits``) on a robot that reads ``F_ext`` per ``f_ext`` (module
    docstring); with ``toward``, that stiffness requested from the first cycle on, which the
    loop's gain limiter reaches from ``stiffness`` at the rates of ``limits``.
    """
    p_d = np.asarray(reference.positions, float)
    q_d = np.asarray(reference.quaternions, float)
    if stiffness is None:
        return p_d.copy(), q_d.copy(), "F_ext = F_d (X_c = X_d)"
    n = len(p_d)
    if isinstance(f_ext, str):
        if f_ext != "zero":
            raise ValueError(f"f_ext must be 'zero' or a (T, 6) wrench array, got {f_ext!r}")
        F = np.zeros((n, 6))
        words = "F_ext = 0 (free space), admittance response to F_d"
    else:
        F = np.asarray(f_ext, float)
        if F.ndim != 2 or F.shape[1] != 6 or len(F) < 1:
            raise ValueError(f"f_ext must have shape (T, 6), got {F.shape}")
        words = "F_ext = the given wrench"
        if wrench_cutoff is not None:
            words += f" low-passed at {wrench_cutoff:g} Hz"
        words += ", admittance response to F_ext - F_d"
    robot = ReplayRobot(F, p_d[0], q_d[0], dt=float(reference.t[1] - reference.t[0]))
    ex = Execution(robot, reference, parse_stiffness(stiffness), limits=limits,
                   termination=NO_TERMINATION, wrench_cutoff=wrench_cutoff)
    if toward is not None:
        ex.request_stiffness(parse_stiffness(toward))
    ex.run()
    if ex.reason is not None:
        raise ValueError(f"the check's replay stopped at cycle {ex.k}: {ex.reason}")
    record = ex.record()
    return record.p_c, record.q_c, words


def received_poses(positions: NDArray[np.float64], quaternions: NDArray[np.float64], *,
                   limit_rate: bool = True, cutoff_frequency: float = K_DEFAULT_CUTOFF_FREQUENCY,
                   robot: str = "panda") -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The poses ``robot`` receives for a stream of commands: libfranka's command path (its
    low-pass, then its rate limiter with the robot's libfranka limits;
    :class:`~contact_skills.robot.command_path.CommandPath`) run over the stream from rest at
    its first pose, as the simulated robot and the FR3 backend run it."""
    path = CommandPath(limit_rate, cutoff_frequency, robot=robot)
    path.reset(positions[0], quaternions[0])
    p, q = np.empty_like(positions), np.empty_like(quaternions)
    for k in range(len(positions)):
        path(positions[k], quaternions[k])
        p[k], q[k] = path.p_c, path.q_c
    return p, q


def joint_targets(task: Task, positions: NDArray[np.float64],
                  quaternions: NDArray[np.float64], robot: str = "panda") -> NDArray[np.float64]:
    """IK joint targets (T, 7) along a pose stream in ``task``'s scene with ``robot``'s joint
    ranges, warm started sample to sample from the start pose's solution (module docstring)."""
    from contact_skills.sim.mujoco_panda import SimulatedPanda
    from contact_skills.sim.panda import JOINT_NAMES

    spec, limits = task.build_spec(), robot_model(robot)
    for i, name in enumerate(JOINT_NAMES):  # the task builds the Panda; same chain, own ranges
        spec.joint(name).range = [float(limits.q_min[i]), float(limits.q_max[i])]
    arm = SimulatedPanda(spec, n_substeps=task.n_substeps, robot=robot)
    out = np.empty((len(positions), 7))
    out[0] = arm.solve_ik(positions[0], quaternions[0])
    for k in range(1, len(positions)):
        out[k] = arm.solve_ik(positions[k], quaternions[k], out[k - 1], iters=50, tol=1e-12)
    return out


def _rates(t: NDArray, p: NDArray, q: NDArray, jq: NDArray) -> dict[str, NDArray]:
    """The FCI's backward differences (zero before the first sample: the motion starts at rest)."""
    dt = np.diff(t)[:, None]

    def d(x):
        out = np.zeros_like(x)
        out[1:] = (x[1:] - x[:-1]) / dt
        return out

    w = np.zeros((len(q), 3))
    w[1:] = angular_velocity(q[:-1], q[1:], 1.0) / dt
    v, omega, dq = d(p), w, d(jq)
    a, alpha, ddq = d(v), d(omega), d(dq)
    j, rj, dddq = d(a), d(alpha), d(ddq)
    n = np.linalg.norm
    return {"v": n(v, axis=1), "a": n(a, axis=1), "j": n(j, axis=1),
            "omega": n(omega, axis=1), "alpha": n(alpha, axis=1), "rot_jerk": n(rj, axis=1),
            "dq": dq, "ddq": ddq, "dddq": dddq, "q": jq}


def _value(name: str, k: int, rates: dict, spec: fci.LimitSpec) -> tuple[float, float]:
    """Value and limit of error ``name`` at sample ``k`` (the quantity nearest its limit)."""
    if name == fci.JOINT_POSITION_LIMITS_VIOLATION:
        q = rates["q"][k]
        over = np.maximum(q - np.array(spec.q_max), np.array(spec.q_min) - q)
        i = int(np.argmax(over))
        bound = spec.q_max[i] if q[i] > spec.q_max[i] else spec.q_min[i]
        return float(q[i]), float(bound)
    best = (0.0, 0.0, -np.inf)
    for qty, attr in _QUANTITY.get(name, ()):
        lim = np.asarray(getattr(spec, attr), float)
        x = np.abs(rates[qty][k])
        i = int(np.argmax(x / lim)) if x.ndim else 0
        xv, lv = (float(x[i]), float(lim[i])) if np.ndim(x) else (float(x), float(lim))
        if xv / lv > best[2]:
            best = (xv, lv, xv / lv)
    return best[0], best[1]


def _unit(name: str) -> str:
    if name == fci.JOINT_POSITION_LIMITS_VIOLATION:
        return "rad"
    return _UNITS.get(_QUANTITY.get(name, (("", ""),))[0][0], "")


def check_dmp(dmp: ContactDMP, task: str | Task, stiffness: ArrayLike | None = None, *,
              margin: float = DEFAULT_MARGIN, f_ext: str | ArrayLike = "zero",
              wrench_cutoff: float | None = DEFAULT_WRENCH_CUTOFF, limit_rate: bool = True,
              cutoff_frequency: float = K_DEFAULT_CUTOFF_FREQUENCY,
              robot: str = "panda", toward: ArrayLike | None = None) -> CheckResult:
    """Predict the FCI errors of executing ``dmp`` on ``task`` (module docstring).

    Parameters
    ----------
    dmp
        The DMP; its reference is rolled out at 1 kHz from the demonstrated start.
    task
        Task or task name: the scene whose robot the IK runs on, and the gain limits.
    stiffness
        ``None``: check the reference itself (``F_ext = F_d``). A (6,) ``K = diag(K^p, K^o)`` (or
        ``(K^p, K^o)``): check the admittance response composed into ``X_c``.
    margin
        Fraction of every FCI limit allowed (:func:`scaled_spec`).
    f_ext, wrench_cutoff
        The assumed ``F_ext`` and the low-pass applied to a given one (:func:`commanded_poses`).
    limit_rate, cutoff_frequency
        The robot's command path (:func:`received_poses`; libfranka 0.9.2's defaults): the
        checks apply to what the robot receives.
    robot
        Whose limits apply (module docstring): ``"panda"`` (default) or ``"fr3"``.
    toward
        With ``stiffness``: the stiffness requested from the start, reached from ``stiffness``
        at the task's rate limits (:func:`check_stiffness_range`).
    """
    mod = get_task(task)
    robot_name = robot_model(robot).name  # an unknown robot fails here, before any work
    spec = scaled_spec(margin, fci.LimitSpec.for_robot(robot))
    K = None if stiffness is None else parse_stiffness(stiffness)
    if K is not None and not mod.limits.contains(K):
        raise ValueError(f"stiffness {K.tolist()} is outside the gain limits of {mod.name}")
    if toward is not None and K is None:
        raise ValueError("a stiffness to move toward needs the stiffness it starts from")
    ref = dmp.rollout(dt=fci.DT)
    p, q, words = commanded_poses(ref, K, f_ext, wrench_cutoff, mod.limits, toward)
    if limit_rate or cutoff_frequency < K_MAX_CUTOFF_FREQUENCY:
        p, q = received_poses(p, q, limit_rate=limit_rate, cutoff_frequency=cutoff_frequency,
                              robot=robot)
        words += ("; through libfranka's command path "
                  f"(rate limiter {'on' if limit_rate else 'off'}"
                  f", low-pass {cutoff_frequency:g} Hz)")
    t = np.asarray(ref.t, float)
    try:
        jq = joint_targets(mod, p, q, robot)
    except ValueError as e:
        raise ValueError(f"the reference leaves the arm's reach: {e}") from None
    found = fci.check_trajectory(t, p, q, jq, spec=spec, all_errors=True)
    rates = _rates(t, p, q, jq)
    violations = []
    by_name: dict[str, list[int]] = {}
    for k, name in found:
        if name != fci.CARTESIAN_INVALID_FRAME:
            by_name.setdefault(name, []).append(k)
        else:
            violations.append((float(t[k]), name, float(np.linalg.norm(q[k])), 1.0))
    for name, ks in by_name.items():
        ks_arr = np.array(ks)
        starts = np.flatnonzero(np.diff(ks_arr, prepend=-2) > 1)
        ends = np.append(starts[1:], len(ks_arr))
        for s, e in zip(starts, ends, strict=True):
            vals = [_value(name, int(k), rates, spec) for k in ks_arr[s:e]]
            peak = max(vals, key=lambda vl: vl[0] / vl[1] if vl[1] else vl[0])
            violations.append((float(t[ks_arr[s]]), name, peak[0], peak[1]))
    violations.sort(key=lambda v: (v[0], fci.ERROR_NAMES.index(v[1])))
    k_label = "" if K is None else f" at K = {_k_label(K)}"
    if toward is not None:
        k_label += f" moving toward {_k_label(parse_stiffness(toward))}"
    if not violations:
        verdict = (f"OK: no {robot_name} FCI limit above {margin:.0%} of its "
                   f"value{k_label} "
                   f"({len(t)} samples, {t[-1]:.2f} s; {words})")
    else:
        t0, name, val, lim = violations[0]
        kinds = sorted({v[1] for v in violations}, key=fci.ERROR_NAMES.index)
        verdict = (f"FAIL: {len(violations)} predicted violation(s) of {len(kinds)} kind(s) of "
                   f"{robot_name} FCI limits{k_label}, "
                   f"first {name} at {t0:.3f} s ({val:.4g} > {lim:.4g} {_unit(name)}, "
                   f"{margin:.0%} of the limit; {words})")
    return CheckResult(verdict=verdict, violations=violations, t=t, positions=p, quaternions=q,
                       joints=jq, rates=rates, limits=spec, margin=float(margin),
                       stiffness=None if K is None else K.tolist(), assumption=words,
                       meta={"task": mod.name, "n_basis": int(dmp.n_basis)}, robot=robot)


def check_stiffness_range(dmp: ContactDMP, task: str | Task, stiffness: ArrayLike,
                          **kwargs: Any) -> list[CheckResult]:
    """The check (:func:`check_dmp`, ``kwargs`` as there) at every stiffness a policy could set
    during the motion, not only at its start: at ``stiffness`` itself, then from it toward each
    corner of the task's gain range (``K^p`` and ``K^o`` each at its lower or upper limit),
    requested from the first cycle. The gain limiter moves the stiffness there at its fastest
    rate, so these are the extreme schedules a policy (or a training's exploration) can
    produce; with ``F_ext = 0`` a lower stiffness lets ``F_d`` drive a larger and faster
    admittance motion, and a motion a policy may reach in the middle of an episode is checked
    before the first command. Returns the five results, the start's first; a corner whose
    reference leaves the arm's reach is a ``ValueError`` naming it."""
    mod = get_task(task)
    lim = mod.limits
    results = [check_dmp(dmp, mod, stiffness, **kwargs)]
    for kp in (lim.kp_min, lim.kp_max):
        for ko in (lim.ko_min, lim.ko_max):
            try:
                results.append(check_dmp(dmp, mod, stiffness, toward=(kp, ko), **kwargs))
            except ValueError as e:
                raise ValueError(f"toward K = ({kp:g} N/m, {ko:g} Nm/rad): {e}") from None
    return results


def _k_label(K: NDArray) -> str:
    if np.all(K[:3] == K[0]) and np.all(K[3:] == K[3]):
        return f"({K[0]:g} N/m, {K[3]:g} Nm/rad)"
    return "(" + ", ".join(f"{k:g}" for k in K) + ")"
