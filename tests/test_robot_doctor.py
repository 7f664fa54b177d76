"""``robot doctor`` and the wrench calibration against franka-sim (the FR3's libfranka protocol
on loopback), sharing tests/test_franka_backend.py's simulator fixture: they fail, not skip, when
the simulator cannot start.

franka-sim reports no external wrench (``O_F_ext_hat_K`` is zero), so the calibration's test
robot adds to the states it reads at rest the estimate an unmodelled mass would cause at the
simulated arm's actual pose: the routine's moves, its waiting at rest and its reading of the TCP
orientation are the real protocol's; only the wrench is synthetic.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from rdt_process import CPF, rdt_sensor
from test_franka_backend import (  # noqa: F401  (franka_sim: the fixture)
    JOINT_SPEED,
    ON_FRANKA_SIM,
    TCP,
    connect,
    franka_sim,
)
from typer.testing import CliRunner

from contact_skills.cli.app import app
from contact_skills.core.spatial import quat_rotate
from contact_skills.franka.fr3 import FR3Robot
from contact_skills.franka.wrench_calibration import load_wrench_bias
from contact_skills.hardware import connection as hw
from contact_skills.sim.panda import PANDA_Q_REST

pytestmark = ON_FRANKA_SIM  # test_franka_backend.ON_FRANKA_SIM: why

DM, COM = 0.2, np.array([0.01, -0.015, 0.04])  # the unmodelled mass, TCP frame


@pytest.fixture(scope="module")
def ready(franka_sim):  # noqa: F811
    """The simulated arm in Franka's ready posture (franka-sim starts it at a singular one)."""
    with connect() as robot:
        robot.reset(PANDA_Q_REST)
    return franka_sim


def test_doctor_holds_the_arm_in_the_loop_and_judges_its_timing_with_the_sensor_streaming(ready):
    # the fake sensor in its own process: a thread of this one is starved while pylibfranka
    # holds the GIL, then bursts its backlog past the socket's buffer
    with rdt_sensor((0, 0, 2, 0, 0, 0)) as port:
        result = CliRunner().invoke(app, [
            "robot", "doctor", "--robot", "fr3:127.0.0.1", "--seconds", "1.5", "--no-realtime",
            "--ft", f"netft:127.0.0.1:{port},cpf={CPF},cpt={CPF}", "--tcp", "0,0,0.1",
            "--json"])
    out = json.loads(result.stdout)
    assert result.exit_code == (0 if out["fit"] else 1), result.output
    assert out["verdict"].startswith("fit" if out["fit"] else "not fit")
    checks = {c["name"]: c for c in out["checks"]}
    t = out["timing"]
    # the robot's cycles over the hold, every statistic present; their values are the test
    # machine's (franka-sim runs slower than real time there), not asserted. On a loaded machine
    # the stream may still fail the loop's checks: the motion then stops as in execution, and
    # the verdict says so
    stream = out["ft_stream"]
    assert "s held (" in result.stderr  # its progress
    if out["error"] is None and checks["motion_completed"]["ok"]:
        assert 1400 <= t["cycles"] + t["lost_cycles"] <= 1600
        assert out["seconds"] == pytest.approx(1.5, abs=0.05) and out["host_seconds"] >= 1.4
        assert stream["lost"] == 0 and checks["ft_lost_records"]["ok"]
    elif out["error"] is None:  # franka-sim fell below a third of real time: cut short
        assert "host-time limit" in out["verdict"] and not checks["real_time_ratio"]["ok"]
    else:  # the sensor's stream stalled, or the loop (the robot stops at 20 lost in a row)
        assert out["error"] in ("wrench_source_error", "communication_constraints_violation"), \
            out["error_message"]
        assert not checks["motion_completed"]["ok"] and not out["fit"]
    assert 0 < t["host_period_p50_ms"] <= t["host_period_p99_ms"] <= t["host_period_max_ms"]
    assert 0 < t["response_p50_us"] <= t["response_max_us"]
    assert sum(t["histogram"]) == t["cycles"] - 1
    assert 0.0 <= t["min_success_rate"] <= t["mean_success_rate"] <= 1.0
    # the sensor was polled in the loop
    assert stream["received"] > 100
    assert stream["rate_hz"] == pytest.approx(stream["received"] / out["host_seconds"], rel=0.05)
    assert checks["ft_longest_wait_ms"]["limit"] == 10.0  # the client's stale_after
    assert {"motion_completed", "longest_lost_run", "min_success_rate",
            "response_over_budget_fraction", "ft_lost_records", "realtime_kernel"} <= set(checks)
    assert not checks["realtime_kernel"]["required"]  # --no-realtime
    failed = {n for n, c in checks.items() if c["required"] and not c["ok"]}
    assert out["fit"] == (not failed)


