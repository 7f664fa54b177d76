"""A Franka Research 3 behind :class:`~contact_skills.robot.interface.Robot`, over pylibfranka.

pylibfranka (libfranka >= 0.20, the FR3's library) offers *active control*: the caller starts a
motion (``start_cartesian_pose_control(ControllerMode.JointImpedance)``) and then, every 1 ms,
reads the robot state (``readOnce``, which blocks until the robot's next state) and writes a
command (``writeOnce(CartesianPose(O_T_EE))``); the last command carries ``motion_finished``.
That is the shape of :class:`~contact_skills.robot.interface.Robot` itself, so one
:meth:`~contact_skills.franka.backend.FrankaRobot.command` is one ``writeOnce`` and one
``readOnce``, driven by the caller's loop (:class:`~contact_skills.runtime.execution.Execution`)
in the caller's thread. (pylibfranka holds the GIL while it blocks, so nothing else in the
process runs meanwhile: the wrench source is polled inside the cycle, never by a thread.)

pylibfranka applies neither the low-pass nor the rate limiter that libfranka 0.9's
``Robot::control`` applies by default: a 5 mm one-cycle jump reaches the robot unchanged (and
trips ``cartesian_motion_generator_velocity_discontinuity``). This backend therefore runs
:class:`~contact_skills.robot.command_path.CommandPath`, the code the simulated robot runs, on
every command, set by ``FrankaConfig.limit_rate`` and ``cutoff_frequency`` (libfranka 0.9.2's
defaults; both off send the pose as it is), with the FR3's rate limits (libfranka >= 0.10's: the
FR3 accelerates less than the Panda, and the Panda's limits let through what it rejects). Even
limited, a held step makes the robot's own joint-space checks of the command (its inverse
kinematics differentiated) trip: the limiter bounds Cartesian, not joint, jerk.

Everything else (frames, load, collision thresholds, errors, wrench, guard, log) is the shared
cycle of :class:`~contact_skills.franka.backend.FrankaRobot`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from contact_skills.franka.backend import FrankaRobot
from contact_skills.franka.base import _seconds

__all__ = ["FR3Robot"]


class FR3Robot(FrankaRobot):
    """A Franka Research 3 over pylibfranka's active Cartesian pose control (module docstring).

    Parameters as :class:`~contact_skills.franka.backend.FrankaRobot`; ``binding`` is the
    ``pylibfranka`` module.
    """

    robot_name = "fr3"
    binding_name = "pylibfranka"
    applies_command_path = True
    _active: Any = None

    def _connect(self) -> Any:
        lib = self._lib
        rt = lib.RealtimeConfig.kEnforce if self.config.realtime else lib.RealtimeConfig.kIgnore
        return lib.Robot(self.config.host, rt)

    def _set_frames(self, NE_T_EE: list[float], EE_T_K: list[float]) -> None:
        self._robot.set_EE(NE_T_EE)
        self._robot.set_K(EE_T_K)

    def _jacobian(self, fs: Any) -> list[float]:
        return self._model.zero_jacobian(fs)

    def _in_reflex(self, fs: Any) -> bool:
        return fs.robot_mode == self._lib.RobotMode.Reflex

    @property
    def _control_errors(self) -> tuple[type[BaseException], ...]:
        return (self._lib.ControlException,)

    def _start_cartesian(self) -> Any:
        self._active = self._robot.start_cartesian_pose_control(
            self._lib.ControllerMode.JointImpedance)
        fs, _ = self._active.readOnce()
        return fs

    def _exchange(self, O_T_EE: list[float], finished: bool) -> tuple[Any, Any] | None:
        cmd = self._lib.CartesianPose(O_T_EE)
        cmd.motion_finished = finished
        self._active.writeOnce(cmd)
        if finished:
            self._active = None
            return None
        return self._active.readOnce()

    def _drop_motion(self) -> None:
        self._active = None  # releases the binding's control object, so a new one may start

    def _joint_motion(self, trajectory: Any) -> None:
        lib = self._lib
        q0: list[np.ndarray] = []
        clock = [0.0]

        def step(fs: Any, period: Any) -> tuple[Any, bool]:
            if not q0:  # from the robot's desired joints, which its checks difference against
                q0.append(np.asarray(fs.q_d, dtype=float))
            else:
                clock[0] += _seconds(period)
            q, last = trajectory(q0[0], clock[0])
            return lib.JointPositions(q), last

        self._run_active(
            self._robot.start_joint_position_control(lib.ControllerMode.JointImpedance), step)

    def _torque_motion(self, step: Callable[[Any, Any], tuple[list[float], bool]]) -> None:
        lib = self._lib

        def command(fs: Any, period: Any) -> tuple[Any, bool]:
            tau, last = step(fs, period)
            return lib.Torques(tau), last

        self._run_active(self._robot.start_torque_control(), command)

    @staticmethod
    def _run_active(control: Any, step: Callable[[Any, Any], tuple[Any, bool]]) -> None:
        """pylibfranka's active control loop: read a state, write ``step``'s command for it,
        until the command marked last (``motion_finished``) is written."""
        try:
            fs, period = control.readOnce()
            while True:
                cmd, last = step(fs, period)
                cmd.motion_finished = last
                control.writeOnce(cmd)
                if last:
                    return
                fs, period = control.readOnce()
        finally:
            del control  # a new motion can start only once the old control object is gone
