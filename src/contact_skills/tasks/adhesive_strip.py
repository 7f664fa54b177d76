"""Adhesive strip: press a tape into a press fit along a long, curved channel with a steel ball
(the paper's second experiment, Sec. VI-C: "a task of pressing a tape into a press fit along a
long, curved channel", "a smooth steel ball at the end", "both ends of the tape are fixed").

Frames
------
Robot base frame ``O``, z up. The channel runs in the horizontal plane at the fixture's top
surface (``surface_height``), along a circular arc whose middle tangent is base ``+y``: the
strip's main run is along ``+y``, from the *start clamp* (at ``-y``) to the *end clamp* (at
``+y``). The tool points down (``TOOL_DOWN``, 180 degrees about x), so the TCP frame has
``x_tcp = x_O`` (across the strip at the middle of the arc, within +-23 degrees elsewhere),
``y_tcp = -y_O`` (along the strip) and ``z_tcp = -z_O`` (into the strip): the paper's figure
frames up to the sign of y. The paper's "1 mm along base ``+y``, towards the fixture" moves the
reference toward the end clamp, whose face the ball touches when it seats the last segment, and
(by the arc's 23 degree end tangents) 0.4 mm across the strip near both ends.

The profile (``strip_profile``, a declared knob)
------------------------------------------------
- ``"channel"`` (default, the paper's text): a flat tape ``strip_width`` = 10 mm wide and
  ``tape_thickness`` = 2 mm thick in a channel of the same width whose edges are the fixture
  surface; seated, the tape's top is ``channel_recess`` = 1 mm below the edges. The 10 mm ball
  on the seated tape is free across it while its surface clears the edges, within
  ``w/2 - sqrt(r^2 - (r - recess)^2)`` = 2 mm of the centreline, then meets an edge whose contact
  normal is tilted by ``asin(3/5)`` (37 degrees): it climbs out only if pushed sideways with about
  ``tan(37 deg)`` = 0.75 times its pressing force (7.5 N at 10 N). Friction and the curve make a
  compliant ball lag the reference and cut the curve; the edges hold it in the channel.
- ``"flat"``: the same tape seated flush with the fixture surface (no edges to hold the ball).
- ``"crown"``: the earlier model, a crowned profile (``crown_height`` = 1 mm, a circular arc of
  radius ``(w^2/4 + h^2) / (2 h)`` = 13 mm through the edges and apex) whose edges are flush when
  seated. A ball pressing with ``F_z`` at ``d`` from the apex meets a normal tilted by
  ``d / (r_crown + r_ball)``: a negative lateral stiffness ``-F_z / (r_crown + r_ball)`` (about
  -550 N/m at 10 N) that only an unseated tape bowing upward would have; kept as a sensitivity
  variant.

Unpressed, the tape stands ``seat_travel`` = 2 mm above its seated height, its lower
``lead_in`` = 1 mm already in the fit (the channel's mouth, whatever the profile).

The press fit
-------------
The run between the clamps is a chain of ``segment_length`` = 10 mm segments. Each is a body on
``press_fit_stages`` vertical slide joints in series, each stage ``seat_travel / stages`` long with
``frictionloss`` = the press fit's resistance over that stage (Coulomb: a stage moves only while it
is pushed harder than that, and stays where it was pushed; no spring, a press fit does not spring
back); the last stage ends on the channel bottom. The resistance follows the interference fit's
mechanics: the walls' normal force acts over the engaged depth of the tape's sides, so the friction
that resists pressing grows with that depth (as a shaft's press-in force grows with the engaged
length, ``F = mu p pi d l``; e.g. Roloff/Matek, Maschinenelemente, press fits) until the whole
thickness is engaged: ``F(x) = F_fit min(1, (e_0 + x) / t)`` at depth ``x``, with ``e_0`` =
``lead_in`` and ``t`` the tape thickness. Each stage's friction is the law's mean over the stage,
so ``press_fit_stages = 1`` is a constant resistance, the earlier model. ``F_fit``
(``press_fit_per_length`` = 0.4 N per mm of tape, 4 N a segment: a soft push-in profile; push-in
seals are specified at a few tens of N per 100 mm) is the force that pushes it home. The segments
touch only the ball (contact bits); the tape's bending between neighbours is not modelled (their
end ramps, below, stand in for the shape a seated segment makes up to an unpressed one). Mass 0.28
g a segment (10 x 10 x 2 mm of PVC, 1400 kg/m^3), ``segment_armature`` = 0.2 kg per stage:
numerical, so that the stages' mass matrix stays well conditioned beside the arm's.

The segment's shape (flat and channel): a box with the tape's top, and at each end a cylinder
across the strip of ``ramp_radius`` = 13 mm whose top meets the box's (the crown's radius, so
that the ramp a pressed segment makes up to an unpressed neighbour is the earlier model's, 2 mm
over 7 mm). A segment lies along the tangent at the middle of its 10 mm of arc, so its shapes are
narrowed by how far the tangent leaves the arc at their far ends (``x^2 / (2 R)``): no ramp
reaches past the channel's edges.

Geometry, materials and why (chosen from real parts, before any trial was run)
------------------------------------------------------------------------------
- Channel: a circular arc of radius ``arc_radius`` = 250 mm and length ``channel_length`` =
  200 mm (a fixture plate of about 200 x 60 mm), its middle at ``arc_middle``; ``clamp_length`` =
  15 mm of strip at each end is held under a clamp block (PLA, 30 mm wide, ``clamp_height`` =
  8 mm above the surface), leaving 170 mm (17 segments) to press. The fixture surface beside the
  channel is ``land_width`` = 20 mm wide on each side: where a slipping ball ends up.
- Tool: a 10 mm steel ball (the paper's end effector), on a stem like the peg; TCP at the ball's
  lowest point. Steel on the polymer strip: friction 0.12 nominal (0.1-0.15); steel on the PLA
  fixture: 0.3 (MuJoCo takes the larger of the two geoms' coefficients, so the ball carries the
  strip's value and the fixture its own).
- Contacts: polymer against steel is as stiff at this scale as the peg's PLA (Hertz for a 5 mm
  ball, E about 0.5 GPa: tens of um at 12 N), so the peg's reasoning carries over:
  ``solref = (0.002, 1)``, the ``solimp`` ramp over the first 0.1 mm (Hunt-Crossley-like onset),
  and ``N_SUBSTEPS = 8`` physics steps of 0.125 ms per control cycle. The channel bottom (joint
  limit) uses the same time constant, and so do the press fit's stage ends and its Coulomb
  friction (``stage_timeconst`` = 2 ms, the tape's bulk against the channel, full impedance from
  the start). These were "the stiffest limit the integrator takes", two time steps
  (``2e-3 / N_SUBSTEPS``): a constant tied to the step, which a finer step can never converge
  on. The timestep convergence study (``bench/convergence.py``, issue 26) found it unresolved at
  4 sub-steps: the strip terminated on F_z in trials that 8 and 2 sub-steps finished.

Trial variation (seeded, per trial)
-----------------------------------
- fixture placement: Gaussian, 0.1 mm std per horizontal axis (re-clamped on a doweled plate);
- friction ball/strip: uniform in [0.10, 0.15] (steel on polymer, surface state);
- press-fit force per segment: nominal times uniform [0.8, 1.2] (channel width and strip
  thickness tolerances of an extruded profile);
- start pose: Gaussian, 0.2 mm std per axis (robot repeatability plus tool mounting);
- F/T sensor noise: the robot's (0.1 N / 0.005 Nm), seeded by ``seed``.

Success (:meth:`AdhesiveStrip.judge`)
-------------------------------------
Finished (no robot error, not terminated), every segment seated (within ``seat_tolerance`` of the
channel bottom, read from the simulation's final joint positions) and the ball never off the
strip: while the TCP is low enough to touch it, its horizontal distance from the (displaced)
centreline stays within half the strip width. ``task_done`` in the measurements is the same
criterion without the outcome (seated and on the strip however the episode ended).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from contact_skills.control.filters import WrenchLowPass
from contact_skills.control.gains import GainLimits
from contact_skills.runtime.execution import EpisodeRecord, Outcome, TerminationRule
from contact_skills.runtime.task import FunctionalTask, Judgement, SceneView
from contact_skills.tasks.peg_in_hole import TOOL_DOWN
from contact_skills.tasks.teacher import HumanArm, Waypoint

__all__ = ["HIGH", "LIMITS", "LOW", "MIDDLE", "NAME", "N_SUBSTEPS", "STIFFNESS", "TEACHER_ARM",
           "TERMINATION", "AdhesiveStrip", "AdhesiveStripParams", "TrialSample", "add_fixture",
           "build_spec", "centreline", "demonstration_force_deviation",
           "demonstration_waypoints", "lateral_deviation", "sample_trial", "seating",
           "segment_joint_names", "start_pose"]

NAME = "adhesive-strip"
N_SUBSTEPS = 8
"""Physics steps per 1 ms control cycle (0.125 ms each), as the peg-in-hole (module docstring)."""
LOW = (50.0,) * 3 + (0.5,) * 3
MIDDLE = (605.0,) * 3 + (13.0,) * 3
HIGH = (2000.0,) * 3 + (40.0,) * 3
"""The paper's fixed stiffness settings ``(K^p, K^o)`` for this task (Table I)."""
STIFFNESS = MIDDLE
LIMITS = GainLimits(ko_min=0.5)
"""Gain limits for fixed-stiffness executions: the paper's, with ``K^o`` down to the 0.5 Nm/rad
of its low setting (below the RL action range ``[1, 40]``; a fixed stiffness is never slewed)."""
TERMINATION = TerminationRule(force=7.0)
"""The paper's ``e_term`` (0.01 m, 0.1 rad, 1 Nm) with the force element widened from 3 N to 7 N.

Rule (issue 11): termination reads the wrench as the sensor delivers it, and its force threshold
must admit the demonstration itself: the paper's 3 N if every teacher's own replay passes it,
else the largest deviation of a demonstration's delivered wrench from the force reference of its
own 500-basis DMP (:func:`demonstration_force_deviation`), over teacher seeds 0-4, rounded up to
the next newton. The replays do not pass 3 N (the largest deviations are in Fz where the ball
lands on the tape and a press-fit stage gives, a contact event of a few ms that the fit smooths
over the basis width): on the channel with the staged press fit, its stage ends at the
contacts' 2 ms (``stage_timeconst``), the largest is 7.0 N (6.96), which sets 7 N (10 N while the
stage ends were two time steps, whose force spikes reached 9.6 N; 12 N on the earlier crowned
strip); ``tests/test_adhesive_strip.py`` checks the rule on the teachers. The position,
orientation and moment elements are the paper's."""
TEACHER_ARM = HumanArm(stiffness=1500.0, rot_stiffness=15.0)
"""The demonstrating person's arm while pressing the strip: co-contracted. A person pressing
~10 N down while following a curve stiffens the arm: endpoint stiffness rises several-fold with
co-contraction and with voluntary force (Gomi & Osu 1998; Perreault, Kirsch & Crago 2004)."""

