"""The FR3 backend against franka-sim: the libfranka protocol, over loopback, in another process.

The simulator runs from its own virtual environment (built from the registry into the cache on
first use, then reused) with this project's FR3 model, and is stopped by its PID. These tests
fail, not skip, when the simulator or pylibfranka is missing: CI must show that the backend talks
the real protocol. The robot starts every test from Franka's ready posture (franka-sim's own
start has joint 2 at 0, where joints 1 and 3 are coaxial: a singular posture in which the
robot's joint-space checks of a Cartesian command trip on micrometres).
"""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Iterator
from pathlib import Path

import mujoco
import numpy as np
import pylibfranka  # noqa: F401  (a missing binding fails here, as it must)
import pytest
from rdt_process import CPF, CPT, rdt_sensor
from typer.testing import CliRunner

from contact_skills.cli.app import app
from contact_skills.core.demonstration import Demonstration
from contact_skills.core.profiles import minimum_jerk
from contact_skills.core.spatial import quat_conj, quat_rotate
from contact_skills.dmp import ContactDMP
from contact_skills.franka.base import STREAM_ERRORS, WORKSPACE_VIOLATION, FrankaConfig
from contact_skills.franka.fr3 import FR3Robot
from contact_skills.franka.rdt import RDTClient
from contact_skills.franka.wrench_source import RDTWrench
from contact_skills.robot.limits import CARTESIAN_VELOCITY_DISCONTINUITY, ERROR_NAMES
from contact_skills.runtime.execution import Execution, Outcome
from contact_skills.sim.franka_sim import FrankaSim, HandPush, ensure_venv, sim_arm_mjcf
from contact_skills.sim.panda import PANDA_Q_REST, build_panda

TCP = (0.0, 0.0, 0.1)  # a 10 cm tool along the flange axis: the backend must make it libfranka's EE

ON_FRANKA_SIM = pytest.mark.flaky(reruns=3, reruns_delay=2)
"""For every test that runs against franka-sim: up to three reruns. franka-sim is a Python 1 kHz
server on the same two cores as the client, so a stall of 20 ms on either side (the machine's
load) ends a motion with ``communication_constraints_violation``, which is the host and not the
code under test (the clean-clone CI runs of 2026-12-21 lost one test each so, a different one
each time); a rerun repeats the same scenario from a fresh start."""
pytestmark = ON_FRANKA_SIM


@contextlib.contextmanager
def running_sim(where: Path, hand: HandPush | None = None) -> Iterator[FrankaSim]:
    """franka-sim on loopback in its own process, simulating this project's FR3 (written to
    ``where``), with an optional simulated hand; stopped by its PID at the end."""
    mjcf = where / "fr3.xml"
    mjcf.write_text(sim_arm_mjcf("fr3"))
    with FrankaSim(ensure_venv(), mjcf, where / "server.log", hand=hand) as sim:
        yield sim


@pytest.fixture(scope="module")
def franka_sim(tmp_path_factory):
    with running_sim(tmp_path_factory.mktemp("franka_sim")) as sim:
        yield sim


JOINT_SPEED = 0.25
"""The tests' joint moves, as a fraction of the FR3's limits (the backend's default is 0.2). At
0.5 a move peaks at 5 rad/s^2 on joint 6, and on CI's machine a cycle around that peak reached
franka-sim as a 5065 rad/s^3 jerk against its 5000 limit (joint_motion_generator_acceleration_
discontinuity, in the calibration's 40 deg wrist move): half the acceleration, half that."""


def connect(wrench=None, **config) -> FR3Robot:
    config.setdefault("joint_speed", JOINT_SPEED)
    return FR3Robot(FrankaConfig("127.0.0.1", tcp_pos=TCP, realtime=False, **config), wrench)


def fk_tcp(joints) -> np.ndarray:
    """The TCP position by this project's own FR3 model, at the given joints."""
    model = build_panda(robot="fr3", with_ft_sensor=False).compile()
    data = mujoco.MjData(model)
    data.qpos[:7] = joints
    mujoco.mj_kinematics(model, data)
    flange = model.site("flange").id
    return data.site_xpos[flange] + data.site_xmat[flange].reshape(3, 3) @ np.array(TCP)


