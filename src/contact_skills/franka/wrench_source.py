"""Where a real robot's wrench comes from: a flange F/T sensor over RDT, or the robot's estimate.

A backend asks its :class:`WrenchSource` once per 1 kHz cycle for the wrench the *environment*
exerts on the tool, in the TCP frame with moments about the TCP (the convention of
:mod:`contact_skills.robot.interface`). Two sources:

:class:`RDTWrench`
    An ATI Axia80 / Net F/T on the flange, through :class:`~contact_skills.franka.rdt.RDTClient`
    polled without blocking inside the loop (a Python thread beside pylibfranka's loop would
    starve: it holds the GIL while it waits for the robot). The sensor measures in its own frame
    ``S``; the reading is moved to the TCP with the fixed pose of the TCP in ``S``.
:class:`RobotWrench`
    libfranka's ``O_F_ext_hat_K``, the robot's estimate from its joint torque sensors, in the
    base frame about the stiffness frame ``K`` (the backends put ``K`` at the TCP). libfranka
    reports the wrench the robot exerts on its surroundings, the opposite of the force on the
    tool (pulling the end effector along +z reads a negative z force: libfranka issue #26), so
    the source negates it. It is known to read 1.4-1.7 N with no load and to change with the
    pose (franka_ros issue #404); :meth:`~WrenchSource.zero` at the start pose removes the
    offset there, and a calibration (:mod:`~contact_skills.franka.wrench_calibration`) its
    change with the tool's orientation along a motion.

Both are zeroed at rest, before a motion (:meth:`WrenchSource.zero`): the reading then is the
tool's own weight plus the sensor's offset, and what remains is the environment's wrench (up to
the weight's change with orientation, small over one skill).
"""

from __future__ import annotations

import abc
import time
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_skills.core.kernels import qconj, qrotate
from contact_skills.core.spatial import quat_to_matrix
from contact_skills.franka.rdt import RDTClient, RDTError

if TYPE_CHECKING:
    from contact_skills.franka.wrench_calibration import WrenchBias

__all__ = ["RDTWrench", "RobotWrench", "WrenchSource", "WrenchSourceError", "robot_wrench_in_tcp",
           "shift_wrench"]


class WrenchSourceError(RuntimeError):
    """The wrench can no longer be trusted; the motion must stop."""


def shift_wrench(w: ArrayLike, r: ArrayLike, R: ArrayLike) -> NDArray[np.float64]:
    """A wrench ``w`` (6,) measured in frame S about S's origin, expressed in frame T about T's
    origin, for T at position ``r`` with rotation ``R`` (3, 3) in S.

    ``f_T = R^T f_S`` and ``m_T = R^T (m_S - r x f_S)``: the moment about the new point gains the
    lever arm of the force.
    """
    w = np.asarray(w, dtype=float)
    R = np.asarray(R, dtype=float)
    f, m = w[:3], w[3:]
    return np.concatenate([R.T @ f, R.T @ (m - np.cross(r, f))])


class WrenchSource(abc.ABC):
    """The wrench of one cycle, for a libfranka backend (module docstring).

    Call order: :meth:`zero` at rest outside a motion; :meth:`begin` when a motion starts;
    :meth:`read` every cycle of it; :meth:`end` when it stops; :meth:`close` at the end.
    """

    name: str = "wrench"

    @abc.abstractmethod
    def zero(self, fs: Any, q_O_TCP: NDArray[np.float64]) -> None:
        """Take the current reading as the zero (robot at rest, out of contact). ``fs`` is the
        binding's robot state, ``q_O_TCP`` the measured TCP orientation (w, x, y, z)."""

    def begin(self) -> None:  # noqa: B027 (an optional hook: no-op unless overridden)
        """A motion starts: the cycles that follow call :meth:`read`."""

    @abc.abstractmethod
    def read(self, fs: Any, q_O_TCP: NDArray[np.float64]) -> NDArray[np.float64]:
        """This cycle's wrench on the tool, TCP frame (6,). Never blocks.

        Raises
        ------
        WrenchSourceError
            When the reading cannot be trusted (the motion must stop).
        """

    def end(self) -> None:  # noqa: B027 (an optional hook: no-op unless overridden)
        """The motion ended."""

    def close(self) -> None:  # noqa: B027 (an optional hook: no-op unless overridden)
        """Release what the source holds."""


