"""How well a DMP reproduces its demonstration (the measure behind the paper's Fig. 3 and 4).

:func:`moving_end_demonstration` is the reference case for the fit's end condition
(:mod:`contact_skills.dmp.position`): a demonstration that stops while still moving.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from contact_skills.core.demonstration import Demonstration
from contact_skills.core.spatial import orientation_error
from contact_skills.dmp.contact import ContactDMP

__all__ = ["moving_end_demonstration", "reproduction_errors"]


def moving_end_demonstration(duration: float = 1.0, rate: float = 1000.0) -> Demonstration:
    """``x = cos(2.5 pi t / duration)`` (m) on the x axis, the rest still: it ends at full speed.

    The demonstration recorded until the cut, not until rest: its end velocity is ``2.5 pi /
    duration`` m/s. Used by the tests and ``bench/dmp_fit.py``.
    """
    t = np.arange(round(duration * rate) + 1) / rate
    x = np.cos(2.5 * np.pi * t / duration)
    return Demonstration(
        t=t,
        positions=np.column_stack([x, np.zeros_like(t), np.zeros_like(t)]),
        quaternions=np.tile([1.0, 0.0, 0.0, 0.0], (len(t), 1)),
        wrenches=np.zeros((len(t), 6)),
        task="moving end",
        source="synthetic",
        sample_rate=rate,
    )


def reproduction_errors(dmp: ContactDMP, demo: Demonstration) -> dict[str, float]:
    """RMS errors of the DMP's rollout against the demonstration, at the demonstration's times.

    Position (m, Euclidean), orientation (rad, the paper's eq. 30 error), force (N, Euclidean over
    Fx, Fy, Fz) and torque (Nm, over Mx, My, Mz).
    """
    ref = dmp.rollout(dt=1.0 / demo.sample_rate)
    rt = np.asarray(ref.t, dtype=float) - float(ref.t[0])
    dt_ = demo.t - demo.t[0]

    def at_demo(a: NDArray[np.float64]) -> NDArray[np.float64]:
        a = np.asarray(a, dtype=float)
        return np.column_stack([np.interp(dt_, rt, c) for c in a.T])

    k = np.clip(np.rint(dt_ * demo.sample_rate).astype(int), 0, len(rt) - 1)  # nearest sample
    q = np.asarray(ref.quaternions, dtype=float)[k]
    dp = at_demo(ref.positions) - demo.positions
    dw = at_demo(ref.wrenches) - demo.wrenches

    def rms(e: NDArray[np.float64]) -> float:
        return float(np.sqrt(np.mean(e**2)))

    return {
        "position_rmse": rms(np.linalg.norm(dp, axis=1)),
        "orientation_rmse": rms(orientation_error(q, demo.quaternions)),
        "force_rmse": rms(np.linalg.norm(dw[:, :3], axis=1)),
        "torque_rmse": rms(np.linalg.norm(dw[:, 3:], axis=1)),
    }
