"""A fake RDT sensor (ATI Net F/T, Axia80) in its own process, for the tests that run a robot
loop against franka-sim: a sensor thread in the test process is starved while pylibfranka holds
the GIL, then bursts its backlog past the socket's buffer, and the client rightly stops the arm
for a stale or gapped stream."""

from __future__ import annotations

import contextlib
import subprocess
import sys

CPF = CPT = 1_000_000
"""The fake sensor's counts per N and per Nm."""

_SENSOR = """
import sys
from contact_skills.franka.rdt import CMD_START
from contact_skills.franka.rdt_server import FakeRDTServer
load = tuple(int(c) for c in sys.argv[1].split(","))
sensor = []

def counts(_seq):  # nothing while the sensor is zeroed (its first stream), then the load
    return load if sensor[0].commands.count(CMD_START) >= 2 else (0,) * 6

with FakeRDTServer(counts, max_records=60_000, max_seconds=60.0) as fake:
    sensor.append(fake)
    print(fake.port, flush=True)
    sys.stdin.read()  # serve until the test closes stdin
"""


@contextlib.contextmanager
def rdt_sensor(wrench):
    """A fake RDT sensor in its own process streaming ``wrench`` (after its zeroing stream);
    yields its port; stopped by its PID."""
    load = ",".join(str(int(round(v * CPF))) for v in wrench)
    p = subprocess.Popen([sys.executable, "-c", _SENSOR, load], stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, text=True)
    try:
        yield int(p.stdout.readline())
    finally:
        p.stdin.close()
        try:
            p.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=10.0)
