"""Peg-in-hole: a 20 mm peg into a 20.5 mm hole, 10 mm deep (the paper's first experiment).

Geometry and why
----------------
- Peg: 20 mm diameter, 50 mm long, with a 1 mm x 45 degree chamfer at its tip (standard practice
  for insertion parts; without it a flat tip meeting a sharp hole edge produces only vertical
  contact normals and nothing guides the peg into a 0.25 mm radial clearance). Built as a convex
  mesh from vertices computed here. Material: PLA (3D-printed, as the paper's end effectors),
  1240 kg/m^3.
- Hole: 20.5 mm diameter, 10 mm deep, walls as a ring of ``n_walls`` boxes whose inner faces are
  the sides of a regular polygon inscribed around the 20.5 mm circle. The bottom is the fixture
  plate's top face. The hole has a sharp edge (no chamfer): the peg carries the chamfer.
  A round peg touches a flat wall where its outward normal is the wall's, so the peg's centre can
  move ``0.25 mm / cos(phi)`` towards a direction ``phi`` off the nearest wall normal: the
  clearance is 0.25 mm along every wall normal and at most ``0.25 / cos(pi / n_walls)`` between
  two (24 walls, the default: 0.2522 mm; 12 walls: 0.2588 mm; the polygon's corners, further
  out than its faces, are never reached by the round peg).
- Collision model (``collision``), two of the same surfaces:

  ``"sectored"`` (the default): the peg's collision shape is cut into ``n_walls`` wedges around
  its axis, one facing each wall (the union is the single mesh's 48-gon exactly), reaching
  ``hole_depth + 5 mm`` up the peg: a point higher up is above the rim at any tilt below 0.3 rad,
  three times the 0.1 rad that terminates an execution. A wedge's bounding box ends at the
  peg's surface, 0.25 mm short of its own wall and further from the others, so MuJoCo's
  mid-phase drops every wedge-wall pair not in contact and a centred peg runs no wall test at
  all (the wedges are symmetric top to bottom, so that their principal axes, which orient the
  boxes, are radial: their top end carries a mirror of the chamfer, 5 mm above where anything
  can touch). The tip face meets the plate through a 9 mm disc (a cylinder, the chamfer's
  inner edge) against a plane at the plate's top: only these two collide with each other, and
  the wedges only with the walls. The visible, inertial peg is the single mesh (no collisions),
  so the mass, the centre of mass and the inertia are the single-mesh scene's. In the same
  24-wall hole, with the peg at the hole bottom and against a wall, this is faster per physics
  step than the single mesh, and a 12-wall hole would be faster still (``bench/control_loop.py``
  prints all three) but is a coarser polygon (0.0066 mm more clearance between wall
  normals, and a first touch of the chamfer 0.035 mm deeper), so the default keeps the 24
  walls: the speed-up may not change the hole.

  ``"single-mesh"`` (the scene before issue 15, :data:`SINGLE_MESH`, 24 walls): one convex
  mesh for the peg against a box plate and the walls. The peg's bounding box overlaps every wall,
  so each physics step runs a mesh-box test per wall.

  ``tests/test_peg_fidelity.py`` probes both: clearance per direction, where the chamfer first
  touches the rim, and the penetration pressed at the demonstration's force.
- Contacts: PLA on PLA. Bulk compliance of the printed peg and fixture (axial stiffness of the
  peg about ``E A / L = 1.5 GPa * 3.1e-4 m^2 / 0.05 m = 1e7 N/m`` at 50 % infill) against an arm
  whose apparent mass at the TCP is a few kg gives a contact time constant ``sqrt(m / k)`` of
  about 1 ms: ``solref = (0.002, 1)`` (2 ms, critically damped). Real contact force starts at
  zero at first touch and grows with penetration (Hertz; Hunt & Crossley 1975 for the damping),
  whereas a linear spring-damper jumps to ``b v`` the moment it touches: ``solimp =
  (0.01, 0.99, 0.0001, 0.5, 2)`` ramps the constraint impedance from 0.01 to 0.99 over the first
  0.1 mm (the roughness of printed layers). A 17 N press then penetrates about 20 um, far below
  the 0.25 mm clearance
  (MuJoCo's default penetrates about 1 mm). To resolve a 2 ms contact the physics runs
  ``N_SUBSTEPS = 8`` steps of 0.125 ms per 1 ms control cycle (MuJoCo needs the time constant to
  span several steps; at one 1 ms step an impact is absorbed in a single step, an impulse). The
  count is the timestep convergence study's choice (``bench/convergence.py``, issue 26; the
  knob ``substeps``): the cheapest setting whose trials' outcomes agree with the next finer
  one's in at least 98 % of them; 4 steps of 0.25 ms, the earlier count, agreed in 95 %.
  Friction 0.3 nominal.
Frames: the hole frame has its origin at the centre of the hole's top opening, z up, in the robot
base frame ``O`` at ``hole_position``.

Trial variation (seeded, per trial), with physically plausible spreads
-------------------------------------------------------------------------
- hole placement: the fixture is re-clamped between trials; Gaussian, 0.1 mm std per horizontal
  axis (a doweled fixture on an optical table repeats to about 0.1 mm);
- friction coefficient: uniform in [0.2, 0.4] (PLA on PLA, surface finish and wear);
- start pose: Gaussian, 0.2 mm std per axis (the robot is jogged to the start by its own
  controller; Panda repeatability is about 0.1 mm, plus the tool mounting); the DMP is rolled
  out from where the robot actually is;
- F/T sensor noise: Gaussian, 0.1 N / 0.005 Nm std (SCHUNK Axia80 resolution), seeded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from contact_skills.runtime.execution import EpisodeRecord, Outcome, TerminationRule
from contact_skills.runtime.task import FunctionalTask, Judgement, SceneView
from contact_skills.tasks.teacher import HumanArm, Waypoint

__all__ = ["COLLISION_MODELS", "NAME", "N_SUBSTEPS", "PEG_FACETS", "SINGLE_MESH", "STIFFNESS",
           "TEACHER_ARM", "TERMINATION", "TOOL_DOWN", "PegInHole", "PegInHoleParams",
           "TrialSample", "add_fixture", "add_peg", "build_spec", "demonstration_waypoints",
           "insertion_depth", "is_success", "peg_vertices", "sample_trial", "start_pose"]

NAME = "peg-in-hole"
N_SUBSTEPS = 8
"""Physics steps per 1 ms control cycle (0.125 ms each), see the module docstring."""
STIFFNESS = (600.0,) * 3 + (13.0,) * 3
"""The paper's peg-in-hole stiffness ``K^p = 600`` N/m, ``K^o = 13`` Nm/rad."""
TERMINATION = TerminationRule(force=math.inf, moment=math.inf)
"""The paper judges this experiment by the final depth only; its force and moment thresholds
(3 N, 1 Nm, defined for the RL episodes) would stop every insertion at first contact, whose
transients exceed 3 N by design of the task. Position (10 mm) and orientation (0.1 rad) deviations
still terminate; excessive force is the robot's own ``cartesian_reflex``."""
TEACHER_ARM = HumanArm()
"""The guiding person: a relaxed arm (:class:`~contact_skills.tasks.teacher.HumanArm` defaults)."""
PEG_FACETS = 48
"""Sides of the polygon that is the peg's cross-section (its flats lie 0.02 mm inside 10 mm)."""
COLLISION_MODELS = ("sectored", "single-mesh")
"""The collision models of :class:`PegInHoleParams` (module docstring)."""
_SIDE_REACH = 0.005
"""How far (m) above the hole's depth the sectored peg's wedges reach up the peg."""
_WALL, _PLATE = 2, 4
"""Collision bits of the sectored scene: wedges meet walls, the tip disc meets the plate."""


