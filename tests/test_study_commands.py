"""The SAC studies (``study ablation``, ``study policy-rate``) and ``study sensitivity`` end to
end at a tiny size through the command line, on one store: each writes its report and results
with their provenance, a second run stores nothing new, the policy-rate study reuses the
ablation's paper SAC and its rate reaches the evaluated policy, and bad input fails before any
work with the accepted values named. Every random source is a fixed seed of the commands."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from contact_skills.cli.app import app
from contact_skills.experiments.settings import (
    POLICY_RATE_VARIANTS,
    SAC_VARIANTS,
    Settings,
)
from contact_skills.experiments.studies import (
    ABLATION,
    POLICY_RATE,
    sac_study,
    select_variants,
    sensitivity,
)
from contact_skills.storage.store import Store

runner = CliRunner()
TINY = ("--trials", "1", "--sac-steps", "50", "--sac-seeds", "1", "--demos", "0",
        "--offsets", "0", "--validation-trials", "0", "--no-baselines", "--workers", "1")
"""A SAC study at its smallest: one test trial, a 50-step training per method (no update: the
learner's first steps are random), one seed and demonstration, the 0 mm offset, the last
checkpoint, no baseline search, in this process."""


def _study(*args: str) -> dict:
    result = runner.invoke(app, ["study", *args, "--json"])
    assert result.exit_code == 0, result.stderr
    return json.loads(result.stdout)


def _fails(*args: str) -> str:
    result = runner.invoke(app, ["study", *args])
    assert result.exit_code != 0 and "Traceback" not in result.stderr
    assert result.stderr.startswith("error: ") and result.stderr.count("\n") == 1
    return result.stderr


def _counts(db: Path) -> dict[str, int]:
    with Store(db) as store:
        return store.counts()


def _results(out: Path) -> dict:
    results = json.loads((out / "results.json").read_text())
    assert {"python", "mujoco", "torch", "commit"} <= set(results["provenance"])
    return results


@pytest.fixture(scope="module")
def ablation(tmp_path_factory) -> tuple[Path, Path]:
    """The store and folder of a tiny ablation of the last variant (rewarded for task
    success)."""
    root = tmp_path_factory.mktemp("studies")
    db, out = root / "study.db", root / "ablation"
    done = _study("ablation", *TINY, "--variants", "3", "--out", str(out), "--db", str(db))
    assert done["report"] == str(out / "report.md")
    return db, out


def test_the_ablation_writes_its_report_and_a_second_run_stores_nothing(ablation):
    db, out = ablation
    text = (out / "report.md").read_text()
    assert text.startswith("# SAC ablation") and "Measured with: commit" in text
    assert "Regenerate: `contact-skills study ablation --trials 1 --sac-steps 50" in text
    assert "--validation-trials 0" in text.splitlines()[2]  # a zero is an option's value too
    assert "#### adhesive-strip" in text and "SAC rewarded for task success" in text
    results = _results(out)
    assert results["variant_indices"] == [3]
    sweep = {r["method"]: r for r in results["offset_sweep"]}
    assert set(sweep) == {"low", "middle", "high", "SAC", "SAC rewarded for task success"}
    assert all(r["n"] == 1 and r["offset_y"] == 0.0 for r in sweep.values())
    analysed = {r["method"] for r in results["failure_analysis"]["conditions"]}
    assert {"SAC", "SAC rewarded for task success"} <= analysed
    assert "### Stiffness in contact" in text and "training seed 1" in text
    for name in ("offset_sweep", "learning curves: SAC"):
        assert (out / results["figures"][name]).stat().st_size > 10_000
    before = _counts(db)
    assert before["training_runs"] == 2
    _study("ablation", *TINY, "--variants", "SAC REWARDED FOR TASK SUCCESS", "--out", str(out),
           "--db", str(db))
    assert _counts(db) == before


def test_the_policy_rate_reaches_training_and_the_evaluated_policy(ablation, tmp_path):
    """On the ablation's store only the 20 Hz training and its one trial are new; its period
    is in the run's settings and in the policy its stored episode is re-run with."""
    from contact_skills.storage.persistence import stored_spec

    db, out = ablation[0], tmp_path / "rate"
    before = _counts(db)
    _study("policy-rate", *TINY, "--variants", "1", "--out", str(out), "--db", str(db))
    after = _counts(db)
    assert after["training_runs"] == before["training_runs"] + 1
    assert after["episodes"] == before["episodes"] + 1
    results = _results(out)
    assert (out / "report.md").read_text().startswith("# SAC's policy rate")
    (variant,) = results["sac"]["variants"]
    assert variant["method"] == "SAC at 20 Hz" and variant["env"] == {"policy_period": 50}
    (row,) = [r for r in results["offset_sweep"] if r["method"] == "SAC at 20 Hz"]
    with Store(db) as store:
        run = store.get_training_run(variant["runs"][0]["run_id"])
        assert run["config"]["env"]["policy_period"] == 50
        episode = store.get_episode(row["per_demo"][0]["episode_ids"][0], with_arrays=False)
        assert stored_spec(store, episode).source.period == 50


def test_the_sensitivity_study_writes_its_section_and_resumes(ablation, tmp_path):
    db, out = ablation[0], tmp_path / "sensitivity"
    args = ("sensitivity", "--trials", "1", "--knobs", "error_is_failure", "--methods",
            "100 basis", "--workers", "1", "--out", str(out), "--db", str(db))
    _study(*args)
    text = (out / "report.md").read_text()
    assert text.startswith("# Sensitivity") and "| error_is_failure | True (chosen) |" in text
    assert "--knobs error_is_failure --methods '100 basis'" in text
    results = _results(out)
    assert {(r["label"], r["value"]) for r in results["sensitivity"]} == {
        ("100 basis", True), ("100 basis", False)}
    assert (out / results["figures"]["sensitivity"]).stat().st_size > 10_000
    assert results["settings"]["peg_basis"] == [100]  # no fit the chosen method does not need
    before = _counts(db)
    _study(*args)
    assert _counts(db) == before


@pytest.mark.parametrize(("args", "words"), [
    (("ablation", "--variants", "nope"), ("'--variants'", "0 = 'SAC trained at 0-3 mm'",
                                          "3 = 'SAC rewarded for task success'")),
    (("ablation", "--variants", "4"), ("unknown ablation variant '4'",)),
    (("policy-rate", "--variants", "SAC at 7 Hz"), ("1 = 'SAC at 20 Hz'",)),
    (("ablation", "--sac-seeds", ""), ("'--sac-seeds'", "distinct comma-separated integers")),
    (("ablation", "--sac-seeds", "0,1"), ("test and validation seeds [0, 2]",)),
    (("ablation", "--demos", ""), ("'--demos'",)),
    (("ablation", "--offsets", "0,one"), ("'--offsets'", "offsets in mm")),
    (("sensitivity", "--knobs", "nope"), ("unknown knob 'nope'", "tremor")),
    (("sensitivity", "--methods", "5 basis"), ("'100 basis'", "'high'")),
    (("ablation", "--variants", "-1"), ("unknown ablation variant '-1'", "0 = ")),
    (("sensitivity", "--knobs", "clamp_gap", "--methods", "100 basis"),
     ("no chosen knob applies to the methods 100 basis", "clamp_gap to adhesive-strip")),
])
def test_bad_input_fails_before_any_work_naming_what_is_accepted(tmp_path, args, words):
    err = _fails(*args, "--out", str(tmp_path / "out"))
    assert all(w in err for w in words), err
    assert not (tmp_path / "out").exists()


def test_the_functions_refuse_what_the_commands_refuse(tmp_path):
    with pytest.raises(ValueError, match="must be given"):
        sac_study(ABLATION, tmp_path / "s.db", tmp_path, sac_seeds=())
    with pytest.raises(ValueError, match="compares the paper.s SAC with some of its variants"):
        sac_study(ABLATION, tmp_path / "s.db", tmp_path, variants=POLICY_RATE_VARIANTS[:1])
    with pytest.raises(ValueError, match="the knobs are: cutoff_frequency"):
        sensitivity(tmp_path / "s.db", tmp_path, knobs=())
    assert not (tmp_path / "s.db").exists()


def test_variants_are_chosen_by_index_or_name():
    assert select_variants(ABLATION, None) == SAC_VARIANTS
    assert select_variants(ABLATION, ["2,0", "sac trained at 0-3 MM"]) == (
        SAC_VARIANTS[2], SAC_VARIANTS[0])
    assert select_variants(POLICY_RATE, ["SAC at 50 Hz"]) == (POLICY_RATE_VARIANTS[2],)
    with pytest.raises(ValueError, match="no policy-rate variant chosen"):
        select_variants(POLICY_RATE, [])


def test_the_rate_variants_change_the_policy_period_alone():
    from contact_skills.experiments.trainings import sac_env
    from contact_skills.rl.env import DEFAULT_POLICY_PERIOD

    periods = [v.env_kwargs()["policy_period"] for v in POLICY_RATE_VARIANTS]
    assert len(set(periods)) == len(periods) and DEFAULT_POLICY_PERIOD not in periods
    for v, period in zip(POLICY_RATE_VARIANTS, periods, strict=True):
        assert list(v.env_kwargs()) == ["policy_period"]
        assert v.method == f"SAC at {1000 // period} Hz"
        assert sac_env(Settings(), v)["policy_period"] == period
    assert not {v.method for v in POLICY_RATE_VARIANTS} & {v.method for v in SAC_VARIANTS}


def test_the_commands_defaults_are_full_mode_s():
    """What a study runs by default is what full mode runs for it."""
    from contact_skills.cli.study import study_app

    group = typer.main.get_group(study_app)
    full = Settings()
    for name in ("ablation", "policy-rate"):
        defaults = {p.name: p.default for p in group.commands[name].params}
        assert (defaults["trials"], defaults["sac_steps"], defaults["validation_trials"]) == (
            full.trials, full.sac_steps, full.validation_trials)
        assert defaults["sac_seeds"] == ",".join(map(str, full.sac_seeds))
        assert defaults["demos"] == ",".join(map(str, full.demo_seeds))
    defaults = {p.name: p.default for p in group.commands["sensitivity"].params}
    assert (defaults["trials"], defaults["demo"]) == (full.sensitivity_trials,
                                                      full.demo_seeds[0])


def test_offsets_in_mm_are_the_stages_own_floats_and_minus_zero_is_zero():
    import math

    from contact_skills.cli.study import _offsets_mm

    values = _offsets_mm("-0,0.5,1")
    assert values == (0.0, 0.0005, 0.001) and math.copysign(1.0, values[0]) == 1.0
