"""Franka Emika Panda model, built in code with ``mujoco.MjSpec`` from published figures; the
same builder gives the Franka Research 3 (``robot="fr3"``).

Nothing here is loaded from a downloaded model; every number comes from a named source:

Kinematics
    Franka's documented modified (Craig) Denavit-Hartenberg parameters (Franka Control Interface
    documentation, "Robot and interface specifications": d1 = 0.333, d3 = 0.316, a4 = 0.0825,
    a5 = -0.0825, d5 = 0.384, a7 = 0.088, flange d = 0.107; alpha = 0, -pi/2, pi/2, pi/2, -pi/2,
    pi/2, pi/2, 0). The same table is in Gaz et al.'s ``Load_Franka_DH.m`` (repository
    ``marcocognetti/FrankaEmikaPandaDynModel``). Body ``link<i>`` is DH frame ``i`` at ``q_i = 0``
    and ``joint<i>`` turns about its z axis, so the flange site is DH frame ``F`` exactly. The
    FCI documentation's current page gives the same table, Craig's convention, for the Franka
    Research 3 kinematic chain (``frankaemika/docs`` ``source/control_parameters.rst``, section
    "Denavit-Hartenberg parameters"), so both robots share this chain.
Flange frame
    Franka's flange frame ``F`` is DH frame 7 translated 0.107 m along z_7, axes parallel to frame
    7 (z out of the flange). The Franka Hand's extra -pi/4 about z (its ``F_T_EE``) is *not*
    applied: there is no hand here; the F/T sensor and the tool are mounted on the bare flange.
Joint limits
    The selected robot's :class:`~contact_skills.robot.models.FrankaLimits` (default
    :data:`~contact_skills.robot.models.PANDA`, FCI documentation "Limits for Panda"; or
    :data:`~contact_skills.robot.models.FR3`): the joint ranges are its position limits, the
    actuators' force ranges its torque limits. Only these differ between the two models.
Link inertial parameters
    C. Gaz, M. Cognetti, A. Oliva, P. Robuffo Giordano, A. De Luca, "Dynamic Identification of the
    Franka Emika Panda Robot With Retrieval of Feasible Parameters Using Penalty-Based
    Optimization", IEEE RA-L 4(4), 2019, supplementary material tables VIII and IX (as listed in the
    authors' ``matlab/ConvertDynPars2VREP/DynPars2VREP.m``): masses, centres of mass in link frame
    ``i`` and barycentric inertia tensors with axes parallel to link frame ``i``. Link 7 is the
    bare link 7 (no hand). Link 1's z centre of mass is not identifiable (it turns about a vertical
    axis on a fixed base) and is 0 as published. The FR3 model reuses these: no identified
    (Gaz-style) parameter set of the FR3 was found. ``franka_description`` ships FR3 inertials
    whose origin (CAD or identification) was not checked; the Panda's set is at least a
    physically consistent, identified one of a robot of the same kinematics and payload class.
F/T sensor
    SCHUNK FTS Axia80 (ATI Axia80-M20): 82 mm diameter, ~25 mm thick (figures quoted in the
    brief; the datasheet itself was not reachable). Mass 0.36 kg as in the ``aic_assets`` Gazebo
    model of the Axia80-M20 (the datasheet weight could not be checked; the mass only enters the
    arm's gravity load, the sensor reading is zeroed for it). Modelled as a solid cylinder.
Not from a source (modelling choices, stated so they can be changed)
    Joint armature (reflected rotor inertia, not part of Gaz et al.'s published set):
    :data:`PANDA_ARMATURE`. Joint elasticity (:func:`add_joint_elasticity`,
    :data:`PANDA_JOINT_STIFFNESS`): no identified value for the Panda was found; the figures are
    the ones Franka's own ``franka_description`` ships. Link collision geometry: capsules between
    joint origins, for viewing only (``contype = conaffinity = 0``: the arm never touches the
    scene, only the tool does).
    No joint friction (the real robot's internal controller compensates most of it).

Frames: the base frame ``O`` is body ``link0``; :func:`build_scene` places it in the world with
``base_pos``/``base_quat`` (the paper's 1 mm base offset). Sites: ``flange`` (frame F, on
``link7``), ``ft_site`` (the sensor's measuring frame on its tool-side face, on body ``tool``),
``tcp`` (tool centre point, on body ``tool``). Sensors: ``ft_force``, ``ft_torque`` (MuJoCo
force/torque sensors at ``ft_site``). Actuators ``act1..act7``: joint torque (their gains are set
by :class:`contact_skills.sim.mujoco_panda.SimulatedPanda`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import mujoco
import numpy as np

from contact_skills.robot.models import FrankaLimits, robot_model

__all__ = [
    "FT_SENSOR_MASS",
    "FT_SENSOR_RADIUS",
    "FT_SENSOR_THICKNESS",
    "JOINT_NAMES",
    "PANDA_ARMATURE",
    "PANDA_COM",
    "PANDA_FLANGE_D",
    "PANDA_INERTIA",
    "PANDA_JOINT_DAMPING",
    "PANDA_JOINT_STIFFNESS",
    "PANDA_MASS",
    "PANDA_MDH",
    "PANDA_Q_REST",
    "ROTOR_NAMES",
    "add_joint_elasticity",
    "attach_tool",
    "ball_tool",
    "build_panda",
    "build_scene",
    "peg_tool",
    "set_contact_params",
]

# --- kinematics: modified DH (Craig), rows (a_{i-1}, d_i, alpha_{i-1}) for joints 1..7 ----------
PANDA_MDH = np.array(
    [
        [0.0, 0.333, 0.0],
        [0.0, 0.0, -np.pi / 2],
        [0.0, 0.316, np.pi / 2],
        [0.0825, 0.0, np.pi / 2],
        [-0.0825, 0.384, -np.pi / 2],
        [0.0, 0.0, np.pi / 2],
        [0.088, 0.0, np.pi / 2],
    ]
)
"""Franka's modified DH table, one row ``(a_{i-1}, d_i, alpha_{i-1})`` per joint ``i``."""
PANDA_FLANGE_D = 0.107
"""Flange frame F: ``d = 0.107`` m along z_7, ``a = alpha = theta = 0``."""

