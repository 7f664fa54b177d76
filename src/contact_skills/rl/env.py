"""Gymnasium environment: one trial of a contact task per episode, the policy sets the stiffness.

State and action (paper eqs. 27-28)
-----------------------------------
``s = [x^p, q, F_ext]``: TCP position (3, m, base frame), orientation (4, scalar first) and the
measured F/T wrench (6, N and Nm, TCP frame), 13 ``float32`` values; ``extra_observations`` may
append ``"phase"`` (1: elapsed fraction of the reference, 0 to 1) and/or ``"errors"`` (10: the
state elements' deviations from the reference in
:data:`~contact_skills.runtime.execution.STATE_ELEMENTS`
order, ``e^o`` by eq. 30). The wrench is the raw sensor reading, clipped to the range of the
paper's SCHUNK Axia80 (M20: 500 N in x, y, 900 N in z, 20 Nm), where a real sensor saturates.

``a in [-1, 1]^6`` maps affinely onto ``K = diag(K^p, K^o)`` over the task's gain range (its
``limits``, by default the paper's ``K^p in [20, 2000]^3`` N/m, ``K^o in [1, 40]^3`` Nm/rad):
``-1`` is the lower, ``+1`` the upper bound. The stiffness is requested from the execution loop,
whose gain limiter applies the range and the per-cycle rate limit (and re-derives the damping,
eq. 11) every 1 ms cycle. The same observation and action mapping drive a trained policy in
:class:`contact_skills.rl.policy.PolicyStiffness`.

Policy period (default 100 control cycles = 100 ms, 10 Hz)
-----------------------------------------------------------
The paper reports 40k training steps in about 2 h including resets on the real robot. At 10 Hz
those steps are 4,000 s (67 min) of motion, which with the strip's resets fits 2 h; at 50 Hz they
would be 800 s, and most of the 2 h would have to be resets. So the paper's policy most likely
acted at about 10 Hz, and that is the default. A 100 ms step still sees the contact dynamics: the
admittance's fastest natural periods are ``2 pi / sqrt(40 / 0.02)`` = 140 ms (rotation,
``K^o = 40``) and 314 ms (translation, ``K^p = 2000``, 5 kg), and the gain limiter moves K at
most 40 N/m per 1 ms cycle in between. It also matters for learning: 40k steps are about 270
strip episodes at 10 Hz but only about 55 at 50 Hz. (The measured comparison of the two rates is
in the report, not here, where it would go stale.)

Rate limit per control cycle (default) or per policy step
---------------------------------------------------------
The paper states ``|K^p_{t+1} - K^p_t| < 40``, ``|K^o_{t+1} - K^o_t| < 1`` "in the admittance
controller", whose index ``t`` is the 1 kHz control step of eq. 1: ``rate_limit="cycle"`` (the
default) leaves it to the execution loop's gain limiter, per 1 ms cycle, so the whole range is
crossed in 50 ms and the limit only smooths the policy's steps into ramps. ``rate_limit="policy"``
reads it per policy step instead: the environment clips each request to within 40 N/m (1 Nm/rad)
of the stiffness in force, so consecutive policy steps differ by at most that (the range then
takes 50 policy steps, 5 s at 10 Hz); the limiter still applies per cycle, and reaches the
clipped request in the first cycle of the step.

Reward and episode end
----------------------
The reward of a step is the paper's (eq. 29, :func:`contact_skills.rl.reward.reward`) at the state
the step ends in (the observation returned) against the reference sample that state is compared
with by the termination rule, plus ``kappa`` (eq. 31) on the last step. Not an average over the
step's cycles: eq. 29 is a function of one state, the one the agent observes and the termination
rule judges; averaging would blur the terminal state. Every outcome (finished, terminated, error)
ends the episode with ``terminated=True``; ``truncated`` is never set, the reference has a fixed
length. The last step's ``info`` has ``is_success`` (the task's judgement), ``outcome``,
``reason`` and the judgement's other entries.

Trials
------
Episode ``i`` after ``reset(seed=s)`` (or of an environment made with ``seed=s``) is trial
``first_trial + i * trial_stride`` of :func:`contact_skills.runtime.trials.trial_rng`: the same
sample, robot, start pose and reference as :func:`contact_skills.runtime.trials.run_trial` with
``(s, trial)`` (``reset(options={"trial": n})`` picks trial ``n``). Each episode builds its scene
and rolls out its DMP anew (both are cheap next to the episode).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_skills.control.filters import DEFAULT_WRENCH_CUTOFF
from contact_skills.control.gains import PAPER_LIMITS, GainLimits
from contact_skills.core.spatial import orientation_error
from contact_skills.dmp import ContactDMP
from contact_skills.rl.reward import (
    COMPLETIONS,
    PAPER_REWARD,
    REWARD_SCALES,
    RewardParams,
    reward,
    scaled_to_termination,
)
from contact_skills.runtime.episode import EpisodeSpec
from contact_skills.runtime.execution import Execution, Outcome
from contact_skills.runtime.sim_rig import SimRig, Trial
from contact_skills.runtime.stiffness import FixedStiffness
from contact_skills.runtime.task import Task, get_task

__all__ = ["DEFAULT_N_BASIS", "DEFAULT_POLICY_PERIOD", "ContactSkillEnv", "SkillEnv",
           "action_to_stiffness",
           "default_dmp", "observation_bounds", "observe", "requested_stiffness", "resolve_dmp",
           "stiffness_to_action"]

DEFAULT_N_BASIS = {"adhesive-strip": 500, "peg-in-hole": 100}
"""Basis functions of the default DMP per task: the paper's 500 for the strip (Sec. VI-C) and its
best peg-in-hole setting, 100 (Table I)."""
DEFAULT_POLICY_PERIOD = 100
"""Control cycles (1 ms) per policy step: 10 Hz (module docstring)."""
EXTRA_OBSERVATIONS = {"phase": 1, "errors": 10}
"""Optional observation parts and their sizes (module docstring)."""
SENSOR_RANGE = np.array([500.0, 500.0, 900.0, 20.0, 20.0, 20.0])
"""Measuring range of the SCHUNK Axia80-M20 (N, Nm): where the observed wrench saturates."""
POSITION_RANGE = 2.0
"""Bound (m) on the observed TCP position per axis: beyond the Panda's 0.855 m reach."""