def ramp(robot: FR3Robot, p0, q0, delta, cycles: int) -> None:
    """Command a rest-to-rest move by ``delta`` over ``cycles`` of the robot's clock; stop at the
    first error. A cycle the host missed (the robot extrapolated it) is skipped, as a libfranka
    client must: the move's first test in a module runs while franka-sim warms up."""
    k, start = 0, None
    while k <= cycles:
        robot.command(p0 + minimum_jerk(k / cycles) * np.asarray(delta), q0)
        if robot.error is not None:
            return
        now = robot.read_state().time
        start = now if start is None else start
        k = max(k + 1, 1 + round((now - start) / 1e-3))


def test_a_smooth_2cm_motion_arrives_and_is_logged(franka_sim):
    with connect() as robot:
        s = robot.reset(PANDA_Q_REST)
        assert robot.error is None
        np.testing.assert_allclose(s.joint_pos, PANDA_Q_REST, atol=0.02)  # the joint move
        np.testing.assert_allclose(s.p, fk_tcp(s.joint_pos), atol=2e-4)  # EE = this TCP
        p0, q0 = s.p.copy(), s.q.copy()
        ramp(robot, p0, q0, [0.02, 0.0, 0.0], 800)
        assert robot.error is None, robot.error_message
        robot.finish()
        s = robot.read_state()
        np.testing.assert_allclose(s.p - p0, [0.02, 0.0, 0.0], atol=1.5e-3)
        log = robot.log.arrays()
        assert robot.log.n >= 800
        final_c = log["O_T_EE_c"][-1].reshape(4, 4).T
        np.testing.assert_allclose(final_c[:3, 3], p0 + [0.02, 0.0, 0.0], atol=1e-4)
        # q, dq, q_d and O_F_ext_hat_K are kept per cycle (franka-sim leaves q_d at its last
        # joint-mode target during a Cartesian motion, so only the shape is checked)
        assert log["q"].shape == log["q_d"].shape == (robot.log.n, 7)
        assert log["O_F_ext_hat_K"].shape == (robot.log.n, 6)
        timing = robot.log.timing()
        assert timing["cycles"] == robot.log.n and timing["min_success_rate"] > 0.5


def test_the_readmes_first_motion_runs_as_written(franka_sim, capsys):
    """The README's first 2 cm motion, its address swapped for franka-sim's, from Franka's
    ready posture (issue 28: it raised RealtimeException as written): no error, 2 cm along x,
    inside its box. (From franka-sim's own start, where joints 1 and 3 are coaxial, the arm
    drifted 3.5 mm sideways on the way.)"""
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme[readme.index("**A first 2 cm motion**"):]
    code = section[section.index("```python\n") + 10:section.index("\n```\n")]
    assert "realtime=False" in code and "172.16.0.2" in code
    with connect() as robot:
        robot.reset(PANDA_Q_REST)
    namespace: dict = {}
    exec(compile(code.replace("172.16.0.2", "127.0.0.1"), "README.md", "exec"),  # noqa: S102
         namespace)  # the README's own code, run as a reader would
    robot, p0 = namespace["robot"], namespace["p0"]
    assert robot.error is None, robot.error_message
    np.testing.assert_allclose(robot.read_state().p - p0, [0.02, 0.0, 0.0], atol=1.5e-3)
    assert "lost_cycles" in capsys.readouterr().out  # its timing printed


def test_a_5mm_jump_without_the_command_path_stops_with_the_mapped_error_then_recovers(franka_sim):
    with connect(limit_rate=False, cutoff_frequency=1000.0) as robot:
        s = robot.reset(PANDA_Q_REST)
        p0, q0 = s.p.copy(), s.q.copy()
        for k in range(10):
            robot.command(p0 + (k >= 5) * np.array([0.005, 0.0, 0.0]), q0)
            if robot.error is not None:
                break
        # the jump's cycle (5) or, when the simulator's process was descheduled, a cycle or two
        # later (seen once in CI at 7): never before the jump, and never not at all
        assert 5 <= k and robot.error == CARTESIAN_VELOCITY_DISCONTINUITY, (k, robot.error)
        assert robot.error in ERROR_NAMES and "reflex" in robot.error_message
        robot.command(p0, q0)  # ignored while stopped
        assert robot.error == CARTESIAN_VELOCITY_DISCONTINUITY
        robot.recover()
        assert robot.error is None
        s = robot.read_state()
        p1, q1 = s.p.copy(), s.q.copy()
        ramp(robot, p1, q1, [0.0, 0.01, 0.0], 600)
        assert robot.error is None, robot.error_message
        robot.finish()
        np.testing.assert_allclose(robot.read_state().p - p1, [0.0, 0.01, 0.0], atol=3e-3)


