"""Compiled scalar kernels agree with their pure-Python originals and the vectorised reference."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from contact_skills.core import kernels as K
from contact_skills.core import spatial as S

QS = np.roll(Rotation.random(50, random_state=11).as_quat(), 1, axis=-1)
VS = np.random.default_rng(5).normal(size=(50, 3))
EDGE_Q = [np.array([1.0, 0, 0, 0]), np.array([-1.0, 0, 0, 0]), np.array([0.0, 1.0, 0, 0]),
          S.quat_from_rotvec([1e-12, 0, 0])]
EDGE_V = [np.zeros(3), np.array([1e-10, 0, 0]), np.array([np.pi / 2, 0, 0])]


@pytest.mark.parametrize("impl", ["jit", "py"])
def test_binary_kernels(impl):
    mul = K.qmul if impl == "jit" else K.qmul.py_func
    for a, b in zip(QS, QS[::-1], strict=True):
        assert np.allclose(mul(a, b), S.quat_mul(a, b), atol=1e-15)


@pytest.mark.parametrize("impl", ["jit", "py"])
def test_unary_kernels(impl):
    get = (lambda f: f) if impl == "jit" else (lambda f: f.py_func)
    for q in [*QS, *EDGE_Q]:
        assert np.allclose(get(K.qconj)(q), S.quat_conj(q))
        assert np.allclose(get(K.qlog)(q), S.quat_log(q), atol=1e-15)
        assert np.allclose(get(K.qnormalize)(2.0 * q), q)
    for v in [*VS, *EDGE_V]:
        assert np.allclose(get(K.qexp)(v), S.quat_exp(v), atol=1e-15)
    for q, v in zip(QS, VS, strict=True):
        assert np.allclose(get(K.qrotate)(q, v), S.quat_rotate(q, v), atol=1e-14)


@pytest.mark.parametrize("impl", ["jit", "py"])
def test_mat_to_quat_kernel(impl):
    f = K.mat_to_quat if impl == "jit" else K.mat_to_quat.py_func
    for q in [*QS, *EDGE_Q]:
        b = np.zeros(2 + 9 + 4)
        b[2:11] = S.quat_to_matrix(q).ravel()  # row-major at an offset
        f(b, 2, 11)
        assert np.allclose(b[11:], S.matrix_to_quat(S.quat_to_matrix(q)), atol=1e-14)
        assert b[11] >= 0.0
