"""The report's comparisons of learned methods, with the training seed as the unit and each trial
counted once: SAC against the best baseline per offset, and the ablation's variants against the
paper's SAC.

The rules, stated once in the report (:data:`METHOD`): a learned row's rate is summarised across
its training seeds (per-seed rates, their mean and IQM with a stratified bootstrap interval,
:func:`~.statistics.seed_summary`), and against another row by the probability of improvement
(:func:`~.statistics.probability_of_improvement`); two rows are compared trial by trial with
each trial once, a learned row's success on a trial averaged over its seeds
(:func:`~.statistics.paired_difference`); every family of comparisons (a task's offsets against
its best baseline; a task's ablation cells) is Holm-corrected (:func:`~.statistics.holm`), and a
verdict (:func:`~.statistics.verdict`) says "ahead" or "behind" only where the interval of the
difference excludes zero and the adjusted p-value is at most 0.05, "level" otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from functools import lru_cache
from typing import Any

import numpy as np

from contact_skills.experiments.statistics import (
    ALPHA,
    Paired,
    holm,
    paired_by_trial,
    paired_difference,
    probability_of_improvement,
    seed_summary,
    verdict,
    wilson,
)

__all__ = ["METHOD", "NOT_JUDGED", "ablation", "baseline_verdict", "compare", "family",
           "method_table", "pct", "peg_sac_rows", "points", "row_interval", "seed_cell",
           "seed_rates"]

METHOD = (
    "How a learned method is compared (every verdict below follows these rules). The training "
    "seed is its unit: a row of several seeds gives each seed's rate, their mean and "
    "interquartile mean (IQM) with a 95 % percentile bootstrap interval that resamples the seeds "
    "(within each demonstration: stratified), and the probability that a seed improves on the "
    "other row (P(improvement), Agarwal et al. 2021, with its bootstrap interval over the "
    "seeds); one seed has no interval across seeds. Two rows are paired trial by trial, each "
    "trial once: on trial i (the same variation in both rows) a learned row's success is "
    "averaged over its training seeds, so a baseline's trial meets SAC's seeds once, not once "
    "per seed. The difference (SAC minus a baseline; a variant minus the paper's SAC) is the "
    "mean over the trials of the one's seed mean minus the other's, with a 95 % percentile "
    "bootstrap interval over the trials (each trial once); the exact sign test "
    "counts the trials where either side is ahead (its n is at most the trial count), and its "
    "p-values are Holm-adjusted over each family: a task's offsets against its best baseline, "
    "and a task's ablation cells. Verdict: **ahead** where the interval lies above zero and the "
    f"Holm-adjusted p is at most {ALPHA:g}, **behind** where it lies below zero and p is as "
    "small, **level** otherwise. The interval and the test are of these trained policies on "
    "these trials; how far they carry to another training seed is what the per-seed rates and "
    "P(improvement) say.")
"""The method sentence of the comparisons, printed once before them."""

NOT_JUDGED = ("not judged (no trials in common: the rows share no demonstration, or were stored "
              "without their trials' successes)")
"""What a comparison says when :func:`compare` finds no trial both rows ran."""


def pct(x: float | None) -> str:
    """A rate in whole percent, ``n/a`` for none."""
    return "n/a" if x is None or math.isnan(x) else f"{100 * x:.0f} %"


def method_table(rows: Sequence[Mapping[str, Any]], offsets: Sequence[float],
                 fmt: Callable[[Mapping[str, Any]], str]) -> str:
    """A Markdown table, a row per method (in order of appearance) and a column per offset,
    each cell ``fmt(summary)`` or ``-``."""
    cell = {(r["method"], r["offset_y"]): r for r in rows}
    lines = ["| method | " + " | ".join(f"{1e3 * o:g} mm" for o in offsets) + " |",
             "|---|" + "---:|" * len(offsets)]
    for m in dict.fromkeys(r["method"] for r in rows):
        lines.append(f"| {m} | " + " | ".join(
            fmt(cell[(m, o)]) if (m, o) in cell else "-" for o in offsets) + " |")
    return "\n".join(lines)


def peg_sac_rows(results: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    """SAC's and its variants' rows on peg-in-hole (none unless ``sac_peg`` ran)."""
    peg = results["sac"].get("peg") or {}
    return list(peg.get("evaluations", [])) + list(peg.get("variant_rows", []))


def seed_rates(row: Mapping[str, Any]) -> np.ndarray | None:
    """A learned row's rates as a (training seeds, demonstrations) array: the ``j``-th
    ``per_demo`` block of a demonstration is seed ``j``'s; the per-seed rates as one column if
    the blocks do not say; ``None`` for a row without training seeds."""
    seeds = row.get("per_train_seed") or ()
    if not seeds:
        return None
    by: dict[int, list[float]] = {}
    for d in row.get("per_demo", ()):
        by.setdefault(d["demo_seed"], []).append(d["successes"] / d["n"] if d["n"] else math.nan)
    if by and all(len(v) == len(seeds) for v in by.values()):
        return np.array(list(by.values()), dtype=float).T
    return np.array([[s["success_rate"]] for s in seeds], dtype=float)


@lru_cache(maxsize=256)
def _summary(rates: tuple[tuple[float, ...], ...]) -> tuple[float, float, tuple[float, float]]:
    return seed_summary(np.array(rates, dtype=float))


def row_interval(row: Mapping[str, Any]) -> tuple[float, float]:
    """The 95 % interval a row's cell shows: across training seeds (the IQM's stratified
    bootstrap interval) for a row of several, and the Wilson interval of its trials for a row
    of one policy (a baseline, or a learned method trained once)."""
    rates = seed_rates(row)
    if rates is None or rates.shape[0] < 2:
        return wilson(row["successes"], row["n"])
    return _summary(tuple(map(tuple, rates)))[2]


def seed_cell(row: Mapping[str, Any]) -> str:
    """A learned row across its training seeds: each seed's rate, their mean and IQM and the
    IQM's stratified bootstrap interval; with one seed, that no such interval exists."""
    rates = seed_rates(row)
    seeds = row["per_train_seed"]
    if rates is None or len(seeds) < 2:
        return "one training seed: no interval across seeds"
    mean, centre, (lo, hi) = _summary(tuple(map(tuple, rates)))
    strata = f", within each of {rates.shape[1]} demonstrations" if rates.shape[1] > 1 else ""
    return (f"training seeds {', '.join(pct(s['success_rate']) for s in seeds)}: mean "
            f"{pct(mean)}, IQM {pct(centre)} (95 % bootstrap over seeds{strata} "
            f"{pct(lo)}-{pct(hi)})")


