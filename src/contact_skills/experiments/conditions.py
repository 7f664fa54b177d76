"""Conditions: the experimental groups every stage is made of, run (or reused) from the store.

A *condition* is one experimental group: a DMP, a trial seed, a stiffness source (fixed ``K``, a
threshold schedule or a policy checkpoint) and a base-frame offset. Its episodes carry the
condition's name in their metadata (``condition``, e.g. ``"middle|off1mm"``); trials ``0 .. n - 1``
of the condition are looked up by (name, DMP id, seed, policy id), and only the missing ones are run
and stored, each as it finishes: a finished condition is skipped, an interrupted one continues where
it stopped.

A stage hands the missing trials of all its conditions to the executor in one batch
(:func:`run_conditions`): a stage of many small conditions (the sensitivity sweep's one-trial
cells, the baseline searches' grid points) keeps every worker busy. The trials are run and their
results stored in one place, :func:`_run_and_store`.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass
from typing import Any

from contact_skills.experiments.knobs import apply_knob, knob
from contact_skills.experiments.settings import TRIALS, Progress, Settings, quiet
from contact_skills.runtime.executor import Executor
from contact_skills.storage.store import Store

__all__ = ["Condition", "condition_name", "run_condition", "run_conditions", "stiffness_label"]


def condition_name(method: str, offset_y: float, variant: str = "") -> str:
    """The stored name of a condition, e.g. ``"middle|off1mm"``, ``"K600,13|off0mm"``, or with a
    sensitivity variant ``"high|off0mm|clamp_gap=0.002"``."""
    name = f"{method}|off{1e3 * offset_y:g}mm"
    return f"{name}|{variant}" if variant else name


@dataclass(frozen=True)
class Condition:
    """One experimental group (module docstring). ``stiffness`` is the fixed ``K`` (6,), or the
    initial one of a policy's episodes; ``knob``/``value`` name a sensitivity variant
    (:data:`~contact_skills.experiments.knobs.KNOBS`)."""

    method: str
    task: str
    dmp_id: int
    stiffness: tuple[float, ...]
    offset_y: float = 0.0
    policy_id: int | None = None
    knob: str | None = None
    value: Any = None
    schedule: dict[str, Any] | None = None

    def source(self, store: Store):
        """The condition's stiffness source: its policy, its threshold schedule (``schedule``:
        :attr:`~contact_skills.runtime.schedule.ThresholdSchedule.params`; ``stiffness`` is then
        the free-space one) or the fixed ``stiffness``."""
        from contact_skills.runtime import stiffness_source

        if self.policy_id is not None:
            return stiffness_source({"kind": "policy",
                                     "checkpoint": store.get_checkpoint(self.policy_id)["path"]})
        if self.schedule is not None:
            return stiffness_source({"kind": "schedule", **self.schedule})
        return stiffness_source({"kind": "fixed", "K": list(self.stiffness)})

    @property
    def name(self) -> str:
        variant = "" if self.knob is None else f"{self.knob}={self.value!r}"
        return condition_name(self.method, self.offset_y, variant)


def stiffness_label(K) -> str:
    K = [float(k) for k in K]
    return f"K{K[0]:g},{K[3]:g}"


def _episodes(store: Store, cond: Condition, seed: int, n: int) -> dict[int, dict[str, Any]]:
    """The condition's stored episodes of trials ``0 .. n - 1`` by trial (the latest of each)."""
    rows = store.list_episodes(dmp_id=cond.dmp_id, seed=seed, policy_id=cond.policy_id)
    return {r["trial"]: r for r in rows
            if r["metadata"].get("condition") == cond.name and r["trial"] < n}


def _ending(row: dict[str, Any]) -> str:
    """How an episode ended, ``"<outcome>: <reason>"`` (the failure vocabulary's form)."""
    from contact_skills.runtime.trials import failure_label

    return failure_label(row["outcome"], row["reason"] or None, False)


def _failure(row: dict[str, Any]) -> str:
    from contact_skills.runtime.trials import failure_label

    return failure_label(row["outcome"], row["reason"] or None, False,
                         row["metadata"].get("verdict"))


def _setup(cond: Condition, settings: Settings):
    """The task and the trial options of a condition, with its knob's value applied."""
    from contact_skills.runtime import get_task

    options: dict[str, Any] = {"wrench_cutoff": settings.wrench_cutoff}
    if cond.knob is None:
        return get_task(cond.task), options
    return apply_knob(cond.task, knob(cond.knob), cond.value, options)


def _trials_label(cond: Condition, seed: int) -> str:
    """The progress label of a condition's trials: one per condition and trial set, since the
    display adds up a stage's conditions by label."""
    return (f"{TRIALS}{cond.task} {cond.method}, offset {1e3 * cond.offset_y:g} mm, DMP "
            f"{cond.dmp_id}" + ("" if cond.knob is None else f", {cond.knob}={cond.value!r}")
            + ("" if cond.policy_id is None else f", policy {cond.policy_id}")
            + ("" if seed == 0 else f", trial seed {seed}"))


@dataclass
class _Pending:
    """A condition of :func:`run_conditions` with trials to run: what each result is stored
    with, and how many of its trials are done."""

    cond: Condition
    label: str
    missing: list[int]
    task: Any
    options: dict[str, Any]
    done: int
    finished: float = 0.0


def run_condition(store: Store, cond: Condition, settings: Settings, *,
                  workers: int | Executor = 1, progress: Progress = quiet) -> dict[str, Any]:
    """Run (or reuse) trials ``0 .. settings.trials - 1`` of ``cond``; returns its summary
    (:func:`run_conditions` of one condition)."""
    return run_conditions(store, [cond], settings, workers=workers, progress=progress)[0]


