"""The simulated Panda behind the Cartesian pose interface: tracking, F/T sensor, limits, errors."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from contact_skills.core.spatial import orientation_error, quat_from_rotvec, quat_mul, quat_rotate
from contact_skills.robot import limits
from contact_skills.robot.command_path import CommandPath
from contact_skills.robot.interface import Robot, RobotState
from contact_skills.robot.models import PANDA
from contact_skills.sim import panda
from contact_skills.sim.ft_sensor import Axia80
from contact_skills.sim.mujoco_panda import SimulatedPanda

TAU_MAX = np.array(PANDA.tau_max)
DQ_MAX = np.array(PANDA.dq_max)
PLATE_TOP = 0.40  # m, plate surface height in the base frame (= world here)
RAW = {"limit_rate": False, "cutoff_frequency": 1000.0}
"""Commands sent as they are (pylibfranka's active control): for tests of the raw checks."""
QUIET = Axia80(noise=(0.0, 0.0))  # the sensor without noise


def _plate(spec: mujoco.MjSpec) -> None:
    spec.worldbody.add_geom(name="plate", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.1, 0.1, 0.01],
                            pos=[0.307, 0.0, PLATE_TOP - 0.01])


@pytest.fixture(scope="module")
def scene_model() -> mujoco.MjModel:
    tool, tcp = panda.ball_tool(radius=0.01, stem_length=0.04)
    return panda.build_scene(tool, tcp, environment=_plate, solref=(0.004, 1.0)).compile()


@pytest.fixture
def robot(scene_model) -> SimulatedPanda:
    return SimulatedPanda(scene_model, seed=0)


def min_jerk(s):
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s * s)


def test_is_a_robot_and_state_is_updated_in_place(robot):
    assert isinstance(robot, Robot)
    s = robot.read_state()
    assert isinstance(s, RobotState) and s.error is None and s.time == 0.0
    snap = s.copy()
    robot.command(s.p.copy(), s.q.copy())
    assert robot.read_state() is s and s.time == pytest.approx(1e-3)
    assert not np.shares_memory(snap.wrench, s.wrench)
    np.testing.assert_allclose(s.q_d, robot.q_d)


def test_holds_a_static_pose_under_gravity(robot):
    q0 = np.array([0.3, -0.2, -0.2, -2.0, 0.1, 1.9, 0.6])
    s = robot.reset(q0)
    p0, quat0 = s.p.copy(), s.q.copy()
    worst = 0.0
    for _ in range(1000):
        robot.command(p0, quat0)
        worst = max(worst, np.linalg.norm(s.p - p0))
    assert worst < 5e-4
    assert orientation_error(s.q, quat0) < 1e-3
    np.testing.assert_allclose(s.joint_pos, q0, atol=1e-3)


def test_tracks_a_smooth_10cm_line_in_2s(robot):
    s = robot.reset()
    p0, quat0 = s.p.copy(), s.q.copy()
    direction = np.array([0.6, 0.8, 0.0])  # in the horizontal plane, off the robot's axes
    worst, worst_o = 0.0, 0.0
    for k in range(2000):
        pc = p0 + 0.1 * direction * min_jerk((k + 1) / 2000)
        robot.command(pc, quat0)
        worst = max(worst, np.linalg.norm(s.p - pc))
        worst_o = max(worst_o, orientation_error(s.q, quat0))
    assert worst < 1e-3
    assert worst_o < 5e-3
    assert np.linalg.norm(s.p - (p0 + 0.1 * direction)) < 2e-4


def test_ft_reads_zero_in_free_space_after_zeroing(scene_model):
    robot = SimulatedPanda(scene_model, seed=3)
    s = robot.read_state()
    walls = []
    p0, quat0 = s.p.copy(), s.q.copy()
    for _ in range(300):
        robot.command(p0, quat0)
        walls.append(s.wrench.copy())
    w = np.array(walls)
    assert np.all(np.abs(w.mean(axis=0)) < [0.03, 0.03, 0.03, 0.0015, 0.0015, 0.0015])
    np.testing.assert_allclose(w.std(axis=0), [0.1] * 3 + [0.005] * 3, rtol=0.2)
    # load compensation: tilt the tool by 0.4 rad, the noise-free reading stays ~0 at rest
    robot.ft_sensor = QUIET
    s = robot.reset()
    q_tilt = quat_mul(quat_from_rotvec([0.4, 0.0, 0.0]), quat0)
    for k in range(1500):
        robot.command(p0, quat_mul(quat_from_rotvec([0.4 * min_jerk((k + 1) / 1000), 0, 0]), quat0))
    assert orientation_error(s.q, q_tilt) < 1e-3
    np.testing.assert_allclose(s.wrench, 0.0, atol=1e-3)


