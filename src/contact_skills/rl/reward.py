r"""The paper's reward (eq. 29): tracking terms plus the completion term ``kappa`` (eq. 31).

Equation numbers follow the package's convention (:mod:`contact_skills.core.spatial`: ``e^o`` is eq.
30; state and action, eqs. 27-28, are in :mod:`contact_skills.rl.env`).

.. math::

    r = w_{goal} \kappa + w_p L(|x^p - x^p_d| / e_p) + w_q L(e^o / e_q)
        + w_F L(|F^p_{ext} - F^p_d| / e_F) + w_M L(|F^o_{ext} - F^o_d| / e_M),
    \qquad L(x) = 1 - x / \sqrt{3}

with ``|.|`` the Euclidean norm of the 3-vector, ``e^o`` the orientation error of eq. 30
(:func:`contact_skills.core.spatial.orientation_error`) and ``kappa`` (eq. 31) 100 when the task
finished, -50 when it was terminated, -100 on a robot error and 0 while it runs.

What "finished" means is a choice (:data:`COMPLETIONS`). The paper's is the movement's: "if the
movement is eventually completed, the status is then finished" (Sec. V), whatever the task's own
success criterion (Sec. VI: the peg's final depth) then says (``"paper"``). Beyond the paper,
``"task"`` scores a finished episode that fails that criterion (a strip segment unseated, the tool
off the strip, the peg not inserted) as terminated, so that a policy that drifts off the strip
no longer earns what one that seats it earns.

Why ``sqrt(3)``: the episode is terminated when any single axis deviates by more than its
``e_term``, so while it runs each 3-vector error is at most ``sqrt(3) e_term`` and every ``L`` lies
in ``[0, 1]``. That bound holds only where the termination rule watches the element; a task that
disables an element (peg-in-hole does not terminate on force) can make its ``L`` negative. The
formula is used as written, unclipped: a large force error is then penalised more, not less.

Positions are in the base frame, wrenches ``(Fx, Fy, Fz, Mx, My, Mz)`` in the TCP frame, as
everywhere in the package. The function is pure: state, reference and outcome in, a float out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike

from contact_skills.core.spatial import orientation_error
from contact_skills.runtime.execution import Outcome, TerminationRule

__all__ = ["COMPLETIONS", "PAPER_REWARD", "REWARD_SCALES", "RewardParams", "kappa", "reward",
           "reward_terms", "scaled_to_termination"]


@dataclass(frozen=True)
class RewardParams:
    """Weights and thresholds of eq. 29 and the completion values of eq. 31 (paper's defaults).

    Parameters
    ----------
    w_goal, w_p, w_q, w_F, w_M
        ``omega_goal`` (1) and the tracking weights ``omega_p = omega_q = omega_F = omega_M``
        (0.5).
    e_p, e_q, e_F, e_M
        ``e_term``: 0.01 m, 0.1 rad, 3 N, 1 Nm.
    finished, terminated, error
        ``kappa`` for the three outcomes: 100, -50, -100 (0 while running).
    """

    w_goal: float = 1.0
    w_p: float = 0.5
    w_q: float = 0.5
    w_F: float = 0.5
    w_M: float = 0.5
    e_p: float = 0.01
    e_q: float = 0.1
    e_F: float = 3.0
    e_M: float = 1.0
    finished: float = 100.0
    terminated: float = -50.0
    error: float = -100.0

    def __post_init__(self) -> None:
        for name in ("e_p", "e_q", "e_F", "e_M"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"reward threshold {name} must be positive and finite, got {v}")


PAPER_REWARD = RewardParams()
"""The paper's reward parameters (Sec. V)."""

REWARD_SCALES = ("paper", "termination")
"""Where the reward's ``e_*`` come from: the paper's ``e_term`` (``"paper"``) or the termination
rule the task runs with (``"termination"``, :func:`scaled_to_termination`)."""


COMPLETIONS = ("paper", "task")
"""What the completion term ``kappa`` (eq. 31) counts as finished (module docstring): every
episode that ran to its end (``"paper"``), or only those the task also judges successful
(``"task"``: a finished failure scores as terminated)."""


def scaled_to_termination(rule: TerminationRule, params: RewardParams = PAPER_REWARD
                          ) -> RewardParams:
    """``params`` with each ``e_*`` set to the element of ``rule`` that terminates the episode.

    The paper normalises each error by the ``e_term`` that terminates it, so that every ``L`` of
    eq. 29 lies in ``[0, 1]`` while the episode runs (module docstring). A task that widens an
    element (the strip terminates on force at 7 N, not 3 N) breaks that with the paper's values:
    a force error of 6 N, allowed, scores ``L = 1 - 2 / sqrt(3) < 0``. This keeps the paper's
    intent under the task's rule; an element the rule does not watch (``inf``) keeps its value
    from ``params``.
    """
    pairs = {"e_p": rule.position, "e_q": rule.orientation, "e_F": rule.force,
             "e_M": rule.moment}
    return replace(params, **{k: float(v) for k, v in pairs.items() if math.isfinite(v)})


_SQRT3 = math.sqrt(3.0)


def _L(x: float) -> float:
    """``L(x) = 1 - x / sqrt(3)`` (eq. 29)."""
    return 1.0 - x / _SQRT3


def kappa(outcome: Outcome | str | None, params: RewardParams = PAPER_REWARD,
          success: bool | None = None) -> float:
    """The completion term (eq. 31) of an outcome; ``None`` (still running) gives 0.

    ``success``: the task's judgement of the episode, for the ``"task"`` completion of
    :data:`COMPLETIONS`. ``False`` scores a finished episode as terminated; ``None`` (the paper's
    completion) or ``True`` leave eq. 31 as it is.
    """
    if outcome is None:
        return 0.0
    outcome = Outcome(outcome)
    if outcome is Outcome.FINISHED and success is False:
        return params.terminated
    return {Outcome.FINISHED: params.finished, Outcome.TERMINATED: params.terminated,
            Outcome.ERROR: params.error}[outcome]


def reward_terms(p: ArrayLike, q: ArrayLike, wrench: ArrayLike, p_d: ArrayLike, q_d: ArrayLike,
                 wrench_d: ArrayLike, outcome: Outcome | str | None = None,
                 params: RewardParams = PAPER_REWARD, success: bool | None = None
                 ) -> dict[str, float]:
    """The weighted terms of eq. 29 by name (``goal, p, q, F, M``); their sum is the reward.

    ``p, p_d`` (3,) position and reference (m, base frame); ``q, q_d`` (4,) orientation and
    reference; ``wrench, wrench_d`` (6,) measured and desired wrench (TCP frame); ``outcome`` the
    episode's outcome after this step (``None`` while running); ``success`` as :func:`kappa`.
    """
    w = np.asarray(wrench, dtype=float).reshape(6)
    w_d = np.asarray(wrench_d, dtype=float).reshape(6)
    e_pos = float(np.linalg.norm(np.asarray(p, float).reshape(3)
                                 - np.asarray(p_d, float).reshape(3)))
    e_o = float(orientation_error(np.asarray(q, float).reshape(4),
                                  np.asarray(q_d, float).reshape(4)))
    return {
        "goal": params.w_goal * kappa(outcome, params, success),
        "p": params.w_p * _L(e_pos / params.e_p),
        "q": params.w_q * _L(e_o / params.e_q),
        "F": params.w_F * _L(float(np.linalg.norm(w[:3] - w_d[:3])) / params.e_F),
        "M": params.w_M * _L(float(np.linalg.norm(w[3:] - w_d[3:])) / params.e_M),
    }


def reward(p: ArrayLike, q: ArrayLike, wrench: ArrayLike, p_d: ArrayLike, q_d: ArrayLike,
           wrench_d: ArrayLike, outcome: Outcome | str | None = None,
           params: RewardParams = PAPER_REWARD, success: bool | None = None) -> float:
    """The paper's reward ``r(s, a)`` (eq. 29); arguments as :func:`reward_terms`."""
    return float(sum(reward_terms(p, q, wrench, p_d, q_d, wrench_d, outcome, params,
                                  success).values()))

