"""The first-order low-pass on the measured wrench before the admittance controller.

The paper does not mention a filter between the F/T sensor and eq. 1, and by default there is
none (:data:`DEFAULT_WRENCH_CUTOFF`). One is available as an explicit controller parameter,
because eq. 1 turns every step of ``F_ext`` into a step of the commanded acceleration
(``dF / M``), which the robot's motion-generator checks read as jerk; ``None`` passes the reading
as the sensor delivers it. ``F_d`` is never filtered: a reference that reproduces sharp force
transients still drives the command.

Discretisation: ``y_k = y_{k-1} + a (x_k - y_{k-1})`` with ``a = 1 - exp(-2 pi f_c dt)``, the
exact zero-order-hold discretisation of ``tau y' + y = x``, ``tau = 1 / (2 pi f_c)``; its step
response after ``n`` samples is ``1 - (1 - a)^n``. The filter starts at its first input (no
start-up transient from zero).

The filter state is one array ``[a, y_0 .. y_5]`` so that the execution loop's compiled cycle can
update it in place (:func:`lowpass_kernel`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_skills.core.kernels import jit

__all__ = ["DEFAULT_WRENCH_CUTOFF", "WrenchLowPass", "lowpass_coefficient", "lowpass_kernel"]

DEFAULT_WRENCH_CUTOFF: float | None = None
"""Cut-off (Hz) of the controller-side wrench low-pass: off by default. The paper drives eq. 1
with the measured ``F_ext`` and names no filter between the sensor and the controller; the
smoothing a 2022 libfranka user had is the robot's own command path (libfranka 0.9's rate limiter
and 100 Hz command low-pass, modelled by the simulated robot), and the sensor's own on-board
filter. A controller-side filter is therefore a choice beyond the paper, offered as this knob
(e.g. 50 Hz, about seven times the admittance's fastest natural frequency in the paper's gain
range) and swept by the report's sensitivity section."""


def lowpass_coefficient(cutoff: float | None, dt: float) -> float:
    """``a = 1 - exp(-2 pi cutoff dt)`` (module docstring); 1 (no filtering) for ``None``."""
    if cutoff is None:
        return 1.0
    if not (math.isfinite(cutoff) and cutoff > 0):
        raise ValueError(f"the wrench cut-off must be positive (Hz) or None, got {cutoff}")
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be positive, got {dt}")
    return 1.0 - math.exp(-2.0 * math.pi * cutoff * dt)


@jit
def lowpass_kernel(state: np.ndarray, x: np.ndarray) -> None:
    """One filter step in place: ``y += a (x - y)`` on ``state = [a, y (6)]``."""
    a = state[0]
    for i in range(6):
        state[1 + i] += a * (x[i] - state[1 + i])


class WrenchLowPass:
    """First-order low-pass on a six-axis wrench (module docstring).

    Parameters
    ----------
    cutoff
        Cut-off frequency in Hz, or ``None`` for no filtering.
    dt
        Sample period in s.
    initial
        The first output (6,): the filter starts settled at this wrench.
    """

    def __init__(self, cutoff: float | None, dt: float, initial: ArrayLike) -> None:
        self.cutoff = cutoff
        self.dt = float(dt)
        self.state = np.empty(7)
        self.state[0] = lowpass_coefficient(cutoff, dt)
        self.reset(initial)

    @property
    def coefficient(self) -> float:
        """The smoothing coefficient ``a``."""
        return float(self.state[0])

    @property
    def output(self) -> NDArray[np.float64]:
        """The filtered wrench (6,), a copy."""
        return self.state[1:].copy()

    def reset(self, initial: ArrayLike) -> None:
        """Restart settled at ``initial`` (6,)."""
        w = np.asarray(initial, dtype=float)
        if w.shape != (6,):
            raise ValueError(f"a wrench has shape (6,), got {w.shape}")
        self.state[1:] = w

    def __call__(self, wrench: ArrayLike) -> NDArray[np.float64]:
        """Filter one sample (6,); returns the new output (a copy)."""
        lowpass_kernel(self.state, np.asarray(wrench, dtype=float))
        return self.output

    def filter(self, wrenches: ArrayLike) -> NDArray[np.float64]:
        """Filter a sequence (T, 6) from the filter's current state; returns (T, 6)."""
        w = np.asarray(wrenches, dtype=float)
        out = np.empty_like(w)
        for k in range(len(w)):
            lowpass_kernel(self.state, w[k])
            out[k] = self.state[1:]
        return out
