"""Wrench regressed on the phase basis (paper eq. 19, after Abu-Dakka et al. 2015).

``F_d(z) = sum_i psi_i(z) w^F_i``: the demonstrated wrench (T, 6), ``(Fx, Fy, Fz, Mx, My, Mz)`` in
the TCP frame, is itself the target ``F`` of eq. 16, fitted with the same basis and the same banded
solver as the position and orientation forcing terms (:func:`contact_skills.dmp.basis.fit_weights`).
It is a function of the phase only: a change of ``tau`` stretches it in time, a change of goal
leaves it alone, and past the end of the movement, where the phase is held
(:mod:`contact_skills.dmp`), it holds its value at the end.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["regression_target", "rollout"]


def regression_target(wrenches: NDArray[np.float64]) -> NDArray[np.float64]:
    """``F`` of eq. 16 for the wrench channels: the demonstrated wrench (T, 6) itself."""
    return np.asarray(wrenches, dtype=float)


def rollout(psi_w: NDArray[np.float64]) -> NDArray[np.float64]:
    """Desired wrench (T, 6) of eq. 19 from ``sum_i psi_i(z_k) w^F_i`` at the rollout's phases."""
    return np.asarray(psi_w, dtype=float)
