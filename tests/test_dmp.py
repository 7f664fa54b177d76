"""ContactDMP: reproduction, goal and tau changes, up-sampling, storage and argument checks."""

from __future__ import annotations

import json

import numpy as np
import pytest

from contact_skills.core.examples import synthetic_demonstration
from contact_skills.core.spatial import orientation_error, quat_from_rotvec, quat_mul
from contact_skills.dmp import ContactDMP, Reference, orientation, position
from contact_skills.dmp.contact import regression_problem


@pytest.fixture(scope="module")
def demo():
    return synthetic_demonstration(duration=20.0, rate=1000.0, seed=0)


@pytest.fixture(scope="module")
def dmp(demo) -> ContactDMP:
    return ContactDMP.fit(demo, 1000)


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b).reshape(len(a), -1) ** 2, axis=1))))


def test_reproduces_demonstration_at_1khz_with_1000_basis(demo, dmp) -> None:
    ref = dmp.rollout(dt=1e-3)
    assert isinstance(ref, Reference) and len(ref) == len(demo)
    np.testing.assert_allclose(ref.t, demo.t, atol=1e-9)
    assert rmse(ref.positions, demo.positions) <= 10e-6  # the stated tolerance: 10 um
    assert np.sqrt(np.mean(orientation_error(ref.quaternions, demo.quaternions) ** 2)) <= 1e-5
    np.testing.assert_allclose(ref.positions[-1], dmp.g, atol=1e-6)


def test_integrator_is_consistent_with_the_fit_targets(demo) -> None:
    """With the exact targets as forcing, the rollout is the demonstration (no error floor)."""
    problem = regression_problem(demo, 10)
    x, q, F = demo.positions, demo.quaternions, problem.targets
    z, gains = problem.z, (1e-3, problem.basis.tau, problem.alpha, problem.beta)
    rest = np.zeros(3)
    f_p = position.forcing(F[:, :3], z, x[0], x[-1], problem.position_scaled)
    exact, _ = position.rollout(f_p, x[0], rest, x[-1], *gains)
    assert np.max(np.abs(exact - x)) < 1e-10
    f_o = orientation.forcing(F[:, 3:6], z, q[0], q[-1], problem.orientation_scaled)
    q_exact, _ = orientation.rollout(f_o, q[0], rest, q[-1], *gains)
    assert np.max(orientation_error(q_exact, q)) < 1e-9
    # Sampling the forcing at the end of each step instead (the movement_primitives pitfall) is
    # visibly worse: this test can tell the two apart.
    late = np.vstack([f_p[1:], f_p[-1:]])
    shifted, _ = position.rollout(late, x[0], rest, x[-1], *gains)
    assert np.max(np.abs(shifted - x)) > 1e3 * max(np.max(np.abs(exact - x)), 1e-12)


def test_error_falls_with_the_basis_count_on_the_force_transient(demo) -> None:
    t_contact = demo.meta["t_contact"]
    window = (demo.t > t_contact - 0.2) & (demo.t < t_contact + 0.5)  # the stiff-contact transient
    errors = []
    for n in (100, 1000, 10_000):
        ref = ContactDMP.fit(demo, n).rollout()
        errors.append(
            (
                rmse(ref.wrenches[window], demo.wrenches[window]),
                rmse(ref.positions, demo.positions),
            )
        )
    wrench_err = [e[0] for e in errors]
    assert wrench_err[0] > 1.5 * wrench_err[1] > 1.5 * 1.5 * wrench_err[2], wrench_err
    assert wrench_err[2] < 0.2  # N, close to the sensor noise (0.02-0.03 N per channel)
    pos_err = [e[1] for e in errors]
    assert pos_err[0] > pos_err[1] > pos_err[2], pos_err