def compare(a: Mapping[str, Any], b: Mapping[str, Any]) -> tuple[Paired, np.ndarray,
                                                                  np.ndarray] | None:
    """Row ``a`` against row ``b`` trial by trial, each trial once
    (:func:`~.statistics.paired_by_trial`, :func:`~.statistics.paired_difference`), with the
    two (seeds, trials) arrays; ``None`` if the rows carry no trials in common."""
    x, y = paired_by_trial(a, b)
    if x.size == 0:
        return None
    return paired_difference(x, y), x, y


def family(pairs: Sequence[tuple[Paired, Any, Any] | None]) -> list[float | None]:
    """Holm-adjusted p-values of a family of comparisons (:func:`~.statistics.holm`), ``None``
    where a comparison could not be made."""
    adjusted = iter(holm([c[0].p for c in pairs if c is not None]))
    return [None if c is None else next(adjusted) for c in pairs]


def _improvement(x: np.ndarray, y: np.ndarray) -> str:
    """The probability that a seed of ``x`` improves on ``y`` (per-seed rates on the paired
    trials), with its interval over the seeds where ``x`` has two or more."""
    p, (lo, hi) = probability_of_improvement(x.mean(axis=1), y.mean(axis=1))
    if x.shape[0] < 2:
        return f"P(improvement) {p:.2f} (one training seed: no interval across seeds)"
    return f"P(improvement) {p:.2f} ({lo:.2f}-{hi:.2f})"


def points(pair: Paired) -> str:
    """A paired difference in points with its interval: ``"+12 pts (+3 to +21)"``."""
    d, lo, hi = (100 * v for v in (pair.difference, pair.low, pair.high))
    if not np.isfinite(lo):
        return f"{d:+.0f} pts (no interval from fewer than two trials)"
    return f"{d:+.0f} pts ({lo:+.0f} to {hi:+.0f})"


def _pair_text(c: tuple[Paired, np.ndarray, np.ndarray], p_adj: float, mine: str,
               other: str) -> str:
    """One comparison: the difference and its interval, the sign test with its adjusted p,
    the verdict, the per-seed rates on these trials and P(improvement)."""
    pair, x, y = c
    seeds = ", ".join(pct(r) for r in x.mean(axis=1))
    return (f"{points(pair)}; {mine} ahead on {pair.a_ahead} trials, "
            f"{other} on {pair.b_ahead}, of {pair.trials}: sign test p = {pair.p:.2g}, Holm "
            f"{p_adj:.2g}: "
            f"**{verdict(pair.low, pair.high, p_adj)}**; per seed {seeds} vs "
            f"{pct(float(y.mean()))}, {_improvement(x, y)}")


