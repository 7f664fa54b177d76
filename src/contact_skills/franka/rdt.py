"""ATI Raw Data Transfer (RDT) client for an Ethernet Axia80 or Net F/T, polled by the 1 kHz loop.

The protocol
------------
Sources: ATI "Manual, F/T Sensor, Ethernet Axia" (documents 9620-05-C-Ethernet Axia-02 and
9610-05-Ethernet Axia-09), section 12 "UDP Interface Using RDT" and Table 5.7 (status code);
SCHUNK "FTN-AXIA Commissioning instructions" 1366833, p. 65. UDP to port 49152; the sensor
answers the address and port that sent the request. Every field is big-endian.

- Request, 8 bytes ``>HHI``: header ``0x1234``, command, sample count (0 = until stopped).
  Commands used here: ``0x0002`` start real-time streaming (one record per datagram),
  ``0x0000`` stop, ``0x0042`` set the software bias (the sensor zeroes itself on its current
  reading).
- Record, 36 bytes ``>IIIiiiiii``: ``rdt_sequence`` (one per datagram sent, so a jump means lost
  datagrams), ``ft_sequence`` (one per internal sample), ``status``, then Fx, Fy, Fz, Tx, Ty, Tz
  in counts. Force = counts / counts-per-force, torque = counts / counts-per-torque, in the units
  the sensor is configured for. Both factors belong to the sensor's calibration: read them from
  its ``/netftapi2.xml`` (``cfgcpf``, ``cfgcpt``; units ``scfgfu``, ``scfgtu``) rather than hard
  code them, as the manual advises (9620-05-C section 10.5); :class:`RDTClient` takes them as
  arguments.

Why the client is polled and never blocks
-----------------------------------------
The wrench feeds the admittance law inside libfranka's 1 kHz control callback. A thread reading
the socket would not help: pylibfranka holds the GIL while it blocks in the control loop, so such
a thread would not run when the callback needs its data. Instead the socket is non-blocking and
:meth:`RDTClient.poll`, called once per cycle from the callback, drains every datagram that has
arrived and keeps the newest, in the time of a few system calls. Whatever goes wrong with the
stream (a lost datagram, a silent sensor, an error bit, a datagram that is not a record) raises
:class:`RDTError` with a message saying what happened; the caller lets it end the motion, as
libfranka ends a motion on a ``ControlException``. A force that is not fresh must not drive an
admittance controller in contact.
"""

from __future__ import annotations

import socket
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Self

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "CMD_BIAS",
    "CMD_START",
    "CMD_STOP",
    "RDT_HEADER",
    "RDT_PORT",
    "RECORD_SIZE",
    "STATUS_BUSY_BIT",
    "STATUS_ERRORS",
    "RDTClient",
    "RDTError",
    "RDTSample",
    "pack_record",
    "request",
    "status_errors",
    "unpack_record",
]

RDT_PORT = 49152
"""The sensor's default RDT port (it can be changed on its communication settings page)."""
RDT_HEADER = 0x1234
CMD_STOP = 0x0000
CMD_START = 0x0002
CMD_BIAS = 0x0042

_REQUEST = struct.Struct(">HHI")
_RECORD = struct.Struct(">IIIiiiiii")
RECORD_SIZE = _RECORD.size
"""Bytes of one RDT record (36)."""

STATUS_ERRORS: dict[int, str] = {
    0: "internal temperature outside -5..70 degC",
    1: "supply voltage outside 12..32 V",
    2: "broken strain gage",
    5: "other error",
    7: "calibration not accessible",
    27: "strain gage out of range",
    30: "F/T out of range (more than 105 % of the calibrated range)",
    31: "error (set with any error)",
}
"""Status bits that mean the reading cannot be trusted, and what they mean (ATI 9620-05-C,
Table 5.7). Bit 30 is the sensor's saturation: the measured wrench is then not the applied one."""
STATUS_BUSY_BIT = 3
"""Busy (writing its memory, changing filter, calibration or sample rate): not an error."""
_ERROR_MASK = sum(1 << bit for bit in STATUS_ERRORS)
_SEQ_MOD = 1 << 32


class RDTError(RuntimeError):
    """The F/T stream cannot be trusted any more; the motion that uses it must stop."""


def request(command: int, sample_count: int = 0) -> bytes:
    """The 8-byte RDT request for ``command`` (``sample_count`` 0 streams until stopped)."""
    return _REQUEST.pack(RDT_HEADER, command, sample_count)


