"""The paper's experiments (Table I, Figs. 4-7) and more beyond it, as resumable stages on a store.

Stages (each returns a small JSON-ready dict; :func:`reproduce` runs them all)
-----------------------------------------------------------------------------
1. :func:`stage_dmps`: one simulated demonstration per task and teacher seed (``demo_seeds``,
   kept in the demonstration's ``meta``) and its DMPs: peg-in-hole with 100, 1,000 and 10,000
   basis functions, the strip with 500 (Sec. VI-B, VI-C). Reused from the store by (task, seed,
   basis count).
2. :func:`stage_peg_sweep`: the peg with each basis count at ``K^p = 600``, ``K^o = 13``, on every
   demonstration's DMP (:func:`run_row` pools them and reports their spread).
3. :func:`stage_strip_fixed`: the strip at the low, middle and high fixed stiffness, on the
   original base frame and shifted 1 mm along base ``+y`` (Sec. VI-C), on every demonstration.
4. :func:`stage_sac`: the paper's SAC trained on the first demonstration's strip DMP
   (:func:`contact_skills.rl.train.train`, 40,000 steps in full mode) once per training seed
   (``sac_seeds``, trials of that seed); each run's checkpoint chosen on validation trials
   (seed ``seed + 2``), then evaluated on the *same* trials as the fixed stiffnesses (seed
   ``seed``: held out from training and choice) on every demonstration's DMP, original and
   offset. Beyond the paper: SAC on peg-in-hole too (``sac_peg``), and training variants
   (``sac_variants``: shifted set-ups, the reward scaled to the termination rule, more
   observations), each evaluated beside the paper's SAC at every offset (the ablation).
5. :func:`stage_offset_sweep` (beyond the paper): success against the offset per method.
   :func:`stage_baselines` (issue 12): the best constant stiffness and the best threshold
   schedule, chosen on validation trials (seed ``seed + 2``), run on the test trials at every
   offset, so that SAC is judged against them and not only against the paper's three.
6. :func:`stage_auto_basis` (the paper's future work): the basis count chosen automatically, see
   its docstring; its success is reported next to the fixed counts.
7. :func:`stage_sensitivity` (issue 11): each declared knob
(:data:`contact_skills.experiments.knobs.KNOBS`)
   swept around its chosen value.

A *condition* is one experimental group: a DMP, a trial seed, a stiffness source (fixed ``K``, a
threshold schedule or a policy checkpoint) and a base-frame offset. Its episodes carry the
condition's name in their metadata (``condition``, e.g. ``"middle|off1mm"``); trials ``0 .. n - 1``
of the condition are looked up by (name, DMP id, seed, policy id), and only the missing ones are run
and stored, each as it finishes: a finished condition is skipped, an interrupted one continues where
it stopped, and an interrupted SAC run resumes from its last checkpoint.

A stage hands the missing trials of all its conditions to the executor in one batch
(:func:`run_conditions`), and records its missing demonstrations in parallel: a stage of many
small conditions (the sensitivity sweep's one-trial cells, the baseline searches' grid points)
keeps every worker busy. :func:`reproduce` meters the executor, so that each stage's
CPU-seconds (here and in the workers) are reported beside its wall time, with the time predicted
on ``N`` cores. It starts stage 4's trainings in a process of their own once the DMPs exist
(:class:`BackgroundTraining`; with a Ray executor, as Ray tasks on the cluster), runs the stages
that do not need them (2, 3, the baselines, 6, 7) beside them, and the SAC stage and the offset
sweep last.
"""

from __future__ import annotations

import contextlib
import json
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from contact_skills.control.filters import DEFAULT_WRENCH_CUTOFF
from contact_skills.core.provenance import provenance
from contact_skills.experiments.baselines import validation_seed
from contact_skills.experiments.knobs import (
    KNOBS,
    Knob,
    apply_knob,
    fit_options,
    knob,
    teacher_overrides,
)
from contact_skills.runtime.engines import make_executor
from contact_skills.runtime.executor import CpuUse, Executor, MeteredExecutor
from contact_skills.storage.store import Store

__all__ = ["KNOBS", "PAPER_SAC_VARIANT", "PEG", "SAC_VARIANTS", "STRIP", "Condition", "Knob",
           "SacVariant", "Settings", "condition_name", "reproduce",
           "run_condition", "run_row", "stage_auto_basis", "stage_dmps", "stage_offset_sweep",
           "stage_baselines", "stage_peg_sweep", "stage_sac", "stage_sensitivity",
           "stage_strip_fixed"]

PEG, STRIP = "peg-in-hole", "adhesive-strip"

Progress = Callable[[str, int, int], None]
"""``progress(label, done, total)``: called when a stage starts, as it advances and at its end."""

TRIALS = "trials: "
"""The prefix of a condition's progress label (:func:`run_condition`): its ``done`` and ``total``
count trials, so that a display can add up the trials of a stage."""

BACKGROUND = "in the background: "
"""The prefix of the progress labels of work that runs beside the stages
(:class:`BackgroundTraining`), so that a display keeps its bar across the stages' ends."""


@dataclass(frozen=True)
class SacVariant:
    """A way of training SAC: its method name in the tables and the
    :class:`~contact_skills.rl.env.ContactSkillEnv` settings it changes from the paper's
    (``env``: ``(name, value)`` pairs)."""

    method: str
    env: tuple[tuple[str, Any], ...] = ()

    def env_kwargs(self) -> dict[str, Any]:
        return dict(self.env)


PAPER_SAC_VARIANT = SacVariant("SAC")
"""The paper's training: no offset, the paper's reward and its 13 observations."""

SAC_VARIANTS = (
    SacVariant("SAC trained at 0-3 mm", (("offset_range", (0.0, 0.003)),)),
    SacVariant("SAC, reward scaled to termination", (("reward_scale", "termination"),)),
    SacVariant("SAC observing phase and errors", (("extra_observations", ("phase", "errors")),)),
    SacVariant("SAC rewarded for task success", (("completion", "task"),)),
)
"""The ablation's variants (issue 12, item 3), one option each: episodes shifted by a draw from
0-3 mm, the reward's ``e_term`` set to the task's termination rule
(:func:`~contact_skills.rl.reward.scaled_to_termination`), the reference phase and the state's
deviations from the reference appended to the observation, and the completion term ``kappa``
(eq. 31) paid only when the task succeeded (:data:`~contact_skills.rl.reward.COMPLETIONS`)."""


def _quiet(label: str, done: int, total: int) -> None:
    pass


