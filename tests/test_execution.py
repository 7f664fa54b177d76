"""The 1 kHz execution loop (runtime/execution.py): outcomes, gain slewing, damping, wrench filter,
inputs.

Scene: the Panda with a 20 mm ball tool over a box plate, one 1 ms physics step per cycle, the
real FCI limit checker, seeded F/T noise. References are built directly (minimum-jerk motions).
The wrench-filter tests use a perfectly tracking stand-in robot instead, because only a stand-in
can produce an exact step of ``F_ext``.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from contact_skills.control import PAPER_LIMITS, AdmittanceController
from contact_skills.control.admittance import DEFAULT_M
from contact_skills.core.spatial import quat_conj, quat_rotate
from contact_skills.dmp import Reference
from contact_skills.robot.interface import Robot, RobotState
from contact_skills.robot.limits import (
    CARTESIAN_ACCELERATION_DISCONTINUITY,
    JOINT_ACCELERATION_DISCONTINUITY,
    FCILimitChecker,
)
from contact_skills.runtime.execution import (
    Execution,
    Outcome,
    TerminationRule,
    run_episode,
)
from contact_skills.sim import panda
from contact_skills.sim.mujoco_panda import SimulatedPanda

DT = 1e-3
K_STIFF = (2000.0,) * 3 + (40.0,) * 3
K_SOFT = (20.0,) * 3 + (40.0,) * 3
NO_FORCE_LIMIT = TerminationRule(force=math.inf, moment=math.inf)
TCP_REST_Z = 0.5053  # TCP height at the Panda's rest posture with this tool (bench/control_loop.py)


def _scene(plate_top: float) -> mujoco.MjModel:
    """Ball tool over a 20 x 20 cm steel-like plate (stiff contact, 2 ms time constant)."""
    tool, tcp = panda.ball_tool(radius=0.01)

    def plate(spec: mujoco.MjSpec) -> None:
        spec.worldbody.add_geom(name="plate", type=mujoco.mjtGeom.mjGEOM_BOX,
                                size=[0.1, 0.1, 0.01], pos=[0.307, 0.0, plate_top - 0.01])

    return panda.build_scene(tool, tcp, environment=plate, solref=(0.002, 1.0),
                             solimp=(0.95, 0.99, 0.0005, 0.5, 2.0),
                             friction=(0.3, 0.005, 1e-4)).compile()


@pytest.fixture(scope="module")
def far_plate() -> mujoco.MjModel:
    return _scene(TCP_REST_Z - 0.02)  # 20 mm below the tool: free space above it


@pytest.fixture(scope="module")
def near_plate() -> mujoco.MjModel:
    return _scene(TCP_REST_Z - 0.002)  # 2 mm below the tool


def _robot(model: mujoco.MjModel) -> SimulatedPanda:
    return SimulatedPanda(model, seed=0, limit_checker=FCILimitChecker())


def min_jerk(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s * s)


def reference(robot: Robot, n: int, displacement=(0.0, 0.0, 0.0), move: float = 0.8,
              wrenches: np.ndarray | None = None, dt: float = DT) -> Reference:
    """``n`` samples from the robot's current pose: a minimum-jerk move by ``displacement`` (base
    frame) over the first ``move`` fraction, then hold; constant orientation."""
    s = robot.read_state()
    t = np.arange(n) * dt
    pos = s.p + min_jerk(t / (move * t[-1]))[:, None] * np.asarray(displacement, float)
    return Reference(t=t, positions=pos, quaternions=np.tile(s.q, (n, 1)),
                     wrenches=np.zeros((n, 6)) if wrenches is None else wrenches)


def deviation_tcp(record, ref: Reference) -> np.ndarray:
    """The admittance deviation ``p_e`` (TCP frame) of every cycle: ``R(q_d)^T (p_c - p_d)``."""
    n = len(record)
    return quat_rotate(quat_conj(ref.quaternions[:n]), record.p_c - ref.positions[:n])


# ------------------------------------------------------------------ outcomes
def test_smooth_free_space_reference_finishes_and_tracks(far_plate):
    robot = _robot(far_plate)
    ref = reference(robot, 600, displacement=(0.03, 0.02, 0.0))  # 36 mm in 0.48 s, 0.14 m/s peak
    rec = run_episode(robot, ref, K_STIFF)
    assert rec.outcome is Outcome.FINISHED and rec.reason is None
    assert len(rec) == len(ref) == rec.p.shape[0] == rec.K.shape[0]
    np.testing.assert_array_equal(rec.t, ref.t)
    # the command follows the reference to the admittance's reaction to the tool's own inertia
    assert np.abs(rec.p_c - ref.positions).max() < 1e-4
    # the measured TCP lags one cycle plus the joint impedance's tracking error
    assert np.linalg.norm(rec.p - ref.positions, axis=1).max() < 1e-3
    assert np.linalg.norm(rec.p[-1] - ref.positions[-1]) < 1e-4
    np.testing.assert_array_equal(rec.K, np.tile(K_STIFF, (len(rec), 1)))


RAW = {"limit_rate": False, "cutoff_frequency": 1000.0}
"""libfranka's command path off: the commands reach the checks as sent (pylibfranka's case)."""


def test_one_millimetre_jump_is_an_fci_error(far_plate):
    robot = SimulatedPanda(far_plate, seed=0, limit_checker=FCILimitChecker(), **RAW)
    ref = reference(robot, 300)
    pos = ref.positions.copy()
    pos[100:, 0] += 1e-3  # 1 mm in one cycle: 1 m/s, 1000 m/s^2, 1e6 m/s^3
    ref = Reference(t=ref.t, positions=pos, quaternions=ref.quaternions, wrenches=ref.wrenches)
    ex = Execution(robot, ref, K_STIFF)
    assert ex.run() is Outcome.ERROR and ex.done
    assert ex.reason == CARTESIAN_ACCELERATION_DISCONTINUITY
    assert ex.k == 101  # the jump is commanded in cycle 100 and stops the robot there
    rec = ex.record()
    assert len(rec) == 101 and rec.outcome is Outcome.ERROR and rec.reason == ex.reason
    assert ex.run() is Outcome.ERROR and ex.k == 101  # a finished execution stays finished


def test_libfranka_s_command_path_smooths_the_cartesian_jump_but_not_the_joints(far_plate):
    """With libfranka 0.9's defaults (rate limiter on, 100 Hz command low-pass) the same 1 mm
    jump reaches the robot within the Cartesian limits, and the joints' limits, which libfranka's
    Cartesian limiter does not know, stop it in the same cycle."""
    robot = _robot(far_plate)
    assert robot.limit_rate and robot.cutoff_frequency == 100.0
    ref = reference(robot, 300)
    pos = ref.positions.copy()
    pos[100:, 0] += 1e-3
    ref = Reference(t=ref.t, positions=pos, quaternions=ref.quaternions, wrenches=ref.wrenches)
    ex = Execution(robot, ref, K_STIFF)
    assert ex.run() is Outcome.ERROR and ex.k == 101
    assert ex.reason == JOINT_ACCELERATION_DISCONTINUITY
    sent, received = ex.record().p_c[-1, 0], robot.read_state().p_c[0]  # libfranka's O_T_EE_c
    assert abs(sent - pos[100, 0]) < 1e-4 and abs(received - pos[100, 0]) > 5e-4


def test_soft_press_into_the_plate_terminates_on_position(near_plate):
    """15 mm into the plate at K^p = 20, with a 50 Hz controller low-pass: the plate holds the
    tool, ``z`` drifts beyond 10 mm. Without the low-pass, eq. 1 turns the first contact's
    impact into a commanded-acceleration step that the joints' limits stop at once."""
    robot = _robot(near_plate)
    ref = reference(robot, 3000, displacement=(0.0, 0.0, -0.017), move=0.9)
    raw = Execution(robot, ref, K_SOFT, termination=NO_FORCE_LIMIT, wrench_cutoff=None)
    assert raw.run() is Outcome.ERROR and raw.reason == JOINT_ACCELERATION_DISCONTINUITY
    robot = _robot(near_plate)
    ex = Execution(robot, ref, K_SOFT, termination=NO_FORCE_LIMIT, wrench_cutoff=50.0)
    assert ex.run() is Outcome.TERMINATED
    assert ex.reason == "z"
    rec = ex.record()
    last = rec.p[-1] - ref.positions[len(rec) - 1]
    assert last[2] > 0.01 and np.abs(last[:2]).max() < 1e-3
    assert len(rec) < len(ref)


