"""reproduce: the report from synthetic results (fast); a tiny end-to-end run that reuses the
store when repeated (slow)."""

import json
import re
from pathlib import Path

import pytest

from contact_skills.core.provenance import provenance, provenance_line
from contact_skills.experiments import report
from contact_skills.experiments.background_trainings import BackgroundTraining
from contact_skills.experiments.comparisons import NOT_JUDGED
from contact_skills.experiments.conditions import _failure, condition_name
from contact_skills.experiments.settings import SAC_VARIANTS, Settings
from contact_skills.experiments.trainings import sac_trainings
from contact_skills.runtime.trials import failure_label

PAPER_ORDER = {"low": 0.0, "middle": 0.72, "high": 0.96, "SAC": 0.97}


def _cond(task, method, k, n, offset=0.0, n_basis=500, failures=None):
    return {"condition": condition_name(method, offset), "method": method, "task": task,
            "dmp_id": n_basis, "n_basis": n_basis, "stiffness": [1.0] * 6, "offset_y": offset,
            "policy_id": 7 if method == "SAC" else None, "seed": 0, "n": n, "successes": k,
            "success_rate": k / n, "failures": failures or ({"terminated: Fz": n - k} if k < n
                                                          else {}),
            "episode_ids": list(range(n)), "ran": n, "seconds": 1.0}


def _results(rates_original, rates_offset, peg_rates, n=10, quick=True):
    peg = [_cond("peg-in-hole", "K600,13", round(n * r), n, n_basis=b)
           for b, r in peg_rates.items()]
    strip = [_cond("adhesive-strip", m, round(n * rates[m]), n, off)
             for off, rates in ((0.0, rates_original), (0.001, rates_offset))
             for m in ("low", "middle", "high")]
    sac = [_cond("adhesive-strip", "SAC", round(n * rates["SAC"]), n, off)
           for off, rates in ((0.0, rates_original), (0.001, rates_offset))]
    check = {"verdict": "OK: fine", "ok": True, "violations": []}
    bad = {"verdict": "FAIL: x", "ok": False,
           "violations": [[8.05, "cartesian_motion_generator_joint_velocity_discontinuity", 7, 6]]}
    grid = [{"n_basis": b, "dmp_id": b, "score": 1.0 / b, "position_rmse": 1e-4 / b,
             "force_rmse": 1.0, "ok": b == 1000, "violations": 0 if b == 1000 else 1,
             "checks": {"free space": check if b < 10_000 else bad,
                        "demonstrated F_ext": check if b > 100 else bad}}
            for b in (100, 1000, 10_000)]
    settings = {**Settings.quick_mode().__dict__, "quick": quick, "trials": n}
    return {"settings": settings, "workers": 1, "peg": peg, "strip": strip,
            "sac": {"run_id": 1, "checkpoint_id": 7, "steps": 3000, "episodes": 4,
                    "validation_seed": 2,
                    "validation": [{"checkpoint_id": 6, "step": 1500, "successes": 1, "n": 2},
                                   {"checkpoint_id": 7, "step": 3000, "successes": 2, "n": 2}],
                    "train_seed": 1, "evaluations": sac},
            "offset_sweep": strip + sac, "auto_basis": {
                "grid": grid, "picked": 1000, "picked_dmp_id": 1000, "any_passing": True,
                "margin": 0.8, "result": peg[1]},
            "strip_checks": {"low": check}, "figure_check": {"n_basis": 10_000, **bad},
            "timings": {"total": 12.0}, "figures": {"peg_paths": "figures/peg_paths_3d.png"}}


def test_report_from_synthetic_results(tmp_path):
    res = _results(PAPER_ORDER, {"low": 0.0, "middle": 0.6, "high": 0.7, "SAC": 0.9},
                   {100: 0.9, 1000: 0.8, 10_000: 0.5})
    prov = provenance()
    text = report.write_report({**res, "provenance": prov}, tmp_path).read_text()
    assert text.startswith("# Reproduction of Table I (smoke run: quick mode")
    assert "**smoke run** (quick mode)" in text and "Trials per condition: 10" in text
    # the report's top names the command that regenerates it (none: trials=10 is no mode's),
    # then what the numbers were measured with
    assert text.splitlines()[2].startswith("Regenerate: no command line gives these settings")
    assert text.splitlines()[4] == provenance_line(prov)
    paper_run = {**res, "settings": {**Settings.paper_mode().__dict__, "sac_seeds": (1, 11, 21)}}
    assert report.write_report(paper_run, tmp_path).read_text().splitlines()[2] == (
        "Regenerate: `contact-skills reproduce --paper --sac-seeds 1,11,21` (on a fresh store, "
        "or on this run's, which it reuses)")
    assert f"mujoco {prov['mujoco']}" in text and f"numpy {prov['numpy']}" in text
    assert "Measured with: not recorded" in report.write_report(res, tmp_path).read_text()
    for paper in ("92 %", "79 %", "50 %", "72 %", "96 %", "97 %", "61 %", "73 %", "93 %"):
        assert paper in text
    assert "**90 %** (9/10" in text  # peg 100 basis, ours
    assert ("checkpoint 7 (step 3,000, chosen on validation trials of seed 2, the most "
            "successful, the latest of equals; per checkpoint step 1,500: 1/2, 3,000: 2/2)"
            in " ".join(text.split()))
    assert "the same rank order" in text  # every group ordered as in the paper
    assert "](figures/peg_paths_3d.png)" in text and "not drawn" in text
    assert "Picked: **1,000**" in text and "terminated: Fz" in text