def _cache_dir(cache_dir: str | Path | None) -> Path:
    """``cache_dir``, else ``$CONTACT_SKILLS_CACHE``, else ``~/.cache/contact-skills``, else a
    directory in the system's temp dir (when the home is not writable)."""
    if cache_dir is not None:
        return Path(cache_dir)
    if "CONTACT_SKILLS_CACHE" in os.environ:
        return Path(os.environ["CONTACT_SKILLS_CACHE"])
    home = Path.home() / ".cache" / "contact-skills"
    try:
        home.mkdir(parents=True, exist_ok=True)
        if os.access(home, os.W_OK):
            return home
    except OSError:
        pass
    return Path(tempfile.gettempdir()) / "contact-skills-cache"


def default_dmp(task: str | Task, n_basis: int | None = None, *, seed: int = 0,
                cache_dir: str | Path | None = None) -> ContactDMP:
    """A DMP fit to the task's own simulated demonstration
    (:func:`contact_skills.tasks.demos.make_demonstration` with ``seed``), cached as a DMP file
    (:func:`contact_skills.storage.persistence.save_dmp`).

    ``n_basis`` defaults to :data:`DEFAULT_N_BASIS`. The cache file is keyed by the task, the
    basis count, the demonstration seed and a hash of the task's parameters, waypoints and
    teacher (a changed scene makes a new demonstration).
    """
    from contact_skills.storage.persistence import load_dmp, save_dmp

    task = get_task(task)
    if n_basis is None:
        if task.name not in DEFAULT_N_BASIS:
            raise ValueError(f"no default basis count for task {task.name!r}; pass n_basis")
        n_basis = DEFAULT_N_BASIS[task.name]
    key = hashlib.sha1(repr((task.params, task.demonstration_waypoints(), task.teacher_arm)
                            ).encode()).hexdigest()[:12]
    path = _cache_dir(cache_dir) / f"dmp-{task.name}-{n_basis}-seed{seed}-{key}.npz"
    if path.exists():
        return load_dmp(path)
    from contact_skills.tasks.demos import make_demonstration

    dmp = ContactDMP.fit(make_demonstration(task, seed), n_basis)
    save_dmp(path, dmp)
    return dmp