def _demonstration(p0, q0, delta, duration=0.8, wrench=(0.0,) * 6) -> Demonstration:
    """A rest-to-rest move by ``delta``, its wrench rising to ``wrench`` along the same
    profile."""
    t = np.arange(int(duration * 1000) + 1) * 1e-3
    s = minimum_jerk(t / duration)
    return Demonstration(t=t, positions=p0 + s[:, None] * np.asarray(delta),
                         quaternions=np.tile(q0, (len(t), 1)),
                         wrenches=s[:, None] * np.asarray(wrench, dtype=float),
                         task="test", source="synthetic")


def test_execution_of_a_dmp_yields_to_the_wrench_of_an_rdt_sensor(franka_sim):
    # the sensor, in its own process, streams nothing while the reset zeroes it, then 2 N along
    # the TCP's z: what the environment exerts on the tool, in the sensor (= TCP) frame
    with rdt_sensor((0.0, 0.0, 2.0, 0.0, 0.0, 0.0)) as port:
        client = RDTClient("127.0.0.1", port, counts_per_force=CPF, counts_per_torque=CPT)
        with connect(RDTWrench(client)) as robot:
            s = robot.reset(PANDA_Q_REST)  # zeroes the sensor: no push yet
            dmp = ContactDMP.fit(_demonstration(s.p.copy(), s.q.copy(), [0.015, 0.0, 0.0]), 30)
            reference = dmp.rollout(start=(s.p.copy(), s.q.copy()))
            K = (600.0,) * 3 + (13.0,) * 3
            execution = Execution(robot, reference, K)
            outcome = execution.run()
            robot.finish()
            assert outcome == Outcome.FINISHED, (execution.reason, robot.error_message)
    record = execution.record()
    np.testing.assert_allclose(record.wrench[-200:, 2], 2.0)
    # the admittance yields along the TCP's z by F / K at the end of the movement
    x_e = quat_rotate(quat_conj(reference.quaternions[-1]),
                      record.p_c[-1] - reference.positions[-1])
    np.testing.assert_allclose(x_e, [0.0, 0.0, 2.0 / 600.0], atol=3e-4)
    # and the arm followed the command
    np.testing.assert_allclose(record.p[-1], record.p_c[-1], atol=1e-3)


class StalledFR3(FR3Robot):
    """An FR3 whose host stalls before its ``at``-th command of a motion, as a policy's forward
    pass or a garbage collection would, so that the robot misses ``cycles`` cycles of its own.

    franka-sim's cycle is as long as its own work takes, not 1 ms (2.8-3 ms here, and a 15 ms
    stall missed one cycle on CI's machine), so the stall is ``cycles`` of the cycles measured
    before it."""

    def __init__(self, config: FrankaConfig, at: int, cycles: int) -> None:
        super().__init__(config)
        self.at, self.cycles, self.commands, self.sent_at = at, cycles, 0, []

    def command(self, p, q) -> None:
        self.commands += 1
        self.sent_at.append(time.perf_counter())
        if self.commands == self.at:
            time.sleep(self.cycles * float(np.median(np.diff(self.sent_at[-100:]))))
        super().command(p, q)


@pytest.mark.parametrize("path", [{}, {"limit_rate": False, "cutoff_frequency": 1000.0}],
                         ids=["command path", "no path"])
