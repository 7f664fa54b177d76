"""The health of a 1 kHz loop on a real Franka: statistics of its cycles, and whether they are fit.

:class:`~contact_skills.franka.base.CycleLog` keeps, for every cycle of a motion, the host's
monotonic time when the robot's state arrived (``wall``), when the command answering the previous
state was written (``sent``), the robot's own period since its previous state (``period``: a
multiple of 1 ms, more than one when cycles were lost) and the robot's
``control_command_success_rate``. :func:`loop_timing` summarises those columns; the episodes store
its summary (:meth:`CycleLog.timing`) and ``contact-skills robot doctor`` judges it with
:func:`timing_checks`. Both call the same function, so an episode's stored timing and the doctor's
verdict are computed alike.

What the host can and cannot see
--------------------------------
The FCI drops a command whose round trip (network both ways plus the host's computation) exceeds
the 1 ms cycle. The host measures its own part: the **response time**, from a state's arrival to
the command written in answer to it (the controller, the command path, the F/T poll and the
binding's call; for the Panda's callback bridge, up to the hand-over to libfranka's thread). The
network's part it cannot see; the robot reports the outcome, as periods over 1 ms (states it did
not get or could not answer: **lost cycles**) and as its success rate over the last 100 commands.

Thresholds
----------
The figures the verdict rests on, with their sources:

- :data:`CONTROL_BUDGET`, 300 us: Franka's FCI documentation (frankaemika/docs,
  ``source/overview.rst``, "Packet losses"): "approx. < 300 us for your own control loop",
  depending on the network card and PC; the rest of the 1 ms is the round trip
  (``source/requirements.rst``: round trip plus control loop "less than 1 ms", else "the received
  packet is dropped by FCI").
- :data:`LOST_IN_A_ROW_STOP`, 20: the same page: "If >=20 packets are lost in a row the control
  loop is stopped with the communication_constraints_violation exception".
- ``control_command_success_rate`` is "the percentage of the last 100 control commands that were
  successfully received by the robot" (libfranka, ``include/franka/robot_state.h``).

The limits of the verdict itself (:data:`MAX_OVER_BUDGET_FRACTION`, :data:`MAX_LOST_RUN`,
:data:`MIN_SUCCESS_RATE`, :data:`MAX_LOST_FRACTION`) are this project's choices, set well inside
the robot's own stop so that a machine judged fit keeps a margin when its load changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "CONTROL_BUDGET",
    "CYCLE",
    "HISTOGRAM_EDGES_MS",
    "LOST_IN_A_ROW_STOP",
    "MAX_LOST_FRACTION",
    "MAX_LOST_RUN",
    "MAX_OVER_BUDGET_FRACTION",
    "MIN_SUCCESS_RATE",
    "Check",
    "loop_timing",
    "timing_checks",
]

CYCLE = 1e-3
"""The FCI's control period (s)."""
CONTROL_BUDGET = 300e-6
"""Host time (s) a cycle's computation may take, the FCI documentation's "approx. < 300 us for
your own control loop" (module docstring)."""
LOST_IN_A_ROW_STOP = 20
"""Consecutive lost commands at which the robot stops with ``communication_constraints_violation``
(FCI documentation, module docstring)."""
MAX_OVER_BUDGET_FRACTION = 1e-3
"""Largest fraction of cycles whose response time may exceed :data:`CONTROL_BUDGET` for a fit
verdict (a choice: one in a thousand, a few per second, each of which the robot extrapolates)."""
MAX_LOST_RUN = 3
"""Most consecutive cycles that may be lost in one gap for a fit verdict (a choice: well below
:data:`LOST_IN_A_ROW_STOP`, where the robot stops; a machine that loses three in a row at rest
comes near the stop under the load of a skill)."""
MAX_LOST_FRACTION = 0.01
"""Largest fraction of the robot's cycles that may be lost for a fit verdict (a choice: every
lost cycle is a command the robot extrapolated)."""
MIN_SUCCESS_RATE = 0.95
"""Lowest ``control_command_success_rate`` for a fit verdict (a choice: at most 5 of the last 100
commands lost at any moment)."""
HISTOGRAM_EDGES_MS = (0.0, 0.5, 0.9, 0.95, 1.05, 1.1, 1.5, 2.0, 3.0, 5.0)
"""Lower edges (ms) of the host-period histogram's bins, each up to the next and the last without
end: fine around the 1 ms cycle, coarse in the tail (finite, so that the summary is plain JSON,
as the store requires)."""


