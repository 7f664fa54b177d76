"""The robot boundary: a Cartesian pose interface shaped like libfranka's.

Everything above ``robot/`` (DMPs, admittance control, RL, experiments) talks to a :class:`Robot`
and nothing else, so the simulated Panda and a future real-robot binding are interchangeable
(the design of record is ``docs/architecture.md``). This module imports no MuJoCo; it defines the
control period :data:`DT` that the rest of ``robot/`` imports.

The cycle, as with ``franka::Robot::control`` and a ``CartesianPose`` callback at 1 kHz::

    robot.reset()
    state = robot.read_state()          # measured at the start of cycle k
    while ...:
        p_c, q_c = controller(state)    # commanded TCP pose for cycle k
        robot.command(p_c, q_c)         # robot runs cycle k (1 ms) and is now at cycle k + 1
        state = robot.read_state()
        if state.error is not None:     # libfranka would throw a ControlException
            break

Units and frames (see :mod:`contact_skills.core.spatial` for the conventions)
-------------------------------------------------------------------------
- Poses are of the tool centre point ``TCP`` in the robot base frame ``O``: position ``p`` (m),
  unit quaternion ``q`` scalar first ``(w, x, y, z)``. libfranka's ``O_T_EE`` with ``EE = TCP``.
- The wrench ``(Fx, Fy, Fz, Mx, My, Mz)`` (N, Nm) is what the *environment* exerts on the tool,
  measured by the flange F/T sensor, zeroed for the tool's own weight, expressed in the TCP frame
  with the moments taken about the TCP point. Pressing the tool down on a table gives a force
  pointing up in ``O``, rotated into the TCP frame (for a TCP whose z points down, ``Fz < 0``).
- Joint positions (rad) and velocities (rad/s) are measured; ``q_d`` are the joint targets the
  robot derived from the commanded pose (its inverse kinematics), as libfranka's ``q_d``.
- ``error`` is ``None`` or the name of a libfranka error (``franka::Errors`` field name, e.g.
  ``"cartesian_motion_generator_joint_acceleration_discontinuity"``). Once set, the robot holds
  its position and ignores commands until :meth:`Robot.reset` (or ``recover``).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field, fields

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["DT", "Robot", "RobotState"]

DT = 1e-3
"""Control period of the Cartesian pose interface (s), 1 kHz as the Franka FCI."""


def _z(n: int) -> NDArray[np.float64]:
    return np.zeros(n)


def _unit_quat() -> NDArray[np.float64]:
    return np.array([1.0, 0.0, 0.0, 0.0])


@dataclass
class RobotState:
    """One cycle's measurements (libfranka's ``RobotState``, the fields this project needs).

    Arrays are float64. A :class:`Robot` may update one ``RobotState`` in place every cycle (the
    simulated Panda does, to stay allocation-free); use :meth:`copy` to keep a snapshot.
    """

    p: NDArray[np.float64] = field(default_factory=lambda: _z(3))
    """Measured TCP position in the base frame O (m)."""
    q: NDArray[np.float64] = field(default_factory=_unit_quat)
    """Measured TCP orientation in O, unit quaternion (w, x, y, z)."""
    wrench: NDArray[np.float64] = field(default_factory=lambda: _z(6))
    """F/T reading: environment on tool, TCP frame, moments about the TCP (N, Nm)."""
    joint_pos: NDArray[np.float64] = field(default_factory=lambda: _z(7))
    """Measured joint positions (rad)."""
    joint_vel: NDArray[np.float64] = field(default_factory=lambda: _z(7))
    """Measured joint velocities (rad/s)."""
    q_d: NDArray[np.float64] = field(default_factory=lambda: _z(7))
    """Joint targets from the robot's inverse kinematics of the last command (rad)."""
    p_c: NDArray[np.float64] = field(default_factory=lambda: _z(3))
    """Last commanded TCP position in O (m)."""
    q_c: NDArray[np.float64] = field(default_factory=_unit_quat)
    """Last commanded TCP orientation in O."""
    twist: NDArray[np.float64] = field(default_factory=lambda: _z(6))
    """Measured TCP twist ``(v, w)`` in O: linear velocity of the TCP point (m/s) and angular
    velocity (rad/s), from the measured joint velocities (``J(q) dq``)."""
    time: float = 0.0
    """Robot time since reset (s). It advances by ``dt`` per command, by more on a real robot
    when the host missed cycles (the robot then extrapolated the commands it did not receive)."""
    error: str | None = None
    """None, or the libfranka error name that stopped the robot."""

    def copy(self) -> RobotState:
        """A deep snapshot (arrays copied)."""
        kw = {}
        for f in fields(self):
            v = getattr(self, f.name)
            kw[f.name] = v.copy() if isinstance(v, np.ndarray) else v
        return RobotState(**kw)


class Robot(abc.ABC):
    """A robot behind a Cartesian pose interface at 1 kHz (like libfranka's ``CartesianPose``)."""

    dt: float = DT

    @abc.abstractmethod
    def read_state(self) -> RobotState:
        """The state measured at the start of the current cycle.

        May be the same object every call, updated in place by :meth:`command`.
        """

    @abc.abstractmethod
    def command(self, p: ArrayLike, q: ArrayLike) -> None:
        """Send the commanded TCP pose ``(p, q)`` (base frame O) for this cycle; the robot then
        advances one cycle (``dt``), or more on a real robot whose host missed cycles (see
        ``RobotState.time``). After an error the command is ignored and the robot holds."""

    @abc.abstractmethod
    def reset(self, joint_pos: ArrayLike | None = None) -> RobotState:
        """Start over at rest in joint configuration ``joint_pos`` (default: the robot's rest
        posture), clear any error, zero the F/T sensor, and return the first state."""

    @property
    def error(self) -> str | None:
        """Shortcut for ``read_state().error``."""
        return self.read_state().error
