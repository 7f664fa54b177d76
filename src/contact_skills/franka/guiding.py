"""The guiding mode of a real Franka: joint torques that let a person move the arm by hand.

A libfranka torque controller sends the joint torques ``tau`` on top of the robot's own gravity
compensation (libfranka adds it: ``tau_d = tau + g(q)``), so ``tau = 0`` would leave the arm
weightless but undamped: released, it drifts on at the speed the hand left it with. The law
here adds only what guiding needs:

- **Joint damping** ``-D dq`` (:data:`GUIDING_DAMPING`): the released arm comes to rest in a
  fraction of a second, while a hand moving it at a skill's speed feels a few newtons.
- **A weak pull inside the joint limits** (:data:`LIMIT_MARGIN`, :data:`LIMIT_STIFFNESS`,
  :data:`LIMIT_TORQUE`): within a margin of a limit a spring pushes the joint back, so the
  operator feels the limit coming before the robot's own joint-limit reflex stops the arm.
- **A smooth start** (:data:`START_RAMP`): the first torques blend from the robot's desired
  torque when guiding begins (``tau_J_d``, what it was last told) into the law's, so that guiding
  never starts with a torque step (franka-sim, fresh, reports a desired torque of about 1 Nm on a
  joint and refuses a first command of zero with ``controller_torque_discontinuity``: measured).
- **Braking** (:data:`BRAKE_DAMPING`, :data:`BRAKE_RAMP`): to end guiding (the operator stopped
  the recording, a guard tripped, Ctrl-C) the damping rises smoothly to a high value, so the arm
  slows to rest under the hand instead of stopping with a jolt, and the motion then ends at rest.
  The ramp keeps the torque's rate of change far below libfranka's limit (1000 Nm/s).

The law is plain numpy on the measured joints; the backends run it in their 1 kHz loop
(:meth:`~contact_skills.franka.backend.FrankaRobot.guide`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from contact_skills.core.profiles import minimum_jerk
from contact_skills.robot.interface import DT
from contact_skills.robot.models import robot_model

__all__ = [
    "BRAKE_DAMPING",
    "BRAKE_RAMP",
    "GUIDING_DAMPING",
    "LIMIT_MARGIN",
    "LIMIT_STIFFNESS",
    "LIMIT_TORQUE",
    "MAX_BRAKE_CYCLES",
    "REST_SPEED",
    "START_RAMP",
    "GuidingLaw",
]

GUIDING_DAMPING = (3.0, 3.0, 3.0, 3.0, 1.0, 1.0, 0.3)
"""Joint damping while guiding (Nm s/rad). Moving the TCP at 0.2 m/s with the arm stretched to
0.5 m turns joint 1 at 0.4 rad/s against 1.2 Nm, 2.4 N at the hand: light, yet a released arm
stops within about 0.1-0.3 s (its joint inertias over these values). The wrist joints carry
little inertia and get less, so that their time constants stay comparable and a hand on the
tool does not have to twist the wrist against more than a fraction of a newton metre."""

LIMIT_MARGIN = 0.15
"""Distance from a joint's position limit (rad, about 9 deg) inside which the pull acts."""
LIMIT_STIFFNESS = 10.0
"""Stiffness of the pull back from a joint limit (Nm/rad): 1.5 Nm at the limit itself, felt but
easily overcome (the robot's joint-limit reflex is the protection, this is a warning)."""
LIMIT_TORQUE = 2.0
"""Largest torque of the limit pull (Nm)."""

START_RAMP = 0.1
"""Time (s) over which the first torques blend from the robot's desired torque into the law's
(a quintic): 1 Nm of difference then changes by at most 19 Nm/s, far below libfranka's 1000."""

BRAKE_DAMPING = 10.0
"""Factor on :data:`GUIDING_DAMPING` once braking has ramped up: the arm's time constants fall
to tens of milliseconds, yet the torque at 0.4 rad/s (12 Nm on joint 1) is one a hand holds."""
BRAKE_RAMP = 0.2
"""Time (s) over which braking raises the damping, smoothly (a quintic ramp)."""
MAX_BRAKE_CYCLES = 2000
"""Longest braking (cycles, 2 s): the motion then ends at rest or not (a hand still pushing)."""
REST_SPEED = 0.01
"""Joint speed (rad/s) below which every joint counts as at rest, so braking can end."""


@dataclass(frozen=True)
class GuidingLaw:
    """The guiding torque of one robot model (module docstring).

    Parameters
    ----------
    robot
        The robot model's name (:data:`~contact_skills.robot.models.ROBOT_MODELS`), for its
        joint position limits.
    damping
        Joint damping (Nm s/rad), 7 values.
    """

    robot: str
    damping: tuple[float, ...] = GUIDING_DAMPING

    def __post_init__(self) -> None:
        d = np.asarray(self.damping, dtype=float)
        if d.shape != (7,) or not np.all(np.isfinite(d)) or np.any(d <= 0):
            raise ValueError(f"guiding damping needs 7 positive values, got {self.damping!r}")
        robot_model(self.robot)  # an unknown robot fails here, not in the loop

    def torque(self, q: NDArray[np.float64], dq: NDArray[np.float64],
               braking: int | None = None) -> NDArray[np.float64]:
        """The torque (Nm, 7) to command at joints ``q`` moving at ``dq``; ``braking`` is the
        number of cycles since braking began (None: not braking)."""
        lim = robot_model(self.robot)
        d = np.asarray(self.damping)
        if braking is not None:
            d = d * (1.0 + (BRAKE_DAMPING - 1.0) * minimum_jerk(braking * DT / BRAKE_RAMP))
        low = np.asarray(lim.q_min) + LIMIT_MARGIN
        high = np.asarray(lim.q_max) - LIMIT_MARGIN
        pull = LIMIT_STIFFNESS * (np.clip(low - q, 0.0, None) - np.clip(q - high, 0.0, None))
        return -d * dq + np.clip(pull, -LIMIT_TORQUE, LIMIT_TORQUE)

    @staticmethod
    def start_from(tau_d: NDArray[np.float64], tau: NDArray[np.float64],
                   cycles: int) -> NDArray[np.float64]:
        """The torque to command ``cycles`` after guiding began: the law's ``tau`` blended in
        from the robot's desired torque ``tau_d`` at the start, over :data:`START_RAMP`."""
        w = minimum_jerk(cycles * DT / START_RAMP)
        return (1.0 - w) * np.asarray(tau_d, dtype=float) + w * tau

    @staticmethod
    def at_rest(dq: NDArray[np.float64]) -> bool:
        """Whether every joint moves slower than :data:`REST_SPEED`."""
        return bool(np.max(np.abs(dq)) < REST_SPEED)
