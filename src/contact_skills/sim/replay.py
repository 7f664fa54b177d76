"""A robot that tracks every command exactly and reads a prescribed wrench: the pre-flight check's.

:class:`ReplayRobot` implements :class:`~contact_skills.robot.interface.Robot` without a
simulator: the measured pose of cycle ``k + 1`` is the pose commanded in cycle ``k`` (ideal
tracking, no limits), and the F/T reading of cycle ``k`` is row ``k`` of a given wrench sequence
(its last row once the sequence is used up). Running the execution loop on it turns a reference
and an assumed ``F_ext`` into exactly the commanded poses the loop would send on a robot that
measured that wrench (:func:`contact_skills.runtime.check.commanded_poses`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from contact_skills.robot.interface import DT, Robot, RobotState

__all__ = ["ReplayRobot"]


class ReplayRobot(Robot):
    """Ideal tracking and a replayed wrench (module docstring).

    Parameters
    ----------
    wrenches
        The F/T reading per cycle (T, 6), TCP frame.
    p0, q0
        The pose at reset (base frame).
    dt
        The control period (s).
    """

    def __init__(self, wrenches: ArrayLike, p0: ArrayLike, q0: ArrayLike, dt: float = DT) -> None:
        w = np.asarray(wrenches, dtype=float)
        if w.ndim != 2 or w.shape[1] != 6 or len(w) < 1:
            raise ValueError(f"wrenches must have shape (T, 6), got {w.shape}")
        self.wrenches = w
        self.dt = float(dt)
        self._p0 = np.asarray(p0, dtype=float).reshape(3).copy()
        self._q0 = np.asarray(q0, dtype=float).reshape(4).copy()
        self._state = RobotState()
        self.reset()

    def reset(self, joint_pos: ArrayLike | None = None) -> RobotState:
        """Back to the start pose and the first wrench (``joint_pos`` is ignored: no joints)."""
        self._k = 0
        s = self._state
        s.p[:], s.q[:], s.p_c[:], s.q_c[:] = self._p0, self._q0, self._p0, self._q0
        s.wrench[:] = self.wrenches[0]
        s.time, s.error = 0.0, None
        return s

    def read_state(self) -> RobotState:
        return self._state

    def command(self, p: ArrayLike, q: ArrayLike) -> None:
        s = self._state
        s.p_c[:], s.q_c[:] = p, q
        s.p[:], s.q[:] = s.p_c, s.q_c
        self._k += 1
        s.wrench[:] = self.wrenches[min(self._k, len(self.wrenches) - 1)]
        s.time = self._k * self.dt
