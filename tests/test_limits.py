"""FCI limit checks (robot/limits.py): libfranka's error semantics on commanded pose streams."""

from __future__ import annotations

import numpy as np
import pytest

from contact_skills.core import spatial
from contact_skills.robot import limits as L

DT = 1e-3
P0 = np.array([0.45, 0.0, 0.35])
Q0 = spatial.quat_normalize(np.array([0.0, 1.0, 0.0, 0.0]))  # flange pointing down
J0 = np.array([0.0, -0.7, 0.0, -2.3, 0.0, 1.6, 0.8])  # well inside the Panda's joint limits


def min_jerk(n: int) -> np.ndarray:
    """Minimum-jerk profile 0 -> 1 over n samples."""
    s = np.linspace(0.0, 1.0, n)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def smooth_motion(duration: float = 2.0):
    n = round(duration / DT) + 1
    s = min_jerk(n)
    pos = P0 + s[:, None] * np.array([0.15, -0.1, -0.05])
    rot = spatial.quat_from_rotvec(s[:, None] * np.array([0.0, 0.3, 0.4]))
    quat = spatial.quat_mul(rot, Q0)
    joints = J0 + s[:, None] * np.array([0.3, 0.2, -0.2, 0.3, 0.1, -0.2, 0.5])
    return pos, quat, joints


def run(checker, pos, quat, joints=None, wrenches=None):
    """Stream a trajectory through a fresh motion; return (index, error) of the stop or None."""
    checker.reset(pos[0], quat[0], None if joints is None else joints[0])
    for k in range(len(pos)):
        err = checker.check(
            pos[k], quat[k], None if joints is None else joints[k],
            None if wrenches is None else wrenches[k],
        )
        if err is not None:
            return k, err
    return None


@pytest.fixture
def checker():
    return L.FCILimitChecker()


def test_error_names_are_libfranka_members():
    # the franka::Errors member names (libfranka include/franka/errors.h)
    assert L.ERROR_NAMES == (
        "cartesian_position_motion_generator_invalid_frame",
        "cartesian_motion_generator_acceleration_discontinuity",
        "cartesian_motion_generator_velocity_discontinuity",
        "cartesian_motion_generator_velocity_limits_violation",
        "cartesian_motion_generator_joint_position_limits_violation",
        "cartesian_motion_generator_joint_acceleration_discontinuity",
        "cartesian_motion_generator_joint_velocity_discontinuity",
        "cartesian_motion_generator_joint_velocity_limits_violation",
        "cartesian_reflex",
    )


def test_smooth_minimum_jerk_motion_passes(checker):
    pos, quat, joints = smooth_motion()
    assert run(checker, pos, quat, joints, np.zeros((len(pos), 6))) is None
    assert checker.cycles == len(pos)
    assert L.check_trajectory(DT, pos, quat, joints) == []
    assert L.first_violation(DT, pos, quat, joints) is None


def test_one_cycle_1mm_jump(checker):
    # 1 mm in 1 ms from rest: 1 m/s (< 1.7), 1000 m/s^2 (> 13), 1e6 m/s^3 (> 6500)
    checker.reset(P0, Q0, J0)
    assert checker.check(P0.copy(), Q0, J0) is None
    err = checker.check(P0 + np.array([1e-3, 0.0, 0.0]), Q0, J0)
    assert err == L.CARTESIAN_ACCELERATION_DISCONTINUITY
    assert checker.violations() == (
        L.CARTESIAN_ACCELERATION_DISCONTINUITY,
        L.CARTESIAN_VELOCITY_DISCONTINUITY,
    )
    # latched until reset: the robot has stopped
    assert checker.check(P0, Q0, J0) == L.CARTESIAN_ACCELERATION_DISCONTINUITY
    checker.reset(P0, Q0, J0)
    assert checker.error is None and checker.check(P0, Q0, J0) is None


def test_tiny_step_trips_jerk_only(checker):
    # 10 um: a = 10 m/s^2 (< 13) but j = 1e4 m/s^3 (> 6500): the most sensitive check
    checker.reset(P0, Q0)
    assert checker.check(P0 + np.array([0.0, 1e-5, 0.0]), Q0) == (
        L.CARTESIAN_ACCELERATION_DISCONTINUITY)
    assert checker.violations() == (L.CARTESIAN_ACCELERATION_DISCONTINUITY,)