def test_goal_change_keeps_the_shape_and_ends_at_the_new_goal(dmp) -> None:
    assert list(dmp.position_scaled) == [True, True, False]  # z returns to its start: unit scaling
    ref = dmp.rollout()
    new_goal = dmp.g + np.array([0.04, -0.03, 0.0])
    moved = dmp.rollout(goal=new_goal)
    np.testing.assert_allclose(moved.positions[-1], new_goal, atol=1e-6)
    # eq. 10: on scaled axes the displacement from the start is stretched by (g' - x0) / (g - x0)
    ratio = (new_goal - dmp.x0)[:2] / (dmp.g - dmp.x0)[:2]
    expected = dmp.x0[:2] + (ref.positions[:, :2] - dmp.x0[:2]) * ratio
    np.testing.assert_allclose(moved.positions[:, :2], expected, atol=1e-9)
    np.testing.assert_array_equal(moved.positions[:, 2], ref.positions[:, 2])
    np.testing.assert_array_equal(moved.wrenches, ref.wrenches)


def test_goal_change_on_a_degenerate_axis_moves_the_attractor_without_amplifying_the_shape(
    dmp,
) -> None:
    ref = dmp.rollout()
    dz = 0.01
    moved = dmp.rollout(goal=dmp.g + np.array([0.0, 0.0, dz]))
    shift = moved.positions[:, 2] - ref.positions[:, 2]
    # the forcing term is unchanged, so the difference is the attractor's step response to dz:
    # monotone, never beyond dz, most of the way there by the end (82 % with tau = duration)
    assert np.all(np.diff(shift) >= -1e-12) and np.all(shift <= dz + 1e-12)
    assert 0.7 * dz < shift[-1] < dz


def test_quaternion_rollout_is_unit_continuous_and_converges_to_the_goal(dmp) -> None:
    for goal_q in (dmp.g_o, quat_mul(quat_from_rotvec([0.03, -0.02, 0.04]), dmp.g_o)):
        ref = dmp.rollout(goal=(dmp.g, goal_q))
        q = ref.quaternions
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
        assert np.all(np.sum(q[1:] * q[:-1], axis=1) > 0.99)
        err = orientation_error(q, goal_q)
        assert err[-1] < 1e-6 or err[-1] < 0.1 * orientation_error(dmp.g_o, goal_q)
        assert err[-1] < 0.1 * err.max()
    # the demonstrated goal is reached essentially exactly
    assert orientation_error(dmp.rollout().quaternions[-1], dmp.g_o) < 1e-8


def test_tau_scales_time_and_keeps_the_path(dmp) -> None:
    ref = dmp.rollout(dt=1e-3)
    slow = dmp.rollout(dt=1e-3, tau=2.0 * dmp.tau)
    assert len(slow) == 2 * len(ref) - 1 and slow.t[-1] == pytest.approx(2.0 * dmp.duration)
    np.testing.assert_allclose(slow.positions[::2], ref.positions, atol=1e-7)
    np.testing.assert_allclose(slow.wrenches[::2], ref.wrenches, atol=1e-9)
    assert np.max(orientation_error(slow.quaternions[::2], ref.quaternions)) < 1e-7


def test_up_sampling_a_100hz_demonstration_to_1khz() -> None:
    fine = synthetic_demonstration(rate=1000.0, seed=1)
    coarse = synthetic_demonstration(rate=100.0, seed=1)
    ref = ContactDMP.fit(coarse, 1000).rollout(dt=1e-3)
    assert len(ref) == len(fine)
    assert rmse(ref.positions, fine.positions) < 2e-6
    assert np.sqrt(np.mean(orientation_error(ref.quaternions, fine.quaternions) ** 2)) < 1e-6
    # the rollout passes through the 100 Hz samples it was fitted to
    assert rmse(ref.positions[::10], coarse.positions) < 2e-6


