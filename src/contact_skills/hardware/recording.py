"""Hand-guided recording on a real Franka: a person moves the arm, the store gets a demonstration.

:func:`record` zeroes the wrench source with the arm at rest, puts the arm in the guiding mode
(:meth:`~contact_skills.franka.backend.FrankaRobot.guide`: torque control, gravity
compensated by libfranka, light joint damping, :mod:`~contact_skills.franka.guiding`) and, in
that same 1 kHz loop, keeps one sample per cycle while recording: the robot's time, the TCP
pose (position and unit quaternion, on the previous sample's hemisphere) and the wrench source's
wrench in the TCP frame, as the execution loop reads them. The cycle log
(:class:`~contact_skills.franka.base.CycleLog`) of exactly the recorded cycles gives the
recording's timing. :func:`demonstration_from_samples` (pure) turns the samples into a
:class:`~contact_skills.core.demonstration.Demonstration` on the uniform 1 kHz grid ``fit`` expects,
as a simulated demonstration is.

Start and stop
--------------
Everything runs in the loop's thread (pylibfranka holds the GIL while it waits for the robot, so
a thread beside it would starve and the loop would lose cycles): the terminal is polled without
blocking every :data:`KEY_POLL_CYCLES` cycles (:class:`Keyboard`, cbreak mode, so one key
suffices), the readout is redrawn every :data:`READOUT_CYCLES` cycles (:class:`Readout`, about
10 Hz). Enter starts the recording; Enter or ``s`` stops it (``s`` before the start ends guiding
without recording). With ``duration`` the recording starts at once and stops after that many
seconds of robot time, or earlier at a key. A recording also stops at :data:`MAX_RECORDING`
seconds, the room reserved before the loop (the buffers never grow inside it).

What is stored
--------------
Only a recording that ended as asked (a key, its duration, its length limit) becomes a
demonstration. Ctrl-C brakes the arm to rest and stores nothing: it is the operator's "discard"
(a second Ctrl-C changes nothing; the user stop is the emergency stop). A reflex, a guard stop
(workspace box, force limit) or a lost sensor also stores nothing: the recording is then not the
motion the operator meant, and the error says why. So the store never holds a half-written or
silently truncated demonstration.

The wrench
----------
A flange sensor (``--ft netft:IP``) sits between the flange and the tool: the hand on the arm's
links does not load it, so it measures what the environment exerts on the tool, as in the
simulation. The robot's own estimate (``--ft robot``) comes from the joint torques and cannot
tell the guiding hand from the environment: it records the hand's push too. Use a flange sensor
for demonstrations whose wrench matters.
"""

from __future__ import annotations

import os
import select
import signal
import sys
import termios
import threading
import time
import tty
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, TextIO

import numpy as np
from numpy.typing import ArrayLike

from contact_skills.core.demonstration import COLUMNS, Demonstration, DemonstrationError, resample
from contact_skills.core.spatial import quat_make_continuous
from contact_skills.franka.base import CycleLog
from contact_skills.franka.guiding import MAX_BRAKE_CYCLES
from contact_skills.robot.interface import DT, RobotState
from contact_skills.runtime.task import task_names

__all__ = [
    "KEY_POLL_CYCLES",
    "MAX_FILLED_GAP",
    "MAX_RECORDING",
    "READOUT_CYCLES",
    "Keyboard",
    "Readout",
    "Recording",
    "RecordingError",
    "demonstration_from_samples",
    "record",
]

MAX_RECORDING = 120.0
"""Longest recording (s). The paper's demonstrations last seconds; two minutes of samples and
cycle log (about 60 MB) are reserved before the loop starts."""
MAX_FILLED_GAP = 10
"""Most consecutive lost cycles filled by interpolation (10 ms: at a hand's 0.25 m/s, 2.5 mm
on a straight line). A longer gap is refused rather than invented; the robot itself ends a motion
that loses cycles at such a rate (``communication_constraints_violation``)."""
KEY_POLL_CYCLES = 10
"""Cycles between two looks at the terminal (10 ms: a key is seen at once, and one ``select``
per 10 ms costs nothing)."""
READOUT_CYCLES = 100
"""Cycles between two redraws of the live readout (10 Hz)."""
_GRID_TOL = 1e-6
"""Largest distance (s) of a time stamp from the 1 kHz grid (the robot counts whole ms)."""


class RecordingError(RuntimeError):
    """The recording ended without a demonstration to store (the message says why)."""