def test_stiff_press_into_the_plate_terminates_on_force(near_plate):
    """Towards 3 mm into the plate at K^p = 2000 with F_d = 0: the contact force passes the 3 N
    threshold while the position is still within 10 mm of the reference."""
    robot = _robot(near_plate)
    ref = reference(robot, 3000, displacement=(0.0, 0.0, -0.005), move=0.9)
    ex = Execution(robot, ref, K_STIFF)
    assert ex.run() is Outcome.TERMINATED
    # the touch-down is an impact: several force elements pass 3 N in the same cycle, and the
    # rule names the first it checks (STATE_ELEMENTS order)
    rec = ex.record()
    assert ex.reason in ("Fx", "Fy", "Fz") and abs(rec.wrench[-1, 2]) > 3.0
    assert np.abs(rec.p[-1] - ref.positions[len(rec) - 1]).max() < 0.01


# ------------------------------------------------------------------ gains
def test_requested_stiffness_is_slewed_through_the_limiter(far_plate):
    robot = _robot(far_plate)
    K0 = np.array((600.0,) * 3 + (13.0,) * 3)
    ex = Execution(robot, reference(robot, 400), K0)
    ex.run(20)
    ex.request_stiffness([2000.0, 20.0, 1e9, 40.0, 1.0, -5.0])  # the last two beyond the range
    ex.run(100)
    ex.request_stiffness([1000.0, 1000.0, 20.0, 13.0, 13.0, 13.0])
    assert ex.run() is Outcome.FINISHED
    K = ex.record().K
    dK = np.abs(np.diff(K, axis=0))
    assert dK[:, :3].max() <= PAPER_LIMITS.max_step_p
    assert dK[:, 3:].max() <= PAPER_LIMITS.max_step_o
    assert np.all(K >= PAPER_LIMITS.lower) and np.all(K <= PAPER_LIMITS.upper)
    np.testing.assert_array_equal(K[:20], np.tile(K0, (20, 1)))
    # from the cycle after the request on, one full step per cycle until the target
    i = np.arange(1, 101)
    np.testing.assert_array_equal(K[20:120, 0], np.minimum(600 + 40 * i, 2000))
    np.testing.assert_array_equal(K[20:120, 1], np.maximum(600 - 40 * i, 20))
    np.testing.assert_array_equal(K[20:120, 3], np.minimum(13 + i, 40))
    np.testing.assert_array_equal(K[20:120, 5], np.maximum(13 - i, 1))
    np.testing.assert_array_equal(K[119], [2000, 20, 2000, 40, 1, 1])
    np.testing.assert_array_equal(K[-1], [1000, 1000, 20, 13, 13, 13])
    np.testing.assert_array_equal(ex.K, K[-1])


