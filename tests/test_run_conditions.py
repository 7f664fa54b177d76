"""Several conditions in one batch (experiments.run_conditions): the same summaries and stored
episodes as running them one by one, and the batch's CPU-seconds counted where the trials ran.

The DMP is a 20-basis fit of a synthetic 1 s free-space movement from the peg's start pose (no
teacher, no contact): trials of a fraction of a second that still run the whole path (robot,
controller, judge, store)."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from contact_skills.core.demonstration import Demonstration
from contact_skills.dmp import ContactDMP
from contact_skills.experiments import Settings
from contact_skills.experiments.conditions import Condition, run_condition, run_conditions
from contact_skills.runtime.executor import MeteredExecutor, ProcessExecutor, SerialExecutor
from contact_skills.storage.store import Store
from contact_skills.tasks import peg_in_hole as P

SETTINGS = Settings.quick_mode(trials=2)


def _demo() -> Demonstration:
    """1 s at 1 kHz from the peg's start pose: 10 mm along x (minimum jerk), no force."""
    t = np.arange(1001) * 1e-3
    s = t / t[-1]
    p0, q0 = P.PegInHole().start_pose()
    p = np.tile(p0, (len(t), 1))
    p[:, 0] += 0.01 * (10 * s**3 - 15 * s**4 + 6 * s**5)
    return Demonstration(t, p, np.tile(q0, (len(t), 1)), np.zeros((len(t), 6)), task=P.NAME)


def _store(path) -> tuple[Store, int]:
    store = Store(path)
    demo = _demo()
    demo_id = store.add_demonstration(demo)
    return store, store.add_dmp(ContactDMP.fit(demo, 20), demo_id)


def _conditions(dmp_id: int) -> list[Condition]:
    K = tuple(P.STIFFNESS)
    soft = (300.0,) * 3 + (7.0,) * 3
    return [Condition("K600,13", P.NAME, dmp_id, K),
            Condition("K300,7", P.NAME, dmp_id, soft, offset_y=0.001),
            Condition("K600,13", P.NAME, dmp_id, K),  # listed twice: runs once
            Condition("K600,13", P.NAME, dmp_id, K, knob="sensor_latency", value=3)]


def _episodes(store: Store, summary: dict) -> list[dict]:
    """Every stored field of the summary's episodes but the id, the time it was stored and the
    CPU-seconds the trial took (a measurement of the machine, not of the trial; checked > 0)."""
    out = []
    for i in summary["episode_ids"]:
        ep = store.get_episode(i).__dict__
        ep["metadata"] = dict(ep["metadata"])
        assert ep["metadata"].pop("cpu_seconds") > 0
        arrays = {k: v.tobytes() for k, v in ep.pop("arrays").items()}
        out.append({**{k: v for k, v in ep.items() if k not in ("id", "created")},
                    "arrays": arrays})
    return out


def test_a_batch_of_conditions_is_the_serial_run(tmp_path):
    serial, dmp_id = _store(tmp_path / "serial.db")
    batch, same_id = _store(tmp_path / "batch.db")
    assert dmp_id == same_id
    conds = _conditions(dmp_id)
    seen: list[tuple[str, int, int]] = []
    one_by_one = [run_condition(serial, c, SETTINGS, workers=SerialExecutor()) for c in conds]
    here = MeteredExecutor(SerialExecutor())  # the work of a trial, compiled and imported
    with here.measure() as warm:
        run_condition(serial, Condition("K600,13", P.NAME, dmp_id, tuple(P.STIFFNESS), 0.002),
                      SETTINGS, workers=here)
    assert warm.n_jobs == 2 and warm.elsewhere == 0.0 and warm.total == warm.own >= warm.jobs
    meter = MeteredExecutor(ProcessExecutor(2))
    with meter:
        t0 = time.perf_counter()
        with meter.measure() as use:
            together = run_conditions(batch, conds, SETTINGS, workers=meter,
                                      progress=lambda *a: seen.append(a))
        wall = time.perf_counter() - t0
    assert [r["ran"] for r in together] == [r["ran"] for r in one_by_one] == [2, 2, 0, 2]
    for a, b in zip(one_by_one, together, strict=True):
        assert {k: v for k, v in a.items() if k not in ("episode_ids", "seconds")} == {
            k: v for k, v in b.items() if k not in ("episode_ids", "seconds")}
        assert _episodes(serial, a) == _episodes(batch, b)
    # every condition announced before any trial ran, then each advanced to its end
    labels = [s[0] for s in seen]
    assert [s[1:] for s in seen[:3]] == [(0, 2)] * 3 and len(set(labels[:3])) == 3
    assert {lab: (d, n) for lab, d, n in seen} == {lab: (2, 2) for lab in labels}
    # the trials ran in the workers, and their CPU time was counted once
    assert use.n_jobs == 6 and use.elsewhere == pytest.approx(use.jobs)
    assert use.jobs >= 0.5 * 3 * warm.jobs and use.total >= use.jobs
    assert use.total <= wall * (os.cpu_count() or 1) * 1.1 + 0.1
    # run again: everything reused, nothing run, and the stored CPU-seconds of the reused
    # trials counted (each trial's own, inside the job's time measured the first time)
    reuse = MeteredExecutor(SerialExecutor())
    with reuse.measure() as reused:
        again = run_conditions(batch, conds, SETTINGS, workers=reuse)
    assert [r["ran"] for r in again] == [0] * 4
    assert reused.n_jobs == 0 and (reused.n_reused, reused.n_unknown) == (6, 0)
    stored = sum(batch.get_episode(i, with_arrays=False).metadata["cpu_seconds"]
                 for r in together[:2] + together[3:] for i in r["episode_ids"])
    assert reused.reused == pytest.approx(stored) and 0.8 * use.jobs <= stored <= use.jobs
    assert [r["episode_ids"] for r in again] == [r["episode_ids"] for r in together]
    # each trial's success, in trial order, is its stored episode's (the report pairs them)
    assert [r["trial_successes"] for r in again] == [
        [batch.get_episode(i, with_arrays=False).success for i in r["episode_ids"]]
        for r in again]
    assert [sum(r["trial_successes"]) for r in again] == [r["successes"] for r in again]
