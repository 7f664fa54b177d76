"""Baseline searches: the best cell is the most successful on the validation trials (ties to the
most compliant), the validation seed is kept apart from the test and training seeds, and the
chosen schedule runs again to the same counts."""

from __future__ import annotations

import json
from itertools import product
from types import SimpleNamespace

import numpy as np
import pytest

from contact_skills.experiments import baselines as B
from contact_skills.rl.env import default_dmp
from contact_skills.runtime import FixedStiffness, TerminationRule, ThresholdSchedule, get_task
from contact_skills.tasks.adhesive_strip import AdhesiveStripParams

STRIP = get_task("adhesive-strip", AdhesiveStripParams(strip_profile="crown", press_fit_stages=1,
                                                      stage_timeconst=0.0005))
"""The earlier crowned strip: its negative lateral stiffness makes a compliant ball fail and a
stiff one succeed on one nominal trial, cells the searches must tell apart."""
NOMINAL = {"nominal": True, "termination": TerminationRule(force=12.0)}
"""One trial per cell decides: no variation, only sensor noise; the crowned strip's own
termination force (12 N by the rule of ``adhesive_strip.TERMINATION``)."""


@pytest.fixture(scope="module")
def strip_dmp(tmp_path_factory):
    return default_dmp(STRIP, cache_dir=tmp_path_factory.getbasetemp() / "dmp-cache")


def test_default_grids_lie_inside_the_task_limits():
    for name, grid in B.CONSTANT_GRIDS.items():
        limits = get_task(name).limits
        assert all(limits.contains(FixedStiffness((p, o)).K) for p in grid.kp for o in grid.ko)
    for name, grid in B.SCHEDULE_GRIDS.items():
        task = get_task(name)
        cells = set(product(B.CONSTANT_GRIDS[name].kp, B.CONSTANT_GRIDS[name].ko))
        for f in grid.free:
            for c in grid.contact:
                ThresholdSchedule(f, c, grid.threshold[0]).initial(task)  # raises outside
                assert tuple(f) in cells and tuple(c) in cells  # only the switch is new


def test_the_strip_schedule_can_switch_to_the_stiffness_the_strip_succeeds_at():
    """The strip's fixed rows seat the tape at the high setting (docs/results/
    2026-12-21-task-fidelity.md), so the schedule's contact values include it beside the soft
    ones; the peg's stay compliant into the contact."""
    from contact_skills.tasks import adhesive_strip

    strip = B.SCHEDULE_GRIDS["adhesive-strip"]
    high = tuple(adhesive_strip.HIGH[i] for i in (0, 3))
    assert strip.contact == ((200.0, 5.0), (600.0, 13.0), high)
    assert strip.free == ((2000.0, 40.0), (1200.0, 25.0)) and strip.threshold == (2.0, 5.0, 10.0)
    peg = B.SCHEDULE_GRIDS["peg-in-hole"]
    assert all(np.all(np.asarray(c) < np.asarray(f)) for f in peg.free for c in peg.contact)


def _all_succeed(monkeypatch):
    """Every candidate succeeds on every validation trial: the search is decided by its tie
    rule alone (no simulation)."""
    def run(sets, **_):
        return [[SimpleNamespace(trial=i, success=True, failure=None, cpu_seconds=0.0)
                 for i in s.trials] for s in sets]
    monkeypatch.setattr(B, "run_trial_sets", run)


def test_a_tie_goes_by_the_declared_tie_order(monkeypatch, strip_dmp):
    """All tied: the constant search takes the lowest K^p, then K^o; the schedule search the
    lowest contact stiffness, then free stiffness, then threshold (``TIE_ORDER``), and each
    records its grid and rule."""
    _all_succeed(monkeypatch)
    constant = B.grid_constant(STRIP, strip_dmp, (2000.0, 600.0), (13.0, 5.0), trials=[0])
    assert constant["cells"][constant["best"]]["params"]["K"] == [600.0] * 3 + [5.0] * 3
    assert constant["grid"] == {"kp": (2000.0, 600.0), "ko": (13.0, 5.0)}
    assert constant["tie_rule"] == B.tie_rule("constant") == (
        "the most validation successes; of equals, the lowest K^p, then the lowest K^o")
    out = B.grid_schedule(STRIP, strip_dmp, trials=[0])  # the strip's default grid
    assert out["source"].params == {"free": [1200.0] * 3 + [25.0] * 3,
                                    "contact": [200.0] * 3 + [5.0] * 3, "threshold": 2.0,
                                    "period": 1}
    assert out["grid"] == B.SCHEDULE_GRIDS["adhesive-strip"]._asdict()
    assert len(out["cells"]) == 2 * 3 * 3
    no_soft = B.grid_schedule(STRIP, strip_dmp, None, [(2000.0, 40.0)], None, trials=[0])
    assert no_soft["source"].label == "schedule 1200,25 -> 2000,40 at 2 N"


