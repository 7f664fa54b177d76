"""The task-fidelity report's claims: each a paired comparison of two rows on the same trials,
Holm-adjusted over the claims (issue 29: no interval counts a trial twice)."""

from __future__ import annotations

import re

import pytest
from scipy.stats import binomtest

from contact_skills.experiments.report import _fidelity_claims


def _row(flags: list[bool], **fields) -> dict:
    return {"trial_successes": flags, "per_demo": [{"demo_seed": 0, "n": len(flags)}],
            "successes": sum(flags), "n": len(flags), "success_rate": sum(flags) / len(flags),
            **fields}


def _results(many_basis: list[bool]) -> dict:
    n = 20
    strip = [_row([False] * n, method="low", offset_y=0.0),
             _row([True] * n, method="middle", offset_y=0.0)]
    peg = [_row([True] * n, n_basis=100), _row(many_basis, n_basis=10_000)]
    return {"peg": peg, "strip": strip}


def _claim(text: str, start: str) -> str:
    return next(line for line in text.splitlines() if line.startswith(f"- {start}"))


def test_each_claim_pairs_the_trials_and_is_holm_adjusted_over_the_claims():
    text = _fidelity_claims(_results([False] * 6 + [True] * 14))
    peg, stiff = _claim(text, "More basis"), _claim(text, "Success rises")
    # 10,000 minus 100 basis functions: -30 points, the second ahead on the 6 trials it differs
    p = binomtest(0, 6, 0.5).pvalue  # 0.03125, exact two-sided
    assert "-30 pts" in peg and "the first ahead on 0 trials, the second on 6, of 20" in peg
    assert f"sign test p = {p:.2g}" in peg
    # Holm over the two claims: the smaller p (middle against low, 20 discordant) is doubled,
    # the larger is max(2 * p_min, p): 0.03125 survives, so the basis claim is "behind"
    p_min = binomtest(20, 20, 0.5).pvalue
    assert f"Holm {max(2 * p_min, p):.2g}" in peg and "**behind**" in peg
    assert "+100 pts" in stiff and f"Holm {2 * p_min:.2g}" in stiff and "**ahead**" in stiff
    assert "Holm-adjusted over these 2 claims" in text


def test_a_difference_the_sign_test_does_not_carry_is_level():
    line = _claim(_fidelity_claims(_results([False] * 3 + [True] * 17)), "More basis")
    # 3 discordant trials: p = 0.25, so level, whatever the bootstrap interval says
    assert "of 20" in line and "sign test p = 0.25" in line and "**level**" in line


def test_rows_without_their_trials_are_not_judged():
    results = _results([True] * 20)
    for r in results["peg"]:
        r.pop("trial_successes")
    line = _claim(_fidelity_claims(results), "More basis")
    assert "not judged" in line
    assert re.search(r"\*\*ahead\*\*", _claim(_fidelity_claims(results), "Success rises"))


@pytest.mark.parametrize("drop", ["peg", "strip"])
def test_missing_rows_give_no_claim_for_them(drop):
    results = _results([True] * 20)
    results[drop] = []
    text = _fidelity_claims(results)
    assert ("More basis" in text) is (drop != "peg")
    assert ("Success rises" in text) is (drop != "strip")


def test_a_difference_of_one_trial_says_it_has_no_interval():
    from contact_skills.experiments.comparisons import compare, points

    one = _row([True]), _row([False])
    assert points(compare(*one)[0]) == "+100 pts (no interval from fewer than two trials)"
    assert points(compare(_row([True, True]), _row([False, True]))[0]).startswith("+50 pts (+")
