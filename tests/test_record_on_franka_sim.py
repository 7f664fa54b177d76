"""``contact-skills record`` against franka-sim: the FR3's protocol on loopback, a hand in the sim.

franka-sim runs from its own environment (built from the registry on first use) in its own
process, stopped by its PID, with a simulated hand
(:class:`~contact_skills.sim.franka_sim.HandPush`) that pushes the flange while the client runs
a torque motion, the guiding mode. A fake RDT sensor
feeds a known wrench over loopback from a process of its own, as a real sensor streams on its
own: in this process its thread would wait for the GIL that pylibfranka holds while it waits for
the robot, and the 10 ms staleness limit of ``--ft netft`` would stop the arm. This fails, not
skips, when the simulator or pylibfranka is missing: CI must show that recording talks the real
protocol.
"""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pylibfranka  # noqa: F401  (a missing binding fails here, as it must)
import pytest
from rdt_process import CPF, CPT, rdt_sensor
from test_franka_backend import JOINT_SPEED, running_sim
from typer.testing import CliRunner

from contact_skills.cli.app import app
from contact_skills.franka.base import FrankaConfig
from contact_skills.franka.fr3 import FR3Robot
from contact_skills.franka.guiding import GUIDING_DAMPING
from contact_skills.franka.wrench_source import shift_wrench
from contact_skills.hardware.recording import MAX_FILLED_GAP
from contact_skills.robot.interface import DT
from contact_skills.sim.franka_sim import HandPush
from contact_skills.sim.panda import PANDA_Q_REST, build_panda
from contact_skills.storage.store import Store

# ON_FRANKA_SIM's reruns, more of them and further apart: a recording also needs the fake RDT
# sensor's process to stream within the 10 ms staleness limit, and a clean-clone CI run on a
# loaded machine lost all four attempts to a stale record (11 ms) right after the Ray tests
pytestmark = pytest.mark.flaky(reruns=5, reruns_delay=10)

TCP = (0.0, 0.0, 0.1)
PUSH = HandPush(force=(0.0, 1.5, 0.0))  # a hand pushing the flange along the base's +y
DURATION = 1.5  # s: the push is over at 0.6 s; the damping brings the arm nearly to rest
WRENCH = np.array([1.5, -0.5, 4.0, 0.1, 0.0, -0.05])  # on the tool, sensor frame (N, Nm)


@pytest.fixture(scope="module")
def pushed_sim(tmp_path_factory):
    with running_sim(tmp_path_factory.mktemp("franka_sim_hand"), hand=PUSH) as sim:
        yield sim


def predicted_displacement(joints) -> np.ndarray:
    """The TCP's displacement once a damped, gravity-compensated arm at ``joints`` has come to
    rest after the push: ``D dq' + M dq'' = J_F^T F(t)`` integrates, from rest to rest, to
    ``D dq = J_F^T (impulse)``, so ``dx = J_TCP D^-1 J_F^T (impulse)`` for a small motion."""
    model = build_panda(robot="fr3", with_ft_sensor=False).compile()
    data = mujoco.MjData(model)
    data.qpos[:7] = joints
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    site = model.site("flange").id
    flange = data.site_xpos[site]
    tcp = flange + data.site_xmat[site].reshape(3, 3) @ np.array(TCP)
    J_F, J_TCP, _ = (np.zeros((3, model.nv)) for _ in range(3))
    mujoco.mj_jac(model, data, J_F, None, flange, model.site_bodyid[site])
    mujoco.mj_jac(model, data, J_TCP, None, tcp, model.site_bodyid[site])
    dq = (J_F[:, :7].T @ np.array(PUSH.impulse)) / np.asarray(GUIDING_DAMPING)
    return J_TCP[:, :7] @ dq


def test_a_hand_guided_motion_is_recorded_with_the_sensor_wrench_stored_and_fitted(
        pushed_sim, tmp_path):
    # Franka's ready posture first (franka-sim starts in a singular one)
    with FR3Robot(FrankaConfig("127.0.0.1", tcp_pos=TCP, realtime=False,
                               joint_speed=JOINT_SPEED)) as robot:
        joints = robot.reset(PANDA_Q_REST).joint_pos.copy()
    db = tmp_path / "store.db"
    with rdt_sensor(WRENCH) as port:
        result = CliRunner().invoke(app, [
            "record", "peg-in-hole", "--robot", "fr3:127.0.0.1", "--no-realtime",
            "--ft", f"netft:127.0.0.1:{port},cpf={CPF},cpt={CPT}",
            "--tcp", ",".join(map(str, TCP)), "--duration", str(DURATION),
            "--db", str(db), "--json"])
    assert result.exit_code == 0, result.output
    out = json.loads(result.stdout)
    with Store(db) as store:
        demo = store.get_demonstration(out["id"])  # the store round trip
    # 1 kHz from t = 0 for the duration, the robot's model as the source
    assert (demo.task, demo.source, demo.sample_rate) == ("peg-in-hole", "fr3", 1000.0)
    n = len(demo)  # the last sample may come a few lost cycles after the duration
    assert int(round(DURATION / DT)) + 1 <= n <= int(round(DURATION / DT)) + 1 + MAX_FILLED_GAP
    np.testing.assert_array_equal(demo.t, np.arange(n) * DT)
    timing = demo.meta["timing"]
    assert timing["cycles"] == n - demo.meta["filled_cycles"] and demo.meta["filled_cycles"] < 20
    # the robot's success rate as measured, not the zero it reports before its loop runs
    # (issue 28: a recording stored min_success_rate 0.0). A rate over the last 100 commands
    # can fall low on a loaded host, but not to 0 in a motion that went on: that takes 100
    # lost commands, and the robot stops at 20 in a row
    assert 0.0 < timing["min_success_rate"] <= timing["mean_success_rate"] <= 1.0
    np.testing.assert_allclose(np.linalg.norm(demo.quaternions, axis=1), 1.0, atol=1e-9)
    assert np.all(np.sum(demo.quaternions[1:] * demo.quaternions[:-1], axis=1) > 0)
    # the arm moved with the push: along +y, by what the damping law lets a hand's impulse do
    moved = demo.positions[-1] - demo.positions[0]
    expected = predicted_displacement(joints)
    assert moved[1] > 0.01, moved
    cosine = moved @ expected / (np.linalg.norm(moved) * np.linalg.norm(expected))
    assert cosine > 0.95, (moved, expected)
    # (measured 1.10: the linear model misses the Jacobian's change over 6 cm and Coriolis)
    assert 0.75 < np.linalg.norm(moved) / np.linalg.norm(expected) < 1.3, (moved, expected)
    # the sensor's wrench, in the TCP frame about the TCP (the sensor frame at the flange)
    in_tcp = shift_wrench(WRENCH, TCP, np.eye(3))
    np.testing.assert_allclose(demo.wrenches[-500:], np.tile(in_tcp, (500, 1)), atol=1e-6)
    # and fit takes it as it takes a simulated demonstration
    fitted = CliRunner().invoke(app, ["fit", "--demo", str(out["id"]), "--basis", "50",
                                      "--db", str(db), "--json"])
    assert fitted.exit_code == 0, fitted.output
    assert json.loads(fitted.stdout)["position_rmse"] < 1e-3
