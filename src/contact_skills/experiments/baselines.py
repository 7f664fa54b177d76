"""Strong baselines beside the paper's three fixed stiffnesses, chosen on validation trials.

SAC's adapted stiffness is only worth its training if it beats what an engineer would do without
learning (issue 12): search a grid of constant stiffnesses, or write a schedule by hand (one
stiffness in free space, another once the measured force says the tool is in contact:
:class:`~contact_skills.runtime.schedule.ThresholdSchedule`) and search its parameters. This
module holds those searches and the evaluation that reports the chosen baseline, as small
functions the experiments call.

Protocol: three disjoint trial sets
-----------------------------------
Every trial draws its variation from ``(seed, trial)``
(:func:`~contact_skills.runtime.trials.trial_rng`); an experiment run with seed ``s`` keeps three
sets apart by their seed:

- **test**, seed ``s``: the evaluated conditions, the only trials the final numbers come from
  (:func:`evaluate`);
- **training**, seed ``s + 1``: SAC's episodes;
- **validation**, seed ``s + VALIDATION_SEED_OFFSET`` (``s + 2``): every choice a baseline makes
  (:func:`grid_constant`, :func:`grid_schedule`).

A baseline tuned on the test trials would be judged on the trials it was fitted to, and one tuned
on SAC's training trials would share SAC's draws; the searches refuse either seed. They report
the validation seed they used, so that a table can say so.

The default grids (:data:`CONSTANT_GRIDS`, :data:`SCHEDULE_GRIDS`) were fixed from the tasks'
physics and the gain limits before any search was run, each inside its task's ``limits``; the
strip's schedule grid was widened afterwards to the contact stiffness its fixed rows succeed at
(:data:`SCHEDULE_GRIDS`). Ties of validation successes go by :data:`TIE_ORDER`. Every search
records its grid and its tie rule, and the report states both (:func:`grid_text`,
:func:`tie_rule`).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from itertools import product
from typing import Any, NamedTuple

from contact_skills.dmp import ContactDMP
from contact_skills.runtime import (
    Executor,
    FixedStiffness,
    StiffnessSource,
    Task,
    ThresholdSchedule,
    TrialResult,
    TrialSet,
    get_task,
    run_trial_sets,
    run_trials,
)

__all__ = ["CONSTANT_GRIDS", "SCHEDULE_GRIDS", "TIE_ORDER", "VALIDATION_SEED_OFFSET",
           "ConstantGrid", "ScheduleGrid", "evaluate", "grid_constant", "grid_schedule",
           "grid_text", "search_rules", "tie_rule", "validation_seed"]

VALIDATION_SEED_OFFSET = 2
"""The validation trials' seed is the experiment's seed plus this (module docstring): ``s`` is the
test set, ``s + 1`` SAC's training set."""


class ConstantGrid(NamedTuple):
    """The constant stiffnesses searched: every ``(K^p, K^o)`` of ``kp x ko`` (N/m, Nm/rad)."""

    kp: tuple[float, ...]
    ko: tuple[float, ...]


class ScheduleGrid(NamedTuple):
    """The schedules searched: every ``free x contact x threshold`` (stiffness pairs, N)."""

    free: tuple[tuple[float, float], ...]
    contact: tuple[tuple[float, float], ...]
    threshold: tuple[float, ...]


CONSTANT_GRIDS: dict[str, ConstantGrid] = {
    "adhesive-strip": ConstantGrid(kp=(200.0, 600.0, 1200.0, 2000.0), ko=(5.0, 13.0, 25.0, 40.0)),
    "peg-in-hole": ConstantGrid(kp=(100.0, 300.0, 600.0, 1200.0, 2000.0),
                                ko=(3.0, 7.0, 13.0, 25.0, 40.0)),
}
"""Default constant grids per task, roughly doubling steps up to the top of the gain range.

- Strip: ``K^p`` from compliant (a ball that lags the reference along the curve and leans on
  the channel's edges, :mod:`contact_skills.tasks.adhesive_strip`) to the range's top; ``K^o``
  through the paper's middle setting to its high one.
- Peg: wider and softer, through the paper's ``(600, 13)``: the chamfer guides the peg into the
  hole and a compliant hold lets it follow; the stiff end is where the FCI's force reflex may
  trip on jamming.

The paper's low strip setting (``K^o = 0.5``, below the RL action range) is not in the grid: it
is in the table already, and the grid stays in the range SAC acts in.
"""

