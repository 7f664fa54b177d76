"""The report's statistics against worked examples: closed forms computed here, apart from the
libraries the functions call, and published values (Wilson 1927; Holm 1979's procedure by
hand; rliable's IQM and probability of improvement on inputs whose answer is known)."""

from __future__ import annotations

import math
from fractions import Fraction
from statistics import NormalDist

import numpy as np
import pytest

from contact_skills.experiments import statistics

Z95 = NormalDist().inv_cdf(0.975)  # 1.959964..., the library's, not the rounded 1.96


def _wilson(k, n, z=Z95):
    """Wilson (1927) in closed form: the centre and half-width of the score interval."""
    p = k / n
    d = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / d
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return centre - half, centre + half


def test_wilson_9_of_10_is_the_closed_form():
    lo, hi = statistics.wilson(9, 10)
    assert (lo, hi) == pytest.approx(_wilson(9, 10), abs=1e-12)
    assert (lo, hi) == pytest.approx((0.5958, 0.9821), abs=5e-5)
    # with z rounded to 1.96 the ends move by 6e-6: the interval is the exact quantile's
    assert lo != pytest.approx(_wilson(9, 10, z=1.96)[0], abs=1e-6)


@pytest.mark.parametrize("n", [1, 6, 10, 100])
def test_wilson_at_none_and_all(n):
    """0 of n: from 0 to z^2 / (n + z^2); n of n its mirror; no trials, no interval."""
    top = Z95 ** 2 / (n + Z95 ** 2)
    assert statistics.wilson(0, n) == pytest.approx((0.0, top), abs=1e-12)
    assert statistics.wilson(n, n) == pytest.approx((1 - top, 1.0), abs=1e-12)
    assert all(math.isnan(x) for x in statistics.wilson(0, 0))


def test_wilson_at_another_confidence():
    z = NormalDist().inv_cdf(0.95)
    assert statistics.wilson(7, 20, confidence=0.90) == pytest.approx(_wilson(7, 20, z),
                                                                        abs=1e-12)


@pytest.mark.parametrize("a_only, b_only, want", [
    (3, 0, Fraction(2, 2 ** 3)),              # 2 * P(X = 0), X ~ Bin(3, 1/2)
    (5, 1, Fraction(2 * (1 + 6), 2 ** 6)),    # 2 * P(X <= 1), X ~ Bin(6, 1/2)
    (1, 5, Fraction(2 * (1 + 6), 2 ** 6)),
    (11, 0, Fraction(2, 2 ** 11)),
    (2, 8, Fraction(2 * (1 + 10 + 45), 2 ** 10)),
    (4, 4, Fraction(1)),                      # capped at 1
    (0, 0, Fraction(1)),                      # no discordant pair, no evidence
])
def test_the_sign_test_is_the_exact_binomial_tail(a_only, b_only, want):
    assert statistics.sign_test(a_only, b_only) == pytest.approx(float(want), rel=1e-12)


def test_holm_on_three_p_values():
    """Sorted 0.01, 0.03, 0.04 times 3, 2, 1: 0.03, 0.06, 0.04, then made non-decreasing;
    Bonferroni would give 0.03, 0.12, 0.09 and Benjamini-Hochberg 0.03, 0.04, 0.04."""
    assert statistics.holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06], abs=1e-12)


def test_holm_caps_at_one_and_keeps_the_order_given():
    assert statistics.holm([0.6, 0.5]) == pytest.approx([1.0, 1.0])
    assert statistics.holm([0.04, 0.001, 0.5, 0.02]) == pytest.approx(
        [0.08, 0.004, 0.5, 0.06], abs=1e-12)
    assert statistics.holm([0.2]) == [0.2]
    assert statistics.holm([]) == []
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        statistics.holm([0.1, 1.5])


def test_iqm_is_the_mean_of_the_middle_half():
    assert statistics.iqm([8, 1, 7, 2, 6, 3, 5, 4]) == pytest.approx(4.5)  # mean of 3..6
    assert statistics.iqm([0.0, 0.8, 0.9, 1.0]) == pytest.approx(0.85)   # one cut each end
    assert statistics.iqm([0.74, 0.97, 0.9]) == pytest.approx(np.mean([0.74, 0.97, 0.9]))


def test_seed_summary_of_per_seed_rates():
    rates = [0.0, 0.8, 0.85, 0.9, 0.95, 1.0, 0.9, 0.88]
    mean, centre, (lo, hi) = statistics.seed_summary(rates, n_resamples=2000)
    assert mean == pytest.approx(np.mean(rates))
    assert centre == pytest.approx(np.mean([0.85, 0.88, 0.9, 0.9]))  # the 8 sorted, 3rd-6th
    assert min(rates) <= lo < centre < hi <= max(rates)
    _, _, of_mean = statistics.seed_summary(rates, interval_of="mean", n_resamples=2000)
    assert of_mean[0] < lo  # the failed seed drags the mean's resamples, not the IQM's