PANDA_Q_REST = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
"""Franka's usual "ready" posture; the IK's null-space pull goes here."""

# --- inertial parameters (Gaz et al. 2019, supplementary tables VIII and IX) ----------------------
PANDA_MASS = np.array([4.970684, 0.646926, 3.228604, 3.587895, 1.225946, 1.666555, 0.735522])
PANDA_COM = np.array(
    [
        [3.875e-03, 2.081e-03, 0.0],
        [-3.141e-03, -2.872e-02, 3.495e-03],
        [2.7518e-02, 3.9252e-02, -6.6502e-02],
        [-5.317e-02, 1.04419e-01, 2.7454e-02],
        [-1.1953e-02, 4.1065e-02, -3.8437e-02],
        [6.0149e-02, -1.4117e-02, -1.0517e-02],
        [1.0517e-02, -4.252e-03, 6.1597e-02],
    ]
)
"""Centre of mass of link ``i`` in link frame ``i`` (m)."""
PANDA_INERTIA = np.array(
    [  # Ixx, Ixy, Ixz, Iyy, Iyz, Izz about the centre of mass, axes of link frame i (kg m^2)
        [7.0337e-01, -1.3900e-04, 6.7720e-03, 7.0661e-01, 1.9169e-02, 9.1170e-03],
        [7.9620e-03, -3.9250e-03, 1.0254e-02, 2.8110e-02, 7.0400e-04, 2.5995e-02],
        [3.7242e-02, -4.7610e-03, -1.1396e-02, 3.6155e-02, -1.2805e-02, 1.0830e-02],
        [2.5853e-02, 7.7960e-03, -1.3320e-03, 1.9552e-02, 8.6410e-03, 2.8323e-02],
        [3.5549e-02, -2.1170e-03, -4.0370e-03, 2.9474e-02, 2.2900e-04, 8.6270e-03],
        [1.9640e-03, 1.0900e-04, -1.1580e-03, 4.3540e-03, 3.4100e-04, 5.4330e-03],
        [1.2516e-02, -4.2800e-04, -1.1960e-03, 1.0027e-02, -7.4100e-04, 4.8150e-03],
    ]
)
PANDA_ARMATURE = np.array([0.1, 0.1, 0.1, 0.1, 0.05, 0.05, 0.05])
"""Reflected rotor inertia per joint (kg m^2). A modelling choice, not an identified value."""
PANDA_JOINT_STIFFNESS = np.full(7, 7000.0)
"""Torsional stiffness of each joint's drive between rotor and link (Nm/rad), for
:func:`add_joint_elasticity`. No identified Panda value was found (Gaz et al. 2019 identify a
rigid model). Franka's ``franka_description`` (``robots/fer/dynamics.yaml``, first published
2023-12-18, and the FER URDF of ``franka_ros``) gives ``K="7000"`` on every joint, units not
stated (read as Nm/rad). Harmonic Drive's CSF catalogue puts sizes 20-32 at 1.3-7.8 x 10^4 Nm/rad
(table 42, ratio 50); the torque sensor in series makes the joint softer than its gear, so 7000
is a plausible order of magnitude, not a measurement. Swept by the ``joint_stiffness`` knob."""
PANDA_JOINT_DAMPING = np.full(7, 1.0)
"""Damping of each joint's spring (Nm s/rad): ``franka_description``'s ``D="1"`` beside ``K``
(same file, same caveat)."""
ROTOR_NAMES = tuple(f"rotor{i}" for i in range(1, 8))
"""Bodies and hinge joints of the rotors that :func:`add_joint_elasticity` adds."""