def _offsets(offsets: Sequence[float]) -> str:
    """``"0.5, 1 mm"``, or ``"none"``."""
    return ", ".join(f"{1e3 * o:g}" for o in offsets) + " mm" if offsets else "none"


def baseline_verdict(task: str, cell: Mapping[tuple[str, float], Mapping[str, Any]],
                     baselines: Sequence[str], offsets: Sequence[float]) -> str:
    """Per offset, SAC against the best of ``baselines`` there (the higher test rate, the first
    listed of equals) trial by trial (:func:`compare`), Holm-adjusted over the task's offsets
    (:func:`family`), and one sentence of the verdicts (:data:`METHOD`'s rule)."""
    if not any(("SAC", o) in cell for o in offsets):
        return (f"**{task}: no learned adaptation was run on this task**, so nothing is claimed "
                "for it; the baselines stand alone.")
    gaps = []  # (offset, the best baseline there, the comparison or None)
    for o in offsets:
        best = max((cell[(b, o)] for b in baselines if (b, o) in cell),
                   key=lambda r: r["success_rate"], default=None)
        if ("SAC", o) in cell and best is not None:
            gaps.append((o, best, compare(cell[("SAC", o)], best)))
    adjusted = family([c for *_, c in gaps])
    words: list[tuple[str, float]] = []  # (verdict, offset)
    lines = []
    for (o, best, c), p_adj in zip(gaps, adjusted, strict=True):
        head = f"- {1e3 * o:g} mm, SAC minus {best['method']}: "
        if c is None or p_adj is None:
            sac = cell[("SAC", o)]
            lines.append(head + f"{pct(sac['success_rate'])} vs {pct(best['success_rate'])}; "
                         + NOT_JUDGED)
            continue
        words.append((verdict(c[0].low, c[0].high, p_adj), o))
        lines.append(head + _pair_text(c, p_adj, "SAC", "the baseline"))
    judged = {o for _, o in words}
    verdicts = [(w, [o for v, o in words if v == w]) for w in ("ahead", "behind", "level")]
    verdicts.append(("not judged", [o for o, *_ in gaps if o not in judged]))
    counts = "; ".join(f"{w} at {_offsets(at)}" for w, at in verdicts
                       if at or w != "not judged")
    summary = (f"**{task}: learned adaptation against the best baseline, at {len(gaps)} "
               f"offsets: {counts}**")
    return summary + "\n\n" + "\n".join(lines)


def ablation(results: Mapping[str, Any]) -> str:
    """What each training option buys: every variant against the paper's SAC per task and
    offset, trial by trial (:func:`compare`), Holm-adjusted over the task's cells."""
    sac = results["sac"]
    tasks = [("adhesive-strip", list(results["offset_sweep"]), sac.get("variants", []))]
    if sac.get("peg"):
        tasks.append(("peg-in-hole", peg_sac_rows(results), sac["peg"].get("variants", [])))
    parts = []
    for task, rows, variants in tasks:
        names = [v["method"] for v in variants]
        if not names:
            continue
        cell = {(r["method"], r["offset_y"]): r for r in rows}
        offsets = sorted({o for m, o in cell if m == "SAC"})
        picked = [r for r in rows if r["method"] in names]
        keys = [(r["method"], r["offset_y"]) for r in picked if ("SAC", r["offset_y"]) in cell]
        pairs = [compare(cell[k], cell[("SAC", k[1])]) for k in keys]
        found = dict(zip(keys, zip(pairs, family(pairs), strict=True), strict=True))

        def fmt(r: Mapping[str, Any], found: Mapping = found, cell: Mapping = cell) -> str:
            key = (r["method"], r["offset_y"])
            if key not in found:
                return pct(r["success_rate"])
            base = cell[("SAC", r["offset_y"])]
            rates = f"{pct(r['success_rate'])} vs {pct(base['success_rate'])}"
            c, p_adj = found[key]
            if c is None or p_adj is None:
                return f"{rates}; {NOT_JUDGED}"
            return rates + ": " + _pair_text(c, p_adj, "the variant", "SAC")

        parts.append(f"#### {task}\n\nEach variant changes one thing from the paper's training "
                     "(its settings are in the method's name); cell: its success against the "
                     "paper's SAC's on the same test trials, the variant minus SAC trial by "
                     f"trial, Holm-adjusted over this table's {len(keys)} cells.\n\n"
                     + method_table(picked, offsets, fmt))
    return "\n\n".join(parts) if parts else "*(not run: no training variants in this mode)*"
