"""The task-fidelity study end to end at a tiny size: one command writes its report from the
store, the errors are split by whether the task was done, and a second run reuses every trial."""

from __future__ import annotations

import json

from contact_skills.knobs import knob
from contact_skills.report import errors_split
from contact_skills.studies import FIDELITY_KNOBS, task_fidelity


def test_the_fidelity_knobs_are_declared():
    assert all(knob(k).source for k in FIDELITY_KNOBS)


def test_errors_split_reads_before_and_after():
    assert errors_split({"errors_before_task": 2, "errors_after_task": 5}) == "2 / 5"
    assert errors_split({}) == "-"  # a row stored before the split existed


def test_a_tiny_study_writes_its_report_and_resumes(tmp_path):
    db, out = tmp_path / "s.db", tmp_path / "out"
    report = task_fidelity(db, out, trials=1, demo_seeds=(0,), knobs=("error_is_failure",))
    text = report.read_text()
    assert text.startswith("# Task fidelity") and "Regenerate: `contact-skills study" in text
    results = json.loads((out / "results.json").read_text())
    assert [r["n_basis"] for r in results["peg"]] == [100, 1_000, 10_000]
    assert len(results["strip"]) == 6 and all(r["n"] == 1 for r in results["strip"])
    for r in results["peg"] + results["strip"]:
        errors = sum(v for k, v in r["failures"].items() if k.startswith("error"))
        assert r["errors_before_task"] + r["errors_after_task"] == errors
    cells = {(c["label"], c["value"]): c for c in results["sensitivity"]}
    for n in ("100 basis", "1,000 basis", "10,000 basis"):  # the same trials, judged apart:
        # reading the depth alone can only add successes
        assert cells[(n, False)]["successes"] >= cells[(n, True)]["successes"]
    for name in ("peg_forces", "peg_force_spectra", "sensitivity"):
        assert (out / results["figures"][name]).stat().st_size > 10_000
    again = task_fidelity(db, out, trials=1, demo_seeds=(0,), knobs=("error_is_failure",))
    assert again == report
    rerun = json.loads((out / "results.json").read_text())
    assert sum(r["ran"] for r in rerun["peg"] + rerun["strip"] + rerun["sensitivity"]) == 0
