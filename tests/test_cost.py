"""The cost prediction: trial counts per stage and their arithmetic."""

from __future__ import annotations

import pytest

from contact_skills.experiments import Settings, cost


def _by_name(settings):
    return {s.name: s.trials for s in cost.plan(settings)}


def test_the_sweep_s_extra_offsets_on_every_demonstration_cost_what_sweep_demos_saves():
    one, every = _by_name(Settings()), _by_name(Settings(sweep_demos=None))
    # 3 offsets beyond the table's, 4 more demonstrations, 100 trials
    assert every["offset sweep, fixed rows"] - one["offset sweep, fixed rows"] == 3 * 3 * 4 * 100
    # 15 strip policies (3 seeds x the paper's SAC and 4 variants) likewise
    assert (every["SAC adhesive-strip, test and offsets"]
            - one["SAC adhesive-strip, test and offsets"]) == 15 * 3 * 4 * 100
    assert cost.trainings(Settings()) == 2 * 5 * 3 and cost.trainings(Settings.paper_mode()) == 1


def test_paper_mode_runs_no_sensitivity_and_one_demonstration():
    stages = _by_name(Settings.paper_mode())
    assert not any(name.startswith("sensitivity") for name in stages)
    assert stages["peg basis sweep"] == 3 * 100 and stages["strip fixed stiffness"] == 6 * 100


def test_the_prediction_is_trials_times_their_cost_plus_trainings():
    measured = {"cpu_per_trial": {"peg-in-hole": 1.0, "adhesive-strip": 2.0},
                "cpu_per_step": 0.01}
    s = Settings.paper_mode()
    p = cost.predict(s, measured, cores=(1, 1000))
    trial_seconds = sum(st.trials * (1.0 if st.task == "peg-in-hole" else 2.0)
                        for st in cost.plan(s))
    assert p["trial_cpu_hours"] == pytest.approx(trial_seconds / 3600)
    assert p["training_cpu_hours"] == pytest.approx(40_000 * 0.01 / 3600)
    assert p["wall_hours"]["1"] == pytest.approx(p["cpu_hours"])
    # however many cores, no less than the one training
    assert p["wall_hours"]["1000"] == pytest.approx(40_000 * 0.01 / 3600)