def run_conditions(store: Store, conds: list[Condition], settings: Settings, *,
                   workers: int | Executor = 1, progress: Progress = quiet
                   ) -> list[dict[str, Any]]:
    """Run (or reuse) trials ``0 .. settings.trials - 1`` of every condition of ``conds``.

    The missing trials of all of them go to the executor in one batch
    (:func:`~contact_skills.runtime.trials.run_trial_sets`), so that a stage of many small
    conditions keeps every worker busy; each result is stored here as it arrives, so an
    interruption loses only the trials in flight. A condition listed twice runs once. Every
    condition's progress label is announced before the batch starts (the display knows the
    batch's total at once) and advances as its trials finish.

    Returns one summary per condition, in order: ``n``, ``successes``, ``success_rate``,
    ``failures`` (kind -> count), ``ran`` (trials run now), ``episode_ids`` and
    ``trial_successes`` by trial (trial ``i`` is alike in every condition: pairs), the
    condition's fields and ``seconds`` (wall time from the batch's start to the condition's last
    trial). A summary depends only on the condition and the stored episodes, never on what else
    was in the batch.
    """
    from contact_skills.runtime.executor import count_reused

    n, seed = settings.trials, settings.seed
    t0 = time.perf_counter()
    pending: dict[tuple[str, int, int | None], _Pending] = {}
    ran: dict[tuple[str, int, int | None], int] = {}
    for cond in conds:
        key = (cond.name, cond.dmp_id, cond.policy_id)  # what _episodes looks episodes up by
        if key in ran:
            continue
        have = _episodes(store, cond, seed, n)
        # what an earlier run spent on the trials reused here counts in this stage's CPU-seconds
        count_reused(workers, [r["metadata"].get("cpu_seconds") for r in have.values()])
        missing = [i for i in range(n) if i not in have]
        ran[key] = len(missing)
        label = _trials_label(cond, seed)
        progress(label, n - len(missing), n)
        if missing:
            task, options = _setup(cond, settings)
            if cond.policy_id is not None:
                options.pop("wrench_cutoff")  # a policy runs with its training run's settings
            pending[key] = _Pending(cond, label, missing, task, options, n - len(missing))
    _run_and_store(store, list(pending.values()), settings, t0, workers=workers,
                   progress=progress)
    out = []
    for cond in conds:
        key = (cond.name, cond.dmp_id, cond.policy_id)
        p = pending.get(key)
        # a repeat ran nothing of its own, as if it had been run after the first
        out.append(_summary(store, cond, settings, ran.pop(key, 0),
                            0.0 if p is None else p.finished))
    return out


def _run_and_store(store: Store, todo: list[_Pending], settings: Settings, t0: float, *,
                   workers: int | Executor, progress: Progress) -> None:
    """Run the missing trials of every condition of ``todo`` in one batch and store each result
    as it arrives, with its condition's context; each condition's ``done`` and ``finished``
    (seconds since ``t0``) advance, and its progress label with them."""
    from contact_skills.runtime.trials import TrialSet, run_trial_sets
    from contact_skills.storage.persistence import save

    n, seed = settings.trials, settings.seed
    dmps: dict[int, Any] = {}
    sets = [TrialSet(p.task, dmps.setdefault(p.cond.dmp_id, store.get_dmp(p.cond.dmp_id)),
                     p.cond.source(store), tuple(p.missing), seed,
                     {**p.options, "offset": (0.0, p.cond.offset_y, 0.0)},
                     dmp_id=p.cond.dmp_id, policy_id=p.cond.policy_id, condition=p.cond.name)
            for p in todo]

    def on_result(which: int, r) -> None:
        p = todo[which]
        # the spec goes with the episode: it is stored compact and can be regenerated at full
        # rate (contact_skills.storage.persistence.regenerate_record)
        save(store, r)
        p.done += 1
        p.finished = time.perf_counter() - t0
        progress(p.label, p.done, n)

    if sets:
        run_trial_sets(sets, workers=workers, on_result=on_result)


def _summary(store: Store, cond: Condition, settings: Settings, ran: int, seconds: float
             ) -> dict[str, Any]:
    """:func:`run_conditions`' summary of ``cond`` from its stored episodes."""
    rows = _episodes(store, cond, settings.seed, settings.trials)
    ordered = [rows[i] for i in sorted(rows)]
    successes = sum(r["success"] for r in ordered)
    failures = Counter(_failure(r) for r in ordered if not r["success"])
    # a success by the task's rule whose episode still ended early (with error_is_failure off,
    # the peg's depth rule counts an inserted peg whatever happened after): beside the rate
    not_completed = Counter(_ending(r) for r in ordered
                            if r["success"] and r["outcome"] != "finished")
    # robot errors, told apart by whether the task was already done when the robot stopped
    # (an episode stored before results carried task_done is neither)
    done = [r["metadata"].get("info", {}).get("task_done") for r in ordered
            if r["outcome"] == "error"]
    return {"condition": cond.name, "method": cond.method, "task": cond.task,
            "dmp_id": cond.dmp_id, "n_basis": int(store.dmp_info(cond.dmp_id)["n_basis"]),
            "stiffness": list(cond.stiffness), "offset_y": cond.offset_y,
            "policy_id": cond.policy_id, "seed": settings.seed, "n": len(ordered),
            "successes": int(successes),
            "success_rate": successes / len(ordered) if ordered else float("nan"),
            "failures": dict(failures.most_common()),
            "successes_not_completed": dict(not_completed.most_common()),
            "errors_before_task": done.count(False), "errors_after_task": done.count(True),
            "errors_task_unknown": len(done) - done.count(False) - done.count(True),
            "episode_ids": [r["id"] for r in ordered],
            "trial_successes": [bool(r["success"]) for r in ordered], "ran": ran,
            "seconds": seconds}
