"""Loop-health statistics of the cycle log and the verdict the doctor draws from them."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from contact_skills.franka.base import CycleLog
from contact_skills.robot.loop_timing import (
    CONTROL_BUDGET,
    HISTOGRAM_EDGES_MS,
    LOST_IN_A_ROW_STOP,
    MAX_LOST_RUN,
    loop_timing,
    timing_checks,
)


def cycles(n=2000, jitter=20e-6, response=120e-6, seed=3):
    """Columns of a healthy loop: periods of 1 ms with a little jitter, replies in ~120 us."""
    rng = np.random.default_rng(seed)
    wall = np.cumsum(1e-3 + rng.normal(0.0, jitter, n))
    sent = np.full(n, np.nan)
    sent[1:] = wall[:-1] + response + rng.uniform(0.0, 20e-6, n - 1)
    return wall, sent, np.full(n, 1e-3), np.ones(n)


def test_a_healthy_loop_is_fit_and_its_statistics_read_back():
    wall, sent, period, rate = cycles()
    t = loop_timing(wall, sent, period, rate)
    assert t["cycles"] == 2000 and t["lost_cycles"] == 0 and t["longest_lost_run"] == 0
    assert t["host_period_p50_ms"] == pytest.approx(1.0, abs=0.01)
    assert 120 <= t["response_p50_us"] <= 140 and t["over_budget_cycles"] == 0
    assert sum(t["histogram"]) == 1999 and len(t["histogram"]) == len(HISTOGRAM_EDGES_MS)
    json.dumps(t, allow_nan=False)  # plain JSON, as the store keeps it
    assert all(c.ok for c in timing_checks(t))


def test_slow_replies_and_lost_runs_make_the_loop_unfit():
    wall, sent, period, rate = cycles()
    sent[100:110] = wall[99:109] + 2 * CONTROL_BUDGET  # ten replies over the budget
    period[500] = (MAX_LOST_RUN + 2) * 1e-3  # MAX_LOST_RUN + 1 cycles lost in a row
    wall[500:] += (MAX_LOST_RUN + 1) * 1e-3
    sent[501:] += (MAX_LOST_RUN + 1) * 1e-3
    rate[500:600] = 0.9
    t = loop_timing(wall, sent, period, rate)
    assert t["over_budget_cycles"] == 10 and t["over_cycle_responses"] == 0
    assert t["lost_cycles"] == MAX_LOST_RUN + 1 and t["longest_lost_run"] == MAX_LOST_RUN + 1
    assert t["host_periods_over_2ms"] == 1 and t["histogram"][-2] + t["histogram"][-1] == 1
    failed = {c.name for c in timing_checks(t) if not c.ok}
    assert failed == {"response_over_budget_fraction", "longest_lost_run", "min_success_rate"}


def logged(wall, sent, period, rate, capacity=16) -> CycleLog:
    """A cycle log of states that arrived with these columns."""
    log = CycleLog(capacity=capacity)
    for k in range(len(wall)):
        fs = SimpleNamespace(time=k * 1e-3, q=[0] * 7, dq=[0] * 7, q_d=[0] * 7,
                             O_T_EE_c=list(np.eye(4).ravel()), O_F_ext_hat_K=[0] * 6,
                             control_command_success_rate=rate[k])
        log.append(fs, wall[k], period[k], sent[k])
    return log


def test_the_cycle_log_keeps_the_send_times_and_summarises_with_the_same_function():
    wall, sent, period, rate = cycles(50)
    log = logged(wall, sent, period, rate, capacity=4)
    assert log.timing() == loop_timing(wall, sent, period, rate)
    with pytest.raises(ValueError, match="too few"):
        timing_checks(CycleLog().timing())


def test_the_robots_zero_rate_before_its_loop_runs_is_no_measurement():
    """libfranka reports a success rate of 0 while no control loop runs (a motion's first
    states): the minimum is the loop's own (issue 28: a recording stored 0.0)."""
    wall, sent, period, rate = cycles()
    rate[:3] = 0.0
    rate[1000] = 0.97
    t = loop_timing(wall, sent, period, rate)
    assert t["min_success_rate"] == pytest.approx(0.97)
    assert t["mean_success_rate"] == pytest.approx((1996 + 0.97) / 1997)


def test_a_stop_for_lost_commands_counts_the_run_no_state_reported():
    """A motion the robot stopped with communication_constraints_violation ended in 20 lost
    commands that the log never saw (issue 28: such an episode stored 0 lost cycles)."""
    log = logged(*cycles(50))
    log.stopped("cartesian_motion_generator_velocity_discontinuity")  # no cycles lost by it
    assert log.timing()["lost_cycles"] == 0
    log.stopped("communication_constraints_violation")
    t = log.timing()
    assert t["lost_cycles"] == LOST_IN_A_ROW_STOP == t["longest_lost_run"]
    assert not {c.name: c.ok for c in timing_checks(t)}["longest_lost_run"]
    log.clear()
    assert log.timing() == {"cycles": 0.0}
