"""The Panda backend at the bindings boundary: against a stand-in of ``panda_py.libfranka``.

franka-sim speaks only the FR3's protocol (libfranka 0.9.2 refuses its state), so the Panda
backend is tested against a fake module with the calls panda-python's bindings offer: the
callback loop ``control_cartesian_pose`` (run here, as there, in the backend's worker thread),
the setters, ``RuntimeError`` with libfranka's message on a reflex. It tracks every command
exactly and refuses a one-cycle jump over 1 mm, as the robot's discontinuity check would.
"""

from __future__ import annotations

import threading
from types import SimpleNamespace

import numpy as np
import pytest

from contact_skills.core.spatial import pose_to_transform
from contact_skills.franka.base import FrankaConfig, Load
from contact_skills.franka.panda import PandaRobot
from contact_skills.robot.limits import CARTESIAN_VELOCITY_DISCONTINUITY
from contact_skills.sim.panda import PANDA_Q_REST

# the Franka Hand's flange -> nominal EE in Desk: -45 deg about z, 0.1034 m along it
F_T_NE = pose_to_transform([0, 0, 0.1034], [np.cos(-np.pi / 8), 0, 0, np.sin(-np.pi / 8)])
O_T_F0 = pose_to_transform([0.3, 0.0, 0.5], [0.0, 1.0, 0.0, 0.0])  # flange down
REFLEX = ('libfranka: Move command aborted: motion aborted by reflex! '
          '["cartesian_motion_generator_velocity_discontinuity"]')


def cm(T) -> list[float]:
    return np.asarray(T).T.ravel().tolist()


def mat(values) -> np.ndarray:
    return np.asarray(values, dtype=float).reshape(4, 4).T


class Command:
    def __init__(self, values, *_):
        self.values = list(values)
        self.motion_finished = False


class FakeRobot:
    """A Panda that tracks exactly, behind panda_py.libfranka's calls."""

    def __init__(self, host, realtime):
        self.host, self.realtime = host, realtime
        self.O_T_F = O_T_F0.copy()
        self.NE_T_EE = np.eye(4)
        self.EE_T_K = None
        self.q = np.array(PANDA_Q_REST)
        self.mode = "idle"
        self.errors = SimpleNamespace()
        self.calls: list[tuple] = []
        self.sent: list[np.ndarray] = []  # every Cartesian command, as 4x4
        self.threads: set[str] = set()
        self.time = 0.0

    # setters
    def set_collision_behavior(self, *args):
        self.calls.append(("collision", args))

    def set_load(self, *args):
        self.calls.append(("load", args))

    def set_ee(self, NE_T_EE):
        self.NE_T_EE = mat(NE_T_EE)

    def set_k(self, EE_T_K):
        self.EE_T_K = mat(EE_T_K)

    def load_model(self):
        return SimpleNamespace(zero_jacobian=lambda frame, fs: [0.0] * 42)

    def automatic_error_recovery(self):
        self.mode, self.errors = "idle", SimpleNamespace()

    # state
    def state(self, commanded=None):
        F_T_EE = F_T_NE @ self.NE_T_EE
        O_T_EE = self.O_T_F @ F_T_EE
        self.time += 1e-3
        return SimpleNamespace(
            O_T_EE=cm(O_T_EE), O_T_EE_c=cm(O_T_EE if commanded is None else commanded),
            O_T_EE_d=cm(O_T_EE), F_T_NE=cm(F_T_NE), F_T_EE=cm(F_T_EE), q=self.q.tolist(),
            dq=[0.0] * 7, q_d=self.q.tolist(), O_F_ext_hat_K=[0.0] * 6, time=self.time,
            robot_mode=self.mode, last_motion_errors=self.errors,
            control_command_success_rate=1.0)

    def read_once(self):
        return self.state()

    # loops
    def control_cartesian_pose(self, callback, controller_mode, limit_rate, cutoff_frequency):
        self.calls.append(("cartesian", (controller_mode, limit_rate, cutoff_frequency)))
        self.threads.add(threading.current_thread().name)
        self.mode = "move"
        F_T_EE = F_T_NE @ self.NE_T_EE
        last = self.O_T_F @ F_T_EE
        while True:
            cmd = callback(self.state(last), 1e-3)
            T = mat(cmd.values)
            self.sent.append(T)
            if np.linalg.norm(T[:3, 3] - last[:3, 3]) > 1e-3:
                self.mode = "reflex"
                self.errors = SimpleNamespace(
                    cartesian_motion_generator_velocity_discontinuity=True)
                raise RuntimeError(REFLEX)
            last = T
            self.O_T_F = T @ np.linalg.inv(F_T_EE)
            if cmd.motion_finished:
                self.mode = "idle"
                return

    def control_joint_position(self, callback, controller_mode, limit_rate, cutoff_frequency):
        self.joint_targets = []
        while True:
            cmd = callback(self.state(), 1e-3)
            self.joint_targets.append(cmd.values)
            self.q = np.array(cmd.values)
            if cmd.motion_finished:
                return


