"""``contact-skills study ...``: the studies beyond ``reproduce``
(:mod:`contact_skills.experiments.studies`), one command each, resumable from the store like
``reproduce``, whose stage bars (:class:`~contact_skills.cli.stage_bars.StageBars`) they share.
The app (:mod:`contact_skills.cli.app`) adds this group as ``study``, and its error handling
applies."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from contact_skills.cli.common import (
    Engine,
    Json,
    RayAddress,
    Workers,
    ctrl_c,
    emit,
    executor_from_options,
    parse_seeds,
    progress_bar,
)
from contact_skills.cli.stage_bars import StageBars

__all__ = ["study_app"]

study_app = typer.Typer(name="study", no_args_is_help=True, rich_markup_mode="markdown",
                        help="Studies beyond reproduce, each regenerating one results document "
                             "from the store (task-fidelity, ablation, policy-rate, sensitivity, "
                             "convergence, cost).")

StudyDb = Annotated[Path | None, typer.Option(
    "--db", dir_okay=False, help="SQLite database file (default: OUT/study.db, a store of the "
    "study's own, so that nothing an earlier model stored is reused).")]


def _study_db(db: Path | None, out: Path) -> Path:
    """``--db``, or the study's own store ``OUT/study.db``."""
    if db is not None:
        return db
    out.mkdir(parents=True, exist_ok=True)
    return out / "study.db"


def _report_line(as_json: bool, report: Path, db: Path, t0: float) -> None:
    emit(as_json, {"report": str(report), "db": str(db), "seconds": time.perf_counter() - t0},
         lambda c: c.print(f"report: {report}", markup=False, highlight=False))


@study_app.command("task-fidelity")
def task_fidelity(
    trials: Annotated[int, typer.Option(
        "--trials", min=1, help="Test trials per condition and demonstration, and per "
        "sensitivity cell.")] = 20,
    demos: Annotated[str, typer.Option(
        "--demos", help="Teacher seeds of the demonstrations, e.g. '0,1,2,3,4'.")] = "0,1,2,3,4",
    out: Annotated[Path, typer.Option("--out", help="Directory of report.md and figures.")
                   ] = Path("study-task-fidelity"),
    workers: Workers = 2,
    db: StudyDb = None,
    as_json: Json = False,
) -> None:
    """Table I's fixed-stiffness rows (peg basis counts, strip stiffnesses at 0 and 1 mm) on
    every demonstration, with robot errors split by whether the task was done, and the
    sensitivity cells of the task knobs (issue 25); writes OUT/report.md. An interrupted run
    resumes from the store."""
    from contact_skills.experiments.studies import task_fidelity as run
    from contact_skills.runtime.engines import make_executor

    seeds = tuple(parse_seeds(demos, "'--demos'"))
    db = _study_db(db, out)
    t0 = time.perf_counter()
    kept = f"every finished trial is kept in {db}; the same command resumes from them"
    with ctrl_c(kept), make_executor(workers) as engine, progress_bar(as_json) as progress:
        report = run(db, out, trials=trials, demo_seeds=seeds, workers=workers, executor=engine,
                     progress=StageBars(progress, quiet=as_json))
    _report_line(as_json, report, db, t0)


def _offsets_mm(text: str) -> tuple[float, ...]:
    """``"0,0.5,1"`` (mm) -> distinct offsets in m, each the float nearest the decimal given
    (so that 0.5 mm is the 0.0005 m the stages' own offsets are, and their conditions match)."""
    from decimal import Decimal, InvalidOperation

    try:
        values = [float(Decimal(v.strip()) / 1000) + 0.0 for v in text.split(",")]  # -0 is 0
    except InvalidOperation:
        values = []
    if not values or len(set(values)) != len(values) or not all(map(math.isfinite, values)):
        raise typer.BadParameter(f"expected distinct comma-separated offsets in mm, e.g. "
                                 f"'0,0.5,1', got {text!r}", param_hint="'--offsets'")
    return tuple(values)


