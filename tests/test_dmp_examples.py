"""The synthetic peg demonstration used by the DMP tests, the benchmark and the CLI example."""

from __future__ import annotations

import numpy as np
import pytest

from contact_skills.core.examples import synthetic_demonstration


def test_deterministic_for_a_seed_and_different_across_seeds() -> None:
    a, b, c = (
        synthetic_demonstration(seed=4),
        synthetic_demonstration(seed=4),
        synthetic_demonstration(seed=5),
    )
    for name in ("t", "positions", "quaternions", "wrenches"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert np.max(np.abs(a.positions - c.positions)) > 1e-4
    assert np.max(np.abs(a.wrenches - c.wrenches)) > 0.5


def test_peg_like_motion_with_a_sharp_overshooting_contact_transient() -> None:
    demo = synthetic_demonstration(duration=20.0, rate=1000.0, seed=0)
    assert len(demo) == 20001 and demo.duration == pytest.approx(20.0)
    x, fz, t = demo.positions, demo.wrenches[:, 2], demo.t
    assert x[0, 2] == pytest.approx(x[-1, 2])  # retracts to the start height
    assert np.linalg.norm(x[-1, :2] - x[0, :2]) > 0.05  # above the hole, away from the start
    assert x[:, 2].min() < x[0, 2] - 0.05  # went down into the hole
    tc = demo.meta["t_contact"]
    before, after = t < tc - 0.01, (t > tc) & (t < tc + 0.3)
    assert np.max(np.abs(fz[before])) < 0.2  # free motion: sensor noise only
    press = np.median(fz[(t > tc + 1.0) & (t < tc + 3.0)])
    assert press > 10.0
    assert fz[after].max() > 1.3 * press  # overshoot of the stiff contact
    rise = t[after][np.argmax(fz[after] > 0.9 * press)] - tc
    assert rise < 0.05  # sharp: reaches 90 % within 50 ms
    angles = 2 * np.arccos(np.clip(np.abs(demo.quaternions @ demo.quaternions[0]), 0, 1))
    assert 0.01 < angles.max() < 0.2  # the orientation varies a little
    np.testing.assert_allclose(np.linalg.norm(demo.quaternions, axis=1), 1.0, atol=1e-12)


def test_motion_does_not_depend_on_the_sample_rate() -> None:
    fine, coarse = (
        synthetic_demonstration(rate=1000.0, seed=2),
        synthetic_demonstration(rate=100.0, seed=2),
    )
    np.testing.assert_allclose(fine.positions[::10], coarse.positions, atol=1e-12)
    np.testing.assert_allclose(fine.quaternions[::10], coarse.quaternions, atol=1e-12)
    assert fine.meta["t_contact"] == coarse.meta["t_contact"]


@pytest.mark.parametrize("kwargs", [{"duration": 0.5}, {"rate": 0.0}])
def test_rejects_bad_arguments(kwargs) -> None:
    with pytest.raises(ValueError):
        synthetic_demonstration(**kwargs)
