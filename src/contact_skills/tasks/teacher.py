"""A simulated person who hand-guides the robot to demonstrate a task (paper section II, stage 1).

On the real set-up the person grasps the robot on the *robot side* of the F/T sensor while the
Panda is in its gravity-compensated hand-guiding mode; the flange F/T sensor therefore records only
what the environment does to the tool, and the robot's joint torque sensors see the person. Here
the person is a model of a human arm holding the robot:

- **Intent**: a sequence of :class:`Waypoint` poses joined by minimum-jerk segments
  (Flash & Hogan 1985), with each segment's duration scaled by a seeded random factor (people never
  move at the same speed twice) and a feed-forward push where the task calls for one.
- **Push onsets and releases**: a person cannot switch a force on or off in a millisecond. Each
  change of the push runs along a minimum-jerk profile whose duration is drawn per change, seeded,
  around the time a person's elbow extensors take for their quickest force pulses (see
  :class:`HumanArm`); the demonstration's faster transients are then the contact's, not the plan's.
- **Arm impedance**: the hand pulls the grip towards the intended pose like a spring-damper,
  ``F_h = K_h (x_plan - x) + D_h (v_plan - v) + F_push`` (and the rotational analogue), with
  ``K_h`` of a relaxed human arm (a few hundred N/m; Mussa-Ivaldi et al. 1985 measured
  300-1000 N/m endpoint stiffness for relaxed postures).
- **Tremor**: physiological tremor, band-limited Gaussian noise in 8-12 Hz with 0.3 N and
  0.01 Nm standard deviation, seeded (a declared knob, ``tremor_force``). Postural hand tremor
  peaks at 0.0015-0.035 g near 7-10 Hz, typically 0.01 g (A Normative Study of Postural Tremor
  of the Hand, Arch Neurol 1982;39:358, 97 subjects): on the 3.5 kg of a forearm and hand about
  0.24 N RMS typical and 0.85 N at the range's top, so 0.3 N is a typical person and 1-1.5 N
  beyond the top (an anxious or tired one).
- **Vibration of the arm and the sensor mount**: a real hand-guided F/T record also carries the
  structure's vibration, which a rigid-joint model lacks; band-limited noise in 12-30 Hz with
  0.1 N and 0.005 Nm standard deviation (``vibration_force``), the band and level this model's
  own elastic-joint variant (``robot.panda.PANDA_JOINT_STIFFNESS``) shows at the sensor in
  contact (0.09-0.14 N RMS), the moment that force at a 50 mm tool lever. Drawn after every
  other random quantity of the plan, so the plan is otherwise that of an arm without it.

This module is independent of the simulator; :func:`record_demonstration` couples it to a robot
that supports hand guiding (``SimulatedPanda.hand_guide_step``). A task provides only its
waypoints (see ``peg_in_hole.demonstration_waypoints``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.signal import butter, sosfiltfilt

from contact_skills.core.demonstration import Demonstration
from contact_skills.core.profiles import minimum_jerk, minimum_jerk_rate
from contact_skills.core.spatial import (
    quat_conj,
    quat_from_rotvec,
    quat_make_continuous,
    quat_mul,
    quat_to_rotvec,
)

__all__ = ["GuidingPlan", "HumanArm", "Waypoint", "record_demonstration"]


@dataclass(frozen=True)
class Waypoint:
    """Where the person wants the TCP to be at the end of a segment.

    ``duration`` (s) is the nominal segment time; ``push`` (N, base frame) is a feed-forward force
    the person adds during the segment (e.g. pressing a part home); ``hold`` (s) is a pause at the
    waypoint, during which the push continues. Where the push differs from the previous segment's,
    the person starts changing it as the segment begins and takes the arm's rise (or release) time
    to get there (:class:`HumanArm`), so the segment's start overlaps the ramp and the plan's
    timing is that of the waypoints alone.
    """

    position: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]
    duration: float
    push: tuple[float, float, float] = (0.0, 0.0, 0.0)
    hold: float = 0.0


@dataclass(frozen=True)
class HumanArm:
    """Impedance, tremor, speed variability and force timing of the guiding person (SI units).

    Force timing: a push switches on (``push_rise_time``) and off (``push_release_time``) along the
    minimum-jerk profile of :func:`minimum_jerk`, from its onset to its full value in the given
    time, the same for every amplitude: the time from onset to peak of fast voluntary contractions
    of hand and forearm muscles is roughly constant across amplitudes, only the rate grows with the
    force (Freund & Büdingen 1978, Exp Brain Res 31:1-12). The times come from the rate of force
    development and relaxation scaling factors, the slope of the peak rate of change of force
    against the peak force of rapid submaximal isometric pulses, which Mathern, Anhorn & Uygur
    (2018, Eur J Appl Physiol, doi 10.1007/s00421-018-4024-7) measured for the elbow extensors
    (the muscles that press a hand down) as 10.75 ± 0.87 /s (development) and 7.64 ± 0.92 /s
    (relaxation: releasing is slower). A minimum-jerk change of ``dF`` over ``T`` peaks at a rate
    of ``15/8 dF / T``, so ``T = 15 / (8 SF)``: about 0.175 s on, 0.245 s off. These are a
    person's *quickest* pulses, so a push modelled with them is as fast as a person can make it;
    fast contractions of the rectus femoris similarly peak about 100 ms after the force starts
    rising (Perceptual and Motor Skills 61:847, 1985). Each change draws its own factor from the
    person's generator, with relative spread ``push_time_variation`` (about the between-subject
    spread of the two scaling factors above, 8 % and 12 %; a person's own trial-to-trial spread is
    not given there), clipped to 0.6-1.5 as the speed factors are. A time of 0 is a step, the
    push of a plan without force timing.
    """

    stiffness: float = 600.0  # N/m, translational endpoint stiffness
    rot_stiffness: float = 6.0  # Nm/rad
    damping_ratio: float = 0.9  # of the hand-robot system, using ``apparent_mass``
    apparent_mass: float = 3.0  # kg, the robot's apparent Cartesian mass plus the hand's
    apparent_inertia: float = 0.05  # kg m^2
    tremor_force: float = 0.3  # N, std
    tremor_moment: float = 0.01  # Nm, std
    tremor_band: tuple[float, float] = (8.0, 12.0)  # Hz
    vibration_force: float = 0.1  # N, std (module docstring)
    vibration_moment: float = 0.005  # Nm, std
    vibration_band: tuple[float, float] = (12.0, 30.0)  # Hz
    speed_variation: float = 0.15  # relative std of segment durations
    push_rise_time: float = 0.175  # s, onset to full push (class docstring)
    push_release_time: float = 0.245  # s, full push to released
    push_time_variation: float = 0.1  # relative std of each onset's or release's time

    @property
    def damping(self) -> float:
        return 2.0 * self.damping_ratio * np.sqrt(self.stiffness * self.apparent_mass)

    @property
    def rot_damping(self) -> float:
        return 2.0 * self.damping_ratio * np.sqrt(self.rot_stiffness * self.apparent_inertia)


@dataclass
class GuidingPlan:
    """The person's intended TCP trajectory and push, sampled at ``dt`` from waypoints.

    Arrays: ``t`` (T,), ``positions`` (T, 3), ``velocities`` (T, 3), ``quaternions`` (T, 4),
    ``angular_velocities`` (T, 3), ``push`` (T, 3), ``tremor`` (T, 6), ``vibration`` (T, 6: the
    arm's and the sensor mount's, module docstring). ``push_changes`` lists
    every change of the push as ``(start, duration)`` (s): the minimum-jerk ramp leaves the old
    push at ``start`` and reaches the new one at ``start + duration`` (unless the next change
    comes first and takes over from where the ramp got to).
    """

    t: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    quaternions: np.ndarray
    angular_velocities: np.ndarray
    push: np.ndarray
    tremor: np.ndarray
    vibration: np.ndarray
    arm: HumanArm = field(default_factory=HumanArm)
    push_changes: tuple[tuple[float, float], ...] = ()

    @classmethod
    def from_waypoints(cls, start_position, start_quaternion, waypoints: list[Waypoint],
                       rng: np.random.Generator, arm: HumanArm = HumanArm(),
                       dt: float = 1e-3, settle: float = 0.5) -> GuidingPlan:
        """Join ``waypoints`` from the start pose by minimum-jerk segments with seeded speed
        variation, tremor and push timing; ``settle`` (s) of stillness is added at both ends.

        The push timing is drawn after the speed factors and the tremor, and the vibration
        last, so the earlier draws are those the same generator gives a plan whose pushes are
        steps, or one without vibration."""
        if not waypoints:
            raise ValueError("a guiding plan needs at least one waypoint")
        p0 = np.asarray(start_position, float)
        q0 = np.asarray(start_quaternion, float)
        pieces = [_hold(p0, q0, np.zeros(3), settle, dt)]
        for wp in waypoints:
            scale = _variation(rng, arm.speed_variation)
            p1, q1 = np.asarray(wp.position, float), np.asarray(wp.quaternion, float)
            pieces.append(_segment(p0, q0, p1, q1, wp.duration * scale, np.asarray(wp.push), dt))
            if wp.hold > 0:
                pieces.append(_hold(p1, q1, np.asarray(wp.push), wp.hold * scale, dt))
            p0, q0 = p1, q1
        pieces.append(_hold(p0, q0, np.zeros(3), settle, dt))
        pos, vel, quat, omega, steps = (np.concatenate(x) for x in zip(*pieces, strict=True))
        n = len(pos)
        tremor = _band_noise(n, dt, arm.tremor_band, arm.tremor_force, arm.tremor_moment, rng)
        push, changes = _ramp_push(steps, arm, rng, dt)
        vibration = _band_noise(n, dt, arm.vibration_band, arm.vibration_force,
                                arm.vibration_moment, rng)
        return cls(
            t=np.arange(n) * dt,
            positions=pos,
            velocities=vel,
            quaternions=quat_make_continuous(quat),
            angular_velocities=omega,
            push=push,
            tremor=tremor,
            vibration=vibration,
            arm=arm,
            push_changes=changes,
        )

    def wrench(self, i: int, p: np.ndarray, v: np.ndarray, q: np.ndarray,
               w: np.ndarray) -> np.ndarray:
        """The person's wrench (base frame, about the grip point) at sample ``i``, given the
        measured TCP pose ``(p, q)`` and twist ``(v, w)``."""
        a = self.arm
        force = (a.stiffness * (self.positions[i] - p) + a.damping * (self.velocities[i] - v)
                 + self.push[i] + self.tremor[i, :3] + self.vibration[i, :3])
        dq = quat_mul(self.quaternions[i], quat_conj(q))
        moment = (a.rot_stiffness * quat_to_rotvec(dq)
                  + a.rot_damping * (self.angular_velocities[i] - w) + self.tremor[i, 3:]
                  + self.vibration[i, 3:])
        return np.concatenate([force, moment])


def _variation(rng: np.random.Generator, std: float) -> float:
    """A person's seeded factor on a nominal time: normal about 1 with relative ``std``, clipped
    to 0.6-1.5 (nobody is twice as fast or slow as they mean to be)."""
    return float(np.clip(rng.normal(1.0, std), 0.6, 1.5))


def _ramp_push(steps: np.ndarray, arm: HumanArm, rng: np.random.Generator,
               dt: float) -> tuple[np.ndarray, tuple[tuple[float, float], ...]]:
    """The person's push (T, 3) from the waypoints' push ``steps`` (T, 3): each change, at the
    first sample of a segment with a different push, becomes a minimum-jerk ramp from the push
    just before it, over the arm's rise time (if the push grows) or release time (if it shrinks)
    times a seeded factor; and the ``(start, duration)`` (s) of every change.

    A ramp of 0 samples (a time of 0) leaves the step as it is.
    """
    push = steps.copy()
    starts = np.flatnonzero(np.any(steps[1:] != steps[:-1], axis=1)) + 1
    changes = []
    for k, end in zip(starts, [*starts[1:], len(steps)], strict=True):
        before, after = push[k - 1], steps[k]
        nominal = (arm.push_rise_time if np.linalg.norm(after) > np.linalg.norm(before)
                   else arm.push_release_time)
        n = round(nominal * _variation(rng, arm.push_time_variation) / dt)
        shape = minimum_jerk(np.arange(1, n + 1) / n)[: end - k, None]  # cut by the next change
        push[k:k + len(shape)] = before * (1.0 - shape) + after * shape
        changes.append((float((k - 1) * dt), n * dt))
    return push, tuple(changes)


def _hold(p, q, push, duration, dt):
    n = max(round(duration / dt), 1)
    return (np.tile(p, (n, 1)), np.zeros((n, 3)), np.tile(q, (n, 1)), np.zeros((n, 3)),
            np.tile(push, (n, 1)))


def _segment(p0, q0, p1, q1, duration, push, dt):
    n = max(round(duration / dt), 2)
    s = np.arange(1, n + 1) / n
    shape, dshape = minimum_jerk(s), minimum_jerk_rate(s)
    pos = p0 + shape[:, None] * (p1 - p0)
    vel = (dshape / duration)[:, None] * (p1 - p0)
    # orientation: slerp along the minimum-jerk profile (rotation about one fixed world axis)
    if np.dot(q0, q1) < 0:
        q1 = -q1
    rv = quat_to_rotvec(quat_mul(q1, quat_conj(q0)))
    quat = quat_mul(quat_from_rotvec(shape[:, None] * rv), q0)
    omega = (dshape / duration)[:, None] * rv
    return pos, vel, quat, omega, np.tile(push, (n, 1))


def _band_noise(n: int, dt: float, band: tuple[float, float], force: float, moment: float,
                rng: np.random.Generator) -> np.ndarray:
    """Gaussian noise (n, 6) band-limited to ``band`` (Hz; a zero-phase 2nd-order Butterworth
    band-pass), scaled to standard deviations ``force`` (N, three axes) and ``moment`` (Nm)."""
    white = rng.normal(size=(n + 2000, 6))
    sos = butter(2, band, btype="bandpass", fs=1.0 / dt, output="sos")
    noise = sosfiltfilt(sos, white, axis=0)[1000:-1000]
    noise /= noise.std(axis=0, keepdims=True)
    return noise * np.array([force] * 3 + [moment] * 3)


def record_demonstration(robot, plan: GuidingPlan, *, task: str, notes: str = "",
                         progress=None) -> Demonstration:
    """Let the person guide ``robot`` through ``plan`` and record what the robot measures.

    ``robot`` must support hand guiding (``hand_guide_step(wrench, point)``, e.g.
    :class:`~contact_skills.sim.mujoco_panda.SimulatedPanda`) and start at rest at the plan's
    start pose. Every 1 ms the measured TCP pose and the flange F/T wrench are recorded (as the
    paper's recorder does at 1 kHz), then the person's wrench, about the TCP, is applied on the
    robot side of the sensor for one cycle. ``progress(i, n)`` is called now and then.
    """
    n = len(plan.t)
    pos, quat, wrench = np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 6))
    state = robot.read_state()
    for i in range(n):
        pos[i], quat[i], wrench[i] = state.p, state.q, state.wrench
        w = plan.wrench(i, state.p, state.twist[:3], state.q, state.twist[3:])
        state = robot.hand_guide_step(w, point=state.p)
        if state.error is not None:
            raise RuntimeError(f"the robot stopped during the demonstration: {state.error}")
        if progress is not None and i % 500 == 0:
            progress(i, n)
    return Demonstration(t=plan.t.copy(), positions=pos, quaternions=quat, wrenches=wrench,
                         task=task, source="simulated teacher", sample_rate=1.0 / robot.dt,
                         notes=notes)