def _press(robot: SimulatedPanda, depth: float, n: int = 1500) -> RobotState:
    s = robot.read_state()
    p0, quat0 = s.p.copy(), s.q.copy()
    target = p0.copy()
    target[2] = PLATE_TOP - depth
    for k in range(n):
        robot.command(p0 + (target - p0) * min_jerk((k + 1) / 1000), quat0)
    return s


def test_ft_reads_the_environment_force_when_pressing_on_a_plate(scene_model):
    robot = SimulatedPanda(scene_model, seed=0, ft_sensor=QUIET)
    s = _press(robot, depth=0.003)
    m, d = robot.model, robot.data
    # tool resting on the plate: the tip is at the surface (stiff contact: < 0.1 mm penetration)
    assert abs(s.p[2] - PLATE_TOP) < 1e-4
    f_base = quat_rotate(s.q, s.wrench[:3])  # TCP frame -> base frame
    assert f_base[2] > 10.0  # the plate pushes the tool up
    # The sensor's wrench equals the contact force that MuJoCo applies to the tool.
    plate = m.geom("plate").id
    f_contact = np.zeros(3)
    for i in range(d.ncon):
        c = d.contact[i]
        f6 = np.zeros(6)
        mujoco.mj_contactForce(m, d, i, f6)
        f_on_geom2 = c.frame.reshape(3, 3).T @ f6[:3]  # force of geom1 on geom2, world frame
        f_contact += -f_on_geom2 if c.geom2 == plate else f_on_geom2
    np.testing.assert_allclose(f_base, f_contact, atol=0.02 * np.linalg.norm(f_contact))
    # the moment about the TCP (the contact point) is ~0 for a ball touching at its lowest point
    assert np.linalg.norm(s.wrench[3:]) < 0.01 * np.linalg.norm(s.wrench[:3])
    # and it is the push the robot's joint impedance exerts: J^T F_env = -tau_pd at rest
    jac = np.zeros((6, m.nv))
    mujoco.mj_jacSite(m, d, jac[:3], jac[3:], m.site("tcp").id)
    tau_pd = robot.tau - d.qfrc_bias[:7]
    f6 = np.concatenate([f_base, quat_rotate(s.q, s.wrench[3:])])
    np.testing.assert_allclose(jac[:, :7].T @ f6, -tau_pd, atol=0.05 * np.abs(tau_pd).max())
    # pressing deeper pushes harder
    f_small = f_base[2]
    robot.reset()
    s = _press(robot, depth=0.006)
    assert quat_rotate(s.q, s.wrench[:3])[2] > 1.7 * f_small


def test_ft_reading_saturates_at_the_sensor_range(scene_model):
    def pressed_force(ranges, depth):
        """-Fz in the TCP frame (z along the tool, pointing down): the push on the plate."""
        robot = SimulatedPanda(scene_model, seed=0, ft_sensor=Axia80(noise=(0.0, 0.0),
                                                                     ranges=ranges, latency=0))
        return -_press(robot, depth).wrench[2]

    tiny = (500.0, 500.0, 5.0, 20.0, 20.0, 20.0)  # Fz range 5 N, below the press
    free = [pressed_force(None, d) for d in (0.003, 0.006)]
    clipped = [pressed_force(tiny, d) for d in (0.003, 0.006)]
    assert free[1] > 1.7 * free[0] > 17.0
    # the gauges' Fz stays at its clip level, so the delivered force no longer grows; what is
    # left above 5 N is the tool weight the load compensation adds back
    assert clipped[0] == pytest.approx(clipped[1], abs=1e-3)
    assert 5.0 < clipped[0] < 0.5 * free[0]


def test_the_state_delivers_the_sensor_signal_late_by_its_latency(scene_model):
    def wrenches(latency):
        robot = SimulatedPanda(scene_model, seed=4, ft_sensor=Axia80(latency=latency))
        s = robot.read_state()
        out = []
        for _ in range(60):
            robot.command(s.p + [0.0, 0.0, -0.001], s.q.copy())
            out.append(s.wrench.copy())
        return np.array(out)

    w0, w3 = wrenches(0), wrenches(3)
    np.testing.assert_array_equal(w3[3:], w0[:-3])
    assert not np.array_equal(w3, w0)