def loop_timing(wall: ArrayLike, sent: ArrayLike, period: ArrayLike, success_rate: ArrayLike,
                late: float = 1.5e-3, unlogged_runs: tuple[int, ...] = ()) -> dict[str, object]:
    """Summary of one motion's cycles (module docstring).

    Parameters
    ----------
    wall
        Host monotonic time (s) at each state's arrival, (n,).
    sent
        Host monotonic time (s) at which the command before each state was written, (n,); NaN
        where unknown. ``sent[i + 1] - wall[i]`` is the response time to state ``i``.
    period
        The robot's time (s) since its previous state, (n,).
    success_rate
        The robot's ``control_command_success_rate``, (n,).
    late
        Host period (s) above which a cycle counts in ``late_cycles``.
    unlogged_runs
        Runs of lost cycles that no state reports: a motion the robot stopped for
        :data:`LOST_IN_A_ROW_STOP` lost commands ends in that run, and the state after it never
        comes (:meth:`~contact_skills.franka.base.CycleLog.stopped`). They count in
        ``lost_cycles`` and ``longest_lost_run``.

    Returns
    -------
    dict
        ``cycles``; the host period's mean, percentiles (50, 99, 99.9) and maximum in ms, its
        ``histogram`` (counts per bin of :data:`HISTOGRAM_EDGES_MS`, the lower edges under
        ``histogram_edges_ms``), ``late_cycles`` (host period over ``late``) and
        ``host_periods_over_2ms``; the response time's percentiles and maximum in us,
        ``over_budget_cycles`` (over :data:`CONTROL_BUDGET`) and ``over_cycle_responses`` (over
        1 ms: that command missed its cycle whatever the network); the robot's ``lost_cycles``,
        ``longest_lost_run`` and its success rate's minimum and mean over the states that carry
        one. A rate of 0 is what the robot reports while no control loop runs ("shows a value of
        zero if no control or motion generator loop is currently running", libfranka
        ``robot_state.h``: a motion's first states), never a measured one (100 commands lost of
        the last 100 would have stopped the motion at 20), so it is left out. Only ``cycles``
        with fewer than two cycles.
    """
    wall, sent = np.asarray(wall, dtype=float), np.asarray(sent, dtype=float)
    period, rate = np.asarray(period, dtype=float), np.asarray(success_rate, dtype=float)
    n = len(wall)
    if not len(sent) == len(period) == len(rate) == n:
        raise ValueError("the cycle columns must have the same length")
    if n < 2:
        return {"cycles": float(n)}
    host = np.diff(wall)
    response = sent[1:] - wall[:-1]
    response = response[np.isfinite(response)]
    lost = np.clip(np.round(period[1:] / CYCLE) - 1, 0, None)
    measured = rate[1:][rate[1:] > 0.0]
    measured = measured if len(measured) else rate[1:]  # no loop ran: the robot's zeros
    counts, _ = np.histogram(host * 1e3, bins=np.array([*HISTOGRAM_EDGES_MS, np.inf]))
    out: dict[str, object] = {
        "cycles": float(n),
        "host_period_mean_ms": float(host.mean() * 1e3),
        "host_period_p50_ms": float(np.percentile(host, 50) * 1e3),
        "host_period_p99_ms": float(np.percentile(host, 99) * 1e3),
        "host_period_p999_ms": float(np.percentile(host, 99.9) * 1e3),
        "host_period_max_ms": float(host.max() * 1e3),
        "histogram_edges_ms": list(HISTOGRAM_EDGES_MS),
        "histogram": counts.tolist(),
        "late_cycles": float(np.count_nonzero(host > late)),
        "host_periods_over_2ms": float(np.count_nonzero(host > 2 * CYCLE)),
        "lost_cycles": float(lost.sum() + sum(unlogged_runs)),
        "longest_lost_run": float(max([lost.max(), *unlogged_runs])),
        "min_success_rate": float(measured.min()),
        "mean_success_rate": float(measured.mean()),
    }
    if len(response):
        out.update({
            "response_p50_us": float(np.percentile(response, 50) * 1e6),
            "response_p99_us": float(np.percentile(response, 99) * 1e6),
            "response_p999_us": float(np.percentile(response, 99.9) * 1e6),
            "response_max_us": float(response.max() * 1e6),
            "over_budget_cycles": float(np.count_nonzero(response > CONTROL_BUDGET)),
            "over_cycle_responses": float(np.count_nonzero(response > CYCLE)),
        })
    return out


@dataclass(frozen=True)
class Check:
    """One criterion of a verdict: what was measured, the limit, whether it passed, and why the
    limit is what it is."""

    name: str
    value: float
    limit: float
    ok: bool
    source: str


def timing_checks(timing: dict[str, object]) -> list[Check]:
    """The criteria a loop must meet to be fit for 1 kHz control, judged on :func:`loop_timing`'s
    summary (module docstring for the limits and their sources).

    Raises
    ------
    ValueError
        If the summary holds fewer than two cycles, or no response times: there is nothing to
        judge.
    """
    if "response_p50_us" not in timing:
        raise ValueError(f"the loop ran {timing.get('cycles', 0):.0f} cycle(s) with response "
                         "times: too few to judge")
    n = float(timing["cycles"]) - 1  # type: ignore[arg-type]
    over = float(timing["over_budget_cycles"]) / n  # type: ignore[arg-type]
    lost = float(timing["lost_cycles"]) / (n + float(timing["lost_cycles"]))  # type: ignore[arg-type]
    run = float(timing["longest_lost_run"])  # type: ignore[arg-type]
    rate = float(timing["min_success_rate"])  # type: ignore[arg-type]
    return [
        Check("response_over_budget_fraction", over, MAX_OVER_BUDGET_FRACTION,
              over <= MAX_OVER_BUDGET_FRACTION,
              f"cycles whose computation took over {CONTROL_BUDGET * 1e6:.0f} us (FCI docs: "
              "'approx. < 300 us for your own control loop')"),
        Check("lost_cycle_fraction", lost, MAX_LOST_FRACTION, lost <= MAX_LOST_FRACTION,
              "robot cycles lost (periods over 1 ms); each is a command the robot extrapolated"),
        Check("longest_lost_run", run, MAX_LOST_RUN, run <= MAX_LOST_RUN,
              f"the robot stops at {LOST_IN_A_ROW_STOP} lost in a row "
              "(communication_constraints_violation, FCI docs)"),
        Check("min_success_rate", rate, MIN_SUCCESS_RATE, rate >= MIN_SUCCESS_RATE,
              "control_command_success_rate: commands received of the last 100 (libfranka)"),
    ]
