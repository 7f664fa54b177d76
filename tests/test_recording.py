"""Hand-guided recording without a robot: samples to a demonstration, the guiding law, the
recording's start, stop and Ctrl-C on a stand-in robot, the keyboard on a pseudo-terminal, the
Panda's torque loop at the bindings boundary, and the ``record`` command's refusals.

The recording against the FR3's protocol (franka-sim, a simulated hand, an RDT sensor on
loopback) is ``tests/test_record_on_franka_sim.py``.
"""

from __future__ import annotations

import json
import os
import signal
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from typer.testing import CliRunner

from contact_skills.cli.app import app
from contact_skills.core.demonstration import DemonstrationError
from contact_skills.franka.base import (
    FORCE_LIMIT_VIOLATION,
    WORKSPACE_VIOLATION,
    CycleLog,
    FrankaConfig,
    Guard,
)
from contact_skills.franka.guiding import (
    BRAKE_DAMPING,
    BRAKE_RAMP,
    GUIDING_DAMPING,
    LIMIT_MARGIN,
    LIMIT_STIFFNESS,
    GuidingLaw,
)
from contact_skills.hardware.recording import (
    KEY_POLL_CYCLES,
    MAX_FILLED_GAP,
    MAX_RECORDING,
    Keyboard,
    demonstration_from_samples,
    record,
)
from contact_skills.robot.interface import DT, RobotState
from contact_skills.robot.models import robot_model
from contact_skills.sim.panda import PANDA_Q_REST

sys.path.insert(0, str(Path(__file__).parent))
from test_franka_panda import LIB, TCP, Command, FakeRobot  # noqa: E402  (the Panda stand-in)

from contact_skills.franka.panda import PandaRobot  # noqa: E402

Q_Y90 = np.array([np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0])


def samples(n: int, t0: float = 5.0, lost: tuple[int, ...] = ()) -> np.ndarray:
    """``n`` rows of a straight 1 mm/ms move at the robot's clock from ``t0``, skipping the
    cycles in ``lost``."""
    k = np.array([i for i in range(n + len(lost)) if i not in lost], dtype=float)
    rows = np.zeros((len(k), 14))
    rows[:, 0] = t0 + k * DT
    rows[:, 1] = 1e-3 * k
    rows[:, 4:8] = Q_Y90
    rows[:, 10] = -2.0 - 0.01 * k  # fz
    return rows


# ---------------------------------------------------------------- samples -> demonstration
def test_samples_become_a_demonstration_on_the_1khz_grid_from_zero():
    rows = samples(40, lost=(7, 20, 21))
    rows[25:, 4:8] *= -1  # the same rotations, on the other hemisphere
    demo = demonstration_from_samples(rows, task="peg-in-hole", source="fr3", notes="n",
                                      meta={"robot": "fr3:1.2.3.4"})
    assert len(demo) == 43 and demo.sample_rate == 1000.0
    np.testing.assert_array_equal(demo.t, np.arange(43) * DT)
    # the lost cycles are filled on the line, the recorded ones kept as they were
    np.testing.assert_allclose(demo.positions[:, 0], 1e-3 * np.arange(43), atol=1e-15)
    np.testing.assert_allclose(demo.wrenches[:, 2], -2.0 - 0.01 * np.arange(43), atol=1e-12)
    np.testing.assert_allclose(demo.quaternions, np.tile(Q_Y90, (43, 1)), atol=1e-12)
    assert (demo.task, demo.source, demo.notes) == ("peg-in-hole", "fr3", "n")
    assert demo.meta == {"robot": "fr3:1.2.3.4", "filled_cycles": 3}


def test_a_recording_without_lost_cycles_is_kept_bit_for_bit():
    rows = samples(30)
    demo = demonstration_from_samples(rows, task="peg-in-hole", source="panda")
    np.testing.assert_array_equal(demo.positions, rows[:, 1:4])
    np.testing.assert_array_equal(demo.wrenches, rows[:, 8:14])
    assert demo.meta["filled_cycles"] == 0