@dataclass(frozen=True)
class PegInHoleParams:
    """Dimensions (m), materials and contact parameters of the peg-in-hole scene."""

    peg_diameter: float = 0.020
    peg_length: float = 0.050
    peg_chamfer: float = 0.001
    peg_density: float = 1240.0  # PLA, kg/m^3
    hole_diameter: float = 0.0205
    hole_depth: float = 0.010
    wall_thickness: float = 0.010
    n_walls: int = 24  # the single mesh's hole (module docstring)
    plate_size: tuple[float, float, float] = (0.15, 0.15, 0.01)  # full extents
    hole_position: tuple[float, float, float] = (0.5, 0.0, 0.10)  # top centre in base frame
    friction: float = 0.3  # nominal
    friction_range: tuple[float, float] = (0.2, 0.4)  # per trial, uniform
    solref: tuple[float, float] = (0.002, 1.0)
    solimp: tuple[float, float, float, float, float] = (0.01, 0.99, 0.0001, 0.5, 2.0)
    success_depth_error: float = 0.005  # paper: final z error below 5 mm (hole 10 mm deep)
    collision: str = "sectored"  # or "single-mesh", see the module docstring

    def __post_init__(self) -> None:
        if self.collision not in COLLISION_MODELS:
            raise ValueError(f"collision must be one of {COLLISION_MODELS}, got "
                             f"{self.collision!r}")
        if self.n_walls < 3:
            raise ValueError(f"a hole needs at least 3 walls, got n_walls={self.n_walls}")
        if self.collision == "sectored" and PEG_FACETS % (2 * self.n_walls):
            raise ValueError(f"the sectored peg needs n_walls dividing {PEG_FACETS // 2} (a "
                             f"facet corner facing each wall), got n_walls={self.n_walls}")


