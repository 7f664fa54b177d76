"""make_demonstration: the simulated teacher's demonstration of a registered task, seeded."""

from __future__ import annotations

import numpy as np
import pytest

from contact_skills.tasks import peg_in_hole as P
from contact_skills.tasks.demos import make_demonstration


@pytest.fixture(scope="module")
def calls():
    """Progress calls of the seed-0 demonstration, recorded alongside it."""
    return []


@pytest.fixture(scope="module")
def demo(calls):
    return make_demonstration(P.NAME, 0, progress=lambda i, n: calls.append((i, n)))


def test_a_1khz_demonstration_of_the_task(demo):
    assert demo.task == P.NAME and demo.source == "simulated teacher"
    assert demo.sample_rate == 1000.0 and demo.meta["seed"] == 0
    assert 10.0 < demo.duration < 20.0  # 12 s of waypoints at the person's pace, 1 s of stillness
    np.testing.assert_allclose(demo.positions[0], P.start_pose(P.PegInHoleParams())[0], atol=1e-4)


def test_progress_is_reported(demo, calls):
    assert calls and calls[0] == (0, len(demo))
    assert [i for i, _ in calls] == sorted(i for i, _ in calls)


def test_the_seed_decides(demo):
    again = make_demonstration(P.NAME, 0)
    np.testing.assert_array_equal(again.positions, demo.positions)
    np.testing.assert_array_equal(again.wrenches, demo.wrenches)
    other = make_demonstration(P.NAME, 1)
    assert len(other) != len(demo) or not np.array_equal(other.wrenches, demo.wrenches)


def test_a_task_object_is_its_name(demo):
    """A :class:`~contact_skills.runtime.task.Task` demonstrates as its registered name does."""
    again = make_demonstration(P.PegInHole(), 0)
    assert again.task == P.NAME
    np.testing.assert_array_equal(again.positions, demo.positions)
    np.testing.assert_array_equal(again.wrenches, demo.wrenches)


def test_unknown_task_lists_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown task 'nope'; known: (.*, )?peg-in-hole"):
        make_demonstration("nope", 0)