@pytest.mark.parametrize("change, problem", [
    (lambda r: r[:, :13], "shape"),
    (lambda r: r[:5], "at least"),
    (lambda r: np.vstack([r[:10], r[9:]]), "does not increase"),
    (lambda r: np.where(np.arange(14) == 0, r + 3e-4 * (np.arange(len(r)) == 12)[:, None], r),
     "off the 1 kHz grid"),
    (lambda r: np.vstack([r[:10], r[10 + MAX_FILLED_GAP + 1:]]), "cycles lost"),
    (lambda r: np.where(np.arange(14) == 4, 0.5, r), "norm"),
    (lambda r: np.where(np.arange(14) == 9, np.nan, r), "NaN"),
])
def test_bad_samples_are_refused(change, problem):
    with pytest.raises(DemonstrationError, match=problem):
        demonstration_from_samples(change(samples(40)), task="peg-in-hole", source="fr3")


def test_a_gap_of_the_most_lost_cycles_is_still_filled():
    rows = samples(40)
    demo = demonstration_from_samples(np.vstack([rows[:10], rows[10 + MAX_FILLED_GAP:]]),
                                      task="peg-in-hole", source="fr3")
    assert demo.meta["filled_cycles"] == MAX_FILLED_GAP and len(demo) == 40


# ---------------------------------------------------------------- the guiding law
def test_the_guiding_law_damps_pulls_inside_the_limits_and_brakes_smoothly():
    law = GuidingLaw("fr3")
    lim = robot_model("fr3")
    mid = (np.asarray(lim.q_min) + np.asarray(lim.q_max)) / 2
    dq = np.array([0.5, -0.2, 0.1, 0.3, -1.0, 0.4, 2.0])
    np.testing.assert_allclose(law.torque(mid, dq), -np.asarray(GUIDING_DAMPING) * dq)
    # 0.05 rad inside the margin of the upper limit of joint 1 and the lower of joint 4
    q = mid.copy()
    q[0] = lim.q_max[0] - LIMIT_MARGIN + 0.05
    q[3] = lim.q_min[3] + LIMIT_MARGIN - 0.05
    tau = law.torque(q, np.zeros(7))
    np.testing.assert_allclose(tau, [-0.05 * LIMIT_STIFFNESS, 0, 0, 0.05 * LIMIT_STIFFNESS,
                                     0, 0, 0], atol=1e-12)
    # braking: the damping rises without a step, to BRAKE_DAMPING times within BRAKE_RAMP
    ramp = np.array([law.torque(mid, dq, k)[0] for k in range(int(BRAKE_RAMP / DT) + 5)])
    assert ramp[0] == pytest.approx(-GUIDING_DAMPING[0] * 0.5)
    assert ramp[-1] == pytest.approx(-GUIDING_DAMPING[0] * 0.5 * BRAKE_DAMPING)
    # at 0.5 rad/s the torque changes by at most a fifth of libfranka's 1 Nm per cycle
    assert np.all(np.diff(ramp) <= 0) and np.max(np.abs(np.diff(ramp))) < 0.2
    assert law.at_rest(np.full(7, 0.005)) and not law.at_rest(dq)
    with pytest.raises(ValueError, match="7 positive"):
        GuidingLaw("fr3", damping=(1.0,) * 6)


# ---------------------------------------------------------------- record() on a stand-in
class GuidedArm:
    """A robot that is hand-guided along +x at 1 m/s, behind ``record``'s calls."""

    robot_name = "fr3"

    def __init__(self, *, lost=(), error_at=None, interrupt_at=None, keys=None) -> None:
        self.state = RobotState(q=Q_Y90.copy())
        self.log = CycleLog(capacity=16)
        self.error_message = None
        self.lost, self.error_at, self.interrupt_at = set(lost), error_at, interrupt_at
        self.keys = keys or {}  # cycle -> (fd, bytes) written to a terminal at that cycle
        self.resets = 0
        self.stopped_at = None  # the cycle whose step asked to stop

    def reset(self):
        self.resets += 1
        self.state.time = 10.0
        return self.state

    def read_state(self):
        return self.state

    def guide(self, step) -> None:
        s, k = self.state, 0
        while k < 100_000:
            k += 1
            s.time += DT * (2 if k in self.lost else 1)
            s.p[:] = [s.time - 10.0, 0.0, 0.3]  # 1 mm per ms of robot time
            s.wrench[:] = [0.0, 0.0, -1.0, 0.0, 0.0, 0.0]
            fs = SimpleNamespace(time=s.time, q=[0.0] * 7, dq=[0.0] * 7, q_d=[0.0] * 7,
                                 O_T_EE_c=[0.0] * 16, O_F_ext_hat_K=[0.0] * 6,
                                 control_command_success_rate=1.0)
            self.log.append(fs, float(k) * DT, DT * (2 if k in self.lost else 1))
            if k in self.keys:
                os.write(*self.keys[k])
            if k == self.interrupt_at:
                os.kill(os.getpid(), signal.SIGINT)
            if k == self.error_at:
                s.error, self.error_message = WORKSPACE_VIOLATION, "TCP left the box"
                return
            if not step(s):
                self.stopped_at = k
                return