def resolve_dmp(dmp: ContactDMP | int | str | None, task: str | Task, *,
                db: str | Path | None = None, n_basis: int | None = None,
                cache_dir: str | Path | None = None) -> ContactDMP:
    """A :class:`ContactDMP` from an object, a store id (``db`` the database path; default
    :data:`contact_skills.storage.store.DEFAULT_DB`) or ``None`` (the task's
    :func:`default_dmp`)."""
    if isinstance(dmp, ContactDMP):
        return dmp
    if dmp is None:
        return default_dmp(task, n_basis, cache_dir=cache_dir)
    try:
        dmp_id = int(dmp)
    except (TypeError, ValueError):
        raise ValueError(f"dmp must be a ContactDMP, a store id or None, got {dmp!r}") from None
    from contact_skills.storage.store import DEFAULT_DB, Store

    with Store(DEFAULT_DB if db is None else db, create=False) as store:
        return store.get_dmp(dmp_id)


def observation_bounds(extra_observations: Sequence[str] = ()) -> tuple[NDArray, NDArray]:
    """Lower and upper bounds (float32) of the observation with ``extra_observations``."""
    unknown = set(extra_observations) - set(EXTRA_OBSERVATIONS)
    if unknown:
        raise ValueError(f"unknown extra observations {sorted(unknown)}; "
                         f"known: {', '.join(EXTRA_OBSERVATIONS)}")
    high = np.concatenate([[POSITION_RANGE] * 3, [1.0] * 4, SENSOR_RANGE])
    if "phase" in extra_observations:
        high = np.concatenate([high, [1.0]])
    if "errors" in extra_observations:
        high = np.concatenate([high, [2 * POSITION_RANGE] * 3, [2 * np.pi], 2 * SENSOR_RANGE])
    low = -high
    if "phase" in extra_observations:
        low[13] = 0.0
    return low.astype(np.float32), high.astype(np.float32)


def observe(ex: Execution, extra_observations: Sequence[str], low: NDArray, high: NDArray
            ) -> tuple[NDArray[np.float32], tuple[NDArray, NDArray, NDArray], int]:
    """The observation of an execution's current state, the raw state ``(p, q, wrench)`` and the
    reference index it is compared with (the cycle it starts; the failing cycle of a
    termination; the last sample once finished)."""
    state = ex.robot.read_state()
    k = ex.k - 1 if ex.outcome is Outcome.TERMINATED else min(ex.k, len(ex.reference) - 1)
    p, q, w = state.p.copy(), state.q.copy(), state.wrench.copy()
    parts = [p, q, w]
    if "phase" in extra_observations:
        parts.append([k / (len(ex.reference) - 1)])
    if "errors" in extra_observations:
        ref = ex.reference
        parts += [p - ref.positions[k], [orientation_error(q, ref.quaternions[k])],
                  w - ref.wrenches[k]]
    obs = np.nan_to_num(np.concatenate(parts), nan=0.0, posinf=0.0, neginf=0.0)
    obs = np.clip(obs, low, high)
    return obs.astype(np.float32), (p, q, w), k


def action_to_stiffness(action: ArrayLike, limits: GainLimits = PAPER_LIMITS) -> NDArray:
    """``K`` (6,) for an action in ``[-1, 1]^6`` (clipped): affine onto the gain range."""
    a = np.clip(np.asarray(action, dtype=float).reshape(6), -1.0, 1.0)
    return limits.lower + 0.5 * (a + 1.0) * (limits.upper - limits.lower)