def robot_wrench_in_tcp(O_F_ext_hat_K: ArrayLike, q_O_TCP: NDArray[np.float64],
                        ) -> NDArray[np.float64]:
    """The wrench on the tool in the TCP frame (6,) from libfranka's ``O_F_ext_hat_K`` (base
    frame, the wrench the robot exerts, about ``K`` = the TCP), for TCP orientation ``q_O_TCP``."""
    w = -np.asarray(O_F_ext_hat_K, dtype=np.float64)
    q_TCP_O = qconj(q_O_TCP)
    return np.concatenate([qrotate(q_TCP_O, w[:3]), qrotate(q_TCP_O, w[3:])])


class RobotWrench(WrenchSource):
    """``-O_F_ext_hat_K`` rotated into the TCP frame, less its pose-dependent bias (if
    calibrated), less what remains of it at :meth:`zero`.

    Parameters
    ----------
    bias
        The estimate's bias as a function of the TCP orientation
        (:class:`~contact_skills.franka.wrench_calibration.WrenchBias`, from ``contact-skills robot
        calibrate``); None: only the zero at the start pose is removed. With a bias, the zero
        removes the offset the bias model leaves at the start pose (the estimate's offset drifts
        with the arm's temperature between calibrations) and the model removes the change along
        the motion.
    """

    name = "robot"

    def __init__(self, bias: WrenchBias | None = None) -> None:
        self.bias = bias
        self._zero = np.zeros(6)

    def _corrected(self, fs: Any, q_O_TCP: NDArray[np.float64]) -> NDArray[np.float64]:
        w = robot_wrench_in_tcp(fs.O_F_ext_hat_K, q_O_TCP)
        if self.bias is not None:
            w -= self.bias.predict(q_O_TCP)
        return w

    def zero(self, fs: Any, q_O_TCP: NDArray[np.float64]) -> None:
        self._zero = self._corrected(fs, q_O_TCP)

    def read(self, fs: Any, q_O_TCP: NDArray[np.float64]) -> NDArray[np.float64]:
        return self._corrected(fs, q_O_TCP) - self._zero


class RDTWrench(WrenchSource):
    """A flange F/T sensor over RDT (:class:`~contact_skills.franka.rdt.RDTClient`).

    Parameters
    ----------
    client
        The sensor's client (not yet streaming).
    tcp_pos, tcp_quat
        The TCP's pose in the sensor's measuring frame S.
    first_sample_timeout
        How long :meth:`zero` waits for the first record (s).

    The stream runs only while a motion does (:meth:`begin` to :meth:`end`): left streaming
    between motions, datagrams would pile up in the socket until the kernel drops them, and the
    next motion would start on a sequence gap. :meth:`zero` streams briefly to take the zero. A
    cycle with no new record holds the last wrench (the sensor's rate and the robot's are not
    locked); the client's staleness limit bounds how long.
    """

    name = "netft"

    def __init__(self, client: RDTClient, tcp_pos: ArrayLike = (0.0, 0.0, 0.0),
                 tcp_quat: ArrayLike = (1.0, 0.0, 0.0, 0.0), *,
                 first_sample_timeout: float = 0.5) -> None:
        self.client = client
        self._r = np.asarray(tcp_pos, dtype=float).reshape(3)
        self._R = quat_to_matrix(np.asarray(tcp_quat, dtype=float).reshape(4))
        self.first_sample_timeout = float(first_sample_timeout)
        self._bias = np.zeros(6)
        self._last = np.zeros(6)

    def _in_tcp(self, w: NDArray[np.float64]) -> NDArray[np.float64]:
        return shift_wrench(w, self._r, self._R)

    def zero(self, fs: Any, q_O_TCP: NDArray[np.float64]) -> None:
        c = self.client
        c.start()
        deadline = time.monotonic() + self.first_sample_timeout
        try:
            while (sample := self._poll()) is None:
                if time.monotonic() > deadline:
                    raise WrenchSourceError(
                        f"no RDT record from {c.address[0]}:{c.address[1]} within "
                        f"{self.first_sample_timeout} s: is the sensor on and streaming?")
                time.sleep(2e-4)
        finally:
            c.stop()
        self._bias = self._in_tcp(sample)
        self._last = np.zeros(6)

    def begin(self) -> None:
        self.client.start()

    def read(self, fs: Any, q_O_TCP: NDArray[np.float64]) -> NDArray[np.float64]:
        sample = self._poll()
        if sample is not None:
            self._last = self._in_tcp(sample) - self._bias
        return self._last

    def end(self) -> None:
        try:
            self.client.stop()
        except RDTError:
            pass  # the motion is over either way; a sensor that cannot be reached is not streaming

    def close(self) -> None:
        self.client.close()

    def _poll(self) -> NDArray[np.float64] | None:
        try:
            s = self.client.poll()
        except RDTError as e:
            raise WrenchSourceError(str(e)) from e
        return None if s is None else s.wrench
