"""What :func:`~contact_skills.experiments.reproduction.reproduce` runs: its :class:`Settings`
(full, paper and quick mode), the ways of training SAC it compares (:class:`SacVariant`), the
two tasks' names, and the progress callback every stage reports through (:data:`Progress`) with
the label prefixes a display groups its bars by (:data:`TRIALS`, :data:`BACKGROUND`)."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace
from typing import Any

from contact_skills.control.filters import DEFAULT_WRENCH_CUTOFF
from contact_skills.experiments.baselines import validation_seed
from contact_skills.experiments.knobs import knob
from contact_skills.runtime.background import Progress

__all__ = ["BACKGROUND", "PAPER_SAC_VARIANT", "PEG", "POLICY_RATE_VARIANTS", "SAC_VARIANTS",
           "STRIP", "TRIALS", "Progress", "SacVariant", "Settings", "quiet", "reproduce_command"]

PEG, STRIP = "peg-in-hole", "adhesive-strip"

TRIALS = "trials: "
"""The prefix of a condition's progress label
(:func:`~contact_skills.experiments.conditions.run_condition`): its ``done`` and ``total`` count
trials, so that a display can add up the trials of a stage."""

BACKGROUND = "in the background: "
"""The prefix of the progress labels of work that runs beside the stages
(:class:`~contact_skills.experiments.background_trainings.BackgroundTraining`), so that a display
keeps its bar across the stages' ends."""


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

POLICY_RATE_VARIANTS = (
    SacVariant("SAC at 5 Hz", (("policy_period", 200),)),
    SacVariant("SAC at 20 Hz", (("policy_period", 50),)),
    SacVariant("SAC at 50 Hz", (("policy_period", 20),)),
)
"""The policy-rate study's variants (``contact-skills study policy-rate``), one policy period
each (control cycles of 1 ms per policy step) against the paper's SAC at
:data:`~contact_skills.rl.env.DEFAULT_POLICY_PERIOD` (100 cycles, 10 Hz). The paper states no
rate: 10 Hz is inferred from its "40k training steps takes about 2 hours, including reset time"
(Sec. VI-C; the argument is in :mod:`contact_skills.rl.env`'s docstring), so the study asks
whether that inference matters. 50 Hz is the rate that argument weighs against 10 Hz (40k steps
would be 800 s of motion, about 55 strip episodes, leaving most of the 2 h to resets); 20 Hz lies
between the two; 5 Hz is slower than the default, a 200 ms step longer than the admittance's
fastest natural period (140 ms, rotation at ``K^o = 40``), so the policy can no longer act within
one oscillation. Every rate trains for the same environment steps (the paper's budget is counted
in steps), so a faster policy sees fewer episodes. Not part of any ``reproduce`` mode."""


def quiet(label: str, done: int, total: int) -> None:
    pass


@dataclass(frozen=True)
class Settings:
    """What :func:`~contact_skills.experiments.reproduction.reproduce` runs. ``Settings()`` is full
    mode (the paper's counts); :meth:`quick_mode` the reduced one.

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
        Validation trials (seed ``seed + 2``, the first demonstration) per candidate of the baseline
        searches (:func:`~contact_skills.experiments.baseline_stage.stage_baselines`); 0 skips the
        stage.
    baseline_tasks
        The tasks whose best constant stiffness and threshold schedule are searched.
    peg_offsets
        Lateral offsets (m, base ``+y``) at which the peg's baselines run (the hole's clearance
        is 0.25 mm a side).
    baseline_demos
        On how many of the demonstrations (the first ones) the baselines run on the test
        trials; ``None``: all of them, like every other row.
    concurrent_trainings
        SAC trainings run at once
        (:class:`~contact_skills.experiments.background_trainings.BackgroundTraining`), each in a
        process of its own. A training is one serial learner beside its environment's process, about
        one core, so 1 (one after the other) leaves the other cores to the trial stages that run
        beside it on a small machine; on a machine with cores to spare, more shorten full mode,
        whose 30 trainings otherwise run in series. With a Ray executor it is the number of
        trainings in flight on the cluster, each a task of
        :data:`~contact_skills.experiments.ray_trainings.TRAINING_CPUS` CPUs: as many as the cluster
        should give to trainings. The results are the same: a training draws only its own seeds.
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


def reproduce_command(settings: Mapping[str, Any]) -> str | None:
    """The ``contact-skills reproduce`` command line that runs ``settings`` (a
    :class:`Settings` as :func:`dataclasses.asdict` gives it, or as ``results.json`` holds it):
    the mode and the options that change what runs (``--sac-seeds``, ``--sac-peg``); the ones
    that change only where and how fast it runs (``--workers``, ``--concurrent-trainings``,
    ``--executor``) are left out, since the results do not depend on them. ``None`` if no
    command line gives these settings (a run from Python with other overrides)."""
    quick, paper = bool(settings.get("quick")), bool(settings.get("paper"))
    mode = Settings.of_mode(quick, paper)
    words = ["contact-skills", "reproduce", *(["--quick"] if quick else []),
             *(["--paper"] if paper else [])]
    overrides: dict[str, Any] = {}
    seeds = tuple(settings.get("sac_seeds", mode.sac_seeds))
    if seeds != mode.sac_seeds:
        overrides["sac_seeds"] = seeds
        words += ["--sac-seeds", ",".join(map(str, seeds))]
    if bool(settings.get("sac_peg", mode.sac_peg)) != mode.sac_peg:
        overrides["sac_peg"] = not mode.sac_peg
        words.append("--sac-peg" if not mode.sac_peg else "--no-sac-peg")

    def plain(x: Mapping[str, Any]) -> Any:  # tuples and lists alike, as JSON has them
        return json.loads(json.dumps({k: v for k, v in x.items()
                                      if k != "concurrent_trainings"}))

    expected = asdict(replace(mode, **overrides))
    return " ".join(words) if plain(expected) == plain(settings) else None
