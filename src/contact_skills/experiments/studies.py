"""Studies beyond ``reproduce``: each a named, resumable command (``contact-skills study NAME``)
that regenerates one results document from a fresh store (by default a store of its own,
``OUT/study.db``; ``--db`` may name ``reproduce``'s, whose trials and trainings it then reuses
wherever the settings agree).

``task-fidelity`` (issue 25): Table I's fixed-stiffness rows (the peg's basis counts at the
paper's stiffness, the strip's three stiffnesses at 0 and 1 mm) on every demonstration, with each
row's robot errors split by whether the task was already done, and the sensitivity cells of the
task-fidelity knobs (:data:`FIDELITY_KNOBS`) on the first demonstration. It runs the stages of
:func:`contact_skills.experiments.reproduction.reproduce` that these need and nothing else (no
SAC, no baselines), so every number of its document comes from this one command.

``ablation`` and ``policy-rate`` (issue 29, :func:`sac_study`): the strip's SAC against ways of
training it otherwise (:data:`ABLATION`, :data:`POLICY_RATE`), on the stages of ``reproduce``
that full mode runs for them: the paper's SAC and each variant trained per training seed (in the
background, like ``reproduce``, beside the baselines' search and the paper's three stiffnesses
at the offsets), each run's checkpoint chosen on validation trials, all evaluated in the offset
sweep beside those stiffnesses and the best constant stiffness and threshold schedule; the
report's ablation section compares each variant with the paper's SAC
(:func:`~contact_skills.experiments.comparisons.ablation`).

``sensitivity`` (issue 29, :func:`sensitivity`): the sensitivity sweep of ``reproduce``'s stage
7 (:func:`~contact_skills.experiments.sensitivity.stage_sensitivity`) alone, every declared knob
or those asked for, with the report's sensitivity section and figure.

What a study costs is counted here from its trials and SAC steps at the CPU-seconds that
``contact-skills study cost`` measured (``docs/results/2026-12-24-mode-cost.md``: 2.57 CPU-s per
strip trial, 0.94 per peg trial, 39.8 CPU-ms per SAC step, each good to about a quarter), not
measured for the study itself.
"""

from __future__ import annotations

import shlex
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from contact_skills.core.provenance import provenance
from contact_skills.experiments.background_trainings import BackgroundTraining
from contact_skills.experiments.baseline_stage import stage_baselines
from contact_skills.experiments.baselines import validation_seed
from contact_skills.experiments.dmps import stage_dmps
from contact_skills.experiments.failure_analysis import failure_analysis
from contact_skills.experiments.figures import peg_force_figures
from contact_skills.experiments.fixed_stiffness import (
    STRIP_METHODS,
    fixed_strip_rows,
    stage_peg_sweep,
    stage_strip_fixed,
)
from contact_skills.experiments.knobs import KNOBS
from contact_skills.experiments.offset_sweep import stage_offset_sweep
from contact_skills.experiments.rows import demos_at, run_rows
from contact_skills.experiments.sac import stage_sac
from contact_skills.experiments.sensitivity import basis_label, cells, stage_sensitivity
from contact_skills.experiments.session import session, write_results
from contact_skills.experiments.settings import (
    PAPER_SAC_VARIANT,
    PEG,
    POLICY_RATE_VARIANTS,
    SAC_VARIANTS,
    STRIP,
    Progress,
    SacVariant,
    Settings,
)
from contact_skills.runtime.executor import Executor
from contact_skills.storage.store import Store

__all__ = ["ABLATION", "FIDELITY_KNOBS", "POLICY_RATE", "SAC_STUDIES", "SacStudy",
           "sac_study", "select_variants", "sensitivity", "sensitivity_methods",
           "sensitivity_settings", "task_fidelity"]

FIDELITY_KNOBS = ("strip_profile", "channel_recess", "press_fit_stages", "press_fit",
                  "error_is_failure", "tremor", "vibration", "phase_end")
"""The knobs issue 25 declared: the strip's profile and press fit, the error rule, the
demonstration's force content and the DMP's phase end."""