@pytest.mark.parametrize("seeds, peg, words", [
    ((1,), False, "nothing beyond, one SAC training"),
    ((1, 11, 21), False, "nothing beyond, except SAC's 3 training seeds (the paper trained "
                         "once)"),
    ((1,), True, "nothing beyond, except SAC on peg-in-hole"),
    ((1, 11), True, "nothing beyond, except SAC's 2 training seeds (the paper trained once) "
                    "and SAC on peg-in-hole")])
def test_the_report_says_how_many_sac_trainings_paper_mode_ran(tmp_path, seeds, peg, words):
    res = _results(PAPER_ORDER, PAPER_ORDER, {100: 0.9, 1000: 0.8, 10_000: 0.5})
    res["settings"] = {**Settings.paper_mode(sac_seeds=seeds, sac_peg=peg).__dict__,
                       "trials": 10}
    text = " ".join(report.write_report(res, tmp_path).read_text().split())
    assert "the paper's counts (one demonstration, 100 trials per condition) and " + words in text


def test_report_gives_each_stage_s_cpu_seconds_and_the_time_on_n_cores(tmp_path):
    from contact_skills.experiments.accounting import cpu_summary
    from contact_skills.runtime.executor import CpuUse

    res = _results(PAPER_ORDER, {"low": 0.0, "middle": 0.6, "high": 0.7, "SAC": 0.9},
                   {100: 0.9, 1000: 0.8, 10_000: 0.5})
    use = CpuUse(own=4.0, jobs=40.0, elsewhere=38.0, longest=3.0, n_jobs=20)
    res.update(workers=2, timings={"sensitivity": 22.0, "total": 30.0},
               cpu={"sensitivity": cpu_summary(use), "total": cpu_summary(use)})
    text = report.write_report(res, tmp_path).read_text()
    assert "## Where the time went" in text and "Wall time:" not in text
    assert ("| stage | wall s | CPU s | in jobs | jobs | reused CPU s | reused jobs | on 1 core "
            "| on 2 cores |") in text
    # 42 CPU-s, 40 of them in jobs: 2 + 40 / N, but never below 2 + the longest job (3)
    assert "| sensitivity | 22 | 42 | 40 | 20 | 0 | 0 | 42 | 22 | 7 | 5 |" in text
    assert "stored before their CPU-seconds were kept" not in text


def test_the_time_table_counts_the_reused_trials_in_the_prediction(tmp_path):
    """A resumed stage that ran 10 jobs now (20 CPU-s) and reused 30 stored ones (60 CPU-s, 2
    of them without a figure): the prediction is that of all 40 jobs, and the table says
    that 2 were left out."""
    from contact_skills.experiments.accounting import cpu_summary
    from contact_skills.runtime.executor import CpuUse

    res = _results(PAPER_ORDER, PAPER_ORDER, {100: 0.9, 1000: 0.8, 10_000: 0.5})
    use = CpuUse(own=4.0, jobs=20.0, elsewhere=20.0, longest=3.0, n_jobs=10, reused=60.0,
                 n_reused=30, n_unknown=2)
    res.update(workers=2, timings={"sensitivity": 22.0, "total": 30.0},
               cpu={"sensitivity": cpu_summary(use), "total": cpu_summary(use)})
    text = report.write_report(res, tmp_path).read_text()
    # serial 4 CPU-s; 80 CPU-s of jobs: 4 + 80 / N, never below 4 + 3
    assert "| sensitivity | 22 | 24 | 20 | 10 | 60 | 30 (2 without) | 84 | 44 | 14 | 7 |" in text
    assert ("2 reused trials or trainings were stored before their CPU-seconds were kept"
            in " ".join(text.split()))


def test_reused_trainings_count_in_the_background_row_and_the_total():
    """A background training that spent 100 CPU-s now beside two reused runs, one stored at
    50 CPU-s and one from before the figures were kept: 150 on any number of cores, the unknown
    one said; the total takes it as one serial job of 150."""
    from contact_skills.experiments.accounting import background_cpu, cpu_summary
    from contact_skills.runtime.executor import CpuUse

    row = background_cpu(100.0, [50.0, None])
    assert (row["cpu_seconds"], row["reused_seconds"], row["reused_jobs"],
            row["unknown_jobs"]) == (100.0, 50.0, 2, 1)
    assert set(row["predicted"].values()) == {150.0}
    total = cpu_summary(CpuUse(own=4.0, jobs=20.0, elsewhere=20.0, longest=3.0, n_jobs=10),
                        100.0, [50.0, None])
    assert (total["jobs"], total["reused_seconds"], total["unknown_jobs"]) == (11, 50.0, 1)
    assert total["longest_job"] == 150.0 and total["predicted"]["32"] == pytest.approx(154.0)
    assert total["predicted"]["1"] == pytest.approx(4.0 + 20.0 + 100.0 + 50.0)