SCHEDULE_GRIDS: dict[str, ScheduleGrid] = {
    "adhesive-strip": ScheduleGrid(free=((2000.0, 40.0), (1200.0, 25.0)),
                                   contact=((200.0, 5.0), (600.0, 13.0), (2000.0, 40.0)),
                                   threshold=(2.0, 5.0, 10.0)),
    "peg-in-hole": ScheduleGrid(free=((2000.0, 40.0), (1200.0, 25.0)),
                                contact=((100.0, 3.0), (300.0, 7.0), (600.0, 13.0)),
                                threshold=(2.0, 5.0, 10.0)),
}
"""Default schedule grids per task: every ``free x contact x threshold``. Both stiffnesses are
cells of the task's constant grid (the stiff end for free space, the soft half for contact, and
on the strip the stiff end too), so a schedule can beat the best constant only by its switch.

The strip's contact values include the stiffness the strip succeeds at. Of its fixed
stiffnesses, the paper's high setting, (2000, 40), seats the tape at both offsets: 69 % at 0 mm
and 83 % at 1 mm of 100 test trials, against 77 % and 33 % for the middle one, (605, 13), and
11 % and 3 % for the low one (docs/results/2026-12-21-task-fidelity.md, Table I's
fixed-stiffness rows). On the earlier crowned strip every schedule that switched to 200 or 600
scored 0/20 on validation (docs/results/superseded/2026-12-17-paper-mode.md). A schedule whose
contact stiffness is its free one is a constant, and one stiffer in contact than in free space is
searched too: the strip wants stiffness where the tape is pressed in.

The thresholds start well above the F/T sensor's noise at rest (the schedule must not switch in
free space) and end at about the force the strip is pressed with (a switch later than that is a
switch after the contact's work is done)."""

TIE_ORDER: dict[str, tuple[str, ...]] = {
    "constant": ("K^p", "K^o"),
    "schedule": ("contact K^p", "contact K^o", "free K^p", "free K^o", "threshold"),
}
"""How each search breaks a tie of validation successes: the lowest of these, in this order
(:func:`grid_constant`, :func:`grid_schedule`; their keys are built from it)."""

_TIE_VALUES: dict[str, Callable[[Any], Sequence[float]]] = {
    "K^p": lambda s: s.K[:3], "K^o": lambda s: s.K[3:],
    "contact K^p": lambda s: s.contact[:3], "contact K^o": lambda s: s.contact[3:],
    "free K^p": lambda s: s.free[:3], "free K^o": lambda s: s.free[3:],
    "threshold": lambda s: (s.threshold,),
}
"""Each name of :data:`TIE_ORDER` -> the values of a candidate it compares (per axis)."""


def _tie_key(kind: str) -> Callable[[StiffnessSource], tuple[float, ...]]:
    """The ``kind`` search's tie key of a candidate: its values in :data:`TIE_ORDER`."""
    return lambda s: tuple(float(v) for name in TIE_ORDER[kind] for v in _TIE_VALUES[name](s))


def tie_rule(kind: str) -> str:
    """The tie rule of the ``kind`` search (``"constant"`` or ``"schedule"``), in words, from
    :data:`TIE_ORDER`: what the report states beside the grid."""
    return ("the most validation successes; of equals, the lowest "
            + ", then the lowest ".join(TIE_ORDER[kind]))


def grid_text(grid: ConstantGrid | ScheduleGrid | dict[str, Any]) -> str:
    """A grid's axes in words, as the report states them: ``K^p {200, 600} x K^o {5, 13}`` or
    ``free {(2000, 40), ...} x contact {...} x threshold {2, 5, 10} N``. ``grid`` is a grid of
    this module or one as a search records it (``"grid"``: axis name -> values)."""
    axes = grid._asdict() if isinstance(grid, tuple) else dict(grid)

    def value(v: Any) -> str:
        return f"{v:g}" if isinstance(v, int | float) else "(" + ", ".join(map(value, v)) + ")"

    names = {"kp": "K^p", "ko": "K^o", "free": "free (K^p, K^o)",
             "contact": "contact (K^p, K^o)"}
    unit = {"threshold": " N"}
    return " x ".join(f"{names.get(k, k)} {{{', '.join(value(v) for v in vs)}}}{unit.get(k, '')}"
                      for k, vs in axes.items())


def search_rules(search: dict[str, Any], task: str, kind: str) -> str:
    """``Grid: ...; chosen by ...``: the grid and the tie rule a ``kind`` search of ``task``
    recorded (:func:`grid_text`, :func:`tie_rule`); for a search saved before searches recorded
    them, this module's (the task's default grid, :data:`TIE_ORDER`)."""
    grid = search.get("grid") or (CONSTANT_GRIDS if kind == "constant" else
                                  SCHEDULE_GRIDS).get(task)
    where = grid_text(grid) if grid else "not recorded"
    return f"Grid: {where}; chosen by {search.get('tie_rule') or tie_rule(kind)}."


