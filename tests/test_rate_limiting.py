"""libfranka 0.9.2's Cartesian rate limiter (robot/rate_limiting.py): its constants, what it does
to feasible and infeasible streams, and the limitation it inherits at the velocity limit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_limits import DT, P0, Q0, py, smooth_motion

from contact_skills.core import spatial
from contact_skills.robot import limits as L
from contact_skills.robot import rate_limiting as R
from contact_skills.robot.command_path import CommandPath
from contact_skills.robot.interface import DT as FCI_DT
from contact_skills.robot.models import FR3, PANDA

RL = R.CARTESIAN_POSE_LIMITS


def limiter() -> CommandPath:
    """The command path with only the rate limiter on (the low-pass off, as at 1000 Hz)."""
    return CommandPath(limit_rate=True, cutoff_frequency=1000.0)


def differences(pos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Norms of the backward-difference velocity, acceleration, jerk of a stream from rest."""
    v = np.diff(pos, axis=0) / DT
    v = np.vstack([np.zeros((1, v.shape[1])), v])
    a = np.diff(v, axis=0, prepend=0.0) / DT
    j = np.diff(a, axis=0, prepend=0.0) / DT
    return (np.linalg.norm(v, axis=1), np.linalg.norm(a, axis=1), np.linalg.norm(j, axis=1))


def test_compiled_and_python_kernels_agree():
    rng = np.random.default_rng(7)
    for _ in range(50):
        v, vl, al = rng.normal(0, 1.0, (3, 6))
        out_c, out_p = np.zeros(6), np.zeros(6)
        R._limit_rate_vec3(RL[0], RL[1], RL[2], v, vl, al, 3, out_c)
        py(R._limit_rate_vec3)(RL[0], RL[1], RL[2], v, vl, al, 3, out_p)
        np.testing.assert_allclose(out_c, out_p, rtol=1e-12, atol=1e-12)


def test_constants_are_libfranka_0_9_2():
    # rate_limiting.h @0.9.2 lines 18-90, rate_limiting.cpp lines 224-229, by hand
    assert R.K_DELTA_T == FCI_DT == 1e-3
    assert (R.K_LIMIT_EPS, R.K_TOL_NUMBER_PACKETS_LOST) == (1e-3, 3.0)
    assert R.K_FACTOR_CARTESIAN_ROTATION_POSE_INTERFACE == 0.99
    assert R.K_NORM_EPS == np.finfo(float).eps
    np.testing.assert_allclose(RL, [1.960003, 12.999, 6499.999,
                                    0.99 * 2.424003, 0.99 * 24.999, 0.99 * 12499.999], rtol=1e-12)


def test_limits_start_from_the_datasheet_except_translational_velocity():
    # libfranka 0.9.2 starts from 2.0 m/s, the Panda datasheet (models.PANDA) lists 1.7 m/s
    raw = [PANDA.max_translational_acceleration, PANDA.max_translational_jerk,
           PANDA.max_rotational_velocity, PANDA.max_rotational_acceleration,
           PANDA.max_rotational_jerk]
    translational, rotational, _ = R._START_VALUES["panda"]
    assert (translational[1:] + rotational) == tuple(raw)
    assert translational[0] == 2.0 > PANDA.max_translational_velocity


def test_fr3_limits_are_its_datasheet_values_with_no_lost_packets():
    # libfranka >= 0.10 (the FR3's): the FR3 datasheet (models.FR3), kTolNumberPacketsLost = 0
    raw = np.array([FR3.max_translational_velocity, FR3.max_translational_acceleration,
                    FR3.max_translational_jerk, FR3.max_rotational_velocity,
                    FR3.max_rotational_acceleration, FR3.max_rotational_jerk])
    expected = raw - R.K_LIMIT_EPS
    expected[3:] *= R.K_FACTOR_CARTESIAN_ROTATION_POSE_INTERFACE
    np.testing.assert_allclose(R.rate_limiter_limits("fr3"), expected, rtol=1e-12)
    np.testing.assert_array_equal(R.rate_limiter_limits("panda"), RL)
    with pytest.raises(ValueError, match="known"):
        R.rate_limiter_limits("ur5")


