"""Robot models chosen by name: the FR3's published limits against the Panda's, and the FCI
checks built from them."""

from __future__ import annotations

import numpy as np
import pytest

from contact_skills.robot.limits import (
    CARTESIAN_VELOCITY_DISCONTINUITY,
    CARTESIAN_VELOCITY_LIMITS_VIOLATION,
    LimitSpec,
    first_violation,
)
from contact_skills.robot.models import FR3, PANDA, ROBOT_MODELS, FrankaLimits, robot_model

# FCI documentation, "Limits for Franka Research 3" (control-parameters-joint-fr3.csv and the
# Cartesian table of control_parameters.rst), written out again: the test must not trust models.py.
FR3_Q_MAX = (2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159)
FR3_Q_MIN = (-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159)
FR3_DQ_MAX = (2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26)


def test_registry_selects_the_robots_by_name():
    assert robot_model("panda") is PANDA
    assert robot_model("fr3") is FR3
    assert set(ROBOT_MODELS) == {"panda", "fr3"}
    custom = FrankaLimits(**{**FR3.__dict__, "name": "custom"})
    assert robot_model(custom) is custom


def test_unknown_robot_name_lists_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown robot 'ur5'.*\['fr3', 'panda'\]"):
        robot_model("ur5")


def test_fr3_limits_are_the_fci_documentation_values():
    assert FR3.q_min == FR3_Q_MIN and FR3.q_max == FR3_Q_MAX
    assert FR3.dq_max == FR3_DQ_MAX
    assert FR3.ddq_max == (10.0,) * 7 and FR3.dddq_max == (5000.0,) * 7
    assert (FR3.max_translational_velocity, FR3.max_translational_acceleration,
            FR3.max_translational_jerk) == (3.0, 9.0, 4500.0)
    assert (FR3.max_rotational_velocity, FR3.max_rotational_acceleration,
            FR3.max_rotational_jerk) == (2.5, 17.0, 8500.0)


def test_fr3_differs_from_the_panda_where_the_docs_say_and_only_there():
    same = {"tau_max", "dtau_max", "max_rotational_velocity"}
    for field, panda_value in PANDA.__dict__.items():
        if field == "name":
            continue
        if field in same:
            assert getattr(FR3, field) == panda_value, field
        else:
            assert getattr(FR3, field) != panda_value, field
    # faster in translation, but less Cartesian acceleration and jerk; joint 2 may accelerate
    # and jerk more, joint 3 the same, every other joint less
    assert FR3.max_translational_velocity > PANDA.max_translational_velocity
    assert FR3.max_translational_acceleration < PANDA.max_translational_acceleration
    assert FR3.max_rotational_jerk < PANDA.max_rotational_jerk
    order = [np.sign(f - p) for f, p in zip(FR3.ddq_max, PANDA.ddq_max, strict=True)]
    assert order == [-1, 1, 0, -1, -1, -1, -1]
    assert [np.sign(f - p) for f, p in zip(FR3.dddq_max, PANDA.dddq_max, strict=True)] == order


def test_limit_spec_for_the_panda_is_the_default():
    assert LimitSpec.for_robot("panda") == LimitSpec()
    spec = LimitSpec.for_robot("fr3", reflex_wrench=(50.0,) * 6)
    assert spec.q_min == FR3_Q_MIN and spec.max_joint_velocity == FR3_DQ_MAX
    assert spec.max_joint_jerk == (5000.0,) * 7 and spec.reflex_wrench == (50.0,) * 6
    with pytest.raises(ValueError, match="unknown robot"):
        LimitSpec.for_robot("iiwa")


def _straight_line(v_end: float, ramp: float, hold: float) -> tuple[np.ndarray, np.ndarray]:
    """1 kHz positions along x: from rest to ``v_end`` with a smoothstep velocity ramp of
    ``ramp`` s (peak acceleration 1.5 v_end / ramp), then ``hold`` s at ``v_end``."""
    t = np.arange(0.0, ramp + hold, 1e-3)
    u = np.clip(t / ramp, 0.0, 1.0)
    x = np.where(t < ramp, v_end * ramp * (u**3 - u**4 / 2), v_end * (ramp / 2 + (t - ramp)))
    p = np.zeros((len(t), 3))
    p[:, 0] = 0.4 + x
    q = np.tile([0.0, 1.0, 0.0, 0.0], (len(t), 1))
    return p, q


def test_fr3_check_accepts_a_2_5_m_s_motion_the_panda_check_rejects():
    p, q = _straight_line(2.5, ramp=1.0, hold=0.1)  # 3.75 m/s^2, 15 m/s^3
    err = first_violation(1e-3, p, q, spec=LimitSpec.for_robot("panda"))
    assert err is not None and err[1] == CARTESIAN_VELOCITY_LIMITS_VIOLATION
    assert first_violation(1e-3, p, q, spec=LimitSpec.for_robot("fr3")) is None


def test_panda_check_accepts_an_acceleration_the_fr3_check_rejects():
    p, q = _straight_line(1.0, ramp=0.136, hold=0.05)  # 11 m/s^2: under 13, over 9
    assert first_violation(1e-3, p, q, spec=LimitSpec.for_robot("panda")) is None
    err = first_violation(1e-3, p, q, spec=LimitSpec.for_robot("fr3"))
    assert err is not None and err[1] == CARTESIAN_VELOCITY_DISCONTINUITY
