"""Pre-flight check: a reference with a 1 mm jump is flagged, a smooth one passes, and the check's
commanded poses are the execution loop's, bit for bit."""

import numpy as np
import pytest

from contact_skills.core.demonstration import Demonstration
from contact_skills.core.spatial import quat_mul
from contact_skills.dmp import ContactDMP
from contact_skills.experiments.plots import plot_check
from contact_skills.robot import limits as fci
from contact_skills.runtime import Outcome, start_trial
from contact_skills.runtime.check import (
    check_dmp,
    commanded_poses,
    joint_targets,
    scaled_spec,
)
from contact_skills.tasks import peg_in_hole as P

TASK = P.PegInHole()


def _demo(step: float) -> Demonstration:
    """2 s at 1 kHz from the peg's start pose: 30 mm along x (minimum jerk), ``step`` m added to
    y in one sample at 1 s, no contact force."""
    t = np.arange(2001) * 1e-3
    s = t / t[-1]
    p0, q0 = TASK.start_pose()
    p = np.tile(p0, (len(t), 1))
    p[:, 0] += 0.03 * (10 * s**3 - 15 * s**4 + 6 * s**5)
    p[t >= 1.0, 1] += step
    return Demonstration(t, p, np.tile(q0, (len(t), 1)), np.zeros((len(t), 6)), task=P.NAME)


@pytest.fixture(scope="module")
def smooth():
    return ContactDMP.fit(_demo(0.0), 50)


def test_smooth_reference_passes(smooth):
    r = check_dmp(smooth, P.NAME)
    assert r.ok and r.verdict.startswith("OK"), r.verdict
    assert r.joints.shape == (len(r.t), 7)
    assert r.summary()["task"] == P.NAME and r.summary()["n_basis"] == 50
    assert check_dmp(smooth, TASK).verdict == r.verdict  # a task or its name
    assert max(u.max() for u in r.utilisation().values()) < 0.8


def test_jump_is_flagged_with_time_and_limit(tmp_path):
    jumpy = ContactDMP.fit(_demo(0.001), 2000)  # one basis function per millisecond
    r = check_dmp(jumpy, P.NAME)
    assert not r.ok and r.verdict.startswith("FAIL"), r.verdict
    t0, name, value, limit = r.violations[0]
    assert 0.97 < t0 < 1.03
    assert name in fci.ERROR_NAMES
    assert value > limit > 0
    names = {v[1] for v in r.violations}
    assert fci.CARTESIAN_ACCELERATION_DISCONTINUITY in names  # the jerk of the jump
    png = plot_check(r, tmp_path / "check.png")
    assert png.read_bytes()[:4] == b"\x89PNG" and png.stat().st_size > 1000


def test_stiffness_composes_the_admittance_response(smooth):
    ref = smooth.rollout()
    p, _, words = commanded_poses(ref)
    assert np.array_equal(p, ref.positions) and "F_ext = F_d" in words
    # a constant 10 N desired force in free space: x_e -> -F_d / K along the TCP z (down)
    wrenches = np.zeros((len(ref), 6))
    wrenches[:, 2] = 10.0
    ref10 = type(ref)(t=ref.t.copy(), positions=ref.positions.copy(),
                      quaternions=ref.quaternions.copy(), wrenches=wrenches)
    p, _, words = commanded_poses(ref10, [600.0] * 3 + [13.0] * 3)
    assert "F_ext = 0" in words
    # TCP z points down (tool down), so -10 N / 600 N/m along TCP z is +16.7 mm in base z
    assert p[-1, 2] - ref.positions[-1, 2] == pytest.approx(10.0 / 600.0, rel=0.02)


def test_margin_and_input_errors(smooth):
    spec = scaled_spec(0.5)
    assert spec.max_translational_jerk == pytest.approx(3250.0)
    assert spec.q_max[0] == pytest.approx(2.8973 / 2)
    with pytest.raises(ValueError, match="margin"):
        scaled_spec(1.5)
    with pytest.raises(ValueError, match="stiffness"):
        check_dmp(smooth, P.NAME, [600.0, -1.0])
    with pytest.raises(ValueError, match="f_ext"):
        check_dmp(smooth, P.NAME, [600.0, 13.0], f_ext="sometimes")


def test_joint_targets_reach_the_commanded_poses(smooth):
    from contact_skills.sim.mujoco_panda import SimulatedPanda

    ref = smooth.rollout()
    jq = joint_targets(TASK, ref.positions[:50], ref.quaternions[:50])
    assert jq.shape == (50, 7)
    robot = SimulatedPanda(TASK.build_spec(), n_substeps=TASK.n_substeps)
    for k in (0, 49):
        p, _ = robot.fk(jq[k])
        np.testing.assert_allclose(p, ref.positions[k], atol=1e-6)


