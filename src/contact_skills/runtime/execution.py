"""The 1 kHz execution loop: reference + admittance controller + robot + stiffness source.

Every control cycle ``k`` (``dt = 1 ms``), as on the paper's set-up (Fig. 2):

1. read the robot's state measured at the start of the cycle: TCP pose ``x`` and F/T wrench
   ``F_ext`` (TCP frame, as the sensor delivers it) and pass the wrench through the controller's
   low-pass (:class:`~contact_skills.control.filters.WrenchLowPass`, a declared knob; ``None`` is
   off), whose output feeds only the admittance;
2. **termination** (paper Sec. V): if any element of the measured state ``[x^p, q, F_ext]`` (the
   wrench as the sensor delivers it, not the controller's filtered copy) deviates from the
   reference ``[x^p_d, q_d, F_d]`` of cycle ``k`` by more than its ``e_term`` (per position axis,
   the orientation error ``e^o`` of eq. 30, per force and per moment axis), the episode ends as
   ``terminated``;
3. move the stiffness toward the stiffness source's latest request through the
   :class:`~contact_skills.control.gains.GainLimiter` (range and per-cycle rate limits; ``D`` is
   re-derived by eq. 11), then step the
   :class:`~contact_skills.control.admittance.AdmittanceController` (eq. 1) with
   ``F_ext - F_d`` and compose the command ``X_c = X_d X_e`` (eq. 10);
4. send ``X_c`` to the robot, which runs the cycle; if the robot stops with an error (an FCI limit
   or a reflex), the episode ends as ``error``.

After the last reference sample the episode is ``finished``. The outcome categories are the
paper's (``finished``, ``terminated``, ``error``); whether a finished episode *succeeded* is the
task's judgement (e.g. insertion depth), made on the :class:`EpisodeRecord`.

Who owns what
-------------
The controller state has one owner each: the admittance controller's deviation and gains, the
gain limiter's stiffness, and the filter's output live in those objects. Steps 1 to 3 and the
recording run in one compiled call per cycle (:func:`_cycle`) that works in place on the objects'
arrays, so the loop costs one dispatch per cycle; the robot is driven only through its
:class:`~contact_skills.robot.interface.Robot` interface. The pre-flight check
(:mod:`contact_skills.runtime.check`) runs this same class on a robot that replays a wrench, so its
commanded poses are the loop's. The robot must already be at the reference's start pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from itertools import pairwise
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_skills.control.admittance import (
    DEFAULT_M,
    AdmittanceController,
    admittance_update_kernel,
    set_stiffness_kernel,
)
from contact_skills.control.filters import DEFAULT_WRENCH_CUTOFF, WrenchLowPass, lowpass_kernel
from contact_skills.control.gains import PAPER_LIMITS, GainLimiter, GainLimits, limit_gains_kernel
from contact_skills.core.kernels import jit, qconj, qmul
from contact_skills.dmp import Reference
from contact_skills.robot.interface import Robot

if TYPE_CHECKING:
    from contact_skills.runtime.stiffness import StiffnessSource

__all__ = ["STATE_ELEMENTS", "EpisodeRecord", "Execution", "Outcome", "TerminationRule",
           "run_episode"]


class Outcome(str, Enum):
    """The paper's episode categories (Sec. V, the completion term kappa of the reward)."""

    FINISHED = "finished"
    TERMINATED = "terminated"
    ERROR = "error"


STATE_ELEMENTS = ("x", "y", "z", "e_o", "Fx", "Fy", "Fz", "Mx", "My", "Mz")
"""Names of the state elements the termination rule watches, in check order."""


@dataclass(frozen=True)
class TerminationRule:
    """``e_term`` of the paper: the largest allowed deviation of each state element.

    Defaults are the paper's: 0.01 m per position axis, 0.1 rad orientation error (eq. 30), 3 N
    per force axis, 1 Nm per moment axis. A task may widen one (a demonstration's own force
    spread can exceed 3 N); ``math.inf`` disables an element.
    """

    position: float = 0.01
    orientation: float = 0.1
    force: float = 3.0
    moment: float = 1.0

    def as_array(self) -> NDArray[np.float64]:
        """The ten per-element thresholds in :data:`STATE_ELEMENTS` order."""
        return np.array([self.position] * 3 + [self.orientation] + [self.force] * 3
                        + [self.moment] * 3)


def _offsets(*sizes: int) -> tuple[int, ...]:
    """Start offsets of consecutive fields of the given sizes, then the total size."""
    out, at = [], 0
    for n in sizes:
        out.append(at)
        at += n
    return (*out, at)