def test_compiled_integrators_match_pure_python(dmp) -> None:
    rng = np.random.default_rng(7)
    n = 400
    forcing = rng.normal(0.0, 50.0, (n, 3))
    v0 = rng.normal(0.0, 0.01, 3)
    gains = (1e-3, dmp.tau, dmp.alpha, dmp.beta)
    out = [np.empty((n, 3)), np.empty((n, 3))]
    ends = [
        position.integrate(dmp.x0, v0, dmp.g, forcing, *gains, out[0]),
        position.integrate.py_func(dmp.x0, v0, dmp.g, forcing, *gains, out[1]),
    ]
    np.testing.assert_allclose(out[0], out[1], rtol=0, atol=1e-14)
    np.testing.assert_allclose(ends[0], ends[1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ends[0], (out[0][-1] - out[0][-2]) / 1e-3, atol=1e-9)
    qout = [np.empty((n, 4)), np.empty((n, 4))]
    qends = [
        orientation.integrate(dmp.q0, v0, dmp.g_o, forcing, *gains, qout[0]),
        orientation.integrate.py_func(dmp.q0, v0, dmp.g_o, forcing, *gains, qout[1]),
    ]
    np.testing.assert_allclose(qout[0], qout[1], rtol=0, atol=1e-13)
    np.testing.assert_allclose(qends[0], qends[1], rtol=0, atol=1e-11)
    assert np.ptp(qout[0], axis=0).max() > 1e-6  # the forcing actually moved it


def test_to_arrays_from_arrays_round_trip_is_exact(dmp) -> None:
    params, arrays = dmp.to_arrays()
    params = json.loads(json.dumps(params))
    for key in (
        "n_basis",
        "alpha_z",
        "tau",
        "alpha",
        "beta",
        "ridge",
        "x0",
        "g",
        "q0",
        "g_o",
        "duration",
    ):
        assert key in params
    restored = ContactDMP.from_arrays(params, {k: v.copy() for k, v in arrays.items()})
    assert restored.n_basis == dmp.n_basis and restored.duration == dmp.duration
    for name in (
        "x0",
        "g",
        "q0",
        "g_o",
        "position_scaled",
        "orientation_scaled",
        "w_position",
        "w_orientation",
        "w_wrench",
    ):
        np.testing.assert_array_equal(getattr(restored, name), getattr(dmp, name))
    a, b = dmp.rollout(), restored.rollout()
    for name in ("t", "positions", "quaternions", "wrenches"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_from_arrays_rejects_incomplete_or_misshaped_input(dmp) -> None:
    params, arrays = dmp.to_arrays()
    with pytest.raises(ValueError, match="missing tau"):
        ContactDMP.from_arrays({k: v for k, v in params.items() if k != "tau"}, arrays)
    with pytest.raises(ValueError, match="w_wrench"):
        ContactDMP.from_arrays(params, arrays | {"w_wrench": arrays["w_wrench"][:-1]})
    with pytest.raises(ValueError, match="q0"):
        ContactDMP.from_arrays(params | {"q0": [1.0, 0.0, 0.0]}, arrays)


@pytest.mark.parametrize("n_basis", [0, -3, 2.5, True, 10**9])
def test_fit_rejects_bad_basis_counts(demo, n_basis) -> None:
    with pytest.raises(ValueError, match="n_basis"):
        ContactDMP.fit(demo, n_basis)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"tau": 0.0}, "tau"),
        ({"alpha": -1.0}, "alpha"),
        ({"ridge": -1e-6}, "ridge"),
        ({"alpha_z": 0.0}, "alpha_z"),
    ],
)
def test_fit_rejects_bad_parameters(demo, kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        ContactDMP.fit(demo, 10, **kwargs)


def test_fit_rejects_non_uniform_sampling(demo) -> None:
    t = demo.t.copy()
    t[100:] += 0.05
    bad = synthetic_demonstration(duration=20.0)
    bad.t = t
    with pytest.raises(ValueError, match="uniformly sampled"):
        ContactDMP.fit(bad, 10)


@pytest.mark.parametrize("dt", [0.0, -1e-3, float("nan"), float("inf"), 1e-12])
def test_rollout_rejects_bad_dt(dmp, dt) -> None:
    with pytest.raises(ValueError, match="dt"):
        dmp.rollout(dt=dt)


@pytest.mark.parametrize(
    "goal, match",
    [
        (np.zeros(2), "goal position"),
        ((np.zeros(3), np.zeros(3)), "goal orientation"),
        (np.full(3, np.nan), "goal position"),
    ],
)
def test_rollout_rejects_bad_goals(dmp, goal, match) -> None:
    with pytest.raises(ValueError, match=match):
        dmp.rollout(goal=goal)


def test_rollout_rejects_bad_tau(dmp) -> None:
    with pytest.raises(ValueError, match="tau"):
        dmp.rollout(tau=-1.0)


def test_reference_is_read_only(dmp) -> None:
    ref = dmp.rollout(dt=0.01)
    with pytest.raises(ValueError):
        ref.positions[0, 0] = 1.0
