"""The command path of libfranka 0.9.2's Robot::control (robot/command_path.py, lowpass_filter.py):
the low-pass on its definition, the off switches, and the order low-pass then rate limiter."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_limits import DT, P0, Q0, py

from contact_skills.core import spatial
from contact_skills.robot import lowpass_filter as F
from contact_skills.robot import rate_limiting as R
from contact_skills.robot.command_path import CommandPath

RAW = {"limit_rate": False, "cutoff_frequency": F.K_MAX_CUTOFF_FREQUENCY}
"""pylibfranka's active control: neither stage."""


def test_defaults_are_libfranka_0_9_2():
    # robot.h @0.9.2 lines 374-378, lowpass_filter.h lines 17 and 21
    assert (F.K_DEFAULT_CUTOFF_FREQUENCY, F.K_MAX_CUTOFF_FREQUENCY) == (100.0, 1000.0)
    path = CommandPath()
    assert path.limit_rate is True and path.cutoff_frequency == 100.0
    assert not path.passthrough


def test_lowpass_gain_is_the_first_order_discretisation():
    a = 2 * math.pi * 100.0 * DT
    assert F.lowpass_gain(DT, 100.0) == pytest.approx(a / (1 + a), rel=1e-15)
    assert CommandPath().gain == pytest.approx(0.3859, abs=1e-4)
    for bad in (0.0, -5.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="cutoff_frequency"):
            F.lowpass_gain(DT, bad)
        with pytest.raises(ValueError, match="cutoff_frequency"):
            CommandPath(cutoff_frequency=bad)
    with pytest.raises(ValueError, match="sample_time"):
        F.lowpass_gain(-DT, 100.0)


def test_off_means_sent_as_it_is():
    path = CommandPath(**RAW)
    assert path.passthrough
    path.reset(P0, Q0)
    jump_p, flipped_q = P0 + [0.05, 0.0, 0.0], -spatial.quat_from_rotvec([0.3, 0.0, 0.0])
    path(jump_p, flipped_q)
    np.testing.assert_array_equal(path.p_c, jump_p)
    np.testing.assert_array_equal(path.q_c, flipped_q)
    # libfranka filters below kMaxCutoffFrequency only (control_loop.cpp line 232)
    assert CommandPath(limit_rate=False, cutoff_frequency=5000.0).passthrough
    assert not CommandPath(limit_rate=False, cutoff_frequency=999.0).passthrough


def test_position_step_is_the_geometric_lowpass_response():
    path = CommandPath(limit_rate=False, cutoff_frequency=30.0)
    g = F.lowpass_gain(DT, 30.0)
    path.reset(np.zeros(3), Q0)
    step = np.array([0.01, -0.02, 0.005])
    for k in range(1, 60):
        path(step, Q0)
        # filtered against the previous *filtered* command: y_k = (1 - (1 - g)^k) y
        np.testing.assert_allclose(path.p_c, (1 - (1 - g) ** k) * step, rtol=1e-12)
        np.testing.assert_allclose(path.q_c, Q0, atol=1e-15)


def test_orientation_step_is_slerped_on_the_shorter_way():
    path = CommandPath(limit_rate=False, cutoff_frequency=50.0)
    g = F.lowpass_gain(DT, 50.0)
    path.reset(P0, Q0)
    axis = np.array([0.6, 0.0, 0.8])
    target = spatial.quat_mul(spatial.quat_from_rotvec(1.2 * axis), Q0)
    for k in range(1, 40):
        path(P0, -target if k % 2 else target)  # either sign: the same rotation
        rv = spatial.quat_to_rotvec(spatial.quat_mul(path.q_c, spatial.quat_conj(Q0)))
        # on the great circle from Q0 to the target, at the fraction 1 - (1 - g)^k of the angle
        np.testing.assert_allclose(rv, (1 - (1 - g) ** k) * 1.2 * axis, atol=1e-12)
        assert np.dot(path.q_c, Q0) > 0  # stays on the last command's hemisphere
        assert abs(np.linalg.norm(path.q_c) - 1) < 1e-15
        np.testing.assert_array_equal(path.p_c, P0)


def test_slerp_of_nearly_equal_quaternions_is_the_linear_blend():
    tiny = spatial.quat_mul(spatial.quat_from_rotvec([1e-9, 0.0, 0.0]), Q0)
    _, q = F.cartesian_lowpass_filter(P0, tiny, P0, Q0, 100.0)
    g = F.lowpass_gain(DT, 100.0)
    blend = (1 - g) * Q0 + g * tiny
    np.testing.assert_allclose(q, blend / np.linalg.norm(blend), atol=1e-15)


def test_compiled_and_python_lowpass_agree():
    rng = np.random.default_rng(3)
    for _ in range(30):
        x = np.concatenate([rng.normal(size=3), spatial.quat_normalize(rng.normal(size=4))])
        p_last, q_last = rng.normal(size=3), spatial.quat_normalize(rng.normal(size=4))
        out_c, out_p = np.empty(7), np.empty(7)
        assert F._lowpass_pose(0.2, x, p_last, q_last, out_c)
        assert py(F._lowpass_pose)(0.2, x, p_last, q_last, out_p)
        np.testing.assert_allclose(out_c, out_p, rtol=1e-13, atol=1e-15)