# --- F/T sensor ---------------------------------------------------------------------------------
FT_SENSOR_MASS = 0.36
FT_SENSOR_RADIUS = 0.041
FT_SENSOR_THICKNESS = 0.025

JOINT_NAMES = tuple(f"joint{i}" for i in range(1, 8))

_LINK_RADIUS = (0.06, 0.06, 0.06, 0.055, 0.055, 0.05, 0.045, 0.045)
_ARM_RGBA = (0.92, 0.92, 0.92, 1.0)


def _quat_x(alpha: float) -> list[float]:
    return [float(np.cos(alpha / 2)), float(np.sin(alpha / 2)), 0.0, 0.0]


def _visual(body: mujoco.MjsBody, **kw) -> mujoco.MjsGeom:
    g = body.add_geom(contype=0, conaffinity=0, group=1, rgba=list(_ARM_RGBA), **kw)
    g.mass = 0.0
    return g


def build_panda(
    *,
    armature: Sequence[float] | None = None,
    with_ft_sensor: bool = True,
    name: str = "panda",
    robot: str | FrankaLimits = "panda",
) -> mujoco.MjSpec:
    """A Panda (or the ``robot`` named) on a fixed base (body ``link0`` at the world origin), up
    to the F/T sensor.

    Returns an ``MjSpec`` with bodies ``link0..link7``, hinge joints ``joint1..joint7`` (limited
    to the robot's FCI position limits), the ``flange`` site, the sensor body ``ft_sensor`` and an
    empty body ``tool`` on its tool-side face carrying the site ``ft_site`` and the F/T sensors;
    :func:`attach_tool` fills ``tool`` and places the ``tcp`` site. Timestep 1 ms, integrator
    ``implicitfast``. ``with_ft_sensor=False`` mounts ``tool`` straight on the flange.
    ``robot`` is a name of :data:`~contact_skills.robot.models.ROBOT_MODELS` or a
    :class:`~contact_skills.robot.models.FrankaLimits`; it sets the joint ranges and the
    actuators' torque limits (the kinematics and inertias are shared, see the module docstring).
    """
    limits = robot_model(robot)
    arm = PANDA_ARMATURE if armature is None else np.asarray(armature, float)
    spec = mujoco.MjSpec()
    spec.modelname = name
    spec.option.timestep = 1e-3
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.compiler.autolimits = True
    spec.compiler.degree = False  # joint ranges in rad
    link7 = _add_arm(spec, arm, limits)
    _add_sensor_and_tool(spec, link7, with_ft_sensor)
    _add_actuators(spec, limits)
    return spec