def _search(label, successes):
    return {"label": label, "validation_seed": 2, "best": int(max(range(len(successes)),
                                                                 key=successes.__getitem__)),
            "cells": [{"successes": k, "n": 4, "params": {}} for k in successes]}


def test_a_row_s_spread_across_demonstrations_needs_two_demonstrations():
    """One demonstration and two training seeds: the seeds' rates with their bootstrap
    interval, and no spread "across demos" (SAC's per_demo then lists the seeds); two
    demonstrations: both; a row without training seeds: its Wilson interval."""
    seeds = [{"success_rate": 0.84}, {"success_rate": 0.96}]
    row = {"n": 200, "successes": 180, "success_rate": 0.9, "rate_min": 0.84, "rate_max": 0.96,
           "rate_sd": 0.085, "per_train_seed": seeds,
           "per_demo": [{"demo_seed": 0, "n": 100, "successes": k} for k in (84, 96)]}
    one = report._ours(row)
    # the mean of two resampled seeds is 0.84, 0.90 or 0.96 with chances 1/4, 1/2, 1/4
    assert ("**90 %** (180/200; training seeds 84 %, 96 %: mean 90 %, IQM 90 % (95 % bootstrap "
            "over seeds 84 %-96 %))") == one
    two = report._ours({**row, "per_demo": [{"demo_seed": s, "n": 50, "successes": k}
                                            for s, k in ((0, 42), (1, 42), (0, 48), (1, 48))]})
    assert "(95 % bootstrap over seeds, within each of 2 demonstrations 84 %-96 %)" in two
    assert "; demo x training seed 84 %-96 %" in two
    plain = {k: v for k, v in row.items() if k != "per_train_seed"}
    assert report._ours({**plain, "per_demo": [{"demo_seed": 0}, {"demo_seed": 1}]}) == (
        "**90 %** (180/200; 85 %-93 %); demos 84 %-96 %, sd 8 pts")
    single = report._ours({**row, "n": 100, "successes": 84, "success_rate": 0.84,
                           "per_train_seed": seeds[:1], "per_demo": row["per_demo"][:1]})
    assert single == ("**84 %** (84/100; 76 %-90 %; one training seed: no interval across "
                      "seeds)")  # the Wilson interval of its own trials


def _trials(method, offset, *seeds, task="adhesive-strip", n_basis=500):
    """A row of ``method`` whose training seeds (one for a baseline) succeeded on
    ``seeds[j]``'s trials of demonstration 0, with the fields a stored row carries."""
    flat = [bool(x) for f in seeds for x in f]
    row = _cond(task, method, sum(flat), len(flat), offset, n_basis=n_basis)
    row.update(trial_successes=flat, per_demo=[{"demo_seed": 0, "n": len(f),
                                                 "successes": sum(f)} for f in seeds])
    if method != "SAC" and not method.startswith("SAC"):
        return row
    rates = [sum(f) / len(f) for f in seeds]
    return {**row, "per_train_seed": [{"train_seed": 1 + 10 * j, "n": len(f),
                                       "successes": sum(f), "success_rate": r}
                                      for j, (f, r) in enumerate(zip(seeds, rates, strict=True))]}


def _three_seeds(lost_by):
    """Three seeds on 20 trials against a baseline that succeeds on trials 12-19 (8/20): on
    trials 0-11 one seed each succeeds, on 12-13 ``3 - lost_by`` seeds do, 14-19 all do."""
    seeds = [[4 * j <= i < 4 * j + 4 or i >= 14 or (12 <= i < 14 and j >= lost_by)
              for i in range(20)] for j in range(3)]
    return seeds, [i >= 12 for i in range(20)]


def _with_baseline(res, const, sac_rows, base_rows):
    res["offset_sweep"] = sac_rows
    res["baselines"] = {"adhesive-strip": {"n_basis": 500, "rows": base_rows, "searches": {
        "constant": _search(const, [4]), "schedule": _search(const, [4])}}}
    return res