@dataclass(frozen=True)
class Settings:
    """What :func:`reproduce` runs. ``Settings()`` is full mode (the paper's counts);
    :meth:`quick_mode` the reduced one.

    Attributes
    ----------
    trials
        Trials per condition and demonstration (paper: 100 per condition, one demonstration).
    seed
        Trial seed of every evaluated condition (trial ``i`` of every condition has the same
        variation); SAC trains on trials of its own seeds (``sac_seeds``).
    demo_seeds
        Seeds of the simulated teacher: every table row is run on the DMPs of each of these
        demonstrations and reported as the pooled rate with its spread across them.
    peg_basis, strip_basis
        Basis counts of the peg sweep (paper: 100, 1,000, 10,000) and of the strip (500).
    sac_steps
        SAC environment steps (paper: 40,000). SAC trains on the first demonstration's DMP
        (the strip's ``strip_basis``, the peg's first ``peg_basis`` count) and is evaluated on
        every demonstration's.
    sac_variants
        Beyond the paper: further ways of training (:class:`SacVariant`), each trained on
        ``sac_seeds`` and evaluated beside the paper's SAC at every offset: the ablation.
    sac_peg
        Beyond the paper: SAC (and its variants) on peg-in-hole too, evaluated at
        ``peg_offsets`` beside the peg's baselines.
    sac_seeds
        Training seeds of SAC: one run per seed, each with its own learner and its own draw of
        training trials (trials of that seed), so none may be ``seed`` (the test trials) or
        ``seed + 2`` (the validation trials). Every SAC row pools them and gives their spread.
    sweep_offsets
        Offsets (m, base ``+y``) of the offset sweep; 0 and 1 mm reuse the table's conditions.
    sweep_demos
        On how many of the demonstrations (the first ones) the offset sweep runs its offsets
        beyond the table's 0 and 1 mm; ``None``: all of them. One by default: the spread across
        demonstrations is the table's (its rows run on every one), and the sweep asks how each
        method degrades with the offset, which SAC's spread across training seeds and the
        fixed rows' trials answer on one demonstration (in full mode the other four tripled
        the sweep's trials and answered no further question).
    auto_grid, auto_margin
        Basis counts searched by the automatic choice and the fraction of the FCI limits allowed.
    wrench_cutoff
        The controller's wrench low-pass (Hz, ``None`` off).
    sensitivity_trials
        Trials per cell of the sensitivity sweep (on the first demonstration); 0 skips it.
    sensitivity_methods
        The methods the sensitivity sweep runs (``"100 basis"``... for the peg, ``"low"``,
        ``"middle"``, ``"high"`` for the strip); ``None``: all of the table's.
    sensitivity_knobs
        The knobs (:data:`~contact_skills.experiments.knobs.KNOBS` keys) the sensitivity sweep
        varies; ``None``: all of them.
    validation_trials
        Validation trials (seed ``seed + 2``, the first demonstration) per candidate of the
        baseline searches (:func:`stage_baselines`); 0 skips the stage.
    baseline_tasks
        The tasks whose best constant stiffness and threshold schedule are searched.
    peg_offsets
        Lateral offsets (m, base ``+y``) at which the peg's baselines run (the hole's clearance
        is 0.25 mm a side).
    baseline_demos
        On how many of the demonstrations (the first ones) the baselines run on the test
        trials; ``None``: all of them, like every other row.
    concurrent_trainings
        SAC trainings run at once (:class:`BackgroundTraining`), each in a process of its own.
        A training is one serial learner beside its environment's process, about one core, so
        1 (one after the other) leaves the other cores to the trial stages that run beside it
        on a small machine; on a machine with cores to spare, more shorten full mode, whose 30
        trainings otherwise run in series. With a Ray executor it is the number of trainings
        in flight on the cluster, each a task of :data:`TRAINING_CPUS` CPUs: as many as the
        cluster should give to trainings. The results are the same: a training draws only
        its own seeds.
    """

    quick: bool = False
    paper: bool = False
    trials: int = 100
    seed: int = 0
    demo_seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    peg_basis: tuple[int, ...] = (100, 1_000, 10_000)
    strip_basis: int = 500
    sac_steps: int = 40_000
    sac_seeds: tuple[int, ...] = (1, 11, 21)
    sac_variants: tuple[SacVariant, ...] = SAC_VARIANTS
    sac_peg: bool = True
    sweep_offsets: tuple[float, ...] = (0.0, 0.0005, 0.001, 0.002, 0.003)
    sweep_demos: int | None = 1
    auto_grid: tuple[int, ...] = (50, 100, 200, 500, 1_000, 2_000, 5_000, 10_000)
    auto_margin: float = 0.8
    wrench_cutoff: float | None = DEFAULT_WRENCH_CUTOFF
    sensitivity_trials: int = 20
    sensitivity_methods: tuple[str, ...] | None = None
    sensitivity_knobs: tuple[str, ...] | None = None
    validation_trials: int = 20
    baseline_tasks: tuple[str, ...] = ("adhesive-strip", "peg-in-hole")
    peg_offsets: tuple[float, ...] = (0.0, 0.0005, 0.001, 0.002)
    baseline_demos: int | None = None
    concurrent_trainings: int = 1

    @classmethod
    def quick_mode(cls, **overrides: Any) -> Settings:
        """Quick mode, a smoke run that fits CI's time on 2 cores: 1 trial per condition and
        demonstration (2 per table row over two teacher seeds), 1,000 SAC steps (about 7 strip
        episodes at the default 10 Hz policy, so the policy is barely trained) with one
        training seed, on the strip only and without the ablation's variants, offsets 0 and
        1 mm (the table's own), 1 trial per sensitivity cell on the peg's 100 basis functions
        and the strip's high stiffness (the paper's conditions that succeed, so that a knob
        that breaks one shows; each knob applies to one task or both), the baseline searches
        on the strip only with 1 validation trial per candidate and their test rows on the
        first demonstration (a smoke run: one trial cannot rank the candidates)."""
        base = cls(quick=True, trials=1, demo_seeds=(0, 1), sac_steps=1_000, sac_seeds=(1,),
                   sac_variants=(), sac_peg=False, sweep_offsets=(0.0, 0.001), sensitivity_trials=1,
                   sensitivity_methods=("100 basis", "high"),
                   validation_trials=1, baseline_tasks=("adhesive-strip",), baseline_demos=1)
        return replace(base, **overrides)

    @classmethod
    def paper_mode(cls, **overrides: Any) -> Settings:
        """The paper's own counts and nothing beyond: one demonstration per task, 100 trials
        per condition, one SAC training of 40,000 steps on the strip, no training variants, no
        peg SAC and no sensitivity sweep (the baselines, the offset sweep and the automatic
        basis count stay: they are small at these counts). Issue 15 times this mode against its
        2-hour target; full mode's extra work (5 demonstrations, 3 training seeds, variants,
        the sweep) is predicted from its CPU-seconds."""
        base = cls(paper=True, demo_seeds=(0,), sac_seeds=(1,), sac_variants=(), sac_peg=False,
                   sensitivity_trials=0)
        return replace(base, **overrides)

    @classmethod
    def of_mode(cls, quick: bool = False, paper: bool = False, **overrides: Any) -> Settings:
        """:meth:`quick_mode`, :meth:`paper_mode` or full mode, with ``overrides``."""
        if quick and paper:
            raise ValueError("choose one of quick and paper mode")
        make = cls.quick_mode if quick else cls.paper_mode if paper else cls
        return make(**overrides)

    def check_sac_seeds(self) -> None:
        """Raise ``ValueError`` unless ``sac_seeds`` are given, distinct, and neither the test
        trials' seed nor the validation trials' (a policy must not train on the trials it is
        judged on)."""
        reserved = {self.seed, validation_seed(self.seed)}
        seeds = list(self.sac_seeds)
        if not seeds or len(set(seeds)) != len(seeds) or reserved & set(seeds):
            raise ValueError(f"SAC's training seeds {seeds} must be given, distinct, and differ "
                             f"from the test and validation seeds {sorted(reserved)}")

    def __post_init__(self) -> None:
        for key in self.sensitivity_knobs or ():
            knob(key)  # ValueError naming the known knobs
        if self.concurrent_trainings < 1:
            raise ValueError(f"concurrent_trainings must be at least 1, got "
                             f"{self.concurrent_trainings}")

    @property
    def checkpoint_every(self) -> int:
        """SAC steps between checkpoints: 5,000 (8 per 40,000-step training, the points the
        checkpoint is chosen from), fewer for short runs so that an interrupted one loses at most
        a quarter."""
        return max(250, min(5_000, self.sac_steps // 4))


# --- store look-ups ------------------------------------------------------------------------------


def _demonstrations(store: Store, wanted: list[tuple[str, int, dict[str, Any] | None]],
                    workers: int | Executor, progress: Progress) -> list[int]:
    """The stored demonstration of each ``(task, teacher seed, teacher)`` of ``wanted`` (the
    arm's fields changed by ``teacher``, a knob of the sensitivity sweep; ``None``: the task's
    arm). The missing ones are recorded now, in parallel (each teacher is independent: its seed
    alone decides its demonstration), and stored in the order of ``wanted``, each as soon as
    those before it are, so that the ids are those of a serial run whatever the workers."""
    from contact_skills.runtime.engines import executor_for

    ids: list[int | None] = []
    keys: list[tuple[str, int, str]] = []
    jobs: list[tuple[int, str, int, Any]] = []
    first: dict[tuple[str, int, str], int] = {}  # a missing demonstration's first index
    for i, (task, seed, teacher) in enumerate(wanted):
        arm = None if not teacher else _teacher_arm(task, teacher)
        key = None if arm is None else json.loads(json.dumps(asdict(arm)))
        ids.append(store.find_demonstration(task, "simulated teacher", seed=seed, teacher=key))
        keys.append((task, int(seed), json.dumps(key, sort_keys=True)))
        if ids[-1] is None and keys[-1] not in first:
            first[keys[-1]] = i
            jobs.append((i, task, int(seed), arm))
    if jobs:
        label = f"{len(jobs)} demonstrations by the simulated teacher"
        progress(label, 0, len(jobs))
        order, recorded, stored = [job[0] for job in jobs], {}, 0
        with executor_for(workers) as executor:
            for i, demo in executor.imap_unordered(_record_demonstration, jobs):
                recorded[i] = demo
                while stored < len(order) and order[stored] in recorded:
                    ids[order[stored]] = store.add_demonstration(recorded.pop(order[stored]))
                    stored += 1
                progress(label, stored, len(jobs))
    return [int(ids[first[k]] if i is None else i)  # repeats too
            for i, k in zip(ids, keys, strict=True)]


def _record_demonstration(job: tuple[int, str, int, Any]) -> tuple[int, Any]:
    """An executor's job: ``(index, task, teacher seed, arm)`` -> ``(index, demonstration)``."""
    from contact_skills.tasks.demos import make_demonstration

    i, task, seed, arm = job
    return i, make_demonstration(task, seed, arm=arm)


def _teacher_arm(task: str, teacher: dict[str, Any]):
    from contact_skills.runtime import get_task

    return replace(get_task(task).teacher_arm, **teacher)


def _dmp(store: Store, demo_id: int, n_basis: int, progress: Progress,
         alpha_z: float = 1.0) -> tuple[int, bool]:
    """``(dmp id, fitted now)``; ``alpha_z``: the phase decay of a ``phase_end`` knob."""
    dmp_id = store.find_dmp(demo_id, n_basis, alpha_z)
    if dmp_id is not None:
        return dmp_id, False
    from contact_skills.dmp import ContactDMP

    progress(f"fitting {n_basis:,} basis functions", 0, 1)
    dmp_id = store.add_dmp(ContactDMP.fit(store.get_demonstration(demo_id), n_basis,
                                          alpha_z=alpha_z), demo_id)
    progress(f"fitting {n_basis:,} basis functions", 1, 1)
    return dmp_id, True


def _reproduction_errors(store: Store, dmp_id: int) -> dict[str, float]:
    """RMS errors of the DMP's rollout against its demonstration (the ``fit`` command's)."""
    from contact_skills.dmp.metrics import reproduction_errors

    demo = store.get_demonstration(store.dmp_info(dmp_id)["demo_id"])
    return reproduction_errors(store.get_dmp(dmp_id), demo)


# --- conditions ----------------------------------------------------------------------------------


def condition_name(method: str, offset_y: float, variant: str = "") -> str:
    """The stored name of a condition, e.g. ``"middle|off1mm"``, ``"K600,13|off0mm"``, or with a
    sensitivity variant ``"high|off0mm|clamp_gap=0.002"``."""
    name = f"{method}|off{1e3 * offset_y:g}mm"
    return f"{name}|{variant}" if variant else name


@dataclass(frozen=True)
class Condition:
    """One experimental group (module docstring). ``stiffness`` is the fixed ``K`` (6,), or the
    initial one of a policy's episodes; ``knob``/``value`` name a sensitivity variant
    (:data:`KNOBS`)."""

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
        from contact_skills.runtime import FixedStiffness, ThresholdSchedule

        if self.policy_id is not None:
            from contact_skills.rl.policy import PolicyStiffness

            return PolicyStiffness(store.get_checkpoint(self.policy_id)["path"])
        if self.schedule is not None:
            return ThresholdSchedule(**self.schedule)
        return FixedStiffness(self.stiffness)

    @property
    def name(self) -> str:
        variant = "" if self.knob is None else f"{self.knob}={self.value!r}"
        return condition_name(self.method, self.offset_y, variant)


def _label(K) -> str:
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
                  workers: int | Executor = 1, progress: Progress = _quiet) -> dict[str, Any]:
    """Run (or reuse) trials ``0 .. settings.trials - 1`` of ``cond``; returns its summary
    (:func:`run_conditions` of one condition)."""
    return run_conditions(store, [cond], settings, workers=workers, progress=progress)[0]


def run_conditions(store: Store, conds: list[Condition], settings: Settings, *,
                   workers: int | Executor = 1, progress: Progress = _quiet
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
    from contact_skills.runtime.trials import TrialSet, run_trial_sets
    from contact_skills.storage.persistence import store_result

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
    todo = list(pending.values())
    dmps: dict[int, Any] = {}
    sets = [TrialSet(p.task, dmps.setdefault(p.cond.dmp_id, store.get_dmp(p.cond.dmp_id)),
                     p.cond.source(store), tuple(p.missing), seed,
                     {**p.options, "offset": (0.0, p.cond.offset_y, 0.0)}) for p in todo]

    def on_result(which: int, r) -> None:
        p = todo[which]
        # the task and options go with the episode: it is stored compact and can be
        # regenerated at full rate (contact_skills.storage.persistence.regenerate_record)
        store_result(store, r, dmp_id=p.cond.dmp_id, task=p.task, stiffness=p.cond.stiffness,
                     offset=(0.0, p.cond.offset_y, 0.0), condition=p.cond.name,
                     policy_id=p.cond.policy_id, options=p.options, schedule=p.cond.schedule)
        p.done += 1
        p.finished = time.perf_counter() - t0
        progress(p.label, p.done, n)

    if sets:
        run_trial_sets(sets, workers=workers, on_result=on_result)
    out = []
    for cond in conds:
        key = (cond.name, cond.dmp_id, cond.policy_id)
        p = pending.get(key)
        # a repeat ran nothing of its own, as if it had been run after the first
        out.append(_summary(store, cond, settings, ran.pop(key, 0),
                            0.0 if p is None else p.finished))
    return out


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


# --- stages --------------------------------------------------------------------------------------


def _aggregate(summaries: list[dict[str, Any]], seeds: list[int]) -> dict[str, Any]:
    """One table row from its conditions on each demonstration: the pooled counts (trials of all
    demonstrations together) with the first condition's fields, and ``per_demo`` (each
    demonstration's seed, DMP, counts and rate) with the spread of the rates across them
    (``rate_mean``, ``rate_sd``, ``rate_min``, ``rate_max``)."""
    first = summaries[0]
    n = sum(r["n"] for r in summaries)
    k = sum(r["successes"] for r in summaries)
    failures: Counter[str] = Counter()
    errors_when_done: Counter[str] = Counter()
    for r in summaries:
        failures.update(r["failures"])
        errors_when_done.update(r["successes_not_completed"])
    rates = np.array([r["success_rate"] for r in summaries], dtype=float)
    return {**first, "n": n, "successes": k, "success_rate": k / n if n else float("nan"),
            "failures": dict(failures.most_common()),
            "successes_not_completed": dict(errors_when_done.most_common()),
            "errors_before_task": sum(r.get("errors_before_task", 0) for r in summaries),
            "errors_after_task": sum(r.get("errors_after_task", 0) for r in summaries),
            "errors_task_unknown": sum(r.get("errors_task_unknown", 0) for r in summaries),
            "episode_ids": [i for r in summaries for i in r["episode_ids"]],
            "trial_successes": [k for r in summaries for k in r["trial_successes"]],
            "ran": sum(r["ran"] for r in summaries),
            "seconds": max(r["seconds"] for r in summaries),
            "per_demo": [{"demo_seed": seed, "dmp_id": r["dmp_id"], "n": r["n"],
                          "successes": r["successes"], "success_rate": r["success_rate"],
                          "episode_ids": r["episode_ids"]}
                         for seed, r in zip(seeds, summaries, strict=True)],
            "rate_mean": float(rates.mean()), "rate_sd": float(rates.std(ddof=1))
            if len(rates) > 1 else 0.0, "rate_min": float(rates.min()),
            "rate_max": float(rates.max())}


_Row = tuple[list[Condition], Callable[[list[dict[str, Any]]], dict[str, Any]]]
"""A row of a stage's table before it runs: its conditions and what makes the row of their
summaries (:func:`_run_rows`)."""


def _table_row(conds: list[Condition], seeds: list[int]) -> _Row:
    """A table row of ``conds[i]``, the same method on demonstration ``seeds[i]``'s DMP,
    :func:`_aggregate`-d."""
    return conds, lambda summaries: _aggregate(summaries, seeds)


def _run_rows(store: Store, rows: list[_Row], settings: Settings, *,
              workers: int | Executor = 1, progress: Progress = _quiet) -> list[dict[str, Any]]:
    """Every row's conditions in one :func:`run_conditions` batch, then each row made of its
    own summaries."""
    summaries = run_conditions(store, [c for conds, _ in rows for c in conds], settings,
                               workers=workers, progress=progress)
    out, start = [], 0
    for conds, make in rows:
        out.append(make(summaries[start:start + len(conds)]))
        start += len(conds)
    return out


def run_row(store: Store, conds: list[Condition], seeds: list[int], settings: Settings, *,
            workers: int | Executor = 1, progress: Progress = _quiet) -> dict[str, Any]:
    """A table row: ``conds[i]`` (the same method on demonstration ``seeds[i]``'s DMP) run by
    :func:`run_conditions` in one batch, then :func:`_aggregate`-d."""
    return _run_rows(store, [_table_row(conds, seeds)], settings, workers=workers,
                     progress=progress)[0]


def stage_dmps(store: Store, settings: Settings, progress: Progress = _quiet, *,
               workers: int | Executor = 1) -> dict[str, Any]:
    """Stage 1: demonstrations and DMPs (module docstring), with each DMP's reproduction errors.
    The demonstrations are recorded in parallel on ``workers`` (:func:`_demonstrations`), the
    DMPs fitted here in order (a fit takes a fraction of a second; the ids are a serial run's).

    ``out[task]["demos"]`` lists every teacher seed's demonstration and DMPs; ``demo_id`` and
    ``dmps`` at the top are the first seed's (the figures use it)."""
    tasks = ((PEG, settings.peg_basis), (STRIP, (settings.strip_basis,)))
    demo_ids = iter(_demonstrations(store, [(task, seed, None) for task, _ in tasks
                                            for seed in settings.demo_seeds], workers, progress))
    out: dict[str, Any] = {}
    for task, counts in tasks:
        demos = []
        for seed in settings.demo_seeds:
            demo_id = next(demo_ids)
            dmps = {}
            for n in counts:
                dmp_id, _ = _dmp(store, demo_id, n, progress)
                dmps[str(n)] = {"dmp_id": dmp_id, **_reproduction_errors(store, dmp_id)}
            demos.append({"demo_id": demo_id, "seed": seed, "dmps": dmps})
        out[task] = {**demos[0], "demos": demos}
    return out


def _dmp_ids(dmps: dict[str, Any], task: str, n_basis: int) -> list[int]:
    """The DMP with ``n_basis`` of every demonstration of ``task``, in teacher-seed order."""
    return [d["dmps"][str(n_basis)]["dmp_id"] for d in dmps[task]["demos"]]


def _seeds(dmps: dict[str, Any], task: str) -> list[int]:
    return [d["seed"] for d in dmps[task]["demos"]]


def stage_peg_sweep(store: Store, dmps: dict[str, Any], settings: Settings, *, workers: int = 1,
                    progress: Progress = _quiet) -> list[dict[str, Any]]:
    """Stage 2: the peg with each basis count at the paper's ``K^p = 600``, ``K^o = 13``, on
    every demonstration."""
    from contact_skills.tasks import peg_in_hole

    K = tuple(peg_in_hole.STIFFNESS)
    rows = [_table_row([Condition(_label(K), PEG, i, K) for i in _dmp_ids(dmps, PEG, n)],
                       _seeds(dmps, PEG)) for n in settings.peg_basis]
    return _run_rows(store, rows, settings, workers=workers, progress=progress)


_STRIP_METHODS = ("low", "middle", "high")
TABLE_OFFSETS = (0.0, 0.001)
"""The offsets (m, base ``+y``) of Table I's strip rows: the original and the paper's 1 mm."""


def _demos_at(settings: Settings, offset_y: float, demos: int | None = None) -> int | None:
    """On how many of the first demonstrations a row at ``offset_y`` runs: every one (``None``)
    at :data:`TABLE_OFFSETS`, the first ``sweep_demos`` beyond them; at most ``demos``."""
    counts = [n for n in (demos, None if offset_y in TABLE_OFFSETS else settings.sweep_demos)
              if n is not None]
    return min(counts) if counts else None


def _strip_stiffness(method: str) -> tuple[float, ...]:
    from contact_skills.tasks import adhesive_strip as S

    return tuple({"low": S.LOW, "middle": S.MIDDLE, "high": S.HIGH}[method])


def _fixed_strip_rows(dmps: dict[str, Any], settings: Settings, offset_y: float,
                      demos: int | None = None) -> list[_Row]:
    """The paper's three fixed strip stiffnesses at ``offset_y``, on every demonstration (the
    first ``demos`` if given)."""
    ids = _dmp_ids(dmps, STRIP, settings.strip_basis)[:demos]
    seeds = _seeds(dmps, STRIP)[:demos]
    return [_table_row([Condition(m, STRIP, i, _strip_stiffness(m), offset_y) for i in ids],
                       seeds) for m in _STRIP_METHODS]


def stage_strip_fixed(store: Store, dmps: dict[str, Any], settings: Settings, *,
                      workers: int = 1, progress: Progress = _quiet) -> list[dict[str, Any]]:
    """Stage 3: the strip at the paper's fixed stiffnesses, original and 1 mm offset, on every
    demonstration."""
    rows = [r for off in TABLE_OFFSETS for r in _fixed_strip_rows(dmps, settings, off)]
    return _run_rows(store, rows, settings, workers=workers, progress=progress)


def _learning_basis(settings: Settings, task: str) -> int:
    """The basis count SAC and the baselines run on: the strip's ``strip_basis``, the peg's
    first ``peg_basis`` count."""
    return settings.strip_basis if task == STRIP else settings.peg_basis[0]


def _sac_dmp(dmps: dict[str, Any], settings: Settings, task: str) -> int:
    """The DMP SAC trains on: the first demonstration's, with :func:`_learning_basis`."""
    return dmps[task]["dmps"][str(_learning_basis(settings, task))]["dmp_id"]


def _sac_env(settings: Settings, variant: SacVariant = PAPER_SAC_VARIANT) -> dict[str, Any]:
    """The environment settings of a run as :func:`~contact_skills.rl.train.train` stores them
    (JSON: tuples become lists): its defaults, with this run's wrench low-pass, no offset and
    the variant's changes."""
    from contact_skills.rl.env import DEFAULT_POLICY_PERIOD

    env = {"policy_period": DEFAULT_POLICY_PERIOD, "rate_limit": "cycle",
           "wrench_cutoff": settings.wrench_cutoff, "offset": [0.0, 0.0, 0.0],
           **variant.env_kwargs()}
    return json.loads(json.dumps(env))


def _find_run(store: Store, task: str, dmp_id: int, settings: Settings, seed: int,
              variant: SacVariant = PAPER_SAC_VARIANT) -> dict[str, Any] | None:
    """The latest stored SAC run of ``task``, training seed ``seed`` and exactly these settings
    (paper's SAC, the variant's environment) whose run directory still exists."""
    for run in reversed(store.list_training_runs()):
        c = run["config"]
        if (c.get("task") == task and c.get("dmp_id") == dmp_id
                and c.get("steps") == settings.sac_steps and c.get("seed") == seed
                and c.get("env") == _sac_env(settings, variant) and not c.get("sac")
                and (Path(c["run_dir"]) / "dmp.npz").exists()):
            return run
    return None


def _sac_row(dmps: dict[str, Any], settings: Settings, sac: dict[str, Any], offset_y: float,
             method: str = "SAC", task: str = STRIP, demos: int | None = None) -> _Row:
    """The row (its conditions and how to make it, for :func:`_run_rows`) of the policies of
    every training seed (``sac["runs"]``, each its chosen checkpoint) on every demonstration's
    DMP of ``task`` (the first ``demos`` if given) at ``offset_y``: one row pooling them, with
    ``per_train_seed`` (each seed's counts over the demonstrations) and the spread of its
    rates."""
    from contact_skills.runtime import get_task

    ids = _dmp_ids(dmps, task, _learning_basis(settings, task))[:demos]
    seeds = _seeds(dmps, task)[:demos]
    K0 = tuple(float(k) for k in get_task(task).stiffness)
    conds = [Condition(method, task, i, K0, offset_y, policy_id=int(run["checkpoint_id"]))
             for run in sac["runs"] for i in ids]

    def make(summaries: list[dict[str, Any]]) -> dict[str, Any]:
        row = _aggregate(summaries, seeds * len(sac["runs"]))
        per_seed = []
        for j, run in enumerate(sac["runs"]):
            mine = summaries[j * len(ids):(j + 1) * len(ids)]
            n, k = sum(r["n"] for r in mine), sum(r["successes"] for r in mine)
            per_seed.append({"train_seed": run["train_seed"],
                             "checkpoint_id": run["checkpoint_id"], "n": n, "successes": k,
                             "success_rate": k / n if n else float("nan")})
        rates = np.array([r["success_rate"] for r in per_seed], dtype=float)
        return {**row, "per_train_seed": per_seed,
                "train_rate_sd": float(rates.std(ddof=1)) if len(rates) > 1 else 0.0,
                "train_rate_min": float(rates.min()), "train_rate_max": float(rates.max())}

    return conds, make


def _sac_task(store: Store, dmps: dict[str, Any], settings: Settings, task: str,
              run_root: Path, **kw: Any) -> dict[str, Any]:
    """The paper's SAC and every variant of ``sac_variants`` on ``task``, one run per training
    seed each (:func:`_sac_run`)."""
    runs = [_sac_run(store, dmps, settings, task, seed, run_root, **kw)
            for seed in settings.sac_seeds]
    return {**runs[0], "task": task, "runs": runs, "variants": [
        {"method": v.method, "env": v.env_kwargs(),
         "runs": [_sac_run(store, dmps, settings, task, seed, run_root, variant=v, **kw)
                  for seed in settings.sac_seeds]} for v in settings.sac_variants]}


def stage_sac(store: Store, dmps: dict[str, Any], settings: Settings, run_root: Path, *,
              workers: int = 1, progress: Progress = _quiet) -> dict[str, Any]:
    """Stage 4: train the paper's SAC on the first demonstration's strip DMP, once per training
    seed of ``sac_seeds`` (or resume / reuse the stored runs), choose each run's checkpoint on
    validation trials (:func:`_choose_checkpoint`), then evaluate those on the fixed
    stiffnesses' trials of every demonstration's DMP, original and 1 mm offset. The first
    seed's run is also given at the top level (``run_id``, ``checkpoint_id``...: the figures
    draw from it); ``runs`` lists every seed's, ``variants`` the runs of every variant of
    ``sac_variants`` (beyond the paper; evaluated in the offset sweep). With ``sac_peg`` the
    same on peg-in-hole under ``"peg"``, evaluated at ``peg_offsets`` (``"peg"["evaluations"]``,
    the variants' rows in ``"peg"["variant_rows"]``; beyond 0 and 1 mm on the first
    ``sweep_demos`` demonstrations, :func:`_demos_at`)."""
    settings.check_sac_seeds()
    kw = {"workers": workers, "progress": progress}
    sac = _sac_task(store, dmps, settings, STRIP, run_root, **kw)
    sac["evaluations"] = _run_rows(store, [_sac_row(dmps, settings, sac, off)
                                           for off in TABLE_OFFSETS], settings, **kw)
    if settings.sac_peg:
        peg = _sac_task(store, dmps, settings, PEG, run_root, **kw)
        peg["evaluations"] = _run_rows(
            store, [_sac_row(dmps, settings, peg, off, task=PEG, demos=_demos_at(settings, off))
                    for off in settings.peg_offsets], settings, **kw)
        peg["variant_rows"] = _run_rows(
            store, [_sac_row(dmps, settings, v, off, method=v["method"], task=PEG,
                             demos=_demos_at(settings, off))
                    for v in peg["variants"] for off in settings.peg_offsets], settings, **kw)
        sac["peg"] = peg
    return sac


def _sac_run(store: Store, dmps: dict[str, Any], settings: Settings, task: str, seed: int,
             run_root: Path, *, variant: SacVariant = PAPER_SAC_VARIANT,
             workers: int = 1, progress: Progress = _quiet) -> dict[str, Any]:
    """One training seed's run of :func:`stage_sac` on ``task`` (of ``variant``): trained (or
    resumed, or reused) and its checkpoint chosen on validation trials."""
    run_id = _trained_run(store, dmps, settings, task, seed, run_root, variant=variant,
                          progress=progress)
    curve = store.learning_curve(run_id)
    checkpoint, validation = _choose_checkpoint(store, dmps, settings, task, run_id,
                                                workers=workers, progress=progress)
    return {"run_id": run_id, "checkpoint_id": checkpoint["id"],
            "steps": int(checkpoint["step"]), "validation": validation,
            "validation_seed": validation_seed(settings.seed), "episodes": len(curve["step"]),
            "train_seed": seed, "train_demo_seed": _seeds(dmps, task)[0]}


@dataclass(frozen=True)
class _Plan:
    """A training :func:`_trained_run` has to run: its progress label and step total, the
    stored run it resumes (``None``: a new one), its run directory, its store DMP id and, for a
    new run, :func:`~contact_skills.rl.train.train`'s settings; ``start``: the step it starts
    at."""

    label: str
    total: int
    run: dict[str, Any] | None
    run_dir: Path
    dmp_id: int
    kwargs: dict[str, Any]
    start: int


def _plan(store: Store, dmps: dict[str, Any], settings: Settings, task: str, seed: int,
          run_root: Path, variant: SacVariant = PAPER_SAC_VARIANT) -> int | _Plan:
    """The id of the store's finished run of ``task``, ``seed`` and ``variant``, or the
    :class:`_Plan` of the training that finishes it (a resume) or trains it (a new run)."""
    dmp_id = _sac_dmp(dmps, settings, task)
    run = _find_run(store, task, dmp_id, settings, seed, variant)
    total = settings.sac_steps
    checkpoint = None if run is None else store.latest_checkpoint(run["id"])
    if not (checkpoint is None or checkpoint["step"] < total or run["status"] != "finished"):
        return run["id"]
    if run is None:
        tag = "".join(f"-{c}" for c in variant.method.lower().replace(",", "").split()[1:])
        short = "strip" if task == STRIP else "peg"
        run_dir = run_root.resolve() / f"sac-{short}-dmp{dmp_id}-seed{seed}-{total}steps{tag}"
    else:
        run_dir = Path(run["config"]["run_dir"])
    kwargs = {"task": task, "steps": total, "seed": seed,
              "checkpoint_every": settings.checkpoint_every,
              "env_kwargs": {"wrench_cutoff": settings.wrench_cutoff, **variant.env_kwargs()}}
    return _Plan(label=f"{variant.method} training on {task}, seed {seed} (env steps)",
                 total=total, run=run, run_dir=run_dir, dmp_id=dmp_id, kwargs=kwargs,
                 start=0 if checkpoint is None else int(checkpoint["step"]))


def _trained_run(store: Store, dmps: dict[str, Any], settings: Settings, task: str, seed: int,
                 run_root: Path, *, variant: SacVariant = PAPER_SAC_VARIANT,
                 progress: Progress = _quiet) -> int:
    """The id of the finished training run of ``task``, ``seed`` and ``variant``: the store's,
    resumed to its end if it was interrupted, or trained now (in this process)."""
    from contact_skills.rl.train import train

    plan = _plan(store, dmps, settings, task, seed, run_root, variant)
    if isinstance(plan, int):
        return plan

    def on_train(info: dict[str, Any]) -> None:
        progress(plan.label, min(int(info.get("step", 0)), plan.total), plan.total)

    progress(plan.label, plan.start, plan.total)
    if plan.run is None:
        info = train(dmp=plan.dmp_id, run_dir=plan.run_dir, store=store, progress=on_train,
                     **plan.kwargs)
    else:
        info = train(store=store, run_id=plan.run["id"], progress=on_train)
    progress(plan.label, plan.total, plan.total)
    return info.run_id


TRAINING_CPUS = 1
"""CPUs a SAC training reserves as a Ray task: its learner and its environment's process take
turns more than they overlap, about one core in all (:attr:`Settings.concurrent_trainings`;
``contact-skills study cost`` measures a training's CPU-seconds per step). Ray reserves, it
does not confine: a training that used more would only share its node's cores with the task
beside it."""


@dataclass(frozen=True)
class _RayTraining:
    """One training as a Ray task (:func:`_train_on_node`): ``files``, the run directory it
    resumes (relative path to contents: its config, DMP and last complete checkpoint), or none
    and ``kwargs``, :func:`~contact_skills.rl.train.train`'s settings of a new run with its DMP
    as an object (the node has no store)."""

    index: int
    files: dict[str, bytes]
    kwargs: dict[str, Any]


@dataclass(frozen=True)
class _RayTrained:
    """What :func:`_train_on_node` hands back: the files the training wrote or changed, its
    CPU-seconds (learner and environment processes) and the host it ran on."""

    index: int
    files: dict[str, bytes]
    cpu_seconds: float
    host: str


def _train_on_node(job: _RayTraining) -> _RayTrained:
    """A Ray task's body: the training in a temporary directory of the node that runs it,
    without a store (module docstring of :class:`BackgroundTraining`), its files returned."""
    import socket
    import tempfile

    from contact_skills.rl.train import train
    from contact_skills.runtime.executor import process_tree_cpu_seconds

    cpu = process_tree_cpu_seconds()
    with tempfile.TemporaryDirectory(prefix="contact-skills-sac-") as tmp:
        run_dir = Path(tmp) / "run"
        for name, data in job.files.items():
            (run_dir / name).parent.mkdir(parents=True, exist_ok=True)
            (run_dir / name).write_bytes(data)
        train(run_dir=run_dir, **({} if job.files else job.kwargs))
        out = {}
        for path in sorted(run_dir.rglob("*")):
            name = path.relative_to(run_dir).as_posix()
            if path.is_file() and (data := path.read_bytes()) != job.files.get(name):
                out[name] = data
    return _RayTrained(job.index, out, process_tree_cpu_seconds() - cpu, socket.gethostname())


def _ray_job(store: Store, plan: _Plan, index: int) -> _RayTraining:
    """The Ray task of ``plan``: a new run's settings, or the files of the run it resumes."""
    if plan.run is None:
        return _RayTraining(index, {}, {**plan.kwargs, "dmp": store.get_dmp(plan.dmp_id)})
    names = ["config.json", "dmp.npz"]
    latest = store.latest_checkpoint(plan.run["id"])
    if latest is not None:
        manifest = Path(latest["path"]).with_suffix(".json")
        kept = json.loads(manifest.read_text())
        names += [f"checkpoints/{n}" for n in (manifest.name, kept["model"],
                                               kept["replay_buffer"])]
    return _RayTraining(index, {n: (plan.run_dir / n).read_bytes() for n in names}, {})


def _store_ray_training(store: Store, plan: _Plan, done: _RayTrained) -> int:
    """Keep a training a Ray task finished as :func:`~contact_skills.rl.train.train` keeps one
    with a store: its files in its run directory, then in one transaction the run (a new one
    registered), every new checkpoint with its learning-curve rows, its step count, status
    ``finished`` and CPU-seconds; the run's ``config.json`` last (a new run's names its id).
    Returns the run's id."""
    from contact_skills.storage.persistence import atomic_write, write_text

    def put(name: str, data: bytes) -> None:
        atomic_write(plan.run_dir / name, lambda p: p.write_bytes(data))

    for name, data in done.files.items():
        if name != "config.json":
            put(name, data)
    manifests = sorted((m["step"], m) for name, data in done.files.items()
                       if name.startswith("checkpoints/model_") and name.endswith(".json")
                       for m in [json.loads(data)])
    with store.transaction():
        if plan.run is None:
            config = {**json.loads(done.files["config.json"]), "run_dir": str(plan.run_dir),
                      "dmp_id": plan.dmp_id}
            run_id = store.add_training_run(task=config["task"], dmp_id=plan.dmp_id,
                                            config=config)
            config["run_id"] = run_id
            store.update_training_run(run_id, config=config)
            last = 0
        else:
            config, run_id = None, plan.run["id"]
            latest = store.latest_checkpoint(run_id)
            last = 0 if latest is None else int(latest["step"])
        for step, manifest in manifests:
            store.add_learning_curve_rows(run_id, [r for r in manifest["curve"]
                                                   if r["step"] > last])
            store.add_checkpoint(run_id, step, plan.run_dir / "checkpoints" / manifest["model"])
            last = step
        store.update_training_run(run_id, status="finished", steps=last)
        store.add_training_cpu(run_id, done.cpu_seconds)
    if config is not None:
        write_text(plan.run_dir / "config.json", json.dumps(config, indent=1))
    if manifests:  # the last checkpoint's replay buffer is the one a run keeps
        keep = manifests[-1][1]["replay_buffer"]
        for old in (plan.run_dir / "checkpoints").glob("replay_*.pkl"):
            if old.name != keep:
                old.unlink()
    return run_id


def _sac_trainings(settings: Settings) -> list[tuple[str, int, SacVariant]]:
    """Every ``(task, training seed, variant)`` :func:`stage_sac` trains, in its order."""
    tasks = [STRIP, PEG] if settings.sac_peg else [STRIP]
    return [(task, seed, variant) for task in tasks
            for variant in (PAPER_SAC_VARIANT, *settings.sac_variants)
            for seed in settings.sac_seeds]


@dataclass(frozen=True)
class _Training:
    """One training of :func:`_train_all`, as a job: the store by path (a job opens its own
    connection, in whichever process runs it) and the queue its progress goes to."""

    db: str
    dmps: dict[str, Any]
    settings: Settings
    run_root: str
    task: str
    seed: int
    variant: SacVariant
    progress: Any  # a queue (a manager's proxy, so that a job in another process can put)

    def run(self) -> None:
        def progress(label: str, done: int, total: int) -> None:
            self.progress.put((label, done, total))

        with Store(self.db) as store:
            _trained_run(store, self.dmps, self.settings, self.task, self.seed,
                         Path(self.run_root), variant=self.variant, progress=progress)


def _train_all(db: str, dmps: dict[str, Any], settings: Settings, run_root: str,
               pipe: Any) -> None:
    """Process target of :class:`BackgroundTraining`: every training of
    :func:`_sac_trainings` to its end, ``settings.concurrent_trainings`` at a time (each in a
    process of its own; one: in this process, one after the other), each in a store connection
    of its own. A thread passes their progress on as ``("progress", (label, done, total))`` on
    the pipe; at the end it sends ``("ok", (CPU-seconds, reused))`` or ``("error",
    traceback)``: ``reused`` holds, per training whose run the store had already, the
    CPU-seconds stored with it (``None``: trained before they were kept)."""
    import signal
    import threading
    import traceback
    from multiprocessing.managers import SyncManager

    from contact_skills.runtime.executor import default_sigterm, process_tree_cpu_seconds

    def interrupt(*_: object) -> None:
        raise KeyboardInterrupt

    # BackgroundTraining.close terminates this process: leave through the executor's exit, which
    # ends the trainings' processes, instead of dying with them still training (the processes
    # started here take the default back, so that they end when they are terminated)
    signal.signal(signal.SIGTERM, interrupt)
    lock = threading.Lock()

    def send(message: tuple[str, Any]) -> None:
        with lock:  # a connection is not safe for two threads sending at once
            pipe.send(message)

    def relay(queue: Any) -> None:
        while (item := queue.get()) is not None:
            send(("progress", item))

    try:
        manager = SyncManager()
        manager.start(default_sigterm)
        with manager:
            queue = manager.Queue()
            jobs = [_Training(db, dmps, settings, run_root, task, seed, variant, queue)
                    for task, seed, variant in _sac_trainings(settings)]
            with Store(db) as store:
                found = [_find_run(store, j.task, _sac_dmp(dmps, settings, j.task), settings,
                                   j.seed, j.variant) for j in jobs]
            reused = [run["cpu_seconds"] for run in found if run is not None]
            relaying = threading.Thread(target=relay, args=(queue,), daemon=True,
                                        name="sac-training-progress")
            relaying.start()
            try:
                with make_executor(settings.concurrent_trainings) as engine:
                    for _ in engine.imap_unordered(_Training.run, jobs):
                        pass
            finally:
                queue.put(None)
                relaying.join(10)
        send(("ok", (process_tree_cpu_seconds(), reused)))
    except KeyboardInterrupt:
        send(("error", "interrupted"))
    except BaseException:
        send(("error", traceback.format_exc()))


class BackgroundTraining:
    """:func:`stage_sac`'s trainings, started in a process of their own as soon as the DMPs
    exist, so that they run beside the stages that do not need them (every stage but the SAC
    stage and the offset sweep) instead of after them: a training is one serial learner, which
    otherwise left the other cores idle for its whole length (issue 15). They write to the
    store as any training does (SQLite in WAL mode); :func:`stage_sac` then finds them finished
    and only chooses and evaluates the checkpoints. ``settings.concurrent_trainings`` of them
    run at once, each in a process of its own. Results are those of the serial order: a
    training draws only its own seeds.

    On Ray (``executor`` a :class:`~contact_skills.runtime.ray_executor.RayExecutor`) every
    training is a Ray task instead (:data:`TRAINING_CPUS` CPUs, ``concurrent_trainings`` in
    flight), placed by the cluster's scheduler on any node, driven by a thread of this process.
    A task trains in a temporary directory of its node without a store and returns the files it
    wrote; this process, which alone opens the store, writes them into the run's directory and
    the run, its checkpoints and learning curve into the store as a training with a store would
    (:func:`_store_ray_training`): so the nodes need no shared file system for the store (SQLite
    must not be shared over a network file system), and the learning curves and checkpoints are
    the process path's, bit for bit. A resumed run's config, DMP and last checkpoint travel to
    its task. A training's progress shows at its start and its end only.

    A thread of this process relays the trainings' progress to ``progress`` (their labels
    prefixed with :data:`BACKGROUND`) while the other stages run, so it must be thread-safe.

    Use as a context manager around those stages, and :meth:`wait` before :func:`stage_sac`.
    Leaving the block early (an error, Ctrl-C) stops the process; an interrupted training
    resumes from its last checkpoint on the next run. On Ray, leaving it cancels the tasks in
    flight, whose work since their start (or resumed checkpoint) is lost; every training that
    had finished is in the store already and is reused.
    """

    def __init__(self, db: str | Path, dmps: dict[str, Any], settings: Settings,
                 run_root: Path, progress: Progress = _quiet,
                 executor: Executor | None = None) -> None:
        import threading

        from contact_skills.runtime.ray_executor import RayExecutor

        while isinstance(executor, MeteredExecutor):
            executor = executor.inner
        self._t0 = time.perf_counter()
        self._outcome: tuple[str, Any] = ("error", "no outcome")
        self._process: Any = None
        self._stop = threading.Event()
        if isinstance(executor, RayExecutor):
            executor.cpus()  # connect here, not in two threads at once
            self._relay = threading.Thread(
                target=self._train_on_ray, name="sac-training-on-ray", daemon=True,
                args=(executor, str(db), dmps, settings, Path(run_root), progress))
        else:
            self._relay = self._start_process(db, dmps, settings, run_root, progress)
        self._relay.start()
        self.wall_seconds = float("nan")
        """Wall seconds from the start to the end of the trainings (after :meth:`wait`)."""
        self.cpu_seconds = float("nan")
        """CPU-seconds of the trainings, learner and environment processes (after
        :meth:`wait`)."""
        self.reused: list[float | None] = []
        """Per training resumed or taken from the store: the CPU-seconds stored with its run
        (``None``: not stored), after :meth:`wait`."""
        self.chains = max(1, min(settings.concurrent_trainings, len(_sac_trainings(settings))))
        """Trainings that run at once: ``concurrent_trainings``, at most their number."""
        self.hosts: list[str] = []
        """On Ray: the host each training that ran now ran on, as they finished."""

    def _start_process(self, db: str | Path, dmps: dict[str, Any], settings: Settings,
                       run_root: Path, progress: Progress) -> Any:
        """Start :func:`_train_all`'s process; returns the (unstarted) thread that relays it."""
        import multiprocessing
        import threading

        from contact_skills.runtime.executor import ProcessExecutor

        ctx = multiprocessing.get_context(ProcessExecutor.start_method())
        receiver, sender = ctx.Pipe(duplex=False)
        # not a daemon: a training runs its environment in a subprocess of its own
        self._process = ctx.Process(target=_train_all, name="sac-training",
                                    args=(str(db), dmps, settings, str(run_root), sender))
        self._process.start()
        sender.close()
        return threading.Thread(target=self._relay_progress, args=(receiver, progress),
                                name="sac-training-progress", daemon=True)

    def _relay_progress(self, receiver: Any, progress: Progress) -> None:
        """Pass the process's progress on until its outcome (or its end) arrives."""
        while True:
            try:
                kind, value = receiver.recv()
            except EOFError:
                self._outcome = ("error", "the process ended with exit code "
                                          f"{self._process.exitcode}")
                return
            if kind != "progress":
                self._outcome = (kind, value)
                return
            label, done, total = value
            progress(BACKGROUND + label, done, total)

    def _train_on_ray(self, executor: Any, db: str, dmps: dict[str, Any], settings: Settings,
                      run_root: Path, progress: Progress) -> None:
        """The thread of the Ray trainings (class docstring): each training of
        :func:`_sac_trainings` the store has not finished becomes a task, each task's result
        is stored as it arrives; the outcome as :func:`_train_all` sends it."""
        import traceback

        try:
            cpu, reused = 0.0, []
            with Store(db) as store:
                plans, jobs = [], []
                for task, seed, variant in _sac_trainings(settings):
                    run = _find_run(store, task, _sac_dmp(dmps, settings, task), settings, seed,
                                    variant)
                    if run is not None:
                        reused.append(run["cpu_seconds"])
                    plan = _plan(store, dmps, settings, task, seed, run_root, variant)
                    if isinstance(plan, _Plan):
                        progress(BACKGROUND + plan.label, plan.start, plan.total)
                        jobs.append(_ray_job(store, plan, len(plans)))
                        plans.append(plan)
                for done in executor.imap_unordered(
                        _train_on_node, jobs, cpus=TRAINING_CPUS,
                        window=settings.concurrent_trainings, stop=self._stop):
                    plan = plans[done.index]
                    _store_ray_training(store, plan, done)
                    cpu += done.cpu_seconds
                    self.hosts.append(done.host)
                    progress(BACKGROUND + plan.label, plan.total, plan.total)
            self._outcome = (("error", "interrupted") if self._stop.is_set()
                             else ("ok", (cpu, reused)))
        except BaseException:  # noqa: BLE001 (the outcome carries it to wait)
            self._outcome = ("error", traceback.format_exc())

    def wait(self) -> None:
        """Block until every training has finished.

        Raises
        ------
        RuntimeError
            If a training failed, with its traceback.
        """
        self._relay.join()
        if self._process is not None:
            self._process.join()
        self.wall_seconds = time.perf_counter() - self._t0
        status, value = self._outcome
        if status != "ok":
            raise RuntimeError(f"SAC training failed: {value}")
        self.cpu_seconds, self.reused = float(value[0]), list(value[1])

    def close(self) -> None:
        """Stop the process if it still runs; on Ray, cancel the tasks in flight, after the
        thread has stored a result it was storing."""
        if self._process is None:
            self._stop.set()
            self._relay.join(60)
        elif self._process.is_alive():
            self._process.terminate()
            self._process.join(10)

    def __enter__(self) -> BackgroundTraining:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _choose_checkpoint(store: Store, dmps: dict[str, Any], settings: Settings, task: str,
                       run_id: int, *, workers: int = 1, progress: Progress = _quiet
                       ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The checkpoint of run ``run_id`` that the test trials evaluate, chosen on validation
    trials (the choice SB3's ``EvalCallback`` makes during training, made here after it, from
    the stored checkpoints): each checkpoint runs deterministically on ``validation_trials``
    trials of the validation seed (``seed + 2``) on the first demonstration's DMP of ``task``;
    the one with the most successes wins, the latest of equals (the longer-trained policy).
    Returns it and every checkpoint's validation counts; with no validation trials, the last
    checkpoint."""
    from contact_skills.runtime import get_task

    checkpoints = store.list_checkpoints(run_id)
    if settings.validation_trials < 1:
        return checkpoints[-1], []
    vset = replace(settings, seed=validation_seed(settings.seed),
                   trials=settings.validation_trials)
    dmp_id = _sac_dmp(dmps, settings, task)
    K0 = tuple(float(k) for k in get_task(task).stiffness)
    conds = [Condition("SAC validation", task, dmp_id, K0, policy_id=int(cp["id"]))
             for cp in checkpoints]
    rows = [{"checkpoint_id": int(cp["id"]), "step": int(cp["step"]),
             "successes": r["successes"], "n": r["n"]}
            for cp, r in zip(checkpoints, run_conditions(store, conds, vset, workers=workers,
                                                         progress=progress), strict=True)]
    best = max(range(len(rows)), key=lambda i: (rows[i]["successes"], rows[i]["step"]))
    return checkpoints[best], rows


def stage_offset_sweep(store: Store, dmps: dict[str, Any], sac: dict[str, Any],
                       settings: Settings, *, workers: int = 1,
                       progress: Progress = _quiet) -> list[dict[str, Any]]:
    """Stage 5 (beyond the paper): each strip method (the paper's three, SAC and every SAC
    variant) at every offset of ``sweep_offsets``: at the table's 0 and 1 mm on every
    demonstration, at the others on the first ``sweep_demos``."""
    rows = []
    for off in settings.sweep_offsets:
        n = _demos_at(settings, off)
        rows += _fixed_strip_rows(dmps, settings, off, n)
        rows.append(_sac_row(dmps, settings, sac, off, demos=n))
        rows += [_sac_row(dmps, settings, v, off, method=v["method"], demos=n)
                 for v in sac.get("variants", [])]
    return _run_rows(store, rows, settings, workers=workers, progress=progress)


def _baseline_search(store: Store, dmps: dict[str, Any], settings: Settings, task: str,
                     n_basis: int, kind: str, cache: Path, workers: int,
                     progress: Progress) -> dict[str, Any]:
    """One search of :mod:`contact_skills.experiments.baselines` (``kind``: ``"constant"`` or
    ``"schedule"``) on the first demonstration's DMP, or its result saved in ``cache`` by a run
    with the same DMP and settings (the searches store no episodes: an interrupted run would
    otherwise redo them)."""
    from contact_skills.experiments import baselines
    from contact_skills.runtime.executor import count_reused
    from contact_skills.storage.persistence import write_text

    dmp_id = dmps[task]["dmps"][str(n_basis)]["dmp_id"]
    key = json.dumps({"task": task, "kind": kind, "dmp_id": dmp_id, "seed": settings.seed,
                      "trials": settings.validation_trials,
                      "wrench_cutoff": settings.wrench_cutoff}, sort_keys=True)
    saved = json.loads(cache.read_text()) if cache.exists() else {}
    if key in saved:
        count_reused(workers, [f for cell in saved[key]["cells"]
                               for f in cell.get("cpu_seconds", [None] * cell["n"])])
        return saved[key]
    search = baselines.grid_constant if kind == "constant" else baselines.grid_schedule
    grid = (baselines.CONSTANT_GRIDS if kind == "constant" else baselines.SCHEDULE_GRIDS)[task]
    total = int(np.prod([len(axis) for axis in grid])) * settings.validation_trials
    label = f"{TRIALS}{task} {kind} baseline search (validation trials)"
    done = [0]
    progress(label, 0, total)

    def on_result(_) -> None:
        done[0] += 1
        progress(label, done[0], total)

    found = search(task, store.get_dmp(dmp_id), trials=range(settings.validation_trials),
                   seed=settings.seed, workers=workers, wrench_cutoff=settings.wrench_cutoff,
                   on_result=on_result)
    result = {k: v for k, v in found.items() if k != "source"}
    result["label"] = found["source"].label
    saved[key] = result
    write_text(cache, json.dumps(saved, indent=1))
    return result


def stage_baselines(store: Store, dmps: dict[str, Any], settings: Settings, cache: Path, *,
                    workers: int = 1, progress: Progress = _quiet) -> dict[str, Any]:
    """Stage 5 (issue 12): the strong baselines SAC is judged against.

    Per task of ``baseline_tasks``: the best constant ``(K^p, K^o)`` and the best threshold
    schedule of :mod:`contact_skills.experiments.baselines`' grids, each chosen on
    ``validation_trials`` validation trials of the first demonstration's DMP (the strip's
    ``strip_basis``, the peg's first ``peg_basis`` count), then both run on the test trials of every
    demonstration at the task's offsets (strip: ``sweep_offsets``, beside SAC and the paper's three
    in the offset sweep; peg: ``peg_offsets``, beside the paper's stiffness). Returns per task the
    searches (every candidate's validation counts and the choice) and the table rows."""
    from contact_skills.tasks import peg_in_hole

    out: dict[str, Any] = {}
    if settings.validation_trials < 1:
        return out
    kw = {"workers": workers, "progress": progress}
    for task in settings.baseline_tasks:
        n = _learning_basis(settings, task)
        searches = {kind: _baseline_search(store, dmps, settings, task, n, kind, cache, **kw)
                    for kind in ("constant", "schedule")}
        constant = searches["constant"]["cells"][searches["constant"]["best"]]["params"]["K"]
        schedule = searches["schedule"]["cells"][searches["schedule"]["best"]]["params"]
        methods = [(f"best constant {_label(constant)}", tuple(constant), None),
                   (searches["schedule"]["label"], tuple(schedule["free"]), schedule)]
        if task == PEG:
            methods.insert(0, (_label(peg_in_hole.STIFFNESS), tuple(peg_in_hole.STIFFNESS),
                               None))
        offsets = settings.sweep_offsets if task == STRIP else settings.peg_offsets
        ids, seeds = _dmp_ids(dmps, task, n), _seeds(dmps, task)
        at = {off: _demos_at(settings, off, settings.baseline_demos) for off in offsets}
        rows = _run_rows(store, [_table_row([Condition(m, task, i, K, off, schedule=sch)
                                             for i in ids[:at[off]]], seeds[:at[off]])
                                 for off in offsets for m, K, sch in methods], settings, **kw)
        out[task] = {"n_basis": n, "searches": searches, "rows": rows}
    return out


def stage_sensitivity(store: Store, dmps: dict[str, Any], settings: Settings, *,
                      workers: int = 1, progress: Progress = _quiet) -> list[dict[str, Any]]:
    """Stage 7 (issue 11): every declared knob of :data:`KNOBS` (those of ``sensitivity_knobs``
    if given) at each of its values, every other knob at its chosen value, for the peg's basis
    counts at the paper's stiffness and the strip's three fixed stiffnesses, on the first
    demonstration, ``sensitivity_trials`` trials a cell (the same trials in every cell; the chosen
    values' cell is the table's own condition, whose first trials are reused). Returns one row per
    (knob, value, method)."""
    from contact_skills.tasks import peg_in_hole

    if settings.sensitivity_trials < 1:
        return []
    cell = replace(settings, trials=settings.sensitivity_trials)
    K_peg = tuple(peg_in_hole.STIFFNESS)
    methods = ([(PEG, f"{n:,} basis", dmps[PEG]["dmps"][str(n)]["dmp_id"], K_peg)
                for n in settings.peg_basis]
               + [(STRIP, m, _sac_dmp(dmps, settings, STRIP), _strip_stiffness(m))
                  for m in _STRIP_METHODS])
    if settings.sensitivity_methods is not None:
        methods = [m for m in methods if m[1] in settings.sensitivity_methods]
    swept = [k for k in KNOBS if settings.sensitivity_knobs is None
             or k.key in settings.sensitivity_knobs]
    cells = [(which, value, task, method, dmp_id, K) for which in swept for value in which.values
             for task, method, dmp_id, K in methods if task in which.tasks]
    # the teacher knobs' demonstrations first, in parallel (they are most of the stage's
    # serial work); each cell's DMP is then fitted in cell order, as when run one by one
    taught = [i for i, (which, value, *_) in enumerate(cells)
              if which.where == "teacher" and value != which.chosen]
    demo_ids = dict(zip(taught, _demonstrations(
        store, [(cells[i][2], dmps[cells[i][2]]["seed"],
                 teacher_overrides(cells[i][2], cells[i][0], cells[i][1])) for i in taught],
        workers, progress), strict=True))
    conds = []
    for i, (which, value, task, method, dmp_id, K) in enumerate(cells):
        name = _label(K) if task == PEG else method
        if value == which.chosen:  # every knob at its chosen value: the table's own cell
            conds.append(Condition(name, task, dmp_id, K))
            continue
        n = int(method.split()[0].replace(",", "")) if task == PEG else settings.strip_basis
        if i in demo_ids:  # the first teacher seed's demonstration by the changed arm
            dmp_id = _dmp(store, demo_ids[i], n, progress)[0]
        elif which.where == "fit":  # the same demonstration, fitted with the knob's phase
            dmp_id = _dmp(store, dmps[task]["demo_id"], n, progress,
                          **fit_options(which, value))[0]
        conds.append(Condition(name, task, dmp_id, K, knob=which.key, value=value))
    summaries = run_conditions(store, conds, cell, workers=workers, progress=progress)
    return [{**r, "knob": which.key, "value": value, "chosen": value == which.chosen,
             "label": method}
            for (which, value, _, method, *_), r in zip(cells, summaries, strict=True)]


def _score(errors: dict[str, float]) -> float:
    """Reproduction error of pose and wrench as one number: each RMS error over the paper's
    ``e_term`` for its element (0.01 m, 0.1 rad, 3 N, 1 Nm; the reward's normalisation, eq. 29)."""
    from contact_skills.runtime.execution import TerminationRule

    e = TerminationRule()
    return (errors["position_rmse"] / e.position + errors["orientation_rmse"] / e.orientation
            + errors["force_rmse"] / e.force + errors["torque_rmse"] / e.moment)


def stage_auto_basis(store: Store, dmps: dict[str, Any], settings: Settings, *,
                     workers: int = 1, progress: Progress = _quiet) -> dict[str, Any]:
    """Stage 6 (the paper's future work): choose the peg's basis count automatically.

    For every count of ``auto_grid`` (log-spaced) the DMP is fitted and scored by its
    reproduction error (:func:`_score`), and pre-flight checked at the task's stiffness
    (:func:`contact_skills.runtime.check.check_dmp`, ``auto_margin`` of the FCI limits) under the
    two bounding assumptions on the unknown contact force: ``F_ext = 0`` (free space, the response
    to ``F_d`` itself) and ``F_ext`` = the demonstration's measured wrench (the environment returns
    what the teacher felt). The pick is the best-scoring count that passes both; if none passes,
    the one with the fewest predicted violations. The pick then runs as a peg condition (reusing
    the table's trials when it is one of the table's counts).
    """
    from contact_skills.runtime.check import check_dmp
    from contact_skills.tasks import peg_in_hole

    demo_id = dmps[PEG]["demo_id"]
    demo = store.get_demonstration(demo_id)
    K = tuple(peg_in_hole.STIFFNESS)
    grid = []
    label = "automatic basis count: fit and check"
    for i, n in enumerate(settings.auto_grid):
        progress(label, i, len(settings.auto_grid))
        dmp_id, _ = _dmp(store, demo_id, n, _quiet)
        dmp = store.get_dmp(dmp_id)
        errors = _reproduction_errors(store, dmp_id)
        checks = {name: check_dmp(dmp, PEG, K, margin=settings.auto_margin, f_ext=f,
                                  wrench_cutoff=settings.wrench_cutoff)
                  for name, f in (("free space", "zero"), ("demonstrated F_ext", demo.wrenches))}
        grid.append({"n_basis": int(n), "dmp_id": dmp_id, "score": _score(errors), **errors,
                     "checks": {k: c.summary() for k, c in checks.items()},
                     "violations": sum(len(c.violations) for c in checks.values()),
                     "ok": all(c.ok for c in checks.values())})
    progress(label, len(grid), len(grid))
    passing = [g for g in grid if g["ok"]]
    pick = (min(passing, key=lambda g: g["score"]) if passing
            else min(grid, key=lambda g: (g["violations"], g["score"])))
    result = run_condition(store, Condition(_label(K), PEG, pick["dmp_id"], K), settings,
                           workers=workers, progress=progress)
    return {"grid": grid, "picked": pick["n_basis"], "picked_dmp_id": pick["dmp_id"],
            "any_passing": bool(passing), "margin": settings.auto_margin, "result": result}


def _apparent_masses() -> dict[str, Any]:
    """The arm's apparent mass (kg) at each task's start pose along base x, y and z, with and
    without the rotors' reflected inertia (:mod:`contact_skills.sim.dynamics`): the mass a
    first contact meets, bounded above by the rigid model and below by the links alone."""
    from contact_skills.runtime import get_task
    from contact_skills.sim.dynamics import apparent_mass
    from contact_skills.sim.mujoco_panda import SimulatedPanda

    out = {}
    for name in (PEG, STRIP):
        task = get_task(name)
        robot = SimulatedPanda(task.build_spec(), n_substeps=task.n_substeps)
        robot.reset_to_pose(*task.start_pose())
        out[name] = {which: {axis: apparent_mass(robot.model, robot.data, u, armature=arm)
                             for axis, u in (("x", (1, 0, 0)), ("y", (0, 1, 0)), ("z", (0, 0, 1)))}
                     for which, arm in (("with rotors", True), ("links only", False))}
    return out


def _strip_checks(store: Store, dmps: dict[str, Any], settings: Settings) -> dict[str, Any]:
    """Pre-flight checks of the strip DMP at the three fixed stiffnesses (``F_ext = 0``)."""
    from contact_skills.runtime.check import check_dmp
    from contact_skills.tasks import adhesive_strip as S

    dmp = store.get_dmp(_sac_dmp(dmps, settings, STRIP))
    return {name: check_dmp(dmp, STRIP, K, margin=settings.auto_margin,
                            wrench_cutoff=settings.wrench_cutoff).summary()
            for name, K in (("low", S.LOW), ("middle", S.MIDDLE), ("high", S.HIGH))}


# --- everything ----------------------------------------------------------------------------------


def reproduce(db: str | Path, out_dir: str | Path, quick: bool = False, workers: int = 1,
              progress: Progress | None = None, settings: Settings | None = None,
              executor: Executor | None = None, paper: bool = False) -> Path:
    """Run every stage (reusing what the store has), write the figures and ``report.md``.

    Parameters
    ----------
    db
        The SQLite store (created if missing); everything run is kept in it.
    out_dir
        Where ``report.md``, ``results.json``, ``figures/`` and the SAC run directory go.
    quick
        :meth:`Settings.quick_mode` instead of the full mode (ignored if ``settings``).
    paper
        :meth:`Settings.paper_mode`: the paper's counts only (ignored if ``settings``; not
        with ``quick``).
    workers
        Worker processes for trials (results do not depend on it).
    progress
        ``progress(label, done, total)`` (see :data:`Progress`).
    settings
        Explicit settings (e.g. a tiny budget for tests).
    executor
        Where the trials run (e.g. a :class:`~contact_skills.runtime.ray_executor.RayExecutor`,
        which runs the SAC trainings too: :class:`BackgroundTraining`); default: ``workers``
        processes. The caller closes it.

    Returns
    -------
    Path
        ``out_dir / "report.md"``.
    """
    from contact_skills.experiments import report
    from contact_skills.runtime import get_task
    from contact_skills.runtime.trials import compile_kernels

    settings = settings or Settings.of_mode(quick, paper)
    settings.check_sac_seeds()  # before hours of work, not when the SAC stage starts
    progress = progress or _quiet
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    cpu: dict[str, dict[str, float]] = {}
    t_all = time.perf_counter()
    # one executor for the whole run: its worker processes start once, not per condition; metered,
    # so that each stage's CPU-seconds (here and in the workers) predict its time on N cores
    engine = MeteredExecutor(executor or make_executor(workers))

    def timed(name: str, fn: Callable[[], Any]) -> Any:
        t0 = time.perf_counter()
        progress(f"stage: {name}", 0, 1)
        with engine.measure() as use:
            value = fn()
        timings[name] = time.perf_counter() - t0
        cpu[name] = _cpu_summary(use)
        progress(f"stage: {name}", 1, 1)
        return value

    with (Store(db) as store, engine.measure() as whole,
          engine if executor is None else contextlib.nullcontext()):
        kw = {"workers": engine, "progress": progress}
        timed("compiling the kernels", lambda: compile_kernels([get_task(PEG), get_task(STRIP)]))
        dmps = timed("demonstrations and DMPs", lambda: stage_dmps(store, settings, **kw))
        with BackgroundTraining(db, dmps, settings, out / "runs", progress,
                                executor=executor) as training:
            peg = timed("peg basis sweep", lambda: stage_peg_sweep(store, dmps, settings, **kw))
            strip = timed("strip fixed stiffness",
                          lambda: stage_strip_fixed(store, dmps, settings, **kw))
            base = timed("baselines", lambda: stage_baselines(store, dmps, settings,
                                                              out / "baselines.json", **kw))
            auto = timed("automatic basis count",
                         lambda: stage_auto_basis(store, dmps, settings, **kw))
            checks = timed("strip pre-flight checks",
                           lambda: _strip_checks(store, dmps, settings))
            sensitivity = timed("sensitivity",
                                lambda: stage_sensitivity(store, dmps, settings, **kw))
            timed("waiting for the SAC training", training.wait)
        background = "SAC training (in the background from the DMPs on)"
        timings[background] = training.wall_seconds
        cpu[background] = _background_cpu(training.cpu_seconds, training.reused,
                                          training.chains)
        sac = timed("SAC", lambda: stage_sac(store, dmps, settings, out / "runs", **kw))
        sweep = timed("offset sweep",
                      lambda: stage_offset_sweep(store, dmps, sac, settings, **kw))
        masses = timed("apparent mass", _apparent_masses)
        results = {"provenance": provenance(),
                   "apparent_mass": masses, "settings": asdict(settings), "workers": workers,
                   "dmps": dmps, "peg": peg,
                   "strip": strip, "sac": sac, "offset_sweep": sweep, "baselines": base,
                   "auto_basis": auto,
                   "strip_checks": checks, "sensitivity": sensitivity,
                   "knobs": [asdict(k) for k in KNOBS], "timings": timings, "cpu": cpu}
        figures = timed("figures", lambda: _figures(store, results, settings, out))
    timings["total"] = time.perf_counter() - t_all
    cpu["total"] = _cpu_summary(whole, training.cpu_seconds, training.reused, training.chains)
    results["figures"] = figures
    (out / "results.json").write_text(json.dumps(results, indent=1, default=_json_default))
    return report.write_report(results, out)


PREDICT_CORES = (1, 2, 8, 32)
"""Core counts the report predicts each stage's wall time for (:meth:`CpuUse.predict`)."""


def _cpu_summary(use: CpuUse, beside: float = 0.0,
                 beside_reused: Sequence[float | None] = (), chains: int = 1
                 ) -> dict[str, float]:
    """A stage's CPU-seconds as the report gives them: in all (this process and the workers),
    in executor jobs (what more cores share), the longest job, the stored CPU-seconds of the
    trials reused from the store (and how many had none stored), and the predicted wall seconds
    of the stage from scratch on each of :data:`PREDICT_CORES` cores. ``beside``: the
    CPU-seconds of the trainings that ran beside it (:class:`BackgroundTraining`), counted as
    ``chains`` more jobs (the trainings run at once, each chain an equal share), with
    ``beside_reused`` the stored CPU-seconds of the trainings it took from the store
    (:attr:`BackgroundTraining.reused`), a part of them."""
    if beside or beside_reused:
        known = [float(f) for f in beside_reused if f is not None]
        use = replace(use, jobs=use.jobs + beside, elsewhere=use.elsewhere + beside,
                      longest=max(use.longest, (beside + sum(known)) / chains),
                      n_jobs=use.n_jobs + chains,
                      reused=use.reused + sum(known), n_reused=use.n_reused + len(beside_reused),
                      n_unknown=use.n_unknown + len(beside_reused) - len(known))
    return {"cpu_seconds": use.total, "job_seconds": use.jobs, "serial_seconds": use.serial,
            "longest_job": use.longest, "jobs": use.n_jobs, "reused_seconds": use.reused,
            "reused_jobs": use.n_reused, "unknown_jobs": use.n_unknown,
            "predicted": {str(n): use.predict(n) for n in PREDICT_CORES}}


def _background_cpu(seconds: float, reused: Sequence[float | None] = (),
                    chains: int = 1) -> dict[str, float]:
    """The report's CPU entry of :class:`BackgroundTraining`: ``chains`` serial chains of
    trainings (those run at once), its prediction on ``n`` cores the CPU-seconds spent now plus
    those stored with the trainings it reused, shared by ``min(chains, n)`` (the trainings taken
    as alike: a lower estimate)."""
    known = [float(f) for f in reused if f is not None]
    whole = seconds + sum(known)
    return {"cpu_seconds": seconds, "job_seconds": 0.0, "serial_seconds": seconds,
            "longest_job": whole / chains, "jobs": 0, "reused_seconds": sum(known),
            "reused_jobs": len(reused), "unknown_jobs": len(reused) - len(known),
            "predicted": {str(n): whole / min(chains, n) for n in PREDICT_CORES}}


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.integer, np.floating, np.bool_)):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"{type(o).__name__} is not JSON-serialisable")


def _sac_pair(store: Store, sac: dict[str, Any]):
    """Records of one trial under SAC, original and offset: the first trial both succeed (else
    trial 0)."""
    from contact_skills.storage.persistence import load_record

    orig, off = (e["per_demo"][0]["episode_ids"] for e in sac["evaluations"])
    rows = [store.get_episode(i, with_arrays=False) for i in orig + off]
    ok = {(r.trial, r.offset > 0) for r in rows if r.success}
    n = min(len(orig), len(off))
    k = next((i for i in range(n) if (i, False) in ok and (i, True) in ok), 0)
    if n == 0:
        return None, None
    return load_record(store, orig[k]), load_record(store, off[k])


def peg_force_figures(demo, rollouts: dict[int, Any], fig_dir: Path) -> dict[str, Path]:
    """The peg demonstration's wrench against each DMP's ``F_d`` (``rollouts``: basis count ->
    rollout) and their spectra (paper Fig. 5): ``peg_forces`` and ``peg_force_spectra``."""
    from contact_skills.experiments import plots
    fits = {f"DMP, {n:,} basis": (r.t, r.wrenches) for n, r in rollouts.items()}
    t = demo.t - demo.t[0]
    return {"peg_forces": plots.plot_force_fits(t, demo.wrenches, fits,
                                                fig_dir / "peg_force_fits.png"),
            "peg_force_spectra": plots.plot_force_spectra(t, demo.wrenches, fits,
                                                          fig_dir / "peg_force_spectra.png")}


def _figures(store: Store, results: dict[str, Any], settings: Settings, out: Path
             ) -> dict[str, str]:
    """Every figure of the report, from the store; returns name -> path relative to ``out``."""
    from contact_skills.experiments import plots
    from contact_skills.runtime.check import check_dmp

    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    figs: dict[str, Path] = {}
    peg = results["dmps"][PEG]
    demo = store.get_demonstration(peg["demo_id"])
    rollouts = {int(n): store.get_dmp(d["dmp_id"]).rollout(dt=1.0 / demo.sample_rate)
                for n, d in peg["dmps"].items()}
    figs["peg_paths"] = plots.plot_paths_3d(
        demo.positions, {f"DMP, {n:,} basis": r.positions for n, r in rollouts.items()},
        fig_dir / "peg_paths_3d.png")
    figs.update(peg_force_figures(demo, rollouts, fig_dir))
    sac = results["sac"]
    runs = sac.get("runs", [sac])
    if len(runs) > 1:
        figs["learning_curve"] = plots.plot_learning_curves(
            {r["train_seed"]: store.learning_curve(r["run_id"]) for r in runs},
            fig_dir / "sac_learning_curve.png")
    else:
        figs["learning_curve"] = plots.plot_learning_curve(store.learning_curve(sac["run_id"]),
                                                           fig_dir / "sac_learning_curve.png")
    rec_orig, rec_off = _sac_pair(store, sac)
    if rec_orig is not None:
        strip_dmp = store.get_dmp(_sac_dmp(results["dmps"], settings, STRIP))
        F_d = strip_dmp.rollout(dt=1e-3).wrenches  # F_d depends on the phase only (eq. 19)
        records = {f"original (trial {rec_orig.meta['trial']})": rec_orig,
                   f"1 mm offset (trial {rec_off.meta['trial']})": rec_off}
        figs["sac_kpy"] = plots.plot_stiffness_y(records, fig_dir / "sac_kp_y.png")
        figs["sac_force_error"] = plots.plot_force_error_y(
            {k: (r.t, r.wrench[:, 1] - F_d[np.asarray(r.meta["cycles"]), 1])
             for k, r in records.items()},
            fig_dir / "sac_force_error_y.png")
        figs["sac_kp_xyz"] = plots.plot_stiffness_xyz(rec_orig, fig_dir / "sac_kp_xyz.png")
    strip_baselines = (results.get("baselines") or {}).get(STRIP, {}).get("rows", [])
    figs["offset_sweep"] = plots.plot_offset_sweep(results["offset_sweep"] + strip_baselines,
                                                   fig_dir / "offset_sweep.png")
    if results["sensitivity"]:
        figs["sensitivity"] = plots.plot_sensitivity(results["sensitivity"],
                                                     fig_dir / "sensitivity.png")
    auto = results["auto_basis"]
    figs["auto_basis"] = plots.plot_basis_choice(auto["grid"], auto["picked"],
                                                 fig_dir / "auto_basis.png")
    worst = str(max(int(n) for n in peg["dmps"]))
    from contact_skills.tasks import peg_in_hole

    check = check_dmp(store.get_dmp(peg["dmps"][worst]["dmp_id"]), PEG, peg_in_hole.STIFFNESS,
                      margin=settings.auto_margin, wrench_cutoff=settings.wrench_cutoff)
    figs["check"] = plots.plot_check(check, fig_dir / f"check_peg_{worst}.png")
    results["figure_check"] = {"n_basis": int(worst), **check.summary()}
    return {k: str(Path(v).relative_to(out)) for k, v in figs.items()}
