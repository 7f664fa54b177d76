"""Peg-in-hole: the teacher inserts the peg, a 100-basis DMP of it inserts at the paper's
stiffness, an off-axis peg is not inserted, and the F/T sensor reads what the plate exerts."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from recordings import recorded

from contact_skills.core.spatial import quat_conj, quat_mul, quat_rotate, quat_to_rotvec
from contact_skills.dmp import ContactDMP
from contact_skills.runtime import FixedStiffness, Judgement, Outcome, get_task, run_trial
from contact_skills.runtime.trials import trial_rng
from contact_skills.sim.mujoco_panda import SimulatedPanda
from contact_skills.tasks import peg_in_hole as P

TASK = P.PegInHole()
PAR = TASK.params
PAPER = FixedStiffness(P.STIFFNESS)


@pytest.fixture(scope="module")
def demo():
    return recorded(P.NAME)


@pytest.fixture(scope="module")
def dmp(demo):
    return ContactDMP.fit(demo, 100)


def test_registered_with_its_parameters():
    task = get_task("peg-in-hole")
    assert isinstance(task, P.PegInHole) and task == TASK and PAR == P.PegInHoleParams()
    assert (task.name, task.n_substeps, task.stiffness, task.termination) == (
        P.NAME, P.N_SUBSTEPS, P.STIFFNESS, P.TERMINATION)
    deep = P.PegInHoleParams(hole_depth=0.02)
    assert get_task("peg-in-hole", deep).params == deep and get_task(TASK, deep) != TASK
    assert get_task(TASK) is TASK
    with pytest.raises(TypeError, match="PegInHoleParams"):
        P.PegInHole(object())


def base_force(q: np.ndarray, wrench: np.ndarray) -> np.ndarray:
    """The force of TCP-frame wrenches, in the base frame."""
    return quat_rotate(q, wrench[..., :3])


def test_the_teacher_inserts_the_peg(demo):
    depth = P.insertion_depth(demo.positions[-1], PAR)
    assert depth > 0.005 and P.is_success(demo.positions[-1], PAR)
    f = base_force(demo.quaternions, demo.wrenches)
    assert np.abs(f[:400]).max() < 1.0  # at rest in free space: sensor noise only
    # pressing home: the plate pushes up; a person's deliberate press, well below the
    # Panda's 150 N Cartesian reflex
    assert 10.0 < f[:, 2].max() < 40.0
    assert np.abs(f[:, :2]).max() < 0.5 * f[:, 2].max()


def test_100_basis_at_the_paper_stiffness_inserts_on_a_nominal_trial(dmp):
    r = run_trial(TASK, dmp, PAPER, seed=1, trial=0, nominal=True)
    assert r.outcome == "finished" and r.success, r
    assert r.info["depth"] > 0.005 and r.verdict is None and r.failure is None


def test_a_peg_3mm_off_the_axis_is_not_inserted(dmp):
    """Executed with the whole movement 3 mm beside the hole axis (more than the 1 mm chamfer
    plus the 0.25 mm clearance), the peg lands on the rim."""
    r = run_trial(TASK, dmp, PAPER, seed=1, trial=0, nominal=True, offset=(0.0, 0.003, 0.0))
    end = r.record.p[-1]
    assert abs(np.hypot(end[0] - PAR.hole_position[0], end[1] - PAR.hole_position[1])
               - 0.003) < 5e-4
    assert P.insertion_depth(end, PAR) < 0.001 and not P.is_success(end, PAR)
    assert not r.success
    sample = TASK.sample_trial(trial_rng(1, 0), nominal=True)
    assert sample == P.sample_trial(trial_rng(1, 0), nominal=True, params=PAR)
    finished = replace(r.record, outcome=Outcome.FINISHED)  # judged by the depth alone
    verdict = TASK.judge(finished, None, sample)  # the record is all this judge needs
    assert isinstance(verdict, Judgement)
    assert verdict.success is False and verdict.reason == "not inserted"
    assert verdict.measurements == {"depth": P.insertion_depth(end, PAR, sample),
                                    "completed": True}
    if r.outcome == "finished":
        assert r.verdict == "not inserted" and r.failure == "finished: not inserted"


def test_a_peg_beside_the_hole_is_not_inserted_however_low():
    px, py, pz = PAR.hole_position
    on_plate = np.array([px + 0.03, py, pz - PAR.hole_depth])
    assert P.insertion_depth(on_plate, PAR) == 0.0 and not P.is_success(on_plate, PAR)
    assert P.is_success(np.array([px, py, pz - PAR.hole_depth]), PAR)


def test_ft_sensor_in_free_space_and_pressed_on_the_plate():
    """At rest in free space the sensor reads its noise around zero. Pressed on the plate beside
    the hole by a hand (on the robot side of the sensor, gravity-compensated robot), the peg is at
    rest when the plate pushes back with the hand's force: the base-frame reading is ``-F_hand``,
    +z for a downward push (robot/interface.py), ``Fz < 0`` in the z-down TCP frame."""
    robot = SimulatedPanda(P.build_spec(PAR), seed=0, n_substeps=P.N_SUBSTEPS)
    px, py, pz = PAR.hole_position
    q0 = np.array(P.TOOL_DOWN)
    above = np.array([px + 0.04, py, pz - PAR.hole_depth + 0.002])  # 2 mm above the plate
    state = robot.reset_to_pose(above, q0)
    free = []
    for _ in range(300):
        robot.command(above, q0)
        free.append(robot.read_state().wrench.copy())
    free = np.array(free[100:])
    assert np.all(np.abs(free.mean(axis=0)) < [0.05] * 3 + [0.003] * 3)
    assert np.all(free[:, :3].std(axis=0) < 0.2)  # the sensor's 0.1 N noise

    push = 10.0  # N, down
    hand, sensed, tcp = [], [], []
    for _ in range(2000):  # a hand holding the peg upright and pushing it down
        f = 600.0 * (above[:2] - state.p[:2]) - 60.0 * state.twist[:2]
        m = 6.0 * quat_to_rotvec(quat_mul(q0, quat_conj(state.q))) - 1.0 * state.twist[3:]
        w = np.concatenate([f, [-push], m])
        state = robot.hand_guide_step(w, point=state.p)
        hand.append(w[:3])
        sensed.append(base_force(state.q, state.wrench))
        tcp.append(state.wrench[:3].copy())
    assert state.error is None
    assert state.p[2] == pytest.approx(pz - PAR.hole_depth, abs=1e-4)  # resting on the plate
    last = slice(-500, None)
    f_sensed = np.mean(sensed[last], axis=0)
    np.testing.assert_allclose(f_sensed, -np.mean(hand[last], axis=0), atol=0.05)
    assert f_sensed[2] == pytest.approx(push, abs=0.05)
    assert np.mean(tcp[last], axis=0)[2] == pytest.approx(-push, abs=0.3)


class _MovedHole(P.PegInHole):
    """Peg-in-hole whose fixture was re-clamped ``shift`` (m) along y (the trial's placement
    error, not the design: the robot's start pose stays where the demonstration started)."""

    shift = 0.0

    def sample_trial(self, rng, nominal=False):
        return replace(super().sample_trial(rng, nominal), hole_offset=(0.0, self.shift))


@pytest.mark.parametrize("shift", [0.004, -0.004])
def test_a_retargeted_dmp_inserts_into_a_moved_hole(dmp, shift):
    """The hole moved 4 mm along y (beyond what the 1 mm chamfer and the compliance at
    K^p = 600 catch): the demonstration's DMP does not insert; the same DMP re-targeted by the
    measured shift (``goal_offset``) inserts (a nominal trial otherwise)."""
    moved = type("Moved", (_MovedHole,), {"shift": shift})()
    plain = run_trial(moved, dmp, PAPER, seed=1, trial=0, nominal=True)
    assert not plain.success and plain.info["depth"] < 0.001
    start_shift, goal = dmp.retarget((0.0, shift, 0.0))
    assert not dmp.position_scaled[1] and start_shift[1] == shift  # y is a degenerate axis
    assert goal[1] == pytest.approx(dmp.g[1] + shift)
    aimed = run_trial(moved, dmp, PAPER, seed=1, trial=0, nominal=True,
                      goal_offset=(0.0, shift, 0.0))
    assert aimed.success and aimed.info["depth"] > 0.005, (aimed.failure, aimed.info)
