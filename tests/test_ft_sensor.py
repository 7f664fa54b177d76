"""The Axia80's signal path on its own: sampling, on-board filter, noise, latency, settings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from contact_skills.sim.ft_sensor import AXIA80_SAMPLE_RATES, SI_500_20, Axia80, deliver

U = np.array([1.0, -2.0, 3.0, 0.1, -0.2, 0.3])  # a step, N and Nm


def run(sensor: Axia80, inputs: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
    """What the loop reads at each read-out for ``inputs`` (n, 6) held over the cycles; the first
    read-out primes the sensor (a reset)."""
    p, z = sensor.params(), sensor.new_state()
    if noise is None:
        noise = np.zeros((sensor.noise_rows_per_cycle * len(inputs), 6))
    out = np.empty_like(inputs)
    idx = 0
    for k, x in enumerate(inputs):
        idx = deliver(np.ascontiguousarray(x), p, z, noise, idx, out[k])
    return out


def test_filter_step_response_is_the_first_order_closed_form():
    sensor = Axia80(sample_rate=1953, lowpass=50.0, noise=(0.0, 0.0), ranges=None, latency=0)
    a = 1.0 - math.exp(-2.0 * math.pi * 50.0 / 1953.0)
    assert sensor.coefficient == pytest.approx(a, rel=1e-15)
    inputs = np.zeros((41, 6))
    inputs[1:] = U  # settled at zero, then the step during read-out cycle 1
    y = run(sensor, inputs)
    j = np.arange(41)
    n = j * 1953 // 1000  # internal samples since the step, at 1953 Hz: 1 or 2 per cycle
    assert set(np.diff(n)) == {1, 2}
    expected = (1.0 - (1.0 - a) ** n)[:, None] * U
    np.testing.assert_allclose(y, expected, rtol=1e-12, atol=1e-15)


def test_without_filter_a_slow_sample_rate_repeats_samples():
    # 488 Hz < 1 kHz: a read-out without a new internal sample repeats the last one (manual 5.3.1)
    sensor = Axia80(sample_rate=488, noise=(0.0, 0.0), ranges=None, latency=0)
    ramp = np.arange(30.0)[:, None] * U
    y = run(sensor, ramp)
    n = np.arange(30) * 488 // 1000
    last_sampled = np.array([np.flatnonzero(n == n[k])[0] for k in range(30)])  # its cycle
    np.testing.assert_array_equal(y, ramp[last_sampled])
    assert (last_sampled != np.arange(30)).sum() > 10


@pytest.mark.parametrize("latency", [0, 1, 3])
def test_latency_delays_by_exactly_that_many_cycles(latency):
    sensor = Axia80(noise=(0.0, 0.0), ranges=None, latency=latency)
    x = np.random.default_rng(1).normal(size=(50, 6))
    y = run(sensor, x)
    np.testing.assert_array_equal(y[latency:], x[: 50 - latency])
    np.testing.assert_array_equal(y[:latency], np.repeat(x[:1], latency, axis=0))


@pytest.mark.parametrize("lowpass", [None, 200.0])
def test_noise_std_is_the_set_one_filtered_by_the_onboard_filter(lowpass):
    sensor = Axia80(sample_rate=7912, lowpass=lowpass, noise=(0.1, 0.005), latency=0)
    n = 20_000
    noise = np.random.default_rng(0).standard_normal((sensor.noise_rows_per_cycle * n, 6))
    y = run(sensor, np.zeros((n, 6)), noise)
    a = sensor.coefficient
    gain = math.sqrt(a / (2.0 - a))  # stationary std of y += a (e - y) for unit white e
    assert (gain == 1.0) == (lowpass is None)
    std = gain * np.array([0.1] * 3 + [0.005] * 3)
    np.testing.assert_allclose(y[100:].std(axis=0), std, rtol=0.05)
    assert np.all(np.abs(y[100:].mean(axis=0)) < 0.05 * std)


def test_without_filter_a_cycle_uses_one_noise_row_and_adds_it_as_the_robot_always_did():
    sensor = Axia80(noise=(0.1, 0.005), ranges=None, latency=0)
    x = np.random.default_rng(2).normal(size=(5, 6))
    noise = np.random.default_rng(3).standard_normal((5, 6))
    y = run(sensor, x, noise)
    np.testing.assert_array_equal(y, x + np.array([0.1] * 3 + [0.005] * 3) * noise)


def test_defaults_are_the_documented_ones():
    s = Axia80()
    assert s.sample_rate == max(AXIA80_SAMPLE_RATES) == 7912
    assert s.lowpass is None and s.coefficient == 1.0  # power-on default: no filtering
    assert tuple(s.ranges) == SI_500_20 == (500.0, 500.0, 900.0, 20.0, 20.0, 20.0)
    assert s.noise_rows_per_cycle == 1


@pytest.mark.parametrize("kw", [{"sample_rate": 1000}, {"lowpass": 0.0}, {"lowpass": 4000.0},
                                {"noise": (-0.1, 0.0)}, {"ranges": (1.0,) * 5},
                                {"latency": -1}, {"latency": 1.5}])
def test_rejects_settings_the_sensor_does_not_have(kw):
    with pytest.raises(ValueError):
        Axia80(**kw)