def test_the_fr3_path_keeps_a_jump_within_the_fr3_limits_the_panda_path_breaks():
    fr3_check = L.LimitSpec.for_robot("fr3")
    target = P0 + np.array([0.005, 0.0, 0.0])
    found = {}
    for robot in ("panda", "fr3"):
        path = CommandPath(limit_rate=True, cutoff_frequency=1000.0, robot=robot)
        path.reset(P0, Q0)
        checker = L.FCILimitChecker(fr3_check)
        checker.reset(P0, Q0)
        for _ in range(400):
            path(target, Q0)
            if checker.check(path.p_c, path.q_c) is not None:
                break
        found[robot] = checker.error
    assert found == {"panda": L.CARTESIAN_ACCELERATION_DISCONTINUITY, "fr3": None}


def test_passes_a_smooth_motion_unchanged():
    pos, quat, _ = smooth_motion(duration=1.0)
    lim = limiter()
    lim.reset(pos[0], quat[0])
    for k in range(len(pos)):
        lim(pos[k], quat[k])
        np.testing.assert_allclose(lim.p_c, pos[k], atol=1e-12)
        np.testing.assert_allclose(lim.q_c, quat[k], atol=1e-10)


def test_a_5mm_one_cycle_jump_stays_within_libfranka_limits():
    lim = limiter()
    checker = L.FCILimitChecker()
    lim.reset(P0, Q0)
    checker.reset(P0, Q0)
    target = P0 + np.array([0.005, 0.0, 0.0])
    # unlimited, the jump stops the robot at once
    assert checker.check(target, Q0) == L.CARTESIAN_ACCELERATION_DISCONTINUITY
    checker.reset(P0, Q0)
    xs = [P0.copy()]
    for _ in range(400):
        lim(target, Q0)
        assert checker.check(lim.p_c, lim.q_c) is None
        xs.append(lim.p_c.copy())
    v, a, j = differences(np.array(xs))
    tol = 1 + 1e-9
    assert v.max() <= RL[0] and a.max() <= RL[1] * tol and j.max() <= RL[2] * tol
    assert a.max() > 0.99 * RL[1]  # it does use the acceleration it is allowed
    # from rest it heads for the target at the jerk limit: x = j t^3 / 6 while a ramps up
    x = np.array(xs)[:, 0] - P0[0]
    v0 = RL[2] * DT * DT
    v1 = v0 + min(2 * RL[2] * DT, RL[1]) * DT
    np.testing.assert_allclose(x[1:3], [v0 * DT, (v0 + v1) * DT], rtol=1e-9)
    # it limits derivatives and plans no stop: a held step is overshot and circled (the "rate
    # limiters make the robot unstable" behaviour Franka acknowledged in franka_ros#22)
    assert x.max() > 0.005
    np.testing.assert_allclose(lim.q_c, Q0, atol=1e-15)


def test_a_rotation_jump_uses_the_pose_interface_rotational_limits():
    lim = limiter()
    lim.reset(P0, Q0)
    target = spatial.quat_mul(spatial.quat_from_rotvec([0.0, 0.0, 0.05]), Q0)
    rv = [np.zeros(3)]
    for _ in range(200):
        lim(P0, target)
        rv.append(spatial.quat_to_rotvec(spatial.quat_mul(lim.q_c, spatial.quat_conj(Q0))))
        np.testing.assert_array_equal(lim.p_c, P0)
    w, a, j = differences(np.array(rv))
    tol = 1 + 1e-9
    assert w.max() <= RL[3] and a.max() <= RL[4] * tol and j.max() <= RL[5] * tol
    # the first step is the jerk limit times 0.99, about the commanded axis
    np.testing.assert_allclose(rv[1], [0.0, 0.0, RL[5] * DT**3], rtol=1e-9)


def test_passes_velocities_the_datasheet_check_rejects():
    """libfranka's 2.0 m/s base lets 1.8 m/s through; the FCI check (1.7 m/s) stops it, as on the
    real robot."""
    lim = limiter()
    checker = L.FCILimitChecker()
    lim.reset(P0, Q0)
    checker.reset(P0, Q0)
    speed = 1.8
    t = np.arange(1, 2000) * DT
    s = np.minimum(t / 0.5, 1.0)
    ramp = s**3 * (10 - 15 * s + 6 * s * s)  # minimum-jerk speed-up in 0.5 s, then cruise
    x = np.cumsum(speed * ramp) * DT
    errors = set()
    for xk in x:
        lim(P0 + [xk, 0.0, 0.0], Q0)
        errors.add(checker.check(lim.p_c, lim.q_c))
    assert abs(lim.twist[0] - speed) < 1e-6  # passed unchanged by the limiter
    assert L.CARTESIAN_VELOCITY_LIMITS_VIOLATION in errors


