"""CPU-seconds of executor jobs (runtime/executor.py: MeteredExecutor, CpuUse): counted once
whether a job ran in this process or in a worker, and the prediction's arithmetic."""

from __future__ import annotations

import os
import time

import pytest

from contact_skills.runtime.executor import (
    CpuUse,
    MeteredExecutor,
    ProcessExecutor,
    SerialExecutor,
    count_reused,
)


def _burn(seconds: float) -> float:
    """A job that spends about ``seconds`` of CPU time and returns it."""
    t0 = time.process_time()
    while time.process_time() - t0 < seconds:
        pass
    return seconds


def test_jobs_in_this_process_are_counted_once():
    meter = MeteredExecutor(SerialExecutor())
    with meter.measure() as use:
        assert list(meter.imap_unordered(_burn, [0.05, 0.1])) == [0.05, 0.1]
    assert use.n_jobs == 2 and use.elsewhere == 0.0
    assert 0.15 <= use.jobs <= use.own  # the jobs' time is inside this process's own
    assert use.total == use.own and use.serial == pytest.approx(use.own - use.jobs)
    assert use.longest >= 0.1


def test_jobs_in_workers_are_added_to_this_process_s_time():
    meter = MeteredExecutor(ProcessExecutor(2))
    with meter:
        t0 = time.perf_counter()
        with meter.measure() as outer:
            with meter.measure() as inner:
                assert sorted(meter.imap_unordered(_burn, [0.2] * 4)) == [0.2] * 4
            list(meter.imap_unordered(_burn, [0.1]))  # one job: the pool runs it here
        wall = time.perf_counter() - t0
    assert inner.n_jobs == 4 and inner.elsewhere == pytest.approx(inner.jobs) and inner.jobs >= 0.8
    assert outer.n_jobs == 5 and outer.elsewhere == pytest.approx(inner.elsewhere)
    assert outer.jobs >= 0.9 and outer.own >= 0.1  # the in-process job is in its own time
    # CPU time of this process and its workers cannot exceed wall time x the cores
    assert outer.total <= wall * (os.cpu_count() or 1) * 1.1 + 0.1
    assert outer.predict(1) >= outer.jobs and outer.predict(100) >= outer.longest


def test_prediction_is_the_serial_part_plus_the_shared_jobs():
    use = CpuUse(own=3.0, jobs=10.0, elsewhere=9.0, longest=2.0, n_jobs=6)
    assert use.total == 12.0 and use.serial == 2.0
    assert use.predict(1) == 12.0 and use.predict(2) == 7.0
    assert use.predict(10) == 4.0  # never sooner than the longest job
    with pytest.raises(ValueError, match="at least one core"):
        use.predict(0)


def test_reused_jobs_count_in_every_open_block_and_in_the_prediction():
    """Jobs taken from the store: their stored seconds are work of the piece (predicted as if
    run), not CPU time spent now; a figure that was never stored is counted as unknown."""
    meter = MeteredExecutor(SerialExecutor())
    with meter.measure() as outer:
        with meter.measure() as inner:
            count_reused(meter, [1.0, 4.0, None])
        count_reused(meter, [2.0])
    assert (inner.reused, inner.n_reused, inner.n_unknown, inner.longest) == (5.0, 3, 1, 4.0)
    assert (outer.reused, outer.n_reused, outer.n_unknown) == (7.0, 4, 1)
    assert inner.jobs == inner.n_jobs == 0 and inner.own < 0.5  # nothing ran
    assert inner.predict(1) == pytest.approx(inner.serial + 5.0)
    assert inner.predict(8) == pytest.approx(inner.serial + 4.0)  # the longest reused job
    count_reused(meter, [3.0])  # no block open: counted nowhere
    count_reused(2, [3.0])  # a worker count has nothing to count in
    assert outer.reused == 7.0