def test_a_timed_recording_keeps_every_cycle_from_the_first_with_its_timing():
    arm = GuidedArm(lost=(30,))
    rec = record(arm, "peg-in-hole", duration=0.05, meta={"robot": "fr3:x"})
    demo = rec.demonstration
    assert arm.resets == 1 and rec.stopped_by == "duration" and rec.error is None
    # 0.05 s of robot time at 1 kHz, one lost cycle filled; t from 0
    assert len(demo) == 51 and demo.t[-1] == pytest.approx(0.05)
    np.testing.assert_allclose(demo.positions[:, 0], 1e-3 * np.arange(1, 52), atol=1e-12)
    np.testing.assert_allclose(demo.wrenches[:, 2], -1.0)
    assert demo.source == "fr3" and demo.task == "peg-in-hole"
    assert demo.meta["robot"] == "fr3:x" and demo.meta["stopped_by"] == "duration"
    assert demo.meta["filled_cycles"] == 1
    # the timing is that of the recorded cycles (50 logged, one robot cycle lost)
    assert rec.timing["cycles"] == 50 and rec.timing["lost_cycles"] == 1
    assert demo.meta["timing"] == rec.timing


def test_keys_start_and_stop_the_recording_and_the_waiting_cycles_are_not_kept():
    master, slave = os.openpty()
    try:
        start, stop = 3 * KEY_POLL_CYCLES + 5, 8 * KEY_POLL_CYCLES + 2
        arm = GuidedArm(keys={start: (master, b"\n"), stop: (master, b"s")})
        with Keyboard(slave) as keyboard:
            rec = record(arm, "adhesive-strip", keyboard=keyboard)
    finally:
        os.close(master)
        os.close(slave)
    demo = rec.demonstration
    # the start key is seen at the next poll, the stop key too (that cycle is not kept)
    first, last = 4 * KEY_POLL_CYCLES, 9 * KEY_POLL_CYCLES - 1
    assert rec.stopped_by == "key" and arm.stopped_at == last + 1
    assert len(demo) == last - first + 1
    np.testing.assert_allclose(demo.positions[[0, -1], 0], [1e-3 * first, 1e-3 * last])
    assert rec.timing["cycles"] == len(demo)


def test_s_before_the_start_ends_guiding_without_a_recording():
    master, slave = os.openpty()
    try:
        arm = GuidedArm(keys={15: (master, b"s")})
        with Keyboard(slave) as keyboard:
            rec = record(arm, "peg-in-hole", keyboard=keyboard)
    finally:
        os.close(master)
        os.close(slave)
    assert rec.demonstration is None and rec.stopped_by == "key" and arm.stopped_at == 20


def test_ctrl_c_brakes_the_arm_and_stores_nothing():
    before = signal.getsignal(signal.SIGINT)
    arm = GuidedArm(interrupt_at=25)
    rec = record(arm, "peg-in-hole", duration=1.0)
    assert rec.demonstration is None and rec.stopped_by == "interrupt"
    assert arm.stopped_at is not None and 25 <= arm.stopped_at <= 27  # asked to brake at once
    assert signal.getsignal(signal.SIGINT) is before  # Ctrl-C raises again afterwards


def test_a_guard_stop_stores_nothing_and_says_why():
    rec = record(GuidedArm(error_at=30), "peg-in-hole", duration=1.0)
    assert rec.demonstration is None and rec.stopped_by == "error"
    assert (rec.error, rec.error_message) == (WORKSPACE_VIOLATION, "TCP left the box")


