"""The minimum-jerk profile: rest to rest, its derivative against finite differences, and the
peak rates the joint moves' duration is computed from."""

import numpy as np

from contact_skills.core.profiles import minimum_jerk, minimum_jerk_rate


def test_minimum_jerk_goes_from_rest_to_rest_and_its_derivative_matches_finite_differences():
    tau = np.linspace(0.0, 1.0, 100_001)
    s, ds = minimum_jerk(tau), minimum_jerk_rate(tau)
    assert (s[0], s[-1], s[50_000]) == (0.0, 1.0, 0.5) and np.all(np.diff(s) >= 0)
    np.testing.assert_allclose(ds[1:-1], np.gradient(s, tau)[1:-1], atol=1e-8)
    dds = np.gradient(ds, tau)
    assert ds[0] == ds[-1] == 0.0 and abs(dds[0]) < 1e-3 and abs(dds[-1]) < 1e-3
    # the peaks FrankaConfig's joint moves are timed by (franka.joint_move_duration)
    assert ds.max() == 1.875
    np.testing.assert_allclose(abs(dds).max(), 10 / np.sqrt(3), rtol=1e-6)  # 5.7735
    # clamped outside [0, 1]
    assert (minimum_jerk(-0.5), minimum_jerk(2.0), minimum_jerk_rate(2.0)) == (0.0, 1.0, 0.0)
    # a float stays a Python float (the robot's 1 kHz loops), equal to the array's value
    assert type(minimum_jerk(0.3)) is float and minimum_jerk(0.3) == minimum_jerk(np.array(0.3))
    assert minimum_jerk_rate(0.3) == minimum_jerk_rate(np.array([0.3]))[0]
