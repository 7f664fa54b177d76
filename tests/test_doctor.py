"""What the doctor reads from the operating system and the F/T stream, and the robot commands'
input checks (no robot: tests/test_robot_doctor.py runs the commands against franka-sim)."""

from __future__ import annotations

import time

import pytest
from typer.testing import CliRunner

from contact_skills.cli.app import app
from contact_skills.franka.rdt import RDTClient
from contact_skills.franka.rdt_server import FakeRDTServer
from contact_skills.hardware import doctor


def test_the_kernel_is_real_time_when_sys_kernel_realtime_reads_1(tmp_path, monkeypatch):
    flag = tmp_path / "realtime"
    monkeypatch.setattr(doctor, "REALTIME_FILE", flag)
    assert not doctor.realtime_support().realtime_kernel  # absent, as on a stock kernel
    flag.write_text("1\n")
    assert doctor.realtime_support().realtime_kernel
    flag.write_text("0\n")
    rt = doctor.realtime_support()
    assert not rt.realtime_kernel and rt.kernel and "SCHED_FIFO" in rt.priority_message


def test_the_robot_commands_refuse_bad_targets_before_connecting():
    runner = CliRunner()
    result = runner.invoke(app, ["robot", "doctor", "--robot", "ur5:10.0.0.1"])
    assert result.exit_code == 1 and "fr3:IP or panda:IP" in result.output
    result = runner.invoke(app, ["robot", "doctor", "--robot", "fr3:10.0.0.1", "--ft", "ati"])
    assert result.exit_code == 1 and "calibration=FILE" in result.output
    result = runner.invoke(app, ["robot", "calibrate", "--robot", "fr3:10.0.0.1", "--tcp", "0,0"])
    assert result.exit_code == 2 and "--tcp" in result.output  # a usage error


def test_the_rdt_client_counts_records_and_its_longest_wait_for_the_doctor():
    clock = [0.0]
    with FakeRDTServer((0, 0, 1000, 0, 0, 0), rate=1000.0) as server:
        with RDTClient("127.0.0.1", server.port, counts_per_force=1e6, counts_per_torque=1e6,
                       stale_after=10.0, clock=lambda: clock[0]) as client:
            client.start()
            for step in (0.001, 0.001, 0.007, 0.001):  # the client's clock between polls
                deadline = time.monotonic() + 2.0
                while client.poll() is None:  # wait for a record that has arrived since
                    assert time.monotonic() < deadline, "the fake sensor sent nothing"
                    time.sleep(0.002)
                clock[0] += step
            assert client.received >= 4 and client.longest_wait == pytest.approx(0.007)
            client.start()  # a new stream counts afresh
            assert client.received == 0 and client.longest_wait == 0.0