def _add_arm(spec: mujoco.MjSpec, arm: np.ndarray, limits: FrankaLimits) -> mujoco.MjsBody:
    """Base, links 1-7 with their joints and inertials, link visuals and the flange site; returns
    link 7."""
    base = spec.worldbody.add_body(name="link0")
    # Base: a housing around joint 1's motor, plus a foot. Mass irrelevant (welded to the world).
    _visual(base, type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.09, 0.06, 0], pos=[0, 0, 0.06])
    _visual(base, type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[_LINK_RADIUS[0], 0, 0],
            fromto=[0, 0, 0.06, 0, 0, 0.333 - 0.19])

    parent = base
    for i, (a, d, alpha) in enumerate(PANDA_MDH):
        # Frame i = RotX(alpha_{i-1}) TransX(a_{i-1}) TransZ(d_i) RotZ(q_i) relative to frame i-1.
        pos = [a, -d * np.sin(alpha), d * np.cos(alpha)]
        body = parent.add_body(name=f"link{i + 1}", pos=[float(x) for x in pos],
                               quat=_quat_x(alpha))
        body.explicitinertial = True
        body.mass = float(PANDA_MASS[i])
        body.ipos = [float(x) for x in PANDA_COM[i]]
        ixx, ixy, ixz, iyy, iyz, izz = (float(x) for x in PANDA_INERTIA[i])
        body.fullinertia = [ixx, iyy, izz, ixy, ixz, iyz]
        body.add_joint(
            name=JOINT_NAMES[i],
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=[0, 0, 1],
            range=[float(limits.q_min[i]), float(limits.q_max[i])],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            armature=float(arm[i]),
        )
        r = _LINK_RADIUS[i + 1]
        _visual(body, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[r, 0, 0])
        parent = body

    # Capsules from each joint origin to the next one, in the parent link's frame.
    for i in range(6):
        link = spec.body(f"link{i + 1}")
        child = spec.body(f"link{i + 2}")
        p = np.asarray(child.pos, float)
        if np.linalg.norm(p) > 1e-9:
            _visual(link, type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[_LINK_RADIUS[i + 1], 0, 0],
                    fromto=[0, 0, 0, *[float(x) for x in p]])
    link7 = spec.body("link7")
    _visual(link7, type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.04, PANDA_FLANGE_D / 2, 0],
            pos=[0, 0, PANDA_FLANGE_D / 2])
    link7.add_site(name="flange", pos=[0, 0, PANDA_FLANGE_D], size=[0.005, 0, 0])
    return link7