# --- task fidelity ----------------------------------------------------------------------------


def task_fidelity(db: str | Path, out_dir: str | Path, *, trials: int = 20,
                  demo_seeds: tuple[int, ...] = (0, 1, 2, 3, 4), workers: int = 1,
                  executor: Executor | None = None, progress: Progress | None = None,
                  knobs: tuple[str, ...] = FIDELITY_KNOBS) -> Path:
    """Run the task-fidelity study (module docstring) and write ``out_dir/report.md`` with
    ``results.json`` and ``figures/``; ``trials`` per condition and demonstration, and per
    sensitivity cell of ``knobs``. Reuses whatever the store already holds (an interrupted run
    resumes)."""
    from contact_skills.experiments import report

    if trials < 1 or not demo_seeds:
        raise ValueError("the study needs at least one trial and one demonstration seed")
    settings = Settings(trials=trials, demo_seeds=tuple(demo_seeds), sac_variants=(),
                        sac_peg=False, sensitivity_trials=trials,
                        sensitivity_knobs=tuple(knobs))
    with session(db, out_dir, workers, executor, progress) as run:
        store, kw, timed, out = run.store, run.kw, run.timed, run.out
        dmps = timed("demonstrations and DMPs", lambda: stage_dmps(store, settings, **kw))
        peg = timed("peg basis sweep", lambda: stage_peg_sweep(store, dmps, settings, **kw))
        strip = timed("strip fixed stiffness",
                      lambda: stage_strip_fixed(store, dmps, settings, **kw))
        sensitivity = timed("sensitivity", lambda: stage_sensitivity(store, dmps, settings, **kw))
        results = {"study": "task-fidelity", "provenance": provenance(),
                   "settings": asdict(settings), "workers": workers,
                   "dmps": dmps, "peg": peg, "strip": strip, "sensitivity": sensitivity,
                   "knobs": [asdict(k) for k in KNOBS if k.key in knobs],
                   "timings": run.timings, "cpu": run.cpu}
        results["figures"] = timed("figures", lambda: _fidelity_figures(store, results, out))
    write_results(out, results)
    return report.write_fidelity_report(results, out)


def _fidelity_figures(store: Store, results: dict[str, Any], out: Path) -> dict[str, str]:
    """The study's figures: the first peg demonstration's force against each DMP's ``F_d`` and
    their spectra (paper Fig. 5), and the sensitivity cells; name -> path relative to ``out``."""
    from contact_skills.experiments import plots
    fig_dir = out / "figures"
    peg = results["dmps"][PEG]
    demo = store.get_demonstration(peg["demo_id"])
    rollouts = {int(n): store.get_dmp(d["dmp_id"]).rollout(dt=1 / demo.sample_rate)
                for n, d in peg["dmps"].items()}
    figs = {**peg_force_figures(demo, rollouts, fig_dir),
            "sensitivity": plots.plot_sensitivity(results["sensitivity"],
                                                  fig_dir / "sensitivity.png")}
    return {k: str(v.relative_to(out)) for k, v in figs.items()}


# --- the SAC studies: ablation and policy rate --------------------------------------------------


@dataclass(frozen=True)
class SacStudy:
    """A study of ways of training the strip's SAC (:func:`sac_study`): its command name, its
    report's title, the variants it chooses among (each against the paper's SAC) and the
    question its report opens with."""

    name: str
    title: str
    candidates: tuple[SacVariant, ...]
    question: str


ABLATION = SacStudy(
    "ablation", "SAC ablation: what each training option buys", SAC_VARIANTS,
    "What does each of the ablation's training options (one change each from the paper's "
    "training) buy against the paper's SAC, on the same test trials?")
