"""A fake ATI RDT sensor on the loopback interface, for testing :mod:`.rdt` without hardware.

It speaks the protocol of :mod:`.rdt` (ATI 9620-05-C-Ethernet Axia-02, section 12) through a
real UDP socket bound to ``127.0.0.1`` on an ephemeral port, so a client is tested through the
same system calls it makes against the sensor. On the start command it streams records at a set
rate to the address that sent it; it applies the bias command to the records that follow, and
can be told to lose records (sequence gaps), to fall silent after a number of records
(staleness), to report status bits or to send any datagram (malformed input).

It runs in its own thread, which is fine here (the rule against threads is for the client side,
inside libfranka's control callback). The thread is bounded both in records and in time: it
stops by itself after ``max_seconds`` whatever the client does, so a test cannot hang on it.
"""

from __future__ import annotations

import select
import socket
import threading
import time
from collections.abc import Callable, Collection, Sequence
from types import TracebackType
from typing import Self

from contact_skills.franka.rdt import (
    CMD_BIAS,
    CMD_START,
    CMD_STOP,
    RDT_HEADER,
    pack_record,
)

__all__ = ["FakeRDTServer"]

Counts = Callable[[int], Sequence[int]]
"""Raw counts ``(Fx, Fy, Fz, Tx, Ty, Tz)`` of the record with a given ``rdt_sequence``."""


class FakeRDTServer:
    """A stand-in Axia80 / Net F/T streaming RDT records on ``127.0.0.1:port``.

    Parameters
    ----------
    counts
        Six constant raw counts, or a function of the record's ``rdt_sequence`` giving them
        (a load that changes over time). The bias command subtracts the counts of the moment.
    rate
        Records per second while streaming.
    status
        The status word of every record.
    drop
        ``rdt_sequence`` numbers that are counted but not sent (lost datagrams).
    max_records
        Records after which the sensor falls silent (it still takes commands).
    max_seconds
        Lifetime of the server thread from :meth:`start`; it then stops by itself.
    """

    def __init__(
        self,
        counts: Sequence[int] | Counts = (0, 0, 0, 0, 0, 0),
        *,
        rate: float = 1000.0,
        status: int = 0,
        drop: Collection[int] = (),
        max_records: int = 10_000,
        max_seconds: float = 5.0,
    ) -> None:
        if callable(counts):
            self._counts: Counts = counts
        else:
            fixed = tuple(int(c) for c in counts)
            self._counts = lambda _seq: fixed
        if not (rate > 0 and max_seconds > 0 and max_records >= 0):
            raise ValueError("rate and max_seconds must be positive, max_records not negative")
        self.rate = float(rate)
        self.status = int(status)
        self.drop = frozenset(drop)
        self.max_records = int(max_records)
        self.max_seconds = float(max_seconds)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", 0))
        self.port: int = self._sock.getsockname()[1]
        """The ephemeral port the fake sensor listens on."""
        self.commands: list[int] = []
        """Every command received, in order."""
        self.sequence = 0
        """``rdt_sequence`` of the last record produced (sent or dropped)."""
        self.streaming = False
        self._client: tuple[str, int] | None = None
        self._bias = (0,) * 6
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fake-rdt-sensor", daemon=True)

    def start(self) -> FakeRDTServer:
        """Start serving (in a thread that ends by itself after ``max_seconds``)."""
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop the thread and close the socket."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=self.max_seconds + 1.0)
        self._sock.close()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def send_raw(self, data: bytes) -> None:
        """Send ``data`` as one datagram to the client that last sent a command."""
        if self._client is None:
            raise RuntimeError("no client has sent a command yet")
        self._sock.sendto(data, self._client)

    # ------------------------------------------------------------------ the thread
    def _run(self) -> None:
        period = 1.0 / self.rate
        deadline = time.monotonic() + self.max_seconds
        next_send = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= deadline:
                break
            wait = deadline - now
            if self.streaming:
                wait = min(wait, max(0.0, next_send - now))
            ready, _, _ = select.select([self._sock], [], [], min(wait, 0.05))
            if ready:
                data, addr = self._sock.recvfrom(64)
                if self._command(data, addr):
                    next_send = time.monotonic()
            if self.streaming and time.monotonic() >= next_send:
                self._emit()
                next_send += period

    def _command(self, data: bytes, addr: tuple[str, int]) -> bool:
        """Apply one request; True when it (re)started the stream. Anything that is not a
        well-formed request is ignored, as by the sensor."""
        if len(data) != 8 or int.from_bytes(data[:2], "big") != RDT_HEADER:
            return False
        command = int.from_bytes(data[2:4], "big")
        self.commands.append(command)
        self._client = addr
        if command == CMD_START:
            self.streaming = True
            return True
        if command == CMD_STOP:
            self.streaming = False
        elif command == CMD_BIAS:
            self._bias = tuple(self._counts(self.sequence))
        return False

    def _emit(self) -> None:
        """Produce the next record: send it unless it is to be dropped; fall silent after
        ``max_records``. (The request's sample count is not honoured: the client streams until
        it stops.)"""
        if self.sequence >= self.max_records:
            self.streaming = False
            return
        self.sequence += 1
        if self.sequence in self.drop:
            return
        raw = self._counts(self.sequence)
        counts = tuple(int(c) - b for c, b in zip(raw, self._bias, strict=True))
        self._sock.sendto(pack_record(self.sequence, self.sequence, self.status, counts),
                          self._client)
