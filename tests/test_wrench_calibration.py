"""The bias model of the robot's wrench estimate: the wrench a known mass error puts on the tool
is recovered by the fit from the poses the calibration visits, and removed by the wrench source."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from contact_skills.core.spatial import quat_mul, quat_rotate
from contact_skills.franka.wrench_calibration import (
    MAX_REST_SPEED,
    POSE_OFFSETS_DEG,
    CalibrationError,
    CalibrationRun,
    PoseSample,
    calibrate_wrench_bias,
    fit_wrench_bias,
    gravity_in_tcp,
    joint_travel,
    load_wrench_bias,
)
from contact_skills.franka.wrench_source import RobotWrench, robot_wrench_in_tcp
from contact_skills.hardware.connection import load_bias, parse_ft
from contact_skills.sim.panda import PANDA_Q_REST

DOWN = np.array([0.0, 1.0, 0.0, 0.0])  # the tool pointing down (180 deg about x)
DM, COM = 0.15, np.array([0.01, -0.02, 0.05])  # the mass the robot's model misses, TCP frame
OFFSET = np.array([0.8, -1.2, 0.4, 0.05, -0.03, 0.01])


def _about(axis: int, deg: float) -> np.ndarray:
    h = np.radians(deg) / 2
    q = np.zeros(4)
    q[0], q[1 + axis] = np.cos(h), np.sin(h)
    return q


def calibration_orientations() -> np.ndarray:
    """TCP orientations like those the calibration's poses give a tool pointing down: tilts of
    20 deg both ways about two axes, one turned by 60 deg about the tool axis."""
    tilts = [(0, 0), (1, 20), (1, -20), (0, 20), (0, -20)]
    qs = [quat_mul(DOWN, _about(axis, deg)) for axis, deg in tilts]
    qs.append(quat_mul(quat_mul(DOWN, _about(1, -20)), _about(2, 60)))
    return np.array(qs)


def estimate(q_O_TCP, dm=DM, com=COM, offset=OFFSET) -> list[float]:
    """libfranka's O_F_ext_hat_K for an unmodelled mass ``dm`` at ``com`` (TCP frame): the
    robot reports the wrench it exerts, minus the weight on the tool, in the base frame about the
    TCP; the offset is a constant wrench on the tool in the TCP frame."""
    weight_O = np.array([0.0, 0.0, -9.81 * dm])
    r_O = quat_rotate(q_O_TCP, com)
    on_tool_O = np.concatenate([weight_O, np.cross(r_O, weight_O)])
    on_tool_O += np.concatenate([quat_rotate(q_O_TCP, offset[:3]),
                                 quat_rotate(q_O_TCP, offset[3:])])
    return (-on_tool_O).tolist()


def test_the_pose_set_tilts_the_tool_about_two_axes_and_turns_it():
    offsets = np.array(POSE_OFFSETS_DEG)
    assert offsets.shape[1] == 7 and np.all(offsets[0] == 0) and np.all(offsets[-1] == 0)
    assert np.abs(offsets).max() <= 60 and np.abs(offsets[:, :4]).max() == 0  # wrist only


def test_the_fit_recovers_a_known_mass_and_centre_of_mass_error():
    Q = calibration_orientations()
    W = [robot_wrench_in_tcp(estimate(q), q) for q in Q]
    bias = fit_wrench_bias(Q, W, robot="fr3", tcp=(0, 0, 0.1))
    assert bias.mass == pytest.approx(DM, abs=1e-9)
    np.testing.assert_allclose(bias.com, COM, atol=1e-9)
    np.testing.assert_allclose(bias.force_offset + bias.moment_offset, OFFSET, atol=1e-9)
    assert max(bias.residual_rms) < 1e-9 and bias.poses == 6 and bias.condition < 100


def test_with_the_estimates_noise_the_fit_stays_close_and_its_residual_shows_the_noise():
    rng = np.random.default_rng(7)
    Q = calibration_orientations()
    noise = 0.01  # N and Nm: what one second's average leaves of the estimate's noise
    W = [robot_wrench_in_tcp(estimate(q), q) + rng.normal(0, noise, 6) for q in Q]
    bias = fit_wrench_bias(Q, W)
    assert bias.mass == pytest.approx(DM, abs=0.02)
    np.testing.assert_allclose(bias.com, COM, atol=0.02)
    assert 0.2 * noise < bias.residual_rms[0] < 2 * noise
    # away from the calibration's poses (another 10 deg tilt), the bias is predicted within
    # a few hundredths of a newton, where zeroing alone leaves the whole change of the weight
    q = quat_mul(DOWN, _about(0, 10))
    truth = robot_wrench_in_tcp(estimate(q), q)
    assert np.abs(bias.predict(q) - truth).max() < 0.05


def test_the_wrench_source_removes_the_bias_along_a_motion():
    Q = calibration_orientations()
    bias = fit_wrench_bias(Q, [robot_wrench_in_tcp(estimate(q), q) for q in Q])
    start, tilted = Q[0], quat_mul(DOWN, _about(1, 15))
    plain, calibrated = RobotWrench(), RobotWrench(bias)
    for source in (plain, calibrated):
        source.zero(SimpleNamespace(O_F_ext_hat_K=estimate(start)), start)
    at = SimpleNamespace(O_F_ext_hat_K=estimate(tilted))
    assert np.abs(plain.read(at, tilted)[:3]).max() > 0.3  # the weight turned with the tool
    np.testing.assert_allclose(calibrated.read(at, tilted), 0.0, atol=1e-9)
    # a push on the tool still reads in full
    push = np.array([0.0, 0.0, 5.0, 0.0, 0.0, 0.0])  # on the tool, TCP frame
    pushed = np.array(estimate(tilted)) - np.concatenate([quat_rotate(tilted, push[:3]),
                                                          np.zeros(3)])
    np.testing.assert_allclose(calibrated.read(SimpleNamespace(O_F_ext_hat_K=pushed), tilted),
                               push, atol=1e-9)


def test_poses_that_tilt_about_one_direction_only_do_not_identify_the_model():
    Q = np.array([DOWN, DOWN, DOWN])
    with pytest.raises(ValueError, match="non-parallel"):
        fit_wrench_bias(Q, np.zeros((3, 6)))
    with pytest.raises(ValueError, match="orientations"):
        fit_wrench_bias(Q, np.zeros((2, 6)))


def test_gravity_points_along_the_tool_axis_when_the_tool_points_down():
    np.testing.assert_allclose(gravity_in_tcp(DOWN), [0.0, 0.0, 9.81], atol=1e-12)


def test_a_calibration_file_round_trips_and_is_checked_against_robot_and_tcp(tmp_path):
    Q = calibration_orientations()
    bias = fit_wrench_bias(Q, [robot_wrench_in_tcp(estimate(q), q) for q in Q], robot="fr3",
                           tcp=(0.0, 0.0, 0.1))
    samples = tuple(PoseSample((0.0,) * 7, tuple(q), tuple(bias.predict(q)), (0.0,) * 6)
                    for q in Q)
    path = tmp_path / "cal.json"
    path.write_text(CalibrationRun(bias, samples).to_json())
    assert load_wrench_bias(path.read_text()) == bias
    assert load_bias(str(path), "fr3", (0.0, 0.0, 0.1)) == bias
    with pytest.raises(ValueError, match="TCP"):
        load_bias(str(path), "fr3", (0.0, 0.0, 0.2))
    with pytest.raises(ValueError, match="panda"):
        load_bias(str(path), "panda", (0.0, 0.0, 0.1))
    with pytest.raises(ValueError, match="calibration file"):
        load_wrench_bias('{"something": 1}')
    target = parse_ft(f"robot,calibration={path}")
    assert (target.kind, target.calibration) == ("robot", str(path))
    assert parse_ft("robot").calibration is None


class CreepingArm:
    """A fake arm for :func:`calibrate_wrench_bias`: after each move it creeps into its goal at
    ``creep`` rad/s for ``creep_time`` s, its joint 7 reading alternates by ``chatter`` rad from
    cycle to cycle, and ``push_at`` s after a move someone pushes it at 10 mrad/s. Its estimate
    is :func:`estimate` at the pose's orientation, 1 N off along z while it moves (the dynamic
    terms' error on a moving arm)."""

    robot_name = "fr3"
    config = SimpleNamespace(tcp_pos=(0.0, 0.0, 0.1))

    def __init__(self, creep: float, chatter: float = 0.0, creep_time: float = 0.5,
                 push_at: float = np.inf) -> None:
        self.creep, self.chatter, self.creep_time, self.push_at = (
            creep, chatter, creep_time, push_at)
        self.orientations = calibration_orientations()
        self.state = SimpleNamespace(joint_pos=PANDA_Q_REST.copy(), q=self.orientations[0])
        self.cycle = self.moved_at = self.moves = 0

    def read_state(self):
        return self.state

    def move_to_joint_positions(self, goal) -> None:
        self.goal, self.moved_at = np.asarray(goal, dtype=float), self.cycle
        self.state.q = self.orientations[self.moves % len(self.orientations)]
        self.moves += 1

    def idle_states(self):
        while True:
            self.cycle += 1
            t = (self.cycle - self.moved_at) * 1e-3
            moving = t < self.creep_time or t > self.push_at
            q = self.goal.copy()
            q[5] += -self.creep * max(self.creep_time - t, 0.0) + 1e-2 * max(t - self.push_at, 0)
            q[6] += self.chatter / 2 * (-1) ** self.cycle
            self.state.joint_pos = q
            wrench = np.array(estimate(self.state.q))
            wrench[2] += 1.0 if moving else 0.0
            yield SimpleNamespace(time=self.cycle * 1e-3, O_F_ext_hat_K=wrench.tolist())