LIB = SimpleNamespace(
    Robot=FakeRobot, CartesianPose=Command, JointPositions=Command,
    RealtimeConfig=SimpleNamespace(kEnforce="enforce", kIgnore="ignore"),
    ControllerMode=SimpleNamespace(kJointImpedance="joint_impedance"),
    RobotMode=SimpleNamespace(kReflex="reflex"),
    Frame=SimpleNamespace(kEndEffector="end_effector"),
)
TCP = (0.0, 0.0, 0.05)


def panda(**config) -> PandaRobot:
    return PandaRobot(FrankaConfig("172.16.0.2", tcp_pos=TCP, **config), binding=LIB)


def test_configures_collision_load_and_the_tcp_as_libfrankas_ee():
    load = Load(0.6, (0.0, 0.0, 0.04), (1e-3, 0, 0, 0, 1e-3, 0, 0, 0, 1e-3))
    robot = panda(load=load, realtime=True)
    fake = robot._robot
    assert (fake.host, fake.realtime) == ("172.16.0.2", "enforce")
    kinds = dict(fake.calls)
    c = robot.config.collision
    assert kinds["collision"] == (list(c.lower_torque), list(c.upper_torque),
                                  list(c.lower_force), list(c.upper_force))
    assert kinds["load"] == (0.6, [0.0, 0.0, 0.04], list(load.inertia))
    # NE_T_EE undoes Desk's hand so that F_T_EE is the configured TCP; K is at the EE
    np.testing.assert_allclose(F_T_NE @ fake.NE_T_EE, robot.config.F_T_TCP, atol=1e-12)
    np.testing.assert_allclose(fake.EE_T_K, np.eye(4))
    np.testing.assert_allclose(robot.read_state().p, O_T_F0[:3, 3] + [0, 0, -0.05], atol=1e-12)


def test_one_command_is_one_callback_of_libfrankas_loop_in_a_worker_thread():
    robot = panda(limit_rate=True, cutoff_frequency=100.0)
    s = robot.reset()
    p0, q0 = s.p.copy(), s.q.copy()
    fake = robot._robot
    n = 50
    for k in range(1, n + 1):
        robot.command(p0 + [0.0, 2e-4 * k, 0.0], q0)
        assert robot.read_state().error is None
        # the state the caller reads is the cycle after its command
        np.testing.assert_allclose(robot.read_state().p, p0 + [0.0, 2e-4 * k, 0.0], atol=1e-12)
    assert len(fake.sent) == n + 1  # the start pose, then one per command
    np.testing.assert_allclose(fake.sent[0][:3, 3], p0, atol=1e-12)
    # libfranka applies its own command path with the configured arguments; the backend none
    assert ("cartesian", ("joint_impedance", True, 100.0)) in fake.calls
    assert fake.threads == {"libfranka-control"}
    robot.finish()
    assert fake.mode == "idle" and robot._bridge is None
    assert robot.log.n == len(fake.sent) - 1  # every cycle but the finishing one is logged
    # finishing brakes the 0.2 m/s the commands had: the step shrinks by _BRAKE every cycle, to
    # rest v dt b / (1 - b) further on, instead of stopping dead (a velocity step)
    y = np.array([T[1, 3] for T in fake.sent[n:]]) - p0[1]
    steps = np.diff(y)
    np.testing.assert_allclose(steps[:3], 2e-4 * 0.97 ** np.arange(1, 4), rtol=1e-9)
    assert np.all(steps >= -1e-15) and np.all(np.diff(steps) <= 1e-15)
    np.testing.assert_allclose(y[-1], 2e-4 * n + 2e-4 * 0.97 / 0.03, atol=1e-6)


def test_a_reflex_is_mapped_recovered_and_the_next_motion_starts_anew():
    robot = panda()
    s = robot.reset()
    p0, q0 = s.p.copy(), s.q.copy()
    robot.command(p0, q0)
    robot.command(p0 + [0.005, 0.0, 0.0], q0)
    assert robot.error == CARTESIAN_VELOCITY_DISCONTINUITY
    assert "reflex" in robot.error_message and robot._robot.mode == "reflex"
    sent = len(robot._robot.sent)
    robot.command(p0, q0)  # ignored while stopped
    assert len(robot._robot.sent) == sent and robot.error == CARTESIAN_VELOCITY_DISCONTINUITY
    robot.recover()
    assert robot.error is None and robot._robot.mode == "idle"
    robot.command(p0 + [0.0, 0.0, 1e-4], q0)
    assert robot.error is None
    robot.finish()
    assert robot._robot.calls.count(("cartesian", ("joint_impedance", True, 100.0))) == 2


def test_reset_to_joints_is_a_smooth_joint_motion_ending_at_the_goal():
    robot = panda(joint_speed=0.5)
    goal = np.array(PANDA_Q_REST) + [0.2, -0.1, 0.0, 0.1, 0.0, 0.0, -0.3]
    robot.reset(goal)
    targets = np.array(robot._robot.joint_targets)
    np.testing.assert_allclose(targets[-1], goal, atol=1e-12)
    np.testing.assert_allclose(targets[0], PANDA_Q_REST, atol=1e-12)
    v = np.diff(targets, axis=0) / 1e-3
    assert np.all(np.abs(v).max(axis=0) <= 0.5 * np.array([2.175, 2.175, 2.175, 2.175,
                                                             2.61, 2.61, 2.61]) + 1e-9)
    with pytest.raises(ValueError, match="outside"):
        robot.reset(np.zeros(7))