def demonstration_from_samples(samples: ArrayLike, *, task: str, source: str, notes: str = "",
                               meta: dict[str, Any] | None = None) -> Demonstration:
    """The demonstration of recorded samples, on the uniform 1 kHz grid from ``t = 0``.

    Parameters
    ----------
    samples
        (n, 14), one row per recorded cycle in the CSV's column order
        (:data:`~contact_skills.core.demonstration.COLUMNS`): the robot's time (s), TCP position,
        unit quaternion (w, x, y, z), wrench in the TCP frame.
    task, source, notes
        As stored with the demonstration (``source`` the robot model, e.g. ``"fr3"``).
    meta
        Stored with it; ``filled_cycles`` (how many lost cycles were interpolated) is added.

    Lost cycles (time steps of whole milliseconds beyond one, up to :data:`MAX_FILLED_GAP`) are
    filled by interpolation (:func:`~contact_skills.core.demonstration.resample`); the quaternions
    are first put on one hemisphere, as the fit needs.

    Raises
    ------
    DemonstrationError
        On a wrong shape, a time stamp off the grid or going back, a longer gap, or anything
        :class:`~contact_skills.core.demonstration.Demonstration` refuses (too few samples, a
        non-finite value, a quaternion far from unit norm).
    """
    try:
        data = np.array(samples, dtype=float)
    except (TypeError, ValueError) as e:
        raise DemonstrationError(f"samples are not a numeric array ({e})") from None
    if data.ndim != 2 or data.shape[1] != len(COLUMNS) or len(data) == 0:
        raise DemonstrationError(f"samples must have shape (n, {len(COLUMNS)}) in the column "
                                 f"order {','.join(COLUMNS)}, got {data.shape}")
    t = data[:, 0]
    if not np.all(np.isfinite(t)):
        raise DemonstrationError("a time stamp is not finite", index=int(np.argmin(np.isfinite(t))))
    ticks = np.round((t - t[0]) / DT)
    off = np.abs(t - t[0] - ticks * DT) > _GRID_TOL
    if off.any():
        i = int(np.argmax(off))
        raise DemonstrationError(f"time stamp {t[i]!r} is off the 1 kHz grid of the robot's "
                                 "clock", index=i)
    steps = np.diff(ticks)
    if np.any(steps < 1):
        i = int(np.argmax(steps < 1)) + 1
        raise DemonstrationError(f"time does not increase: t={t[i]!r} after t={t[i - 1]!r}",
                                 index=i)
    if len(steps) and steps.max() - 1 > MAX_FILLED_GAP:
        i = int(np.argmax(steps)) + 1
        raise DemonstrationError(
            f"{int(steps[i - 1]) - 1} cycles lost before this sample: more than the "
            f"{MAX_FILLED_GAP} filled by interpolation; the loop could not keep 1 kHz", index=i)
    p, q, w = data[:, 1:4], quat_make_continuous(data[:, 4:8]), data[:, 8:14]
    grid = np.arange(int(ticks[-1]) + 1) * DT
    filled = len(grid) - len(data)
    if filled:
        p, q, w = resample(ticks * DT, p, q, w, grid)
    return Demonstration(grid, p, q, w, task=task, source=source, sample_rate=1.0 / DT,
                         notes=notes, meta={**(meta or {}), "filled_cycles": filled})


class Keyboard:
    """Keys typed on a terminal, read without blocking (module docstring).

    As a context manager it puts the terminal in cbreak mode (keys arrive one by one, without
    echo waiting for Enter; Ctrl-C still interrupts) and restores it at the end. :meth:`read`
    returns what was typed since the last call, never waiting.
    """

    def __init__(self, stream: TextIO | int = sys.stdin) -> None:
        self.fd = stream if isinstance(stream, int) else stream.fileno()
        if not os.isatty(self.fd):
            raise ValueError("the keyboard needs a terminal on stdin (or give a duration)")
        self._saved: list[Any] | None = None

    def __enter__(self) -> Keyboard:
        self._saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._saved is not None:
            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
            self._saved = None

    def read(self) -> str:
        ready, _, _ = select.select([self.fd], [], [], 0.0)
        return os.read(self.fd, 64).decode(errors="ignore") if ready else ""


class Readout:
    """One line redrawn in place (rich ``Live``, refreshed only when told: its own refresh
    thread would run beside the loop)."""

    def __init__(self, console: Any = None) -> None:
        from rich.console import Console
        from rich.live import Live

        self._live = Live(console=console or Console(stderr=True), auto_refresh=False,
                          transient=False)

    def __enter__(self) -> Readout:
        self._live.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._live.stop()

    def show(self, text: str) -> None:
        from rich.text import Text

        self._live.update(Text(text), refresh=True)


@dataclass
class Recording:
    """How a recording ended: its demonstration, or why there is none."""

    demonstration: Demonstration | None
    stopped_by: str
    """``"key"``, ``"duration"``, ``"limit"``, ``"interrupt"`` or ``"error"``."""
    error: str | None = None
    error_message: str | None = None
    timing: dict[str, float] = field(default_factory=dict)


@contextmanager
def _interrupt_flag() -> Iterator[list[bool]]:
    """Ctrl-C sets a flag instead of raising, while the loop runs: an exception thrown between
    a state and its command would leave the arm without a command (in the main thread only;
    elsewhere Python delivers no signals)."""
    flag = [False]
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return
    previous = signal.signal(signal.SIGINT, lambda *_: flag.__setitem__(0, True))
    try:
        yield flag
    finally:
        signal.signal(signal.SIGINT, previous)