"""``contact-skills study ablation``: full mode's strip ablation alone, the paper's SAC and the
variants of :data:`~contact_skills.experiments.settings.SAC_VARIANTS`. At its defaults (5
demonstrations, 100 trials, training seeds 1, 11, 21, all 4 variants, 40,000 steps, full mode's
offsets 0-3 mm, 20 validation trials, the baselines): 15 trainings (600,000 SAC steps, about 6.6
CPU-hours) and 29,080 strip trials (about 21 CPU-hours): 2,400 validating the checkpoints (15
runs x 8 x 20), 19,500 of the 15 policies at 13 demonstration-offsets (0 and 1 mm on all 5
demonstrations, 0.5, 2 and 3 mm on the first) x 100, 3,900 of the paper's three stiffnesses
there, and 3,280 of the strip's baselines (34 candidates x 20, then 2 rows x 13 x 100). About
27 CPU-hours, some 14 hours on 2 cores; most of it the trials, not the trainings."""

POLICY_RATE = SacStudy(
    "policy-rate", "SAC's policy rate: does the inferred 10 Hz matter?", POLICY_RATE_VARIANTS,
    "The paper states no policy rate; ours, 10 Hz, is inferred from its training time. Does "
    "another rate train a better policy in the same number of environment steps?")
"""``contact-skills study policy-rate``: the paper's SAC (10 Hz) against the rates of
:data:`~contact_skills.experiments.settings.POLICY_RATE_VARIANTS`, on exactly the ablation's
machinery (a command of its own rather than an option of ``ablation``: its question, title and
variants are its own, and its default store and folder keep its trainings apart). A variant's
``policy_period`` reaches its training environment and, through its run's ``config.json``
(:func:`~contact_skills.rl.policy.run_env_kwargs`), the evaluated policy. At its defaults (as
the ablation's, with 3 rates): 12 trainings (480,000 steps, about 5.3 CPU-hours at the 10 Hz
step's cost; a 50 Hz step simulates a fifth of the cycles, a 5 Hz step twice as many) and 24,700
strip trials (about 18 CPU-hours), some 23 CPU-hours in all. On ``--db`` of an ablation's store
the paper's SAC, the fixed stiffnesses and the baselines are reused: about 13 CPU-hours new."""

SAC_STUDIES = {s.name: s for s in (ABLATION, POLICY_RATE)}
"""The SAC studies by command name."""


def select_variants(study: SacStudy, choices: Sequence[str] | None) -> tuple[SacVariant, ...]:
    """The variants of ``study`` named by ``choices`` (``None``: all of its candidates), in the
    order given, each a method name (case-insensitive) or an index into ``study.candidates``
    (several as ``"0,2"``); ``ValueError`` naming every accepted value otherwise."""
    candidates = study.candidates
    if choices is None:
        return candidates
    names = {v.method.lower(): v for v in candidates}
    accepted = "; ".join(f"{i} = {v.method!r}" for i, v in enumerate(candidates))
    chosen: list[SacVariant] = []
    for choice in choices:
        text = choice.strip()
        if text.lower() in names:
            chosen.append(names[text.lower()])
            continue
        try:
            indices = [int(part) for part in text.split(",")]
            if any(i < 0 for i in indices):
                raise IndexError
            chosen += [candidates[i] for i in indices]
        except (ValueError, IndexError):
            raise ValueError(f"unknown {study.name} variant {choice!r}; give an index or the "
                             f"name of one of: {accepted}") from None
    if not chosen:
        raise ValueError(f"no {study.name} variant chosen; the variants are: {accepted}")
    return tuple(dict.fromkeys(chosen))


