"""SAC training on the FR3 backend and Ctrl-C on the robot, against franka-sim on loopback.

Like tests/test_franka_backend.py (whose simulator fixture and helpers these tests share), they
fail rather than skip when the simulator cannot start. The skills are tiny DMPs made here: a
slow 2 cm move in free space from Franka's ready posture (franka-sim has no contact).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from test_franka_backend import (  # noqa: F401  (franka_sim: the fixture)
    JOINT_SPEED,
    ON_FRANKA_SIM,
    _store_dmp,
    connect,
    franka_sim,
)

from contact_skills.franka.base import INTERRUPTED, FrankaConfig
from contact_skills.franka.fr3 import FR3Robot
from contact_skills.hardware.training import TRAINING_CONDITION, train_on_robot
from contact_skills.robot.limits import CARTESIAN_VELOCITY_DISCONTINUITY, ERROR_NAMES
from contact_skills.runtime import get_task
from contact_skills.sim.panda import PANDA_Q_REST
from contact_skills.storage.store import Store

pytestmark = ON_FRANKA_SIM  # test_franka_backend.ON_FRANKA_SIM: why

TCP = (0.0, 0.0, 0.1)
SRC = str(Path(__file__).resolve().parents[1] / "src")


class JoltedFR3(FR3Robot):
    """An FR3 whose command jumps by 5 mm at the 300th cycle after its ``jolt_at``-th reset and
    stays there (with the command path off the jump reaches the robot as a velocity
    discontinuity)."""

    def __init__(self, config: FrankaConfig, jolt_at: int) -> None:
        super().__init__(config)
        self.jolt_at, self.resets, self.cycle = jolt_at, 0, 0

    def reset(self, joint_pos=None):
        self.resets += 1
        self.cycle = 0
        return super().reset(joint_pos)

    def command(self, p, q) -> None:
        self.cycle += 1
        jolt = self.resets == self.jolt_at and self.cycle >= 300
        super().command(np.asarray(p) + (0.005 if jolt else 0.0) * np.array([1.0, 0, 0]), q)


def _skill_at_ready(tmp_path, duration: float) -> tuple[str, str]:
    """A 2 cm move (``duration`` s) from the ready posture, in a fresh store: (dmp id, db)."""
    with connect() as robot:
        s = robot.reset(PANDA_Q_REST)
        p0, q0 = s.p.copy(), s.q.copy()
    return _store_dmp(tmp_path, p0, q0, [0.02, 0.0, 0.0], duration=duration)


def test_sac_trains_on_the_robot_through_a_reflex(franka_sim, tmp_path):
    """80 steps at 100 Hz of 0.4 s episodes: the first stops with the FCI's discontinuity
    error (an error episode), the robot is recovered at the next reset and the run goes on,
    with SAC's updates between episodes; every episode is stored at full rate with the run's
    id, and checkpoints are written at the ends of episodes."""
    dmp_id, db = _skill_at_ready(tmp_path, 0.4)
    config = FrankaConfig("127.0.0.1", tcp_pos=TCP, realtime=False, joint_speed=JOINT_SPEED,
                          limit_rate=False, cutoff_frequency=1000.0)
    with Store(db) as store, JoltedFR3(config, jolt_at=2) as arm:  # the 1st: to the start
        arm.reset(PANDA_Q_REST)
        task = get_task(store.dmp_info(int(dmp_id))["task"])
        info, episodes = train_on_robot(
            arm, task, store, int(dmp_id), "fr3", {"robot": "fr3:127.0.0.1"}, steps=80,
            seed=3, run_dir=tmp_path / "run", checkpoint_every=40,
            env_kwargs={"policy_period": 10}, sac_kwargs={"learning_starts": 40})
        stored = [store.get_episode(i) for i in episodes]
        run = store.get_training_run(info.run_id)
        checkpoints = store.list_checkpoints(info.run_id)
        episode_ends = set(store.learning_curve(info.run_id)["step"].tolist())
    assert info.steps >= 80 and info.episodes == len(stored) >= 3
    assert (stored[0].outcome, stored[0].reason) == ("error", CARTESIAN_VELOCITY_DISCONTINUITY)
    assert 290 < stored[0].n_cycles < 320  # it stopped at the jump
    why = [(e.outcome, e.reason, e.n_cycles) for e in stored]
    assert stored[1].outcome == "finished", why  # recovered, moved back, and on
    # later ones too, but for franka-sim's occasional refusal of a motion's first command
    # after the learner's updates (see the report of issue 13): the robot's own error names
    assert all(e.outcome == "finished" or e.reason in ERROR_NAMES for e in stored[2:])
    assert sum(e.outcome == "finished" for e in stored) >= 2, why
    for e in stored:
        assert e.full_rate and e.metadata["source"] == "fr3"
        assert e.metadata["condition"] == TRAINING_CONDITION
        assert e.metadata["info"]["training_run"] == info.run_id
        assert len(e.arrays["t"]) == e.n_cycles and e.arrays["K"].shape == (e.n_cycles, 6)
    # the stiffness followed the policy's actions, not one fixed value
    assert np.ptp(stored[1].arrays["K"][:, 0]) > 100.0
    assert run["status"] == "finished" and run["config"]["robot"] == {"robot": "fr3:127.0.0.1"}
    assert len(checkpoints) >= 2 and checkpoints[-1]["step"] == info.steps
    assert {c["step"] for c in checkpoints} <= episode_ends  # each at the end of an episode
    assert Path(info.checkpoint).exists()


_SIGINT_AT = """
import os, signal, sys
from contact_skills.franka.backend import FrankaRobot
begin, command, write_read = FrankaRobot._begin_motion, FrankaRobot.command, FrankaRobot._write_read
seen = {"motions": 0, "cycles": 0, "after": None}
def counted_begin(self):
    seen["motions"], seen["cycles"] = seen["motions"] + 1, 0
    begin(self)