def test_a_skill_rides_out_cycles_the_host_missed(franka_sim, path):
    """A stall of 6 of the robot's cycles in the middle of a 2 cm, 0.6 s move (peak 0.06 m/s):
    the robot extrapolates the missed commands, the execution steps those cycles and the next
    command is the one for the robot's time. Stepped one cycle after the last sent instead, it
    stepped the velocity back by a cycle's motion, which franka-sim refused as a velocity
    discontinuity. With libfranka's command path, the path goes on from the robot's own
    extrapolated command.

    Whether the robot misses a cycle during the host's stall depends on the machine's load:
    beside two trainings, a third of the moves showed no gap in the periods the host read, though
    the stall lasted 8-42 ms (cause not found). So every move must finish, and up to 3 are made
    until one misses a cycle; if none does, the case was not met, and the test says so by
    skipping."""
    config = FrankaConfig("127.0.0.1", tcp_pos=TCP, realtime=False, **path)
    for _ in range(3):
        with StalledFR3(config, at=300, cycles=6) as robot:
            s = robot.reset(PANDA_Q_REST)
            dmp = ContactDMP.fit(_demonstration(s.p.copy(), s.q.copy(), [0.02, 0.0, 0.0], 0.6),
                                 30)
            execution = Execution(robot, dmp.rollout(start=(s.p.copy(), s.q.copy())),
                                  (2000.0,) * 3 + (40.0,) * 3)
            outcome = execution.run()
            robot.finish()
            periods = robot.log.arrays()["period"]
        assert outcome == Outcome.FINISHED, (execution.reason, robot.error_message)
        if periods.max() >= 0.002:  # the robot did miss cycles
            assert robot.commands < len(execution.record())  # and those were not sent
            return
    pytest.skip("franka-sim missed no cycle in 3 stalled moves on this loaded machine")


def test_a_motion_the_robot_stopped_for_lost_commands_stores_them(franka_sim):
    """A stall of 60 of the robot's cycles in a motion: the robot stops it after 20 lost in a
    row (communication_constraints_violation), whose states never arrive; the timing counts
    them (issue 28: such an episode stored 0 lost cycles)."""
    config = FrankaConfig("127.0.0.1", tcp_pos=TCP, realtime=False)
    with StalledFR3(config, at=300, cycles=60) as robot:
        s = robot.reset(PANDA_Q_REST)
        ramp(robot, s.p.copy(), s.q.copy(), [0.02, 0.0, 0.0], 800)
        assert robot.error == "communication_constraints_violation", robot.error_message
        timing = robot.log.timing()
    assert timing["lost_cycles"] >= 20 and timing["longest_lost_run"] >= 20


class JointStallFR3(FR3Robot):
    """An FR3 whose host stalls ``ms`` milliseconds once, before the ``at``-th command of the
    next joint move after :meth:`arm`: at 300 of a 40 degree wrist move, near its peak
    acceleration."""

    def __init__(self, config: FrankaConfig, at: int = 300, ms: float = 18.0) -> None:
        super().__init__(config)
        self.at, self.ms, self.armed = at, ms, False

    def arm(self) -> None:
        self.armed = True

    def _joint_motion(self, trajectory) -> None:
        stall, self.armed, commands = self.armed, False, [0]

        def stalled(q0, t):
            commands[0] += 1
            if stall and commands[0] == self.at:
                time.sleep(self.ms / 1e3)
            return trajectory(q0, t)

        super()._joint_motion(stalled)


def test_a_joint_move_a_host_stall_stopped_is_made_again_from_where_the_arm_stopped(franka_sim):
    """An 18 ms stall of the host in the middle of a joint move (franka-sim's robot then misses
    10-15 of its cycles) stopped it with a discontinuity in 6 of 6 tries here. Without retries
    that is the move's error; with one, the move goes on from where the arm stopped and arrives.
    Whether the stall costs the robot cycles depends on the machine, so up to 3 rounds are made
    until the stall stops the move without retries; if none does, the test skips."""
    goal = np.array(PANDA_Q_REST)
    goal[4] += np.radians(40.0)
    for _ in range(3):
        with JointStallFR3(FrankaConfig("127.0.0.1", tcp_pos=TCP, realtime=False,
                                        joint_speed=JOINT_SPEED, joint_move_retries=0)) as robot:
            robot.reset(PANDA_Q_REST)
            robot.arm()
            try:
                robot.move_to_joint_positions(goal)
                continue  # the stall cost no cycles, or too few
            except RuntimeError as e:
                assert robot.error in STREAM_ERRORS and robot.error in str(e), e
        with JointStallFR3(FrankaConfig("127.0.0.1", tcp_pos=TCP, realtime=False,
                                        joint_speed=JOINT_SPEED)) as robot:
            robot.reset(PANDA_Q_REST)
            for _ in range(3):  # each move must arrive; one at least must have been stopped
                robot.arm()
                robot.move_to_joint_positions(goal)
                np.testing.assert_allclose(robot.read_state().joint_pos, goal, atol=0.01)
                assert robot.error is None and len(robot.joint_move_stops) <= 3
                robot.move_to_joint_positions(PANDA_Q_REST)
            assert robot.joint_move_stops and set(robot.joint_move_stops) <= STREAM_ERRORS
        return
    pytest.skip("an 18 ms host stall never stopped a joint move on this machine")


