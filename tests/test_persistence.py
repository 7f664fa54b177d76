"""Episodes in the store: compact and full-rate forms, regeneration verified by hash, the
regeneration settings, real-robot episodes, and the migration of a version-1 database."""

from __future__ import annotations

import importlib
import math
import os
import sqlite3
from dataclasses import replace

import numpy as np
import pytest

from recordings import recorded

from contact_skills.runtime import FixedStiffness, TerminationRule, get_task, run_trials
from contact_skills.sim.ft_sensor import Axia80
from contact_skills.storage import persistence as P
from contact_skills.storage import store as store_mod
from contact_skills.storage.store import Store, arrays_to_blob

K = (600.0,) * 3 + (13.0,) * 3
# explicit, equal to the defaults: the trial is the usual one, but its settings go through the
# tagged encoding (a dataclass, a tuple) on the way to the re-run
OPTIONS = {"wrench_cutoff": None, "robot_options": {"ft_sensor": Axia80()}}


@pytest.fixture(scope="module")
def peg():
    """A 13 s peg-in-hole episode (seed 0, trial 1 runs to the end) and its DMP."""
    from contact_skills.dmp import ContactDMP

    task, demo = get_task("peg-in-hole"), recorded("peg-in-hole")
    dmp = ContactDMP.fit(demo, 100)
    (result,) = run_trials(task, dmp, FixedStiffness(K), [1], seed=0, **OPTIONS)
    assert result.outcome == "finished" and len(result.record) > 13_000
    return task, demo, dmp, result


@pytest.fixture
def store(tmp_path, peg):
    _, demo, dmp, _ = peg
    with Store(tmp_path / "episodes.db") as s:
        s.dmp_id = s.add_dmp(dmp, s.add_demonstration(demo))
        yield s


def put(store: Store, result, *, full_rate: bool | None = None, marks=(), **spec) -> int:
    """Store ``result`` as an episode of the store's DMP; ``spec`` replaces fields of its spec."""
    ran = replace(result.spec, **{"dmp_id": store.dmp_id, "condition": "fixed", **spec})
    return P.save(store, replace(result, spec=ran), full_rate=full_rate, marks=marks)


def float32(record) -> dict[str, np.ndarray]:
    return {k: v.astype(np.float32) for k, v in record.arrays().items()}


def test_compact_episode_keeps_the_events_exactly_and_fits_the_budget(store, peg):
    *_, result = peg
    full = float32(result.record)
    compact = put(store, result)
    whole = put(store, result, full_rate=True)
    # the budget of a full reproduce: 300 MB for about 10,000 episodes
    assert store.episode_bytes(compact) < 30_000 < store.episode_bytes(whole)

    rec = P.load_record(store, put(store, result, marks=[4000]))
    cycles, n = rec.meta["cycles"], len(result.record)
    assert not rec.meta["full_rate"] and rec.meta["n_cycles"] == n and len(rec) == len(cycles) < n
    for name, a in full.items():  # the kept rows are the record's own, at their true t
        np.testing.assert_array_equal(getattr(rec, name), a[cycles])
    kept = set(cycles.tolist())
    force = np.linalg.norm(result.record.wrench[:, :3], axis=1)
    contact = int(np.argmax(force > P.CONTACT_FORCE))
    for event in (contact, 4000):
        assert set(range(event - P.EVENT_WINDOW, event + P.EVENT_WINDOW + 1)) <= kept
    assert set(range(n - 1 - P.EVENT_WINDOW, n)) <= kept
    assert set(range(0, n, P.DECIMATION)) <= kept
    assert (rec.outcome.value, rec.meta["success"]) == (result.outcome, result.success)

    rec = P.load_record(store, whole)
    assert rec.meta["full_rate"] and np.array_equal(rec.meta["cycles"], np.arange(n))
    for name, a in full.items():
        np.testing.assert_array_equal(getattr(rec, name), a)


def test_regeneration_reproduces_the_full_record_and_checks_it(store, peg):
    *_, result = peg
    episode = put(store, result)
    spec = P.stored_spec(store, store.get_episode(episode, with_arrays=False))
    assert spec.description() == replace(result.spec, dmp_id=store.dmp_id,
                                         condition="fixed").description()
    again = P.regenerate_record(store, episode)
    assert again.meta["verified"] == "the stored hash" and again.meta["full_rate"]
    for name, a in result.record.arrays().items():
        np.testing.assert_array_equal(getattr(again, name), a)

    # a record that is not what the trial produced fails verification
    tampered = result.record.wrench.copy()
    tampered[7000, 2] += 1e-3
    forged = replace(result, record=replace(result.record, wrench=tampered))
    with pytest.raises(P.RegenerationError, match="re-ran differently"):
        P.regenerate_record(store, put(store, forged))


def test_a_schedule_episode_regenerates_under_its_schedule(store, peg):
    """A threshold-schedule trial is stored with its schedule and re-runs under it; the same
    record passed off as a fixed-stiffness one (its free-space K) fails verification."""
    from contact_skills.runtime import ThresholdSchedule

    task, _, dmp, _ = peg
    schedule = ThresholdSchedule((1200.0, 25.0), (300.0, 7.0), 5.0)
    (r,) = run_trials(task, dmp, schedule, [1], seed=0, **OPTIONS)
    assert r.spec.source is schedule and r.spec.rig == "simulated"
    episode = put(store, r, condition="schedule")
    stored = store.get_episode(episode, with_arrays=False)
    assert stored.metadata["schedule"] == schedule.params
    assert stored.stiffness == schedule.free.tolist()  # its free-space stiffness
    again = P.regenerate_record(store, episode)
    np.testing.assert_array_equal(again.K, r.record.K)
    assert not np.array_equal(r.record.K[0], r.record.K[-1])  # it did switch
    with pytest.raises(P.RegenerationError, match="re-ran differently"):  # passed off as fixed
        P.regenerate_record(store, put(store, r, source=FixedStiffness(schedule.free)))