# Packed per-cycle buffers, so that the compiled call per cycle takes few arguments (numba's
# dispatch costs about as much per array argument as a few lines of the arithmetic here).
# Reference rows: x_d, q_d, F_d. Record rows: p, q, wrench, K, p_c, q_c.
_R_P, _R_Q, _R_W, _R_N = _offsets(3, 4, 6)
_C_P, _C_Q, _C_W, _C_K, _C_PC, _C_QC, _C_N = _offsets(3, 4, 6, 6, 3, 4)
# The loop's own vector: requested K, e_term, the command p_c, q_c, zeta, dt.
_V_KT, _V_E, _V_PC, _V_QC, _V_ZETA, _V_DT, _V_N = _offsets(6, 10, 3, 4, 1, 1)


@jit
def _exceeded(p, q, w, p_d, q_d, w_d, e_term) -> int:
    """Index + 1 of the first state element beyond its threshold, or 0."""
    for i in range(3):
        if not abs(p[i] - p_d[i]) <= e_term[i]:  # NaN counts as exceeded
            return i + 1
    dq = qmul(q, qconj(q_d))
    n = math.sqrt(dq[1] * dq[1] + dq[2] * dq[2] + dq[3] * dq[3])
    if not 2.0 * math.atan2(n, dq[0]) <= e_term[3]:  # eq. 30
        return 4
    for i in range(6):
        if not abs(w[i] - w_d[i]) <= e_term[4 + i]:
            return 5 + i
    return 0


@jit
def _cycle(k, p, q, w, ref, rec, v, state, gains, limiter, wrench_filter) -> int:
    """Steps 1 to 3 of cycle ``k`` in place, and its record row.

    ``state`` and ``gains`` are the admittance controller's arrays, ``limiter`` the gain
    limiter's (rows ``K``, lower, upper, max step), ``wrench_filter`` the low-pass's
    (``[a, y]``); ``ref``, ``rec`` and ``v`` are laid out as the ``_R_*``, ``_C_*`` and ``_V_*``
    offsets say. Returns 0 (command in ``v[_V_PC:_V_ZETA]``), ``-1`` (non-finite wrench) or the
    1-based index of the state element that terminated the episode.
    """
    r = rec[k]
    r[_C_P:_C_Q] = p
    r[_C_Q:_C_W] = q
    r[_C_W:_C_K] = w
    K = limiter[0]
    lowpass_kernel(wrench_filter, w)
    wf = wrench_filter[1:7]
    x = ref[k]
    ref_p, ref_q, ref_w = x[_R_P:_R_Q], x[_R_Q:_R_W], x[_R_W:_R_N]
    hit = _exceeded(p, q, w, ref_p, ref_q, ref_w, v[_V_E:_V_PC])  # the measured state
    if hit:
        r[_C_K:_C_PC] = K
        r[_C_PC:_C_N] = v[_V_PC:_V_ZETA]  # the command still in force
        return hit
    K_target = v[_V_KT:_V_E]
    changed = False
    for i in range(6):
        if K[i] != K_target[i]:
            changed = True
    zeta, dt = v[_V_ZETA], v[_V_DT]
    if changed:
        limit_gains_kernel(K, K_target, limiter[1], limiter[2], limiter[3], K)
        set_stiffness_kernel(gains, K, zeta, dt)
    r[_C_K:_C_PC] = K
    ok, pc, qc = admittance_update_kernel(state, gains, wf, ref_w, ref_p, ref_q, dt)
    if not ok:
        return -1
    v[_V_PC:_V_QC] = pc
    v[_V_QC:_V_ZETA] = qc
    r[_C_PC:_C_QC] = pc
    r[_C_QC:_C_N] = qc
    return 0


@dataclass
class EpisodeRecord:
    """What one execution did, cycle by cycle, and how it ended.

    Arrays have one row per executed cycle (``n``): measured TCP pose ``p`` (n, 3), ``q`` (n, 4)
    and wrench (n, 6), the stiffness ``K`` in force during the cycle (n, 6) and the commanded pose
    ``p_c`` (n, 3), ``q_c`` (n, 4); ``t`` (n,) is the reference time. ``outcome`` is an
    :class:`Outcome`; ``reason`` names the state element (terminated) or the libfranka error
    (error); ``meta`` is free-form (task, seed, offset, success...).
    """

    t: NDArray[np.float64]
    p: NDArray[np.float64]
    q: NDArray[np.float64]
    wrench: NDArray[np.float64]
    K: NDArray[np.float64]
    p_c: NDArray[np.float64]
    q_c: NDArray[np.float64]
    outcome: Outcome
    reason: str | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    ARRAYS = ("t", "p", "q", "wrench", "K", "p_c", "q_c")

    def arrays(self) -> dict[str, NDArray[np.float64]]:
        """The per-cycle arrays by name (for the store)."""
        return {name: getattr(self, name) for name in self.ARRAYS}

    def __len__(self) -> int:
        return int(self.t.shape[0])


