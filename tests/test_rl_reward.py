"""The paper's reward (eq. 29-31) term by term against values computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from contact_skills.rl.reward import PAPER_REWARD, RewardParams, kappa, reward, reward_terms
from contact_skills.runtime.execution import Outcome

Q0 = np.array([1.0, 0.0, 0.0, 0.0])
ZERO6 = np.zeros(6)
S3 = math.sqrt(3.0)


def test_paper_defaults():
    p = PAPER_REWARD
    assert (p.w_goal, p.w_p, p.w_q, p.w_F, p.w_M) == (1.0, 0.5, 0.5, 0.5, 0.5)
    assert (p.e_p, p.e_q, p.e_F, p.e_M) == (0.01, 0.1, 3.0, 1.0)
    assert (p.finished, p.terminated, p.error) == (100.0, -50.0, -100.0)


def test_kappa():
    assert kappa(None) == 0.0
    assert kappa(Outcome.FINISHED) == 100.0
    assert kappa("terminated") == -50.0
    assert kappa(Outcome.ERROR) == -100.0


def test_kappa_with_the_task_s_judgement():
    """The ``"task"`` completion: a finished failure scores as terminated; a success, or no
    judgement (the paper's completion), as eq. 31; other outcomes ignore the judgement."""
    assert kappa(Outcome.FINISHED, success=False) == -50.0
    assert kappa(Outcome.FINISHED, success=True) == kappa(Outcome.FINISHED) == 100.0
    assert kappa("terminated", success=True) == -50.0
    assert kappa(Outcome.ERROR, success=False) == -100.0
    assert kappa(None, success=False) == 0.0
    custom = RewardParams(finished=10.0, terminated=-7.0)
    assert kappa("finished", custom, success=False) == -7.0
    args = (np.zeros(3), [1.0, 0, 0, 0], np.zeros(6), np.zeros(3), [1.0, 0, 0, 0], np.zeros(6))
    assert (reward(*args, "finished", success=True)
            - reward(*args, "finished", success=False)) == pytest.approx(150.0)


def test_perfect_tracking_is_two():
    terms = reward_terms([0.5, 0, 0.1], Q0, ZERO6, [0.5, 0, 0.1], Q0, ZERO6)
    assert terms == {"goal": 0.0, "p": 0.5, "q": 0.5, "F": 0.5, "M": 0.5}


def test_position_term():
    # |(3, 4, 0) mm| = 5 mm -> 0.5 * (1 - 0.5 / sqrt 3)
    t = reward_terms([0.003, 0.004, 0.0], Q0, ZERO6, [0, 0, 0], Q0, ZERO6)
    assert t["p"] == pytest.approx(0.5 * (1 - 0.5 / S3), abs=1e-12)
    assert t["q"] == t["F"] == t["M"] == 0.5


def test_orientation_term():
    # 0.05 rad about z: e^o = 2 |log| = 0.05 -> 0.5 * (1 - 0.5 / sqrt 3)
    q = np.array([math.cos(0.025), 0.0, 0.0, math.sin(0.025)])
    t = reward_terms([0, 0, 0], q, ZERO6, [0, 0, 0], Q0, ZERO6)
    assert t["q"] == pytest.approx(0.5 * (1 - 0.5 / S3), abs=1e-12)


def test_orientation_error_at_the_singularity_is_two_pi():
    # q * conj(q_d) = -1: e^o = 2 pi (eq. 30)
    t = reward_terms([0, 0, 0], -Q0, ZERO6, [0, 0, 0], Q0, ZERO6)
    assert t["q"] == pytest.approx(0.5 * (1 - 2 * math.pi / 0.1 / S3))


def test_force_and_moment_terms():
    # force error (1, 2, 2) N: |.| = 3 N -> 0.5 (1 - 1 / sqrt 3);
    # moment (0, 0, 2) Nm -> 0.5 (1 - 2 / sqrt 3)
    w = np.array([1.0, 2.0, 2.0, 0.0, 0.0, 2.0])
    w_d = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    t = reward_terms([0, 0, 0], Q0, w + 5.0 * np.r_[0, 0, 0, 1, 0, 0], [0, 0, 0], Q0,
                     w_d + 5.0 * np.r_[0, 0, 0, 1, 0, 0])
    assert t["F"] == pytest.approx(0.5 * (1 - 1 / S3), abs=1e-12)
    assert t["M"] == pytest.approx(0.5 * (1 - 2 / S3), abs=1e-12)


def test_sum_with_completion_and_custom_weights():
    args = ([0.01, 0.0, 0.0], Q0, [3.0, 0, 0, 0, 0, 0], [0, 0, 0], Q0, ZERO6)
    # position: 0.5 (1 - 1/sqrt3), orientation 0.5, force 0.5 (1 - 1/sqrt3), moment 0.5, kappa -50
    expected = -50 + 0.5 * (1 - 1 / S3) * 2 + 1.0
    assert reward(*args, Outcome.TERMINATED) == pytest.approx(expected, abs=1e-12)
    custom = RewardParams(w_goal=2.0, w_p=1.0, e_p=0.02)
    expected = 2 * 100 + 1.0 * (1 - 0.5 / S3) + 0.5 + 0.5 * (1 - 1 / S3) + 0.5
    assert reward(*args, Outcome.FINISHED, custom) == pytest.approx(expected, abs=1e-12)


def test_bad_threshold_rejected():
    with pytest.raises(ValueError, match="e_F"):
        RewardParams(e_F=0.0)


def test_scaled_to_termination_takes_the_rule_s_finite_thresholds():
    from contact_skills.rl.reward import scaled_to_termination
    from contact_skills.runtime.execution import TerminationRule

    rule = TerminationRule(position=0.02, orientation=0.2, force=12.0, moment=math.inf)
    p = scaled_to_termination(rule)
    assert (p.e_p, p.e_q, p.e_F, p.e_M) == (0.02, 0.2, 12.0, PAPER_REWARD.e_M)
    # the weights and completion values stay; a 6 N force error, inside the 12 N rule, now
    # scores L in [0, 1] where the paper's 3 N made it negative
    assert (p.w_F, p.finished) == (PAPER_REWARD.w_F, PAPER_REWARD.finished)
    w = np.array([6.0, 0, 0, 0, 0, 0])
    assert reward_terms([0, 0, 0], Q0, w, [0, 0, 0], Q0, ZERO6)["F"] < 0
    assert reward_terms([0, 0, 0], Q0, w, [0, 0, 0], Q0, ZERO6, params=p)["F"] == \
        pytest.approx(0.5 * (1 - 0.5 / S3))
