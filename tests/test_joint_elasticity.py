"""Elastic joints (robot.panda.add_joint_elasticity, SimulatedPanda(joint_stiffness=...)).

The spring-coupled rotor model is checked against its definition (the linearised two-mass
system's natural frequencies, from scipy's generalised eigenproblem), and its effect is shown on a
first contact at the demonstrations' contact speed: the rigid model, which lumps the rotors into
the links, meets the contact with more mass and hits harder.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import scipy.linalg

from contact_skills.sim import panda
from contact_skills.sim.mujoco_panda import SimulatedPanda

DOWN = np.array([0.0, 1.0, 0.0, 0.0])  # TCP z pointing down (180 deg about x)
STRIP_CONTACT_SPEED = 0.036
"""m/s: the adhesive-strip demonstration's (teacher seed 0) TCP speed in the 20 ms before its
first contact (|F| > 1 N); the peg's is 0.010 m/s."""


def _plate_scene(top: float) -> mujoco.MjSpec:
    """The ball tool over a rigid plate whose top is at height ``top`` (base frame = world)."""
    build, tcp = panda.ball_tool()

    def plate(spec: mujoco.MjSpec) -> None:
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.1, 0.1, 0.01],
                                pos=[0.5, 0.0, top - 0.01], solref=[0.002, 1.0])

    return panda.build_scene(build, tcp, environment=plate, timestep=2.5e-4)


def _first_contact_force(joint_stiffness, *, speed=STRIP_CONTACT_SPEED, top=0.2) -> float:
    """Mean |F| (N) over the first 20 ms of contact, the TCP commanded down at ``speed`` from
    3 mm above a rigid plate (through libfranka's filters, as in every trial): the momentum the
    contact takes out of the arm over the impact, per unit time. (The impact itself lasts about
    one 1 ms sample at the contact's 2 ms time constant, so its sampled peak says little.)"""
    robot = SimulatedPanda(_plate_scene(top), n_substeps=4, joint_stiffness=joint_stiffness)
    p = np.array([0.5, 0.0, top + 0.003])
    robot.reset_to_pose(p, DOWN)
    forces = []
    for _ in range(250):
        p = p - np.array([0.0, 0.0, speed * robot.dt])
        robot.command(p, DOWN)
        forces.append(np.linalg.norm(robot.read_state().wrench[:3]))
        assert robot.error is None
    f = np.array(forces)
    first = int(np.argmax(f > 1.0))
    assert f[first] > 1.0 and first + 20 <= len(f), "the tool did not touch the plate in time"
    return float(f[first : first + 20].mean())


def test_first_contact_hits_softer_with_elastic_joints():
    """At the strip demonstration's contact speed the rigid arm (rotors lumped into the links)
    pushes harder over the first 20 ms of contact than the elastic arm, whose rotors the springs
    decouple from the impact; stiffer springs move it back toward the rigid value."""
    rigid = _first_contact_force(None)
    elastic = _first_contact_force(panda.PANDA_JOINT_STIFFNESS)
    stiff = _first_contact_force(1e5)
    print(f"first 20 ms of contact, mean |F|: rigid {rigid:.1f} N, K=7000 {elastic:.1f} N, "
          f"K=1e5 {stiff:.1f} N")
    assert elastic < 0.85 * rigid
    assert elastic < stiff < rigid


def test_natural_frequencies_match_the_linearised_two_mass_system():
    """Free vibration of the arm (no gravity, no actuation) in one elastic mode: its frequency
    equals sqrt of the generalised eigenvalue of [[K, -K], [-K, K]] against diag(M(q), B)."""
    spec = panda.build_panda()
    k = np.array([9000.0, 8000.0, 7000.0, 6000.0, 5000.0, 4000.0, 3000.0])
    panda.add_joint_elasticity(spec, k, 0.0)
    spec.option.timestep = 1e-5
    spec.option.gravity = [0.0, 0.0, 0.0]
    m = spec.compile()
    m.actuator_gainprm[:, 0] = 0.0  # no motor torque
    d = mujoco.MjData(m)
    link = [m.joint(n).dofadr[0] for n in panda.JOINT_NAMES]
    rotor = [m.joint(n).dofadr[0] for n in panda.ROTOR_NAMES]
    d.qpos[link] = panda.PANDA_Q_REST
    d.qpos[rotor] = panda.PANDA_Q_REST  # springs relaxed
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    idx = link + rotor
    mass = full[np.ix_(idx, idx)]
    K = np.diag(k)
    stiffness = np.block([[K, -K], [-K, K]])
    w2, modes = scipy.linalg.eigh(stiffness, mass)
    j = 10  # an elastic mode in the middle of the spectrum
    omega = np.sqrt(w2[j])
    x0 = 1e-4 * modes[:, j] / np.abs(modes[:, j]).max()
    d.qpos[link] += x0[:7]
    d.qpos[rotor] += x0[7:]
    amp = []
    n = int(3 * 2 * np.pi / omega / m.opt.timestep)  # three periods
    for _ in range(n):
        mujoco.mj_step(m, d)
        x = np.concatenate([d.qpos[link], d.qpos[rotor]]) - np.tile(panda.PANDA_Q_REST, 2)
        amp.append(modes[:, j] @ mass @ x)
    amp = np.array(amp)
    crossings = np.flatnonzero(np.diff(np.sign(amp)) != 0)
    period = 2 * np.mean(np.diff(crossings)) * m.opt.timestep
    assert 2 * np.pi / period == pytest.approx(omega, rel=0.01)