def test_torques_stay_within_the_panda_limits(robot):
    s = robot.reset()
    p0, quat0 = s.p.copy(), s.q.copy()
    far = p0 + np.array([0.15, 0.2, -0.1])  # a 27 cm jump in one cycle
    q_far = quat_mul(quat_from_rotvec([0.0, 0.0, 0.8]), quat0)
    _m, d = robot.model, robot.data
    saturated = 0
    for _ in range(500):
        robot.command(far, q_far)
        assert np.all(np.abs(robot.tau) <= TAU_MAX + 1e-9)
        act = d.actuator_force[:7]
        assert np.all(np.abs(act) <= TAU_MAX + 1e-6)
        saturated += np.any(np.abs(robot.tau) >= TAU_MAX - 1e-9)
    assert saturated > 5  # the jump did drive the joints to their limits


class _VelocityChecker:
    """A stand-in for the FCI joint-velocity check: error once |dq_d| exceeds the limit."""

    def __init__(self, robot: SimulatedPanda):
        self.robot = robot
        self.calls = 0
        self.resets = 0

    def reset(self, p, q, joint_q):
        assert p.shape == (3,) and q.shape == (4,) and joint_q.shape == (7,)
        self.resets += 1

    def __call__(self, p_c, q_c, q_d):
        self.calls += 1
        assert p_c.shape == (3,) and q_c.shape == (4,) and q_d.shape == (7,)
        if np.any(np.abs(self.robot.dq_d) > DQ_MAX):
            return "joint_velocity_violation"
        return None


def test_limit_checker_stops_the_robot_and_the_state_reports_it(scene_model):
    robot = SimulatedPanda(scene_model, seed=0, **RAW)
    checker = _VelocityChecker(robot)
    robot.limit_checker = checker
    assert checker.resets == 1
    s = robot.reset()
    assert checker.resets == 2
    p0, quat0 = s.p.copy(), s.q.copy()
    for _ in range(50):
        robot.command(p0, quat0)
    assert s.error is None and checker.calls == 50
    jump = p0 + np.array([0.0, 0.05, 0.0])  # 5 cm in 1 ms: 50 m/s
    robot.command(jump, quat0)
    assert s.error == "joint_velocity_violation" and robot.error == s.error
    held = s.joint_pos.copy()
    for _ in range(300):
        robot.command(jump, quat0)  # ignored: the robot holds
    assert checker.calls == 51
    assert s.error == "joint_velocity_violation"
    np.testing.assert_allclose(s.joint_pos, held, atol=2e-4)
    assert np.linalg.norm(s.p - p0) < 1e-3  # the jump was never executed
    np.testing.assert_allclose(s.joint_vel, 0.0, atol=1e-3)
    robot.reset()
    assert s.error is None and checker.resets == 3


def test_recover_continues_from_where_it_stopped(scene_model):
    robot = SimulatedPanda(scene_model, seed=0, **RAW)
    robot.limit_checker = lambda p, q, qd: "cartesian_reflex" if p[2] < 0.45 else None
    s = robot.read_state()
    p0, quat0 = s.p.copy(), s.q.copy()
    robot.command(p0 - [0, 0, 0.1], quat0)
    assert s.error == "cartesian_reflex"
    robot.limit_checker = None
    robot.recover()
    assert s.error is None
    for _ in range(100):
        robot.command(p0, quat0)
    assert np.linalg.norm(s.p - p0) < 1e-4


def test_noise_is_seeded(scene_model):
    def run(seed):
        r = SimulatedPanda(scene_model, seed=seed)
        s = r.read_state()
        out = []
        for _ in range(20):
            r.command(s.p.copy(), s.q.copy())
            out.append(s.wrench.copy())
        return np.array(out)

    np.testing.assert_array_equal(run(7), run(7))
    assert not np.array_equal(run(7), run(8))


def test_ik_kinematics_equal_the_mujoco_tcp(robot):
    rng = np.random.default_rng(1)
    m, _d = robot.model, robot.data
    dd = mujoco.MjData(m)
    for _ in range(20):
        q = rng.uniform(PANDA.q_min, PANDA.q_max)
        dd.qpos[:7] = q
        mujoco.mj_kinematics(m, dd)
        p, quat = robot.fk(q)
        np.testing.assert_allclose(p, dd.site_xpos[m.site("tcp").id], atol=1e-9)
        r = np.zeros(9)
        mujoco.mju_quat2Mat(r, quat)
        np.testing.assert_allclose(r, dd.site_xmat[m.site("tcp").id], atol=1e-9)