def stiffness_to_action(K: ArrayLike, limits: GainLimits = PAPER_LIMITS) -> NDArray:
    """The action (6,) that requests stiffness ``K``: inverse of :func:`action_to_stiffness`."""
    K = np.asarray(K, dtype=float).reshape(6)
    return 2.0 * (K - limits.lower) / (limits.upper - limits.lower) - 1.0


def requested_stiffness(action: ArrayLike, ex: Execution, rate_limit: str) -> NDArray:
    """The stiffness an action requests from ``ex``: :func:`action_to_stiffness` over the
    execution's gain limits, clipped to one rate-limit step from the stiffness in force when the
    rate limit applies per policy step (module docstring)."""
    K = action_to_stiffness(action, ex.limits)
    if rate_limit == "policy":
        step = ex.limits.max_step
        K = np.clip(K, ex.K - step, ex.K + step)
    return K


class SkillEnv(gym.Env):
    """What every environment of a skill shares, simulated or on a real robot: the state, action,
    reward and episode end of the paper (module docstring), one policy step at a time on an
    :class:`~contact_skills.runtime.execution.Execution` a subclass starts.

    A subclass implements :meth:`_begin` (start an episode: the robot at the start, the DMP
    rolled out from there, its execution; the reset's ``info``) and :meth:`_judge` (the ended
    episode's ``outcome``, ``reason``, ``is_success`` and anything else for the last step's
    ``info``): :class:`ContactSkillEnv` (a simulated trial) and
    :class:`contact_skills.hardware.training.RobotSkillEnv` (an episode on a real Franka).

    Parameters
    ----------
    task
        The task: its gain range and rate limits (the action maps onto the range) and its
        termination rule (for ``reward_scale``).
    K0
        Stiffness at the start of an episode (default: the task's); the first action is
        requested before the first cycle.
    policy_period, rate_limit, wrench_cutoff, extra_observations, reward_params, reward_scale,
    completion
        As :class:`ContactSkillEnv`.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, task: Task, K0: ArrayLike | None = None, *,
                 policy_period: int = DEFAULT_POLICY_PERIOD, rate_limit: str = "cycle",
                 wrench_cutoff: float | None = DEFAULT_WRENCH_CUTOFF,
                 extra_observations: Sequence[str] = (),
                 reward_params: RewardParams = PAPER_REWARD,
                 reward_scale: str = "paper", completion: str = "paper") -> None:
        if int(policy_period) < 1:
            raise ValueError(f"policy_period must be at least 1 control cycle, got {policy_period}")
        self.policy_period = int(policy_period)
        if rate_limit not in ("cycle", "policy"):
            raise ValueError(f"rate_limit must be 'cycle' or 'policy', got {rate_limit!r}")
        self.rate_limit = rate_limit
        self.limits: GainLimits = task.limits
        self.wrench_cutoff = wrench_cutoff
        self.K0 = np.asarray(task.stiffness if K0 is None else K0, dtype=float).reshape(6)
        low, high = observation_bounds(extra_observations)
        self.extra_observations = tuple(extra_observations)
        if reward_scale not in REWARD_SCALES:
            raise ValueError(f"reward_scale must be one of {', '.join(REWARD_SCALES)}, got "
                             f"{reward_scale!r}")
        self.reward_params = (scaled_to_termination(task.termination, reward_params)
                              if reward_scale == "termination" else reward_params)
        if completion not in COMPLETIONS:
            raise ValueError(f"completion must be one of {', '.join(COMPLETIONS)}, got "
                             f"{completion!r}")
        self.completion = completion
        self.execution: Execution | None = None
        """The running (or last) episode's execution."""
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (6,), dtype=np.float32)

    # --- what a subclass supplies ----------------------------------------------------------

    def _begin(self, seed: int | None, options: dict[str, Any] | None
               ) -> tuple[Execution, dict[str, Any]]:
        """Start an episode: its execution (the robot at the start, at rest) and the reset's
        ``info``."""
        raise NotImplementedError

    def _judge(self) -> dict[str, Any]:
        """The ended episode's entries of the last step's ``info``: ``outcome``, ``reason``,
        ``is_success`` and any others."""
        raise NotImplementedError

    # --- gymnasium API ---------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start the next episode (:meth:`_begin`); returns ``(obs, info)``."""
        super().reset(seed=seed)
        self.execution, info = self._begin(seed, options)
        return self._observe()[0], info

    def step(self, action: ArrayLike):
        """Request the action's stiffness and run ``policy_period`` cycles."""
        ex = self.execution
        if ex is None or ex.done:
            raise RuntimeError("call reset() before step() (the episode has ended)")
        ex.request_stiffness(requested_stiffness(action, ex, self.rate_limit))
        outcome = ex.run(self.policy_period)
        obs, (p, q, w), k = self._observe()
        info: dict[str, Any] = {"k": ex.k}
        if outcome is not None:
            info.update(self._judge())
        success = (bool(info["is_success"])
                   if self.completion == "task" and "is_success" in info else None)
        ref = ex.reference
        r = reward(p, q, w, ref.positions[k], ref.quaternions[k], ref.wrenches[k], outcome,
                   self.reward_params, success)
        return obs, r, outcome is not None, False, info

    def _observe(self) -> tuple[NDArray[np.float32], tuple[NDArray, NDArray, NDArray], int]:
        return observe(self.execution, self.extra_observations,
                       self.observation_space.low, self.observation_space.high)