def record(robot: Any, task: str, *, duration: float | None = None,
           keyboard: Keyboard | None = None, readout: Readout | None = None,
           notes: str = "", meta: dict[str, Any] | None = None) -> Recording:
    """Record one hand-guided demonstration of ``task`` on ``robot`` (module docstring).

    Parameters
    ----------
    robot
        A connected :class:`~contact_skills.franka.backend.FrankaRobot` (its
        ``robot_name`` becomes the demonstration's source).
    task
        A registered task name (:func:`~contact_skills.runtime.task.task_names`).
    duration
        Seconds to record from the start of guiding (``0 < duration <=`` :data:`MAX_RECORDING`);
        None: from the first Enter to the next (needs ``keyboard``).
    keyboard, readout
        Entered contexts, or None (no keys; no readout).

    Raises
    ------
    ValueError
        On an unknown task, a bad duration, or neither a duration nor a keyboard, before the arm
        moves.
    """
    if task not in task_names():
        raise ValueError(f"unknown task {task!r}; known: {', '.join(task_names())}")
    if duration is not None and not 0 < duration <= MAX_RECORDING:
        raise ValueError(f"the duration must be in (0, {MAX_RECORDING:g}] s, got {duration!r}")
    if duration is None and keyboard is None:
        raise ValueError("without a terminal to start and stop from, give a duration")
    capacity = int(round((MAX_RECORDING if duration is None else duration) / DT)) + 1
    samples = np.empty((capacity, len(COLUMNS)))
    robot.log.reserve(capacity + MAX_BRAKE_CYCLES + 1)

    if readout is not None:
        readout.show("zeroing the sensor: do not touch the arm")
    robot.reset()
    robot.log.clear()
    run = _Run(samples, robot.log, duration, keyboard, readout)
    with _interrupt_flag() as interrupted:
        run.interrupted = interrupted
        robot.guide(run.step)
    if readout is not None:
        readout.show(run.line(robot.read_state(), "stopped"))
    error = robot.read_state().error
    if error is not None:
        return Recording(None, "error", error, robot.error_message)
    if run.stopped_by == "interrupt" or run.n == 0:
        return Recording(None, run.stopped_by)
    timing = robot.log.timing(first=run.n)
    demo = demonstration_from_samples(
        samples[: run.n], task=task, source=robot.robot_name, notes=notes,
        meta={**(meta or {}), "stopped_by": run.stopped_by, "timing": timing})
    return Recording(demo, run.stopped_by, timing=timing)


class _Run:
    """The per-cycle part of :func:`record`: :meth:`step` is the guiding loop's callback."""

    def __init__(self, samples: np.ndarray, log: CycleLog, duration: float | None,
                 keyboard: Keyboard | None, readout: Readout | None) -> None:
        self.samples, self.log, self.duration = samples, log, duration
        self.keyboard, self.readout = keyboard, readout
        self.interrupted = [False]
        self.n = 0  # samples recorded
        self.k = 0  # cycles of guiding
        self.recording = duration is not None
        self.t0 = 0.0
        self.stopped_by = "key"
        self.late = 0  # cycles that came more than 1.5 ms after the one before, host clock
        self._wall: float | None = None

    def step(self, s: RobotState) -> bool:
        """Keep this cycle's sample if recording; False to stop guiding."""
        now = time.monotonic()
        self.late += self._wall is not None and now - self._wall > 1.5 * DT
        self._wall = now
        self.k += 1
        if self.interrupted[0]:
            self.stopped_by = "interrupt"
            return False
        keys = self.keyboard.read() if (self.keyboard is not None
                                        and self.k % KEY_POLL_CYCLES == 0) else ""
        if not self.recording:
            if "s" in keys:
                return False
            if "\n" not in keys and "\r" not in keys:
                self.log.clear()  # the log is to hold the recorded cycles only
                self._show(s, "guiding: Enter starts the recording, s quits, Ctrl-C aborts")
                return True
            self.recording, self.late = True, 0
        elif keys and ("s" in keys or "\n" in keys or "\r" in keys):
            return False
        if self.n == 0:
            self.t0 = s.time
        row = self.samples[self.n]
        row[0] = s.time
        row[1:4] = s.p
        row[4:8] = s.q
        row[8:14] = s.wrench
        self.n += 1
        if self.duration is not None and s.time - self.t0 >= self.duration - DT / 2:
            self.stopped_by = "duration"
            return False
        if self.n == len(self.samples):
            self.stopped_by = "limit"
            return False
        self._show(s, "recording: Enter or s stops, Ctrl-C discards")
        return True

    def line(self, s: RobotState, phase: str) -> str:
        """The readout: the recorded time (up to the last sample kept), |F|, TCP speed, late
        cycles."""
        elapsed = self.samples[self.n - 1, 0] - self.t0 if self.n else 0.0
        return (f"{phase}  {elapsed:6.2f} s  |F| {np.linalg.norm(s.wrench[:3]):5.1f} N  "
                f"speed {np.linalg.norm(s.twist[:3]):5.3f} m/s  late cycles {self.late}")

    def _show(self, s: RobotState, phase: str) -> None:
        if self.readout is not None and self.k % READOUT_CYCLES == 0:
            self.readout.show(self.line(s, phase))
