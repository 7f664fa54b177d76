"""ContactDMP as a DMP user would try it: convergence to any goal, settling, generalisation."""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from contact_skills.core.demonstration import Demonstration
from contact_skills.core.examples import synthetic_demonstration
from contact_skills.core.spatial import quat_from_rotvec, quat_mul
from contact_skills.dmp import ContactDMP, position
from contact_skills.dmp.basis import forcing_gate
from contact_skills.dmp.contact import regression_problem
from contact_skills.dmp.metrics import moving_end_demonstration


@pytest.fixture(scope="module")
def demo() -> Demonstration:
    return synthetic_demonstration(duration=10.0, rate=1000.0, seed=0)


@pytest.fixture(scope="module")
def dmp(demo) -> ContactDMP:
    return ContactDMP.fit(demo, 500)


def rotation(q: np.ndarray) -> Rotation:
    """scipy's Rotation from scalar-first quaternions (scipy is scalar-last)."""
    return Rotation.from_quat(np.roll(np.asarray(q), -1, axis=-1))


def angle_between(q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Rotation angle from ``p`` to ``q``, sign-invariant, computed by scipy."""
    return (rotation(q) * rotation(p).inv()).magnitude()


def with_weights(dmp: ContactDMP, make: Callable[[tuple[int, ...]], np.ndarray]) -> ContactDMP:
    """``dmp`` with every weight array replaced by ``make(shape)``."""
    params, arrays = dmp.to_arrays()
    return ContactDMP.from_arrays(params, {k: make(v.shape) for k, v in arrays.items()})


def test_gate_is_one_in_the_movement_zero_after_the_fade_and_smooth() -> None:
    t = np.linspace(0.0, 3.0, 30_001)
    g = forcing_gate(t, 1.0, 0.5)
    assert np.all(g[t <= 1.0] == 1.0) and np.all(g[t >= 1.5] == 0.0)
    assert np.all(np.diff(g) <= 0.0) and 0.0 < g[np.searchsorted(t, 1.25)] < 1.0
    d1 = np.gradient(g, t)
    d2 = np.gradient(d1, t)
    # C2: first and second derivatives vanish at both ends of the fade
    for edge in (1.0, 1.5):
        k = np.searchsorted(t, edge)
        assert abs(d1[k]) < 1e-3 and abs(d2[k]) < 0.1
    np.testing.assert_array_equal(forcing_gate(np.array([0.9, 1.0, 1.1]), 1.0, 0.0), [1, 1, 0])


def test_settling_leaves_the_movement_untouched_and_holds_the_wrench(dmp) -> None:
    ref = dmp.rollout(dt=1e-3)
    settled = dmp.rollout(dt=1e-3, settle=True, goal=dmp.g + np.array([0.01, 0.0, 0.02]))
    moved = dmp.rollout(dt=1e-3, goal=dmp.g + np.array([0.01, 0.0, 0.02]))
    n = len(ref)
    assert len(moved) == n and len(settled) > n
    for name in ("t", "positions", "quaternions", "wrenches"):
        np.testing.assert_array_equal(getattr(settled, name)[:n], getattr(moved, name))
    np.testing.assert_allclose(np.diff(settled.t), 1e-3, atol=1e-12)
    np.testing.assert_allclose(
        settled.wrenches[n:], np.broadcast_to(ref.wrenches[-1], (len(settled) - n, 6)), atol=1e-9
    )
    # the reference stays smooth across the end: no jump in velocity or acceleration
    acc = np.diff(settled.positions, 2, axis=0) / 1e-6
    around = acc[n - 50 : n + 50]
    assert np.max(np.abs(np.diff(around, axis=0))) < 1e-3 * max(np.max(np.abs(acc)), 1e-9) + 1e-9


@pytest.mark.parametrize("n_basis", [10, 100, 1000, 10_000])
def test_far_goals_are_reached_for_every_basis_count(demo, n_basis) -> None:
    dmp = ContactDMP.fit(demo, n_basis)
    rng = np.random.default_rng(n_basis)
    for _ in range(2):
        shift = rng.normal(size=3)
        shift *= rng.uniform(0.05, 0.1) / np.linalg.norm(shift)
        axis = rng.normal(size=3)
        goal_q = quat_mul(quat_from_rotvec(axis / np.linalg.norm(axis) * np.pi), dmp.q0)
        for goal_p, goal_o in ((dmp.g + shift, dmp.g_o), (dmp.g, goal_q), (dmp.g + shift, goal_q)):
            ref = dmp.rollout(dt=1e-2, goal=(goal_p, goal_o), settle=True)
            assert np.linalg.norm(ref.positions[-1] - goal_p) <= 1e-4
            assert angle_between(ref.quaternions[-1], goal_o) <= 1e-3
            np.testing.assert_allclose(np.linalg.norm(ref.quaternions, axis=1), 1.0, atol=1e-12)


def test_zero_weights_converge_like_a_critically_damped_spring(dmp) -> None:
    zero = with_weights(dmp, np.zeros)
    goal_p = dmp.x0 + np.array([0.06, -0.03, 0.08])
    goal_q = quat_mul(quat_from_rotvec([0.0, 2.0, 0.0]), dmp.q0)
    dt = 1e-3
    ref = zero.rollout(dt=dt, goal=(goal_p, goal_q), settle=True)
    w = np.sqrt(zero.alpha * zero.beta) / zero.tau
    decay = (1.0 + w * ref.t) * np.exp(-w * ref.t)  # critically damped step response, from rest
    # the discrete start from rest (backward velocity v_0 = 0) is consistent to first order in dt
    step = np.linalg.norm(goal_p - dmp.x0)
    np.testing.assert_allclose(
        ref.positions, goal_p + np.outer(decay, dmp.x0 - goal_p), atol=w * dt * step
    )
    np.testing.assert_allclose(angle_between(ref.quaternions, goal_q), 2.0 * decay, atol=w * dt * 2)
    assert np.all((ref.positions - goal_p) * (dmp.x0 - goal_p) >= 0.0)  # never overshoots
    assert np.linalg.norm(ref.positions[-1] - goal_p) <= 1e-5


def test_random_weights_cannot_stop_convergence(dmp) -> None:
    rng = np.random.default_rng(11)
    wild = with_weights(dmp, lambda shape: rng.normal(0.0, 30.0, shape))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # not settling within the cap would warn
        ref = wild.rollout(dt=1e-2, settle=True)
    assert np.max(np.linalg.norm(ref.positions - wild.g, axis=1)) > 0.1  # the weights did push
    assert np.linalg.norm(ref.positions[-1] - wild.g) <= 1e-5
    assert angle_between(ref.quaternions[-1], wild.g_o) <= 1e-4


def test_settling_stops_at_the_cap_with_a_warning(dmp) -> None:
    with pytest.warns(RuntimeWarning, match="not settled"):
        ref = dmp.rollout(dt=1e-2, goal=dmp.g + 0.05, settle=True, max_settle_time=0.5)
    assert ref.t[-1] == pytest.approx(dmp.duration + 0.5)


def test_a_few_millimetre_goal_shift_is_reached_when_settling(dmp) -> None:
    shift = np.array([0.003, -0.002, 0.004])  # z returns to its start: unit scaling there
    ref = dmp.rollout(dt=1e-3, goal=dmp.g + shift, settle=True)
    assert np.linalg.norm(ref.positions[-1] - (dmp.g + shift)) <= 1e-5
    plain = dmp.rollout(dt=1e-3, goal=dmp.g + shift)
    assert np.linalg.norm(plain.positions[-1, :2] - (dmp.g + shift)[:2]) < 1e-6  # scaled axes
    assert 0.1 * shift[2] < shift[2] - (plain.positions[-1, 2] - dmp.g[2])  # z not there yet


def test_start_and_goal_changes_scale_the_path_on_scaled_axes(dmp) -> None:
    assert list(dmp.position_scaled[:2]) == [True, True] and not dmp.position_scaled[2]
    ref = dmp.rollout(dt=1e-3, settle=True)
    start = dmp.x0 + np.array([0.02, -0.01, 0.0])
    goal = dmp.g + np.array([-0.03, 0.05, 0.0])
    moved = dmp.rollout(dt=1e-3, goal=goal, start=(start, dmp.q0), settle=True)
    n = min(len(ref), len(moved))
    ratio = (goal - start)[:2] / (dmp.g - dmp.x0)[:2]  # eq. 10: x - x0 scales with g - x0
    expected = start[:2] + (ref.positions[:n, :2] - dmp.x0[:2]) * ratio
    np.testing.assert_allclose(moved.positions[:n, :2], expected, atol=1e-9)


def test_tau_scales_time_and_keeps_the_settled_path(dmp) -> None:
    goal = (dmp.g + np.array([0.02, 0.01, 0.01]), quat_mul(quat_from_rotvec([0.3, 0, 0]), dmp.g_o))
    ref = dmp.rollout(dt=2e-3, goal=goal, settle=True)
    slow = dmp.rollout(dt=2e-3, goal=goal, tau=2.0 * dmp.tau, settle=True)
    n = min(len(ref), (len(slow) + 1) // 2)
    assert n > 2 * round(dmp.duration / 2e-3)  # well past the end of the movement
    np.testing.assert_allclose(slow.positions[: 2 * n : 2], ref.positions[:n], atol=2e-6)
    assert np.max(angle_between(slow.quaternions[: 2 * n : 2], ref.quaternions[:n])) < 2e-5


def test_q_and_minus_q_give_the_same_rollout(dmp) -> None:
    goal_q = quat_mul(quat_from_rotvec([0.4, -0.2, 0.9]), dmp.g_o)
    start_q = quat_mul(quat_from_rotvec([0.1, 0.1, 0.0]), dmp.q0)
    base = dmp.rollout(dt=1e-2, goal=(dmp.g, goal_q), start=(dmp.x0, start_q), settle=True)
    for g_sign, s_sign in ((-1, 1), (1, -1), (-1, -1)):
        other = dmp.rollout(
            dt=1e-2, goal=(dmp.g, g_sign * goal_q), start=(dmp.x0, s_sign * start_q), settle=True
        )
        assert len(other) == len(base)
        np.testing.assert_array_equal(other.positions, base.positions)
        assert np.max(angle_between(other.quaternions, base.quaternions)) < 1e-12


def test_reference_is_continuous_at_the_start_from_any_start_pose(dmp) -> None:
    rng = np.random.default_rng(5)
    nominal = dmp.rollout(dt=1e-3)
    top_speed = np.max(np.linalg.norm(np.diff(nominal.positions, axis=0), axis=1))
    for _ in range(5):
        p = dmp.x0 + rng.uniform(-0.05, 0.05, 3)
        q = quat_mul(quat_from_rotvec(rng.uniform(-1.0, 1.0, 3)), dmp.q0)
        ref = dmp.rollout(dt=1e-3, start=(p, q))
        np.testing.assert_array_equal(ref.positions[0], p)
        assert angle_between(ref.quaternions[0], q) < 1e-12
        steps = np.linalg.norm(np.diff(ref.positions, axis=0), axis=1)
        assert steps[0] < 1e-6 and np.max(steps) < 3.0 * top_speed  # starts at rest, no jump
        turns = angle_between(ref.quaternions[1:], ref.quaternions[:-1])
        assert turns[0] < 1e-6 and np.all(np.sum(ref.quaternions[1:] * ref.quaternions[:-1], 1) > 0)


def test_a_demonstration_that_ends_moving_is_fitted_without_smearing() -> None:
    demo = moving_end_demonstration()
    ref = ContactDMP.fit(demo, 100).rollout(dt=1e-3)
    err = np.abs(ref.positions[:, 0] - demo.positions[:, 0])
    # stopping the demonstration at once in the fit costs 0.018 worst and 0.4 mm at the end
    assert err.max() < 1e-3 and err[-1] < 1e-5
    # and it still converges to its goal once the movement is over
    settled = ContactDMP.fit(demo, 100).rollout(dt=1e-3, settle=True)
    assert abs(settled.positions[-1, 0] - demo.positions[-1, 0]) <= 1e-5
    assert np.min(settled.positions[len(ref) :, 0]) < demo.positions[-1, 0] - 0.1  # overshoots


def test_end_condition_carries_the_demonstrated_acceleration_on() -> None:
    """On ``x = t^2`` the forcing target of the last sample continues the others (no spike)."""
    dt = 1e-3
    t = np.arange(501) * dt
    v = position.boundary_velocities(np.diff(t**2)[:, None] / dt)
    assert v[0, 0] == 0.0
    np.testing.assert_allclose(np.diff(v[1:, 0]) / dt, 2.0, rtol=1e-9)  # constant acceleration
    demo = Demonstration(
        t=t,
        positions=np.column_stack([t**2, t, np.zeros_like(t)]),
        quaternions=np.tile([1.0, 0.0, 0.0, 0.0], (len(t), 1)),
        wrenches=np.zeros((len(t), 6)),
    )
    f = regression_problem(demo, 10).targets[:, 0]
    assert abs(f[-1] - f[-2]) < 2.0 * abs(f[-2] - f[-3]) + 1e-9


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"max_settle_time": -1.0}, "max_settle_time"),
        ({"max_settle_time": float("inf")}, "max_settle_time"),
        ({"settle_tol": (0.0, 1e-4)}, "settle_tol"),
        ({"settle_tol": (1e-5,)}, "settle_tol"),
    ],
)
def test_rollout_rejects_bad_settle_options(dmp, kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        dmp.rollout(settle=True, **kwargs)


def test_retarget_translates_degenerate_axes_and_scales_the_others():
    """``retarget``: on an axis with goal scaling the start stays and the goal moves (the shape
    scales by eq. 10); on a degenerate axis start and goal move together, so the rollout from
    the shifted start is the demonstrated one translated, to rounding."""
    from contact_skills.core.examples import synthetic_demonstration

    dmp = ContactDMP.fit(synthetic_demonstration(seed=0), 200)
    off = np.array([0.01, -0.02, 0.005])
    shift, goal = dmp.retarget(off)
    np.testing.assert_array_equal(goal, dmp.g + off)
    np.testing.assert_array_equal(shift, np.where(dmp.position_scaled, 0.0, off))
    base = dmp.rollout(dt=1e-3)
    moved = dmp.rollout(dt=1e-3, start=(dmp.x0 + shift, dmp.q0), goal=goal)
    for axis in np.flatnonzero(~dmp.position_scaled):
        np.testing.assert_allclose(moved.positions[:, axis] - base.positions[:, axis], off[axis],
                                   atol=1e-9)
    with pytest.raises(ValueError, match="finite"):
        dmp.retarget([0.0, np.nan, 0.0])


@pytest.mark.parametrize("s", [1.2, 0.8])
def test_orientation_goal_change_scales_the_rotation_path_as_eq_18_says(s):
    """A goal orientation ``s`` times as far from the start (rotation vector about the start)
    scales the rotation path about the start by ``s`` on the scaled axes, as ``D_o`` of eq. 18
    does: within 1 % of the scaled demonstration path, against 20 % left unscaled."""
    from contact_skills.core.examples import synthetic_demonstration
    from contact_skills.core.spatial import quat_conj, quat_from_rotvec, quat_mul, quat_to_rotvec

    dmp = ContactDMP.fit(synthetic_demonstration(seed=0), 200)
    assert dmp.orientation_scaled.all()

    def about_start(ref):
        n = len(ref.t)
        return quat_to_rotvec(quat_mul(ref.quaternions, quat_conj(np.tile(dmp.q0, (n, 1)))))

    r0 = about_start(dmp.rollout(dt=1e-3))
    g_rv = quat_to_rotvec(quat_mul(dmp.g_o[None], quat_conj(dmp.q0[None])))[0]
    goal = quat_mul(quat_from_rotvec(s * g_rv), dmp.q0)
    r = about_start(dmp.rollout(dt=1e-3, goal=(dmp.g, goal)))
    for axis in range(3):
        scale = np.abs(r0[:, axis]).max()
        assert np.abs(r[:, axis] - s * r0[:, axis]).max() < 0.01 * scale
        assert np.abs(r[:, axis] - r0[:, axis]).max() > 0.1 * scale  # the goal did move it