def test_pure_limit_rate_matches_the_path_step():
    lim = limiter()
    lim.reset(P0, Q0)
    target_p = P0 + np.array([0.0, 0.02, 0.0])
    target_q = spatial.quat_mul(spatial.quat_from_rotvec([0.1, 0.0, 0.0]), Q0)
    for _ in range(5):
        p_last, q_last, tw, acc = lim.p_c.copy(), lim.q_c.copy(), lim.twist, lim.acceleration
        lim(target_p, -target_q)
        p2, q2, tw2 = R.limit_rate(target_p, -target_q, p_last, q_last, tw, acc)
        np.testing.assert_array_equal(lim.p_c, p2)
        np.testing.assert_array_equal(lim.q_c, q2)
        np.testing.assert_array_equal(lim.twist, tw2)
        np.testing.assert_array_equal(lim.acceleration, (tw2 - tw) / DT)


def test_rejects_what_libfranka_throws_on():
    zero6 = np.zeros(6)
    with pytest.raises(ValueError, match="not finite"):
        R.limit_rate([np.nan, 0, 0], Q0, P0, Q0, zero6, zero6)
    with pytest.raises(ValueError, match="unit quaternion"):
        R.limit_rate(P0, 1.01 * Q0, P0, Q0, zero6, zero6)


def test_inherits_libfranka_jerk_gap_at_the_velocity_limit():
    """Documented limitation, kept for fidelity: at the velocity limit libfranka's limitRate can
    itself break the jerk limit. Its safe acceleration, (j_max / a_max) times the distance to the
    velocity sphere along the acceleration direction, collapses to zero when that direction turns
    outward, so a large acceleration vanishes in one cycle."""
    p_last = np.zeros(3)
    twist = np.array([RL[0] * (1 - 1e-9), 0.0, 0.0, 0.0, 0.0, 0.0])  # cruising at the limit
    accel = np.array([-6.0, 10.0, 0.0, 0.0, 0.0, 0.0])  # braking and turning
    p_cmd = p_last + (twist[:3] + np.array([1.0, 0.0, 0.0])) * DT  # asks for more speed
    _, _, twist_new = R.limit_rate(p_cmd, Q0, p_last, Q0, twist, accel)
    jerk = np.linalg.norm((twist_new[:3] - twist[:3]) / DT - accel[:3]) / DT
    assert jerk > RL[2]


segments = st.lists(
    st.tuples(
        st.lists(st.floats(-0.05, 0.05), min_size=3, max_size=3),  # position offset (m)
        st.lists(st.floats(-0.6, 0.6), min_size=3, max_size=3),  # rotation vector (rad)
        st.integers(1, 40),  # cycles held
    ),
    min_size=1,
    max_size=12,
)

# stay off both the limiter's own velocity limit (its jerk gap) and the datasheet's 1.7 m/s
_V_STOP = 0.95 * min(RL[0], PANDA.max_translational_velocity)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(segments=segments, jitter=st.floats(0.0, 1e-3), seed=st.integers(0, 2**16))
def test_rate_limited_stream_always_passes(segments, jitter, seed):
    """Whatever the commanded stream (jumps, holds, jitter, sign flips), the limited one meets
    every limit, as long as it stays off the velocity limits (see the tests above)."""
    rng = np.random.default_rng(seed)
    lim = limiter()
    checker = L.FCILimitChecker()
    lim.reset(P0, Q0)
    checker.reset(P0, Q0)
    for dp, rv, hold in segments:
        q_t = spatial.quat_mul(spatial.quat_from_rotvec(rv), Q0)
        for _ in range(hold):
            v = checker.velocity
            if np.linalg.norm(v[:3]) > _V_STOP or np.linalg.norm(v[3:]) > 0.95 * RL[3]:
                return  # the limiter's own jerk gap starts here
            p_c = P0 + np.asarray(dp) + jitter * rng.standard_normal(3)
            q_c = spatial.quat_normalize(spatial.quat_mul(
                spatial.quat_from_rotvec(jitter * rng.standard_normal(3)), q_t))
            if rng.random() < 0.2:
                q_c = -q_c  # sign flips are the same rotation
            lim(p_c, q_c)
            err = checker.check(lim.p_c, lim.q_c)
            assert err is None, (err, checker.velocity, checker.acceleration)