@pytest.mark.parametrize("zeta, critically_damped", [(1.0, True), (0.5, False)])
def test_damping_follows_the_slewed_stiffness(far_plate, zeta, critically_damped):
    """K is slewed 600 -> 2000, then F_d ramps to -4 N on the TCP x axis in 20 ms: with D
    re-derived from the new K (eq. 11) the deviation rises to F/K = 2 mm without overshoot (an
    unchanged D would leave zeta = sqrt(600 / 2000) = 0.55, 13 % overshoot); with zeta = 0.5 it
    overshoots by about 16 %."""
    robot = _robot(far_plate)
    n, k0 = 1500, 100
    w = np.zeros((n, 6))
    w[:, 0] = -4.0 * min_jerk((np.arange(n) - k0) / 20.0)
    ref = reference(robot, n, wrenches=w)
    # in free space F_ext stays near 0, 4 N away from F_d: no force termination here
    ex = Execution(robot, ref, (600.0,) * 3 + (40.0,) * 3, zeta=zeta, termination=NO_FORCE_LIMIT)
    ex.request_stiffness(K_STIFF)
    assert ex.run() is Outcome.FINISHED
    rec = ex.record()
    assert np.all(rec.K[k0:] == K_STIFF)
    p_e = deviation_tcp(rec, ref)[:, 0]
    assert abs(p_e[-1] - 4.0 / 2000.0) < 0.01 * 4.0 / 2000.0
    overshoot = p_e.max() / p_e[-1] - 1.0
    if critically_damped:
        assert overshoot < 1e-3
        assert np.all(np.diff(p_e[k0:]) > -1e-6)  # monotonic up to sensor noise
    else:
        assert overshoot > 0.1