PROFILES = ("channel", "flat", "crown")
"""The strip's cross-section models (module docstring); ``"channel"`` is the paper's."""

_BALL, _STRIP, _FIXTURE = 1, 2, 4  # contact bits: the ball touches strip and fixture only


@dataclass(frozen=True)
class AdhesiveStripParams:
    """Dimensions (m), forces (N), materials and contact parameters of the scene (see the module
    docstring for where each value comes from)."""

    strip_profile: str = "channel"  # one of PROFILES
    strip_width: float = 0.010
    tape_thickness: float = 0.002
    channel_recess: float = 0.001  # channel profile: seated tape top below the channel edges
    crown_height: float = 0.001  # crown profile only
    ramp_radius: float = 0.013  # flat and channel profiles: the segments' end ramps
    seat_travel: float = 0.002
    lead_in: float = 0.001  # e_0: how deep the unpressed tape's sides already are in the fit
    segment_length: float = 0.010
    segment_mass: float = 2.8e-4  # kg
    segment_armature: float = 0.2  # kg per stage, numerical (module docstring)
    press_fit_per_length: float = 400.0  # N/m (0.4 N/mm): the force that pushes a segment home
    press_fit_stages: int = 4  # 1 = a constant resistance (module docstring)
    stage_timeconst: float = 0.002  # s, the stage ends' and the press fit's constraints
    arc_radius: float = 0.25
    channel_length: float = 0.20
    clamp_length: float = 0.015
    clamp_width: float = 0.030
    clamp_height: float = 0.008
    land_width: float = 0.020
    arc_middle: tuple[float, float] = (0.5, 0.0)  # base frame x, y of the channel's middle
    surface_height: float = 0.10  # base frame z of the fixture's top surface
    ball_diameter: float = 0.010
    ball_stem_length: float = 0.040
    friction: float = 0.12  # ball on strip, nominal
    friction_range: tuple[float, float] = (0.10, 0.15)  # ball on strip, per trial, uniform
    fixture_friction: float = 0.3  # ball on the PLA fixture
    solref: tuple[float, float] = (0.002, 1.0)
    solimp: tuple[float, float, float, float, float] = (0.01, 0.99, 0.0001, 0.5, 2.0)
    seat_tolerance: float = 0.0001  # a segment within 0.1 mm of the channel bottom is seated
    press_force: float = 10.0  # the teacher's push (N), 2.5x the nominal press fit
    run_speed: float = 0.025  # m/s, the teacher's pace along the strip
    stroke_length: float = 0.02  # m, distance between the teacher's waypoints along the strip
    clamp_gap: float = 0.001  # m, how close the teacher brings the ball to a clamp's face

    def __post_init__(self) -> None:
        if self.strip_profile not in PROFILES:
            raise ValueError(f"strip_profile must be one of {', '.join(PROFILES)}, got "
                             f"{self.strip_profile!r}")
        if not 0 < self.crown_height < self.strip_width / 2:
            raise ValueError("crown_height must be in (0, strip_width / 2)")
        if not 0 <= self.channel_recess < self.ball_diameter / 2:
            raise ValueError("channel_recess must be in [0, ball_diameter / 2)")
        if not 0 < self.seat_travel:
            raise ValueError("seat_travel must be positive")
        if not 0 <= self.lead_in < self.tape_thickness:
            raise ValueError("lead_in must be in [0, tape_thickness)")
        if self.press_fit_stages < 1:
            raise ValueError(f"press_fit_stages must be at least 1, got {self.press_fit_stages}")
        if self.n_segments < 1:
            raise ValueError("the channel is too short for one segment between the clamps")

    @property
    def crown_radius(self) -> float:
        """Radius of the crown through the strip's edges and apex, ``(w^2/4 + h^2) / (2 h)``."""
        w, h = self.strip_width, self.crown_height
        return (w * w / 4 + h * h) / (2 * h)

    @property
    def recess(self) -> float:
        """How far the seated tape's edges lie below the fixture surface (m): ``channel_recess``
        in the channel, 0 for the flat tape and the crown (edges flush)."""
        return self.channel_recess if self.strip_profile == "channel" else 0.0

    @property
    def seated_top(self) -> float:
        """Height of the seated tape's highest point above the fixture surface (m): the crown's
        apex, the flat tape's top (0), or minus the channel's recess."""
        return self.crown_height if self.strip_profile == "crown" else -self.recess

    @property
    def n_segments(self) -> int:
        return round((self.channel_length - 2 * self.clamp_length) / self.segment_length)

    @property
    def press_fit(self) -> float:
        """Nominal press-fit force per segment (N), ``F_fit``: what pushes it home."""
        return self.press_fit_per_length * self.segment_length

    def stage_resistance(self) -> np.ndarray:
        """Each stage's share of ``F_fit`` (stages, top first): the mean over the stage of
        ``min(1, (e_0 + x) / t)`` (module docstring), or 1 for a single stage (constant)."""
        n = self.press_fit_stages
        if n == 1:
            return np.ones(1)
        e0, t = self.lead_in, self.tape_thickness
        full = t - e0  # depth from which the whole thickness is engaged

        def integral(a: float, b: float) -> float:  # of min(1, (e0 + x) / t) over [a, b]
            m = min(max(full, a), b)
            return ((e0 + m) ** 2 - (e0 + a) ** 2) / (2 * t) + (b - m)

        edges = np.linspace(0.0, self.seat_travel, n + 1)
        return np.array([integral(a, b) / (b - a) for a, b in itertools.pairwise(edges)])

    @property
    def arc_centre(self) -> np.ndarray:
        """Centre of the channel's arc (base frame x, y); the arc bulges toward -x."""
        return np.array([self.arc_middle[0] + self.arc_radius, self.arc_middle[1]])

    def sag(self, half_length: float) -> float:
        """How far a point ``half_length`` along the tangent from a point of the arc lies off the
        arc (m): ``x^2 / (2 R)``."""
        return half_length * half_length / (2 * self.arc_radius)


