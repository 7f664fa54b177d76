"""The rig boundary (runtime/rig.py, sim_rig.py), the episode spec (runtime/episode.py) and the
stiffness sources' registry (runtime/stiffness.py)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from recordings import recorded

from contact_skills.dmp import ContactDMP
from contact_skills.runtime import (
    EpisodeSpec,
    FixedStiffness,
    SimRig,
    ThresholdSchedule,
    TrialSet,
    get_task,
    run_trial_sets,
    stiffness_source,
)
from contact_skills.runtime import stiffness as S

TASK = get_task("peg-in-hole")


@pytest.fixture(scope="module")
def dmp() -> ContactDMP:
    return ContactDMP.fit(recorded("peg-in-hole"), 50)


class InProcessRig:
    """A rig that must run here, one episode at a time (as a real arm does), on the simulation;
    it logs how it was driven."""

    name, in_process = "bench-arm", True

    def __init__(self) -> None:
        self.sim, self.log = SimRig(keep_record=False), []

    def __enter__(self):
        self.log.append("enter")
        return self

    def __exit__(self, *exc) -> None:
        self.log.append("exit")

    def begin(self, spec):
        self.log.append(("begin", spec.trial))
        return self.sim.begin(spec)

    def end(self):
        return self.sim.end()


def test_a_spec_refuses_what_no_episode_can_be():
    for bad, words in (({"offset": (0.0, 0.0)}, "three finite values"),
                       ({"offset": (0.0, np.nan, 0.0)}, "three finite values"),
                       ({"trial": -1}, "whole number >= 0"),
                       ({"trial": 1.5}, "whole number >= 0"),
                       ({"options": {"offset": (0, 0, 0)}}, "not one of its options")):
        with pytest.raises(ValueError, match=words):
            EpisodeSpec(TASK, None, FixedStiffness((600, 13)), **bad)


def test_every_source_is_rebuilt_from_its_description_and_unknown_ones_are_named():
    for source in (FixedStiffness((600.0, 13.0)),
                   ThresholdSchedule((1200.0, 25.0), (300.0, 7.0), 5.0, period=2)):
        again = stiffness_source(source.description())
        assert type(again) is type(source) and again.description() == source.description()
    assert S.SOURCES["policy"] == "contact_skills.rl.policy:PolicyStiffness"
    with pytest.raises(ValueError, match="unknown stiffness source 'spring'; known: fixed, "
                                         "policy, schedule"):
        stiffness_source({"kind": "spring", "K": [1.0]})
    with pytest.raises(ValueError, match="a fixed stiffness source cannot take"):
        stiffness_source({"kind": "fixed", "K": [600.0] * 6, "period": 3})
    with pytest.raises(ValueError, match="already"):
        S.register_source("fixed", "elsewhere:Fixed")


def test_results_carry_the_spec_they_ran(dmp):
    source = FixedStiffness((600.0, 13.0))
    sets = [TrialSet(TASK, dmp, source, (2, 0), seed=3,
                     options={"offset": (0.0, 1e-3, 0.0), "nominal": True}, dmp_id=7,
                     condition="middle|off1mm")]
    (results,) = run_trial_sets(sets, keep_records=False)
    assert [r.trial for r in results] == [0, 2]
    for r in results:
        d = r.spec.description()
        assert (d["trial"], d["seed"], d["dmp_id"], d["condition"], d["rig"]) == (
            r.trial, 3, 7, "middle|off1mm", "simulated")
        assert d["offset"] == (0.0, 1e-3, 0.0) and d["options"]["nominal"] is True
        assert r.spec.dmp is dmp and r.sample is not None and r.record is None


def test_an_in_process_rig_runs_its_episodes_here_in_order_and_takes_no_workers(dmp):
    rig = InProcessRig()
    sets = [TrialSet(TASK, dmp, FixedStiffness((600.0, 13.0)), (1, 0), dmp_id=1)]
    seen = []
    (results,) = run_trial_sets(sets, rig=rig, on_result=lambda i, r: seen.append(r.trial))
    assert rig.log == ["enter", ("begin", 1), ("begin", 0), "exit"] and seen == [1, 0]
    assert [r.spec.rig for r in results] == ["bench-arm"] * 2
    simulated = run_trial_sets(sets, keep_records=False)[0]
    assert [(r.outcome, r.success) for r in results] == [(r.outcome, r.success)
                                                         for r in simulated]
    with pytest.raises(ValueError, match="bench-arm runs its episodes here, one at a time"):
        run_trial_sets(sets, rig=InProcessRig(), workers=2)


def test_the_simulation_rig_ends_only_what_it_began_and_travels_without_its_trial(dmp):
    rig = SimRig()
    with pytest.raises(RuntimeError, match="end\\(\\) before begin\\(\\)"):
        rig.end()
    with pytest.raises(ValueError, match="cannot take the options"):
        rig.begin(EpisodeSpec(TASK, dmp, FixedStiffness((600, 13)), options={"speed": 2}))
    rig.begin(EpisodeSpec(TASK, dmp, FixedStiffness((600, 13))))
    copy = pickle.loads(pickle.dumps(rig))
    assert rig.trial is not None and copy.trial is None and copy.keep_record
