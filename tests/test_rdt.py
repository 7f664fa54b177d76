"""The RDT client against a fake sensor speaking the protocol over real UDP sockets on loopback.

Every server thread is bounded (records and seconds) and every wait here is bounded in time, so
no test can hang on a lost datagram.
"""

from __future__ import annotations

import re
import socket
import struct
import time
from collections.abc import Callable

import numpy as np
import pytest

from contact_skills.franka.rdt import (
    CMD_BIAS,
    CMD_START,
    CMD_STOP,
    RDTClient,
    RDTError,
    RDTSample,
    request,
    status_errors,
    unpack_record,
)
from contact_skills.franka.rdt_server import FakeRDTServer

CPF = 1_000_000  # counts per N, the manual's example calibration (9610-05, Table 8.3)
CPT = 1_000_000  # counts per Nm
LOAD = (1_500_000, -2_000_000, 12_250_000, 100_000, -50_000, 25_000)  # 1.5, -2, 12.25 N, ...
LOAD_SI = np.array([1.5, -2.0, 12.25, 0.1, -0.05, 0.025])


def _client(server: FakeRDTServer, **kw) -> RDTClient:
    kw.setdefault("stale_after", 0.5)
    return RDTClient("127.0.0.1", server.port, counts_per_force=CPF, counts_per_torque=CPT, **kw)