class Execution:
    """One episode of a reference on a robot under admittance control, steppable in chunks.

    Parameters
    ----------
    robot
        Any :class:`~contact_skills.robot.interface.Robot`, already at the reference's start pose
        and at rest.
    reference
        The DMP rollout ``(x_d, q_d, F_d)`` at the robot's control period.
    K0
        Initial stiffness (6,), applied without rate limit (must be inside ``limits``).
    M, zeta
        Admittance mass/inertia (paper: 5 kg, 0.02 kg m^2) and damping ratio (paper: 1).
    limits
        Stiffness range and per-cycle rate limits (paper's by default).
    termination
        The ``e_term`` thresholds.
    wrench_cutoff
        Cut-off (Hz) of the controller's wrench low-pass; ``None``: off.

    Attributes
    ----------
    controller, limiter, wrench_filter
        The :class:`~contact_skills.control.admittance.AdmittanceController`, its
        :class:`~contact_skills.control.gains.GainLimiter` and the
        :class:`~contact_skills.control.filters.WrenchLowPass` the loop steps.

    Use :meth:`run` to advance up to ``n`` cycles with the requested stiffness (the RL environment
    calls it once per policy step), :meth:`run_with` to run to the end under a stiffness source.

    The loop keeps the robot's clock (``RobotState.time``). A real host can miss cycles (a
    policy's forward pass, a garbage collection): the robot then extrapolates the missing
    commands itself and the state read next is that many cycles later. The cycles it ran so are
    stepped here too, their commands not sent, so that the next command is the one for the
    robot's time, continuous with the extrapolation, as libfranka's examples advance their
    trajectories by each state's ``period``. Stepped one cycle behind instead, the reference
    would lag the robot's extrapolation by a cycle: a velocity step of one cycle's motion, which
    the robot refuses as a discontinuity. The simulated robot never misses a cycle. The record
    keeps every cycle, the missed ones with the state measured before them.
    """

    def __init__(self, robot: Robot, reference: Reference, K0: ArrayLike, *,
                 M: ArrayLike = DEFAULT_M, zeta: float = 1.0,
                 limits: GainLimits = PAPER_LIMITS,
                 termination: TerminationRule = TerminationRule(),
                 wrench_cutoff: float | None = DEFAULT_WRENCH_CUTOFF) -> None:
        self.robot = robot
        self.reference = reference
        self.dt = float(robot.dt)
        if len(reference) < 2:
            raise ValueError("the reference needs at least two samples")
        steps = np.diff(np.asarray(reference.t, dtype=float))
        if np.max(np.abs(steps - self.dt)) > 1e-9:
            raise ValueError(f"the reference must be sampled every {self.dt} s (the robot's "
                             "period); its steps range over "
                             f"{steps.min():.6g}..{steps.max():.6g} s")
        self.limits = limits
        self.termination = termination
        K0 = np.array(K0, dtype=float).reshape(6)
        if not limits.contains(K0):
            raise ValueError(f"initial stiffness {K0.tolist()} is outside the gain limits")
        # the discretisation's stability only degrades as K grows: if the stiffest K the limiter
        # allows is admissible, every K the loop can slew to is (so the loop need not check)
        try:
            AdmittanceController(M=M, K=limits.upper, zeta=zeta, dt=self.dt)
        except ValueError:
            raise ValueError(f"the gain limits' upper stiffness {limits.upper.tolist()} is "
                             f"unstable with M={np.asarray(M, float).tolist()} at "
                             f"dt={self.dt}") from None
        self.limiter = GainLimiter(limits, K0)
        self.controller = AdmittanceController(M=M, K=K0, zeta=zeta, dt=self.dt,
                                               limiter=self.limiter)
        n = len(reference)
        self._ref = np.empty((n, _R_N))
        self._ref[:, _R_P:_R_Q] = reference.positions
        self._ref[:, _R_Q:_R_W] = reference.quaternions
        self._ref[:, _R_W:_R_N] = reference.wrenches
        self._rec = np.zeros((n, _C_N))
        start = robot.read_state()
        self.wrench_filter = WrenchLowPass(wrench_cutoff, self.dt, start.wrench)
        v = self._v = np.zeros(_V_N)
        v[_V_KT:_V_E] = K0
        v[_V_E:_V_PC] = termination.as_array()
        v[_V_PC:_V_QC], v[_V_QC:_V_ZETA] = start.p, start.q
        v[_V_ZETA], v[_V_DT] = self.controller.zeta, self.dt
        self.k = 0
        self._behind = 0  # reference cycles to catch up with the robot's clock
        self._t_last: float | None = None  # robot time of the last state read in the motion
        self.outcome: Outcome | None = None
        self.reason: str | None = None

    @property
    def done(self) -> bool:
        return self.outcome is not None

    @property
    def wrench_cutoff(self) -> float | None:
        return self.wrench_filter.cutoff

    @property
    def K(self) -> NDArray[np.float64]:
        """The stiffness in force (6,) (read-only view, updated in place every cycle)."""
        view = self.limiter.buffer[0].view()
        view.flags.writeable = False
        return view

    @property
    def K_target(self) -> NDArray[np.float64]:
        """The latest requested stiffness (6,) (read-only view); see :meth:`request_stiffness`."""
        view = self._v[_V_KT:_V_E].view()
        view.flags.writeable = False
        return view

    def request_stiffness(self, K: ArrayLike) -> None:
        """Set the stiffness the gain limiter moves toward from the next cycle on."""
        K = np.asarray(K, float).reshape(6)
        if not np.all(np.isfinite(K)):
            raise ValueError(f"requested stiffness must be finite, got {K.tolist()}")
        self._v[_V_KT:_V_E] = K

    def run(self, n: int | None = None) -> Outcome | None:
        """Advance up to ``n`` cycles (default: to the end); returns the outcome once done."""
        if self.done:
            return self.outcome
        robot = self.robot
        state = robot.read_state()
        total = len(self.reference)
        stop = total if n is None else min(total, self.k + int(n))
        ref, rec, v = self._ref, self._rec, self._v
        ctrl_state, gains = self.controller.buffers
        limiter, wrench_filter = self.limiter.buffer, self.wrench_filter.state
        p_c, q_c = v[_V_PC:_V_QC], v[_V_QC:_V_ZETA]
        k, behind, t_last, dt = self.k, self._behind, self._t_last, self.dt
        while k < stop:
            code = _cycle(k, state.p, state.q, state.wrench, ref, rec, v, ctrl_state, gains,
                          limiter, wrench_filter)
            k += 1
            if code != 0:
                self.k = k
                if code < 0:
                    return self._end(Outcome.ERROR, "non_finite_wrench")
                return self._end(Outcome.TERMINATED, STATE_ELEMENTS[code - 1])
            if behind > 0:  # a cycle the robot ran on its own extrapolation (class docstring)
                behind -= 1
                continue
            robot.command(p_c, q_c)
            state = robot.read_state()
            if state.error is not None:
                self.k = k
                return self._end(Outcome.ERROR, state.error)
            if t_last is not None:
                behind = round((state.time - t_last) / dt) - 1
            t_last = state.time
        self.k, self._behind, self._t_last = k, behind, t_last
        if k == total:
            return self._end(Outcome.FINISHED, None)
        return None

    def run_with(self, source: StiffnessSource) -> Outcome:
        """Run to the end, asking ``source`` for the stiffness every ``source.period`` cycles
        (once, at the start, for a source without a period)."""
        while not self.done:
            self.request_stiffness(source.request(self))
            self.run(source.period)
        return self.outcome  # type: ignore[return-value]

    def _end(self, outcome: Outcome, reason: str | None) -> Outcome:
        self.outcome, self.reason = outcome, reason
        return outcome

    def record(self, **meta: Any) -> EpisodeRecord:
        """The cycles executed so far (copies), with the outcome (``None`` while running)."""
        n = self.k
        bounds = (_C_P, _C_Q, _C_W, _C_K, _C_PC, _C_QC, _C_N)
        p, q, w, K, pc, qc = (self._rec[:n, a:b].copy() for a, b in pairwise(bounds))
        return EpisodeRecord(t=np.asarray(self.reference.t[:n]).copy(), p=p, q=q, wrench=w, K=K,
                             p_c=pc, q_c=qc, outcome=self.outcome, reason=self.reason,
                             meta=dict(meta))


def run_episode(robot: Robot, reference: Reference, K: ArrayLike, **kwargs: Any) -> EpisodeRecord:
    """Execute ``reference`` at a fixed stiffness ``K`` (6,) to its end; see :class:`Execution`."""
    ex = Execution(robot, reference, K, **kwargs)
    ex.run()
    return ex.record()
