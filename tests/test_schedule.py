"""The threshold schedule: free stiffness before contact, the contact stiffness once the measured
force has passed the threshold (latched), ramped by the gain limiter, in a real trial too."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from contact_skills.dmp import Reference
from contact_skills.rl.env import default_dmp
from contact_skills.runtime import (
    Execution,
    Outcome,
    TerminationRule,
    ThresholdSchedule,
    get_task,
    run_trials,
)
from contact_skills.sim.replay import ReplayRobot

STRIP = get_task("adhesive-strip")
FREE, CONTACT = (2000.0, 40.0), (300.0, 10.0)


def _replay(wrenches: np.ndarray, schedule: ThresholdSchedule) -> Execution:
    """``schedule`` run on a robot that holds still and reads ``wrenches`` (one row per cycle),
    tracking a reference that stands still and asks for no force."""
    n = len(wrenches)
    p0, q0 = np.array([0.4, 0.0, 0.3]), np.array([0.0, 1.0, 0.0, 0.0])
    reference = Reference(t=np.arange(n) * 1e-3, positions=np.tile(p0, (n, 1)),
                          quaternions=np.tile(q0, (n, 1)), wrenches=np.zeros((n, 6)))
    never = TerminationRule(*(math.inf,) * 4)  # the replayed force moves the command freely
    ex = Execution(ReplayRobot(wrenches, p0, q0), reference, schedule.initial(STRIP),
                   limits=STRIP.limits, termination=never)
    assert ex.run_with(schedule) is Outcome.FINISHED
    return ex


def _force(n: int, on: int, off: int, fz: float) -> np.ndarray:
    """Wrenches (n, 6) with ``Fz = fz`` on cycles ``on .. off - 1`` and zero elsewhere."""
    w = np.zeros((n, 6))
    w[on:off, 2] = fz
    return w


def test_validates_and_labels():
    s = ThresholdSchedule(FREE, CONTACT, 5.0)
    assert s.label == "schedule 2000,40 -> 300,10 at 5 N" and s.period == 1
    assert ThresholdSchedule(FREE, CONTACT, 5, period=10).label.endswith("at 5 N, every 10 cycles")
    np.testing.assert_array_equal(s.initial(STRIP), [2000.0] * 3 + [40.0] * 3)
    for bad in [{"free": (2000.0, 40.0, 1.0)}, {"contact": (-300.0, 10.0)},
                {"threshold": math.inf}, {"threshold": 0.0}, {"threshold": math.nan},
                {"period": 0}, {"period": 2.5}]:
        with pytest.raises(ValueError):
            ThresholdSchedule(**{"free": FREE, "contact": CONTACT, "threshold": 5.0, **bad})
    with pytest.raises(ValueError, match="contact stiffness .* outside the gain limits"):
        ThresholdSchedule(FREE, (10.0, 10.0), 5.0).initial(STRIP)  # K^p below 20 N/m
    again = pickle.loads(pickle.dumps(s))
    assert again.params == s.params == ThresholdSchedule(**s.params).params


def test_switches_once_the_force_passes_and_ramps_at_the_rate_limit():
    on, off = 50, 150
    s = ThresholdSchedule(FREE, CONTACT, 5.0)
    # exactly at the threshold (not passed) for 20 cycles, then beyond it, then free again
    w = _force(300, on, off, -8.0)
    w[30:on, 2] = -5.0
    K = _replay(w, s).record().K
    free, contact = s.free, s.contact
    np.testing.assert_array_equal(K[:on], np.tile(free, (on, 1)))
    steps = np.diff(K[on - 1:], axis=0)
    assert np.all(steps <= 0)  # only softer
    assert np.all(np.abs(steps) <= STRIP.limits.max_step + 1e-9)
    # the limiter's ramp: 40 N/m and 1 Nm/rad per cycle, from the first cycle past the threshold
    n_p = math.ceil((free[0] - contact[0]) / STRIP.limits.max_step_p)
    assert K[on, 0] == pytest.approx(free[0] - STRIP.limits.max_step_p)
    assert K[on + n_p - 2, 0] > contact[0] and K[on + n_p - 1, 0] == contact[0]
    # latched: the force is gone from cycle 150 on, the stiffness stays compliant
    np.testing.assert_array_equal(K[on + n_p:], np.tile(contact, (len(K) - on - n_p, 1)))


def test_one_schedule_serves_trials_in_turn():
    s = ThresholdSchedule(FREE, CONTACT, 5.0)
    assert np.all(_replay(_force(200, 20, 200, 10.0), s).record().K[-1] == s.contact)
    # the latch belongs to the execution: a new episode without contact stays stiff
    np.testing.assert_array_equal(_replay(np.zeros((200, 6)), s).record().K[-1], s.free)


@pytest.fixture(scope="module")
def strip_dmp(tmp_path_factory):
    return default_dmp(STRIP, cache_dir=tmp_path_factory.getbasetemp() / "dmp-cache")


def test_a_real_trial_switches_at_first_contact(strip_dmp):
    s = ThresholdSchedule(FREE, (50.0, 0.5), 5.0)  # so compliant the ball leaves the strip
    (r,) = run_trials(STRIP, strip_dmp, s, [0], seed=2, nominal=True)
    rec = r.record
    passed = np.linalg.norm(rec.wrench[:, :3], axis=1) > s.threshold
    first = int(np.argmax(passed))
    assert passed.any() and first > 0
    np.testing.assert_array_equal(rec.K[:first], np.tile(s.free, (first, 1)))
    assert np.all(rec.K[first] < s.free)  # the cycle whose force passes starts the ramp
    assert len(rec) < len(strip_dmp.rollout())  # and the compliant press does not finish
    assert not r.success and r.failure is not None
