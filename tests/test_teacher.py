"""The simulated person's push timing: onsets and releases ramp over a seeded physiological time
(minimum-jerk), so a recorded demonstration's push has no one-sample force jump."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from recordings import recorded

from contact_skills.core.profiles import minimum_jerk
from contact_skills.tasks import peg_in_hole as P
from contact_skills.tasks.demos import make_demonstration
from contact_skills.tasks.teacher import GuidingPlan, HumanArm, Waypoint

DT = 1e-3
DOWN = (0.0, 1.0, 0.0, 0.0)
PUSH = (0.0, 0.0, -15.0)
WAYPOINTS = [Waypoint((0.5, 0.0, 0.3), DOWN, duration=0.5, push=PUSH, hold=1.0),
             Waypoint((0.5, 0.0, 0.32), DOWN, duration=1.0)]
"""Press 15 N down for 1.5 s where the person stands, then lift off: one onset, one release."""
ARM = HumanArm()


def _plan(seed: int, arm: HumanArm = ARM) -> GuidingPlan:
    return GuidingPlan.from_waypoints((0.5, 0.0, 0.3), DOWN, WAYPOINTS,
                                      np.random.default_rng(seed), arm=arm, dt=DT)


def _minimum_jerk_level(level: float) -> float:
    """Normalised time at which ``10 s^3 - 15 s^4 + 6 s^5`` reaches ``level`` (its real root in
    [0, 1])."""
    roots = np.roots([6.0, -15.0, 10.0, 0.0, 0.0, -level])
    return float(next(r.real for r in roots if abs(r.imag) < 1e-9 and 0.0 <= r.real <= 1.0))


def test_a_push_changes_along_minimum_jerk_in_its_drawn_time():
    plan = _plan(0)
    (on, t_on), (off, t_off) = plan.push_changes
    assert on < off
    for start, duration, before, after in ((on, t_on, 0.0, PUSH[2]), (off, t_off, PUSH[2], 0.0)):
        ramp = (plan.t >= start) & (plan.t <= start + duration)
        expected = before + (after - before) * minimum_jerk((plan.t[ramp] - start) / duration)
        np.testing.assert_allclose(plan.push[ramp, 2], expected, atol=1e-9)
        # 10 % to 90 % of the change in (1 - 2 s_10) of the drawn time (the profile is symmetric)
        level = (plan.push[:, 2] - before) / (after - before)
        window = (plan.t >= start - 0.05) & (plan.t <= start + duration + 0.05)
        t10, t90 = (np.interp(x, level[window], plan.t[window]) for x in (0.1, 0.9))
        assert t90 - t10 == pytest.approx((1 - 2 * _minimum_jerk_level(0.1)) * duration,
                                          abs=DT)
        # the push is the waypoint's outside the ramps, and no sample jumps by more than the
        # profile's steepest rate, 15/8 of the change over the drawn time
        assert np.max(np.abs(np.diff(plan.push[window, 2]))) <= 15 / 8 * 15.0 / duration * DT
    pressing = (plan.t > on + t_on) & (plan.t < off)
    np.testing.assert_array_equal(plan.push[pressing], np.tile(PUSH, (pressing.sum(), 1)))
    assert np.all(plan.push[plan.t < on] == 0.0) and np.all(plan.push[plan.t > off + t_off] == 0.0)


def test_onsets_take_the_rise_time_and_releases_the_release_time():
    arm = HumanArm(push_rise_time=0.1, push_release_time=0.3, push_time_variation=0.0)
    assert [d for _, d in _plan(0, arm).push_changes] == pytest.approx([0.1, 0.3])


def test_the_seed_decides_the_push_timing_within_its_spread():
    again = _plan(3)
    np.testing.assert_array_equal(again.push, _plan(3).push)
    assert again.push_changes == _plan(3).push_changes
    durations = np.array([[d for _, d in _plan(seed).push_changes] for seed in range(200)])
    factors = durations / [ARM.push_rise_time, ARM.push_release_time]
    assert np.all((factors >= 0.6 - DT) & (factors <= 1.5 + DT))
    assert len(np.unique(durations[:, 0])) > 20 and len(np.unique(durations[:, 1])) > 20
    assert np.std(factors) == pytest.approx(ARM.push_time_variation, rel=0.2)


def test_a_time_of_zero_is_the_step_and_leaves_the_other_draws_alone():
    """A step push switches in one sample; the person's speed factors and tremor are those of
    the same seed's ramped plan (the push timing is drawn last)."""
    step = _plan(5, HumanArm(push_rise_time=0.0, push_release_time=0.0))
    ramped = _plan(5)
    changes = np.flatnonzero(np.any(np.diff(step.push, axis=0) != 0.0, axis=1))
    assert len(changes) == 2
    assert set(np.unique(step.push[:, 2])) == {0.0, PUSH[2]}
    for name in ("t", "positions", "velocities", "quaternions", "angular_velocities", "tremor"):
        np.testing.assert_array_equal(getattr(step, name), getattr(ramped, name), err_msg=name)
    assert not np.array_equal(step.push, ramped.push)