def test_the_comparison_counts_each_baseline_trial_once_and_the_seed_as_the_unit(tmp_path):
    """Three seeds against the best constant at two offsets, each 20 trials: the sign test's n
    is the 20 trials (not 60), its p-values Holm-adjusted over the two offsets, the cell gives
    the per-seed rates with their bootstrap interval, and the verdict is "level" where the
    interval of the difference holds zero (all three seeds lose trials 12-13) and "ahead" where
    it does not (one seed loses them), with the same signs and so the same p."""
    res = _results(PAPER_ORDER, PAPER_ORDER, {100: 0.9, 1000: 0.8, 10_000: 0.5})
    const = "best constant K1200,25"
    level, base = _three_seeds(3)
    ahead, _ = _three_seeds(1)
    res = _with_baseline(res, const, [_trials("SAC", 0.0, *level), _trials("SAC", 0.001, *ahead)],
                         [_trials(const, o, base) for o in (0.0, 0.001)])
    text = " ".join(report.write_report(res, tmp_path).read_text().split())
    # p = 2 (1 + 14 + 91) / 2^14 = 0.0129 at each offset; Holm: 2 p at both
    assert ("- 0 mm, SAC minus best constant K1200,25: +10 pts (-8 to +25); SAC ahead on 12 "
            "trials, the baseline on 2, of 20: sign test p = 0.013, Holm 0.026: **level**; per "
            "seed 50 %, 50 %, 50 % vs 40 %, P(improvement) 1.00 (1.00-1.00)") in text
    assert ("- 1 mm, SAC minus best constant K1200,25: +17 pts (+7 to +25); SAC ahead on 12 "
            "trials, the baseline on 2, of 20: sign test p = 0.013, Holm 0.026: **ahead**; per "
            "seed 50 %, 60 %, 60 % vs 40 %, P(improvement) 1.00 (1.00-1.00)") in text
    assert ("**adhesive-strip: learned adaptation against the best baseline, at 2 offsets: "
            "ahead at 1 mm; behind at none; level at 0 mm**") in text
    # seeds 50, 60, 60 %: a resample's mean is 50 % with chance 1/27 > 2.5 %, 60 % with 8/27
    assert ("**57 %** (34/60; training seeds 50 %, 60 %, 60 %: mean 57 %, IQM 57 % (95 % "
            "bootstrap over seeds 50 %-60 %))") in text
    assert "### How learned methods are compared" in text and "each trial once" in text
    assert "beats" not in text and "clearly" not in text


def test_one_training_seed_has_no_interval_across_seeds(tmp_path):
    """One seed: the comparison is McNemar's exact test of its trials, and no interval across
    seeds is made up (P(improvement) of one seed is 0, 1/2 or 1, said so)."""
    res = _results(PAPER_ORDER, PAPER_ORDER, {100: 0.9, 1000: 0.8, 10_000: 0.5})
    const = "best constant K1200,25"
    sac = _trials("SAC", 0.0, [True] * 10)
    res = _with_baseline(res, const, [sac], [_trials(const, 0.0, [True] * 6 + [False] * 4)])
    text = " ".join(report.write_report(res, tmp_path).read_text().split())
    assert ("SAC ahead on 4 trials, the baseline on 0, of 10: sign test p = 0.12, Holm 0.12: "
            "**level**; per seed 100 % vs 60 %, P(improvement) 1.00 (one training seed: no "
            "interval across seeds)") in text
    assert "**100 %** (10/10; 72 %-100 %; one training seed: no interval across seeds)" in text


def test_the_paper_s_rate_is_read_against_the_interval_across_seeds():
    """SAC's three seeds at 10/10 each: the pooled 30/30's Wilson interval (89-100 %) would
    hold the paper's 97 %, the interval across the seeds (all 100 %) does not."""
    res = _results(PAPER_ORDER, PAPER_ORDER, {100: 0.9, 1000: 0.8, 10_000: 0.5})
    pooled = _cond("adhesive-strip", "SAC", 30, 30)
    res["sac"]["evaluations"][0] = pooled
    assert "inside our 95 % interval in 11 of 11 cells" in report.summary_paragraph(res)
    res["sac"]["evaluations"][0] = _trials("SAC", 0.0, *[[True] * 10] * 3)
    assert "inside our 95 % interval in 10 of 11 cells" in report.summary_paragraph(res)


def test_report_judges_sac_against_the_searched_baselines(tmp_path):
    """SAC is compared with the better of the best constant and the schedule at every offset,
    not with the paper's three; rows stored without their trials' successes are not judged;
    the peg, with no SAC, gets no claim."""
    res = _results(PAPER_ORDER, {"low": 0.0, "middle": 0.6, "high": 0.7, "SAC": 0.9},
                   {100: 0.9, 1000: 0.8, 10_000: 0.5})
    const, sched = "best constant K1200,25", "schedule K=(2000, 40) -> (600, 13) at 5 N"
    strip = [_cond("adhesive-strip", m, k, 10, off) for off, ks in ((0.0, (8, 9)), (0.001, (9, 7)))
             for m, k in zip((const, sched), ks, strict=True)]
    peg = [_cond("peg-in-hole", m, 10, 10, 0.0, n_basis=100) for m in ("K600,13", const, sched)]
    res["baselines"] = {
        "adhesive-strip": {"n_basis": 500, "rows": strip, "searches": {
            "constant": _search(const, [1, 4, 3]), "schedule": _search(sched, [2, 3])}},
        "peg-in-hole": {"n_basis": 100, "rows": peg, "searches": {
            "constant": _search(const, [4]), "schedule": _search(sched, [4])}}}
    text = " ".join(report.write_report(res, tmp_path).read_text().split())
    assert "### SAC against strong baselines" in text
    assert f"**{const}**, 4/4 validation trials (seed 2; 3 candidates" in text
    # SAC 10/10 against the schedule's 9/10 at 0 mm, 9/10 against the constant's 9/10 at 1 mm
    assert f"- 0 mm, SAC minus {sched}: 100 % vs 90 %; {NOT_JUDGED}" in text
    assert f"- 1 mm, SAC minus {const}: 90 % vs 90 %; not judged" in text
    assert ("at 2 offsets: ahead at none; behind at none; level at none; "
            "not judged at 0, 1 mm**") in text
    assert "**peg-in-hole: no learned adaptation was run on this task**" in text


