"""The statistics the report reads its rows with, from well-kept libraries (scipy.stats,
statsmodels) rather than written by hand.

Rates of trials: the Wilson interval of a success rate, and the exact sign test of the trials
where one of two paired rows is ahead (trial ``i`` is alike in every condition).

Learned methods, where the training seed is the unit (Agarwal et al. 2021, "Deep Reinforcement
Learning at the Edge of the Statistical Precipice", NeurIPS, the paper of the rliable library):
the mean and interquartile mean of the per-seed rates with a stratified bootstrap interval
(:func:`seed_summary`), and the probability that a seed improves on a baseline
(:func:`probability_of_improvement`). Many comparisons: Holm's family-wise correction
(:func:`holm`).

Two rows compared trial by trial with each trial counted once (:func:`paired_by_trial`,
:func:`paired_difference`): on trial ``i`` a row's success averaged over its training seeds, so
that a baseline's trial meets the seeds of a learned method once, not once per seed; the
difference of the two rows is the mean of the per-trial differences, with a percentile bootstrap
interval over the trials, and the exact sign test counts the trials where either side is ahead.
:func:`verdict` reads an interval and a family-wise adjusted p-value as ahead, behind or level.

scipy.stats and statsmodels are imported in the functions that use them, so that importing the
report stays light.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "ALPHA",
    "BOOTSTRAP_RESAMPLES",
    "Paired",
    "holm",
    "iqm",
    "paired_by_trial",
    "paired_difference",
    "probability_of_improvement",
    "seed_summary",
    "sign_test",
    "verdict",
    "wilson",
]

BOOTSTRAP_RESAMPLES = 50_000
"""Resamples of every bootstrap here: rliable's default (``reps=50000``)."""

ALPHA = 0.05
"""The family-wise level of every verdict here: 95 % intervals, adjusted p-values at most 0.05."""

_NAN2 = (float("nan"), float("nan"))


