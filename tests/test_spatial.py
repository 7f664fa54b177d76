"""Spatial math against SciPy's Rotation (scalar last, so converted explicitly) and edge cases."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from contact_skills.core import spatial as S

RNG = np.random.default_rng(1234)


def to_wxyz(r: Rotation) -> np.ndarray:
    return np.roll(r.as_quat(), 1, axis=-1)


def to_scipy(q: np.ndarray) -> Rotation:
    return Rotation.from_quat(np.roll(q, -1, axis=-1))


@pytest.fixture
def rots() -> tuple[Rotation, Rotation]:
    return Rotation.random(500, random_state=7), Rotation.random(500, random_state=8)


def test_product_matches_scipy_composition(rots):
    r1, r2 = rots
    q = S.quat_mul(to_wxyz(r1), to_wxyz(r2))
    ref = to_wxyz(r1 * r2)
    # same rotation up to sign
    assert np.allclose(np.abs(np.sum(q * ref, axis=-1)), 1.0, atol=1e-12)


def test_conjugate_is_inverse(rots):
    q = to_wxyz(rots[0])
    ident = S.quat_mul(q, S.quat_conj(q))
    assert np.allclose(ident, S.IDENTITY_QUAT, atol=1e-12)
    assert np.allclose(to_wxyz(rots[0].inv()) * np.sign(S.quat_conj(q)[..., :1]),
                       S.quat_conj(q) * np.sign(S.quat_conj(q)[..., :1]), atol=1e-12)


def test_norm_of_product_is_product_of_norms():
    a, b = RNG.normal(size=(100, 4)), RNG.normal(size=(100, 4))
    assert np.allclose(S.quat_norm(S.quat_mul(a, b)), S.quat_norm(a) * S.quat_norm(b))


def test_log_is_half_rotation_vector(rots):
    q = to_wxyz(rots[0])
    q = np.where(q[:, :1] < 0, -q, q)
    assert np.allclose(2 * S.quat_log(q), rots[0].as_rotvec(), atol=1e-12)


def test_exp_inverts_log(rots):
    q = to_wxyz(rots[0])
    assert np.allclose(S.quat_exp(S.quat_log(q)), q, atol=1e-12)


@pytest.mark.parametrize("angle", [0.0, 1e-14, 1e-9, 1e-5, 0.5, np.pi - 1e-7, np.pi])
def test_rotvec_round_trip_edge_angles(angle):
    axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    rv = angle * axis
    q = S.quat_from_rotvec(rv)
    assert np.isclose(S.quat_norm(q), 1.0)
    assert np.allclose(S.quat_to_matrix(q), Rotation.from_rotvec(rv).as_matrix(), atol=1e-12)
    back = S.quat_to_rotvec(q)
    if angle == np.pi:  # +pi and -pi about an axis are the same rotation
        back = back * np.sign(back @ rv)
    assert np.allclose(back, rv, atol=1e-12)


def test_log_of_identity_and_minus_identity_is_zero():
    assert np.array_equal(S.quat_log([1.0, 0, 0, 0]), np.zeros(3))
    assert np.array_equal(S.quat_log([-1.0, 0, 0, 0]), np.zeros(3))  # paper eq. 5, "otherwise"


def test_angular_velocity_and_integration_are_inverse(rots):
    q0 = to_wxyz(rots[0])
    omega = RNG.normal(size=(500, 3)) * 2.0
    dt = 1e-3
    q1 = S.integrate_orientation(q0, omega, dt)
    assert np.allclose(S.angular_velocity(q0, q1, dt), omega, atol=1e-9)
    # against scipy: a world-frame angular velocity composes on the left
    ref = Rotation.from_rotvec(omega * dt) * rots[0]
    assert np.allclose(np.abs(np.sum(q1 * to_wxyz(ref), axis=-1)), 1.0, atol=1e-12)


def test_angular_velocity_ignores_sign_of_next_sample():
    q0 = S.quat_from_rotvec([0.1, 0.2, 0.3])
    q1 = S.integrate_orientation(q0, [0.5, 0.0, -0.2], 1e-3)
    assert np.allclose(S.angular_velocity(q0, q1, 1e-3), S.angular_velocity(q0, -q1, 1e-3))


def test_angular_velocity_rejects_bad_dt():
    with pytest.raises(ValueError, match="dt must be positive"):
        S.angular_velocity(S.IDENTITY_QUAT, S.IDENTITY_QUAT, 0.0)


def test_orientation_error_is_rotation_angle(rots):
    q, qd = to_wxyz(rots[0]), to_wxyz(rots[1])
    qd = np.where(np.sum(q * qd, axis=-1, keepdims=True) < 0, -qd, qd)  # same hemisphere
    ref = (rots[0] * rots[1].inv()).magnitude()
    assert np.allclose(S.orientation_error(q, qd), ref, atol=1e-9)


def test_orientation_error_edge_cases():
    ident = S.IDENTITY_QUAT
    assert S.orientation_error(ident, ident) == 0.0
    # q * conj(q_d) = -1 + [0, 0, 0]: the paper's 2 pi case
    assert np.isclose(S.orientation_error(-ident, ident), 2 * np.pi)
    # continuous approaching -1
    near = S.quat_mul(-ident, S.quat_from_rotvec([1e-9, 0, 0]))
    assert np.isclose(S.orientation_error(near, ident), 2 * np.pi, atol=1e-6)
    # 180 degrees about z
    q180 = S.quat_from_rotvec([0, 0, np.pi])
    assert np.isclose(S.orientation_error(q180, ident), np.pi)


def test_make_continuous_repairs_flips():
    r = Rotation.from_rotvec(np.linspace(0, 3, 200)[:, None] * np.array([[0.0, 0.6, 0.8]]))
    q = to_wxyz(r)
    flipped = q * RNG.choice([-1.0, 1.0], size=(200, 1))
    fixed = S.quat_make_continuous(flipped)
    assert np.all(np.sum(fixed[1:] * fixed[:-1], axis=1) > 0)
    assert np.allclose(np.abs(np.sum(fixed * q, axis=1)), 1.0)
    with pytest.raises(ValueError, match=r"\(T, 4\)"):
        S.quat_make_continuous(np.ones((3, 3)))


def test_matrix_round_trip_and_scipy(rots):
    q = to_wxyz(rots[0])
    assert np.allclose(S.quat_to_matrix(q), rots[0].as_matrix(), atol=1e-12)
    back = S.matrix_to_quat(rots[0].as_matrix())
    assert np.all(back[:, 0] >= 0)
    assert np.allclose(np.abs(np.sum(back * q, axis=-1)), 1.0, atol=1e-12)


@pytest.mark.parametrize("rv", [[np.pi, 0, 0], [0, np.pi, 0], [0, 0, np.pi], [0, 0, 0]])
def test_matrix_to_quat_at_180_degrees(rv):
    m = Rotation.from_rotvec(rv).as_matrix()
    assert np.allclose(S.quat_to_matrix(S.matrix_to_quat(m)), m, atol=1e-12)


def test_rotate_matches_scipy(rots):
    v = RNG.normal(size=(500, 3))
    assert np.allclose(S.quat_rotate(to_wxyz(rots[0]), v), rots[0].apply(v), atol=1e-12)


def test_pose_compose_equals_matrix_product(rots):
    p1, p2 = RNG.normal(size=(500, 3)), RNG.normal(size=(500, 3))
    q1, q2 = to_wxyz(rots[0]), to_wxyz(rots[1])
    pc, qc = S.pose_compose(p1, q1, p2, q2)
    ref = S.pose_to_transform(p1, q1) @ S.pose_to_transform(p2, q2)
    assert np.allclose(S.pose_to_transform(pc, qc), ref, atol=1e-12)
    pr, qr = S.transform_to_pose(ref)
    assert np.allclose(pr, pc)
    assert np.allclose(np.abs(np.sum(qr * qc, axis=-1)), 1.0)


def test_pose_inverse(rots):
    p, q = RNG.normal(size=(500, 3)), to_wxyz(rots[0])
    pi, qi = S.pose_inverse(p, q)
    pe, qe = S.pose_compose(p, q, pi, qi)
    assert np.allclose(pe, 0.0, atol=1e-12)
    assert np.allclose(S.quat_to_matrix(qe), np.eye(3), atol=1e-12)


def test_normalize_rejects_zero():
    with pytest.raises(ValueError, match="zero quaternion"):
        S.quat_normalize([0.0, 0.0, 0.0, 0.0])


def test_broadcasting_over_leading_axes():
    q = to_wxyz(Rotation.random(12, random_state=3)).reshape(3, 4, 4)
    assert S.quat_mul(q, S.IDENTITY_QUAT).shape == (3, 4, 4)
    assert S.quat_log(q).shape == (3, 4, 3)
    assert S.quat_to_matrix(q).shape == (3, 4, 3, 3)
    assert np.allclose(S.quat_mul(q, S.IDENTITY_QUAT), q)