# ------------------------------------------------------------------ wrench filter
class StepRobot(Robot):
    """Stand-in robot: reaches every command exactly and reads ``F_ext = step`` (TCP frame) from
    cycle ``k0`` on, zero before."""

    def __init__(self, step, k0: int) -> None:
        self.step, self.k0, self.k = np.asarray(step, float), k0, 0
        self.state = RobotState(p=np.array([0.4, 0.0, 0.3]), q=np.array([0.0, 1.0, 0.0, 0.0]))

    def read_state(self) -> RobotState:
        return self.state

    def command(self, p, q) -> None:
        self.state.p[:], self.state.q[:] = p, q
        self.k += 1
        self.state.wrench[:] = self.step if self.k >= self.k0 else 0.0

    def reset(self, joint_pos=None) -> RobotState:
        raise NotImplementedError


@pytest.mark.parametrize("cutoff", [50.0, 10.0, None])
def test_wrench_reaches_the_controller_through_a_first_order_low_pass(cutoff):
    """A step of F_ext reaches eq. 1 as ``F (1 - exp(-2 pi f_c t))`` sampled at the cycles (the
    raw step for ``None``): the commands equal those of an admittance controller fed that
    response by hand."""
    n, k0 = 200, 50
    step = np.array([2.0, -1.0, 3.0, 0.1, -0.2, 0.05])
    robot = StepRobot(step, k0)
    ref = reference(robot, n)
    ex = Execution(robot, ref, K_STIFF, wrench_cutoff=cutoff, termination=NO_FORCE_LIMIT)
    assert ex.run() is Outcome.FINISHED
    rec = ex.record()
    np.testing.assert_array_equal(rec.wrench[k0:], np.tile(step, (n - k0, 1)))  # raw recorded
    j = np.arange(n) - k0 + 1  # samples of the step seen so far, at cycle k
    response = np.ones(n) if cutoff is None else 1.0 - np.exp(-2 * np.pi * cutoff * DT * j)
    filtered = np.where(j[:, None] > 0, response[:, None] * step, 0.0)
    ctrl = AdmittanceController(M=DEFAULT_M, K=K_STIFF, zeta=1.0, dt=DT)
    expected = np.array([ctrl.update(filtered[k], ref.wrenches[k], ref.positions[k],
                                     ref.quaternions[k])[0] for k in range(n)])
    np.testing.assert_allclose(rec.p_c, expected, rtol=0, atol=1e-12)
    assert np.abs(rec.p_c[k0:] - ref.positions[k0:]).max() > 1e-5  # the step does move it


def test_termination_reads_the_measured_wrench_not_the_filtered_copy():
    """Termination is on the measured state (paper Sec. V): with a 3 N threshold a 10 N step
    terminates in its first cycle whatever the controller's low-pass, which only shapes what
    eq. 1 sees (the commands of the last cycle before the step are the same for every cut-off)."""
    k0, step = 30, np.array([0.0, 0.0, 10.0, 0.0, 0.0, 0.0])
    for cutoff in (None, 50.0, 5.0):
        robot = StepRobot(step, k0)
        ex = Execution(robot, reference(robot, 200), K_STIFF, wrench_cutoff=cutoff)
        assert ex.run() is Outcome.TERMINATED and ex.reason == "Fz"
        assert ex.k == k0 + 1


