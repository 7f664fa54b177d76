"""``contact-skills robot doctor``: can this machine, under its load now, run the 1 kHz loop?

The doctor holds the arm still for a few seconds *through the loop a skill runs*: an
:class:`~contact_skills.runtime.execution.Execution` of a reference that stays at the pose where
the arm stands (the admittance controller at the stiffest gains the limiter allows, the command
path, the wrench source polled every cycle, the guard), on the robot and with the wrench source
the skill would use. Nothing moves but what the admittance makes of the wrench's noise
(micrometres at that stiffness). The cycles it logs are summarised by the same
:meth:`~contact_skills.franka.base.CycleLog.timing` every stored episode carries, and judged by
:func:`~contact_skills.robot.loop_timing.timing_checks` (the thresholds and their sources are
there). To that it adds the F/T stream's health (records received, lost, the longest wait for
one) and what the operating system offers: a real-time kernel and real-time priority, checked
as libfranka checks them (``src/control_tools.cpp``: ``hasRealtimeKernel`` reads
``/sys/kernel/realtime``; ``setCurrentThreadToHighestSchedulerPriority`` asks for ``SCHED_FIFO``
at ``sched_get_priority_max``), which libfranka requires unless it is told to ignore them
(``RealtimeConfig::kIgnore``, ``--no-realtime``).

The verdict is "fit for 1 kHz control" when every required check passes. The load is that of the
moment: run the doctor with whatever else will run during a skill.

The hold counts the robot's time, which on a robot is real time whatever the host does (cycles it
misses are lost, not waited for). A simulator such as franka-sim waits instead: on a host that
cannot keep up its clock runs slower than real time, and a hold of 10 robot seconds took
minutes. So the hold reports its progress, stops after :data:`HOST_TIME_FACTOR` times its
seconds of host time (plus :data:`HOST_TIME_GRACE`), and the check ``real_time_ratio`` (robot
seconds per host second) says when the host could not keep up.
"""

from __future__ import annotations

import math
import os
import platform
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from contact_skills.franka.host import request_fifo
from contact_skills.franka.wrench_source import RDTWrench
from contact_skills.robot.loop_timing import Check, timing_checks

__all__ = ["HOST_TIME_FACTOR", "HOST_TIME_GRACE", "MIN_REAL_TIME_RATIO", "REALTIME_FILE",
           "DoctorReport", "Realtime", "diagnose", "hold", "realtime_support"]

REALTIME_FILE = Path("/sys/kernel/realtime")
"""Reads ``1`` on a PREEMPT_RT kernel: what libfranka's ``hasRealtimeKernel`` reads."""
HOST_TIME_FACTOR = 3.0
HOST_TIME_GRACE = 2.0
"""The hold stops after ``HOST_TIME_FACTOR * seconds + HOST_TIME_GRACE`` s of host time (a
choice: a third of real time is far below a loop that is fit, and the operator is not kept
waiting for a verdict that is already plain)."""
MIN_REAL_TIME_RATIO = 0.95
"""Lowest robot time per host time for a fit verdict (a choice: a robot's clock is real time,
so on a robot this holds by construction; below it a simulator's host cannot serve the loop)."""
_CHUNK = 100
"""Cycles the hold runs between looks at the host's clock (0.1 s of robot time)."""
_PROGRESS_EVERY = 1.0
"""Host seconds between progress reports."""


@dataclass(frozen=True)
class Realtime:
    """What the operating system offers the loop."""

    kernel: str
    """``uname -r`` and ``-v``."""
    realtime_kernel: bool
    realtime_priority: bool
    """Whether a thread of this process may take ``SCHED_FIFO`` at the highest priority."""
    priority_message: str


def _try_fifo() -> tuple[bool, str]:
    """Ask for libfranka's scheduling in a throwaway thread (the policy of a Linux thread is its
    own, so the caller's is untouched)."""
    result: list[tuple[bool, str]] = []

    def attempt() -> None:
        previous, words = request_fifo()
        result.append((previous is not None, words))

    t = threading.Thread(target=attempt, name="rt-priority-probe")
    t.start()
    t.join()
    return result[0]


def realtime_support() -> Realtime:
    """The kernel and real-time priority, as libfranka checks them (module docstring)."""
    try:
        rt_kernel = REALTIME_FILE.read_text().strip() == "1"
    except OSError:
        rt_kernel = False
    ok, message = _try_fifo()
    return Realtime(f"{platform.release()} {platform.version()}", rt_kernel, ok, message)


def hold(robot: Any, seconds: float, *, host_limit: float = math.inf,
         progress: Callable[[float, float], None] | None = None):
    """Run the loop of a skill that holds the arm where it stands for ``seconds`` of robot time
    (module docstring), or until ``host_limit`` s of host time have passed; returns the
    :class:`~contact_skills.runtime.execution.Execution` (not done if the host limit cut it
    short). ``progress(robot seconds, host seconds)`` is called about every second, between two
    cycles. The robot's :attr:`log` then holds the cycles."""
    from contact_skills.control.gains import PAPER_LIMITS
    from contact_skills.dmp import Reference
    from contact_skills.runtime.execution import Execution, TerminationRule

    if not (math.isfinite(seconds) and seconds >= 0.01):
        raise ValueError(f"hold for at least 0.01 s, got {seconds}")
    s = robot.reset()  # where it stands: at rest, the wrench source zeroed
    n = int(round(seconds / robot.dt)) + 1
    reference = Reference(t=np.arange(n) * robot.dt, positions=np.tile(s.p, (n, 1)),
                          quaternions=np.tile(s.q, (n, 1)), wrenches=np.zeros((n, 6)))
    never = TerminationRule(math.inf, math.inf, math.inf, math.inf)
    ex = Execution(robot, reference, PAPER_LIMITS.upper, limits=PAPER_LIMITS, termination=never)
    start = reported = time.monotonic()
    try:
        while not ex.done:
            ex.run(_CHUNK)
            now = time.monotonic()
            if now - start > host_limit:
                break
            if progress is not None and now - reported >= _PROGRESS_EVERY:
                progress(ex.k * robot.dt, now - start)
                reported = now
    finally:
        robot.finish()
    return ex


