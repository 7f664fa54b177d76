"""The task-fidelity study end to end at a tiny size: one command writes its report from the
store, the errors are split by whether the task was done, and a second run reuses every trial."""

from __future__ import annotations

import json

from contact_skills.experiments.knobs import knob
from contact_skills.experiments.report import errors_split
from contact_skills.experiments.studies import FIDELITY_KNOBS, task_fidelity


def test_the_fidelity_knobs_are_declared():
    assert all(knob(k).source for k in FIDELITY_KNOBS)


def test_errors_split_reads_before_and_after():
    assert errors_split({"errors_before_task": 2, "errors_after_task": 5}) == "2 / 5"
    assert errors_split({"errors_before_task": 0, "errors_after_task": 1,
                         "errors_task_unknown": 3}) == "0 / 1 (3 stored without task_done)"
    assert errors_split({}) == "-"  # a row stored before the split existed


def test_a_condition_counts_its_errors_by_whether_the_task_was_done(monkeypatch):
    """The summary of a condition splits its robot errors by the stored ``task_done``: done,
    not done, and episodes stored before results carried it; finished and terminated episodes
    are no errors."""
    from contact_skills.experiments import conditions as E
    from contact_skills.experiments.rows import aggregate
    from contact_skills.experiments.settings import Settings
    def row(i, outcome, done, success=False):
        info = {} if done is None else {"task_done": done}
        return {"id": i, "trial": i, "outcome": outcome, "reason": "cartesian_reflex",
                "success": success, "metadata": {"info": info, "condition": "c"}}

    rows = [row(0, "error", True), row(1, "error", True), row(2, "error", False),
            row(3, "error", None), row(4, "finished", True, success=True),
            row(5, "terminated", True)]
    monkeypatch.setattr(E, "_episodes", lambda store, cond, seed, n: {r["trial"]: r for r in rows})

    class _Store:
        def dmp_info(self, dmp_id):
            return {"n_basis": 100}

    cond = E.Condition("K600,13", "peg-in-hole", 1, (600.0,) * 3 + (13.0,) * 3)
    s = E._summary(_Store(), cond, Settings(trials=6), ran=0, seconds=0.0)
    assert (s["errors_before_task"], s["errors_after_task"], s["errors_task_unknown"]) == (1, 2, 1)
    assert s["successes"] == 1 and s["n"] == 6
    pooled = aggregate([s, s], [0, 1])
    assert (pooled["errors_before_task"], pooled["errors_after_task"]) == (2, 4)
    assert pooled["errors_task_unknown"] == 2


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
        assert r["errors_before_task"] + r["errors_after_task"] == errors  # every error is a
        assert r["errors_task_unknown"] == 0  # failure, and every new episode has task_done
    cells = {(c["label"], c["value"]): c for c in results["sensitivity"]}
    for n in ("100 basis", "1,000 basis", "10,000 basis"):  # the same trials, judged apart:
        # reading the depth alone can only add successes
        assert cells[(n, False)]["successes"] >= cells[(n, True)]["successes"]
    for name in ("peg_forces", "peg_force_spectra", "sensitivity"):
        assert (out / results["figures"][name]).stat().st_size > 10_000
    # each stage's CPU-seconds, here and in the workers, are kept and printed beside its wall
    # time; the trials ran in the workers, so the trial stages' job seconds are theirs
    cpu = results["cpu"]
    assert cpu["peg basis sweep"]["job_seconds"] > 0 and cpu["peg basis sweep"]["jobs"] == 3
    assert cpu["total"]["cpu_seconds"] >= cpu["peg basis sweep"]["cpu_seconds"]
    assert "CPU-min" in text.split("## Time per stage", 1)[1]
    again = task_fidelity(db, out, trials=1, demo_seeds=(0,), knobs=("error_is_failure",))
    assert again == report
    rerun = json.loads((out / "results.json").read_text())
    assert sum(r["ran"] for r in rerun["peg"] + rerun["strip"] + rerun["sensitivity"]) == 0


def test_every_results_document_says_how_it_is_regenerated_or_why_not():
    """Each document in docs/results/ opens with the command that regenerates it, each one in
    docs/results/superseded/ with why none does; the README links only documents that exist."""
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    results = root / "docs" / "results"
    for doc in results.glob("*.md"):
        assert doc.read_text().startswith("Regenerate: `"), doc.name
    for doc in (results / "superseded").glob("*.md"):
        assert doc.read_text().startswith("Superseded: "), doc.name
    links = re.findall(r"\]\((docs/results/[^)#]+)", (root / "README.md").read_text())
    assert links and all((root / link).exists() for link in links), links