SINGLE_MESH = PegInHoleParams(collision="single-mesh", n_walls=24)
"""The scene before issue 15: one mesh for the peg in a 24-wall hole on a box plate."""


@dataclass(frozen=True)
class TrialSample:
    """One trial's draw of the variation model."""

    hole_offset: tuple[float, float]  # m, horizontal displacement of the fixture
    friction: float
    start_offset: tuple[float, float, float]  # m, start-pose error
    seed: int  # for the sensor noise


def sample_trial(rng: np.random.Generator, nominal: bool = False,
                 params: PegInHoleParams | None = None) -> TrialSample:
    """Draw one trial's variation (see the module docstring); ``nominal`` gives none (a nominal
    trial takes the nominal friction). The friction is drawn from ``params.friction_range``."""
    params = params or PegInHoleParams()
    seed = int(rng.integers(2**31 - 1))
    if nominal:
        friction = params.friction
        return TrialSample((0.0, 0.0), friction, (0.0, 0.0, 0.0), seed)
    return TrialSample(
        hole_offset=tuple(rng.normal(0.0, 1e-4, 2)),
        friction=float(rng.uniform(*params.friction_range)),
        start_offset=tuple(rng.normal(0.0, 2e-4, 3)),
        seed=seed,
    )


def peg_vertices(params: PegInHoleParams, n: int = PEG_FACETS) -> np.ndarray:
    """Vertices (3n, 3) of the chamfered peg, in the tool frame: tip centre at the origin, the peg
    extending along +z (towards the flange)."""
    r = params.peg_diameter / 2
    c = params.peg_chamfer
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    ring = np.stack([np.cos(a), np.sin(a), np.zeros(n)], axis=1)
    tip = ring * [r - c, r - c, 0.0]
    shoulder = ring * [r, r, 0.0] + [0.0, 0.0, c]
    top = ring * [r, r, 0.0] + [0.0, 0.0, params.peg_length]
    return np.concatenate([tip, shoulder, top])


def _ring(angles: np.ndarray, radius: float, z: float) -> np.ndarray:
    return np.stack([radius * np.cos(angles), radius * np.sin(angles),
                     np.full(len(angles), z)], axis=1)


def _wedge_vertices(params: PegInHoleParams, k: int) -> np.ndarray:
    """Vertices of the sectored peg's wedge ``k`` (tip at the origin, the peg along +z): the
    facets of :func:`peg_vertices` within ``pi / n_walls`` of the angle ``2 pi k / n_walls``,
    from the axis out, ``hole_depth + _SIDE_REACH`` long, chamfered at both ends."""
    r, c, n = params.peg_diameter / 2, params.peg_chamfer, params.n_walls
    length = params.hole_depth + _SIDE_REACH
    half = PEG_FACETS // (2 * n)  # facets on each side of the corner facing the wall
    a = 2 * np.pi * (k / n + np.arange(-half, half + 1) / PEG_FACETS)
    return np.concatenate([_ring(a, r - c, 0.0), _ring(a, r, c), _ring(a, r, length - c),
                           _ring(a, r - c, length), [[0.0, 0.0, 0.0], [0.0, 0.0, length]]])