def test_the_ablation_is_holm_corrected_over_its_cells(tmp_path):
    """Three ablation cells, one seed each, 12 trials: a variant ahead on 9 trials and behind on
    1 (p = 2 (1 + 10) / 2^10 = 0.021), another ahead on 8 and behind on 1 (p = 0.039), one alike
    (p = 1): Holm gives 0.064, 0.078 and 1, so all three are level, though two intervals of the
    difference lie above zero."""
    res = _results(PAPER_ORDER, PAPER_ORDER, {100: 0.9, 1000: 0.8, 10_000: 0.5})
    one, two = "SAC trained at 0-3 mm", "SAC with its rate at 20 Hz"
    res["sac"]["variants"] = [{"method": one}, {"method": two}]
    sac0, sac1 = [i >= 10 for i in range(12)], [i >= 9 for i in range(12)]
    res["offset_sweep"] = [
        _trials("SAC", 0.0, sac0), _trials("SAC", 0.001, sac1),
        _trials(one, 0.0, [i < 9 or i == 11 for i in range(12)]),
        _trials(one, 0.001, [i < 8 or i >= 10 for i in range(12)]),
        _trials(two, 0.0, sac0)]
    text = report.write_report(res, tmp_path).read_text()
    assert "Holm-adjusted over this table's 3 cells" in " ".join(text.split())
    assert (f"| {one} | 83 % vs 17 %: +67 pts (+25 to +100); the variant ahead on 9 trials, SAC "
            "on 1, of 12: sign test p = 0.021, Holm 0.064: **level**; per seed 83 % vs 17 %, "
            "P(improvement) 1.00 (one training seed: no interval across seeds) | 83 % vs 25 %: "
            "+58 pts (+17 to +92); the variant ahead on 8 trials, SAC on 1, of 12: sign test "
            "p = 0.039, Holm 0.078: **level**;") in text
    assert (f"| {two} | 17 % vs 17 %: +0 pts (+0 to +0); the variant ahead on 0 trials, SAC on "
            "0, of 12: sign test p = 1, Holm 1: **level**;") in text


def test_report_puts_peg_sac_beside_its_baselines_and_tabulates_the_ablation(tmp_path):
    """With SAC on the peg, its rows join the peg's baseline table and get a verdict; each
    training variant's cell is its success against the paper's SAC's at the same offset."""
    res = _results(PAPER_ORDER, {"low": 0.0, "middle": 0.6, "high": 0.7, "SAC": 0.9},
                   {100: 0.9, 1000: 0.8, 10_000: 0.5})
    const, sched = "best constant K1200,25", "schedule K=(2000, 40) -> (600, 13) at 5 N"
    peg = [_cond("peg-in-hole", m, k, 10, off, n_basis=100)
           for off, ks in ((0.0, (10, 9, 9)), (0.002, (2, 4, 3)))
           for m, k in zip(("K600,13", const, sched), ks, strict=True)]
    peg_sac = [_cond("peg-in-hole", "SAC", k, 10, off, n_basis=100)
               for off, k in ((0.0, 10), (0.002, 6))]
    ranged = "SAC trained at 0-3 mm"
    res["sac"]["variants"] = [{"method": ranged, "env": {"offset_range": [0, 0.003]}}]
    res["offset_sweep"] += [_cond("adhesive-strip", ranged, k, 10, off)
                            for off, k in ((0.0, 8), (0.001, 10))]
    res["sac"]["peg"] = {"evaluations": peg_sac, "variants": [{"method": ranged}],
                         "variant_rows": [_cond("peg-in-hole", ranged, 9, 10, 0.002,
                                                n_basis=100)]}
    res["baselines"] = {"peg-in-hole": {"n_basis": 100, "rows": peg, "searches": {
        "constant": _search(const, [4]), "schedule": _search(sched, [4])}}}
    text = " ".join(report.write_report(res, tmp_path).read_text().split())
    # against the better searched baseline (not the paper's K600,13): 10 vs 9, 6 vs 4 of 10
    assert "**peg-in-hole: learned adaptation against the best baseline, at 2 offsets:" in text
    assert f"- 0 mm, SAC minus {const}: 100 % vs 90 %; not judged" in text
    assert f"- 2 mm, SAC minus {const}: 60 % vs 40 %; not judged" in text
    assert "### Ablation: what each training option buys" in text
    # strip: 8/10 vs SAC 10/10 at 0 mm, 10/10 vs 9/10 at 1 mm; peg: 9/10 vs 6/10 at 2 mm
    assert (f"| {ranged} | 80 % vs 100 %; {NOT_JUDGED} | 100 % vs 90 %; {NOT_JUDGED} |"
            in text)
    assert f"| {ranged} | - | 90 % vs 60 %; {NOT_JUDGED} |" in text


def test_summary_reports_disagreement():
    res = _results({"low": 0.9, "middle": 0.5, "high": 0.2, "SAC": 0.0},
                   {"low": 0.9, "middle": 0.5, "high": 0.2, "SAC": 0.0},
                   {100: 0.1, 1000: 0.5, 10_000: 0.9}, quick=False)
    text = report.summary_paragraph(res)
    assert "we have 10,000 > 1,000 > 100 (0 of the paper's 3 strict pairwise orderings)" in text
    assert "lowers our success for no method" in text
    assert "with the offset low is our most successful method" in text
    assert "The largest difference is" in text