def test_seed_summary_is_reproducible_with_its_seed():
    rates = [0.74, 0.97, 0.9, 0.81, 0.93]
    one = statistics.seed_summary(rates, n_resamples=500, seed=3)
    assert statistics.seed_summary(rates, n_resamples=500, seed=3) == one
    assert statistics.seed_summary(rates, n_resamples=500, seed=4)[2] != one[2]


def test_seed_summary_resamples_within_each_stratum():
    """Two strata (say, demonstrations), one all 0.2 and one all 0.8: every stratified
    resample holds three of each, so the interval is the point; pooled, it would not be."""
    x = [[0.2, 0.8], [0.2, 0.8], [0.2, 0.8]]
    assert statistics.seed_summary(x, n_resamples=500) == (0.5, 0.5, (0.5, 0.5))
    pooled = statistics.seed_summary([0.2, 0.8] * 3, n_resamples=500)[2]
    assert pooled[0] < 0.5 < pooled[1]


def test_seed_summary_needs_two_seeds_for_an_interval():
    mean, centre, ci = statistics.seed_summary([0.9])
    assert (mean, centre) == (0.9, 0.9) and all(math.isnan(v) for v in ci)
    assert statistics.seed_summary([0.9, 0.9, 0.9], n_resamples=100)[2] == (0.9, 0.9)
    with pytest.raises(ValueError, match="interval_of"):
        statistics.seed_summary([0.9, 0.8], interval_of="median")


@pytest.mark.parametrize("x, y, want", [
    ([0.9, 0.95, 0.97], 0.8, 1.0),                 # every seed above the baseline
    ([0.9, 0.95, 0.97], [0.5, 0.6], 1.0),
    ([0.5, 0.6], [0.9, 0.95, 0.97], 0.0),          # every seed below
    ([0.9, 0.9, 0.9], 0.9, 0.5),                   # alike: ties count a half
    ([0.7, 0.8, 0.9], [0.7, 0.8, 0.9], 0.5),
    ([0.9, 0.95, 0.8], [0.85, 0.9], 3.5 / 6),      # 1 + 0.5, 1 + 1, 0 + 0 of 6 pairs
])
def test_probability_of_improvement_with_a_known_answer(x, y, want):
    p, (lo, hi) = statistics.probability_of_improvement(x, y, n_resamples=500)
    assert p == pytest.approx(want, abs=1e-12)
    assert lo <= p <= hi
    if want in (0.0, 1.0):
        assert (lo, hi) == (want, want)


def test_probability_of_improvement_interval_spans_the_seeds_and_is_reproducible():
    x, y = [0.74, 0.97, 0.9, 0.86], 0.88
    p, ci = statistics.probability_of_improvement(x, y, n_resamples=1000, seed=5)
    assert p == 0.5 and ci == (0.0, 1.0)  # one to four resampled seeds can be above
    assert statistics.probability_of_improvement(x, y, n_resamples=1000, seed=5) == (p, ci)
    one = statistics.probability_of_improvement([0.9], 0.8)
    assert one[0] == 1.0 and all(math.isnan(v) for v in one[1])


def _row(*blocks):
    """A row's ``trial_successes`` and ``per_demo`` from ``(demo seed, successes)`` blocks, in
    the order a SAC row lists them (run by run, each run's demonstrations)."""
    return {"trial_successes": [bool(x) for _, f in blocks for x in f],
            "per_demo": [{"demo_seed": d, "n": len(f), "successes": sum(f)} for d, f in blocks]}


def test_paired_by_trial_counts_each_baseline_trial_once():
    """Three training seeds on the trials of one demonstration against a baseline's: a (3, 4)
    and a (1, 4) array, not the baseline's four trials repeated for each seed."""
    seeds = [[1, 1, 0, 0], [1, 1, 1, 1], [0, 1, 0, 1]]
    sac, base = _row(*((0, f) for f in seeds)), _row((0, [1, 0, 0, 1]))
    a, b = statistics.paired_by_trial(sac, base)
    assert a.tolist() == seeds and b.tolist() == [[1, 0, 0, 1]]
    assert statistics.paired_difference(a, b).trials == 4