def test_hand_guiding_moves_the_robot_and_the_sensor_does_not_see_the_hand(scene_model):
    robot = SimulatedPanda(scene_model, seed=0, ft_sensor=QUIET)
    s = robot.read_state()
    p0 = s.p.copy()
    for _ in range(300):
        robot.hand_guide_step([0.0, 5.0, 0.0, 0.0, 0.0, 0.0])
    assert s.p[1] - p0[1] > 0.005 and s.twist[1] > 0.0
    assert abs(s.p[2] - p0[2]) < 0.2 * (s.p[1] - p0[1])
    # the hand is on the robot side of the sensor; only the tool's inertia shows (tool ~70 g)
    assert np.linalg.norm(s.wrench[:3]) < 0.1
    # let go; the position command takes over from where the person left the robot
    for _ in range(200):
        robot.hand_guide_step(np.zeros(6))
    p1, q1 = s.p.copy(), s.q.copy()
    for _ in range(300):
        robot.command(p1, q1)
    assert np.linalg.norm(s.p - p1) < 5e-4 and s.error is None


def test_fci_limit_checker_passes_smooth_motion_and_stops_a_jump(scene_model):
    robot = SimulatedPanda(scene_model, seed=0, limit_checker=limits.FCILimitChecker(), **RAW)
    s = robot.read_state()
    p0, quat0 = s.p.copy(), s.q.copy()
    for k in range(2000):  # 10 cm in 2 s, minimum jerk: well inside every limit
        robot.command(p0 + np.array([0.0, 0.1, 0.0]) * min_jerk((k + 1) / 2000), quat0)
        assert s.error is None, (k, s.error)
    p1 = s.p_c.copy()
    robot.command(p1 + np.array([0.0, 0.0, 0.001]), quat0)  # 1 mm in 1 ms
    assert s.error is not None and s.error.startswith("cartesian_motion_generator")


def test_command_path_defaults_are_libfranka_0_9_2(robot):
    assert robot.limit_rate is True and robot.cutoff_frequency == 100.0


def test_the_robot_receives_the_filtered_and_rate_limited_command(scene_model):
    seen = []
    robot = SimulatedPanda(scene_model, seed=0)
    robot.limit_checker = lambda p, q, qd: seen.append((p.copy(), q.copy()))
    s = robot.read_state()
    p0, quat0 = s.p.copy(), s.q.copy()
    path = CommandPath()  # libfranka 0.9.2's defaults, on its own
    path.reset(p0, quat0)
    jump = p0 + np.array([0.0, 0.005, 0.0])  # 5 mm in one cycle, held
    for k in range(300):
        robot.command(jump, quat0)
        path(jump, quat0)
        # RobotState.p_c / q_c (libfranka's O_T_EE_c) and the checks see the path's output
        np.testing.assert_array_equal(s.p_c, path.p_c)
        np.testing.assert_array_equal(s.q_c, path.q_c)
        np.testing.assert_array_equal(seen[k][0], path.p_c)
        np.testing.assert_array_equal(seen[k][1], path.q_c)
    assert s.error is None and s.p[1] - p0[1] > 0.004
    # the first cycle sends the jerk-limited step j_max dt^3, not the jump
    assert 0.0 < seen[0][0][1] - p0[1] < 1e-5
    raw = SimulatedPanda(scene_model, seed=0, limit_checker=limits.FCILimitChecker(), **RAW)
    raw.command(jump, quat0)
    assert raw.read_state().error == limits.CARTESIAN_ACCELERATION_DISCONTINUITY
    np.testing.assert_array_equal(raw.read_state().p_c, jump)


def test_recover_restarts_the_command_path_at_rest(scene_model):
    robot = SimulatedPanda(scene_model, seed=0)
    s = robot.read_state()
    p0, quat0 = s.p.copy(), s.q.copy()
    robot.limit_checker = lambda p, q, qd: "cartesian_reflex" if p[1] > p0[1] + 0.01 else None
    for _ in range(500):  # the path accelerates toward a 5 cm step until the "reflex"
        robot.command(p0 + [0.0, 0.05, 0.0], quat0)
    assert s.error == "cartesian_reflex"
    robot.limit_checker = None
    robot.recover()
    here, q_here = s.p.copy(), s.q.copy()
    robot.command(here, q_here)
    # no velocity left over from before the stop: holding the pose sends the pose
    np.testing.assert_allclose(s.p_c, here, rtol=0, atol=1e-15)
    assert orientation_error(s.q_c, q_here) < 1e-12