@dataclass(frozen=True)
class TrialSample:
    """One trial's draw of the variation model."""

    fixture_offset: tuple[float, float]  # m, horizontal displacement of the fixture
    friction: float  # ball on strip
    press_fit: tuple[float, ...]  # N, per segment
    start_offset: tuple[float, float, float]  # m, start-pose error
    seed: int  # for the sensor noise


def sample_trial(rng: np.random.Generator, nominal: bool = False,
                 params: AdhesiveStripParams = AdhesiveStripParams()) -> TrialSample:
    """Draw one trial's variation (see the module docstring); ``nominal`` gives none."""
    seed = int(rng.integers(2**31 - 1))
    n, f = params.n_segments, params.press_fit
    if nominal:
        return TrialSample((0.0, 0.0), params.friction, (f,) * n, (0.0, 0.0, 0.0), seed)
    return TrialSample(
        fixture_offset=tuple(rng.normal(0.0, 1e-4, 2)),
        friction=float(rng.uniform(*params.friction_range)),
        press_fit=tuple(f * rng.uniform(0.8, 1.2, n)),
        start_offset=tuple(rng.normal(0.0, 2e-4, 3)),
        seed=seed,
    )


def centreline(params: AdhesiveStripParams, s: np.ndarray | float,
               sample: TrialSample | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Points (..., 2) and unit tangents (..., 2) of the channel's centreline at arc length ``s``
    from the start end (``s`` in ``[0, channel_length]``), base frame x, y, fixture displaced by
    ``sample``."""
    s = np.asarray(s, float)
    phi = (s - params.channel_length / 2) / params.arc_radius
    c = params.arc_centre + (np.zeros(2) if sample is None else np.asarray(sample.fixture_offset))
    point = np.stack([c[0] - params.arc_radius * np.cos(phi),
                      c[1] + params.arc_radius * np.sin(phi)], axis=-1)
    tangent = np.stack([np.sin(phi), np.cos(phi)], axis=-1)
    return point, tangent


def lateral_deviation(positions: np.ndarray, params: AdhesiveStripParams,
                      sample: TrialSample | None = None) -> np.ndarray:
    """Signed horizontal distance (m) of ``positions`` (n, 3) from the centreline (positive
    toward the arc's centre, +x near the middle)."""
    c = params.arc_centre + (np.zeros(2) if sample is None else np.asarray(sample.fixture_offset))
    return params.arc_radius - np.hypot(positions[:, 0] - c[0], positions[:, 1] - c[1])


def _yaw_quat(tangent) -> list[float]:
    """Quaternion turning the body's +y onto the horizontal ``tangent``."""
    yaw = math.atan2(-tangent[0], tangent[1])
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def segment_joint_names(params: AdhesiveStripParams) -> list[str]:
    """Names of the segments' stage joints (module docstring), start end first, each segment's
    stages top first: ``strip_seg<i>_<k>``."""
    return [f"strip_seg{i}_{k}" for i in range(params.n_segments)
            for k in range(params.press_fit_stages)]


def add_fixture(spec, params: AdhesiveStripParams, sample: TrialSample | None = None) -> None:
    """Add the fixture (lands, clamps) and the strip segments to the world of ``spec``,
    displaced by the trial's placement error."""
    import mujoco

    box = mujoco.mjtGeom.mjGEOM_BOX
    mu = params.friction if sample is None else sample.friction
    press = (params.press_fit,) * params.n_segments if sample is None else sample.press_fit
    zs, L, cl = params.surface_height, params.segment_length, params.clamp_length
    hard = {"solref": list(params.solref), "solimp": list(params.solimp)}
    fixture = dict(contype=_FIXTURE, conaffinity=_BALL,
                   friction=[params.fixture_friction, 0.005, 1e-4], **hard)
    body = spec.worldbody.add_body(name="fixture")
    # lands beside the channel, one pair of boxes per 10 mm of channel (the clamped ends included)
    n_land = round(params.channel_length / L)
    half = params.strip_width / 2 + params.land_width / 2
    for i in range(n_land):
        (x, y), t = centreline(params, (i + 0.5) * params.channel_length / n_land, sample)
        normal = np.array([-t[1], t[0]])
        for side in (-1, 1):
            px, py = np.array([x, y]) + side * half * normal
            body.add_geom(name=f"land{i}_{'lr'[side > 0]}", type=box,
                          size=[params.land_width / 2, L / 2 + 2e-4, 0.005],
                          pos=[px, py, zs - 0.005], quat=_yaw_quat(t),
                          rgba=[0.6, 0.6, 0.65, 1.0], **fixture)
    for name, s in (("clamp_start", cl / 2), ("clamp_end", params.channel_length - cl / 2)):
        (x, y), t = centreline(params, s, sample)
        body.add_geom(name=name, type=box,
                      size=[params.clamp_width / 2, cl / 2, params.clamp_height / 2],
                      pos=[x, y, zs + params.clamp_height / 2], quat=_yaw_quat(t),
                      rgba=[0.3, 0.3, 0.35, 1.0], **fixture)
    stages = params.press_fit_stages
    step = params.seat_travel / stages
    share = params.stage_resistance()
    names = segment_joint_names(params)
    bottom = {"solref_limit": list(params.solref), "solimp_limit": list(params.solimp)}
    # a stage's end is the tape's bulk meeting the next depth of the fit: the contacts' time
    # constant (stage_timeconst, full impedance from the start); the last stage's end is the
    # channel bottom, a contact with the onset ramp
    stage_end = {"solref_limit": [params.stage_timeconst, 1.0],
                 "solimp_limit": [0.99, 0.99, 0.001, 0.5, 2.0]}
    for i in range(params.n_segments):
        (x, y), t = centreline(params, cl + (i + 0.5) * L, sample)
        # gravcomp: the strip's weight rests on the channel mouth, as the press fit does
        seg = spec.worldbody.add_body(name=f"seg{i}_0", pos=[x, y, zs], quat=_yaw_quat(t),
                                      gravcomp=1.0)
        for k in range(stages):
            if k:
                seg = seg.add_body(name=f"seg{i}_{k}", gravcomp=1.0)
            seg.add_joint(name=names[i * stages + k], type=mujoco.mjtJoint.mjJNT_SLIDE,
                          axis=[0, 0, 1], range=[-step, 0.0],
                          limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                          frictionloss=float(press[i] * share[k]),
                          armature=params.segment_armature,
                          solref_friction=[params.stage_timeconst, 1.0],
                          solimp_friction=[0.9999, 0.9999, 0.001, 0.5, 2.0],
                          **(bottom if k == stages - 1 else stage_end))
            if k < stages - 1:  # the stages above the last carry a share of the tape's mass
                seg.explicitinertial = True
                seg.mass, seg.inertia = params.segment_mass / stages, [1e-9] * 3
        strip = {"contype": _STRIP, "conaffinity": _BALL, "friction": [mu, 0.005, 1e-4],
                 "rgba": [0.9, 0.85, 0.3, 1.0] if i % 2 else [0.85, 0.75, 0.2, 1.0], **hard}
        shapes = _segment_geoms(params, f"seg{i}")
        for g in shapes:
            geom = seg.add_geom(**g, **strip)
            geom.mass = params.segment_mass / stages / len(shapes)


def _segment_geoms(params: AdhesiveStripParams, name: str) -> list[dict]:
    """The collision shapes of one unpressed segment in its body frame (module docstring): the
    crown's capsule along the strip, or the flat tape's box with a ramp cylinder across each
    end, narrowed by the tangent's departure from the arc so that nothing reaches past the
    channel's edges."""
    import mujoco

    L, w = params.segment_length, params.strip_width
    top = params.seat_travel + params.seated_top  # above the surface, unpressed
    if params.strip_profile == "crown":
        r = params.crown_radius
        return [{"name": f"{name}_crown", "type": mujoco.mjtGeom.mjGEOM_CAPSULE,
                 "size": [r, L / 2, 0], "pos": [0, 0, top - r],
                 "quat": [math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0]}]  # axis along body +y
    rho, t = params.ramp_radius, params.tape_thickness
    across = [math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0]  # cylinder axis along body +x
    half_ramp = w / 2 - params.sag(L / 2 + rho)
    tape = {"name": f"{name}_tape", "type": mujoco.mjtGeom.mjGEOM_BOX,
            "size": [w / 2 - params.sag(L / 2), L / 2, t / 2], "pos": [0, 0, top - t / 2]}
    return [tape] + [{"name": f"{name}_ramp{j}", "type": mujoco.mjtGeom.mjGEOM_CYLINDER,
                      "size": [rho, half_ramp, 0], "pos": [0, side * L / 2, top - rho],
                      "quat": across} for j, side in enumerate((-1, 1))]


def seating(scene: SceneView, params: AdhesiveStripParams) -> np.ndarray:
    """How far each segment is pressed in, as a fraction of ``seat_travel`` (1 = on the channel
    bottom), from the scene's segment joints (the sum of each segment's stages)."""
    q = scene.joint_positions(segment_joint_names(params))
    return -q.reshape(params.n_segments, params.press_fit_stages).sum(axis=1) / params.seat_travel


def _judge(record: EpisodeRecord, scene: SceneView, params: AdhesiveStripParams,
           sample: TrialSample) -> Judgement:
    depth = seating(scene, params)
    seated = depth >= 1.0 - params.seat_tolerance / params.seat_travel
    touching = record.p[:, 2] < params.surface_height + params.seat_travel + params.seated_top \
        + 1e-3
    lateral = np.abs(lateral_deviation(record.p[touching], params, sample))
    max_lateral = float(lateral.max()) if lateral.size else 0.0
    off = max_lateral > params.strip_width / 2
    why = [w for w, bad in (("off strip", off), ("not all segments seated", not seated.all()))
           if bad]
    return Judgement(
        success=bool(record.outcome is Outcome.FINISHED and not why),
        reason=", ".join(why) or None,
        measurements={"seated": [bool(x) for x in seated], "seated_fraction": float(seated.mean()),
                      "seating": [round(float(x), 4) for x in depth], "max_lateral": max_lateral,
                      "off_strip": bool(off), "task_done": not why})


def start_pose(params: AdhesiveStripParams) -> tuple[np.ndarray, np.ndarray]:
    """Where demonstrations and executions start: the ball 30 mm above the first segment, its
    centre ``clamp_gap`` + one ball radius from the start clamp's face, pointing down."""
    (x, y), _ = centreline(params, _run_ends(params)[0])
    return np.array([x, y, params.surface_height + 0.03]), np.array(TOOL_DOWN)


def _run_ends(params: AdhesiveStripParams) -> tuple[float, float]:
    """Arc lengths of the ball's centre where the teacher starts and ends pressing: one ball radius
    plus ``clamp_gap`` from each clamp's face (the ball still on the first/last segment)."""
    d = params.clamp_length + params.ball_diameter / 2 + params.clamp_gap
    return d, params.channel_length - d


def demonstration_waypoints(params: AdhesiveStripParams) -> list:
    """The person's intent: come down over the first segment, press it home, run the ball along
    the strip in strokes of about ``stroke_length`` while pressing ``press_force`` down, up to
    ``clamp_gap`` short of the end clamp (the ball is then still over the last segment, which
    sits against the clamp), then lift off.

    The hand aims 1 mm below the seated tape's top (its spring then adds to the push, as the
    peg's teacher aims below the bottom).
    """

    zs = params.surface_height
    z_press = zs + params.seated_top - 0.001
    push = (0.0, 0.0, -params.press_force)
    s0, s1 = _run_ends(params)
    (x0, y0), _ = centreline(params, s0)
    wps = [Waypoint((x0, y0, zs + params.seat_travel + params.seated_top + 0.003), TOOL_DOWN,
                    duration=2.0, hold=0.3),
           Waypoint((x0, y0, z_press), TOOL_DOWN, duration=1.5, push=push, hold=0.7)]
    n = max(math.ceil((s1 - s0) / params.stroke_length), 1)
    stroke = (s1 - s0) / n / params.run_speed
    for k, s in enumerate(np.linspace(s0, s1, n + 1)[1:]):
        (x, y), _ = centreline(params, s)
        wps.append(Waypoint((x, y, z_press), TOOL_DOWN, push=push, duration=stroke,
                            hold=0.7 if k == n - 1 else 0.0))
    (x1, y1), _ = centreline(params, s1)
    wps.append(Waypoint((x1, y1, zs + 0.02), TOOL_DOWN, duration=1.5))
    return wps


def demonstration_force_deviation(demo, dmp, cutoff: float | None = None
                                  ) -> np.ndarray:
    """Largest ``|F_demo - F_d|`` (N) per force axis of demonstration ``demo`` (the wrench its
    sensor delivered) against the force reference of its own ``dmp``: the rule behind
    :data:`TERMINATION`. ``cutoff`` passes the wrench through a low-pass first (Hz; ``None``, the
    default, compares the delivered signal, which is what termination reads)."""
    ref = dmp.rollout(dt=1.0 / demo.sample_rate)
    n = min(len(ref), len(demo.t))
    lowpass = WrenchLowPass(cutoff, 1.0 / demo.sample_rate, demo.wrenches[0])
    filtered = lowpass.filter(demo.wrenches[:n])[:, :3]
    return np.abs(filtered - ref.wrenches[:n, :3]).max(axis=0)


def build_spec(params: AdhesiveStripParams, sample: TrialSample | None = None,
               base_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)):
    """The whole scene: Panda, F/T sensor, ball tool and the fixture with the strip (displaced by
    ``sample``)."""
    from contact_skills.sim.panda import ball_tool, build_scene

    mu = params.friction if sample is None else sample.friction
    r = params.ball_diameter / 2
    tool, tcp = ball_tool(radius=r, stem_length=params.ball_stem_length,
                          mass=7850.0 * 4 / 3 * math.pi * r**3,  # steel
                          solref=params.solref, solimp=params.solimp, friction=(mu, 0.005, 1e-4))
    spec = build_scene(tool=tool, tcp_pos=tcp, base_pos=base_offset,
                       timestep=1e-3 / N_SUBSTEPS,
                       environment=lambda s: add_fixture(s, params, sample))
    ball = spec.geom("tool_ball")
    ball.contype, ball.conaffinity = _BALL, _STRIP | _FIXTURE
    return spec


class AdhesiveStrip(FunctionalTask):
    """The adhesive-strip task (module docstring); :meth:`judge` reads the segments' seating from
    the scene and gives ``seated`` (per segment), ``seated_fraction``, ``seating`` (per segment,
    fraction of the travel), ``max_lateral`` (m, while low enough to touch the strip),
    ``off_strip`` and ``task_done`` (seated and on the strip, however the episode ended)."""

    name = NAME
    params_type = AdhesiveStripParams
    n_substeps = N_SUBSTEPS
    stiffness = STIFFNESS
    limits = LIMITS
    termination = TERMINATION
    teacher_arm = TEACHER_ARM

    sample_fn = sample_trial
    spec_fn = build_spec
    start_fn = start_pose
    waypoints_fn = demonstration_waypoints

    def judge(self, record: EpisodeRecord, scene: SceneView, sample: TrialSample) -> Judgement:
        return _judge(record, scene, self.params, sample)