@pytest.mark.parametrize("K", [P.STIFFNESS, (2000.0,) * 3 + (40.0,) * 3])
def test_commanded_poses_are_the_execution_s_bit_for_bit(smooth, K):
    """An execution in free space on the simulated robot (30 mm along x, 50 mm above the hole,
    sensor noise and start-pose error included) and the check replaying its recorded wrench
    command the same poses, to the bit: the check runs the execution loop itself."""
    trial = start_trial(TASK, smooth, K, seed=3, trial=1, wrench_cutoff=50.0)
    ex = trial.execution
    assert ex.run() is Outcome.FINISHED, ex.reason
    record = ex.record()
    assert len(record) == len(ex.reference)
    p, q, words = commanded_poses(ex.reference, K, f_ext=record.wrench,
                                  wrench_cutoff=50.0)
    assert "F_ext = the given wrench low-passed at 50 Hz" in words
    assert p.shape == record.p_c.shape and q.shape == record.q_c.shape
    assert p.tobytes() == record.p_c.tobytes()
    assert q.tobytes() == record.q_c.tobytes()
    # not trivially so: the noise moves the command off the reference, and another cut-off
    # commands other poses
    assert np.abs(record.p_c - ex.reference.positions).max() > 1e-7
    other, _, _ = commanded_poses(ex.reference, K, f_ext=record.wrench, wrench_cutoff=None)
    assert other.tobytes() != record.p_c.tobytes()


def test_the_check_sees_what_the_robot_receives():
    """A 2 mm step in the commands reaches the robot as libfranka's path makes it: spread over
    many cycles, each within libfranka's translational velocity limit (2.0 m/s less its
    margins) times 1 ms, overshooting before it settles; with the path off it arrives as the
    step."""
    from contact_skills.runtime.check import received_poses

    n = 500
    p = np.tile([0.4, 0.0, 0.3], (n, 1))
    p[50:, 0] += 0.002
    q = np.tile([0.0, 1.0, 0.0, 0.0], (n, 1))
    rp, rq = received_poses(p, q)
    steps = np.abs(np.diff(rp[:, 0]))
    assert steps.max() < 2.0e-3 and np.count_nonzero(steps > 1e-9) > 5
    # the jerk-limited tracking overshoots (by about as much as the step) and settles
    assert abs(rp[-1, 0] - p[-1, 0]) < 1e-6 and rp[:, 0].max() > p[-1, 0] + 1e-4
    np.testing.assert_allclose(np.linalg.norm(rq, axis=1), 1.0, atol=1e-12)
    raw_p, _ = received_poses(p, q, limit_rate=False, cutoff_frequency=1000.0)
    assert raw_p.tobytes() == p.tobytes()


def test_the_check_applies_the_limits_of_the_robot_that_runs_the_motion():
    """A 0.3 rad turn about the tool axis in 0.4 s (minimum jerk) asks joint 7 for about
    11 rad/s^2: within 80 % of the Panda's 20 rad/s^2, beyond 80 % of the FR3's 10 rad/s^2
    (its Cartesian rotational acceleration, 11 rad/s^2, is within both robots' limits)."""
    t = np.arange(401) * 1e-3
    s = t / t[-1]
    angle = 0.3 * (10 * s**3 - 15 * s**4 + 6 * s**5)
    p0, q0 = TASK.start_pose()
    turn = np.stack([np.cos(angle / 2), 0 * angle, 0 * angle, np.sin(angle / 2)], axis=1)
    quats = np.array([quat_mul(q0, r) for r in turn])  # about the TCP's own z
    demo = Demonstration(t, np.tile(p0, (len(t), 1)), quats, np.zeros((len(t), 6)), task=P.NAME)
    dmp = ContactDMP.fit(demo, 60)
    panda, fr3 = check_dmp(dmp, P.NAME), check_dmp(dmp, P.NAME, robot="fr3")
    assert panda.ok and "Panda" in panda.verdict, panda.verdict
    assert not fr3.ok and "Franka Research 3" in fr3.verdict
    assert {v[1] for v in fr3.violations} == {fci.JOINT_VELOCITY_DISCONTINUITY}
    assert fr3.violations[0][3] == pytest.approx(0.8 * 10.0)  # the FR3's, margin-scaled
    assert fr3.robot == "fr3" and fr3.summary()["robot"] == "fr3"
    assert fr3.utilisation()["ddq"].max() > 1.0 > panda.utilisation()["ddq"].max()
    with pytest.raises(ValueError, match="unknown robot"):
        check_dmp(dmp, P.NAME, robot="ur5")
