"""The cycle every libfranka backend shares, behind :class:`~contact_skills.robot.interface.Robot`.

:class:`FrankaRobot` owns what does not depend on the binding: the state it reports, the
command path, the start of a motion at the robot's commanded pose, the wrench source and the
guard read every cycle, the errors and their names, finishing at rest, recovery, zeroing, the
cycle log, hand-guiding (:meth:`FrankaRobot.guide`: torque control under
:class:`~contact_skills.franka.guiding.GuidingLaw`), what every motion takes from the host while
it runs (:class:`~contact_skills.franka.host.MotionSection`) and the operator's stops
(:meth:`FrankaRobot.interrupt`, :meth:`FrankaRobot.abort`). A subclass supplies the transport,
how its binding starts a motion, exchanges one command for the next state, ends it, moves the joints
and runs a torque loop: :class:`~.franka_fr3.FR3Robot`
(pylibfranka's active control, the caller's thread) and :class:`~.franka_panda.PandaRobot`
(libfranka 0.9.2's callback loop, in a worker thread in lock step with the caller).

How a motion starts
-------------------
A motion starts lazily, at the first :meth:`FrankaRobot.command` after
:meth:`~FrankaRobot.reset` or :meth:`~FrankaRobot.recover`: once started, the robot expects a
command every millisecond, so it must not start before the caller is ready to send them. Its
first command is the robot's own commanded pose at the start (as libfranka's examples begin),
and the caller's commands are applied relative to it: they are shifted by the offset between
that pose and the pose the caller last read, the robot's tracking error at rest (micrometres;
more than 1 mm or 0.01 rad stops with ``cartesian_position_motion_generator_start_pose_invalid``).
Without it the first command would jump by that error, which at 1 kHz is already an acceleration
the FR3 refuses. :meth:`FrankaRobot.finish` ends a motion at rest; call it (or use the robot as
a context manager) when the loop is done, including after Ctrl-C.
"""

from __future__ import annotations

import abc
import time
from collections.abc import Callable, Iterator
from types import ModuleType, TracebackType
from typing import Any, Self

import numpy as np
from numpy.typing import ArrayLike

from contact_skills.core.kernels import qconj, qexp, qlog, qmul
from contact_skills.core.profiles import minimum_jerk
from contact_skills.franka.base import (
    INTERRUPTED,
    STREAM_ERRORS,
    WRENCH_SOURCE_ERROR,
    CycleLog,
    FrankaConfig,
    RealtimeUnavailable,
    _seconds,
    check_joint_goal,
    column_major,
    error_name,
    flags_set,
    import_binding,
    joint_move_duration,
    pose_of,
)
from contact_skills.franka.guiding import MAX_BRAKE_CYCLES, GuidingLaw
from contact_skills.franka.host import HostSetup, MotionSection, is_loopback
from contact_skills.franka.wrench_source import RobotWrench, WrenchSource, WrenchSourceError
from contact_skills.robot.command_path import CommandPath
from contact_skills.robot.interface import DT, Robot, RobotState
from contact_skills.robot.limits import CARTESIAN_INVALID_FRAME
from contact_skills.robot.lowpass_filter import K_MAX_CUTOFF_FREQUENCY

__all__ = ["CARTESIAN_START_POSE_INVALID", "FrankaRobot"]

_IDENTITY = np.eye(4).ravel().tolist()
_SETTING_READS = 200
"""States read (about 0.2 s) for a setting to show in the robot state before giving up."""
_SETTLE_READS = 2000
_REST_SPEED = 1e-3
"""Joint speed (rad/s) below which the arm counts as at rest, to zero the wrench and start."""
_REST_WINDOW = 10
"""Cycles over which that speed is averaged (:meth:`FrankaRobot._wait_for_rest`)."""
_MAX_ANCHOR_SHIFT = 1e-3
_MAX_ANCHOR_TURN = 1e-2
"""Largest offset (m, rad) between the pose the caller last read and the robot's commanded pose
at the start of a motion that is taken as the robot's tracking error at rest, not a move."""
CARTESIAN_START_POSE_INVALID = "cartesian_position_motion_generator_start_pose_invalid"
_HOLD_CYCLES = 2000
"""Most cycles :meth:`FrankaRobot.finish` spends bringing the arm to rest (2 s)."""
_BRAKE = 0.97
"""Per-cycle decay of the commanded velocity while finishing: a time constant of 33 ms, so
that stopping from 0.1 m/s asks 3 m/s^2 and travels 3.3 mm."""
"""Most cycles :meth:`FR3Robot.finish` holds the last target for the rate limiter to bring the
arm to rest (2 s; the limiter stops from full speed in far less)."""