def add_peg(spec, tool_body, params: PegInHoleParams, friction: float | None = None) -> np.ndarray:
    """Add the peg to ``tool_body`` (an ``MjsBody`` whose frame is the tool mounting face, z out
    of the flange) and return the TCP offset: the peg tip centre, ``(0, 0, peg_length)``.

    The peg points along the tool body's +z; its tip is the TCP. Its collision shape follows
    ``params.collision`` (module docstring).
    """
    import mujoco

    mesh = mujoco.mjtGeom.mjGEOM_MESH
    name = f"peg_mesh_{id(tool_body)}"
    tip = params.peg_length
    # mesh frame: tip at z = peg_length, peg from z = 0 (mounting face) to z = peg_length
    to_tool = np.array([1.0, 1.0, -1.0])

    def in_tool(vertices: np.ndarray) -> list[float]:
        return (vertices * to_tool + [0.0, 0.0, tip]).ravel().tolist()

    spec.add_mesh(name=name, uservert=in_tool(peg_vertices(params)))
    contact = {"friction": [friction if friction is not None else params.friction, 0.005, 1e-4],
               "solref": list(params.solref), "solimp": list(params.solimp)}
    if params.collision == "single-mesh":
        tool_body.add_geom(name="peg", type=mesh, meshname=name, density=params.peg_density,
                           rgba=[0.9, 0.6, 0.2, 1.0], **contact)
        return np.array([0.0, 0.0, tip])
    tool_body.add_geom(name="peg", type=mesh, meshname=name, density=params.peg_density,
                       contype=0, conaffinity=0, rgba=[0.9, 0.6, 0.2, 1.0])
    for k in range(params.n_walls):
        spec.add_mesh(name=f"{name}_wedge{k}", uservert=in_tool(_wedge_vertices(params, k)))
        wedge = tool_body.add_geom(name=f"peg_wedge{k}", type=mesh, meshname=f"{name}_wedge{k}",
                                   contype=_WALL, conaffinity=0, group=3, **contact)
        wedge.mass = 0.0
    # its own (welded) body: MuJoCo then never pairs the disc with a wall, nor a wedge with the
    # plate, at the level of bodies, before any bounding-box test
    disc_half = params.peg_chamfer / 2
    disc = tool_body.add_body(name="peg_tip").add_geom(
        name="peg_tip_disc", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[params.peg_diameter / 2 - params.peg_chamfer, disc_half, 0.0],
        pos=[0.0, 0.0, tip - disc_half], contype=_PLATE, conaffinity=0, group=3, **contact)
    disc.mass = 0.0
    return np.array([0.0, 0.0, tip])


def add_fixture(spec, params: PegInHoleParams, sample: TrialSample | None = None) -> None:
    """Add the fixture plate with the hole to the world of ``spec``, displaced by the trial's
    placement error."""
    import mujoco

    box = mujoco.mjtGeom.mjGEOM_BOX
    off = (0.0, 0.0) if sample is None else sample.hole_offset
    mu = params.friction if sample is None else sample.friction
    px, py, pz = params.hole_position
    pos = [px + off[0], py + off[1], pz]
    body = spec.worldbody.add_body(name="fixture", pos=pos)
    contact = {"solref": list(params.solref), "solimp": list(params.solimp),
               "friction": [mu, 0.005, 1e-4], "rgba": [0.6, 0.6, 0.65, 1.0]}
    sectored = params.collision == "sectored"
    walls = {"contype": 0, "conaffinity": _WALL} if sectored else {}
    sx, sy, sz = params.plate_size
    d = params.hole_depth
    plate = body.add_geom(name="plate", type=box, size=[sx / 2, sy / 2, sz / 2],
                          pos=[0, 0, -d - sz / 2], **contact)
    if sectored:  # the box is seen; a plane at its top face collides, in its own static body
        plate.contype = plate.conaffinity = 0
        spec.worldbody.add_body(name="fixture_plate", pos=pos).add_geom(
            name="plate_top", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[sx / 2, sy / 2, sz / 2],
            pos=[0, 0, -d], contype=0, conaffinity=_PLATE, group=3, **contact)
    r_in, t, n = params.hole_diameter / 2, params.wall_thickness, params.n_walls
    half_width = (r_in + t) * np.tan(np.pi / n)  # covers the polygon side at the outer radius
    for k in range(n):
        a = 2 * np.pi * k / n
        body.add_geom(name=f"wall{k}", type=box,
                      size=[t / 2, half_width, d / 2],
                      pos=[(r_in + t / 2) * np.cos(a), (r_in + t / 2) * np.sin(a), -d / 2],
                      quat=[np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)], **walls, **contact)


