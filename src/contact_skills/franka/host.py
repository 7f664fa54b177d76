"""The host's side of a 1 kHz loop driven from Python: what a motion takes from the operating
system while it runs, and gives back at its end.

pylibfranka runs its loop in the calling thread, so every pause of that thread is a late
command, and 20 in a row stop the motion (``communication_constraints_violation``). The pauses a
Python loop meets come from the host, not from the loop's own work:

- **Python's cyclic garbage collector.** A full collection walks every tracked object, in
  whatever thread allocates when a generation's threshold is crossed. During a motion it is
  frozen (``gc.freeze``: what exists moves to the permanent generation, which no collection
  walks) and off (``gc.disable``); reference counting still frees everything acyclic at once,
  and the cyclic garbage of a motion waits for the arm to rest.
- **The scheduler.** Under the default policy another process (or another thread holding the
  GIL) may run in the loop's place for a time slice. During a motion the thread asks for
  ``SCHED_FIFO`` at the highest priority, as libfranka's own loop does under
  ``RealtimeConfig::kEnforce`` (``setCurrentThreadToHighestSchedulerPriority``,
  ``src/control_tools.cpp``), and for one CPU of its own (the last one it may run on, away
  from CPU 0, where most interrupts land): a thread that stays on one core keeps its caches
  and is not migrated in the middle of a cycle.

A robot on loopback is a simulator on this same host (franka-sim): its 1 kHz loop needs these
CPUs too, and a real-time thread pinned to one of them takes it from the simulator whenever it
wakes, so for it the scheduler and the CPU are left alone (:func:`is_loopback`); the collector is
still frozen.

Each is taken where the system allows and reported where it does not (:class:`HostSetup`,
which ``contact-skills robot doctor`` prints): without the privilege (``rtprio`` in
``/etc/security/limits.conf``) the scheduler request fails with ``EPERM`` and the loop runs at
normal priority. The previous policy, priority and CPU set come back at the motion's end, so
that a learner's updates between episodes never run at real-time priority.
"""

from __future__ import annotations

import gc
import ipaddress
import os
from dataclasses import asdict, dataclass
from typing import Self

__all__ = ["HostSetup", "MotionSection", "is_loopback", "request_fifo"]


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or ``localhost``) is this machine's loopback."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def request_fifo() -> tuple[tuple[int, os.sched_param] | None, str]:
    """Ask for ``SCHED_FIFO`` at the highest priority for the calling thread (a Linux thread's
    policy is its own), as libfranka does: the policy and parameter it had before (to give
    back), or None where it was refused, and what happened in words."""
    if not hasattr(os, "SCHED_FIFO"):
        return None, "normal priority: no SCHED_FIFO on this platform"
    previous = (os.sched_getscheduler(0), os.sched_getparam(0))
    prio = os.sched_get_priority_max(os.SCHED_FIFO)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
    except OSError as e:
        return None, (f"normal priority: SCHED_FIFO priority {prio} refused ({e.strerror}); "
                      "allow it with 'rtprio 99' for your group in /etc/security/limits.conf")
    return previous, f"SCHED_FIFO priority {prio}"


@dataclass(frozen=True)
class HostSetup:
    """What the last motion took from the host, in words."""

    collector: str
    scheduler: str
    cpu: str

    def to_dict(self) -> dict[str, str]:
        return asdict(self)


_UNTOUCHED = HostSetup("left as it was", "left as it was", "left as it was")


class MotionSection:
    """Marks a motion running (:attr:`active`); with ``harden`` (module docstring) the collector
    is frozen and off, the thread at real-time priority and on one CPU while it runs, and all
    three back as they were at its end; with ``shared_host`` (a simulator on loopback) only the
    collector. :attr:`setup` says what the last motion took."""

    def __init__(self, harden: bool = True, shared_host: bool = False) -> None:
        self.harden = harden
        self.shared_host = shared_host
        self.active = False
        self.setup = _UNTOUCHED
        self._collector = False
        self._scheduler: tuple[int, os.sched_param] | None = None
        self._cpus: set[int] | None = None

    def enter(self) -> None:
        if self.active:
            return
        self.active = True
        if self.harden and self.shared_host:
            alone = "left as it was: the robot is a simulator on this host (loopback)"
            self.setup = HostSetup(self._stop_collector(), alone, alone)
        elif self.harden:
            self.setup = HostSetup(self._stop_collector(), self._take_priority(),
                                   self._take_cpu())

    def leave(self) -> None:
        if not self.active:
            return
        self.active = False
        if self._collector:
            gc.unfreeze()
            gc.enable()
            self._collector = False
        if self._scheduler is not None:
            policy, param = self._scheduler
            self._scheduler = None
            os.sched_setscheduler(0, policy, param)
        if self._cpus is not None:
            cpus, self._cpus = self._cpus, None
            os.sched_setaffinity(0, cpus)

    def __enter__(self) -> Self:
        self.enter()
        return self

    def __exit__(self, *exc: object) -> None:
        self.leave()

    def _stop_collector(self) -> str:
        if not gc.isenabled():
            return "off already (the caller's choice, left alone)"
        gc.freeze()
        gc.disable()
        self._collector = True
        return "frozen and off"

    def _take_priority(self) -> str:
        self._scheduler, words = request_fifo()
        return words

    def _take_cpu(self) -> str:
        if not hasattr(os, "sched_setaffinity"):
            return "any (no CPU affinity on this platform)"
        allowed = os.sched_getaffinity(0)
        cpu = max(allowed)
        if len(allowed) == 1:
            return f"CPU {cpu}, the only one allowed"
        try:
            os.sched_setaffinity(0, {cpu})
        except OSError as e:
            return f"any: CPU {cpu} refused ({e.strerror})"
        self._cpus = allowed
        return f"CPU {cpu} of {sorted(allowed)}"
