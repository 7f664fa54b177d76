"""The MjSpec Panda against Franka's published kinematics and the cited parameter sets."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from contact_skills.core.spatial import matrix_to_quat, orientation_error
from contact_skills.sim import panda

# Franka's modified DH table (FCI documentation), written out again here on purpose: the test
# must not trust the module's own table. Rows (a_{i-1}, d_i, alpha_{i-1}); last row is the flange.
MDH = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -np.pi / 2),
    (0.0, 0.316, np.pi / 2),
    (0.0825, 0.0, np.pi / 2),
    (-0.0825, 0.384, -np.pi / 2),
    (0.0, 0.0, np.pi / 2),
    (0.088, 0.0, np.pi / 2),
    (0.0, 0.107, 0.0),
]
Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])


def mdh_transform(a: float, d: float, alpha: float, theta: float) -> np.ndarray:
    """Craig's convention: RotX(alpha) TransX(a) RotZ(theta) TransZ(d)."""
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array(
        [
            [ct, -st, 0.0, a],
            [st * ca, ct * ca, -sa, -d * sa],
            [st * sa, ct * sa, ca, d * ca],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def dh_flange(q: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    for i, (a, d, alpha) in enumerate(MDH):
        t = t @ mdh_transform(a, d, alpha, q[i] if i < 7 else 0.0)
    return t


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return panda.build_panda().compile()


def test_flange_pose_matches_published_dh(model):
    d = mujoco.MjData(model)
    sid = model.site("flange").id
    rng = np.random.default_rng(0)
    for _ in range(200):
        q = rng.uniform(Q_MIN, Q_MAX)
        d.qpos[:7] = q
        mujoco.mj_kinematics(model, d)
        t = dh_flange(q)
        np.testing.assert_allclose(d.site_xpos[sid], t[:3, 3], atol=1e-6)
        r = d.site_xmat[sid].reshape(3, 3)
        np.testing.assert_allclose(r, t[:3, :3], atol=1e-9)
        assert orientation_error(matrix_to_quat(r), matrix_to_quat(t[:3, :3])) < 1e-6


def test_ready_pose_flange_position(model):
    # The flange in Franka's "ready" posture, known from the DH table: (0.3069, 0, 0.5903).
    d = mujoco.MjData(model)
    d.qpos[:7] = panda.PANDA_Q_REST
    mujoco.mj_kinematics(model, d)
    np.testing.assert_allclose(d.site_xpos[model.site("flange").id], [0.30689, 0.0, 0.59028],
                               atol=1e-4)


def test_limits_and_inertials_are_the_cited_values(model):
    for i in range(7):
        j = model.joint(f"joint{i + 1}")
        assert j.type[0] == mujoco.mjtJoint.mjJNT_HINGE
        assert model.jnt_limited[j.id]
        np.testing.assert_allclose(model.jnt_range[j.id], [Q_MIN[i], Q_MAX[i]])
        act = model.actuator(f"act{i + 1}")
        assert act.forcerange[1] == [87, 87, 87, 87, 12, 12, 12][i]
        b = model.body(f"link{i + 1}")
        np.testing.assert_allclose(b.mass, panda.PANDA_MASS[i])
        np.testing.assert_allclose(b.ipos, panda.PANDA_COM[i], atol=1e-12)
    # Total arm mass of Gaz et al.'s set (links 1-7) is 16.06 kg.
    assert abs(panda.PANDA_MASS.sum() - 16.063) < 1e-3


def test_arm_never_collides_and_tool_is_below_sensor():
    tb, tcp = panda.peg_tool(radius=0.005, length=0.04)
    m = panda.build_scene(tb, tcp, solref=(0.003, 1.0)).compile()
    tool = m.body("tool").id
    for g in range(m.ngeom):
        body = m.geom_bodyid[g]
        collides = m.geom_contype[g] or m.geom_conaffinity[g]
        if collides:
            assert body == tool and m.geom(g).name == "tool_peg"
            np.testing.assert_allclose(m.geom_solref[g], [0.003, 1.0])
    # tcp is at the peg tip: flange + sensor thickness + adapter + peg
    d = mujoco.MjData(m)
    d.qpos[:7] = panda.PANDA_Q_REST
    mujoco.mj_kinematics(m, d)
    dist = np.linalg.norm(d.site_xpos[m.site("tcp").id] - d.site_xpos[m.site("flange").id])
    assert abs(dist - (panda.FT_SENSOR_THICKNESS + tcp[2])) < 1e-9


def test_tool_from_mjspec_is_attached_under_the_sensor():
    t = mujoco.MjSpec()
    b = t.worldbody.add_body(name="probe")
    b.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.01, 0.01, 0.01], pos=[0, 0, 0.01])
    m = panda.build_scene(t, (0, 0, 0.02)).compile()
    probe = m.body("tool_probe").id
    assert m.body_parentid[probe] == m.body("tool").id
    assert m.body_parentid[m.body("tool").id] == m.body("ft_sensor").id


def test_published_limits_are_validated_and_shared():
    from dataclasses import replace

    from contact_skills.robot.limits import LimitSpec
    from contact_skills.robot.models import PANDA

    with pytest.raises(ValueError, match="tau_max needs one value per joint"):
        replace(PANDA, tau_max=(87.0,) * 6)
    with pytest.raises(ValueError, match="q_min must be below q_max"):
        replace(PANDA, q_min=PANDA.q_max)
    # the FCI checks default to the same published numbers as the model's joint ranges
    spec = LimitSpec()
    np.testing.assert_array_equal(spec.q_min, Q_MIN)
    np.testing.assert_array_equal(spec.q_max, Q_MAX)
    assert (spec.max_joint_velocity, spec.max_joint_jerk) == (PANDA.dq_max, PANDA.dddq_max)


# FCI documentation, "Limits for Franka Research 3" (control-parameters-joint-fr3.csv).
FR3_Q_MIN = np.array([-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159])
FR3_Q_MAX = np.array([2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159])


def test_fr3_scene_has_the_fr3_joint_ranges_and_the_shared_chain(model):
    tool, tcp = panda.ball_tool()
    fr3 = panda.build_scene(tool, tcp, robot="fr3").compile()
    for i in range(7):
        np.testing.assert_array_equal(fr3.jnt_range[fr3.joint(f"joint{i + 1}").id],
                                      [FR3_Q_MIN[i], FR3_Q_MAX[i]])
        assert fr3.actuator(f"act{i + 1}").forcerange[1] == [87, 87, 87, 87, 12, 12, 12][i]
        np.testing.assert_array_equal(fr3.body(f"link{i + 1}").mass,
                                      model.body(f"link{i + 1}").mass)
    # Franka documents the same DH table for the FR3: the flange moves as the Panda's does
    d_fr3, d_panda = mujoco.MjData(fr3), mujoco.MjData(model)
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.uniform(FR3_Q_MIN, FR3_Q_MAX)
        d_fr3.qpos[:7] = d_panda.qpos[:7] = q
        mujoco.mj_kinematics(fr3, d_fr3)
        mujoco.mj_kinematics(model, d_panda)
        np.testing.assert_allclose(d_fr3.site_xpos[fr3.site("flange").id], dh_flange(q)[:3, 3],
                                   atol=1e-6)


def test_unknown_robot_is_refused_by_the_builder():
    with pytest.raises(ValueError, match="unknown robot 'fr2'"):
        panda.build_panda(robot="fr2")