def sac_study(study: SacStudy, db: str | Path, out_dir: str | Path, *,
              variants: Sequence[SacVariant] | None = None, trials: int = Settings.trials,
              sac_steps: int = Settings.sac_steps,
              sac_seeds: tuple[int, ...] = Settings.sac_seeds,
              demo_seeds: tuple[int, ...] = Settings.demo_seeds,
              offsets: tuple[float, ...] = Settings.sweep_offsets,
              validation_trials: int = Settings.validation_trials, baselines: bool = True,
              concurrent_trainings: int = 1, workers: int = 1, executor: Executor | None = None,
              progress: Progress | None = None) -> Path:
    """Run a SAC study (:data:`ABLATION`, :data:`POLICY_RATE`; the module docstring) and write
    ``out_dir/report.md`` with ``results.json``, ``figures/`` and the runs in ``runs/``.

    The paper's SAC and each of ``variants`` (of ``study.candidates``; default all) train
    ``sac_steps`` on the first demonstration's strip DMP once per training seed of
    ``sac_seeds`` (in the background, ``concurrent_trainings`` at once, beside the baselines'
    search and the fixed stiffnesses; on Ray when ``executor`` is a Ray executor); each run's
    checkpoint is chosen on ``validation_trials`` trials (0: the last), then evaluated on
    ``trials`` test trials per demonstration of ``demo_seeds`` at each of ``offsets`` (m; every
    demonstration at 0 and 1 mm, the first beyond), beside the paper's three stiffnesses and,
    with ``baselines``, the strip's best constant stiffness and threshold schedule. Full mode's
    settings otherwise, so that on a full-mode store (``db``) its stages reuse that run's
    trainings and trials. Reuses whatever the store holds (an interrupted run resumes)."""
    chosen = study.candidates if variants is None else tuple(variants)
    if not chosen or any(v not in study.candidates for v in chosen):
        raise ValueError(f"{study.name} compares the paper's SAC with some of its variants: "
                         f"{', '.join(v.method for v in study.candidates)}")
    if trials < 1 or not demo_seeds or not offsets or sac_steps < 1:
        raise ValueError("the study needs at least one trial, one demonstration seed, one "
                         "offset and one SAC step")
    settings = Settings(trials=trials, demo_seeds=tuple(demo_seeds),
                        peg_basis=Settings.peg_basis[:1], sac_steps=sac_steps,
                        sac_seeds=tuple(sac_seeds), sac_variants=chosen, sac_peg=False,
                        sweep_offsets=tuple(offsets), sensitivity_trials=0,
                        validation_trials=validation_trials,
                        baseline_tasks=(STRIP,) if baselines else (),
                        concurrent_trainings=concurrent_trainings)
    settings.check_sac_seeds()
    out = Path(out_dir)
    results = _run_sac_stages(db, out, settings, workers, executor, progress)
    results.update(study=study.name, workers=workers,
                   variant_indices=[study.candidates.index(v) for v in chosen])
    write_results(out, results)
    return _write_sac_report(study, results, out)


def _run_sac_stages(db: str | Path, out: Path, settings: Settings, workers: int,
                    executor: Executor | None, progress: Progress | None) -> dict[str, Any]:
    """The stages of :func:`sac_study`, in ``reproduce``'s order (the trainings in the
    background from the DMPs on, beside the stages that need no policy), and their results (with
    the figures, the provenance and the timings)."""
    with session(db, out, workers, executor, progress) as run:
        store, kw, timed, timings = run.store, run.kw, run.timed, run.timings
        dmps = timed("demonstrations and DMPs", lambda: stage_dmps(store, settings, **kw))
        with BackgroundTraining(db, dmps, settings, out / "runs", kw["progress"],
                                executor=kw["workers"]) as training:
            # beside the trainings, what needs no policy: the sweep's fixed rows (it reuses them)
            timed("the paper's stiffnesses at the offsets", lambda: run_rows(store, [
                row for off in settings.sweep_offsets
                for row in fixed_strip_rows(dmps, settings, off, demos_at(settings, off))],
                settings, **kw))
            base = timed("baselines", lambda: stage_baselines(store, dmps, settings,
                                                              out / "baselines.json", **kw))
            timed("waiting for the SAC training", training.wait)
        timings["SAC training (in the background from the DMPs on)"] = training.wall_seconds
        sac = timed("SAC", lambda: stage_sac(store, dmps, settings, out / "runs", **kw))
        sweep = timed("offset sweep",
                      lambda: stage_offset_sweep(store, dmps, sac, settings, **kw))
        results = {"provenance": provenance(), "settings": asdict(settings), "dmps": dmps,
                   "sac": sac, "offset_sweep": sweep, "baselines": base, "timings": timings,
                   "cpu": run.cpu}
        results["failure_analysis"] = timed("failure analysis",
                                            lambda: failure_analysis(store, results))
        results["figures"] = timed("figures", lambda: _sac_figures(store, results, out))
    return results