class ContactSkillEnv(SkillEnv):
    """One simulated trial of a contact task per episode; the action sets the stiffness (module
    docstring).

    Parameters
    ----------
    task
        Task name (``"peg-in-hole"``, ``"adhesive-strip"``) or
        :class:`~contact_skills.runtime.task.Task`.
    dmp
        A :class:`ContactDMP`, a store id (with ``db``), or ``None``: the task's own cached
        :func:`default_dmp` with ``n_basis`` basis functions.
    db, n_basis, cache_dir
        See :func:`resolve_dmp`.
    offset
        Base-frame shift (3,) of the reference (the paper's 1 mm offset, Sec. VI-C).
    offset_range
        ``(low, high)`` (m) or ``None`` (default, the paper's training at the fixed ``offset``):
        each episode adds a shift along base ``+y`` drawn uniformly from the range, so that the
        policy meets shifted set-ups in training (beyond the paper, issue 12). The draw is the
        trial's own: a stream seeded by ``(seed, trial)`` apart from the trial's variation, so
        an episode is the same whoever runs it, and the trial's fixture and friction do not
        change with the option.
    seed, first_trial, trial_stride
        Episode ``i`` is trial ``first_trial + i * trial_stride`` of seed ``seed``
        (``reset(seed=...)`` restarts the count with that seed).
    params, nominal
        Task parameters (default: the task's own); ``nominal`` turns the trial variation off.
    policy_period
        Control cycles per step (default 100: 10 Hz).
    rate_limit
        ``"cycle"`` (default) or ``"policy"``: where the paper's rate limit applies.
    wrench_cutoff
        The controller's wrench low-pass (Hz; :mod:`contact_skills.control.filters`).
    K0
        Stiffness at the start of an episode (default: the task's ``STIFFNESS``); the first
        action is requested before the first cycle.
    extra_observations
        Any of ``"phase"``, ``"errors"`` appended to the paper's 13 values.
    reward_params
        The reward's weights and thresholds (paper's by default).
    reward_scale
        ``"paper"`` (default): the thresholds of ``reward_params`` as given; ``"termination"``:
        each replaced by the task's own termination threshold
        (:func:`~contact_skills.rl.reward.scaled_to_termination`; beyond the paper, issue 12).
    completion
        What the reward's completion term ``kappa`` (eq. 31) counts as finished
        (:data:`~contact_skills.rl.reward.COMPLETIONS`): ``"paper"`` (default), every episode
        that ran to its end; ``"task"``, only those the task judges successful (beyond the
        paper; a finished failure scores as terminated).
    """

    def __init__(self, task: str | Task = "peg-in-hole",
                 dmp: ContactDMP | int | str | None = None, *, db: str | Path | None = None,
                 n_basis: int | None = None, cache_dir: str | Path | None = None,
                 offset: ArrayLike = (0.0, 0.0, 0.0),
                 offset_range: Sequence[float] | None = None, seed: int = 0,
                 first_trial: int = 0,
                 trial_stride: int = 1, params: Any = None, nominal: bool = False,
                 policy_period: int = DEFAULT_POLICY_PERIOD, rate_limit: str = "cycle",
                 wrench_cutoff: float | None = DEFAULT_WRENCH_CUTOFF,
                 K0: ArrayLike | None = None,
                 extra_observations: Sequence[str] = (),
                 reward_params: RewardParams = PAPER_REWARD,
                 reward_scale: str = "paper", completion: str = "paper") -> None:
        self.task = get_task(task, params)
        super().__init__(self.task, K0, policy_period=policy_period, rate_limit=rate_limit,
                         wrench_cutoff=wrench_cutoff, extra_observations=extra_observations,
                         reward_params=reward_params, reward_scale=reward_scale,
                         completion=completion)
        self.dmp = resolve_dmp(dmp, self.task, db=db, n_basis=n_basis, cache_dir=cache_dir)
        self.offset = np.asarray(offset, dtype=float).reshape(3)
        if offset_range is None:
            self.offset_range = None
        else:
            lo, hi = (float(x) for x in offset_range)
            if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
                raise ValueError(f"offset_range must be (low, high) in m with low <= high, got "
                                 f"{offset_range!r}")
            self.offset_range = (lo, hi)
        self.nominal = bool(nominal)
        if int(trial_stride) < 1 or int(first_trial) < 0:
            raise ValueError(f"need first_trial >= 0 and trial_stride >= 1, got {first_trial}, "
                             f"{trial_stride}")
        self.trial_seed = int(seed)
        self.first_trial, self.trial_stride = int(first_trial), int(trial_stride)
        self.episode = 0  # episodes started since the last seed
        self.rig = SimRig(keep_record=False)
        """Where the episodes run: each reset begins the next trial on it."""

    @property
    def trial(self) -> Trial | None:
        """The running (or last) simulated trial."""
        return self.rig.trial

    def _begin(self, seed: int | None, options: dict[str, Any] | None
               ) -> tuple[Execution, dict[str, Any]]:
        """Start the next trial (``options={"trial": n}``: trial ``n``); the reset's ``info``
        has ``trial``, ``seed`` and ``offset``."""
        if seed is not None:
            self.trial_seed, self.episode = int(seed), 0
        if options and "trial" in options:
            trial = int(options["trial"])
        else:
            trial = self.first_trial + self.episode * self.trial_stride
        self.episode += 1
        offset = self.offset.copy()
        if self.offset_range is not None:
            draw = np.random.default_rng(np.random.SeedSequence([self.trial_seed, trial, 1]))
            offset[1] += draw.uniform(*self.offset_range)
        spec = EpisodeSpec(self.task, self.dmp, FixedStiffness(self.K0), seed=self.trial_seed,
                           trial=trial, offset=tuple(offset),
                           options={"nominal": self.nominal, "wrench_cutoff": self.wrench_cutoff})
        return self.rig.begin(spec), {"trial": trial, "seed": self.trial_seed,
                                      "offset": offset.tolist()}

    def _judge(self) -> dict[str, Any]:
        """The task's judgement of the trial."""
        result = self.rig.end()
        return dict(outcome=result.outcome, reason=result.reason, is_success=result.success,
                    trial=result.trial, **result.info)