def test_elastic_robot_starts_at_rest_and_holds_its_pose():
    """Reset puts the rotors where the springs carry the arm's weight: holding the start pose,
    the TCP moves by less than 0.1 mm in 0.2 s, as with rigid joints."""
    robot = SimulatedPanda(_plate_scene(0.1), n_substeps=4, joint_stiffness=7000.0)
    assert robot.elastic
    s = robot.reset_to_pose([0.5, 0.0, 0.3], DOWN)
    p0 = s.p.copy()
    for _ in range(200):
        robot.command(p0, DOWN)
    assert np.linalg.norm(robot.read_state().p - p0) < 1e-4


def test_static_stiffness_at_the_link_is_the_rigid_models():
    """The motor PD's stiffness is raised so that it and the spring in series give the joint
    impedance ``kp`` at the link: a constant tool force deflects the elastic and the rigid arm
    alike (within 2 %)."""
    deflection = {}
    for ks in (None, 7000.0):
        robot = SimulatedPanda(_plate_scene(0.1), n_substeps=4, joint_stiffness=ks)
        s = robot.reset_to_pose([0.5, 0.0, 0.3], DOWN)
        p0 = s.p.copy()
        robot.data.xfrc_applied[robot.model.body("tool").id, :3] = [0.0, 0.0, 20.0]
        for _ in range(1500):
            robot.command(p0, DOWN)
        deflection[ks] = robot.read_state().p - p0
    assert np.linalg.norm(deflection[None]) > 1e-4
    assert deflection[7000.0] == pytest.approx(deflection[None], rel=0.02, abs=2e-6)


def test_bad_elasticity_inputs_are_refused():
    with pytest.raises(ValueError, match="one or 7 values"):
        panda.add_joint_elasticity(panda.build_panda(), [1.0, 2.0])
    with pytest.raises(ValueError, match="must be > 0"):
        panda.add_joint_elasticity(panda.build_panda(), 0.0)
    spec = panda.add_joint_elasticity(panda.build_panda())
    with pytest.raises(ValueError, match="already elastic"):
        panda.add_joint_elasticity(spec)
    with pytest.raises(ValueError, match="stiffer than the joint impedance"):
        SimulatedPanda(_plate_scene(0.1), n_substeps=4, joint_stiffness=2000.0)
    with pytest.raises(ValueError, match="needs an MjSpec"):
        SimulatedPanda(_plate_scene(0.1).compile(), n_substeps=4, joint_stiffness=7000.0)


def test_apparent_mass_bounds_are_the_same_for_rigid_and_elastic_models():
    """The elastic model moves the rotors' inertia onto their own joints; the apparent mass
    with and without it (robot.dynamics) is the rigid model's."""
    from contact_skills.sim.dynamics import apparent_mass

    got = {}
    for elastic in (False, True):
        spec = _plate_scene(0.1)
        if elastic:
            panda.add_joint_elasticity(spec)
        m = spec.compile()
        d = mujoco.MjData(m)
        d.qpos[[m.joint(n).qposadr[0] for n in panda.JOINT_NAMES]] = panda.PANDA_Q_REST
        got[elastic] = [apparent_mass(m, d, [0, 0, 1], armature=a) for a in (True, False)]
    assert got[True] == pytest.approx(got[False], rel=1e-9)
    assert got[False][0] > got[False][1]