def validation_seed(seed: int) -> int:
    """The validation trials' seed of an experiment seeded ``seed`` (module docstring)."""
    return int(seed) + VALIDATION_SEED_OFFSET


def _validation(seed: int, explicit: int | None) -> int:
    """The validation seed to use: ``explicit`` if given, else :func:`validation_seed`; never the
    test seed ``seed`` nor SAC's training seed ``seed + 1``."""
    v = validation_seed(seed) if explicit is None else int(explicit)
    if v in (int(seed), int(seed) + 1):
        raise ValueError(f"validation seed {v} would reuse the test trials (seed {seed}) or SAC's "
                         f"training trials (seed {int(seed) + 1}); use another seed")
    return v


def evaluate(task: Task | str, dmp: ContactDMP, source: StiffnessSource, trials: Iterable[int],
             *, seed: int, workers: int | Executor = 1, **options: Any) -> dict[str, Any]:
    """Run ``source`` on trials ``trials`` of seed ``seed`` and count what happened.

    The test trials' numbers come from here (``seed`` is the experiment's, the caller's to
    choose); the searches call it on the validation seed. ``workers`` is a process count or an
    :class:`~contact_skills.runtime.executor.Executor`, as for ``run_trials``. ``options`` go to
    :func:`~contact_skills.runtime.run_trials` (``offset``, ``nominal``, ``wrench_cutoff``,
    ``on_result``...); records are not kept unless ``keep_records=True`` is passed, since a count
    needs none.

    Returns
    -------
    dict
        JSON-ready: ``label``, ``seed``, ``trials`` (indices), ``n``, ``successes``,
        ``success_rate``, ``failures`` (each :attr:`TrialResult.failure` kind with its count,
        most frequent first) and ``cpu_seconds`` (each trial's
        :attr:`~contact_skills.runtime.trials.TrialResult.cpu_seconds`, by trial: a saved
        search's cost is still known when a resumed run reuses it).
    """
    options.setdefault("keep_records", False)
    results = run_trials(get_task(task), dmp, source, trials, seed=seed, workers=workers,
                         **options)
    return _counts(source.label, seed, results)


def _counts(label: str, seed: int, results: Sequence[TrialResult]) -> dict[str, Any]:
    """:func:`evaluate`'s counts of ``results`` (sorted by trial)."""
    n, k = len(results), sum(r.success for r in results)
    failures = Counter(r.failure for r in results if not r.success)
    return {"label": label, "seed": int(seed), "trials": [r.trial for r in results],
            "n": n, "successes": int(k), "success_rate": k / n if n else float("nan"),
            "failures": dict(failures.most_common()),
            "cpu_seconds": [r.cpu_seconds for r in results]}


def _search(task: Task, dmp: ContactDMP, candidates: Sequence[StiffnessSource],
            params: Callable[[StiffnessSource], dict[str, Any]], kind: str,
            grid: dict[str, tuple], trials: Iterable[int], seed: int,
            explicit_validation: int | None, workers: int | Executor,
            options: dict[str, Any]) -> dict[str, Any]:
    """Evaluate every candidate (of ``grid``, axis name -> values) on the validation trials and
    pick the best (the searches' rule: most successes, a tie to the lowest :func:`_tie_key` of
    the ``kind`` search)."""
    vseed = _validation(seed, explicit_validation)
    if not candidates:
        raise ValueError("the grid is empty: every axis needs at least one value")
    indices = [int(i) for i in trials]
    for s in candidates:  # fail before any trial runs, not in a worker half-way through
        if not task.limits.contains(s.initial(task)):
            raise ValueError(f"{s.label} starts outside the gain limits of {task.name}")
    # every candidate's trials in one batch: with few validation trials a candidate alone
    # cannot keep the workers busy
    options = dict(options)
    on_result = options.pop("on_result", None)
    keep_records = options.pop("keep_records", False)
    runs = run_trial_sets([TrialSet(task, dmp, s, tuple(indices), vseed, options)
                           for s in candidates], workers=workers, keep_records=keep_records,
                          on_result=None if on_result is None else lambda _, r: on_result(r))
    cells = [{**_counts(s.label, vseed, rs), "params": params(s)}
             for s, rs in zip(candidates, runs, strict=True)]
    tie = _tie_key(kind)
    best = min(range(len(cells)), key=lambda i: (-cells[i]["successes"], tie(candidates[i])))
    return {"task": task.name, "test_seed": int(seed), "validation_seed": vseed,
            "trials": indices, "grid": grid, "tie_rule": tie_rule(kind), "cells": cells,
            "best": best, "source": candidates[best]}