def _add_sensor_and_tool(spec: mujoco.MjSpec, link7: mujoco.MjsBody, with_ft_sensor: bool) -> None:
    """The F/T sensor body on the flange (optional), the empty ``tool`` body on its tool side
    with the measuring site, and the force/torque sensors."""
    if with_ft_sensor:
        sensor = link7.add_body(name="ft_sensor", pos=[0, 0, PANDA_FLANGE_D])
        sensor.explicitinertial = True
        sensor.mass = FT_SENSOR_MASS
        r, h = FT_SENSOR_RADIUS, FT_SENSOR_THICKNESS
        sensor.ipos = [0, 0, h / 2]
        ir = FT_SENSOR_MASS * (3 * r * r + h * h) / 12
        sensor.inertia = [ir, ir, FT_SENSOR_MASS * r * r / 2]
        g = sensor.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[r, h / 2, 0],
                            pos=[0, 0, h / 2], contype=0, conaffinity=0, group=1,
                            rgba=[0.25, 0.25, 0.3, 1])
        g.mass = 0.0
        tool = sensor.add_body(name="tool", pos=[0, 0, h])
    else:
        tool = link7.add_body(name="tool", pos=[0, 0, PANDA_FLANGE_D])
    tool.add_site(name="ft_site", size=[0.004, 0, 0])
    tool.add_site(name="tool_mount", size=[0.001, 0, 0])

    spec.add_sensor(name="ft_force", type=mujoco.mjtSensor.mjSENS_FORCE,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname="ft_site")
    spec.add_sensor(name="ft_torque", type=mujoco.mjtSensor.mjSENS_TORQUE,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname="ft_site")


def _add_actuators(spec: mujoco.MjSpec, limits: FrankaLimits) -> None:
    """Joint torque actuators ``act1..act7``, force-limited to the robot's torque limits (their
    PD gains are set by the simulated robot)."""
    for i, jn in enumerate(JOINT_NAMES):
        spec.add_actuator(
            name=f"act{i + 1}",
            target=jn,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED,
            biastype=mujoco.mjtBias.mjBIAS_AFFINE,
            gainprm=[1.0] + [0.0] * 9,
            biasprm=[0.0] * 10,
            forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            forcerange=[-float(limits.tau_max[i]), float(limits.tau_max[i])],
        )


def add_joint_elasticity(spec: mujoco.MjSpec, stiffness: Sequence[float] | None = None,
                         damping: Sequence[float] | None = None) -> mujoco.MjSpec:
    """Make every arm joint elastic: a rotor coupled to its link by a spring-damper.

    Spong's reduced elastic-joint model (M. W. Spong, "Modeling and control of elastic joint
    robots", ASME J. Dyn. Syst. Meas. Control 109(4), 1987): the rotor's kinetic energy is that
    of its own spin only, so each rotor is a hinge joint ``rotor<i>`` on its own world-fixed body
    whose inertia is the joint's reflected rotor inertia (its ``armature``, moved off the link
    joint), and the link and rotor are coupled by a fixed tendon ``spring<i>`` of length
    ``theta_i - q_i`` with ``stiffness`` and ``damping`` (one value for every joint, or 7)::

        M(q) q'' + c(q, q') + g(q) = K (theta - q) + D (theta' - q') + tau_ext
        B theta''                  = tau_m - K (theta - q) - D (theta' - q')

    The actuators ``act<i>`` now drive the rotors (``tau_m``). Rotors are appended after the
    scene's other bodies, so the qpos addresses of existing joints do not move. Defaults:
    :data:`PANDA_JOINT_STIFFNESS`, :data:`PANDA_JOINT_DAMPING`. Returns ``spec`` (in place).
    """
    try:
        k = np.broadcast_to(PANDA_JOINT_STIFFNESS if stiffness is None else stiffness, 7)
        d = np.broadcast_to(PANDA_JOINT_DAMPING if damping is None else damping, 7)
        k, d = k.astype(float), d.astype(float)
    except ValueError:
        raise ValueError(f"joint stiffness and damping take one or 7 values, got {stiffness!r} "
                         f"and {damping!r}") from None
    if not (np.all(k > 0) and np.all(d >= 0)):
        raise ValueError(f"joint stiffness must be > 0 and damping >= 0, got {k.tolist()} and "
                         f"{d.tolist()}")
    if spec.body(ROTOR_NAMES[0]) is not None:
        raise ValueError("the arm's joints are already elastic")
    for i, jn in enumerate(JOINT_NAMES):
        link_joint = spec.joint(jn)
        rotor = spec.worldbody.add_body(name=ROTOR_NAMES[i])
        rotor.explicitinertial = True
        rotor.mass = 1e-6  # MuJoCo wants a positive mass; the rotor's inertia is its armature
        rotor.inertia = [1e-9, 1e-9, 1e-9]
        rotor.add_joint(name=ROTOR_NAMES[i], type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1],
                        armature=float(link_joint.armature))
        link_joint.armature = 0.0
        spring = spec.add_tendon(name=f"spring{i + 1}", stiffness=float(k[i]),
                                 damping=float(d[i]), springlength=[0.0, 0.0])
        spring.wrap_joint(ROTOR_NAMES[i], 1.0)
        spring.wrap_joint(jn, -1.0)
        spec.actuator(f"act{i + 1}").target = ROTOR_NAMES[i]
    return spec