@dataclass(frozen=True)
class DoctorReport:
    """The doctor's findings: the verdict, every check, the numbers behind them."""

    fit: bool
    verdict: str
    checks: tuple[Check, ...]
    required: tuple[bool, ...]
    """Whether each check counts in the verdict (real-time checks do not with --no-realtime)."""
    timing: dict[str, object]
    ft_stream: dict[str, float] | None
    realtime: Realtime
    load_average: tuple[float, float, float]
    seconds: float
    """Robot time the hold lasted (s)."""
    host_seconds: float
    """Host time it lasted (s): longer than ``seconds`` where a simulator runs slower than real
    time."""
    error: str | None
    error_message: str | None
    host: dict[str, str]
    """What the hold's motion took from the host (collector, scheduler, CPU;
    :class:`~contact_skills.franka.host.HostSetup`)."""

    def to_dict(self) -> dict[str, Any]:
        checks = [{**asdict(c), "required": r}
                  for c, r in zip(self.checks, self.required, strict=True)]
        return {"fit": self.fit, "verdict": self.verdict, "checks": checks,
                "timing": self.timing, "ft_stream": self.ft_stream,
                "realtime": asdict(self.realtime), "load_average": list(self.load_average),
                "seconds": self.seconds, "host_seconds": self.host_seconds, "error": self.error,
                "error_message": self.error_message, "host": self.host}


def _ft_stream(source: Any, seconds: float) -> tuple[dict[str, float] | None, list[Check]]:
    """The RDT stream's health over the hold of ``seconds`` of host time (the sensor's clock is
    real time), and its checks (none for the robot's estimate)."""
    if not isinstance(source, RDTWrench):
        return None, []
    c = source.client
    stats = {"received": float(c.received), "rate_hz": c.received / seconds if seconds else 0.0,
             "lost": float(c.lost), "reordered": float(c.reordered),
             "longest_wait_ms": c.longest_wait * 1e3, "stale_after_ms": c.stale_after * 1e3}
    checks = [
        Check("ft_lost_records", float(c.lost), float(c.max_gap), c.lost <= c.max_gap,
              "RDT records lost (rdt_sequence gaps); the client stops the arm beyond max_gap"),
        Check("ft_longest_wait_ms", c.longest_wait * 1e3, c.stale_after * 1e3,
              c.longest_wait <= c.stale_after,
              "longest time without a new record; the client stops the arm beyond stale_after"),
    ]
    return stats, checks


def diagnose(robot: Any, seconds: float = 10.0, *, require_realtime: bool = True,
             progress: Callable[[float, float], None] | None = None) -> DoctorReport:
    """Hold the arm for ``seconds`` (:func:`hold`, with the host-time limit and ``progress``)
    and judge the loop (module docstring).

    ``require_realtime`` False (``--no-realtime``, for a simulator) reports the kernel and
    priority checks without counting them in the verdict.
    """
    rt = realtime_support()
    ex = hold(robot, seconds, host_limit=HOST_TIME_FACTOR * seconds + HOST_TIME_GRACE,
              progress=progress)
    timing = robot.log.timing()
    a = robot.log.arrays()
    ran, host = ((float(a["time"][-1] - a["time"][0]), float(a["wall"][-1] - a["wall"][0]))
                 if robot.log.n > 1 else (0.0, 0.0))
    error = robot.error
    completed = error is None and ex.done
    checks = [Check("motion_completed", float(completed), 1.0, completed,
                    "the hold ran to its end without the robot or the guard stopping it, "
                    "within its host-time limit")]
    ratio = ran / host if host > 0 else 1.0
    checks.append(Check("real_time_ratio", ratio, MIN_REAL_TIME_RATIO,
                        ratio >= MIN_REAL_TIME_RATIO,
                        "robot seconds per host second: below it the host could not keep up "
                        "(a robot's clock is real time; a simulator's waits for its host)"))
    required = [True, True]
    if robot.log.n > 2:
        loop = timing_checks(timing)
        checks += loop
        required += [True] * len(loop)
    ft, ft_checks = _ft_stream(robot.wrench_source, host)
    checks += ft_checks
    required += [True] * len(ft_checks)
    checks += [Check("realtime_kernel", float(rt.realtime_kernel), 1.0, rt.realtime_kernel,
                     f"{REALTIME_FILE} reads 1 (PREEMPT_RT; libfranka's hasRealtimeKernel)"),
               Check("realtime_priority", float(rt.realtime_priority), 1.0, rt.realtime_priority,
                     rt.priority_message)]
    required += [require_realtime] * 2
    failed = [c.name for c, r in zip(checks, required, strict=True) if r and not c.ok]
    verdict = ("fit for 1 kHz control" if not failed
               else "not fit for 1 kHz control: " + ", ".join(failed))
    if ratio < MIN_REAL_TIME_RATIO:
        verdict += (f" (the host could not keep up: the robot's clock ran {ran:.2f} s in "
                    f"{host:.2f} s)")
    if error is None and not ex.done:
        verdict += f"; the hold stopped at its host-time limit, after {host:.1f} s"
    return DoctorReport(not failed, verdict, tuple(checks), tuple(required), timing, ft, rt,
                        os.getloadavg(), ran, host, error, robot.error_message,
                        robot.host_setup.to_dict())
