"""The F/T sensor of the paper's cell, a SCHUNK Axia80 (= ATI Axia80-M20), as a signal path.

The simulator knows the true wrench the environment exerts on the tool at every 1 ms read-out.
What the control loop gets is what the sensor makes of it: sampled at the sensor's own rate,
optionally low-passed on board, noisy, limited to its calibrated range and a few cycles late.
:class:`Axia80` holds those settings; :func:`deliver` is the compiled per-cycle step that
:class:`contact_skills.sim.mujoco_panda.SimulatedPanda` runs on them. Its output is
``RobotState.wrench``: everything above ``robot/`` (the admittance loop, its termination, the
judges that read the state) sees the signal the sensor delivers, never the true one.

Sources (``docs/sources.md`` section 4, with confidence marks):

- Internal sample rates 488 / 976 / 1953 / 3906 / 7912 Hz: ATI, "Manual, F/T Sensor, Ethernet
  Axia", document 9620-05-C-Ethernet Axia-02, section 5.3, table 5.5. The power-on rate is the
  last one set (kept in non-volatile memory); no factory value was found. The RDT stream runs
  at up to 7912 Hz, set separately; a stream faster than the sampling repeats samples (section
  5.3.1). Default here: 7912 Hz, the fastest, so that the 1 kHz loop reads a sample that is at
  most one internal period old.
- On-board low-pass: "The power-on default selection is 'no filtering'" (same manual, section
  5.4), hence ``lowpass=None``. Its cut-off depends on the sample rate (table 5.6); neither the
  table's numbers nor the filter's kind could be retrieved. It is modelled as a first-order
  low-pass running at the internal sample rate, with the same discretisation as the controller's
  wrench filter (:func:`contact_skills.control.filters.lowpass_coefficient`): per internal
  sample ``y += a (x - y)``, ``a = 1 - exp(-2 pi f_c / f_s)``, so the step response after ``n``
  internal samples is ``1 - (1 - a)^n``. ``lowpass`` is the cut-off ``f_c`` in Hz; enter the
  table's value for the selected filter when it is known.
- Calibrated range SI-500-20 (calibration 0 of the Axia80-M20): Fx = Fy = 500 N, Fz = 900 N,
  Tx = Ty = Tz = 20 Nm (ATI 9610-05-Ethernet Axia-09, table 4.8 citing table 15.3). The sensor
  flags loads beyond 105 % of the range in status bit 30 and says the reading is then
  inaccurate; how it reads beyond the range is not documented. The model clips each axis at its
  range, on the load the gauges carry (sensor frame, moments about the sensor origin, tool
  weight included, before any load compensation), because that is the load the range is
  specified for; see :func:`saturate`.
- Noise: no per-axis figure was found. A third-party table gives the resolution as 1/10 N and
  1/200 Nm (low confidence); the manual calls unloaded jumps above 0.05 % of full-scale counts
  abnormal (9610-05-Ethernet Axia-09, section 14.5, table 14.5), an upper bound. The default is
  white Gaussian noise of standard deviation 0.1 N and 0.005 Nm per internal sample, the
  resolution figures read as one standard deviation; with the on-board filter on, the delivered
  noise is the filtered one.
- Quantisation: the RDT record carries 32-bit counts, scaled by counts per force and per torque
  read from the sensor (the manual's example: 1,000,000 counts per N, 9610-05 table 8.3). A
  count is far below the noise, so the model does not quantise.
- Latency: no figure was found. Default: one control cycle, for the UDP transfer of an RDT
  record to the control computer, whose 1 kHz loop is not synchronised to the sensor and so uses
  a record in the cycle after it arrives. It comes on top of the simulator's own ordering (the
  reading after cycle ``k`` is the contact force of cycle ``k``). A declared knob, not a
  measurement.

Sampling against the physics: the true wrench is computed once per 1 ms cycle, from MuJoCo's
sensor and the measured pose, and held over the cycle; the internal samples that fall in the
cycle (sample ``n`` at ``n / f_s`` after the reset, counted in integers so that none is lost or
doubled) all see that held value, each with its own noise. Sampling the physics sub-steps
instead would need the load compensation's pose inside the sub-steps, which the robot computes
once per cycle; and with the documented default (no filtering) only the last sample of a cycle
reaches the loop anyway. With a filter on, the filter therefore averages noise, not contact
transients shorter than a cycle.

Random stream: the noise comes from the robot's seeded generator as rows of six standard normals
(one row per internal sample that is used). Without a filter only the last sample of a cycle is
seen, so a cycle uses one row, as the simulated robot always did.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from contact_skills.control.filters import lowpass_coefficient
from contact_skills.core.kernels import jit
from contact_skills.robot.interface import DT

__all__ = ["AXIA80_SAMPLE_RATES", "SI_500_20", "Axia80", "deliver", "saturate", "shift_zero"]

AXIA80_SAMPLE_RATES = (488, 976, 1953, 3906, 7912)
"""Selectable internal sample rates (Hz), ATI 9620-05-C-Ethernet Axia-02 table 5.5."""

SI_500_20 = (500.0, 500.0, 900.0, 20.0, 20.0, 20.0)
"""Calibrated range SI-500-20 of the Axia80-M20 (N, N, N, Nm, Nm, Nm), ATI 9610-05 table 4.8."""

_LOOP_RATE = round(1.0 / DT)  # read-outs per second (1 kHz)

# ---- parameters of one sensor (Axia80.params) ---------------------------------------------------
_P_FS = 0  # internal sample rate (Hz, an integer)
_P_LOOP = 1  # read-out rate (Hz, an integer)
_P_A = 2  # filter coefficient per internal sample; 1: no filtering
_P_FN = 3  # force noise std (N) per internal sample
_P_MN = 4  # moment noise std (Nm) per internal sample
_P_RANGE = 5  # 6 ranges (N, Nm), clip levels of saturate()
_P_LAT = 11  # latency in read-out cycles
_P_N = 12
# ---- state of one sensor (Axia80.new_state) -----------------------------------------------------
_Z_K = 0  # read-outs since priming
_Z_ON = 1  # 0 until the first read-out after a reset (priming)
_Z_HEAD = 2  # ring row written next
_Z_Y = 3  # 6: the sensor's latest sample (the filter output)
_Z_RING = 9  # (latency + 1) x 6 rows: the delay line


@dataclass(frozen=True)
class Axia80:
    """Settings of the sensor's signal path (module docstring for each value's source).

    Parameters
    ----------
    sample_rate
        Internal sample rate (Hz), one of :data:`AXIA80_SAMPLE_RATES`.
    lowpass
        Cut-off (Hz) of the on-board low-pass, below half the sample rate; ``None`` (the sensor's
        power-on default): no filtering.
    noise
        ``(force std N, moment std Nm)`` of the white noise on each internal sample.
    ranges
        Clip level per axis ``(Fx, Fy, Fz, Tx, Ty, Tz)`` (N, Nm) of the gauge-side load;
        ``None``: no saturation.
    latency
        Read-out cycles between a sample and the loop seeing it (an integer >= 0).
    """

    sample_rate: int = 7912
    lowpass: float | None = None
    noise: tuple[float, float] = (0.1, 0.005)
    ranges: Sequence[float] | None = SI_500_20
    latency: int = 1

    def __post_init__(self) -> None:
        if self.sample_rate not in AXIA80_SAMPLE_RATES:
            raise ValueError(f"the Axia80 samples at {AXIA80_SAMPLE_RATES} Hz, "
                             f"got {self.sample_rate}")
        if self.lowpass is not None and not (0.0 < self.lowpass < 0.5 * self.sample_rate):
            raise ValueError(f"the low-pass cut-off must lie in (0, {0.5 * self.sample_rate}) Hz "
                             f"or be None, got {self.lowpass}")
        if len(self.noise) != 2 or not all(math.isfinite(s) and s >= 0 for s in self.noise):
            raise ValueError(f"noise is (force std, moment std) >= 0, got {self.noise}")
        if self.ranges is not None and (len(self.ranges) != 6
                                        or not all(r > 0 for r in self.ranges)):
            raise ValueError(f"ranges are six positive clip levels or None, got {self.ranges}")
        if int(self.latency) != self.latency or self.latency < 0:
            raise ValueError(f"latency is a number of cycles >= 0, got {self.latency}")

    @property
    def coefficient(self) -> float:
        """The filter's ``a`` per internal sample (1 without filtering)."""
        return lowpass_coefficient(self.lowpass, 1.0 / self.sample_rate)

    @property
    def noise_rows_per_cycle(self) -> int:
        """Most noise rows one read-out uses: one without filtering (only the cycle's last
        sample is seen), else every internal sample of the cycle."""
        return 1 if self.lowpass is None else math.ceil(self.sample_rate / _LOOP_RATE)

    def params(self) -> NDArray[np.float64]:
        """The settings as the array :func:`deliver` and :func:`saturate` read."""
        p = np.empty(_P_N)
        p[_P_FS], p[_P_LOOP], p[_P_A] = self.sample_rate, _LOOP_RATE, self.coefficient
        p[_P_FN], p[_P_MN] = self.noise
        p[_P_RANGE : _P_RANGE + 6] = np.inf if self.ranges is None else self.ranges
        p[_P_LAT] = self.latency
        return p

    def new_state(self) -> NDArray[np.float64]:
        """A sensor state that primes itself on its first read-out (a reset)."""
        return np.zeros(_Z_RING + 6 * (int(self.latency) + 1))