ToolBuilder = Callable[[mujoco.MjsBody], None]


def attach_tool(
    spec: mujoco.MjSpec,
    tool: ToolBuilder | mujoco.MjSpec | None,
    tcp_pos: Sequence[float] = (0.0, 0.0, 0.0),
    tcp_quat: Sequence[float] = (1.0, 0.0, 0.0, 0.0),
    *,
    prefix: str = "tool_",
) -> mujoco.MjSpec:
    """Mount a tool on the sensor's tool side and place the ``tcp`` site.

    ``tool`` is either a callable ``build(body)`` that adds geoms (and child bodies) to the body
    ``tool`` (whose frame is the sensor's tool-side face, z away from the robot), or an ``MjSpec``
    whose world-body children are attached there with ``spec.attach`` (names get ``prefix``).
    Everything mounted this way is below the F/T sensor and so is what the sensor measures.
    ``tcp_pos``/``tcp_quat`` place the tool centre point in the ``tool`` frame.
    Returns ``spec`` (modified in place).
    """
    body = spec.body("tool")
    if body is None:
        raise ValueError("spec has no body 'tool'; build it with build_panda()")
    if spec.site("tcp") is not None:
        raise ValueError("a tool is already attached (site 'tcp' exists)")
    if isinstance(tool, mujoco.MjSpec):
        spec.attach(tool, prefix=prefix, site=spec.site("tool_mount"))
    elif tool is not None:
        tool(body)
    body.add_site(name="tcp", pos=[float(x) for x in tcp_pos], quat=[float(x) for x in tcp_quat],
                  size=[0.003, 0, 0], rgba=[1, 0, 0, 1])
    return spec


def peg_tool(
    radius: float = 0.005,
    length: float = 0.05,
    *,
    mass: float = 0.05,
    adapter_length: float = 0.01,
    solref: Sequence[float] | None = None,
    solimp: Sequence[float] | None = None,
    friction: Sequence[float] | None = None,
) -> tuple[ToolBuilder, tuple[float, float, float]]:
    """A cylindrical peg on a short adapter; returns ``(builder, tcp_pos)`` with the TCP at the tip.

    The adapter (an 80 mm disc, ``adapter_length`` thick, arm-side, never collides) is followed by
    the peg along +z; the TCP sits at the peg's tip centre. ``mass`` is the peg's.
    """

    def build(body: mujoco.MjsBody) -> None:
        ad = body.add_geom(name="tool_adapter", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                           size=[0.035, adapter_length / 2, 0], pos=[0, 0, adapter_length / 2],
                           contype=0, conaffinity=0, rgba=[0.2, 0.5, 0.8, 1])
        ad.mass = 0.05
        g = body.add_geom(name="tool_peg", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                          size=[radius, length / 2, 0], pos=[0, 0, adapter_length + length / 2],
                          rgba=[0.8, 0.6, 0.2, 1])
        g.mass = mass
        _contact(g, solref, solimp, friction)

    return build, (0.0, 0.0, adapter_length + length)