class LateHostRobot(StepRobot):
    """Reaches every command exactly, in free space, on a clock: after the commands in ``late``
    (index: cycles missed) the robot's time jumps as a real robot's does when the host missed
    cycles (it extrapolated those commands itself). Keeps each command with its robot time."""

    def __init__(self, late: dict[int, int]) -> None:
        super().__init__(np.zeros(6), k0=0)
        self.late, self.sent = late, []

    def command(self, p, q) -> None:
        self.sent.append((round(self.state.time / DT), np.array(p)))
        super().command(p, q)
        self.state.time += DT * (1 + self.late.get(len(self.sent) - 1, 0))


def test_cycles_the_host_missed_are_stepped_so_commands_keep_the_robot_s_time():
    """After missed cycles (inside a chunk and between two ``run`` calls, as a policy's step
    would miss them) the next command is the reference at the robot's time, not the one after
    the last sent (a step back of a cycle's motion, which the FCI refuses); the missed cycles are
    not sent but are recorded, so the episode still ends with the reference."""
    n = 300
    robot = LateHostRobot({40: 1, 98: 3})  # after cycles 40 and 99
    ref = reference(robot, n, displacement=(0.02, 0.0, 0.0), move=1.0)
    ex = Execution(robot, ref, K_STIFF, termination=NO_FORCE_LIMIT)
    while ex.run(50) is None:  # the second gap falls at the end of a chunk
        pass
    assert ex.outcome is Outcome.FINISHED and len(ex.record()) == n
    cycles = [k for k, _ in robot.sent]
    assert len(cycles) == n - 4 and {41, 100, 101, 102}.isdisjoint(cycles)
    for k, p in robot.sent:  # free space: the command is the reference of its robot cycle
        np.testing.assert_allclose(p, ref.positions[k], rtol=0, atol=1e-12)


# ------------------------------------------------------------------ inputs
def test_bad_inputs_raise_clear_errors(far_plate):
    robot = _robot(far_plate)
    ref = reference(robot, 50)
    # the message names the robot's period and the reference's step (printed unrounded, 0.0019..)
    with pytest.raises(ValueError, match=r"sampled every 0\.001 s \(the robot's period\); its "
                                         r"steps range over 0\.00(2|1999)"):
        Execution(robot, reference(robot, 50, dt=2e-3), K_STIFF)
    uneven = Reference(t=np.r_[ref.t[:25], ref.t[25:] + 1e-4], positions=ref.positions,
                       quaternions=ref.quaternions, wrenches=ref.wrenches)
    with pytest.raises(ValueError, match="sampled every 0.001 s"):
        Execution(robot, uneven, K_STIFF)  # one uneven step anywhere is refused
    one = Reference(t=ref.t[:1], positions=ref.positions[:1], quaternions=ref.quaternions[:1],
                    wrenches=ref.wrenches[:1])
    with pytest.raises(ValueError, match="at least two samples"):
        Execution(robot, one, K_STIFF)
    for K0 in ((10.0,) * 3 + (13.0,) * 3, (600.0,) * 3 + (13.0, 13.0, 41.0),
               (600.0, math.nan, 600.0, 13.0, 13.0, 13.0)):
        with pytest.raises(ValueError, match="outside the gain limits"):
            Execution(robot, ref, K0)
    for cutoff in (0.0, -50.0, math.nan):
        with pytest.raises(ValueError, match="wrench cut-off must be positive"):
            Execution(robot, ref, K_STIFF, wrench_cutoff=cutoff)
    ex = Execution(robot, ref, K_STIFF)
    for K in ((math.nan,) + K_STIFF[1:], K_STIFF[:5] + (math.inf,)):
        with pytest.raises(ValueError, match="requested stiffness must be finite"):
            ex.request_stiffness(K)
    np.testing.assert_array_equal(ex.K_target, K_STIFF)  # a refused request changes nothing


def test_limits_whose_stiffest_gain_is_unstable_are_refused(far_plate):
    """With a tiny virtual mass the paper's stiffest K would be unstable at 1 kHz: refused at
    construction, not discovered (and silently skipped) mid-episode."""
    robot = _robot(far_plate)
    ref = reference(robot, 50)
    with pytest.raises(ValueError, match="upper stiffness .* is unstable"):
        Execution(robot, ref, [20.0] * 3 + [1.0] * 3, M=[5.0] * 3 + [1e-5] * 3)