def test_acceleration_step_is_an_acceleration_discontinuity(checker):
    # cruise at constant velocity, then step the acceleration to 8 m/s^2: jerk 8000 > 6500
    n = 200
    acc = np.zeros(n)
    acc[100:] = 8.0
    vel = 0.1 + np.cumsum(acc) * DT
    x = np.concatenate([[0.0], np.cumsum(vel[1:]) * DT])
    pos = P0 + x[:, None] * np.array([1.0, 0.0, 0.0])
    quat = np.tile(Q0, (n, 1))
    checker.reset(pos[0], quat[0])
    # the motion has to start from rest: give the checker the cruise state as if it had ramped up
    checker._state[L._S_V] = 0.1
    errs = [checker.check(pos[k], quat[k]) for k in range(1, n)]
    k_err = next(i + 1 for i, e in enumerate(errs) if e is not None)
    assert k_err == 100
    assert errs[k_err - 1] == L.CARTESIAN_ACCELERATION_DISCONTINUITY
    assert checker.violations() == (L.CARTESIAN_ACCELERATION_DISCONTINUITY,)


def test_gradual_over_acceleration_is_a_velocity_discontinuity(checker):
    # jerk 1000 m/s^3 (fine) until the acceleration passes 13 m/s^2 at about 13 ms
    n = 40
    acc = 1000.0 * np.arange(n) * DT
    vel = np.cumsum(acc) * DT
    x = np.cumsum(vel) * DT
    x -= x[0]
    pos = P0 + x[:, None] * np.array([0.0, 0.0, 1.0])
    quat = np.tile(Q0, (n, 1))
    k, err = run(checker, pos, quat)
    assert err == L.CARTESIAN_VELOCITY_DISCONTINUITY
    assert checker.violations() == (L.CARTESIAN_VELOCITY_DISCONTINUITY,)
    assert 12 <= k <= 15
    assert L.first_violation(DT, pos, quat) == (k, err)


def test_velocity_limit(checker):
    # accelerate at 10 m/s^2 (reached with a jerk of 5000) until past 1.7 m/s
    n = 250
    acc = np.minimum(np.arange(n) * 5.0, 10.0)
    vel = np.cumsum(acc) * DT
    x = np.cumsum(vel) * DT
    x -= x[0]
    pos = P0 + x[:, None] * np.array([0.6, 0.8, 0.0])
    quat = np.tile(Q0, (n, 1))
    k, err = run(checker, pos, quat)
    assert err == L.CARTESIAN_VELOCITY_LIMITS_VIOLATION
    assert abs(vel[k] - 1.7) < 0.011


def test_rotation_jump(checker):
    # 0.01 rad in one cycle: 10 rad/s, 1e4 rad/s^2, 1e7 rad/s^3
    q1 = spatial.quat_mul(spatial.quat_from_rotvec([0.0, 0.0, 0.01]), Q0)
    checker.reset(P0, Q0)
    assert checker.check(P0, q1) == L.CARTESIAN_ACCELERATION_DISCONTINUITY
    assert set(checker.violations()) == {
        L.CARTESIAN_ACCELERATION_DISCONTINUITY,
        L.CARTESIAN_VELOCITY_DISCONTINUITY,
        L.CARTESIAN_VELOCITY_LIMITS_VIOLATION,
    }


def test_quaternion_sign_flip_is_no_motion(checker):
    checker.reset(P0, Q0)
    assert checker.check(P0, -Q0) is None
    assert np.allclose(checker.velocity, 0.0)


def test_joint_jump_is_a_joint_acceleration_discontinuity(checker):
    checker.reset(P0, Q0, J0)
    assert checker.check(P0, Q0, J0) is None
    jump = J0.copy()
    jump[1] += 1e-3  # Cartesian pose unchanged (a null-space jump of the IK solution)
    assert checker.check(P0, Q0, jump) == L.JOINT_ACCELERATION_DISCONTINUITY
    assert checker.violations() == (
        L.JOINT_ACCELERATION_DISCONTINUITY,
        L.JOINT_VELOCITY_DISCONTINUITY,
    )