def insertion_depth(tcp_position: np.ndarray, params: PegInHoleParams,
                    sample: TrialSample | None = None) -> float:
    """How far (m) the peg tip is below the hole's top opening, counted only when the tip is
    inside the hole's radius (a peg beside the hole is not inserted, however low it is)."""
    off = (0.0, 0.0) if sample is None else sample.hole_offset
    px, py, pz = params.hole_position
    radial = np.hypot(tcp_position[0] - px - off[0], tcp_position[1] - py - off[1])
    if radial > params.hole_diameter / 2:
        return 0.0
    return float(pz - tcp_position[2])


def is_success(tcp_position: np.ndarray, params: PegInHoleParams,
               sample: TrialSample | None = None) -> bool:
    """The paper's rule: the final z error to the fully inserted depth is below 5 mm."""
    depth = insertion_depth(tcp_position, params, sample)
    return bool(params.hole_depth - depth < params.success_depth_error)


TOOL_DOWN = (0.0, 1.0, 0.0, 0.0)
"""TCP orientation with the tool pointing straight down (180 degrees about x)."""


def start_pose(params: PegInHoleParams) -> tuple[np.ndarray, np.ndarray]:
    """Where demonstrations and executions start: peg tip 50 mm above the hole, pointing down."""
    px, py, pz = params.hole_position
    return np.array([px, py, pz + 0.05]), np.array(TOOL_DOWN)


def demonstration_waypoints(params: PegInHoleParams) -> list:
    """The person's intent (paper Sec. VI-B): approach above the hole, line up just above it,
    insert slowly to the bottom (a careful person slows down for a 0.25 mm clearance), push down a
    bit more to record a proper force, then move back up a little, still inserted."""
    px, py, pz = params.hole_position
    bottom = pz - params.hole_depth
    return [
        Waypoint((px, py, pz + 0.003), TOOL_DOWN, duration=2.5, hold=0.5),
        # aim 2 mm below the bottom: the hand's spring presses once the peg is down
        Waypoint((px, py, bottom - 0.002), TOOL_DOWN, duration=4.0, hold=0.5),
        Waypoint((px, py, bottom - 0.002), TOOL_DOWN, duration=0.5, push=(0.0, 0.0, -15.0),
                 hold=1.5),
        Waypoint((px, py, bottom + 0.003), TOOL_DOWN, duration=1.5, hold=1.0),
    ]


def build_spec(params: PegInHoleParams, sample: TrialSample | None = None,
               base_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)):
    """The whole scene: Panda, F/T sensor, peg, and the fixture (displaced by ``sample``)."""
    from contact_skills.sim.panda import build_scene

    spec = build_scene(tool=None, tcp_pos=(0.0, 0.0, params.peg_length), base_pos=base_offset,
                       timestep=1e-3 / N_SUBSTEPS,
                       environment=lambda s: add_fixture(s, params, sample))
    add_peg(spec, spec.body("tool"), params, None if sample is None else sample.friction)
    return spec



class PegInHole(FunctionalTask):
    """The peg-in-hole task (module docstring).

    :meth:`judge` applies the paper's rule alone (Sec. VI-B: "Success is defined by a final z
    error of < 5 mm"): the peg's final position is inserted (:func:`is_success`), however the
    episode ended. A robot error or a termination after the peg is in is therefore a success by
    this rule; the outcome stays in the result, and the experiments report such trials beside
    the rate (the FCI fault rate is a separate number from the insertion rate). Measurements:
    the final ``depth`` (m) of the tip below the hole's opening, and ``completed`` (the episode
    ran to its end without a robot error or termination).
    """

    name = NAME
    params_type = PegInHoleParams
    n_substeps = N_SUBSTEPS
    stiffness = STIFFNESS
    termination = TERMINATION
    teacher_arm = TEACHER_ARM
    sample_fn = sample_trial
    spec_fn = build_spec
    start_fn = start_pose
    waypoints_fn = demonstration_waypoints

    def judge(self, record: EpisodeRecord, scene: SceneView, sample: TrialSample) -> Judgement:
        inserted = is_success(record.p[-1], self.params, sample)
        return Judgement(success=inserted, reason=None if inserted else "not inserted",
                         measurements={"depth": insertion_depth(record.p[-1], self.params,
                                                                sample),
                                       "completed": record.outcome is Outcome.FINISHED})