def test_the_report_states_each_grid_and_tie_rule():
    """The baselines section states the grid and the tie rule the search recorded, and the
    code's own (``SCHEDULE_GRIDS``, ``TIE_ORDER``) for a search saved without them."""
    from contact_skills.experiments import report

    cells = [{"successes": 3, "n": 4, "params": {}}]
    recorded = {"label": "best constant K600,5", "validation_seed": 2, "best": 0, "cells": cells,
                "grid": {"kp": [600.0], "ko": [5.0]}, "tie_rule": B.tie_rule("constant")}
    older = {"label": "schedule 2000,40 -> 2000,40 at 2 N", "validation_seed": 2, "best": 0,
             "cells": cells}
    results = {"settings": {"baseline_demos": None}, "offset_sweep": [], "baselines": {
        "adhesive-strip": {"n_basis": 500, "rows": [], "searches": {
            "constant": recorded, "schedule": older}}}}
    text = report.baselines_section(results)
    assert ("Grid: K^p {600} x K^o {5}; chosen by the most validation successes; of equals, "
            "the lowest K^p, then the lowest K^o.") in text
    grid = B.grid_text(B.SCHEDULE_GRIDS["adhesive-strip"])
    assert grid == ("free (K^p, K^o) {(2000, 40), (1200, 25)} x contact (K^p, K^o) {(200, 5), "
                    "(600, 13), (2000, 40)} x threshold {2, 5, 10} N")
    assert f"Grid: {grid}; chosen by {B.tie_rule('schedule')}." in text


def test_the_searches_refuse_the_test_and_training_seeds(strip_dmp):
    assert B.validation_seed(7) == 7 + B.VALIDATION_SEED_OFFSET == 9
    for taken in (0, 1):  # the test trials' seed and SAC's
        with pytest.raises(ValueError, match="validation seed"):
            B.grid_constant(STRIP, strip_dmp, (2000.0,), (40.0,), trials=[0], seed=0,
                            validation_seed=taken)
    with pytest.raises(ValueError, match="outside the gain limits"):
        B.grid_schedule(STRIP, strip_dmp, [(2000.0, 40.0)], [(10.0, 1.0)], [5.0], trials=[0])
    with pytest.raises(ValueError, match="empty"):
        B.grid_constant(STRIP, strip_dmp, (), (40.0,), trials=[0])


def test_constant_search_picks_the_most_successful_cell_on_validation_trials(strip_dmp):
    seeds = []
    out = B.grid_constant(STRIP, strip_dmp, (50.0, 2000.0), (40.0,), trials=[0], seed=0,
                          on_result=lambda r: seeds.append(r.seed), **NOMINAL)
    assert out["validation_seed"] == 2 and out["test_seed"] == 0 and set(seeds) == {2}
    successes = [c["successes"] for c in out["cells"]]
    assert successes == [0, 1]  # the ball slips off the crown at 50 N/m, holds at 2000
    assert out["best"] == 1 and out["source"].label == "K = 2000,40"
    lost = out["cells"][0]
    assert sum(lost["failures"].values()) == lost["n"] - lost["successes"] == 1
    json.dumps({k: v for k, v in out.items() if k != "source"})  # the evidence is JSON-ready


def test_a_tie_goes_to_the_more_compliant_cell(strip_dmp):
    out = B.grid_constant(STRIP, strip_dmp, (100.0, 50.0), (40.0,), trials=[0], **NOMINAL)
    assert [c["successes"] for c in out["cells"]] == [0, 0]
    assert out["best"] == 1 and out["cells"][1]["params"] == {"K": [50.0] * 3 + [40.0] * 3}


def test_schedule_search_returns_a_schedule_that_runs_again(strip_dmp):
    # a switch at 5 N to 50 N/m lets the ball slip; a threshold never reached keeps it stiff
    out = B.grid_schedule(STRIP, strip_dmp, [(2000.0, 40.0)], [(50.0, 40.0)], [5.0, 1e6],
                          trials=[0], **NOMINAL)
    assert [c["successes"] for c in out["cells"]] == [0, 1] and out["best"] == 1
    chosen = out["source"]
    assert isinstance(chosen, ThresholdSchedule) and chosen.threshold == 1e6
    again = B.evaluate(STRIP, strip_dmp, ThresholdSchedule(**out["cells"][1]["params"]), [0],
                       seed=out["validation_seed"], **NOMINAL)
    assert {k: again[k] for k in ("label", "seed", "n", "successes", "failures")} == {
        k: out["cells"][1][k] for k in ("label", "seed", "n", "successes", "failures")}