def test_joint_position_limit(checker):
    start = J0.copy()
    start[3] = -0.0698 - 1e-7  # joint 4 just below its upper limit
    checker.reset(P0, Q0, start)
    assert checker.check(P0, Q0, start) is None
    beyond = start.copy()
    beyond[3] += 2e-7  # a step far too small for any derivative check
    assert checker.check(P0, Q0, beyond) == L.JOINT_POSITION_LIMITS_VIOLATION
    assert checker.violations() == (L.JOINT_POSITION_LIMITS_VIOLATION,)


def test_joint_nan_is_flagged(checker):
    checker.reset(P0, Q0, J0)
    bad = J0.copy()
    bad[0] = np.nan
    assert checker.check(P0, Q0, bad) == L.JOINT_POSITION_LIMITS_VIOLATION


def test_force_and_torque_spikes_are_cartesian_reflex(checker):
    checker.reset(P0, Q0, J0)
    assert checker.check(P0, Q0, J0, np.array([0.0, 0.0, -99.0, 0.0, 0.0, 0.0])) is None
    assert checker.check(P0, Q0, J0, np.array([0.0, 0.0, -101.0, 0.0, 0.0, 0.0])) == (
        L.CARTESIAN_REFLEX)
    checker.reset(P0, Q0, J0)
    assert checker.check(P0, Q0, J0, np.array([0.0, 0.0, 0.0, 0.0, 31.0, 0.0])) == (
        L.CARTESIAN_REFLEX)
    # configurable threshold
    low = L.FCILimitChecker(L.LimitSpec(reflex_wrench=(20.0, 20.0, 20.0, 25.0, 25.0, 25.0)))
    low.reset(P0, Q0)
    assert low.check(P0, Q0, wrench=np.array([0.0, 21.0, 0.0, 0.0, 0.0, 0.0])) == L.CARTESIAN_REFLEX


def test_invalid_frame(checker):
    checker.reset(P0, Q0)
    assert checker.check(P0, Q0 * 1.001) == L.CARTESIAN_INVALID_FRAME
    checker.reset(P0, Q0)
    assert checker.check(np.array([np.nan, 0.0, 0.0]), Q0) == L.CARTESIAN_INVALID_FRAME
    assert L.first_violation(DT, np.array([P0, P0]), np.array([Q0, Q0 * 2.0])) == (
        1, L.CARTESIAN_INVALID_FRAME)


def test_usage_errors(checker):
    with pytest.raises(RuntimeError):
        checker.check(P0, Q0)
    checker.reset(P0, Q0, J0)
    with pytest.raises(ValueError):
        checker.check(P0, Q0)  # joints were given at reset
    with pytest.raises(ValueError):
        L.LimitSpec(q_min=(0.0,) * 6)
    with pytest.raises(ValueError):
        L.check_trajectory(0.0, np.array([P0, P0]), np.array([Q0, Q0]))
    # lists are accepted (converted)
    assert checker.check(list(P0), list(Q0), list(J0), [0.0] * 6) is None


def noisy_trajectory(rng, n=400, noise=2e-6):
    pos, quat, joints = smooth_motion(duration=(n - 1) * DT)
    # high-frequency ripple of the kind a 10,000-basis force fit feeds through the admittance law
    pos = pos + noise * rng.standard_normal(pos.shape) * (np.arange(n) > 50)[:, None]
    rv = noise * rng.standard_normal((n, 3)) * (np.arange(n) > 100)[:, None]
    quat = spatial.quat_mul(spatial.quat_from_rotvec(rv), quat)
    joints = joints + noise * rng.standard_normal(joints.shape) * (np.arange(n) > 150)[:, None]
    return pos, quat, joints


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("noise", [3e-7, 2e-6, 3e-5])
def test_check_trajectory_agrees_with_the_stream(seed, noise):
    rng = np.random.default_rng(seed)
    pos, quat, joints = noisy_trajectory(rng, noise=noise)
    wrenches = rng.normal(0.0, 35.0, (len(pos), 6)) * (rng.random((len(pos), 1)) < 0.01)
    expected = []
    checker = L.FCILimitChecker()
    checker.reset(pos[0], quat[0], joints[0])
    for k in range(len(pos)):
        checker.check(pos[k], quat[k], joints[k], wrenches[k])
        expected += [(k, name) for name in checker.violations()]
        checker.error = None  # keep streaming past errors to compare every index
    got = L.check_trajectory(DT, pos, quat, joints, wrenches=wrenches, all_errors=True)
    assert got == expected
    first = L.check_trajectory(DT, pos, quat, joints, wrenches=wrenches)
    assert [k for k, _ in first] == sorted({k for k, _ in expected})
    if expected:
        assert L.first_violation(DT, pos, quat, joints, wrenches=wrenches) == first[0]
    # time stamps instead of the period give the same answer
    t = np.arange(len(pos)) * DT
    assert L.check_trajectory(t, pos, quat, joints, wrenches=wrenches) == first