def test_vibration_is_band_limited_at_its_level_and_drawn_last():
    """The arm's and the sensor mount's vibration has the declared standard deviation, lies in
    its band, enters the person's wrench, and leaves every earlier draw as it was."""
    from scipy.signal import welch

    loud, quiet = _plan(7, HumanArm(vibration_force=0.3)), _plan(7, HumanArm(vibration_force=0.0))
    for name in ("positions", "velocities", "quaternions", "tremor", "push"):
        np.testing.assert_array_equal(getattr(loud, name), getattr(quiet, name), err_msg=name)
    assert not quiet.vibration[:, :3].any()
    np.testing.assert_allclose(loud.vibration[:, :3].std(axis=0), 0.3, rtol=1e-9)
    f, pxx = welch(loud.vibration[:, 0], fs=1 / DT, nperseg=500)
    lo, hi = loud.arm.vibration_band
    assert pxx[(f >= lo) & (f <= hi)].sum() > 0.8 * pxx.sum()
    i = 1200
    args = (loud.positions[i], loud.velocities[i], loud.quaternions[i],
            loud.angular_velocities[i])
    np.testing.assert_allclose(loud.wrench(i, *args)[:3] - quiet.wrench(i, *args)[:3],
                               loud.vibration[i, :3], atol=1e-12)


class _StepPeg(P.PegInHole):
    """Peg-in-hole demonstrated by a person whose pushes are steps (the teacher before the force
    timing)."""

    teacher_arm = replace(P.TEACHER_ARM, push_rise_time=0.0, push_release_time=0.0)


@pytest.fixture(scope="module")
def peg_demos():
    """The seed-0 peg demonstration and its step-push twin, and the person's plan of it (drawn as
    ``make_demonstration`` draws it)."""
    task = P.PegInHole()
    person, _ = np.random.SeedSequence(0).spawn(2)
    plan = GuidingPlan.from_waypoints(*task.start_pose(), task.demonstration_waypoints(),
                                      np.random.default_rng(person), arm=task.teacher_arm)
    return plan, recorded(task.name), make_demonstration(_StepPeg(), 0)


def test_the_demonstrated_push_has_no_one_sample_force_jump(peg_demos):
    """The largest one-sample |dFz| at the push's onset and at its release: the step person's
    shows the push switching in one sample (the jump is most of its size); the ramped person's
    is a fraction of it, since the peg rests at the bottom and only the push changes."""
    plan, ramped, step = peg_demos
    assert len(ramped) == len(step) == len(plan.t)
    assert len(plan.push_changes) == 2  # one onset, one release
    for start, duration in plan.push_changes:
        window = slice(round(start / DT), round((start + duration) / DT) + 50)
        jump_step, jump_ramped = (np.max(np.abs(np.diff(d.wrenches[window, 2])))
                                  for d in (step, ramped))
        assert jump_step > 0.4 * np.max(np.abs(plan.push[:, 2]))
        assert jump_ramped < 0.25 * jump_step