def _methods(sac: dict[str, Any]) -> list[tuple[str, dict[str, Any], list[dict[str, Any]]]]:
    """``(method, its environment changes, its runs)`` of the paper's SAC and each variant."""
    return [(PAPER_SAC_VARIANT.method, {}, sac["runs"]),
            *((v["method"], v["env"], v["runs"]) for v in sac["variants"])]


def _sac_figures(store: Store, results: dict[str, Any], out: Path) -> dict[str, str]:
    """The offset sweep with the baselines' rows, and each method's learning curves over its
    training seeds; name -> path relative to ``out``."""
    from contact_skills.experiments import plots

    fig_dir = out / "figures"
    base = (results["baselines"] or {}).get(STRIP, {}).get("rows", [])
    figs = {"offset_sweep": plots.plot_offset_sweep(results["offset_sweep"] + base,
                                                    fig_dir / "offset_sweep.png")}
    for i, (method, _, runs) in enumerate(_methods(results["sac"])):
        path = fig_dir / f"learning_curves_{i}.png"
        curves = {r["train_seed"]: store.learning_curve(r["run_id"]) for r in runs}
        figs[f"learning curves: {method}"] = (
            plots.plot_learning_curves(curves, path) if len(curves) > 1
            else plots.plot_learning_curve(next(iter(curves.values())), path))
    return {k: str(v.relative_to(out)) for k, v in figs.items()}


def _regenerate(command: str, options: Sequence[tuple[str, Any]]) -> str:
    """The ``Regenerate:`` line of a study's report: its command with the options it ran with,
    in order (a value ``True``: a flag; ``False``, ``None``: left out; ``0`` is a value)."""
    parts = [f"contact-skills study {command}"]
    for option, value in options:
        if value is True:
            parts.append(option)
        elif value is not False and value is not None:
            parts.append(f"{option} {shlex.quote(str(value))}")
    return (f"Regenerate: `{' '.join(parts)}` (its own store, `study.db` in the output folder, "
            "unless `--db` names another).")


def _csv(values: Sequence[Any]) -> str:
    return ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in values)


def _trainings(sac: dict[str, Any]) -> str:
    """A table of every training run: its method and what it changes, its seed, its episodes,
    the checkpoint evaluated and its validation successes."""
    lines = ["| method | changes from the paper's training | training seed | episodes | "
             "evaluated checkpoint (step) | its validation successes |",
             "|---|---|---:|---:|---:|---:|"]
    for method, env, runs in _methods(sac):
        changes = ", ".join(f"`{k}` = {v}" for k, v in env.items()) or "none"
        for r in runs:
            chosen = [v for v in r["validation"] if v["checkpoint_id"] == r["checkpoint_id"]]
            counts = f"{chosen[0]['successes']}/{chosen[0]['n']}" if chosen else "- (the last)"
            lines.append(f"| {method} | {changes} | {r['train_seed']} | {r['episodes']} | "
                         f"{r['steps']:,} | {counts} |")
    return "\n".join(lines)