def _poll_until(client: RDTClient, done: Callable[[RDTSample], bool], timeout: float = 2.0,
                ) -> RDTSample:
    """Poll as a 1 kHz loop would until a sample satisfies ``done``; fail after ``timeout`` s."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        s = client.poll()
        if s is not None and done(s):
            return s
        time.sleep(1e-3)
    pytest.fail(f"no matching sample within {timeout} s")


def _raises_within(client: RDTClient, match: str, timeout: float = 2.0) -> RDTError:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            client.poll()
        except RDTError as e:
            assert re.search(match, str(e)), str(e)
            return e
        time.sleep(1e-3)
    pytest.fail(f"no RDTError within {timeout} s")


def test_requests_and_records_have_the_manual_layout():
    # header 0x1234, command, sample count: 8 bytes, big-endian
    assert request(CMD_START) == bytes.fromhex("1234 0002 00000000")
    assert request(CMD_BIAS) == bytes.fromhex("1234 0042 00000000")
    assert request(CMD_STOP, 5) == bytes.fromhex("1234 0000 00000005")
    rec = struct.pack(">IIIiiiiii", 7, 70, 0x8, 1, -2, 3, -4, 5, -6)
    assert unpack_record(rec) == (7, 70, 8, (1, -2, 3, -4, 5, -6))
    assert status_errors(0x8) == []  # busy is not an error
    assert status_errors((1 << 31) | (1 << 30))[0].startswith("bit 30: F/T out of range")


def test_streams_the_load_in_newtons_and_newton_metres():
    with FakeRDTServer(LOAD) as server, _client(server) as client:
        client.start()
        s = _poll_until(client, lambda s: True)
        np.testing.assert_allclose(s.wrench, LOAD_SI, rtol=0, atol=1e-12)
        assert server.commands == [CMD_START] and s.status == 0
        assert client.latest is s and client.lost == 0


def test_poll_does_not_block_and_keeps_only_the_newest_record():
    with FakeRDTServer(lambda k: (k * 1000, 0, 0, 0, 0, 0), rate=5000, max_records=40) as server, \
            _client(server) as client:
        client.start()
        end = time.monotonic() + 2.0
        while server.sequence < 40 and time.monotonic() < end:  # let every record arrive unread
            time.sleep(0.005)
        time.sleep(0.02)
        s = client.poll()
        assert s is not None and s.rdt_sequence == 40 and s.wrench[0] == pytest.approx(0.04)
        t0 = time.perf_counter()
        assert client.poll() is None  # nothing new: returns at once instead of waiting
        assert time.perf_counter() - t0 < 0.005
        assert client.lost == 0


def test_bias_zeroes_the_following_records():
    with FakeRDTServer(LOAD) as server, _client(server) as client:
        client.start()
        _poll_until(client, lambda s: s.wrench[2] > 12.0)
        client.bias()
        s = _poll_until(client, lambda s: not np.any(s.wrench))
        assert server.commands == [CMD_START, CMD_BIAS] and s.rdt_sequence > 1


def test_a_lost_record_stops_the_stream_with_a_gap_error_and_latches():
    with FakeRDTServer(LOAD, drop={5, 6}) as server, _client(server) as client:
        client.start()
        e = _raises_within(client, r"2 record\(s\) lost between 4 and 7")
        assert client.lost == 2 and client.error == str(e)
        with pytest.raises(RDTError, match="lost between 4 and 7"):  # latched until start()
            client.poll()
        client.start()
        assert client.error is None and client.lost == 0
        _poll_until(client, lambda s: True)


def test_a_tolerated_gap_is_counted_not_raised():
    with FakeRDTServer(LOAD, drop={5}, max_records=20) as server, \
            _client(server, max_gap=1) as client:
        client.start()
        s = _poll_until(client, lambda s: s.rdt_sequence == 20)
        assert client.lost == 1 and client.error is None and s.rdt_sequence == server.sequence


def test_a_silent_sensor_is_detected_as_stale():
    with FakeRDTServer(LOAD, max_records=5) as server, _client(server, stale_after=0.05) as client:
        client.start()
        _poll_until(client, lambda s: s.rdt_sequence == 5)
        t0 = time.monotonic()
        _raises_within(client, r"F/T data stale: no RDT record .* \(stale_after=0.05 s\)")
        assert time.monotonic() - t0 >= 0.05


def test_a_sensor_that_never_answers_is_stale_from_start():
    with FakeRDTServer(LOAD, max_records=0) as server, _client(server, stale_after=0.05) as client:
        client.start()
        _raises_within(client, "F/T data stale")
        assert server.commands == [CMD_START]


def test_a_malformed_datagram_is_rejected():
    with FakeRDTServer(LOAD, max_records=3) as server, _client(server) as client:
        client.start()
        _poll_until(client, lambda s: s.rdt_sequence == 3)
        server.send_raw(request(CMD_START))  # 8 bytes where a 36-byte record belongs
        _raises_within(client, "malformed RDT datagram of 8 bytes")


def test_error_status_bits_stop_with_their_meaning_busy_does_not():
    with FakeRDTServer(LOAD, status=1 << 3) as server, _client(server) as client:
        client.start()
        assert _poll_until(client, lambda s: True).status == 1 << 3
    with FakeRDTServer(LOAD, status=(1 << 31) | (1 << 30)) as server, _client(server) as client:
        client.start()
        _raises_within(client, r"status 0xc0000000: bit 30: F/T out of range.*bit 31")


def test_stop_ends_the_stream():
    with FakeRDTServer(LOAD) as server, _client(server) as client:
        client.start()
        _poll_until(client, lambda s: True)
        client.stop()
        end = time.monotonic() + 2.0
        while server.streaming and time.monotonic() < end:
            time.sleep(0.002)
        assert not server.streaming and server.commands == [CMD_START, CMD_STOP]
        sent = server.sequence
        time.sleep(0.05)
        assert server.sequence == sent
        with pytest.raises(RDTError, match="not streaming: call start"):
            client.poll()


def test_an_unreachable_sensor_is_reported():
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()  # nothing listens there now: loopback answers with "port unreachable"
    with RDTClient("127.0.0.1", port, counts_per_force=CPF, counts_per_torque=CPT,
                   stale_after=1.0) as client:
        client.start()
        _raises_within(client, "refused the RDT datagrams")


def test_invalid_settings_are_refused():
    with pytest.raises(ValueError, match="counts_per_force"):
        RDTClient("127.0.0.1", counts_per_force=0, counts_per_torque=CPT)
    with pytest.raises(ValueError, match="stale_after"):
        RDTClient("127.0.0.1", counts_per_force=CPF, counts_per_torque=CPT, stale_after=0)