def wilson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval (95 % by default) of ``k`` successes in ``n`` trials:
    ``scipy.stats.binomtest(k, n).proportion_ci(method="wilson")`` (Wilson 1927, with the
    normal quantile of ``confidence``, 1.95996 for 95 %). ``(nan, nan)`` for no trials."""
    from scipy.stats import binomtest

    if n <= 0:
        return _NAN2
    ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


def sign_test(a_only: int, b_only: int) -> float:
    """Exact two-sided sign test (McNemar's exact test) of the discordant pairs: the chance of a
    split at least this uneven if either side were as likely to win each pair,
    ``scipy.stats.binomtest(a_only, a_only + b_only, 0.5).pvalue``; 1 without discordant
    pairs."""
    from scipy.stats import binomtest

    n = a_only + b_only
    if n == 0:
        return 1.0
    return float(binomtest(a_only, n, 0.5).pvalue)


def iqm(values: ArrayLike, axis: int | None = None) -> float | np.ndarray:
    """Interquartile mean: the mean of the middle half, ``scipy.stats.trim_mean(values, 0.25)``
    as rliable computes it (Agarwal et al. 2021), which trims ``floor(n / 4)`` values at each
    end, so it is the mean of fewer than four values. Over all values unless ``axis``."""
    from scipy.stats import trim_mean

    return trim_mean(np.asarray(values, dtype=float), 0.25, axis=axis)


def _strata(rates: ArrayLike) -> np.ndarray:
    """Per-seed rates as a (seeds, strata) array: a flat list is one stratum."""
    x = np.asarray(rates, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.size == 0:
        raise ValueError(f"want per-seed rates, (seeds,) or (seeds, strata), got shape {x.shape}")
    return x


def seed_summary(rates_per_seed: ArrayLike, *, interval_of: str = "iqm",
                 confidence: float = 0.95, n_resamples: int = BOOTSTRAP_RESAMPLES,
                 seed: int = 0) -> tuple[float, float, tuple[float, float]]:
    """A learned method's rate with the training seed as the unit: ``(mean, IQM, (lo, hi))``.

    ``rates_per_seed`` is one success rate per training seed, or a (seeds, strata) array of them
    (e.g. one column per demonstration or task). Mean and interquartile mean (:func:`iqm`) are
    over all its values, as rliable aggregates runs and tasks (Agarwal et al. 2021). ``(lo, hi)``
    is the percentile bootstrap interval (rliable's default method; BCa's jackknife degenerates
    at a handful of seeds) of the IQM, or of the mean with ``interval_of="mean"``, from
    ``scipy.stats.bootstrap``: stratified as rliable's, each stratum's seeds resampled with
    replacement apart from the others', ``n_resamples`` times (:data:`BOOTSTRAP_RESAMPLES`) with
    the fixed ``random_state`` ``numpy.random.default_rng(seed)``, so one input gives one
    interval. It spans the seeds' spread only, not the binomial noise of each seed's trials.
    ``(nan, nan)`` with fewer than two seeds, which a bootstrap cannot resample."""
    from scipy.stats import bootstrap

    x = _strata(rates_per_seed)
    if interval_of not in ("iqm", "mean"):
        raise ValueError(f"interval_of is 'iqm' or 'mean', not {interval_of!r}")
    mean, centre = float(x.mean()), float(iqm(x, axis=None))
    if x.shape[0] < 2:
        return mean, centre, _NAN2

    def statistic(*columns: np.ndarray, axis: int = -1) -> np.ndarray:
        pooled = np.concatenate(columns, axis=axis)
        return iqm(pooled, axis=axis) if interval_of == "iqm" else pooled.mean(axis=axis)

    res = bootstrap(tuple(x.T), statistic, n_resamples=n_resamples, vectorized=True,
                    confidence_level=confidence, method="percentile",
                    random_state=np.random.default_rng(seed))
    ci = res.confidence_interval
    return mean, centre, (float(ci.low), float(ci.high))


def probability_of_improvement(x_seeds: ArrayLike, y: ArrayLike | float, *,
                               confidence: float = 0.95, n_resamples: int = BOOTSTRAP_RESAMPLES,
                               seed: int = 0) -> tuple[float, tuple[float, float]]:
    """The probability that a training seed of ``x`` beats ``y``, ``(P, (lo, hi))``, as rliable
    defines it (Agarwal et al. 2021): ``P(X > Y) + 0.5 P(X = Y)`` over all pairs of
    an ``x`` seed's rate and a ``y`` rate, i.e. the Mann-Whitney U statistic of ``x`` against
    ``y`` (``scipy.stats.mannwhitneyu``) over ``len(x) * len(y)``. 1 if every seed is above
    every ``y``, 0.5 if the two are alike.

    ``y`` is one rate (a baseline with no training seed: the best fixed stiffness) or the
    per-seed rates of another learned method. ``(lo, hi)`` is the percentile bootstrap interval
    from ``scipy.stats.bootstrap``: ``x``'s seeds and, if it has two or more, ``y``'s resampled
    apart (rliable's stratified bootstrap of one task), ``n_resamples`` times with the fixed
    ``random_state`` ``numpy.random.default_rng(seed)``. A single ``y`` is held fixed, so the
    interval spans ``x``'s seeds only, not the baseline's own trials. ``(nan, nan)`` with fewer
    than two ``x`` seeds."""
    from scipy.stats import bootstrap, mannwhitneyu

    x = np.asarray(x_seeds, dtype=float).ravel()
    ys = np.atleast_1d(np.asarray(y, dtype=float)).ravel()
    if x.size == 0 or ys.size == 0:
        raise ValueError("probability_of_improvement needs rates on both sides")
    pairs = x.size * ys.size

    def statistic(xs: np.ndarray, other: np.ndarray = ys, axis: int = -1) -> np.ndarray:
        return mannwhitneyu(xs, other, axis=axis, method="asymptotic").statistic / pairs

    p = float(statistic(x))
    if x.size < 2:
        return p, _NAN2
    data = (x, ys) if ys.size >= 2 else (x,)
    res = bootstrap(data, statistic, n_resamples=n_resamples, vectorized=True,
                    confidence_level=confidence, method="percentile",
                    random_state=np.random.default_rng(seed))
    ci = res.confidence_interval
    return p, (float(ci.low), float(ci.high))


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down family-wise correction (Holm 1979, "A simple sequentially rejective
    multiple test procedure", *Scandinavian Journal of Statistics* 6, 65-70) of a family of
    p-values: the adjusted p-values, in the order given, from
    ``statsmodels.stats.multitest.multipletests(p_values, method="holm")``. The ``i``-th smallest
    of ``m`` is multiplied by ``m - i + 1``, kept at least as large as the one before and capped
    at 1; a hypothesis is rejected at family-wise level ``alpha`` where its adjusted p-value is
    at most ``alpha``."""
    from statsmodels.stats.multitest import multipletests

    p = np.asarray(p_values, dtype=float)
    if p.size == 0:
        return []
    if np.isnan(p).any() or (p < 0).any() or (p > 1).any():
        raise ValueError(f"p-values lie in [0, 1], got {p_values!r}")
    return [float(v) for v in multipletests(p, method="holm")[1]]


def _seed_blocks(row: Mapping[str, Any]) -> dict[int, list[list[bool]]]:
    """A row's trial successes by demonstration, one list per training seed: its
    ``trial_successes`` run in the order of its ``per_demo`` blocks, and the ``j``-th block of a
    demonstration is training seed ``j``'s (a SAC row lists its blocks run by run; a baseline
    has one block per demonstration). Empty if the row lacks its trials' successes."""
    flags, out, i = list(row.get("trial_successes", ())), {}, 0
    for d in row.get("per_demo", ()):
        out.setdefault(d["demo_seed"], []).append(flags[i:i + d["n"]])
        i += d["n"]
    return out if flags and i == len(flags) else {}


def paired_by_trial(a: Mapping[str, Any], b: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """Two rows' trial successes, each trial once: ``(A, B)``, a (seeds of ``a``, trials) and a
    (seeds of ``b``, trials) array of 0 and 1, column ``i`` the same trial (the same variation)
    in both. The trials are those of every demonstration both rows ran, in ``a``'s order, where
    every seed of both has the same number of them; a baseline is one "seed". Two (0, 0) arrays
    if either row lacks its trials' successes or they share no demonstration."""
    mine, theirs = _seed_blocks(a), _seed_blocks(b)
    demos = [d for d in mine if d in theirs
             and len({len(f) for f in mine[d] + theirs[d]}) == 1]
    if not demos:
        return np.zeros((0, 0)), np.zeros((0, 0))
    for name, blocks in (("a", mine), ("b", theirs)):
        if len({len(blocks[d]) for d in demos}) != 1:
            raise ValueError(f"row {name} has a different number of training seeds on "
                             "different demonstrations")

    def matrix(blocks: dict[int, list[list[bool]]]) -> np.ndarray:
        seeds = len(blocks[demos[0]])
        return np.array([[x for d in demos for x in blocks[d][j]] for j in range(seeds)],
                        dtype=float)

    return matrix(mine), matrix(theirs)


@dataclass(frozen=True)
class Paired:
    """Two rows compared trial by trial (:func:`paired_difference`): the mean over trials of
    ``a``'s seed mean minus ``b``'s, its interval, on how many trials either side was ahead, of
    how many, and the sign test's p-value (not yet corrected for a family)."""

    difference: float
    low: float
    high: float
    a_ahead: int
    b_ahead: int
    trials: int
    p: float


def paired_difference(a: ArrayLike, b: ArrayLike, *, confidence: float = 1 - ALPHA,
                      n_resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0) -> Paired:
    """``a`` against ``b``, each trial once: ``a`` and ``b`` are (seeds, trials) arrays of
    successes (:func:`paired_by_trial`; a 1-D array is one seed). On trial ``i``, ``d_i`` is
    ``a``'s success averaged over its seeds minus ``b``'s; the difference is the mean of the
    ``d_i``, with the percentile bootstrap interval (``scipy.stats.bootstrap``, the trials
    resampled with replacement, ``n_resamples`` times with the fixed ``random_state``
    ``numpy.random.default_rng(seed)``), and the exact sign test (:func:`sign_test`) counts the
    trials with ``d_i > 0`` against those with ``d_i < 0``, so its n is at most the number of
    trials, whatever the seeds. With one seed a side this is McNemar's exact test. The interval
    is of these trained policies on these trials: the seeds' spread is :func:`seed_summary`'s
    and :func:`probability_of_improvement`'s. ``(nan, nan)`` with fewer than two trials."""
    from scipy.stats import bootstrap

    x, y = np.atleast_2d(np.asarray(a, dtype=float)), np.atleast_2d(np.asarray(b, dtype=float))
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"paired trials need equal counts, got {x.shape[1]} and {y.shape[1]}")
    d = x.mean(axis=0) - y.mean(axis=0)
    ahead, behind = int((d > 0).sum()), int((d < 0).sum())
    p = sign_test(ahead, behind)
    if d.size < 2:
        return Paired(float(d.mean()) if d.size else float("nan"), *_NAN2, ahead, behind,
                      int(d.size), p)
    if np.all(d == d[0]):  # every resample is the point: the bootstrap has nothing to vary
        lo = hi = float(d[0])
    else:
        ci = bootstrap((d,), np.mean, n_resamples=n_resamples, vectorized=True, batch=10_000,
                       confidence_level=confidence, method="percentile",
                       random_state=np.random.default_rng(seed)).confidence_interval
        lo, hi = float(ci.low), float(ci.high)
    return Paired(float(d.mean()), lo, hi, ahead, behind, int(d.size), p)


def verdict(low: float, high: float, p_adjusted: float, alpha: float = ALPHA) -> str:
    """``"ahead"`` where the interval of the difference lies above zero and the family-wise
    adjusted p-value (:func:`holm`) is at most ``alpha``, ``"behind"`` where it lies below zero
    and the p-value is as small, ``"level"`` otherwise (also with no interval)."""
    if not p_adjusted <= alpha:  # nan too
        return "level"
    return "ahead" if low > 0 else "behind" if high < 0 else "level"