def test_check_trajectory_streams_through_an_invalid_frame():
    # the invalid sample is reported alone, and the next samples are differentiated against it
    # (its quaternion, scaled, is the same rotation), not reported as a two-sample jump
    pos, quat, joints = smooth_motion()
    quat = quat.copy()
    quat[1000] *= 1.01
    assert L.check_trajectory(DT, pos, quat, joints, all_errors=True) == [
        (1000, L.CARTESIAN_INVALID_FRAME)]
    checker = L.FCILimitChecker()
    checker.reset(pos[0], quat[0], joints[0])
    for k in range(len(pos)):
        err = checker.check(pos[k], quat[k], joints[k])
        assert err == (L.CARTESIAN_INVALID_FRAME if k == 1000 else None), k
        checker.error = None


def test_check_trajectory_uses_each_sample_period():
    # a 4 ms motion of 15 cm breaks the limits; the same samples stamped 1000 times slower do not
    pos, quat, _ = smooth_motion(duration=0.004)
    t = np.arange(len(pos)) * DT
    assert L.first_violation(t, pos, quat) == L.first_violation(DT, pos, quat)
    assert L.first_violation(DT, pos, quat) is not None
    assert L.first_violation(1000.0 * t, pos, quat) is None


def test_ripple_trips_the_joint_jerk_first():
    # a few micro-radians of ripple in the IK solution: the joint jerk limit is what trips
    rng = np.random.default_rng(3)
    pos, quat, joints = smooth_motion(duration=0.5)
    joints = (joints + 3e-6 * rng.standard_normal(joints.shape)
              * (np.arange(len(pos)) > 100)[:, None])
    k, err = L.first_violation(DT, pos, quat, joints)
    assert err == L.JOINT_ACCELERATION_DISCONTINUITY
    assert k > 100


def py(kernel):
    """The pure-Python original of a numba kernel (the kernel itself with NUMBA_DISABLE_JIT=1)."""
    return getattr(kernel, "py_func", kernel)


def test_compiled_and_python_kernels_agree():
    rng = np.random.default_rng(7)
    lim = L.LimitSpec().packed()
    pos, quat, joints = noisy_trajectory(rng, n=120, noise=1e-5)
    wrenches = rng.normal(0.0, 60.0, (len(pos), 6))
    s_c = np.zeros(L._S_SIZE)
    s_c[L._S_P:L._S_P + 3] = pos[0]
    s_c[L._S_Q:L._S_Q + 4] = quat[0]
    s_c[L._S_J:L._S_J + 7] = joints[0]
    s_p = s_c.copy()
    m_c = np.zeros(1, dtype=np.int64)
    m_p = np.zeros(1, dtype=np.int64)
    for k in range(len(pos)):
        use_w = bool(k % 2)
        a = L._check_step(s_c, pos[k], quat[k], joints[k], True, wrenches[k], use_w, lim, DT, m_c)
        b = py(L._check_step)(s_p, pos[k], quat[k], joints[k], True, wrenches[k], use_w, lim, DT,
                              m_p)
        assert a == b and m_c[0] == m_p[0]
        np.testing.assert_allclose(s_c, s_p, rtol=1e-12, atol=1e-9)