@pytest.mark.parametrize("task, kw, problem", [
    ("peg", {"duration": 1.0}, "unknown task"),
    ("peg-in-hole", {"duration": 0.0}, "duration"),
    ("peg-in-hole", {"duration": -1.0}, "duration"),
    ("peg-in-hole", {"duration": MAX_RECORDING + 1}, "duration"),
    ("peg-in-hole", {}, "give a duration"),
])
def test_record_refuses_bad_input_before_the_arm_moves(task, kw, problem):
    arm = GuidedArm()
    with pytest.raises(ValueError, match=problem):
        record(arm, task, **kw)
    assert arm.resets == 0


def test_the_keyboard_needs_a_terminal(tmp_path):
    with open(tmp_path / "f", "w") as f, pytest.raises(ValueError, match="terminal"):
        Keyboard(f)


# ---------------------------------------------------------------- the Panda's torque loop
class GuidedPanda(FakeRobot):
    """The Panda stand-in with libfranka 0.9.2's torque loop: a hand's torque on joint 1, the
    commanded torques on unit joint inertias; from cycle ``pressed_at`` the tool is pressed with
    ``press`` (the robot's estimate of the wrench it exerts, as libfranka reports it)."""

    pressed_at, press = None, [0.0] * 6
    tau_d = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # the desired torque before guiding (Nm)

    def control(self, callback, limit_rate, cutoff_frequency):
        self.calls.append(("torque", (limit_rate, cutoff_frequency)))
        self.torques, self.dq = [], np.zeros(7)
        while True:
            fs = self.state()
            fs.dq, fs.tau_J_d = self.dq.tolist(), self.tau_d
            if self.pressed_at is not None and len(self.torques) >= self.pressed_at:
                fs.O_F_ext_hat_K = self.press
            cmd = callback(fs, 1e-3)
            self.torques.append((self.dq.copy(), np.array(cmd.values)))
            hand = np.array([1.0, 0, 0, 0, 0, 0, 0]) * (len(self.torques) < 300)
            self.dq = self.dq + DT * (np.array(cmd.values) + hand)
            self.q = self.q + DT * self.dq
            if cmd.motion_finished:
                return


def guided_panda(**config) -> PandaRobot:
    lib = SimpleNamespace(**{**vars(LIB), "Robot": GuidedPanda, "Torques": Command})
    return PandaRobot(FrankaConfig("172.16.0.2", tcp_pos=TCP, **config), binding=lib)


def test_the_panda_guides_in_libfrankas_torque_loop_and_brakes_to_rest():
    robot = guided_panda(limit_rate=True, cutoff_frequency=100.0)
    robot.reset(PANDA_Q_REST)
    steps = []
    robot.guide(lambda s: steps.append(s.joint_vel[0]) or len(steps) < 400)
    fake = robot._robot
    assert ("torque", (True, 100.0)) in fake.calls and robot.error is None
    dq, tau = zip(*fake.torques, strict=True)
    # the first torque continues the robot's desired one, and the law takes over smoothly
    np.testing.assert_allclose(tau[0], fake.tau_d, atol=1e-12)
    assert np.max(np.abs(np.diff(np.array(tau[:150]), axis=0))) < 0.05
    # while guided: the damping law on the measured joint speed (the stand-in is far from limits)
    np.testing.assert_allclose(tau[200], -np.asarray(GUIDING_DAMPING) * dq[200], atol=1e-12)
    assert steps[-1] > 0.05  # the hand moved joint 1
    # then braking until at rest (step is not called any more), and the motion ends there
    assert len(steps) == 400 and len(fake.torques) > 401
    assert abs(fake.torques[-1][0][0]) < 0.01
    assert robot.log.n == len(fake.torques)


