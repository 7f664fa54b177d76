"""Published limits of the Franka robots this project drives; imports no MuJoCo.

The numbers a robot enforces are defined here once and read by everything that needs them: the
MjSpec model (:mod:`.panda`: joint ranges and actuator torque limits), the simulated robot
(:mod:`.mujoco_panda`: IK joint clamp, torque clip) and the FCI checks (:mod:`.limits`:
:class:`~contact_skills.robot.limits.LimitSpec` defaults). Each robot is one
:class:`FrankaLimits` instance, not a copy of the tables: :data:`PANDA` (the paper's robot and
every default) and :data:`FR3` (Franka Research 3), looked up by name with :func:`robot_model`
so that a scene, a simulated robot or a limit check can be asked for ``"fr3"`` in one word.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

__all__ = ["FR3", "PANDA", "ROBOT_MODELS", "FrankaLimits", "robot_model"]


@dataclass(frozen=True)
class FrankaLimits:
    """A Franka robot's joint-space and Cartesian limits, SI units, as Franka publishes them.

    Joint quantities are per joint (7 values, joint 1 first); Cartesian ones bound the norm of
    the translational or rotational quantity of the end effector. These are the datasheet values
    the robot enforces, before libfranka's rate limiter subtracts its safety margins.
    """

    name: str
    """Robot name as Franka uses it."""
    q_min: tuple[float, ...]
    """Lower joint position limits (rad)."""
    q_max: tuple[float, ...]
    """Upper joint position limits (rad)."""
    dq_max: tuple[float, ...]
    """Joint velocity limits (rad/s)."""
    ddq_max: tuple[float, ...]
    """Joint acceleration limits (rad/s^2)."""
    dddq_max: tuple[float, ...]
    """Joint jerk limits (rad/s^3)."""
    tau_max: tuple[float, ...]
    """Joint torque limits (Nm)."""
    dtau_max: tuple[float, ...]
    """Joint torque rate limits (Nm/s)."""
    max_translational_velocity: float
    """End-effector translational velocity (m/s)."""
    max_translational_acceleration: float
    """End-effector translational acceleration (m/s^2)."""
    max_translational_jerk: float
    """End-effector translational jerk (m/s^3)."""
    max_rotational_velocity: float
    """End-effector rotational velocity (rad/s)."""
    max_rotational_acceleration: float
    """End-effector rotational acceleration (rad/s^2)."""
    max_rotational_jerk: float
    """End-effector rotational jerk (rad/s^3)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple) and len(v) != 7:
                raise ValueError(f"{f.name} needs one value per joint (7), got {len(v)}")
        if any(lo >= hi for lo, hi in zip(self.q_min, self.q_max, strict=True)):
            raise ValueError("q_min must be below q_max for every joint")


PANDA = FrankaLimits(
    name="Panda",
    q_min=(-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973),
    q_max=(2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973),
    dq_max=(2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61),
    ddq_max=(15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0),
    dddq_max=(7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0),
    tau_max=(87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0),
    dtau_max=(1000.0,) * 7,
    max_translational_velocity=1.7,
    max_translational_acceleration=13.0,
    max_translational_jerk=6500.0,
    max_rotational_velocity=2.5,
    max_rotational_acceleration=25.0,
    max_rotational_jerk=12500.0,
)
"""Franka Emika Panda.

Source: Franka Control Interface documentation, "Robot and interface specifications", section
"Limits for Panda": joint space (q_min/q_max, velocity 2.175 rad/s for joints 1-4 and 2.61 rad/s
for joints 5-7, acceleration, jerk, torque 87 Nm for joints 1-4 and 12 Nm for joints 5-7,
torque rate 1000 Nm/s) and Cartesian space (translation 1.7 m/s, 13 m/s^2, 6500 m/s^3; rotation
2.5 rad/s, 25 rad/s^2, 12500 rad/s^3). libfranka's ``include/franka/rate_limiting.h``
(``kMaxJointJerk``, ``kMaxJointAcceleration``, ``kMaxTranslationalVelocity``, ...) starts from the
same numbers before subtracting its margins, except the translational velocity, where libfranka
0.9.2's limiter starts from 2.0 m/s (so a command it passes can still break the 1.7 m/s check, as
on the real robot). The elbow limits are not listed: no elbow is
commanded here.
"""

FR3 = FrankaLimits(
    name="Franka Research 3",
    q_min=(-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159),
    q_max=(2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159),
    dq_max=(2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26),
    ddq_max=(10.0,) * 7,
    dddq_max=(5000.0,) * 7,
    tau_max=(87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0),
    dtau_max=(1000.0,) * 7,
    max_translational_velocity=3.0,
    max_translational_acceleration=9.0,
    max_translational_jerk=4500.0,
    max_rotational_velocity=2.5,
    max_rotational_acceleration=17.0,
    max_rotational_jerk=8500.0,
)
"""Franka Research 3 (FR3), the Panda's successor, driven through libfranka >= 0.10.

Source: Franka Control Interface documentation, "Robot and interface specifications", section
"Limits for Franka Research 3" (``frankaemika/docs`` ``source/control_parameters.rst`` and
``source/control-parameters-joint-fr3.csv``): joint space (position limits, velocity 2.62 rad/s
for joints 1-4 and 5.26, 4.18, 5.26 rad/s for joints 5-7, acceleration 10 rad/s^2 and jerk
5000 rad/s^3 for every joint, torque and torque rate as the Panda's) and Cartesian space
(translation 3.0 m/s, 9 m/s^2, 4500 m/s^3; rotation 2.5 rad/s, 17 rad/s^2, 8500 rad/s^3).
So the FR3 may move faster in translation than the Panda but accelerates and jerks less in
Cartesian space and at every joint but joints 2 (more) and 3 (the same): a command the Panda
accepts can break the FR3's limits and the other way round, which is why the checks are chosen
per robot.

The joint velocity limits here are the *constant* ones of the table. The FCI documentation
states that the FR3's velocity limit depends on the joint position (it narrows toward each
joint's end of travel; libfranka >= 0.11 computes it in ``computeUpperLimitsJointVelocity`` /
``computeLowerLimitsJointVelocity``), and suggests narrower "rectangular" limits for planners;
neither is modelled, so near the end of a joint's travel the real FR3 can stop a motion these
limits pass. Elbow limits are not listed: no elbow is commanded here.
"""

ROBOT_MODELS: dict[str, FrankaLimits] = {"panda": PANDA, "fr3": FR3}
"""The robots by the name a caller selects them with (``robot="fr3"``)."""


def robot_model(name: str | FrankaLimits) -> FrankaLimits:
    """The limits of the robot called ``name`` (a key of :data:`ROBOT_MODELS`).

    A :class:`FrankaLimits` is returned as it is, so that a function taking ``robot`` accepts a
    name or a custom set of limits alike.

    Raises
    ------
    ValueError
        For an unknown name; the message lists the known ones.
    """
    if isinstance(name, FrankaLimits):
        return name
    try:
        return ROBOT_MODELS[name]
    except KeyError:
        raise ValueError(
            f"unknown robot {name!r}; known robots are {sorted(ROBOT_MODELS)}"
        ) from None