def _write_sac_report(study: SacStudy, results: dict[str, Any], out: Path) -> Path:
    """``out/report.md`` of a SAC study: what ran, the comparison rules, the ablation section
    (every variant against the paper's SAC), the offset sweep, the baselines, the trainings."""
    from contact_skills.core.provenance import provenance_line
    from contact_skills.experiments.comparisons import METHOD, ablation
    from contact_skills.experiments.failure_analysis import section as failure_section
    from contact_skills.experiments.report import (  # its own sections
        baselines_section,
        figure,
        stage_times,
        sweep_section,
    )

    s = results["settings"]
    sac = results["sac"]
    regenerate = _regenerate(study.name, [
        ("--trials", s["trials"]), ("--sac-steps", s["sac_steps"]),
        ("--sac-seeds", _csv(s["sac_seeds"])), ("--variants", _csv(results["variant_indices"])),
        ("--demos", _csv(s["demo_seeds"])),
        ("--offsets", _csv([1e3 * o for o in s["sweep_offsets"]])),
        ("--validation-trials", s["validation_trials"]),
        ("--no-baselines", not s["baseline_tasks"])])
    names = ", ".join(m for m, *_ in _methods(sac)[1:])
    curves = "\n\n".join(figure(results, k, f"Learning curves, {k.split(': ', 1)[1]}")
                         for k in results["figures"] if k.startswith("learning curves: "))
    text = f"""# {study.title}

{regenerate}

{provenance_line(results["provenance"])}

{study.question}

The paper's SAC and {len(sac["variants"])} variant(s) ({names}), each trained for
{s["sac_steps"]:,} environment steps on the first demonstration's strip DMP (teacher seed
{s["demo_seeds"][0]}) once per training seed ({", ".join(map(str, s["sac_seeds"]))}); each run's
checkpoint chosen on {s["validation_trials"]} validation trials per checkpoint (seed
{validation_seed(s["seed"])}), then evaluated on {s["trials"]} test trials (seed {s["seed"]}) per
demonstration at each offset: at 0 and 1 mm on every demonstration (teacher seeds
{", ".join(map(str, s["demo_seeds"]))}), beyond them on the first {s["sweep_demos"]}.

## How learned methods are compared

{METHOD}

## What each variant buys

{ablation(results)}

## Success against the offset

{sweep_section(results)}

{figure(results, "offset_sweep", "Success against the base-frame offset, per method")}

## SAC against strong baselines

{baselines_section(results) if s["baseline_tasks"] else "*Not run (`--no-baselines`).*"}

## Where and why the policies fail, and their stiffness in contact

{failure_section(results)}

## The trainings

{_trainings(sac)}

{curves}

## Time per stage

{stage_times(results)}
"""
    path = out / "report.md"
    path.write_text(text)
    return path


# --- the sensitivity sweep --------------------------------------------------------------------


def sensitivity_methods(settings: Settings) -> list[str]:
    """The methods the sensitivity sweep can run under ``settings`` (``sensitivity_methods``'
    names): the peg's basis counts at the paper's stiffness, the strip's three stiffnesses."""
    return [basis_label(n) for n in settings.peg_basis] + list(STRIP_METHODS)


def sensitivity_settings(trials: int, demo_seed: int, knobs: Sequence[str] | None,
                         methods: Sequence[str] | None) -> Settings:
    """The :class:`Settings` of :func:`sensitivity` (``ValueError`` naming the accepted knobs or
    methods if one is unknown or none is chosen). With ``methods`` the peg's DMPs are fitted
    only for the basis counts they name (the first if none: the stage fits at least one), as
    the 10,000 basis functions' fit alone takes seconds."""
    if trials < 1:
        raise ValueError(f"the sweep needs at least one trial a cell, got {trials}")
    if knobs is not None and not knobs:
        raise ValueError(f"no knob chosen; the knobs are: {', '.join(k.key for k in KNOBS)}")
    settings = Settings(trials=trials, demo_seeds=(demo_seed,), sac_variants=(), sac_peg=False,
                        sensitivity_trials=trials,
                        sensitivity_knobs=None if knobs is None else tuple(knobs))
    known = sensitivity_methods(settings)
    if methods is not None and (not methods or set(methods) - set(known)):
        raise ValueError(f"unknown sensitivity methods {sorted(set(methods) - set(known))}; "
                         f"the methods are: {', '.join(map(repr, known))}")
    if methods is not None:
        needed = tuple(n for n in settings.peg_basis if basis_label(n) in methods)
        settings = replace(settings, sensitivity_methods=tuple(methods),
                           peg_basis=needed or settings.peg_basis[:1])
    peg = {basis_label(n) for n in settings.peg_basis}
    if not cells(settings, [(PEG if m in peg else STRIP, m, None, None)
                            for m in sensitivity_methods(settings)]):
        applies = "; ".join(f"{k.key} to {' and '.join(k.tasks)}" for k in KNOBS
                            if knobs is None or k.key in knobs)
        raise ValueError(f"no chosen knob applies to the methods {', '.join(methods or ())} "
                         f"(the knobs apply: {applies})")
    return settings


