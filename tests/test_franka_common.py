"""What the libfranka backends share, without a robot: errors, frames, wrench sources, guard,
log."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from contact_skills.core.spatial import matrix_to_quat, quat_to_matrix
from contact_skills.franka import base as F
from contact_skills.franka.wrench_source import RobotWrench, shift_wrench
from contact_skills.robot.limits import (
    CARTESIAN_ACCELERATION_DISCONTINUITY,
    CARTESIAN_VELOCITY_DISCONTINUITY,
)

QS = np.roll(Rotation.random(20, random_state=3).as_quat(), 1, axis=-1)


def test_error_name_takes_the_simulations_first_of_the_listed_flags():
    msg = ('libfranka: Move command aborted: motion aborted by reflex! '
           '["cartesian_motion_generator_velocity_discontinuity", '
           '"cartesian_motion_generator_acceleration_discontinuity"]')
    assert F.error_name(msg) == CARTESIAN_ACCELERATION_DISCONTINUITY
    one = 'aborted by reflex! ["cartesian_motion_generator_velocity_discontinuity"]'
    assert F.error_name(one) == CARTESIAN_VELOCITY_DISCONTINUITY
    # flags the simulation does not model keep their libfranka name; the state fills a gap
    assert F.error_name('reflex! ["joint_reflex"]') == "joint_reflex"
    assert F.error_name("libfranka: UDP receive: Timeout", ["communication_constraints_violation"]
                        ) == "communication_constraints_violation"
    assert F.error_name("something else") == "control_exception"


def test_flags_set_reads_a_bindings_errors_object():
    errors = SimpleNamespace(cartesian_reflex=True, joint_reflex=False, power_limit_violation=True)
    assert sorted(F.flags_set(errors)) == ["cartesian_reflex", "power_limit_violation"]


def test_column_major_round_trip_and_sign_continuity():
    p = np.array([0.3, -0.1, 0.5])
    for q in QS:
        m = np.asarray(F.column_major(p, q)).reshape(4, 4).T  # libfranka stores columns
        np.testing.assert_allclose(m[:3, :3], quat_to_matrix(q), atol=1e-15)
        np.testing.assert_allclose(m[:3, 3], p)
        np.testing.assert_allclose(m[3], [0, 0, 0, 1])
        p2, q2 = F.pose_of(F.column_major(p, q))
        np.testing.assert_allclose(p2, p)
        np.testing.assert_allclose(q2, matrix_to_quat(quat_to_matrix(q)), atol=1e-14)
        _, q3 = F.pose_of(F.column_major(p, q), q_ref=-q2)  # kept on the reference's side
        np.testing.assert_allclose(q3, -q2, atol=1e-14)


def test_robot_wrench_is_the_negated_estimate_in_the_tcp_frame_less_its_zero():
    q = QS[0]
    R = quat_to_matrix(q)
    bias = np.array([1.4, -0.3, 1.7, 0.0, 0.4, -0.1])  # what the estimate reads with no load
    push = np.array([0.0, 0.0, 5.0, 0.2, 0.0, 0.0])  # environment on the tool, TCP frame
    # libfranka reports the robot's wrench on its surroundings, in the base frame
    estimate = -np.concatenate([R @ push[:3], R @ push[3:]])
    source = RobotWrench()
    source.zero(SimpleNamespace(O_F_ext_hat_K=bias), q)
    got = source.read(SimpleNamespace(O_F_ext_hat_K=bias + estimate), q)
    np.testing.assert_allclose(got, push, atol=1e-12)


def test_shift_wrench_moves_the_moment_to_the_new_point():
    # a 10 N force along x at the sensor origin; the TCP 0.1 m along the sensor's z, same axes
    w = shift_wrench([10.0, 0, 0, 0, 0, 0], [0, 0, 0.1], np.eye(3))
    np.testing.assert_allclose(w, [10.0, 0, 0, 0, -1.0, 0])  # m = (-r) x f
    # rotated TCP: forces and moments re-expressed, nothing else
    Rz = quat_to_matrix([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])  # 90 deg about z
    np.testing.assert_allclose(shift_wrench([1.0, 0, 0, 0, 0, 2.0], np.zeros(3), Rz),
                               [0, -1.0, 0, 0, 0, 2.0], atol=1e-15)


def test_guard_stops_outside_the_box_and_above_the_force():
    g = F.Guard(box_min=(0.2, -0.3, 0.0), box_max=(0.7, 0.3, 0.6), max_force=30.0)
    inside, calm = np.array([0.5, 0.0, 0.3]), np.zeros(6)
    assert g.violation(inside, calm) is None
    assert g.violation(np.array([0.5, 0.0, -0.01]), calm) == F.WORKSPACE_VIOLATION
    assert g.violation(inside, np.array([20.0, 25.0, 0, 0, 0, 0])) == F.FORCE_LIMIT_VIOLATION
    assert g.violation(inside, np.full(6, np.nan)) == F.FORCE_LIMIT_VIOLATION
    assert F.Guard().violation(np.array([9.0, 9.0, 9.0]), calm) is None  # no box by default
    with pytest.raises(ValueError, match="both corners"):
        F.Guard(box_min=(0, 0, 0))
    with pytest.raises(ValueError, match="empty"):
        F.Guard(box_min=(0, 0, 0), box_max=(1, -1, 1))


def test_config_validation_and_collision_defaults():
    c = F.CollisionBehavior()
    assert c.upper_force == (100.0, 100.0, 100.0, 30.0, 30.0, 30.0)
    assert c.lower_force == tuple(x / 2 for x in c.upper_force)
    assert c.upper_torque == (87.0,) * 4 + (12.0,) * 3
    with pytest.raises(ValueError):
        F.CollisionBehavior(lower_force=(200.0,) * 6)
    with pytest.raises(ValueError, match="host"):
        F.FrankaConfig("")
    with pytest.raises(ValueError, match="unit"):
        F.FrankaConfig("172.16.0.2", tcp_quat=(1.0, 1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="joint_move_retries must be >= 0, got -1"):
        F.FrankaConfig("172.16.0.2", joint_move_retries=-1)
    cfg = F.FrankaConfig("172.16.0.2", tcp_pos=(0, 0, 0.1))
    np.testing.assert_allclose(cfg.F_T_TCP[:3, 3], [0, 0, 0.1])
    load = F.Load.solid_cylinder(0.5, 0.04, 0.1, com_z=0.05)
    assert load.com == (0.0, 0.0, 0.05) and load.inertia[8] == pytest.approx(0.5 * 0.04**2 / 2)


def test_joint_moves_respect_the_fraction_of_the_limits():
    q0, q1 = np.zeros(7), np.array([0.5, 0, 0, 0, 0, 0, 0])
    T = F.joint_move_duration(q0, q1, "fr3", 0.2)
    assert 1.875 * 0.5 / T <= 0.2 * 2.62 + 1e-12  # peak velocity
    assert 5.774 * 0.5 / T**2 <= 0.2 * 10.0 + 1e-12  # peak acceleration
    assert F.joint_move_duration(q0, q0, "fr3", 0.2) == 0.1
    with pytest.raises(ValueError, match="outside"):
        F.check_joint_goal(np.zeros(7), "fr3")  # joint 4 must be negative, joint 6 above 0.54


def test_cycle_log_grows_and_summarises_the_timing():
    log = F.CycleLog(capacity=2)
    for k in range(5):
        fs = SimpleNamespace(time=k * 1e-3, q=[k] * 7, dq=[0] * 7, q_d=[k] * 7,
                             O_T_EE_c=list(np.eye(4).ravel()), O_F_ext_hat_K=[0] * 6,
                             control_command_success_rate=1.0)
        period = 2e-3 if k == 3 else 1e-3  # the robot lost one cycle before state 3
        log.append(fs, wall=k * 1e-3 + (2e-3 if k == 4 else 0.0), period=period)
    a = log.arrays()
    assert a["q"].shape == (5, 7) and a["time"].shape == (5,)
    t = log.timing()
    assert t["cycles"] == 5 and t["lost_cycles"] == 1 and t["late_cycles"] == 1
    assert t["host_period_max_ms"] == pytest.approx(3.0)