class FrankaRobot(Robot):
    """A Franka behind the Cartesian pose interface (module docstring); subclasses supply the
    binding's transport.

    Parameters
    ----------
    config
        The robot's address, TCP, load, collision thresholds, command path and guard.
    wrench
        Where the wrench comes from; default the robot's own estimate
        (:class:`~contact_skills.franka.wrench_source.RobotWrench`).
    binding
        The binding module (default: imported; a test may pass a stand-in).

    Raises
    ------
    ImportError
        If the binding is missing (the message names the extra to install).
    """

    robot_name: str
    """The robot's model (:data:`~contact_skills.robot.models.ROBOT_MODELS`)."""
    binding_name: str
    """The module of the binding (:func:`~contact_skills.franka.base.import_binding`)."""
    applies_command_path: bool
    """True: the backend runs libfranka's command path (the binding does not); False: the
    binding's libfranka runs it, with :class:`FrankaConfig`'s ``limit_rate`` and
    ``cutoff_frequency``."""

    def __init__(self, config: FrankaConfig, wrench: WrenchSource | None = None, *,
                 binding: ModuleType | None = None) -> None:
        self._lib = binding if binding is not None else import_binding(self.binding_name)
        self.config = config
        self.wrench_source = wrench if wrench is not None else RobotWrench()
        try:
            self._robot = self._connect()
        except Exception as e:  # the binding's RealtimeException (panda-py: a RuntimeError)
            if "realtime" not in f"{type(e).__name__} {e}".lower():
                raise
            raise RealtimeUnavailable(str(e)) from e
        self._state = RobotState()
        own = self.applies_command_path
        self._path = CommandPath(config.limit_rate if own else False,
                                 config.cutoff_frequency if own else K_MAX_CUTOFF_FREQUENCY,
                                 p_c=self._state.p_c, q_c=self._state.q_c,
                                 robot=self.robot_name)
        self._moving = False
        self._section = MotionSection(config.harden_loop, shared_host=is_loopback(config.host))
        self.joint_move_stops: list[str] = []
        """The stream errors joint moves rode out (:meth:`move_to_joint_positions`), oldest
        first: a host that keeps losing cycles shows here before it fails a move."""
        self._elapsed = 1
        """Robot cycles the last exchange took: more than 1 when the host missed some."""
        start = (self._state.p_c.copy(), self._state.q_c.copy())
        self._targets = (start, start)  # the last two commands, as they entered the path
        self._anchor = (np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
        self._t0 = 0.0
        self.log = CycleLog()
        """Every cycle of the motions since the last :meth:`reset`."""
        self.error_message: str | None = None
        """The full message of the last error (libfranka's, the guard's or the sensor's)."""
        self._interrupted = False
        self._aborted = False
        self._configure()
        self._model = self._robot.load_model()
        self._read_idle()
        self._warm_up()

    # ------------------------------------------------------------------ the transport
    @abc.abstractmethod
    def _connect(self) -> Any:
        """Connect to ``config.host``; the binding's robot object."""

    @abc.abstractmethod
    def _set_frames(self, NE_T_EE: list[float], EE_T_K: list[float]) -> None:
        """libfranka's ``setEE`` and ``setK`` (column-major)."""

    @abc.abstractmethod
    def _jacobian(self, fs: Any) -> list[float]:
        """The end effector's zero Jacobian at state ``fs``, column-major (42,)."""

    @abc.abstractmethod
    def _in_reflex(self, fs: Any) -> bool:
        """Whether state ``fs`` is in reflex mode (needs recovery)."""

    @property
    @abc.abstractmethod
    def _control_errors(self) -> tuple[type[BaseException], ...]:
        """What the binding raises when the robot stops a motion."""

    @abc.abstractmethod
    def _start_cartesian(self) -> Any:
        """Start a Cartesian pose motion (joint impedance controller); its first state."""

    @abc.abstractmethod
    def _exchange(self, O_T_EE: list[float], finished: bool) -> tuple[Any, Any] | None:
        """Send one Cartesian pose command; the next ``(state, period)``, or None once
        ``finished`` ended the motion."""

    @abc.abstractmethod
    def _drop_motion(self) -> None:
        """Forget the binding's motion after the robot aborted it."""

    @abc.abstractmethod
    def _joint_motion(self, trajectory: Any) -> None:
        """Run a joint position motion: ``trajectory(q0, t)`` gives the target at robot time
        ``t`` since the start (from joints ``q0``) and whether it is the last."""

    @abc.abstractmethod
    def _torque_motion(self, step: Callable[[Any, Any], tuple[list[float], bool]]) -> None:
        """Run a torque control motion (libfranka adds gravity compensation): ``step(state,
        period)`` gives each cycle's joint torques and whether they are the last."""

    # ------------------------------------------------------------------ set-up
    def _configure(self) -> None:
        """Collision thresholds, load, EE = TCP and K = EE; checks the robot took the TCP."""
        r, c, load = self._robot, self.config.collision, self.config.load
        r.set_collision_behavior(list(c.lower_torque), list(c.upper_torque),
                                 list(c.lower_force), list(c.upper_force))
        r.set_load(float(load.mass), list(load.com), list(load.inertia))
        F_T_NE = np.asarray(r.read_once().F_T_NE, dtype=float).reshape(4, 4).T
        NE_T_EE = np.linalg.solve(F_T_NE, self.config.F_T_TCP)
        self._set_frames(NE_T_EE.T.ravel().tolist(), _IDENTITY)
        for _ in range(_SETTING_READS):  # the state stream shows a setting a few states later
            F_T_EE = np.asarray(r.read_once().F_T_EE, dtype=float).reshape(4, 4).T
            if np.allclose(F_T_EE, self.config.F_T_TCP, atol=1e-5):
                break
        else:
            raise RuntimeError("the robot did not take the configured TCP as its end effector: "
                               f"F_T_EE reads {np.round(F_T_EE, 5).tolist()}")

    def _warm_up(self) -> None:
        """Compile (or load) the cycle's kernels now, not in the first cycle of a motion, where
        the robot would count the delay as lost commands. The path is given the current
        commanded pose, which moves nothing."""
        s = self._state
        q = qmul(qconj(s.q), s.q)
        self._path(s.p_c.copy(), qmul(q, s.q_c))
        column_major(s.p_c, s.q_c)
        self._read_idle()

    # ------------------------------------------------------------------ Robot interface
    def read_state(self) -> RobotState:
        return self._state

    def reset(self, joint_pos: ArrayLike | None = None) -> RobotState:
        """End any motion, recover from an error, move to ``joint_pos`` (if given) with a smooth
        joint motion, and zero the wrench source at rest there. Time restarts at 0; the next
        :meth:`command` starts a Cartesian motion from this pose. Clears :meth:`interrupt`."""
        self._interrupted = False
        self.finish()
        fs = self._robot.read_once()
        if self._state.error is not None or self._in_reflex(fs):
            self.recover()
        if joint_pos is not None:
            self.move_to_joint_positions(joint_pos)
        self.log.clear()
        fs = self._wait_for_rest()
        self._t0 = _seconds(fs.time)
        self._state.time = 0.0
        self.wrench_source.zero(fs, self._state.q)
        self._state.wrench[:] = 0.0
        return self._state

    def command(self, p: ArrayLike, q: ArrayLike) -> None:
        """Send ``(p, q)`` through the command path to the robot for this cycle and read the
        next state. Ignored after an error, until :meth:`recover` or :meth:`reset`."""
        if self._state.error is not None:
            return
        if not self._moving:
            self._begin_motion()
            if self._state.error is not None:
                return
        dp, dq = self._anchor
        target = (np.asarray(p, dtype=float) + dp, qmul(dq, np.asarray(q, dtype=float)))
        self._targets = (self._targets[1], target)
        try:
            self._path(*target)
        except ValueError as e:  # non-finite or not a rotation: libfranka rejects the frame
            self._stop(CARTESIAN_INVALID_FRAME, f"invalid commanded pose: {e}")
            return
        self._write_read(False)

    # ------------------------------------------------------------------ beyond the interface
    def finish(self) -> None:
        """End the running motion at rest (``motion_finished``).

        The commanded motion is braked smoothly: the velocity of the last commands (as they
        entered the command path, which then filters the braking as it filtered them) decays
        geometrically by :data:`_BRAKE` per cycle, so the arm comes to rest within a few tens
        of milliseconds and a few millimetres at skill speeds, without the step a held pose
        would be. Once the commanded pose has stopped changing the motion ends. At the end of a
        DMP the arm is at rest already and this takes a cycle or two. No-op without a motion.
        """
        if not self._moving:
            return
        s = self._state
        (p_prev, q_prev), (p, q) = self._targets
        v = (p - p_prev) / DT
        step = qmul(q, qconj(q_prev))
        w = 2.0 * qlog(step if step[0] >= 0.0 else -step) / DT
        for _ in range(_HOLD_CYCLES):
            for _ in range(self._elapsed):  # the braking keeps the robot's time
                v *= _BRAKE
                w *= _BRAKE
                before = (p, q)
                p = p + v * DT
                q = qmul(qexp(w * (DT / 2.0)), q)
            last_p, last_q = s.p_c.copy(), s.q_c.copy()
            self._path(p, q)
            # the brake's own targets: a finish cut short (KeyboardInterrupt) and called again
            # goes on braking from here, not from the commands before it began, a step back
            self._targets = (before, (p, q))
            if not self._write_read(False, sense=False):
                return
            settled = (np.abs(s.p_c - last_p).max() < 1e-9
                       and np.abs(s.q_c - last_q).max() < 1e-9)
            if settled and np.linalg.norm(v) < 1e-6 and np.linalg.norm(w) < 1e-5:
                break
        self._write_read(True, sense=False)

    @property
    def host_setup(self) -> HostSetup:
        """What the last motion took from the host: the collector, real-time priority, a CPU
        (:mod:`~contact_skills.franka.host`; ``FrankaConfig.harden_loop``)."""
        return self._section.setup

    def interrupt(self) -> None:
        """Stop the running (or the next) Cartesian motion at its next cycle, braked to rest as
        :meth:`finish` does, with the error ``interrupted``: the operator's stop (Ctrl-C), safe
        to call from a signal handler (it only sets a flag the cycle reads). Cleared by
        :meth:`reset`."""
        self._interrupted = True

    def abort(self) -> bool:
        """A second Ctrl-C (:class:`~contact_skills.core.interruption.Interruption`'s
        ``on_repeat``): stop the program as soon as the running motion has ended at rest, by raising
        ``KeyboardInterrupt`` there. A Cartesian motion is braked as :meth:`interrupt` brakes
        it; a joint move or hand-guiding runs to its end (each ends at rest by itself, and
        cutting it short would be a step the robot refuses). Safe to call from a signal handler
        (it only sets flags). Returns whether a motion runs (this robot will raise); False: the
        arm is at rest already and the caller may raise at once."""
        self._interrupted = True
        self._aborted = self._moving or self._section.active
        return self._aborted

    def _raise_if_aborted(self) -> None:
        """Once a motion has ended at rest: the stop :meth:`abort` asked for."""
        if self._aborted:
            self._aborted = False
            raise KeyboardInterrupt("interrupted twice (Ctrl-C); the arm is at rest")

    def recover(self) -> None:
        """libfranka's ``automatic_error_recovery``: clear the reflex; the arm stays where it is
        and the next command starts a new motion there."""
        self._robot.automatic_error_recovery()
        self._state.error = None
        self.error_message = None
        self._read_idle()

    def zero_ft(self) -> None:
        """Zero the wrench source on the current reading (at rest, out of contact)."""
        if self._moving:
            raise RuntimeError("zero the wrench between motions, at rest (call finish() first)")
        fs = self._read_idle()
        self.wrench_source.zero(fs, self._state.q)
        self._state.wrench[:] = 0.0

    def idle_states(self) -> Iterator[Any]:
        """Read states between motions, without end: each is the binding's robot state, read
        after the measured state (:meth:`read_state`) was updated from it. The robot streams
        them at 1 kHz; for measuring the arm at rest (the wrench calibration), by robot time."""
        if self._moving:
            raise RuntimeError("read idle states between motions (call finish() first)")
        while True:
            yield self._read_idle()

    def move_to_joint_positions(self, joint_pos: ArrayLike) -> None:
        """A smooth (quintic) joint-space move to ``joint_pos``, within
        :attr:`FrankaConfig.joint_speed` of the robot's velocity and acceleration limits, timed
        by the robot's clock.

        A move that a stream error (:data:`~contact_skills.franka.base.STREAM_ERRORS`) stopped
        is recovered and planned again from where the arm stopped, up to
        :attr:`FrankaConfig.joint_move_retries` times; :attr:`joint_move_stops` keeps the
        errors it rode out. Raises ``RuntimeError`` with the mapped error if the robot stops it
        otherwise, or once more than that."""
        goal = check_joint_goal(joint_pos, self.robot_name)
        self.finish()
        for attempt in range(self.config.joint_move_retries + 1):
            try:
                with self._section:
                    self._joint_motion(self._quintic_to(goal))
                break
            except self._control_errors as e:
                self._fail(str(e))
                # a joint move's stop can list a Cartesian generator's flag of the motion before
                # it (after a reflex franka-sim listed both): its own is the joint one
                named = sorted(n for n in STREAM_ERRORS if f'"{n}"' in str(e))
                if named and self._state.error.startswith("cartesian_motion_generator"):
                    self._state.error = named[0]
                if (self._state.error not in STREAM_ERRORS
                        or attempt == self.config.joint_move_retries):
                    raise RuntimeError(
                        f"the joint move stopped: {self._state.error} ({e})") from e
                self.joint_move_stops.append(self._state.error)
                self.recover()
        self._read_idle()
        self._raise_if_aborted()

    def _quintic_to(self, goal: np.ndarray) -> Callable[[np.ndarray, float],
                                                         tuple[list[float], bool]]:
        """A joint move's trajectory for :meth:`_joint_motion`: ``(q0, t) -> (q, last)`` from the
        joints ``q0`` of the motion's first state to ``goal``, its duration planned at the first
        call."""
        duration: list[float] = []

        def trajectory(q0: np.ndarray, t: float) -> tuple[list[float], bool]:
            if not duration:
                duration.append(joint_move_duration(q0, goal, self.robot_name,
                                                    self.config.joint_speed))
            return (q0 + minimum_jerk(t / duration[0]) * (goal - q0)).tolist(), t >= duration[0]

        return trajectory

    def guide(self, step: Callable[[RobotState], bool], law: GuidingLaw | None = None) -> None:
        """Hand-guiding: run ``law`` (default :class:`~contact_skills.franka.guiding.GuidingLaw`
        for this robot) in torque control until ``step`` asks to stop, then brake to rest.

        The first torques blend in from the robot's desired torque at the start
        (:meth:`~contact_skills.franka.guiding.GuidingLaw.start_from`). Every cycle the state is
        read (pose, joints, the wrench source's wrench in the TCP frame) and logged, the guard
        checks it, and ``step(state)`` is called; it returns False
        to end guiding. A guard stop, an untrustworthy wrench or ``step``'s False start the
        braking (:mod:`~contact_skills.franka.guiding`), during which ``step`` is no longer
        called; the motion then ends at rest. A guard or wrench stop leaves its name in the
        state's ``error``, as does a reflex (which ends the motion at once). No-op after an
        error, until :meth:`recover` or :meth:`reset`.
        """
        if self._state.error is not None:
            return
        self.finish()
        law = law if law is not None else GuidingLaw(self.robot_name)
        s = self._state
        braking: list[int] = []  # cycles since braking began, once it has
        start: list[Any] = []  # the robot's desired torque in the first state, and the cycles

        def cycle(fs: Any, period: Any) -> tuple[list[float], bool]:
            if not start:
                start[:] = [np.asarray(fs.tau_J_d, dtype=float), 0]
            self._fill(fs)
            self.log.append(fs, time.monotonic(), _seconds(period))
            if braking:
                braking[0] += 1
            elif (stop := self._sense(fs)) is not None:
                self._report(*stop)
                braking.append(0)
            elif not step(s):
                braking.append(0)
            last = bool(braking) and (law.at_rest(s.joint_vel) or braking[0] >= MAX_BRAKE_CYCLES)
            tau = law.torque(s.joint_pos, s.joint_vel, braking[0] if braking else None)
            tau = law.start_from(start[0], tau, start[1])
            start[1] += 1
            return tau.tolist(), last

        self.wrench_source.begin()
        try:
            with self._section:
                self._torque_motion(cycle)
        except self._control_errors as e:
            self._fail(str(e))
            return
        self.wrench_source.end()
        self._read_idle()
        self._raise_if_aborted()

    def close(self) -> None:
        """Finish the motion, release the wrench source and disconnect (the robot serves one
        client at a time: another cannot connect while this one holds it)."""
        if self._robot is None:
            return
        try:
            self.finish()
        finally:
            self._section.leave()
            self.wrench_source.close()
            self._model = self._robot = None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # ------------------------------------------------------------------ the cycle
    def _begin_motion(self) -> None:
        s = self._state
        p_seen, q_seen = s.p.copy(), s.q.copy()  # what the caller's commands start from
        try:
            fs = self._start_cartesian()
        except self._control_errors as e:
            self._fail(str(e))
            return
        self._moving = True
        self._section.enter()
        # the motion starts at rest at the commanded pose of its first state (the robot sets it
        # when the motion starts: the one read between motions can be stale, e.g. the pose a
        # reflex refused), and its first command is that pose itself, as in libfranka's
        # examples: differencing starts there, and the caller's first command is the second
        p_c, q_c = pose_of(fs.O_T_EE_c, q_seen)
        dq = qmul(q_c, qconj(q_seen))
        moved, turned = np.linalg.norm(p_c - p_seen), 2.0 * np.arccos(min(1.0, abs(dq[0])))
        if moved > _MAX_ANCHOR_SHIFT or turned > _MAX_ANCHOR_TURN:
            self._stop(CARTESIAN_START_POSE_INVALID,
                       f"the robot's commanded pose is {moved * 1e3:.2f} mm and "
                       f"{np.degrees(turned):.3f} deg from the pose last read: it moved since")
            return
        self._anchor = (p_c - p_seen, dq)
        self._path.reset(p_c, q_c)
        self._targets = ((p_c, q_c), (p_c, q_c))
        self.wrench_source.begin()
        self._write_read(False, sense=False, first=True)

    def _write_read(self, finished: bool, sense: bool = True, first: bool = False) -> bool:
        """Write the path's pose (with ``motion_finished``), read the next state and, with
        ``sense``, the wrench and the guard (off while :meth:`finish` brings the arm to rest,
        which is also how those stops end the motion); False once the motion has stopped.
        ``first``: the motion's first command."""
        s = self._state
        O_T_EE = column_major(s.p_c, s.q_c)
        sent = time.monotonic()
        try:
            got = self._exchange(O_T_EE, finished)
        except self._control_errors as e:
            self._fail(str(e))
            return False
        if got is None:  # finished
            self._moving = False
            self._section.leave()
            self.wrench_source.end()
            self._read_idle()
            self._raise_if_aborted()
            return True
        fs, period = got
        self._fill(fs)
        # the motion's first state may come late, but the robot extrapolated nothing before it
        self._elapsed = 1 if first else max(1, round(_seconds(period) / DT))
        if self._elapsed > 1 and not self._path.passthrough:
            # the host missed cycles and the robot extrapolated commands of its own: the path
            # goes on from those (CommandPath.resume)
            self._path.resume(*pose_of(fs.O_T_EE_c, s.q), fs.O_dP_EE_c, fs.O_ddP_EE_c)
        self.log.append(fs, time.monotonic(), _seconds(period), sent)
        if not sense:
            return True
        if self._interrupted:
            self._stop(INTERRUPTED, "interrupted by the operator (Ctrl-C): braked to rest")
            return False
        if (stop := self._sense(fs)) is not None:
            self._stop(*stop)
            return False
        return True

    def _sense(self, fs: Any) -> tuple[str, str] | None:
        """Read this cycle's wrench into the state and check the guard: the error name and
        message to stop with, or None."""
        s = self._state
        try:
            s.wrench[:] = self.wrench_source.read(fs, s.q)
        except WrenchSourceError as e:
            return WRENCH_SOURCE_ERROR, f"{self.wrench_source.name}: {e}"
        if (name := self.config.guard.violation(s.p, s.wrench)) is not None:
            return name, (f"{name}: TCP at {np.round(s.p, 4).tolist()} m, force "
                          f"{np.round(s.wrench[:3], 1).tolist()} N")
        return None

    def _fill(self, fs: Any) -> None:
        """The measured part of the state from the binding's state ``fs``."""
        s = self._state
        s.p[:], s.q[:] = pose_of(fs.O_T_EE, s.q)
        s.joint_pos[:] = fs.q
        s.joint_vel[:] = fs.dq
        s.q_d[:] = fs.q_d
        if self._moving and not self.applies_command_path:  # what the binding's path sent
            s.p_c[:], s.q_c[:] = pose_of(fs.O_T_EE_c, s.q)
        J = np.asarray(self._jacobian(fs), dtype=float).reshape(7, 6).T
        s.twist[:] = J @ s.joint_vel
        s.time = _seconds(fs.time) - self._t0

    def _wait_for_rest(self) -> Any:
        """Read states until the joints are at rest (after a move or a reflex the arm may still
        be settling), at most :data:`_SETTLE_READS`; returns the last.

        At rest means the joints' mean speed over the last :data:`_REST_WINDOW` cycles (their
        displacement over that time) is below :data:`_REST_SPEED`: a cycle's measured velocity
        alone may not settle, e.g. franka-sim's joint 7 chatters at +-0.11 rad/s from cycle to
        cycle at rest (0.1 mrad), which kept every reset waiting its 2,000 reads."""
        window: list[np.ndarray] = []
        for _ in range(_SETTLE_READS):
            fs = self._read_idle()
            window.append(self._state.joint_pos.copy())
            if len(window) > _REST_WINDOW:  # the first and the last are _REST_WINDOW cycles apart
                window = window[-(_REST_WINDOW + 1):]
                moved = np.max(np.abs(window[-1] - window[0]))
                if moved < _REST_SPEED * _REST_WINDOW * DT:
                    break
        return fs

    def _read_idle(self) -> Any:
        """Read the state outside a motion; the commanded pose is the robot's ``O_T_EE_c``."""
        fs = self._robot.read_once()
        self._fill(fs)
        self._path.reset(*pose_of(fs.O_T_EE_c, self._state.q))
        return fs

    def _stop(self, name: str, message: str) -> None:
        """End the motion at rest for a reason of this project's own, then report ``name``."""
        self.finish()
        self._report(name, message)

    def _report(self, name: str, message: str) -> None:
        """Set the state's error to ``name`` unless an earlier error is there already."""
        if self._state.error is None:
            self._state.error = name
            self.error_message = message

    def _fail(self, message: str) -> None:
        """The robot aborted the motion: record the mapped error from ``message`` and the
        robot's ``last_motion_errors``."""
        self._moving = False
        self._section.leave()
        self._drop_motion()
        self.wrench_source.end()
        flags: list[str] = []
        try:
            fs = self._read_idle()
            flags = flags_set(fs.last_motion_errors)
        except self._control_errors:
            pass  # the message alone names the error
        self._state.error = error_name(message, flags)
        self.error_message = message
        self.log.stopped(self._state.error)
        self._raise_if_aborted()