def pack_record(rdt_sequence: int, ft_sequence: int, status: int, counts: tuple[int, ...]) -> bytes:
    """One 36-byte RDT record, as the sensor sends it (used by the fake sensor)."""
    return _RECORD.pack(rdt_sequence, ft_sequence, status, *counts)


def unpack_record(data: bytes | bytearray | memoryview) -> tuple[int, int, int, tuple[int, ...]]:
    """``(rdt_sequence, ft_sequence, status, counts)`` of one record.

    Raises
    ------
    RDTError
        If ``data`` is not exactly one record long: a datagram of another length is not a
        real-time streaming record (another device on the port, or the sensor set to another
        output mode), and guessing at it would put a wrong force into the loop.
    """
    if len(data) != RECORD_SIZE:
        raise RDTError(
            f"malformed RDT datagram of {len(data)} bytes (a record has {RECORD_SIZE}): is "
            "another device sending to this port, or the sensor in multi-record mode?"
        )
    f = _RECORD.unpack(data)
    return f[0], f[1], f[2], f[3:]


def status_errors(status: int) -> list[str]:
    """Readable meanings of the error bits set in ``status`` (empty if there are none)."""
    return [f"bit {bit}: {text}" for bit, text in STATUS_ERRORS.items() if status >> bit & 1]


@dataclass(frozen=True)
class RDTSample:
    """The newest record of one :meth:`RDTClient.poll`, converted to physical units."""

    wrench: NDArray[np.float64]
    """``(Fx, Fy, Fz, Tx, Ty, Tz)`` in the sensor frame, in its configured units (N, Nm)."""
    rdt_sequence: int
    ft_sequence: int
    status: int
    received: float
    """Clock time of the poll that received it (s)."""