# ---------------------------------------------------------------- the command's refusals
@pytest.mark.parametrize("args, problem", [
    (["peg", "--duration", "1"], "unknown task"),
    (["peg-in-hole", "--duration", "0"], "--duration"),
    (["peg-in-hole", "--duration", "-2"], "--duration"),
    (["peg-in-hole", "--duration", "nan"], "--duration"),
    (["peg-in-hole"], "no terminal"),
    (["peg-in-hole", "--duration", "1", "--robot", "ur5:1.2.3.4"], "fr3:IP or panda:IP"),
    (["peg-in-hole", "--duration", "1", "--ft", "netft"], "--ft takes"),
    (["peg-in-hole", "--duration", "1", "--tcp", "0,0"], "three"),
    (["peg-in-hole", "--duration", "1", "--workspace", "0,0,0,1,1"], "six numbers"),
])
def test_the_record_command_refuses_bad_input_before_connecting(tmp_path, args, problem):
    db = tmp_path / "store.db"
    argv = ["record", *args, "--db", str(db)]
    if "--robot" not in args:
        argv += ["--robot", "fr3:127.0.0.254"]  # nothing listens there: it must not be reached
    result = CliRunner().invoke(app, argv)
    assert result.exit_code != 0 and problem in result.output
    assert not db.exists()


def test_the_force_limit_brakes_a_guided_arm_and_names_the_stop():
    robot = guided_panda(guard=Guard(max_force=20.0))
    robot.reset(PANDA_Q_REST)
    fake = robot._robot
    fake.pressed_at, fake.press = 250, [0.0, 0.0, 30.0, 0.0, 0.0, 0.0]
    steps = []
    robot.guide(lambda s: steps.append(1) or True)  # would guide on and on
    assert robot.error == FORCE_LIMIT_VIOLATION and "force" in robot.error_message
    # the cycle that read 30 N was not handed on; braking then ended the motion at rest
    assert len(steps) == 250 and len(fake.torques) > 251
    assert abs(fake.torques[-1][0][0]) < 0.01
    loops = sum(c[0] == "torque" for c in fake.calls)
    robot.guide(lambda s: True)  # nothing more until recovered
    assert sum(c[0] == "torque" for c in fake.calls) == loops == 1


class _Connected:
    """``hardware.connect``'s stand-in: the arm as a context manager, with what it was given."""

    def __init__(self, arm: GuidedArm) -> None:
        self.arm, self.given = arm, {}

    def __call__(self, target, sensor, **config):
        self.given = {"target": target, "sensor": sensor, **config}
        return self

    def __enter__(self) -> GuidedArm:
        return self.arm

    def __exit__(self, *exc) -> None:
        pass


def test_the_record_command_stores_what_was_recorded(tmp_path, monkeypatch):
    connect = _Connected(GuidedArm())
    monkeypatch.setattr("contact_skills.hardware.connection.connect", connect)
    db = tmp_path / "store.db"
    result = CliRunner().invoke(app, [
        "record", "adhesive-strip", "--robot", "fr3:10.0.0.2", "--ft", "robot", "--tcp",
        "0,0,0.1", "--duration", "0.1", "--max-force", "40", "--db", str(db), "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert (out["task"], out["source"], out["n_samples"]) == ("adhesive-strip", "fr3", 101)
    assert out["meta"]["robot"] == "fr3:10.0.0.2" and out["meta"]["tcp"] == [0.0, 0.0, 0.1]
    assert connect.given["tcp"] == (0.0, 0.0, 0.1) and connect.given["guard"].max_force == 40
    listed = json.loads(CliRunner().invoke(app, ["list", "--db", str(db), "--json"]).stdout)
    assert [d["id"] for d in listed["demonstrations"]] == [out["id"]]


def test_the_record_command_stores_nothing_after_ctrl_c_or_a_guard_stop(tmp_path, monkeypatch):
    db = tmp_path / "store.db"
    argv = ["record", "peg-in-hole", "--robot", "fr3:10.0.0.2", "--duration", "1",
            "--db", str(db)]
    monkeypatch.setattr("contact_skills.hardware.connection.connect",
                        _Connected(GuidedArm(interrupt_at=20)))
    result = CliRunner().invoke(app, argv)
    assert result.exit_code == 130 and "nothing stored" in result.output
    monkeypatch.setattr("contact_skills.hardware.connection.connect",
                        _Connected(GuidedArm(error_at=20)))
    result = CliRunner().invoke(app, argv)
    assert result.exit_code == 1 and WORKSPACE_VIOLATION in result.output
    assert not db.exists()