def _sac_study_command(name: str, summary: str) -> None:
    """``contact-skills study NAME`` for the SAC study ``name``
    (:data:`~contact_skills.experiments.studies.SAC_STUDIES`): the ablation and the policy-rate
    study take the same options, so one definition registers both, each with its own help."""

    @study_app.command(name, help=summary + " Writes OUT/report.md with results.json and "
                       "figures; an interrupted run resumes from the store.")
    def command(
        trials: Annotated[int, typer.Option(
            "--trials", min=1, help="Test trials per condition, demonstration and offset.")
        ] = 100,
        sac_steps: Annotated[int, typer.Option(
            "--sac-steps", min=1, help="SAC environment steps of each training.")] = 40_000,
        sac_seeds: Annotated[str, typer.Option(
            "--sac-seeds", help="Training seeds, one run per seed and method, e.g. '1,11,21'.")
        ] = "1,11,21",
        variants: Annotated[list[str] | None, typer.Option(
            "--variants", help="The variants trained beside the paper's SAC (repeatable): an "
            "index from 0 ('0,2' for several) or a method name; an unknown one is an error "
            "that lists them all. Default: all.")] = None,
        demos: Annotated[str, typer.Option(
            "--demos", help="Teacher seeds of the demonstrations, e.g. '0,1,2,3,4'.")
        ] = "0,1,2,3,4",
        offsets: Annotated[str | None, typer.Option(
            "--offsets", help="Offsets (mm, base +y) every method runs at, e.g. '0,1' "
            "(default: full mode's, 0,0.5,1,2,3); the paper's SAC also at Table I's 0 and "
            "1 mm.")] = None,
        validation_trials: Annotated[int, typer.Option(
            "--validation-trials", min=0, help="Validation trials per checkpoint and per "
            "baseline candidate (0: the last checkpoint, no baselines).")] = 20,
        baselines: Annotated[bool, typer.Option(
            "--baselines/--no-baselines", help="Search and run the strip's best constant "
            "stiffness and threshold schedule.")] = True,
        workers: Workers = 2,
        concurrent_trainings: Annotated[int, typer.Option(
            "--concurrent-trainings", min=1, help="SAC trainings at once, about one core "
            "each.")] = 1,
        executor: Engine = "processes",
        ray_address: RayAddress = None,
        out: Annotated[Path | None, typer.Option(
            "--out", help="Directory of report.md (default: study- and the command's name, "
            "e.g. study-ablation).")] = None,
        db: StudyDb = None,
        as_json: Json = False,
    ) -> None:
        _run_sac_study(name, variants, out or Path(f"study-{name}"), db, as_json,
                       executor_from_options(executor, workers, ray_address),
                       trials=trials, sac_steps=sac_steps, validation_trials=validation_trials,
                       baselines=baselines, concurrent_trainings=concurrent_trainings,
                       workers=workers, sac_seeds=tuple(parse_seeds(sac_seeds, "'--sac-seeds'")),
                       demo_seeds=tuple(parse_seeds(demos, "'--demos'")),
                       **({} if offsets is None else {"offsets": _offsets_mm(offsets)}))


def _run_sac_study(name: str, variants: list[str] | None, out: Path, db: Path | None,
                   as_json: bool, engine: Any, **options: Any) -> None:
    """The SAC study ``name`` with the command's parsed ``options``
    (:func:`~contact_skills.experiments.studies.sac_study`), its variants and training seeds
    checked before any work."""
    from contact_skills.experiments import Settings
    from contact_skills.experiments.studies import SAC_STUDIES, sac_study, select_variants

    study = SAC_STUDIES[name]
    try:
        chosen = select_variants(study, variants)
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint="'--variants'") from None
    try:
        Settings(sac_seeds=options["sac_seeds"]).check_sac_seeds()
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint="'--sac-seeds'") from None
    db = _study_db(db, out)
    t0 = time.perf_counter()
    kept = (f"every finished trial and training checkpoint is kept in {db}; the same command "
            "resumes from them")
    with ctrl_c(kept), engine, progress_bar(as_json) as progress:
        report = sac_study(study, db, out, variants=chosen, executor=engine,
                           progress=StageBars(progress, quiet=as_json), **options)
    _report_line(as_json, report, db, t0)


_sac_study_command("ablation", "The strip's SAC ablation (issue 29): the paper's SAC and the "
                   "training variants of full mode (an offset range, the reward scaled to the "
                   "termination rule, phase and errors observed, rewarded for task success), "
                   "each trained per seed, its checkpoint chosen on validation trials, run at "
                   "the offsets beside the paper's stiffnesses and the best baselines; each "
                   "variant against the paper's SAC trial by trial, Holm-corrected. About 27 "
                   "CPU-hours at the defaults.")
_sac_study_command("policy-rate", "SAC's policy rate (issue 29): the paper's SAC at 10 Hz, the "
                   "rate inferred from its training time, against 5, 20 and 50 Hz, each trained "
                   "for the same environment steps, on the ablation's machinery. About 23 "
                   "CPU-hours at the defaults, less on an ablation's store (--db).")