def ball_tool(
    radius: float = 0.01,
    stem_length: float = 0.04,
    *,
    mass: float = 0.05,
    solref: Sequence[float] | None = None,
    solimp: Sequence[float] | None = None,
    friction: Sequence[float] | None = None,
) -> tuple[ToolBuilder, tuple[float, float, float]]:
    """A ball on a stem; returns ``(builder, tcp_pos)`` with the TCP at the ball's lowest point."""

    def build(body: mujoco.MjsBody) -> None:
        st = body.add_geom(name="tool_stem", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                           size=[0.006, 0, 0], fromto=[0, 0, 0, 0, 0, stem_length],
                           contype=0, conaffinity=0, rgba=[0.2, 0.5, 0.8, 1])
        st.mass = 0.02
        g = body.add_geom(name="tool_ball", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[radius, 0, 0],
                          pos=[0, 0, stem_length + radius], rgba=[0.8, 0.6, 0.2, 1])
        g.mass = mass
        _contact(g, solref, solimp, friction)

    return build, (0.0, 0.0, stem_length + 2 * radius)


def _contact(g, solref, solimp, friction) -> None:
    if solref is not None:
        g.solref = [float(x) for x in solref]
    if solimp is not None:
        g.solimp = [float(x) for x in solimp]
    if friction is not None:
        g.friction = [float(x) for x in friction]


def build_scene(
    tool: ToolBuilder | mujoco.MjSpec | None = None,
    tcp_pos: Sequence[float] = (0.0, 0.0, 0.0),
    tcp_quat: Sequence[float] = (1.0, 0.0, 0.0, 0.0),
    *,
    environment: Callable[[mujoco.MjSpec], None] | None = None,
    base_pos: Sequence[float] = (0.0, 0.0, 0.0),
    base_quat: Sequence[float] = (1.0, 0.0, 0.0, 0.0),
    timestep: float = 1e-3,
    solref: Sequence[float] | None = None,
    solimp: Sequence[float] | None = None,
    friction: Sequence[float] | None = None,
    armature: Sequence[float] | None = None,
    with_ft_sensor: bool = True,
    robot: str | FrankaLimits = "panda",
) -> mujoco.MjSpec:
    """Panda (or the ``robot`` named, see :func:`build_panda`) + F/T sensor + tool + the task's
    fixtures, as an ``MjSpec`` ready to compile.

    ``environment(spec)`` adds fixture bodies/geoms to ``spec.worldbody`` (world frame; the
    robot base frame ``O`` is at ``base_pos``/``base_quat`` in the world). ``solref``, ``solimp``
    and ``friction``, when given, are written to every geom that can collide (the tool's and the
    fixtures'), after ``environment`` has run; MuJoCo mixes the two geoms' values per contact.
    """
    spec = build_panda(armature=armature, with_ft_sensor=with_ft_sensor, robot=robot)
    spec.option.timestep = float(timestep)
    spec.body("link0").pos = [float(x) for x in base_pos]
    spec.body("link0").quat = [float(x) for x in base_quat]
    attach_tool(spec, tool, tcp_pos, tcp_quat)
    if environment is not None:
        environment(spec)
    for g in spec.geoms:
        if g.contype or g.conaffinity:
            _contact(g, solref, solimp, friction)
    return spec


def set_contact_params(
    model: mujoco.MjModel,
    *,
    solref: Sequence[float] | None = None,
    solimp: Sequence[float] | None = None,
    friction: Sequence[float] | None = None,
    geoms: Sequence[int] | None = None,
) -> None:
    """Change contact parameters of a compiled model in place (default: every collidable geom)."""
    if geoms is None:
        geoms = np.flatnonzero((model.geom_contype != 0) | (model.geom_conaffinity != 0))
    for gid in geoms:
        if solref is not None:
            model.geom_solref[gid] = solref
        if solimp is not None:
            model.geom_solimp[gid, : len(solimp)] = solimp
        if friction is not None:
            model.geom_friction[gid] = friction