def test_helpers():
    assert condition_name("middle", 0.001) == "middle|off1mm"
    assert condition_name("SAC", 0.0005) == "SAC|off0.5mm"
    assert Settings().trials == 100 and Settings().sac_steps == 40_000
    q = Settings.quick_mode()
    assert q.quick and q.trials < 100 and q.sac_steps < 40_000
    assert Settings().wrench_cutoff is None  # the paper names no controller-side filter


def test_failure_labels_of_stored_episodes_are_the_runner_s():
    """A stored episode's failure kind is :func:`failure_label` of its columns and the task's
    verdict kept in its metadata: the CLI and the report use one vocabulary."""
    def row(outcome, reason, verdict=None):
        return {"outcome": outcome, "reason": reason, "metadata": {"verdict": verdict}}

    assert _failure(row("terminated", "Fz")) == "terminated: Fz"
    assert _failure(row("error", "cartesian_reflex")) == "error: cartesian_reflex"
    assert _failure(row("finished", "", "off strip")) == "finished: off strip"
    assert _failure(row("finished", "", "not inserted")) == "finished: not inserted"
    assert _failure(row("finished", "")) == "finished: task not done"
    assert _failure({"outcome": "finished", "reason": "", "metadata": {}}) == (
        "finished: task not done")  # an episode stored before verdicts were kept
    assert failure_label("finished", None, True, None) is None
    assert failure_label("terminated", "x", False, "not inserted") == "terminated: x"


TINY = Settings.quick_mode(trials=1, sac_steps=300, peg_basis=(100, 1000), demo_seeds=(0, 1),
                           sensitivity_trials=1, sac_variants=SAC_VARIANTS[:1], sac_peg=True,
                           auto_grid=(50, 100), sweep_offsets=(0.0, 0.001))


@pytest.mark.slow
def test_reproduce_tiny_budget_twice(tmp_path):
    """Every stage at a tiny budget (minutes; the report holds the timings): every file the
    report names exists; a second run adds nothing;
    a condition missing an episode runs only that trial."""
    from contact_skills.experiments import BACKGROUND, reproduce
    from contact_skills.experiments.conditions import Condition, run_condition
    from contact_skills.experiments.knobs import KNOBS
    from contact_skills.storage.store import Store

    db, out = tmp_path / "r.db", tmp_path / "out"
    events = []
    path = reproduce(db, out, settings=TINY, progress=lambda *e: events.append(e))
    text = path.read_text()
    # the background trainings' progress reached this process before their stage waited
    waiting = events.index(("stage: waiting for the SAC training", 0, 1))
    assert any(e[0].startswith(BACKGROUND) for e in events[:waiting])
    links = re.findall(r"\]\(([^)]+)\)", text)
    assert len(links) >= 9
    for link in links:
        f = out / link
        assert f.exists() and f.stat().st_size > 1000, link
    assert "smoke run" in text and "Measured with: " in text
    results = json.loads((out / "results.json").read_text())
    assert set(results["provenance"]) >= {"python", "mujoco", "numpy", "torch", "cpu", "commit"}
    assert results["settings"]["trials"] == 1
    # every table row pools both demonstrations, the sensitivity stage ran every knob
    assert all(len(r["per_demo"]) == 2 and r["n"] == 2 for r in results["peg"] + results["strip"])
    assert {r["knob"] for r in results["sensitivity"]} == {k.key for k in KNOBS}
    assert "### Sensitivity to the declared modelling choices" in text
    # the evaluated checkpoint is the validation trials' choice; the strip's baselines ran
    sac = results["sac"]
    chosen = [v for v in sac["validation"] if v["checkpoint_id"] == sac["checkpoint_id"]]
    assert len(chosen) == 1 and chosen[0]["successes"] == max(
        v["successes"] for v in sac["validation"])
    assert set(results["baselines"]) == {"adhesive-strip"}
    variant = "SAC trained at 0-3 mm"
    assert {r["offset_y"] for r in results["offset_sweep"] if r["method"] == variant} == {
        0.0, 0.001}
    assert "### SAC against strong baselines" in text and "learned adaptation" in text
    # every training ran beside the other stages, once, and finished
    background = "SAC training (in the background from the DMPs on)"
    assert results["timings"][background] > 0 and results["cpu"][background]["cpu_seconds"] > 0
    with Store(db) as s:
        counts = s.counts()
        runs = s.connection.execute("SELECT status FROM training_runs").fetchall()
    assert [r[0] for r in runs] == ["finished"] * len(sac_trainings(TINY)) == ["finished"] * 4
    reproduce(db, out, settings=TINY)
    # the second run's time table counts the trainings it took from the store at their cost
    stored = [r["cpu_seconds"] for r in Store(db).list_training_runs()]
    again = json.loads((out / "results.json").read_text())["cpu"][background]
    assert again["reused_jobs"] == 4 and again["unknown_jobs"] == 0
    assert again["reused_seconds"] == pytest.approx(sum(stored)) and all(c > 0 for c in stored)
    assert again["predicted"]["32"] == pytest.approx(again["cpu_seconds"] + sum(stored))
    with Store(db) as s:
        assert s.counts() == counts  # nothing new: every stage reused
        row = results["strip"][2]
        s.connection.execute("DELETE FROM episodes WHERE id = ?", (row["episode_ids"][0],))
        cond = Condition(row["method"], row["task"], row["dmp_id"], tuple(row["stiffness"]),
                         row["offset_y"])
        again = run_condition(s, cond, TINY)
    assert again["ran"] == 1 and again["n"] == 1


