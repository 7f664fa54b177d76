"""A synthetic peg-in-hole demonstration for tests, benchmarks and ``contact-skills example``.

:func:`synthetic_demonstration` returns a smooth, plausible hand-guided peg insertion: rest,
approach above the hole (with a small tilt), descend, touch the chamfer (a stiff contact: a sharp
force transient that overshoots and rings down), press the peg in, release and retract straight up
to the start height. Positions and orientations are C3-smooth (septic smooth-step segments, zero
velocity, acceleration and jerk at the segment ends); the wrench carries the contact transient and
seeded sensor noise. The continuous-time signals do not depend on ``rate`` (only the sampling and
the noise do), so a 100 Hz and a 1 kHz demonstration with the same seed describe the same motion.

The seed varies the hole position, the tilt, the contact stiffness, the pressing force and the
noise.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq

from contact_skills.core.demonstration import Demonstration
from contact_skills.core.spatial import quat_exp, quat_mul

__all__ = ["synthetic_demonstration"]

_TOOL_DOWN = np.array([0.0, 1.0, 0.0, 0.0])  # TCP z-axis pointing down: pi about base x


def _smoothstep(s: NDArray[np.float64]) -> NDArray[np.float64]:
    """Septic smooth step on [0, 1]: zero velocity, acceleration and jerk at both ends."""
    s = np.clip(s, 0.0, 1.0)
    return s**4 * (35.0 - 84.0 * s + 70.0 * s**2 - 20.0 * s**3)


def _segment(t: NDArray[np.float64], t0: float, t1: float) -> NDArray[np.float64]:
    return _smoothstep((t - t0) / (t1 - t0))


def synthetic_demonstration(
    duration: float = 20.0, rate: float = 1000.0, seed: int = 0
) -> Demonstration:
    """A deterministic, peg-like contact demonstration.

    Parameters
    ----------
    duration
        Length in s; the phases (rest, approach, descend, contact, press, retract, rest) are laid
        out as fixed fractions of it. At least 1 s.
    rate
        Sample rate in Hz; samples at ``t = k / rate`` for ``k = 0 .. round(duration * rate)``.
    seed
        Seeds every random choice (hole position, tilt, contact stiffness, force, noise).

    Returns
    -------
    Demonstration
        ``task="peg_in_hole"``, ``source="synthetic"``; ``meta`` holds the contact time
        ``t_contact`` (s), the hole position and the seed.
    """
    if not duration >= 1.0:
        raise ValueError(f"duration must be at least 1 s, got {duration}")
    if not rate > 0.0:
        raise ValueError(f"rate must be positive, got {rate}")
    rng = np.random.default_rng(seed)
    # Scene and operator variation, drawn in a fixed order so that they do not depend on the rate.
    start = np.array([0.45, 0.0, 0.30])
    hole = np.array([0.55, 0.10, 0.20]) + rng.uniform(-0.01, 0.01, 3) * np.array([1.0, 1.0, 0.2])
    depth = 0.02  # insertion depth below the hole's top
    tilt = np.deg2rad(rng.uniform(2.0, 4.0)) * np.array([0.3, 1.0, 0.0])  # rotvec, mostly about y
    final_tilt = 0.4 * tilt + np.deg2rad(np.array([0.0, 0.0, rng.uniform(1.0, 2.0)]))
    stiffness_hz = rng.uniform(12.0, 18.0)  # ringing frequency of the stiff contact
    zeta = rng.uniform(0.15, 0.25)  # its damping ratio: 45-60 % overshoot
    press = rng.uniform(12.0, 18.0)  # steady pressing force, N
    friction = rng.uniform(0.05, 0.12)  # lateral force per unit normal force
    lever = rng.uniform(0.005, 0.015)  # contact point offset from the TCP, m

    n = round(duration * rate) + 1
    t = np.arange(n) / rate
    d = duration / 20.0  # the layout below is in units of a 20 s demonstration

    # Approach above the hole (x, y) while lowering a little, then descend into the hole, then
    # retract.
    s_xy = _segment(t, 1.0 * d, 6.0 * d)
    s_down = _segment(t, 5.0 * d, 12.5 * d)
    s_up = _segment(t, 15.0 * d, 19.0 * d)
    bottom = hole[2] - depth
    positions = np.empty((n, 3))
    positions[:, :2] = start[:2] + (hole[:2] - start[:2]) * s_xy[:, None]
    positions[:, 2] = start[2] + (bottom - start[2]) * s_down + (start[2] - bottom) * s_up

    # Contact when the descending peg reaches the top of the hole (the chamfer).
    def height(tc: float) -> float:
        s = _smoothstep(np.array((tc - 5.0 * d) / (7.5 * d)))
        return float(start[2] + (bottom - start[2]) * s - hole[2])

    t_contact = brentq(height, 5.0 * d, 12.5 * d, xtol=1e-12)
    t_release = 15.0 * d

    # Orientation: tilt during the approach, settle to a smaller final tilt during the insertion.
    s_tilt = _segment(t, 1.5 * d, 6.0 * d)
    s_settle = _segment(t, 8.0 * d, 14.0 * d)
    rotvec = tilt * (s_tilt - s_settle)[:, None] + final_tilt * s_settle[:, None]
    quaternions = quat_mul(quat_exp(0.5 * rotvec), _TOOL_DOWN)

    # Normal force: an under-damped step response at contact (stiff contact, overshoot and ringing),
    # held while pressing, released smoothly before the retraction.
    wn = 2.0 * np.pi * stiffness_hz
    wd = wn * np.sqrt(1.0 - zeta**2)
    tau_c = np.maximum(t - t_contact, 0.0)
    step = 1.0 - np.exp(-zeta * wn * tau_c) * (
        np.cos(wd * tau_c) + zeta * wn / wd * np.sin(wd * tau_c)
    )
    release = 1.0 - _segment(t, t_release - 0.5 * d, t_release + 0.25 * d)
    fz = press * step * release * (1.0 + 0.05 * np.sin(2.0 * np.pi * 0.3 * tau_c))
    wrenches = np.empty((n, 6))
    wrenches[:, 2] = fz  # the part pushes back on the tool: +z in the (downward-pointing) TCP frame
    wrenches[:, 0] = friction * fz * np.cos(0.7 * tau_c)
    wrenches[:, 1] = 0.5 * friction * fz * np.sin(0.5 * tau_c)
    wrenches[:, 3] = -lever * wrenches[:, 1] + lever * 0.2 * fz
    wrenches[:, 4] = lever * wrenches[:, 0] - lever * 0.1 * fz
    wrenches[:, 5] = 0.02 * lever * fz
    # F/T sensor noise (Axia80-like resolution).
    wrenches += rng.normal(0.0, 1.0, (n, 6)) * np.array([0.02, 0.02, 0.03, 0.001, 0.001, 0.001])

    return Demonstration(
        t=t,
        positions=positions,
        quaternions=quaternions,
        wrenches=wrenches,
        task="peg_in_hole",
        source="synthetic",
        sample_rate=float(rate),
        notes="synthetic peg-in-hole: approach, descend, stiff contact, press, retract",
        meta={"t_contact": float(t_contact), "hole": hole.tolist(), "seed": int(seed)},
    )