def counted_command(self, p, q):
    seen["cycles"] += 1
    if (seen["motions"], seen["cycles"]) == (MOTION, CYCLE):
        os.kill(os.getpid(), signal.SIGINT)
        seen["after"] = 0
    command(self, p, q)
def counted_write_read(self, *args, **kwargs):
    if seen["after"] is not None:
        seen["after"] += 1
        if seen["after"] == AGAIN:
            print("second Ctrl-C while moving:", self._moving, file=sys.stderr)
            os.kill(os.getpid(), signal.SIGINT)
    return write_read(self, *args, **kwargs)
FrankaRobot._begin_motion, FrankaRobot.command = counted_begin, counted_command
FrankaRobot._write_read = counted_write_read
from contact_skills.cli.app import app
app()
"""


def _sigint_mid_motion(args: list[str], motion: int = 3, cycle: int = 300,
                       again: int = 0, timeout: float = 180.0) -> subprocess.CompletedProcess:
    """Run the CLI with ``args`` in a subprocess that receives SIGINT, as from Ctrl-C, at the
    ``cycle``-th command of its ``motion``-th Cartesian motion (an episode's skill), and with
    ``again`` > 0 once more at the ``again``-th cycle after it (while the arm brakes).

    The process signals itself from a wrapper of the backend's command (:data:`_SIGINT_AT`), so
    the signal lands in that motion whatever the machine's speed: timed from outside by the
    episodes' rows, it missed the motion now and then (franka-sim ran 1,000 cycles in 2.8 to
    9 s here, and the arm settles at rest in 0.5 to 1.2 s)."""
    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}
    code = (_SIGINT_AT.replace("MOTION", str(motion)).replace("CYCLE", str(cycle))
            .replace("AGAIN", str(again)))
    proc = subprocess.Popen([sys.executable, "-c", code, *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def _one_error_line(result: subprocess.CompletedProcess) -> str:
    """The command's one line about the interruption (exit 130, no traceback)."""
    assert result.returncode == 130, result.stderr
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "Traceback" not in result.stderr, result.stderr
    assert errors[0].startswith("error: interrupted (Ctrl-C): the arm"), errors
    return errors[0]


def _assert_stopped_smoothly(db: str, condition: str) -> list:
    """The store's episodes of ``condition``: complete rows, the last one interrupted."""
    with Store(db) as store:
        episodes = [e for e in (store.get_episode(r["id"]) for r in store.list_episodes())
                    if e.metadata["condition"] == condition]
    assert [e.outcome for e in episodes[:-1]] == ["finished"] * (len(episodes) - 1)
    last = episodes[-1]
    assert (last.outcome, last.reason) == ("error", INTERRUPTED)
    assert last.metadata["info"]["interrupted"] is True
    for e in episodes:
        assert e.full_rate and len(e.arrays["t"]) == e.n_cycles > 0
        assert e.metadata["info"]["host"]["collector"] == "frozen and off"  # what it ran with
        assert all(len(a) == e.n_cycles for a in e.arrays.values())
    return episodes


def _assert_no_fci_error() -> None:
    """The simulator saw no FCI error: a new client finds the arm out of reflex, with no
    error of the last motion."""
    from contact_skills.franka.base import flags_set

    with connect() as robot:
        fs = robot._robot.read_once()
        assert not robot._in_reflex(fs) and flags_set(fs.last_motion_errors) == []
        assert robot.read_state().error is None