@study_app.command("sensitivity")
def sensitivity(
    trials: Annotated[int, typer.Option("--trials", min=1, help="Trials per cell.")] = 20,
    demo: Annotated[int, typer.Option(
        "--demo", help="Teacher seed of the demonstration the cells run on.")] = 0,
    knobs: Annotated[str | None, typer.Option(
        "--knobs", help="The knobs swept, e.g. 'tremor,phase_end' (default: every declared "
        "knob); an unknown one is an error that lists them all.")] = None,
    methods: Annotated[list[str] | None, typer.Option(
        "--methods", help="The methods of each cell (repeatable, one a time: '100 basis', "
        "'1,000 basis', '10,000 basis', 'low', 'middle', 'high'; default all).")] = None,
    out: Annotated[Path, typer.Option("--out", help="Directory of report.md and figures.")
                   ] = Path("study-sensitivity"),
    workers: Workers = 2,
    db: StudyDb = None,
    as_json: Json = False,
) -> None:
    """The sensitivity sweep (issue 29): every declared knob (or those of --knobs) at each of
    its values, the others at their chosen values, for the peg's basis counts and the strip's
    three stiffnesses on one demonstration; writes OUT/report.md with the report's sensitivity
    section and figure. About 2 CPU-hours at the defaults. An interrupted run resumes from the
    store."""
    from contact_skills.experiments.studies import sensitivity as run
    from contact_skills.experiments.studies import sensitivity_settings
    from contact_skills.runtime.engines import make_executor

    chosen = None if knobs is None else tuple(k.strip() for k in knobs.split(","))
    try:
        sensitivity_settings(trials, demo, chosen, methods)  # before any work
    except ValueError as e:
        raise typer.BadParameter(str(e)) from None
    db = _study_db(db, out)
    t0 = time.perf_counter()
    kept = f"every finished trial is kept in {db}; the same command resumes from them"
    with ctrl_c(kept), make_executor(workers) as engine, progress_bar(as_json) as progress:
        report = run(db, out, trials=trials, demo_seed=demo, knobs=chosen, methods=methods,
                     workers=workers, executor=engine,
                     progress=StageBars(progress, quiet=as_json))
    _report_line(as_json, report, db, t0)


@study_app.command("convergence")
def convergence(
    trials: Annotated[int, typer.Option(
        "--trials", min=1, help="Trials per condition and demonstration.")] = 5,
    demos: Annotated[str, typer.Option(
        "--demos", help="Teacher seeds of the demonstrations, e.g. '0,1,2'.")] = "0,1,2",
    policy_steps: Annotated[int, typer.Option(
        "--policy-steps", min=0, help="SAC steps of the strip policy the study trains (0: no "
        "policy).")] = 5_000,
    out: Annotated[Path, typer.Option("--out", help="Directory of report.md, results.json and "
                                      "the trials (OUT/trials.jsonl, resumed from).")
                   ] = Path("study-convergence"),
    workers: Workers = 2,
    check_reference: Annotated[int, typer.Option(
        "--check-reference", min=0, help="Also compare the reference with implicitfast at this "
        "many sub-steps (0: no check).")] = 0,
    as_json: Json = False,
) -> None:
    """The timestep convergence study (issue 26): the same trials at several MuJoCo settings
    (sub-steps, integrator, solver) against the finest, outcome by outcome and force by force;
    writes OUT/report.md with the cheapest setting inside the declared tolerance. An
    interrupted run resumes from OUT/trials.jsonl."""
    from contact_skills.experiments import convergence as C
    from contact_skills.sim.physics import Physics

    seeds = tuple(parse_seeds(demos, "'--demos'"))
    t0 = time.perf_counter()
    kept = f"every finished trial is kept in {out / 'trials.jsonl'}; the same command resumes"
    with ctrl_c(kept), progress_bar(as_json) as progress:
        bars = StageBars(progress, quiet=as_json)
        result = C.run_study(out, trials=trials, teachers=seeds, policy_steps=policy_steps,
                             workers=workers, progress=bars)
        check = None if not check_reference else C.run_study(
            out, trials=trials, teachers=seeds, settings=(Physics(check_reference), C.REFERENCE),
            reference=Physics(check_reference), policy_steps=policy_steps, workers=workers,
            progress=bars)
    settings = [*C.SETTINGS, *([Physics(check_reference)] if check else [])]
    C.write_report(out, result, C.unprobed_speed(out, settings, seeds[0]), check)
    emit(as_json, {"report": str(out / "report.md"), "choice": result["choice"],
                   "seconds": time.perf_counter() - t0},
         lambda c: c.print(f"report: {out / 'report.md'} (choice: {result['choice']})",
                           markup=False, highlight=False))


@study_app.command("cost")
def cost(
    sample: Annotated[int, typer.Option(
        "--sample", min=1, help="Trials per task whose CPU-seconds are measured.")] = 10,
    train_steps: Annotated[int, typer.Option(
        "--train-steps", min=200, help="Steps of the SAC training whose CPU-seconds per step "
        "are measured.")] = 1_500,
    out: Annotated[Path, typer.Option("--out", help="Directory of report.md.")
                   ] = Path("study-cost"),
    workers: Workers = 2,
    as_json: Json = False,
) -> None:
    """What full, paper and quick mode cost, predicted (issue 26): the trials of every stage
    counted from the mode's settings, times the CPU-seconds of a sample of trials and of a
    short SAC training measured now; writes OUT/report.md."""
    from contact_skills.experiments import Settings
    from contact_skills.experiments import cost as C

    measured = C.measure(out, sample=sample, train_steps=train_steps, workers=workers)
    modes = {"full mode": Settings(), "paper mode": Settings.paper_mode(),
             "quick mode (a smoke run)": Settings.quick_mode()}
    report = C.write_report(out, measured, modes)
    full = C.predict(modes["full mode"], measured)
    emit(as_json, {"report": str(report), "full_cpu_hours": full["cpu_hours"],
                   "full_wall_hours": full["wall_hours"]},
         lambda c: c.print(f"report: {report}; full mode {full['cpu_hours']:.1f} CPU-hours",
                           markup=False, highlight=False))