def test_settings_are_kept_faithfully_or_refused_at_store_time(store, peg):
    task, *_, result = peg
    options = {"termination": TerminationRule(force=math.inf, moment=2.0), "nominal": False,
               "wrench_cutoff": 30.0,
               "robot_options": {"ft_sensor": Axia80(noise=(0.2, 0.01), latency=2),
                                 "cutoff_frequency": 50.0}}
    wider = get_task("peg-in-hole", replace(task.params, friction_range=(0.25, 0.35)))
    episode = put(store, result, task=wider, offset=(0.0, 1e-3, 0.0), condition="x",
                  options=options)
    spec = store.get_episode(episode, with_arrays=False).regeneration
    assert P._decode(spec["options"]) == options
    assert P._decode(spec["task_params"]) == wider.params

    before = store.counts()["episodes"]
    for bad, words in (({"options": {"robot_options": {"ft_sensor": object()}}},
                        "cannot be stored"),
                       ({"options": {"wrench_cutoff": np.array([30.0])}}, "cannot be stored"),
                       ({"options": {"workers": 2}}, "unknown trial options"),
                       ({"dmp_id": None}, "DMP is not in the store")):
        with pytest.raises(ValueError, match=words):
            P.save(store, replace(result, spec=replace(result.spec, **{"dmp_id": store.dmp_id,
                                                                      **bad})))
    with pytest.raises(ValueError, match="without its EpisodeSpec"):
        P.save(store, replace(result, spec=None))
    with pytest.raises(ValueError, match="not one of its options"):
        replace(result.spec, options={"offset": (0.0, 0.002, 0.0)})
    assert store.counts()["episodes"] == before


def test_real_robot_episodes_stay_full_rate(store, peg):
    *_, result = peg
    real = put(store, result, rig="fr3-lab-2")
    assert store.get_episode(real, with_arrays=False).full_rate
    assert store.get_episode(real, with_arrays=False).regeneration is None
    assert P.load_record(store, real).meta["full_rate"]
    with pytest.raises(P.RegenerationError, match="not in simulation"):
        P.regenerate_record(store, real)
    before = store.counts()["episodes"]
    with pytest.raises(ValueError, match="cannot be stored compact"):
        put(store, result, full_rate=False, rig="fr3-lab-2")
    assert store.counts()["episodes"] == before


def test_a_version_1_database_migrates_and_its_episodes_still_verify(tmp_path, peg, monkeypatch):
    """Through every migration: its episodes as stored and verified, its training runs with
    their cost unknown (version 3's ``cpu_seconds`` NULL)."""
    _, demo, dmp, result = peg
    path = tmp_path / "v1.db"
    with monkeypatch.context() as m:  # the store as schema version 1 wrote it
        m.setattr(store_mod, "MIGRATIONS", store_mod.MIGRATIONS[:1])
        m.setattr(store_mod, "SCHEMA_VERSION", 1)
        with Store(path) as s:
            dmp_id = s.add_dmp(dmp, s.add_demonstration(demo))
            run = s.add_training_run(task="peg-in-hole", dmp_id=dmp_id, config={})
    old = float32(result.record)
    with sqlite3.connect(path) as c:
        c.execute("INSERT INTO episodes (dmp_id, task, trial, seed, outcome, reason, success, "
                  "stiffness, offset, metadata, arrays, created) VALUES "
                  "(?, 'peg-in-hole', 1, 0, 'finished', '', 1, ?, 0, ?, ?, '2025-01-01')",
                  (dmp_id, str(list(K)), '{"offset": [0.0, 0.0, 0.0], "condition": "fixed"}',
                   arrays_to_blob(old)))
    c.close()

    with Store(path) as s:
        assert s.schema_version == store_mod.SCHEMA_VERSION == 3
        assert s.get_training_run(run)["cpu_seconds"] is None
        ep = s.get_episode(1)
        assert ep.full_rate and ep.record_hash is None and ep.regeneration is None
        rec = P.load_record(s, 1)
        assert rec.meta["full_rate"] and rec.meta["n_cycles"] == len(result.record)
        for name, a in old.items():
            np.testing.assert_array_equal(getattr(rec, name), a)
        assert P.regenerate_record(s, 1).meta["verified"] == "the stored arrays"
    with Store(path) as s:  # reopening does not migrate again
        assert s.schema_version == 3 and len(s.list_episodes()) == 1


def test_a_setting_stored_under_a_module_path_from_before_the_rehousing_still_decodes():
    # A store written before issue 27 names the sensor model's dataclass by its old module.
    stored = {"__dataclass__": "contact_skills.robot.ft_sensor:Axia80", "fields": {}}
    assert P._decode(stored) == Axia80()
    for old, new in P.RENAMED_MODULES.items():
        assert old != new and importlib.import_module(new).__name__ == new


def test_a_file_written_atomically_has_the_mode_a_file_written_in_place_has(tmp_path):
    old = os.umask(0o022)
    try:
        P.write_text(tmp_path / "report.md", "x")
        (tmp_path / "plain.md").write_text("x")
    finally:
        os.umask(old)
    mode = (tmp_path / "report.md").stat().st_mode & 0o777
    assert mode == (tmp_path / "plain.md").stat().st_mode & 0o777 == 0o644