def sensitivity(db: str | Path, out_dir: str | Path, *,
                trials: int = Settings.sensitivity_trials,
                demo_seed: int = Settings.demo_seeds[0], knobs: Sequence[str] | None = None,
                methods: Sequence[str] | None = None, workers: int = 1,
                executor: Executor | None = None, progress: Progress | None = None) -> Path:
    """Run the sensitivity sweep of :func:`~contact_skills.experiments.sensitivity.
    stage_sensitivity` on the demonstration of teacher ``demo_seed`` and write
    ``out_dir/report.md`` (the report's sensitivity section, its figure and every cell with a
    failure) with ``results.json``: each knob of ``knobs`` (default every one of
    :data:`~contact_skills.experiments.knobs.KNOBS`) at each of its values, the others at their
    chosen values, ``trials`` trials a cell, for each method of ``methods`` (default all of
    :func:`sensitivity_methods`). At the defaults 207 distinct conditions x 20 trials on a store of
    its own (a cell with every knob at its chosen value is one condition per method, run once):
    1,680 peg trials and 2,460 strip trials, about 2.2 CPU-hours, plus the teacher knobs' new
    demonstrations and fits. Reuses whatever the store holds
    (an interrupted run resumes)."""
    from contact_skills.experiments import plots

    settings = sensitivity_settings(trials, demo_seed, knobs, methods)
    with session(db, out_dir, workers, executor, progress) as run:
        store, kw, timed, out = run.store, run.kw, run.timed, run.out
        dmps = timed("demonstrations and DMPs", lambda: stage_dmps(store, settings, **kw))
        rows = timed("sensitivity", lambda: stage_sensitivity(store, dmps, settings, **kw))
        fig_path = timed("figures", lambda: plots.plot_sensitivity(rows, out / "figures" /
                                                                   "sensitivity.png"))
    swept = [asdict(k) for k in KNOBS if knobs is None or k.key in knobs]
    results = {"study": "sensitivity", "provenance": provenance(), "settings": asdict(settings),
               "workers": workers, "dmps": dmps, "sensitivity": rows, "knobs": swept,
               "timings": run.timings, "cpu": run.cpu,
               "figures": {"sensitivity": str(fig_path.relative_to(out))}}
    write_results(out, results)
    return _write_sensitivity_report(results, out)


def _write_sensitivity_report(results: dict[str, Any], out: Path) -> Path:
    """``out/report.md`` of the sensitivity study: the report's sensitivity section and figure,
    and every cell with a failure."""
    from contact_skills.core.provenance import provenance_line
    from contact_skills.experiments.report import (
        cell_failures,
        figure,
        sensitivity_section,
        stage_times,
    )

    s = results["settings"]
    regenerate = _regenerate("sensitivity", [
        ("--trials", s["sensitivity_trials"]), ("--demo", s["demo_seeds"][0]),
        ("--knobs", s["sensitivity_knobs"] and _csv(s["sensitivity_knobs"])),
        *(("--methods", m) for m in s["sensitivity_methods"] or ())])
    text = f"""# Sensitivity to the declared modelling choices

{regenerate}

{provenance_line(results["provenance"])}

Each declared knob below at each of its values, every other knob at its chosen value, on the
demonstration of teacher seed {s["demo_seeds"][0]} (test trials of seed {s["seed"]}, the same
trials in every cell).

{sensitivity_section(results)}

{figure(results, "sensitivity", "Success per method against each knob's value")}

## Cells with a failure

Every cell that lost a trial, and its robot errors before and after the task was done:

{cell_failures(results["sensitivity"])}

## Time per stage

{stage_times(results)}
"""
    path = out / "report.md"
    path.write_text(text)
    return path