def grid_constant(task: Task | str, dmp: ContactDMP, grid_kp: Sequence[float] | None = None,
                  grid_ko: Sequence[float] | None = None, *, trials: Iterable[int],
                  seed: int = 0, validation_seed: int | None = None, workers: int | Executor = 1,
                  **options: Any) -> dict[str, Any]:
    """The best constant ``(K^p, K^o)`` of a grid, chosen on validation trials.

    Every cell ``FixedStiffness((kp, ko))`` of ``grid_kp x grid_ko`` (default: the task's
    :data:`CONSTANT_GRIDS`) runs trials ``trials`` of the validation seed, which is ``seed +``
    :data:`VALIDATION_SEED_OFFSET` unless ``validation_seed`` says otherwise; ``seed`` is the
    experiment's (test) seed, named so that it can be kept out. ``options`` go to every run
    (:func:`evaluate`).

    The best cell has the most successes; of equally successful cells, the most compliant: the
    lower ``K^p``, then the lower ``K^o`` (:data:`TIE_ORDER`; each compared as its x, y, z values
    in turn, which a grid's cells share). The validation trials cannot separate a tie, and
    compliance is the safer side of one: it bounds the contact force that a position error the
    validation trials did not sample would produce, which is why the skill is run under
    admittance control at all.

    Returns
    -------
    dict
        ``task``, ``test_seed`` (``seed``), ``validation_seed`` (the trials' seed), ``trials``,
        ``grid`` (axis name -> the values searched: ``kp``, ``ko``), ``tie_rule``
        (:func:`tie_rule`, in words), ``cells`` (per candidate, in grid order: :func:`evaluate`'s
        counts and ``params``, the arguments that rebuild it: ``FixedStiffness(params["K"])``),
        ``best`` (the chosen cell's index) and ``source`` (the chosen
        :class:`~contact_skills.runtime.stiffness.StiffnessSource`, ready to run on the test
        trials). Everything but ``source`` is JSON-ready.

    Raises
    ------
    ValueError
        A validation seed equal to the test seed or SAC's training seed, a task without a default
        grid when an axis is not given, an empty grid, or a candidate outside the task's gain
        limits.
    """
    task = get_task(task)
    kp, ko = _axes(CONSTANT_GRIDS, task, (grid_kp, grid_ko))
    cells = [FixedStiffness((p, o)) for p, o in product(kp, ko)]
    return _search(task, dmp, cells, lambda s: {"K": s.K.tolist()}, "constant",
                   {"kp": kp, "ko": ko}, trials, seed, validation_seed, workers, options)


def grid_schedule(task: Task | str, dmp: ContactDMP,
                  grid_free: Sequence[Sequence[float]] | None = None,
                  grid_contact: Sequence[Sequence[float]] | None = None,
                  grid_threshold: Sequence[float] | None = None, *, trials: Iterable[int],
                  seed: int = 0, validation_seed: int | None = None, period: int = 1,
                  workers: int | Executor = 1, **options: Any) -> dict[str, Any]:
    """The best threshold schedule of a grid, chosen on validation trials.

    Every ``ThresholdSchedule(free, contact, threshold, period)`` of ``grid_free x grid_contact
    x grid_threshold`` (stiffness pairs or six values, N; default: the task's
    :data:`SCHEDULE_GRIDS`) runs the validation trials as in :func:`grid_constant`.

    The best cell has the most successes; of equally successful cells, the most compliant in
    contact (the lower contact ``K^p``, then ``K^o``), then in free space (``K^p``, then
    ``K^o``), then the lower threshold (the earlier switch): :data:`TIE_ORDER`, the tie rule of
    :func:`grid_constant` read first where the schedule meets the part. A tie between a schedule
    and its constant twin (``free`` = ``contact``) therefore goes to the schedule with the more
    compliant free space, and among the twin's thresholds to the lowest.

    Returns and raises as :func:`grid_constant` (``grid``: ``free``, ``contact``,
    ``threshold``); each cell's ``params`` rebuild it as ``ThresholdSchedule(**params)``.
    """
    task = get_task(task)
    axes = _axes(SCHEDULE_GRIDS, task, (grid_free, grid_contact, grid_threshold))
    cells = [ThresholdSchedule(f, c, t, period) for f, c, t in product(*axes)]
    return _search(task, dmp, cells, lambda s: s.params, "schedule",
                   dict(zip(ScheduleGrid._fields, axes, strict=True)), trials, seed,
                   validation_seed, workers, options)


def _axes(grids: dict[str, tuple], task: Task, given: tuple) -> tuple:
    """The axes to search: each one given, else the task's default (module constants)."""
    default = grids.get(task.name)
    if default is None and any(a is None for a in given):
        raise ValueError(f"no default grid for task {task.name!r}: pass every axis")
    return tuple(default[i] if a is None else tuple(a) for i, a in enumerate(given))