def _fixtures_with_joints(spec: mujoco.MjSpec) -> None:
    """A slide and a hinge joint (as a task's movable fixtures have) and a free body."""
    for i, (name, kind) in enumerate([("slider", mujoco.mjtJoint.mjJNT_SLIDE),
                                      ("flap", mujoco.mjtJoint.mjJNT_HINGE)]):
        body = spec.worldbody.add_body(name=f"{name}_body", pos=[0.6, 0.2 * i, 0.1])
        body.add_joint(name=name, type=kind, axis=[0, 0, 1])
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.01, 0.01, 0.01])
    free = spec.worldbody.add_body(name="loose", pos=[0.6, -0.2, 0.1])
    free.add_freejoint(name="loose_free")
    free.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.01, 0, 0])


def test_joint_positions_reads_the_named_scene_joints():
    tool, tcp = panda.ball_tool()
    robot = SimulatedPanda(panda.build_scene(tool, tcp, environment=_fixtures_with_joints), seed=0)
    m, d = robot.model, robot.data
    d.qpos[m.joint("slider").qposadr[0]] = -0.0123
    d.qpos[m.joint("flap").qposadr[0]] = 0.456
    got = robot.joint_positions(["flap", "slider", "joint4"])
    np.testing.assert_array_equal(got, [0.456, -0.0123, d.qpos[m.joint("joint4").qposadr[0]]])
    got[:] = 0.0  # a copy: the scene is not changed through it
    assert d.qpos[m.joint("flap").qposadr[0]] == 0.456
    assert robot.joint_positions([]).shape == (0,)
    with pytest.raises(ValueError, match=r"unknown joint 'strip_seg0'.*'slider'"):
        robot.joint_positions(["slider", "strip_seg0"])
    with pytest.raises(ValueError, match="not a hinge or slide"):
        robot.joint_positions(["loose_free"])


def _turn_about_the_base_z(robot_name: str, angle: float) -> tuple[SimulatedPanda, np.ndarray]:
    """Reset near joint 1's FR3 limit and turn the TCP pose about the base z axis by ``angle``;
    returns the robot and the joint targets of every cycle."""
    tool, tcp = panda.ball_tool()
    scene = panda.build_scene(tool, tcp, robot=robot_name)
    robot = SimulatedPanda(scene, seed=0, ft_sensor=QUIET, robot=robot_name, **RAW)
    s = robot.reset(np.array([2.70, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]))
    p0, q0 = s.p.copy(), s.q.copy()
    targets = []
    for k in range(1500):
        turn = quat_from_rotvec([0.0, 0.0, angle * min_jerk((k + 1) / 1000)])
        robot.command(quat_rotate(turn, p0), quat_mul(turn, q0))
        assert s.error is None
        targets.append(robot.q_d.copy())
    return robot, np.array(targets)


def test_the_fr3_robot_keeps_its_joints_inside_the_fr3_limits():
    fr3_q_min = np.array([-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159])
    fr3_q_max = np.array([2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159])
    panda_robot, q_panda = _turn_about_the_base_z("panda", 0.3)
    assert panda_robot.robot is PANDA
    assert q_panda[:, 0].max() > fr3_q_max[0] + 0.02  # the Panda's joint 1 goes further
    fr3_robot, q_fr3 = _turn_about_the_base_z("fr3", 0.3)
    assert fr3_robot.robot.name == "Franka Research 3"
    assert np.all(q_fr3 >= fr3_q_min) and np.all(q_fr3 <= fr3_q_max)
    assert q_fr3[:, 0].max() == fr3_q_max[0]  # clamped at the limit, not merely short of it
    assert fr3_robot.read_state().joint_pos[0] < fr3_q_max[0] + 2e-3


def test_a_scene_built_for_another_robot_is_refused(scene_model):
    with pytest.raises(ValueError, match="not the Franka Research 3's position limits"):
        SimulatedPanda(scene_model, robot="fr3")
    with pytest.raises(ValueError, match="unknown robot"):
        SimulatedPanda(scene_model, robot="fr4")