def test_ctrl_c_during_execute_on_the_robot_brakes_to_rest_and_keeps_the_episodes(
        franka_sim, tmp_path):
    dmp_id, db = _skill_at_ready(tmp_path, 1.0)
    args = ["execute", "--dmp", dmp_id, "--stiffness", "600,13", "--trials", "5",
            "--robot", "fr3:127.0.0.1", "--ft", "robot", "--no-realtime", "--tcp", "0,0,0.1",
            "--db", db, "--condition", "ctrl-c"]
    result = _sigint_mid_motion(args)
    assert "3 episode(s) stored" in _one_error_line(result)
    episodes = _assert_stopped_smoothly(db, "ctrl-c")
    assert len(episodes) == 3 and 300 <= episodes[2].n_cycles < 1001  # stopped mid-motion
    _assert_no_fci_error()


def test_a_second_ctrl_c_while_the_arm_brakes_ends_at_rest_without_a_reflex(franka_sim,
                                                                            tmp_path):
    """Ctrl-C twice, the second 100 cycles into the brake the first started (a skill at
    20 mm/s brakes for about 300): the brake runs to rest, nothing more is stored, one line
    says so, and the simulator saw no FCI error (issue 28: a second Ctrl-C used to cut the
    brake short and restart it from the commands before it, a step back into a reflex)."""
    dmp_id, db = _skill_at_ready(tmp_path, 1.0)
    args = ["execute", "--dmp", dmp_id, "--stiffness", "600,13", "--trials", "5",
            "--robot", "fr3:127.0.0.1", "--ft", "robot", "--no-realtime", "--tcp", "0,0,0.1",
            "--db", db, "--condition", "twice"]
    result = _sigint_mid_motion(args, again=100)
    assert result.returncode == 130, result.stderr
    assert "second Ctrl-C while moving: True" in result.stderr  # in the brake, as meant
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "Traceback" not in result.stderr, result.stderr
    assert errors[0].startswith("error: interrupted twice (Ctrl-C): the arm is at rest; "
                                "2 episode(s) stored"), errors
    with Store(db) as store:
        kept = [store.get_episode(r["id"]) for r in store.list_episodes()]
    assert [(e.outcome, e.metadata["condition"]) for e in kept] == [("finished", "twice")] * 2
    _assert_no_fci_error()


