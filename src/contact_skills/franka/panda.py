"""A Franka Emika Panda behind :class:`~contact_skills.robot.interface.Robot`, over panda-python.

The Panda (FER, the paper's robot) needs libfranka < 0.10. panda-python ships libfranka 0.9.2
with Python bindings, ``panda_py.libfranka``. What they offer for a 1 kHz Cartesian pose loop
driven from Python, and how it differs from the FR3's pylibfranka:

- **A callback loop, not read/write.** libfranka 0.9 has no active control (``readOnce`` /
  ``writeOnce`` came in 0.10). ``Robot.control_cartesian_pose(callback, controller_mode,
  limit_rate, cutoff_frequency)`` runs libfranka's own 1 kHz loop and calls the Python
  ``callback(state, period)`` every cycle for the ``CartesianPose`` to send; it returns when a
  command carries ``motion_finished`` and raises when the robot stops the motion. So the loop is
  driven from Python, but by inversion of control. :class:`PandaRobot` keeps the pull interface
  of :class:`~contact_skills.robot.interface.Robot` by running that loop in a worker thread that
  hands each state to the caller and waits for the caller's command (:class:`CallbackBridge`):
  one :meth:`~contact_skills.franka.backend.FrankaRobot.command` is one callback, in lock
  step, so the caller's controller still has the cycle's millisecond (less two thread
  hand-overs, tens of microseconds).
- **libfranka applies the command path.** ``control_cartesian_pose`` runs libfranka 0.9.2's
  low-pass and rate limiter itself (with the Panda's limits), with ``FrankaConfig.limit_rate``
  and ``cutoff_frequency`` passed through, so the backend does not run
  :class:`~contact_skills.robot.command_path.CommandPath` (the simulation's copy of the same
  code) a second time; the state's commanded pose is the robot's ``O_T_EE_c``.
- **Errors are ``RuntimeError``.** The bindings register no ``ControlException``; libfranka's
  message (``Move command aborted: motion aborted by reflex! ["..."]``) is the same and maps to
  the same names.
- Setters are spelt ``set_ee`` / ``set_k``, enums ``kJointImpedance`` / ``kReflex``, and the
  Jacobian takes a frame (``Frame.kEndEffector``).
- **Hand-guiding** runs libfranka's torque callback loop (``Robot.control(callback,
  limit_rate, cutoff_frequency)``, the torque-only overload) in the caller's thread: each
  callback is one cycle of :meth:`~contact_skills.franka.backend.FrankaRobot.guide`.
  panda-python's own ``Panda.teaching_mode(active, damping)`` would guide the arm too, but
  through its own ``Panda`` connection and a controller loop in C++, out of this backend's
  cycle: the 1 kHz samples, the guard and the F/T polling a recording needs would not run in
  it.

It cannot be tested against franka-sim, which speaks the FR3's protocol only (libfranka 0.9.2
refuses its state: "incorrect object size"); ``tests/test_franka_panda.py`` tests it at the
bindings boundary, against a stand-in of ``panda_py.libfranka`` with the same calls.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from contact_skills.franka.backend import FrankaRobot
from contact_skills.franka.base import _seconds

__all__ = ["CallbackBridge", "PandaRobot"]

_HANDOVER_TIMEOUT = 1.0
"""Longest wait (s) for the other side of the bridge: libfranka ends a motion whose commands
stop long before (communication constraints), so a longer wait means the loop is gone."""


class CallbackBridge:
    """Runs a callback-driven control loop in a worker thread, one cycle per :meth:`step`.

    ``run(callback)`` is the blocking loop (libfranka's ``Robot::control``): it calls
    ``callback(state, period)`` every cycle for the command. The bridge's callback hands the
    state to the caller and waits for the caller's command. The state object is read only while
    its callback is waiting (the binding may reuse it afterwards).
    """

    def __init__(self, run: Callable[[Callable[[Any, Any], Any]], None]) -> None:
        self._state_ready = threading.Semaphore(0)
        self._command_ready = threading.Semaphore(0)
        self._got: tuple[Any, Any] | None = None
        self._command: Any = None
        self._ended = False
        self.error: BaseException | None = None
        """What the loop raised, if it did."""
        self._thread = threading.Thread(target=self._run, args=(run,), name="libfranka-control",
                                        daemon=True)
        self._thread.start()

    def _callback(self, state: Any, period: Any) -> Any:
        self._got = (state, period)
        self._state_ready.release()
        if not self._command_ready.acquire(timeout=_HANDOVER_TIMEOUT):
            raise RuntimeError("libfranka: the caller sent no command in time")
        return self._command

    def _run(self, run: Callable[[Callable[[Any, Any], Any]], None]) -> None:
        try:
            run(self._callback)
        except BaseException as e:  # handed to the caller's thread
            self.error = e
        finally:
            self._ended = True
            self._state_ready.release()

    def first(self) -> tuple[Any, Any]:
        """The motion's first ``(state, period)``."""
        return self._wait()

    def step(self, command: Any, finished: bool) -> tuple[Any, Any] | None:
        """Answer the waiting callback with ``command``; the next ``(state, period)``, or None
        once ``finished`` and the loop has returned."""
        self._command = command
        self._command_ready.release()
        if finished:
            self._thread.join(timeout=_HANDOVER_TIMEOUT)
            if self.error is not None:
                raise self.error
            return None
        return self._wait()

    def _wait(self) -> tuple[Any, Any]:
        if not self._state_ready.acquire(timeout=_HANDOVER_TIMEOUT):
            raise RuntimeError("libfranka: the control loop sent no state in time")
        if self._ended:
            self._thread.join(timeout=_HANDOVER_TIMEOUT)
            raise self.error if self.error is not None else RuntimeError(
                "libfranka: the control loop ended before the motion was finished")
        assert self._got is not None
        return self._got


class PandaRobot(FrankaRobot):
    """A Franka Emika Panda over panda-python's libfranka 0.9.2 (module docstring).

    Parameters as :class:`~contact_skills.franka.backend.FrankaRobot`; ``binding`` is the
    ``panda_py.libfranka`` module.
    """

    robot_name = "panda"
    binding_name = "panda_py.libfranka"
    applies_command_path = False
    _bridge: CallbackBridge | None = None

    def _connect(self) -> Any:
        lib = self._lib
        rt = lib.RealtimeConfig.kEnforce if self.config.realtime else lib.RealtimeConfig.kIgnore
        return lib.Robot(self.config.host, rt)

    def _set_frames(self, NE_T_EE: list[float], EE_T_K: list[float]) -> None:
        self._robot.set_ee(NE_T_EE)
        self._robot.set_k(EE_T_K)

    def _jacobian(self, fs: Any) -> list[float]:
        return self._model.zero_jacobian(self._lib.Frame.kEndEffector, fs)

    def _in_reflex(self, fs: Any) -> bool:
        return fs.robot_mode == self._lib.RobotMode.kReflex

    @property
    def _control_errors(self) -> tuple[type[BaseException], ...]:
        return (RuntimeError,)

    def _start_cartesian(self) -> Any:
        lib, cfg = self._lib, self.config

        def run(callback: Callable[[Any, Any], Any]) -> None:
            self._robot.control_cartesian_pose(callback, lib.ControllerMode.kJointImpedance,
                                               cfg.limit_rate, cfg.cutoff_frequency)

        self._bridge = CallbackBridge(run)
        fs, _ = self._bridge.first()
        return fs

    def _exchange(self, O_T_EE: list[float], finished: bool) -> tuple[Any, Any] | None:
        cmd = self._lib.CartesianPose(O_T_EE)
        cmd.motion_finished = finished
        assert self._bridge is not None
        got = self._bridge.step(cmd, finished)
        if finished:
            self._bridge = None
        return got

    def _drop_motion(self) -> None:
        self._bridge = None

    def _joint_motion(self, trajectory: Any) -> None:
        lib = self._lib
        clock = {"t": None, "q0": None}

        def callback(fs: Any, period: Any) -> Any:
            if clock["t"] is None:
                # from the desired joints, which the robot's checks difference against
                clock["t"], clock["q0"] = 0.0, np.asarray(fs.q_d, dtype=float)
            else:
                clock["t"] += _seconds(period)
            q, last = trajectory(clock["q0"], clock["t"])
            cmd = lib.JointPositions(q)
            cmd.motion_finished = last
            return cmd

        self._robot.control_joint_position(callback, lib.ControllerMode.kJointImpedance,
                                           self.config.limit_rate, self.config.cutoff_frequency)

    def _torque_motion(self, step: Callable[[Any, Any], tuple[list[float], bool]]) -> None:
        lib = self._lib

        def callback(fs: Any, period: Any) -> Any:
            tau, last = step(fs, period)
            cmd = lib.Torques(tau)
            cmd.motion_finished = last
            return cmd

        # libfranka's own loop, in this thread: nothing here needs the pull interface, so no
        # bridge; libfranka 0.9.2 rate-limits and low-pass filters the torques as configured
        self._robot.control(callback, self.config.limit_rate, self.config.cutoff_frequency)
