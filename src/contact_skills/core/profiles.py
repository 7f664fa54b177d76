"""Rest-to-rest time scaling, shared by the simulated teacher's pushes and the robot's joint
moves, start ramps and braking.

The minimum-jerk (quintic) profile ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` goes from 0 to 1
on normalised time ``tau`` in [0, 1] with zero velocity and acceleration at both ends; of all
such profiles it has the least integrated squared jerk (Flash & Hogan 1985, "The coordination
of arm movements", J. Neurosci. 5(7)).

Both functions take a float or an array. A float stays a Python float, without numpy: the
robot's 1 kHz loops call them once a cycle, where ``np.clip`` on a scalar alone costs several
microseconds.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np

__all__ = ["minimum_jerk", "minimum_jerk_rate"]

T = TypeVar("T", float, np.ndarray)


def _clamped(tau: T) -> T:
    """``tau`` clamped to [0, 1]."""
    if isinstance(tau, np.ndarray):
        return np.clip(tau, 0.0, 1.0)
    return min(max(float(tau), 0.0), 1.0)


def minimum_jerk(tau: T) -> T:
    """The minimum-jerk profile ``s(tau)`` (module docstring), ``tau`` clamped to [0, 1]."""
    s = _clamped(tau)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def minimum_jerk_rate(tau: T) -> T:
    """Its derivative ``ds/dtau = 30 tau^2 (1 - tau)^2``, ``tau`` clamped to [0, 1]."""
    s = _clamped(tau)
    return 30.0 * s * s * (1.0 - s) ** 2