def test_ctrl_c_during_train_on_the_robot_writes_a_checkpoint_and_it_resumes(franka_sim,
                                                                             tmp_path):
    from typer.testing import CliRunner

    from contact_skills.cli.app import app

    dmp_id, db = _skill_at_ready(tmp_path, 1.0)
    run_dir = tmp_path / "run"
    robot = ["--robot", "fr3:127.0.0.1", "--ft", "robot", "--no-realtime", "--tcp", "0,0,0.1"]
    args = ["train", "--dmp", dmp_id, "--steps", "30", "--checkpoint-every", "50", *robot,
            "--run-dir", str(run_dir), "--db", db, "--json"]  # --json: only Ctrl-C's line
    result = _sigint_mid_motion(args)
    assert "--resume 1" in _one_error_line(result) and result.stdout == ""
    episodes = _assert_stopped_smoothly(db, TRAINING_CONDITION)
    assert len(episodes) == 3 and 300 <= episodes[2].n_cycles < 1001
    with Store(db) as store:
        run = store.get_training_run(1)
        checkpoint = store.latest_checkpoint(1)
    # the first episodes' steps (10 Hz) and the interrupted one's but its last, whose error
    # reward was the operator's
    steps = [math.ceil(e.n_cycles / 100) for e in episodes]
    assert run["status"] == "interrupted" and checkpoint["step"] == sum(steps) - 1
    assert Path(checkpoint["path"]).exists()
    manifest = json.loads(Path(checkpoint["path"]).with_suffix(".json").read_text())
    assert manifest["step"] == checkpoint["step"] and len(manifest["curve"]) == 2
    _assert_no_fci_error()
    assert run["config"]["robot"] == {"robot": "fr3:127.0.0.1", "ft": "robot",
                                      "tcp": [0.0, 0.0, 0.1], "workspace": None,
                                      "max_force": None, "realtime": False}
    # --resume continues the run from that checkpoint with the run's own settings (robot,
    # sensor, TCP, box, force limit, real-time, checkpoint interval); an option given again
    # must agree, and one that contradicts them is named
    other = CliRunner().invoke(app, ["train", "--resume", "1", *robot, "--max-force", "50",
                                     "--db", db])
    assert other.exit_code == 1
    assert ("training run 1 was trained with no --max-force; --max-force 50 contradicts it"
            in " ".join(other.output.split())), other.output
    result = CliRunner().invoke(app, ["train", "--resume", "1", "--db", db, "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    assert out["robot"] == "fr3:127.0.0.1" and out["ft"] == "robot"
    assert out["resumed_from"] == checkpoint["step"] and out["steps"] >= 30
    assert out["episodes"] == 2 + len(out["episode_ids"]) >= 3  # learnt from: not Ctrl-C's
    assert out["stored_episodes"] == 3 + len(out["episode_ids"])  # in the store: all
    with Store(db) as store:
        assert store.get_training_run(1)["status"] == "finished"
        resumed = [store.get_episode(i) for i in out["episode_ids"]]
    assert all(e.metadata["info"]["training_run"] == 1 for e in resumed)
    assert [e.trial for e in resumed] == list(range(3, 3 + len(resumed)))  # after the three
    # the trained policy on the robot: its episode is stored as SAC's, as in simulation
    result = CliRunner().invoke(app, ["execute", "--dmp", dmp_id, "--policy",
                                      str(out["checkpoint_id"]), "--trials", "1", *robot,
                                      "--db", db, "--json"])
    assert result.exit_code == 0, result.output
    (episode,) = json.loads(result.stdout)["episode_ids"]
    with Store(db) as store:
        stored = store.get_episode(episode)
    assert stored.metadata["condition"] == "SAC"
    assert stored.policy_id == out["checkpoint_id"]


def test_train_on_the_robot_refuses_a_dmp_the_check_fails_before_connecting(tmp_path):
    """1 cm in 20 ms: the FR3's pre-flight check fails, and nothing connects (nothing listens
    at this address) and no run is made."""
    from typer.testing import CliRunner

    from contact_skills.cli.app import app

    p0, q0 = np.array([0.3, 0.0, 0.4]), np.array([0.0, 1.0, 0.0, 0.0])
    dmp, db = _store_dmp(tmp_path, p0, q0, [0.0, 0.0, -0.01], duration=0.02, basis=10)
    result = CliRunner().invoke(app, ["train", "--dmp", dmp, "--robot", "fr3:127.0.0.254",
                                      "--db", db, "--run-dir", str(tmp_path / "run")])
    assert result.exit_code == 1
    assert "pre-flight check: FAIL" in result.output and "Franka Research 3" in result.output
    with Store(db) as store:
        assert store.list_training_runs() == []
    assert not (tmp_path / "run").exists()
    result = CliRunner().invoke(app, ["train", "--robot", "fr3:127.0.0.254", "--db", db])
    assert result.exit_code == 2 and "--dmp" in result.output


def test_a_policys_pre_flight_check_covers_every_stiffness_it_could_reach(tmp_path):
    """A 2 Nm moment ramp about the tool axis: at the task's 13 Nm/rad the admittance turns the
    tool 9 deg, but a policy may lower K^o to 1 Nm/rad within the episode and turn it 2 rad,
    beyond the FR3's Cartesian velocity limit. The check at the start stiffness passes; the
    check over the policy's range finds the corner, and train --robot refuses before it
    connects (issue 28: only the initial stiffness was checked)."""
    from typer.testing import CliRunner

    from contact_skills.cli.app import app
    from contact_skills.hardware import connection as hw
    from contact_skills.runtime.check import check_dmp, check_stiffness_range

    p0, q0 = np.array([0.307, 0.0, 0.49]), np.array([0.0, 1.0, 0.0, 0.0])
    dmp_id, db = _store_dmp(tmp_path, p0, q0, [0.02, 0.0, 0.0], duration=1.0,
                            wrench=(0.0, 0.0, 0.0, 0.0, 0.0, 2.0))  # m_z
    task = get_task("peg-in-hole")
    with Store(db) as store:
        dmp = store.get_dmp(int(dmp_id))
    assert check_dmp(dmp, task, task.stiffness, robot="fr3").ok
    results = check_stiffness_range(dmp, task, task.stiffness, robot="fr3")
    assert len(results) == 5 and results[0].ok
    failed = [r for r in results if not r.ok]
    assert failed and all("toward (20 N/m, 1 Nm/rad)" in r.verdict
                          or "toward (2000 N/m, 1 Nm/rad)" in r.verdict for r in failed)
    assert not hw.preflight(dmp, task, task.stiffness, "fr3", force=True, policy=True).ok
    result = CliRunner().invoke(app, ["train", "--dmp", dmp_id, "--robot", "fr3:127.0.0.254",
                                      "--db", db, "--run-dir", str(tmp_path / "run")])
    assert result.exit_code == 1, result.output
    assert "pre-flight check: FAIL" in result.output and "moving toward" in result.output
    assert not (tmp_path / "run").exists()