def test_a_failed_background_training_raises_with_its_traceback(tmp_path):
    """The trainings' process reports what failed in it (here: no DMPs to train on)."""
    with BackgroundTraining(tmp_path / "s.db", {}, TINY, tmp_path / "runs") as training:
        with pytest.raises(RuntimeError, match="(?s)SAC training failed: Traceback.*KeyError"):
            training.wait()


def test_paper_mode_is_the_paper_s_counts_and_nothing_beyond():
    """One demonstration, one training seed, 100 trials, 40k steps, the paper's three basis
    counts; none of full mode's additions."""
    paper, full = Settings.paper_mode(), Settings()
    assert paper.paper and not paper.quick and not full.paper
    assert (paper.trials, paper.sac_steps, paper.peg_basis) == (100, 40_000, (100, 1_000, 10_000))
    assert len(paper.demo_seeds) == 1 and len(paper.sac_seeds) == 1
    assert paper.sac_variants == () and not paper.sac_peg and paper.sensitivity_trials == 0
    assert len(full.demo_seeds) > 1 and len(full.sac_seeds) >= 3 and full.sac_peg
    assert {v.method for v in full.sac_variants} == {v.method for v in SAC_VARIANTS}


def test_sac_seeds_that_would_train_on_the_judged_trials_are_refused_up_front():
    """A training seed equal to the test trials' seed or the validation trials' (seed + 2), a
    repeated one or none: refused by the settings' check, which :func:`reproduce` runs before
    any stage (so a long run does not fail hours in); the modes' own seeds pass."""
    for ok in (Settings(), Settings.quick_mode(), Settings.paper_mode(sac_seeds=(1, 11, 21))):
        ok.check_sac_seeds()
    for bad in ((0,), (1, 2), (5, 5), ()):
        with pytest.raises(ValueError, match="training seeds"):
            Settings.paper_mode(sac_seeds=bad).check_sac_seeds()
    with pytest.raises(ValueError, match=r"test and validation seeds \[7, 9\]"):
        Settings(seed=7, sac_seeds=(9,)).check_sac_seeds()
    assert Settings.of_mode(paper=True, sac_seeds=(3,)) == Settings.paper_mode(sac_seeds=(3,))
    assert Settings.of_mode() == Settings() and Settings.of_mode(quick=True).quick
    with pytest.raises(ValueError, match="one of quick and paper"):
        Settings.of_mode(quick=True, paper=True)


def test_trainings_run_at_once_count_as_that_many_chains():
    """Two trainings at once (150 CPU-s in all, 50 of them stored with a reused run): half of it
    on two cores or more, all of it on one; the total takes them as two jobs of 75."""
    from contact_skills.experiments.accounting import background_cpu, cpu_summary
    from contact_skills.runtime.executor import CpuUse

    row = background_cpu(100.0, [50.0], chains=2)
    assert row["predicted"] == {"1": 150.0, "2": 75.0, "8": 75.0, "32": 75.0}
    assert row["longest_job"] == 75.0
    total = cpu_summary(CpuUse(own=4.0, jobs=20.0, elsewhere=20.0, longest=3.0, n_jobs=10),
                        100.0, [50.0], chains=2)
    assert total["jobs"] == 12 and total["longest_job"] == 75.0
    assert total["predicted"]["32"] == pytest.approx(4.0 + 75.0)
    assert total["predicted"]["1"] == pytest.approx(4.0 + 20.0 + 150.0)


def test_concurrent_trainings_below_one_are_refused():
    with pytest.raises(ValueError, match="concurrent_trainings must be at least 1, got 0"):
        Settings(concurrent_trainings=0)
    with pytest.raises(ValueError, match="got -1"):
        Settings.quick_mode(concurrent_trainings=-1)


TWO_TRAININGS = Settings.quick_mode(demo_seeds=(0,), peg_basis=(100,), sac_steps=150,
                                    sac_seeds=(1, 11))


@pytest.fixture(scope="module")
def dmp_store(tmp_path_factory):
    """A store with :data:`TWO_TRAININGS`' demonstrations and DMPs, and their stage's dict."""
    from contact_skills.experiments.dmps import stage_dmps
    from contact_skills.storage.store import Store

    db = tmp_path_factory.mktemp("dmps") / "dmps.db"
    with Store(db) as store:
        return db, stage_dmps(store, TWO_TRAININGS)


def _background(dmp_store, tmp_path, settings, name):
    """:class:`BackgroundTraining` on a copy of ``dmp_store``, its progress calls collected."""
    import shutil

    db = tmp_path / f"{name}.db"
    shutil.copyfile(dmp_store[0], db)
    seen = []
    return db, BackgroundTraining(db, dmp_store[1], settings, tmp_path / f"runs-{name}",
                                  lambda *call: seen.append(call)), seen


