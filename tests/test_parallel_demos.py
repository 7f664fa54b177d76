"""The demonstrations of a stage recorded in parallel (experiments.dmps.demonstrations): the same
demonstration ids and samples, and so the same DMPs, as recorded one by one (slow: four teacher
demonstrations of the strip, about 30 CPU-seconds)."""

from __future__ import annotations

import pytest

from contact_skills.experiments.dmps import demonstrations
from contact_skills.experiments.settings import STRIP
from contact_skills.runtime.executor import ProcessExecutor, SerialExecutor
from contact_skills.storage.store import Store


@pytest.mark.slow
def test_demonstrations_recorded_in_parallel_are_the_serial_ones(tmp_path):
    # two teacher seeds, one arm changed by a knob, and a repeat (recorded once)
    fast = {"push_rise_time": 0.05}
    wanted = [(STRIP, 0, None), (STRIP, 1, None), (STRIP, 0, fast), (STRIP, 1, None)]
    with Store(tmp_path / "serial.db") as serial, Store(tmp_path / "parallel.db") as parallel:
        one_by_one = demonstrations(serial, wanted, SerialExecutor(), lambda *a: None)
        with ProcessExecutor(2) as pool:
            together = demonstrations(parallel, wanted, pool, lambda *a: None)
        assert one_by_one == together == [1, 2, 3, 2]
        for i in sorted(set(together)):
            a, b = serial.get_demonstration(i), parallel.get_demonstration(i)
            assert a.meta == b.meta and a.meta["seed"] == (0, 1, 0)[i - 1]
            for name in ("t", "positions", "quaternions", "wrenches"):
                assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name
        assert "teacher" in serial.get_demonstration(3).meta
        # found again, not recorded again
        assert demonstrations(parallel, wanted, SerialExecutor(), lambda *a: None) == together
        assert parallel.counts()["demonstrations"] == 3
