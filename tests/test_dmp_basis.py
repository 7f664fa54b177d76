"""Phase, truncated basis and banded solver (paper eqs. 11-16) against their dense definitions."""

from __future__ import annotations

import numpy as np
import pytest

from contact_skills.core.examples import synthetic_demonstration
from contact_skills.dmp import basis as B
from contact_skills.dmp.contact import regression_problem


def test_phase_centres_and_widths_follow_eqs_12_13() -> None:
    b = B.Basis(n_basis=4, duration=2.0, tau=2.0, alpha_z=1.0)
    np.testing.assert_allclose(
        B.phase(np.array([0.0, 1.0, 2.0]), 2.0, 1.0), np.exp([0.0, -0.5, -1.0])
    )
    # c_i = exp(-alpha_z / tau * i T / N), i = 1..N: the last centre sits at the end of the movement
    np.testing.assert_allclose(b.c, np.exp(-np.array([0.5, 1.0, 1.5, 2.0]) / 2.0))
    np.testing.assert_allclose(b.h, 4**1.5 / b.c)


@pytest.mark.parametrize("n_basis", [1, 7, 200, 3000])
def test_truncated_rows_equal_the_dense_normalised_basis(n_basis: int) -> None:
    b = B.Basis(n_basis, duration=3.0, tau=3.0, alpha_z=1.0)
    z = B.phase(np.linspace(0.0, 3.0, 1501), 3.0, 1.0)
    rows = b.rows(z)
    dense = b.dense(z)
    rebuilt = np.zeros_like(dense)
    for k in range(len(z)):
        rebuilt[k, rows.lo[k] : rows.lo[k] + rows.count[k]] = rows.values[k, : rows.count[k]]
    assert np.max(np.abs(rebuilt - dense)) < 1e-11  # only entries below the truncation are dropped
    dropped = np.where(rebuilt == 0.0, dense, 0.0)
    assert np.all(dropped <= B.TRUNCATION * dense.max(axis=1, keepdims=True))
    np.testing.assert_allclose(rows.values.sum(axis=1), 1.0, rtol=1e-13)  # eq. 11 normalisation
    assert np.all(np.diff(rows.lo) >= 0) and np.all(np.diff(rows.lo + rows.count) >= 0)


def test_phases_far_outside_the_centres_do_not_underflow() -> None:
    b = B.Basis(1000, duration=1.0, tau=1.0, alpha_z=1.0)
    rows = b.rows(np.array([2.0, 1e-3, 1e-9]))  # before the start, long after the end
    assert np.all(np.isfinite(rows.values))
    np.testing.assert_allclose(rows.values.sum(axis=1), 1.0)
    assert rows.lo[0] == 0 and rows.lo[-1] + rows.count[-1] == 1000


def test_banded_fit_equals_dense_fit() -> None:
    demo = synthetic_demonstration(duration=2.0, rate=1000.0, seed=3)
    problem = regression_problem(demo, 200)
    b, z, targets = problem.basis, problem.z, problem.targets
    banded = B.fit_weights(b.rows(z), targets)
    dense = B.fit_weights_dense(b, z, targets)
    assert np.max(np.abs(banded - dense)) <= 1e-8 * np.max(np.abs(dense))
    fitted = b.evaluate(z, banded)
    assert np.max(np.abs(fitted - b.dense(z) @ dense)) <= 1e-8 * np.max(np.abs(fitted))
    # and the fit is a least-squares fit: the residual is orthogonal to the basis (up to the ridge)
    resid = targets - fitted
    assert np.max(np.abs(b.dense(z).T @ resid)) < 1e-4 * np.max(np.abs(b.dense(z).T @ targets))


def test_compiled_basis_kernels_match_pure_python() -> None:
    b = B.Basis(30, duration=1.0, tau=1.0, alpha_z=1.0)
    z = B.phase(np.linspace(0.0, 1.0, 301), 1.0, 1.0)
    rows = b.rows(z)
    rng = np.random.default_rng(0)
    targets = rng.normal(size=(len(z), 4))
    weights = rng.normal(size=(30, 4))

    args = (z, rows.lo, rows.count, b.c, b.h, rng.uniform(0, 1, len(z)))
    e1, e2 = np.empty_like(rows.values), np.empty_like(rows.values)
    B._exponents(*args, e1)
    B._exponents.py_func(*args, e2)
    np.testing.assert_array_equal(e1, e2)

    out = [(np.zeros((30, rows.values.shape[1])), np.zeros((30, 4))) for _ in range(2)]
    B._normal_equations(rows.lo, rows.count, rows.values, targets, 16, *out[0])
    B._normal_equations.py_func(rows.lo, rows.count, rows.values, targets, 16, *out[1])
    np.testing.assert_allclose(out[0][0], out[1][0], rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(out[0][1], out[1][1], rtol=1e-13, atol=1e-13)
    dense = b.dense(z)
    np.testing.assert_allclose(out[0][1], dense.T @ targets, atol=1e-10)

    d1, d2 = np.empty((len(z), 4)), np.empty((len(z), 4))
    B._rows_dot(rows.lo, rows.count, rows.values, weights, d1)
    B._rows_dot.py_func(rows.lo, rows.count, rows.values, weights, d2)
    np.testing.assert_allclose(d1, d2, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(d1, dense @ weights, atol=1e-11)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"n_basis": 0}, "n_basis"),
        ({"n_basis": 2.5}, "n_basis"),
        ({"tau": 0.0}, "tau"),
        ({"duration": -1.0}, "duration"),
        ({"alpha_z": float("nan")}, "alpha_z"),
    ],
)
def test_basis_rejects_bad_parameters(kwargs: dict, match: str) -> None:
    params = {"n_basis": 10, "duration": 1.0, "tau": 1.0, "alpha_z": 1.0} | kwargs
    with pytest.raises(ValueError, match=match):
        B.Basis(**params)


def test_rank_deficient_fit_without_ridge_raises_value_error() -> None:
    b = B.Basis(50, duration=1.0, tau=1.0, alpha_z=1.0)
    z = B.phase(np.array([0.0, 0.5, 1.0]), 1.0, 1.0)  # 3 samples cannot determine 50 weights
    with pytest.raises(ValueError, match="ridge"):
        B.fit_weights(b.rows(z), np.ones((3, 1)), ridge=0.0)