def test_lowpass_first_then_rate_limiter():
    path = CommandPath()  # libfranka's defaults: both on
    path.reset(P0, Q0)
    target_p = P0 + np.array([0.005, 0.0, -0.002])
    target_q = spatial.quat_mul(spatial.quat_from_rotvec([0.0, 0.2, 0.0]), Q0)
    for _ in range(30):
        p_last, q_last, tw, acc = path.p_c.copy(), path.q_c.copy(), path.twist, path.acceleration
        path(target_p, target_q)
        # control_loop.cpp @0.9.2 lines 232-242: filter against O_T_EE_c, then limit
        p_f, q_f = F.cartesian_lowpass_filter(target_p, target_q, p_last, q_last)
        p_l, q_l, tw_l = R.limit_rate(p_f, q_f, p_last, q_last, tw, acc)
        np.testing.assert_array_equal(path.p_c, p_l)
        np.testing.assert_array_equal(path.q_c, q_l)
        np.testing.assert_array_equal(path.twist, tw_l)


def test_the_order_matters_on_a_step():
    """From rest, the limiter passes ``j_max dt^3`` of whatever it is given, so filtering after it
    would scale that first step by ``g``; libfranka's order does not."""
    path = CommandPath()
    path.reset(P0, Q0)
    path(P0 + [0.005, 0.0, 0.0], Q0)
    first = R.CARTESIAN_POSE_LIMITS[2] * DT**3
    np.testing.assert_allclose(path.p_c - P0, [first, 0.0, 0.0], rtol=1e-9, atol=1e-18)
    p_l, q_l, _ = R.limit_rate(P0 + [0.005, 0.0, 0.0], Q0, P0, Q0, np.zeros(6), np.zeros(6))
    p_other, _ = F.cartesian_lowpass_filter(p_l, q_l, P0, Q0)
    assert p_other[0] - P0[0] < 0.5 * first


def test_reset_starts_at_rest():
    path = CommandPath()
    path.reset(P0, Q0)
    for _ in range(50):
        path(P0 + [0.01, 0.0, 0.0], Q0)
    assert np.linalg.norm(path.twist) > 0.1
    here = path.p_c.copy()
    path.reset(here, path.q_c.copy())
    np.testing.assert_array_equal(path.twist, 0.0)
    np.testing.assert_array_equal(path.acceleration, 0.0)
    path(here, path.q_c.copy())
    np.testing.assert_allclose(path.p_c, here, rtol=0, atol=1e-15)  # at rest it stays put


def test_invalid_command_raises_and_leaves_the_pose():
    for kw in ({}, {"limit_rate": False}, {"cutoff_frequency": 1000.0}):
        path = CommandPath(**kw)
        path.reset(P0, Q0)
        with pytest.raises(ValueError, match="not finite"):
            path([np.nan, 0.0, 0.0], Q0)
        np.testing.assert_array_equal(path.p_c, P0)
        np.testing.assert_array_equal(path.q_c, Q0)


def test_writes_into_given_buffers():
    buf = np.zeros(7)
    path = CommandPath(p_c=buf[:3], q_c=buf[3:])
    path.reset(P0, Q0)
    path(P0 + [0.001, 0.0, 0.0], Q0)
    np.testing.assert_array_equal(buf[:3], path.p_c)
    assert buf[0] > P0[0]
    with pytest.raises(ValueError, match="contiguous float64"):
        CommandPath(p_c=np.zeros(3, dtype=np.float32))


def test_resume_goes_on_from_the_robot_s_extrapolated_command():
    """After a missed cycle the robot extrapolated a command of its own; the limiter then starts
    from the robot's record of it (as libfranka's reads O_T_EE_c, O_dP_EE_c, O_ddP_EE_c each
    cycle): a steady 0.05 m/s stream resumed from there passes unchanged, while the path that
    goes on from the last command it sent limits the two-cycle step (an acceleration of
    v / dt)."""
    v = np.array([0.05, 0.0, 0.0])
    resumed, stale = (CommandPath(cutoff_frequency=1000.0) for _ in range(2))
    x = np.clip(np.arange(1, 400) / 300.0, 0.0, 1.0)
    speed = x**3 * (10 - 15 * x + 6 * x * x)  # a smooth start up to the steady speed
    stream = P0 + np.cumsum(speed)[:, None] * v * DT
    for path in (resumed, stale):
        path.reset(P0, Q0)
        for p in stream:
            path(p, Q0)
    p_sent, twist = resumed.p_c.copy(), resumed.twist
    np.testing.assert_allclose(twist[:3], v, rtol=1e-6)
    extrapolated = p_sent + twist[:3] * DT  # the robot's command for the cycle it missed
    resumed.resume(extrapolated, Q0, twist, resumed.acceleration)
    target = p_sent + 2 * v * DT
    for path in (resumed, stale):
        path(target, Q0)
    np.testing.assert_allclose(resumed.p_c, target, rtol=0, atol=1e-9)
    assert np.linalg.norm(stale.p_c - target) > 1e-6  # limited: short of the robot's time
