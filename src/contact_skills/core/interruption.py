"""Ctrl-C as a request to stop at the next safe point, not as an exception wherever it lands.

Python raises ``KeyboardInterrupt`` at whatever bytecode runs when SIGINT arrives. On a real
robot that can be between a command and the state it answers, in the middle of the brake to
rest, or halfway through a learner's update: the arm would be left to libfranka's own stop
(``communication_constraints_violation`` after 20 lost cycles) and the episode, the replay buffer
or the store half written. :class:`Interruption` therefore turns the first Ctrl-C into a
request: its handler sets :attr:`Interruption.requested` and calls ``on_request`` (e.g.
:meth:`~contact_skills.franka.backend.FrankaRobot.interrupt`, which brakes the running
motion to rest at its next cycle and ends it with the error ``interrupted``), and the program
raises :class:`InterruptedAtRest` itself at the points it chooses (:meth:`Interruption.check`),
where everything it owns is consistent.

A second Ctrl-C is for an operator who will not wait: it stops the program without saving more.
Raised wherever it lands it would be as unsafe as the first: between a command and its state,
or in the middle of the brake the first one started, where a restarted brake steps the command
back and the robot refuses the jump (a reflex). So ``on_repeat`` (e.g.
:meth:`~contact_skills.franka.backend.FrankaRobot.abort`) is asked first: while a motion
runs it takes the stop over and raises ``KeyboardInterrupt`` itself once the motion has ended
at rest; otherwise (the arm already at rest) the handler raises at once.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from types import FrameType, TracebackType
from typing import Any, Self

__all__ = ["InterruptedAtRest", "Interruption"]


class InterruptedAtRest(KeyboardInterrupt):
    """Ctrl-C, raised where the program's state is consistent (the arm at rest, the episode
    stored, the learner between updates): whoever catches it may save what it has (a training
    run writes its last checkpoint) before it stops."""


class Interruption:
    """While entered, SIGINT requests a stop instead of raising (module docstring).

    Parameters
    ----------
    on_request
        Called by the first Ctrl-C, from the signal handler (so it must only set a flag).
    on_repeat
        Called by a second Ctrl-C, from the signal handler: True if it will raise
        ``KeyboardInterrupt`` itself at a safe point (a motion runs), False to have the handler
        raise it at once.

    Outside the main thread (where Python cannot install a signal handler) it does nothing and
    Ctrl-C keeps its default behaviour.
    """

    def __init__(self, on_request: Callable[[], None] | None = None,
                 on_repeat: Callable[[], bool] | None = None) -> None:
        self.on_request = on_request
        self.on_repeat = on_repeat
        self.requested = False
        """Whether Ctrl-C was pressed since the context was entered."""
        self._previous: Any = None
        self._installed = False

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.requested:
            if self.on_repeat is not None and self.on_repeat():
                return
            raise KeyboardInterrupt
        self.requested = True
        if self.on_request is not None:
            self.on_request()

    def check(self) -> None:
        """Raise :class:`InterruptedAtRest` if Ctrl-C was pressed: call it where stopping is
        safe."""
        if self.requested:
            raise InterruptedAtRest("interrupted (Ctrl-C)")

    def __enter__(self) -> Self:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
            self._installed = True
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self._installed:
            signal.signal(signal.SIGINT, self._previous)
            self._installed = False