class RDTClient:
    """Streams an ATI sensor's wrench over RDT; :meth:`poll` it once per control cycle.

    Parameters
    ----------
    host, port
        The sensor's address (the client connects its UDP socket to it, so datagrams from any
        other address are not seen, and an unreachable port is reported).
    counts_per_force, counts_per_torque
        The sensor's ``cfgcpf`` and ``cfgcpt`` from ``/netftapi2.xml``.
    stale_after
        Longest time (s) without a new record before :meth:`poll` raises. A choice, not a
        sensor figure: ten 1 kHz cycles tolerate the host's scheduling jitter, yet stop an
        admittance loop before it acts long on an old force. Counted from :meth:`start` until
        the first record.
    max_gap
        Datagrams that may be lost in one gap without raising (0: any loss stops). Every loss
        is counted in :attr:`lost` either way.
    clock
        Monotonic time source (s), replaceable for tests.
    """

    def __init__(
        self,
        host: str,
        port: int = RDT_PORT,
        *,
        counts_per_force: float,
        counts_per_torque: float,
        stale_after: float = 0.01,
        max_gap: int = 0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (counts_per_force > 0 and counts_per_torque > 0):
            raise ValueError("counts_per_force and counts_per_torque must be positive")
        if not stale_after > 0 or max_gap < 0:
            raise ValueError("stale_after must be positive and max_gap not negative")
        self.address = (host, int(port))
        self._scale = np.array([1.0 / counts_per_force] * 3 + [1.0 / counts_per_torque] * 3)
        self.stale_after = float(stale_after)
        self.max_gap = int(max_gap)
        self._clock = clock
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self._sock.connect(self.address)
        self._buf = bytearray(2048)  # larger than a record, so that a longer datagram shows
        self._view = memoryview(self._buf)
        self._streaming = False
        self._last_seq: int | None = None
        self._last_time = 0.0
        self.lost = 0
        """Datagrams lost since :meth:`start` (from the gaps in ``rdt_sequence``)."""
        self.reordered = 0
        """Datagrams dropped since :meth:`start` for arriving after a newer one."""
        self.received = 0
        """Records accepted since :meth:`start` (the stream's rate, with the time it ran)."""
        self.longest_wait = 0.0
        """Longest time (s) since :meth:`start` between polls that received a new record (from
        :meth:`start` until the first): how close the stream came to ``stale_after``."""
        self.error: str | None = None
        """The latched error message, or None; :meth:`start` clears it."""
        self.latest: RDTSample | None = None
        """The newest sample received since :meth:`start`, or None."""

    # ------------------------------------------------------------------ commands
    def start(self) -> None:
        """Discard datagrams left from an earlier stream, clear the error and counters, and ask
        the sensor to stream until stopped."""
        self._drain()
        self._streaming = True
        self._last_seq = None
        self._last_time = self._clock()
        self.lost = self.reordered = self.received = 0
        self.longest_wait = 0.0
        self.error = None
        self.latest = None
        self._send(CMD_START)

    def stop(self) -> None:
        """Ask the sensor to stop streaming."""
        self._streaming = False
        self._send(CMD_STOP)

    def bias(self) -> None:
        """Ask the sensor to zero itself on its current reading (its software bias); the records
        that follow read relative to it. Call it at rest, out of contact."""
        self._send(CMD_BIAS)

    def close(self) -> None:
        """Stop the stream if it runs and close the socket."""
        if self._sock.fileno() < 0:
            return
        if self._streaming:
            try:
                self.stop()
            except RDTError:
                pass  # closing anyway: a sensor that cannot be reached is not streaming to us
        self._sock.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # ------------------------------------------------------------------ the loop's call
    def poll(self) -> RDTSample | None:
        """The newest record received since the last poll, or None if none arrived.

        Never blocks: reads every datagram waiting in the socket, checks each (length, status
        bits, sequence) and converts only the newest. None is normal between records (the
        sensor's output rate and the loop's are not locked); the caller holds its last wrench.

        Raises
        ------
        RDTError
            Before :meth:`start`; on a malformed datagram, an error status bit, a sequence gap
            longer than ``max_gap``, no record for ``stale_after`` s, or an unreachable sensor.
            The error is latched: every later poll raises it again until :meth:`start`.
        """
        if self.error is not None:
            raise RDTError(self.error)
        if not self._streaming:
            raise RDTError("poll() while the sensor is not streaming: call start() first")
        try:
            return self._poll()
        except RDTError as e:
            self.error = str(e)
            raise

    def _poll(self) -> RDTSample | None:
        newest: tuple[int, int, int, tuple[int, ...]] | None = None
        while (n := self._recv()) is not None:
            seq, ft_seq, status, counts = unpack_record(self._view[:n])
            if status & _ERROR_MASK:
                raise RDTError(f"F/T sensor status 0x{status:08x}: "
                               + "; ".join(status_errors(status)))
            if self._last_seq is not None:
                step = (seq - self._last_seq) % _SEQ_MOD
                if step == 0 or step >= _SEQ_MOD // 2:  # a duplicate, or older than the newest
                    self.reordered += 1
                    continue
                if step > 1:
                    self.lost += step - 1
                    if step - 1 > self.max_gap:
                        raise RDTError(
                            f"RDT sequence gap: {step - 1} record(s) lost between "
                            f"{self._last_seq} and {seq} (max_gap={self.max_gap})"
                        )
            self._last_seq = seq
            self.received += 1
            newest = (seq, ft_seq, status, counts)
        now = self._clock()
        if newest is None:
            if now - self._last_time > self.stale_after:
                raise RDTError(
                    f"F/T data stale: no RDT record from {self.address[0]}:{self.address[1]} "
                    f"for {now - self._last_time:.3f} s (stale_after={self.stale_after} s)"
                )
            return None
        self.longest_wait = max(self.longest_wait, now - self._last_time)
        self._last_time = now
        seq, ft_seq, status, counts = newest
        self.latest = RDTSample(np.asarray(counts, float) * self._scale, seq, ft_seq, status, now)
        return self.latest

    # ------------------------------------------------------------------ socket
    def _recv(self) -> int | None:
        """Length of the next waiting datagram (now in ``_buf``), or None if there is none."""
        try:
            return self._sock.recv_into(self._buf)
        except BlockingIOError:
            return None
        except ConnectionRefusedError:
            raise RDTError(
                f"F/T sensor {self.address[0]}:{self.address[1]} refused the RDT datagrams "
                "(nothing listens on that port: wrong address or port, or the sensor is off)"
            ) from None

    def _drain(self) -> None:
        """Discard every waiting datagram (and a pending refusal from an earlier send)."""
        while True:
            try:
                if self._recv() is None:
                    return
            except RDTError:
                continue

    def _send(self, command: int) -> None:
        try:
            self._sock.send(request(command))
        except OSError as e:
            raise RDTError(f"cannot send RDT command 0x{command:04x} to {self.address}: {e}") from e