@jit
def saturate(v: float, p: np.ndarray, axis: int) -> float:
    """Gauge-side load ``v`` on ``axis`` (0..5) clipped to the sensor's range in ``p``."""
    r = p[_P_RANGE + axis]
    if v > r:
        return r
    if v < -r:
        return -r
    return v


@jit
def deliver(x: np.ndarray, p: np.ndarray, z: np.ndarray, noise: np.ndarray, idx: int,
            out: np.ndarray) -> int:
    """One read-out: the held input wrench ``x`` (6,) through sampling, noise, the on-board
    filter and the delay line; writes what the loop sees into ``out`` (6,).

    ``p`` are :meth:`Axia80.params`, ``z`` the state (:meth:`Axia80.new_state`, updated in place),
    ``noise`` rows of standard normals read from row ``idx`` on. The first read-out after a reset
    primes the sensor: it takes one sample (filter settled at ``x``) and fills the delay line
    with it. Returns the next unused noise row.
    """
    a = p[_P_A]
    fn, mn = p[_P_FN], p[_P_MN]
    priming = z[_Z_ON] == 0.0
    if priming:
        z[_Z_ON] = 1.0
        m = 1
    else:
        k = z[_Z_K]
        fs, loop = p[_P_FS], p[_P_LOOP]
        m = int((k + 1.0) * fs // loop - k * fs // loop)  # internal samples in this cycle
        z[_Z_K] = k + 1.0
    if a == 1.0:  # no filter: only the cycle's last sample reaches the loop
        if m > 0:
            for i in range(6):
                z[_Z_Y + i] = x[i] + (fn if i < 3 else mn) * noise[idx, i]
            idx += 1
    elif priming:  # the filter starts settled
        for i in range(6):
            z[_Z_Y + i] = x[i]
    else:
        for _ in range(m):
            for i in range(6):
                z[_Z_Y + i] += a * (x[i] + (fn if i < 3 else mn) * noise[idx, i] - z[_Z_Y + i])
            idx += 1
    rows = int(p[_P_LAT]) + 1
    head = int(z[_Z_HEAD])
    if priming:  # the delay line holds the first sample
        for r in range(rows):
            for i in range(6):
                z[_Z_RING + 6 * r + i] = z[_Z_Y + i]
    else:
        for i in range(6):
            z[_Z_RING + 6 * head + i] = z[_Z_Y + i]
    oldest = (head + 1) % rows
    for i in range(6):
        out[i] = z[_Z_RING + 6 * oldest + i]
    z[_Z_HEAD] = oldest
    return idx


def shift_zero(z: NDArray[np.float64], out: NDArray[np.float64], old: NDArray[np.float64],
               new: NDArray[np.float64]) -> None:
    """Re-zero a running sensor: the sample, the delay line and the delivered ``out`` move from
    zero offset ``old`` to ``new`` (each adds ``old``, then subtracts ``new``), as if the new
    offset had always been subtracted, so zeroing starts no filter or delay transient."""
    for v in (z[_Z_Y : _Z_Y + 6], *z[_Z_RING:].reshape(-1, 6), out):
        v += old
        v -= new