@pytest.mark.parametrize("arm", [
    {"creep": 0.9 * MAX_REST_SPEED},
    {"creep": 0.0, "creep_time": 0.0, "chatter": 3e-4},
], ids=["creeping at 90 % of the bound", "chatter over the bound"])
def test_an_arm_creeping_into_its_goal_is_waited_for_and_cycle_chatter_is_no_motion(arm):
    """Creeping at 90 % of the bound the arm is still moving, and an estimate averaged then
    would carry the moving arm's 1 N; a reading that alternates from cycle to cycle (franka-sim's
    joint 7 does, by 0.16 mrad) is no motion, even by more than a window's bound."""
    run = calibrate_wrench_bias(CreepingArm(**arm), POSE_OFFSETS_DEG[:6], settle=0.0, average=0.05)
    assert run.bias.mass == pytest.approx(DM, abs=1e-6)
    np.testing.assert_allclose(run.bias.com, COM, atol=1e-6)
    assert joint_travel(np.tile([[0.0] * 6 + [3e-4], [0.0] * 7], (25, 1))) == 0.0


def test_an_arm_pushed_while_the_estimate_is_averaged_fails_the_calibration():
    with pytest.raises(CalibrationError, match="moved by .* while the estimate was averaged"):
        calibrate_wrench_bias(CreepingArm(creep=0.0, creep_time=0.0, push_at=0.1),
                              settle=0.0, average=0.2)
