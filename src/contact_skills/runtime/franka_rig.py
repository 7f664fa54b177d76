"""A real Franka as a rig: episodes one at a time, each from the arm's start and back.

Every episode begins with a smooth joint move back to the joints the arm had when the rig was
made (the demonstration's start, where the operator put it), which first recovers the robot
from a reflex or a guard stop of the episode before; the sensor is zeroed at rest there and the
DMP rolled out from the measured pose (:meth:`FrankaRig.begin`). The execution is the one the
simulation runs. :meth:`FrankaRig.end` brings the arm to rest and keeps, with the record, the
loop's timing, the robot's error message and what the motion took from the host. There is no
scene to judge a real episode by, so ``success`` is the outcome ``finished``; the verdict says
so.

Ctrl-C (:class:`~contact_skills.core.interruption.Interruption`, entered with the rig) brakes the
running motion to rest at its next cycle (the backend's ``interrupt``): the episode ends as an
``error`` episode with the reason ``interrupted``, complete up to that cycle, and is handed on
like any other; the next :meth:`~FrankaRig.begin`, or leaving the rig, raises
:class:`~contact_skills.core.interruption.InterruptedAtRest`. Pressed during the move back to
the start, the move (smooth, a few seconds) is let finish and the episode does not start. A
second Ctrl-C stops the program as soon as the running motion has ended at rest (the backend's
``abort``), without handing the episode on: raised where it landed, it would cut the brake
short, and the brake started again would step the command back into a reflex.
"""

from __future__ import annotations

from dataclasses import replace
from types import TracebackType
from typing import Any, Self

import numpy as np

from contact_skills.core.interruption import Interruption
from contact_skills.franka.base import INTERRUPTED
from contact_skills.runtime.episode import EpisodeSpec, TrialResult
from contact_skills.runtime.execution import Execution
from contact_skills.runtime.rig import begin_execution

__all__ = ["REAL_VERDICT", "FrankaRig"]

REAL_VERDICT = "judged by completion only: a real episode has no scene to measure"
"""The verdict of every real episode (module docstring)."""

_OPTIONS = frozenset({"wrench_cutoff"})
"""The trial options a real episode takes: the controller's wrench low-pass (default off)."""


class FrankaRig:
    """Episodes on a connected Franka ``robot`` (a
    :class:`~contact_skills.franka.backend.FrankaRobot`), kept under the rig name ``name`` (the
    robot's kind); module docstring. ``interruption``: an entered
    :class:`~contact_skills.core.interruption.Interruption` to check instead of the rig's own
    (a training run's, which also stops between episodes)."""

    in_process = True

    def __init__(self, robot: Any, name: str, *,
                 interruption: Interruption | None = None) -> None:
        self.robot, self.name = robot, str(name)
        self.start_joints = np.array(robot.read_state().joint_pos, dtype=float)
        """Where every episode starts: the joints the arm had when the rig was made."""
        self._own = interruption is None
        self.interruption = (Interruption(robot.interrupt, robot.abort) if interruption is None
                             else interruption)
        self._spec: EpisodeSpec | None = None
        self._execution: Execution | None = None

    def __enter__(self) -> Self:
        if self._own:
            self.interruption.__enter__()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        try:
            if exc_type is None:
                self.interruption.check()  # the last episode was interrupted: say so
        finally:
            if self._own:
                self.interruption.__exit__(exc_type, exc, tb)

    def begin(self, spec: EpisodeSpec) -> Execution:
        unknown = set(spec.options) - _OPTIONS
        if unknown:
            raise ValueError(f"a real episode takes only {sorted(_OPTIONS)} as options, not "
                             f"{sorted(unknown)}")
        if any(spec.offset):
            raise ValueError("a real robot's set-up is where it is: no offset")
        self.interruption.check()
        state = self.robot.reset(self.start_joints)
        reference = spec.dmp.rollout(start=(state.p.copy(), state.q.copy()))
        self._execution = begin_execution(self.robot, reference, spec.task,
                                          spec.source.initial(spec.task),
                                          wrench_cutoff=spec.options.get("wrench_cutoff"))
        self._spec = spec
        self.interruption.check()  # pressed during the move back: the skill does not start
        return self._execution

    def end(self) -> TrialResult:
        if self._spec is None or self._execution is None:
            raise RuntimeError("end() before begin(): no episode is running")
        spec, robot = self._spec, self.robot
        robot.finish()  # a no-op after an error, which ended the motion
        record = self._execution.record(episode=spec.trial)
        if record.outcome is None:
            raise ValueError(f"episode {spec.trial} has not ended: only ended episodes count")
        info = {"timing": robot.log.timing(), "error_message": robot.error_message,
                "interrupted": record.reason == INTERRUPTED,
                "host": robot.host_setup.to_dict()}
        return TrialResult(trial=spec.trial, seed=spec.seed, outcome=record.outcome.value,
                           reason=record.reason, success=record.outcome.value == "finished",
                           info=info, verdict=REAL_VERDICT, record=record,
                           spec=replace(spec, rig=self.name))