def test_paired_by_trial_pairs_the_demonstrations_both_ran():
    """SAC on two demonstrations (two seeds each), the baseline on the first only (quick mode's
    ``baseline_demos``): the second's trials are left out, not paired with the first's."""
    sac = _row((0, [1, 0]), (1, [1, 1]), (0, [0, 0]), (1, [1, 0]))
    a, b = statistics.paired_by_trial(sac, _row((0, [0, 1])))
    assert a.tolist() == [[1, 0], [0, 0]] and b.tolist() == [[0, 1]]
    a, b = statistics.paired_by_trial(sac, _row((0, [0, 1]), (1, [1, 1])))
    assert a.tolist() == [[1, 0, 1, 1], [0, 0, 1, 0]] and b.tolist() == [[0, 1, 1, 1]]
    empty = statistics.paired_by_trial({}, _row((0, [0, 1])))
    assert empty[0].size == empty[1].size == 0
    with pytest.raises(ValueError, match="different number of training seeds"):
        statistics.paired_by_trial(_row((0, [1]), (1, [1]), (0, [1])), _row((0, [1]), (1, [0])))


def test_paired_difference_averages_the_seeds_on_each_trial():
    """Two seeds against six baseline successes of ten: per trial 0 (five times), 1/2 - 1 (the
    second seed's failure on trial 5) and 1 - 0 (four times): mean 0.35; SAC ahead on 4 trials
    and behind on 1 of 10 (not 8 and 1 of 20 as pooling the seeds would count), sign test
    2 (1 + 5) / 2^5."""
    sac = [[1] * 10, [1] * 5 + [0] + [1] * 4]
    base = [[1] * 6 + [0] * 4]
    pair = statistics.paired_difference(sac, base, n_resamples=2000)
    assert pair.difference == pytest.approx(0.35)
    assert (pair.a_ahead, pair.b_ahead, pair.trials) == (4, 1, 10)
    assert pair.p == pytest.approx(12 / 32)
    assert pair.low <= pair.difference <= pair.high
    one = statistics.paired_difference(sac[0], base, n_resamples=2000)  # McNemar's exact test
    assert (one.a_ahead, one.b_ahead, one.trials, one.p) == (4, 0, 10, pytest.approx(2 / 16))


def test_the_paired_interval_is_the_bootstrap_of_the_trials():
    """One trial won of 20, the rest alike: a resample holds X ~ Bin(20, 1/20) wins, and
    P(X = 0) = 0.358 > 2.5 %, P(X <= 2) = 0.925 and P(X <= 3) = 0.984 straddle 97.5 %: the
    percentile interval is (0, 3 / 20). Every trial alike: the point, not a bootstrap."""
    pair = statistics.paired_difference([1] + [0] * 19, [0] * 20)
    assert (pair.low, pair.high) == pytest.approx((0.0, 0.15), abs=1e-12)
    alike = statistics.paired_difference([[1, 1, 1], [0, 0, 0]], [[0, 0, 0]])  # +1/2 each
    assert (alike.difference, alike.low, alike.high) == (0.5, 0.5, 0.5)
    assert math.isnan(statistics.paired_difference([1], [0]).low)


def _three_seeds(second_half):
    """Three seeds on 20 trials against a baseline that succeeds on trials 12-19: on 0-11 one
    seed succeeds (+1/3 each), on 12-13 ``second_half`` of the seeds do (then 14-19 alike)."""
    a = np.zeros((3, 20))
    for j in range(3):
        a[j, 4 * j:4 * j + 4] = 1
    a[:second_half, 12:14] = 1
    a[:, 14:] = 1
    b = np.zeros((1, 20))
    b[0, 12:] = 1
    return a, b


def test_the_verdict_flips_when_the_interval_s_lower_bound_crosses_zero():
    """The same signs (SAC ahead on 12 trials, behind on 2: p = 2 (1 + 14 + 91) / 2^14) with
    the two lost trials lost by all three seeds or by one: only the interval moves, and with
    it the verdict."""
    level, ahead = (statistics.paired_difference(*_three_seeds(k)) for k in (0, 2))
    assert level.p == ahead.p == pytest.approx(212 / 2 ** 14)
    assert (level.difference, ahead.difference) == pytest.approx((2 / 20, (4 - 2 / 3) / 20))
    assert level.low < 0 < ahead.low
    assert statistics.verdict(level.low, level.high, level.p) == "level"
    assert statistics.verdict(ahead.low, ahead.high, ahead.p) == "ahead"
    # the rule itself, at the bound and at the level
    assert statistics.verdict(1e-9, 0.2, 0.01) == "ahead"
    assert statistics.verdict(0.0, 0.2, 0.01) == "level"
    assert statistics.verdict(-0.2, -1e-9, 0.01) == "behind"
    assert statistics.verdict(0.1, 0.2, 0.051) == "level"  # the adjusted test must agree
    assert statistics.verdict(0.1, 0.2, 0.05) == "ahead"
    assert statistics.verdict(float("nan"), float("nan"), float("nan")) == "level"