def _curves(db):
    from contact_skills.storage.store import Store

    with Store(db) as store:
        return {r["config"]["seed"]: (r["status"], store.learning_curve(r["id"]))
                for r in store.list_training_runs()}


def test_trainings_run_at_once_store_what_they_store_one_after_the_other(dmp_store, tmp_path):
    """Two trainings at once, each in a process of its own: the same runs, episode for episode,
    as one after the other in the background process; the steps they report reach the total."""
    from dataclasses import replace

    curves = {}
    for k in (1, 2):
        db, training, seen = _background(dmp_store, tmp_path,
                                         replace(TWO_TRAININGS, concurrent_trainings=k), f"k{k}")
        with training:
            training.wait()
        assert training.chains == k
        curves[k] = _curves(db)
        labels = {f"in the background: SAC training on adhesive-strip, seed {s} (env steps)"
                  for s in (1, 11)}
        assert {label for label, done, total in seen if done == total == 150} == labels
        assert {label for label, done, total in seen if 0 < done < total} == labels
    assert set(curves[1]) == set(curves[2]) == {1, 11}
    for seed in (1, 11):
        (status1, one), (status2, two) = curves[1][seed], curves[2][seed]
        assert status1 == status2 == "finished" and len(one["ret"]) >= 1
        for key in one:
            assert one[key] == pytest.approx(two[key]), (seed, key)


def _descendants(pid):
    """The processes below ``pid`` (Linux's ``/proc``)."""
    parents = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # ended while listed
            continue
        parents.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, todo = set(), [pid]
    while todo:
        children = parents.get(todo.pop(), [])
        found.update(children)
        todo += children
    return found


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="lists processes in /proc")
def test_closing_stops_trainings_that_run_at_once(dmp_store, tmp_path):
    """Leaving the block (an error, Ctrl-C) while two trainings run in processes of their own
    ends every one of those processes (learners and environments), instead of leaving them
    training on their own; the runs stay resumable (not 'finished')."""
    import contextlib
    import os
    import signal
    import time
    from dataclasses import replace

    settings = replace(TWO_TRAININGS, sac_steps=20_000, concurrent_trainings=2)
    db, training, seen = _background(dmp_store, tmp_path, settings, "stop")
    with training:
        deadline = time.monotonic() + 180
        while len({label for label, done, _ in seen if done > 0}) < 2:
            assert time.monotonic() < deadline, seen
            time.sleep(0.5)
        below = _descendants(training._work.pid)
        assert len(below) >= 4  # two learners and their environments, at least
    deadline = time.monotonic() + 15

    def alive(pid):
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:  # gone (also between a check and the read)
            return False
        return state != "Z"

    try:
        while any(alive(pid) for pid in below):
            assert time.monotonic() < deadline, [pid for pid in below if alive(pid)]
            time.sleep(0.2)
    finally:  # a failure must not leave trainings running on their own
        for pid in below:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
    assert {status for status, _ in _curves(db).values()} <= {"running", "interrupted"}


def test_a_background_training_counts_as_one_more_job_of_the_total():
    """The report's total with a training beside the stages: its CPU-seconds added, on one core
    after the rest, on many cores no sooner than the training itself."""
    from contact_skills.experiments.accounting import cpu_summary
    from contact_skills.runtime.executor import CpuUse

    rest = CpuUse(own=100.0, jobs=280.0, elsewhere=250.0, longest=5.0, n_jobs=100)
    alone, beside = cpu_summary(rest), cpu_summary(rest, beside=74.0)
    assert beside["cpu_seconds"] == alone["cpu_seconds"] + 74.0 and beside["jobs"] == 101
    assert beside["predicted"]["1"] == alone["predicted"]["1"] + 74.0
    assert beside["predicted"]["2"] == 70.0 + (280.0 + 74.0) / 2
    assert beside["predicted"]["32"] == 70.0 + 74.0  # the serial rest, then the training


def test_offsets_beyond_the_table_s_run_on_the_first_sweep_demos_demonstrations():
    from contact_skills.experiments.rows import demos_at

    full = Settings()
    assert (full.sweep_demos, full.baseline_demos) == (1, None)
    assert [demos_at(full, off) for off in full.sweep_offsets] == [None, 1, None, 1, 1]
    assert demos_at(full, 0.0005, demos=3) == 1 and demos_at(full, 0.001, demos=3) == 3
    everyone = Settings(sweep_demos=None)
    assert {demos_at(everyone, off) for off in everyone.sweep_offsets} == {None}


def test_the_report_says_where_each_training_logged_or_why_none_did():
    from contact_skills.experiments.report import _tensorboard

    runs = [{"tensorboard": "/x/out/runs/sac-strip-seed1/tensorboard"},
            {"tensorboard": "/x/out/runs/sac-strip-seed11/tensorboard"}]
    line = _tensorboard(runs)
    assert "`runs/sac-strip-seed1/tensorboard`, `runs/sac-strip-seed11/tensorboard`" in line
    assert "not written" in _tensorboard([runs[0], {"tensorboard": None}])
    assert "not written" in _tensorboard([{}])  # a run from before the logs were kept
