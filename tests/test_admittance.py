"""Admittance controller (paper eqs. 1, 8, 10): discretisation, steady states, frames, kernels."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from contact_skills.control.admittance import (
    DEFAULT_M,
    AdmittanceController,
    admittance_step_kernel,
    admittance_update_kernel,
    max_stable_h,
    transition_matrix,
)
from contact_skills.control.gains import PAPER_LIMITS, GainLimiter, critical_damping
from contact_skills.core import spatial as S

DT = 1e-3
M = np.array(DEFAULT_M)
KP_GRID = np.array([20.0, 21.0, 50.0, 100.0, 300.0, 700.0, 1000.0, 1500.0, 1999.0, 2000.0])
KO_GRID = np.array([1.0, 1.5, 2.0, 5.0, 10.0, 20.0, 30.0, 39.0, 40.0])
ZERO6 = np.zeros(6)


def to_scipy(q: np.ndarray) -> Rotation:
    return Rotation.from_quat(np.roll(q, -1))


def gains_for(kp: float, ko: float) -> np.ndarray:
    K = np.array([kp] * 3 + [ko] * 3)
    return np.stack([M, critical_damping(M, K), K])


def empirical_transition(kp: float, ko: float, axis: int) -> np.ndarray:
    """Columns of the one-step map on (x, x') of one axis, read off the compiled kernel."""
    gains = gains_for(kp, ko)
    cols = []
    for unit in (0, 1):
        state = np.zeros(13)
        state[6] = 1.0
        x0 = 0.1  # rotation about a fixed axis is exactly linear in the rotation vector
        if axis < 3:
            state[axis + 3 * unit] = x0
        elif unit == 0:
            rv = np.zeros(3)
            rv[axis - 3] = x0
            state[6:10] = S.quat_from_rotvec(rv)
        else:
            state[10 + axis - 3] = x0
        assert admittance_step_kernel(state, gains, ZERO6, ZERO6, DT)
        if axis < 3:
            cols.append(np.array([state[axis], state[axis + 3]]) / x0)
        else:
            rv = S.quat_to_rotvec(state[6:10])
            cols.append(np.array([rv[axis - 3], state[10 + axis - 3]]) / x0)
    return np.stack(cols, axis=1)


# -- discretisation ---------------------------------------------------------------------------

@pytest.mark.parametrize("axis", range(6))
def test_discrete_transition_stable_on_gain_grid(axis):
    grid = KP_GRID if axis < 3 else KO_GRID
    for k in grid:
        kp, ko = (k, 1.0) if axis < 3 else (20.0, k)
        A = empirical_transition(kp, ko, axis)
        assert np.allclose(A, transition_matrix(M[axis], k, 1.0, DT), atol=1e-12)
        lam = np.linalg.eigvals(A)
        assert np.all(np.abs(lam) < 1.0)
        # zeta = 1: real, positive eigenvalues -> the discrete system does not ring
        assert np.all(np.abs(lam.imag) == 0.0) and np.all(lam.real > 0.0)
    # stiffest case still far from the limit w_n dt < 0.828
    h = DT * np.sqrt(grid.max() / M[axis])
    assert h < max_stable_h(1.0) / 15


def test_stability_bound_is_sharp():
    for zeta in (0.5, 1.0, 2.0):
        h = max_stable_h(zeta)
        for scale, inside in ((0.999, True), (1.001, False)):
            K = (scale * h / DT) ** 2  # M = 1
            rho = np.max(np.abs(np.linalg.eigvals(transition_matrix(1.0, K, zeta, DT))))
            assert (rho < 1.0) == inside


def test_unstable_gain_refused():
    c = AdmittanceController(M=(5, 5, 5, 1e-5, 1e-5, 1e-5), K=(100, 100, 100, 1, 1, 1))
    with pytest.raises(ValueError, match="unstable"):
        c.set_stiffness([100, 100, 100, 40, 40, 40])  # w_n dt = 2 > 0.828
    assert c.K[3:].tolist() == [1, 1, 1]  # unchanged
    for bad in ([0, 100, 100, 1, 1, 1], [100, np.nan, 100, 1, 1, 1], [100, 100, 100, 1, 1, -1]):
        with pytest.raises(ValueError):
            c.set_stiffness(bad)


@pytest.mark.parametrize("axis", range(6))
def test_free_response_decays_without_overshoot(axis):
    grid = KP_GRID if axis < 3 else KO_GRID
    for k in grid[[0, len(grid) // 2, -1]]:
        K = np.array([20.0] * 3 + [1.0] * 3)
        K[axis] = k
        c = AdmittanceController(K=K)
        wn = np.sqrt(k / M[axis])
        x0 = 0.01 if axis < 3 else 0.2
        if axis < 3:
            c._state[axis] = x0
        else:
            rv = np.zeros(3)
            rv[axis - 3] = x0
            c._state[6:10] = S.quat_from_rotvec(rv)
        n = int(30.0 / wn / DT)
        x = np.empty(n)
        for t in range(n):
            c.step(ZERO6)
            x[t] = c.x_e[axis]
        assert np.all(x >= 0.0), "overshoot"
        assert np.all(np.diff(x) <= 0.0), "not monotone"
        assert x[-1] < 1e-9 * x0
        # and it follows the continuous critically damped response (1 + w t) e^{-w t}
        t = DT * np.arange(1, n + 1)
        assert np.max(np.abs(x - x0 * (1 + wn * t) * np.exp(-wn * t))) < 0.05 * x0


def test_damping_recomputed_when_stiffness_changes():
    c = AdmittanceController()
    assert np.allclose(c.D, critical_damping(M, c.K))
    K = np.array([20.0, 700.0, 2000.0, 1.0, 7.0, 40.0])
    assert np.array_equal(c.set_stiffness(K), K)
    assert np.allclose(c.D, 2.0 * np.sqrt(M * K))
    c2 = AdmittanceController(K=K, zeta=1.5)
    assert np.allclose(c2.D, 1.5 * 2.0 * np.sqrt(M * K))


# -- steady state against a spring environment (the paper's position/force trade-off) ----------

def run_spring_env(K, k_env, x_rest, x_d, F_d, seconds=20.0):
    """Ideal position-controlled robot: the TCP is at the commanded pose; the environment is a
    spring per axis, F_ext = -k_env (x_c - x_rest), unilateral on z (a wall pushing only back)."""
    c = AdmittanceController(K=np.concatenate([K, [40.0] * 3]))
    q_d = np.array([1.0, 0, 0, 0])
    p_c = x_d.copy()
    F = np.zeros(6)
    Fd = np.concatenate([F_d, np.zeros(3)])
    for _ in range(int(seconds / DT)):
        F[:3] = -k_env * (p_c - x_rest)
        F[2] = min(F[2], 0.0)
        c.step(F, Fd)
        p_c, _ = c.command(x_d, q_d)
    return c.p_e, F[:3].copy()


def test_spring_environment_trade_off():
    # x: a soft lateral spring (100 N/m, rest 5 cm away) pulls sideways, F_d = 0;
    # z: a stiff wall (5000 N/m) at z = 0, planned 1 cm into it, desired contact force -10 N.
    k_env = np.array([100.0, 0.0, 5000.0])
    x_rest = np.array([0.05, 0.0, 0.0])
    x_d = np.array([0.0, 0.0, 0.01])
    F_d = np.array([0.0, 0.0, -10.0])
    F0 = -k_env * (x_d - x_rest) - F_d  # force mismatch at the planned pose
    results = {}
    for name, Kp in {"stiff_x": np.array([2000.0, 2000.0, 20.0]),
                     "stiff_z": np.array([20.0, 20.0, 2000.0])}.items():
        p_e, F_ext = run_spring_env(Kp, k_env, x_rest, x_d, F_d)
        # analytic steady state of eq. 1: K x_e = F_ext - F_d with F_ext = F0 + F_d - k_env x_e
        assert np.allclose(p_e, F0 / (Kp + k_env), rtol=1e-6, atol=1e-12)
        assert np.allclose(p_e, (F_ext - F_d) / Kp, rtol=1e-6, atol=1e-12)
        results[name] = p_e, F_ext
    # K^p = 2000 keeps the position error small: 5 N / 2100 N/m = 2.4 mm, against 4.2 cm at 20
    assert abs(results["stiff_x"][0][0]) < 2.5e-3 < 0.1 * abs(results["stiff_z"][0][0])
    # K^p = 20 makes the force track F_d: |F_ext - F_d| = 20/5020 of the 40 N mismatch = 0.16 N,
    # against 11 N with K^p = 2000
    ferr = {n: abs(r[1][2] - F_d[2]) for n, r in results.items()}
    assert ferr["stiff_x"] < 0.005 * abs(F0[2]) and ferr["stiff_z"] > 0.25 * abs(F0[2])
    # the free axis stays put
    assert abs(results["stiff_x"][0][1]) == 0.0


@pytest.mark.parametrize("kp", [20.0, 2000.0])
def test_constant_force_steady_state_1dof(kp):
    c = AdmittanceController(K=[kp] * 3 + [40.0] * 3)
    F, Fd = np.array([0, 0, 7.0, 0, 0, 0]), np.array([0, 0, -3.0, 0, 0, 0])
    for _ in range(int(40.0 / np.sqrt(kp / 5.0) / DT)):
        c.step(F, Fd)
    assert np.allclose(c.p_e, [0, 0, 10.0 / kp], rtol=1e-7, atol=1e-15)
    assert np.allclose(c.v_e, 0.0, atol=1e-9)


# -- orientation ------------------------------------------------------------------------------

@pytest.mark.parametrize(
    "tau, Ko",
    [((0.3, -0.2, 0.5), (1.0, 1.0, 1.0)),  # 0.62 rad, about the torque axis
     ((2.0, 0.0, 0.0), (40.0, 40.0, 40.0)),
     ((0.4, 0.5, -0.6), (5.0, 10.0, 20.0))],  # anisotropic: per-axis tau_i / K_i
)
def test_constant_torque_steady_state_rotation(tau, Ko):
    tau, Ko = np.array(tau), np.array(Ko)
    c = AdmittanceController(K=np.concatenate([[2000.0] * 3, Ko]))
    F = np.concatenate([np.zeros(3), tau])
    for _ in range(int(40.0 / np.sqrt(Ko.min() / 0.02) / DT)):
        c.step(F, ZERO6)
    rot = to_scipy(c.q_e)
    assert np.allclose(rot.as_rotvec(), tau / Ko, atol=1e-8)
    if np.all(Ko == Ko[0]):
        assert np.isclose(rot.magnitude(), np.linalg.norm(tau) / Ko[0])
        axis = rot.as_rotvec() / rot.magnitude()
        assert np.allclose(axis, tau / np.linalg.norm(tau))
    assert np.allclose(c.w_e, 0.0, atol=1e-9)
    assert np.isclose(np.linalg.norm(c.q_e), 1.0, atol=1e-14)
    # desired torque cancels a measured one
    c.reset()
    for _ in range(500):
        c.step(F, F)
    assert np.allclose(c.q_e, [1, 0, 0, 0]) and np.allclose(c.p_e, 0.0)


def test_orientation_update_is_eq8_left_multiplication():
    """omega_e is in the frame q_e is expressed in: one step is the inverse of eq. 7."""
    c = AdmittanceController(K=[2000.0] * 3 + [10.0] * 3)
    rng = np.random.default_rng(3)
    c._state[6:10] = S.quat_from_rotvec([0.4, -0.7, 0.3])
    c._state[10:13] = rng.normal(size=3)
    for _ in range(20):
        q0 = c.q_e
        c.step(np.concatenate([np.zeros(3), rng.normal(size=3)]))
        assert np.allclose(S.angular_velocity(q0, c.q_e, DT), c.w_e, atol=1e-9)
        assert np.allclose(S.integrate_orientation(q0, c.w_e, DT), c.q_e, atol=1e-14)


# -- composition X_c = X_d X_e ----------------------------------------------------------------

def test_command_matches_matrix_product():
    rng = np.random.default_rng(7)
    c = AdmittanceController()
    for i in range(20):
        c._state[0:3] = rng.normal(scale=0.01, size=3)
        c._state[6:10] = S.quat_from_rotvec(rng.normal(scale=0.3, size=3))
        p_d = rng.normal(size=3)
        q_d = np.roll(Rotation.random(random_state=i).as_quat(), 1)
        p_c, q_c = c.command(p_d, q_d)
        X = S.pose_to_transform(p_d, q_d) @ S.pose_to_transform(c.p_e, c.q_e)
        assert np.allclose(S.pose_to_transform(p_c, q_c), X, atol=1e-13)
        ref_p, ref_q = S.pose_compose(p_d, q_d, c.p_e, c.q_e)
        assert np.allclose(p_c, ref_p, atol=1e-15) and np.allclose(q_c, ref_q, atol=1e-15)
    # update = step then command
    a, b = AdmittanceController(), AdmittanceController()
    F = np.array([3.0, -2, 1, 0.2, 0.1, -0.3])
    for _ in range(10):
        pa, qa = a.update(F, ZERO6, p_d, q_d)
        b.step(F, ZERO6)
        pb, qb = b.command(p_d, q_d)
        assert np.array_equal(pa, pb) and np.array_equal(qa, qb)


# -- compiled == pure Python; interface -------------------------------------------------------

def test_compiled_equals_pure_python():
    rng = np.random.default_rng(11)
    lim_a, lim_b = GainLimiter(K0=PAPER_LIMITS.upper), GainLimiter(K0=PAPER_LIMITS.upper)
    a = AdmittanceController(limiter=lim_a)
    b = AdmittanceController(limiter=lim_b, compiled=False)
    p_d, q_d = np.array([0.4, 0.0, 0.3]), S.quat_from_rotvec([np.pi, 0, 0])
    for t in range(300):
        F = np.concatenate([rng.normal(scale=20, size=3), rng.normal(scale=2, size=3)])
        Fd = rng.normal(size=6)
        if t % 10 == 0:
            Kreq = rng.uniform(0, 3000, size=6)
            assert np.array_equal(a.set_stiffness(Kreq), b.set_stiffness(Kreq))
        pa, qa = a.update(F, Fd, p_d, q_d)
        pb, qb = b.update(F, Fd, p_d, q_d)
        assert np.allclose(pa, pb, rtol=0, atol=1e-14) and np.allclose(qa, qb, rtol=0, atol=1e-14)
    assert np.allclose(a.state, b.state, rtol=0, atol=1e-13)
    py_kernel = getattr(admittance_update_kernel, "py_func", admittance_update_kernel)
    py = py_kernel(a._state.copy(), a._gains, F, Fd, p_d, q_d, DT)
    jit = admittance_update_kernel(a._state.copy(), a._gains, F, Fd, p_d, q_d, DT)
    assert py[0] and jit[0] and np.allclose(py[1], jit[1], atol=1e-15)


def test_limiter_integration_and_reset():
    lim = GainLimiter(K0=PAPER_LIMITS.upper)
    c = AdmittanceController(limiter=lim)
    assert c.set_stiffness([20.0] * 6).tolist() == [1960.0] * 3 + [39.0] * 3
    assert np.allclose(c.D, critical_damping(M, c.K))
    c.step(np.ones(6))
    c.reset([100.0] * 3 + [5.0] * 3)  # reset with K applies directly and resets the limiter
    assert c.K.tolist() == lim.K.tolist() == [100.0] * 3 + [5.0] * 3
    assert c.state.tolist() == [0.0] * 6 + [1.0, 0, 0, 0] + [0.0] * 3
    with pytest.raises(ValueError):
        c.reset([10.0] * 6)  # outside the limiter's range


def test_input_validation_leaves_state_unchanged():
    c = AdmittanceController()
    c.step(np.ones(6))
    before = c.state
    with pytest.raises(ValueError):
        c.step([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="non-finite"):
        c.step([1.0, np.nan, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="non-finite"):
        c.update(np.ones(6), [np.inf, 0, 0, 0, 0, 0], np.zeros(3), [1.0, 0, 0, 0])
    with pytest.raises(ValueError):
        c.command(np.zeros(3), [1.0, 0, 0])
    assert np.array_equal(c.state, before)
    for kw in ({"M": (5, 5, 5, 0, 1, 1)}, {"zeta": 0.0}, {"dt": -1e-3}, {"M": (1, 2)}):
        with pytest.raises(ValueError):
            AdmittanceController(**kw)


def test_outputs_are_copies():
    c = AdmittanceController()
    p_e, q_e = c.step(np.ones(6))
    p_e[:] = 99.0
    q_e[:] = 0.0
    assert c.p_e[0] != 99.0 and np.isclose(np.linalg.norm(c.q_e), 1.0)


def test_control_imports_no_simulator():
    code = ("import sys, contact_skills.control; "
            "bad = [m for m in ('mujoco', 'torch', 'stable_baselines3') if m in sys.modules]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