def test_doctor_stops_at_its_host_time_limit_and_says_the_host_could_not_keep_up(
        ready, monkeypatch):
    """A 30 s hold given 2.5 s of host time (issue 28: a slow host ran the doctor past 120 s,
    silent): it reports progress, stops at the limit, and the verdict says the hold was cut
    short and, by the robot's time per host second, whether the host kept up."""
    from contact_skills.hardware import doctor
    monkeypatch.setattr(doctor, "HOST_TIME_FACTOR", 0.0)
    monkeypatch.setattr(doctor, "HOST_TIME_GRACE", 2.5)
    result = CliRunner().invoke(app, ["robot", "doctor", "--robot", "fr3:127.0.0.1",
                                      "--seconds", "30", "--no-realtime", "--tcp", "0,0,0.1",
                                      "--json"])
    assert result.exit_code == 1, result.output
    out = json.loads(result.stdout)
    checks = {c["name"]: c for c in out["checks"]}
    assert 2.0 <= out["host_seconds"] < 4.5 and out["seconds"] < 4.5  # the log: after reset
    assert not checks["motion_completed"]["ok"] and out["error"] is None
    assert "the hold stopped at its host-time limit" in out["verdict"]
    ratio = out["seconds"] / out["host_seconds"]
    assert checks["real_time_ratio"]["value"] == pytest.approx(ratio)
    assert checks["real_time_ratio"]["ok"] == (ratio >= doctor.MIN_REAL_TIME_RATIO)
    assert ("the host could not keep up" in out["verdict"]) == (ratio < 0.95)
    assert "doctor: " in result.stderr and "s of host time" in result.stderr


def test_libfranka_refusing_a_kernel_without_real_time_is_said_with_its_remedy(ready):
    """Without --no-realtime on this (stock) kernel libfranka raises its RealtimeException at
    connect; the line says what it means and names --no-realtime (issue 28: 'internal
    error')."""
    from contact_skills.hardware import doctor
    if doctor.realtime_support().realtime_kernel:
        pytest.skip("this kernel is real-time: libfranka does not refuse it")
    result = CliRunner().invoke(app, ["robot", "doctor", "--robot", "fr3:127.0.0.1",
                                      "--seconds", "0.5", "--tcp", "0,0,0.1"])
    assert result.exit_code == 1 and "internal error" not in result.output
    assert "real-time kernel" in result.output and "--no-realtime" in result.output


class MissingMassFR3(FR3Robot):
    """The FR3 backend whose at-rest states carry the estimate of an unmodelled mass."""

    def idle_states(self):
        for fs in super().idle_states():
            q = self.read_state().q
            weight = np.array([0.0, 0.0, -9.81 * DM])
            moment = np.cross(quat_rotate(q, COM), weight)
            yield _With(fs, O_F_ext_hat_K=(-np.concatenate([weight, moment])).tolist())


class _With:
    """A robot state with one field replaced."""

    def __init__(self, fs, **fields):
        self._fs, self._fields = fs, fields

    def __getattr__(self, name):
        return self._fields[name] if name in self._fields else getattr(self._fs, name)


def test_calibrate_on_the_simulated_arm_recovers_the_unmodelled_mass_and_writes_its_file(
        ready, tmp_path, monkeypatch):
    # the command line's robot, by its registry, is the FR3 backend whose estimate misses a mass
    monkeypatch.setitem(hw.ROBOTS, "fr3", f"{__name__}:MissingMassFR3")
    with connect() as robot:
        start = robot.read_state().joint_pos.copy()
    out = tmp_path / "cal.json"
    result = CliRunner().invoke(app, [
        "robot", "calibrate", "--robot", "fr3:127.0.0.1", "--no-realtime", "--tcp", "0,0,0.1",
        "--settle", "0", "--average", "0.05", "--joint-speed", str(JOINT_SPEED), "--out", str(out),
        "--json"])
    assert result.exit_code == 0, result.output
    reported = json.loads(result.stdout)
    bias = load_wrench_bias(out.read_text())
    assert reported["poses"] == bias.poses == 7 and bias.tcp == TCP and bias.robot == "fr3"
    assert bias.mass == pytest.approx(DM, abs=2e-3)
    np.testing.assert_allclose(bias.com, COM, atol=2e-3)
    assert bias.residual_rms[0] < 0.01 and reported["max_residual_force"] < 0.02
    # the poses were the wrist's tilts, and the arm is back at its start
    joints = np.array([s["joints"] for s in json.loads(out.read_text())["samples"]])
    np.testing.assert_allclose(np.degrees(joints[3, 4] - joints[0, 4]), 20.0, atol=1.0)
    with connect() as robot:
        np.testing.assert_allclose(robot.read_state().joint_pos, start, atol=0.01)
    # and execute's --ft takes the file for this robot and TCP
    assert hw.load_bias(hw.parse_ft(f"robot,calibration={out}").calibration, "fr3", TCP) == bias