def _store_dmp(tmp_path, p0, q0, delta, duration=0.8, basis=30,
               wrench=(0.0,) * 6) -> tuple[str, str]:
    """A peg-in-hole DMP in a fresh store, fitted to a synthetic demonstration from ``p0``."""
    demo = _demonstration(p0, q0, delta, duration, wrench)
    rows = np.hstack([demo.t[:, None], demo.positions, demo.quaternions, demo.wrenches])
    csv = tmp_path / "demo.csv"
    np.savetxt(csv, rows, delimiter=",", comments="",
               header="t,x,y,z,qw,qx,qy,qz,fx,fy,fz,mx,my,mz")
    db = str(tmp_path / "store.db")
    runner = CliRunner()
    out = runner.invoke(app, ["import", str(csv), "--task", "peg-in-hole", "--db", db, "--json"])
    demo_id = json.loads(out.stdout)["id"]
    out = runner.invoke(app, ["fit", "--demo", str(demo_id), "--basis", str(basis), "--db", db,
                              "--json"])
    return str(json.loads(out.stdout)["id"]), db


def test_execute_on_the_robot_stops_at_the_workspace_box_and_goes_on(franka_sim, tmp_path):
    with connect() as robot:
        s = robot.reset(PANDA_Q_REST)
        p0, q0 = s.p.copy(), s.q.copy()
    dmp, db = _store_dmp(tmp_path, p0, q0, [0.0, 0.0, -0.01])  # 1 cm down
    floor = p0[2] - 0.004  # the box ends 4 mm below the start
    box = ",".join(str(v) for v in (*(p0 - 0.2)[:2], floor, *(p0 + 0.2)))
    args = ["execute", "--dmp", dmp, "--stiffness", "600,13", "--trials", "2",
            "--robot", "fr3:127.0.0.1", "--ft", "robot", "--no-realtime", "--tcp", "0,0,0.1",
            "--workspace", box, "--db", db, "--json"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    # both episodes stop at the floor: the second after the first was recovered and the arm
    # was brought back to the start
    assert out["outcomes"] == {WORKSPACE_VIOLATION: 2} and len(out["episode_ids"]) == 2
    shown = CliRunner().invoke(app, ["show", "--episode", str(out["episode_ids"][1]),
                                     "--db", db, "--json"])
    assert shown.exit_code == 0 and WORKSPACE_VIOLATION in shown.stdout


def test_execute_on_the_robot_refuses_a_dmp_the_check_fails_before_connecting(tmp_path):
    # 1 cm in 20 ms: the pre-flight check predicts FCI violations, and the command stops before
    # it connects (nothing listens at this address)
    p0, q0 = np.array([0.3, 0.0, 0.4]), np.array([0.0, 1.0, 0.0, 0.0])
    dmp, db = _store_dmp(tmp_path, p0, q0, [0.0, 0.0, -0.01], duration=0.02, basis=10)
    result = CliRunner().invoke(app, ["execute", "--dmp", dmp, "--stiffness", "600,13",
                                      "--robot", "fr3:127.0.0.254", "--db", db])
    assert result.exit_code == 1
    assert "pre-flight check: FAIL" in result.output and "--force" in result.output


def test_the_garbage_collector_waits_while_the_arm_moves(franka_sim):
    """A full collection (126 ms with SAC loaded) inside a motion would lose the robot 20+
    cycles: it is off from a motion's first command to its end at rest, and on again after."""
    import gc

    with connect() as robot:
        s = robot.reset(PANDA_Q_REST)
        assert gc.isenabled()
        robot.command(s.p.copy(), s.q.copy())
        assert not gc.isenabled() and gc.get_freeze_count() > 0  # nor does a forced one walk
        robot.finish()
        assert gc.isenabled() and gc.get_freeze_count() == 0
        gc.disable()  # a caller's own choice is left alone
        try:
            robot.command(s.p.copy(), s.q.copy())
            robot.finish()
            assert not gc.isenabled()
        finally:
            gc.enable()
