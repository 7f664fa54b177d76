"""``contact-skills study ...``: the studies beyond ``reproduce``
(:mod:`contact_skills.experiments.studies`), one command each, resumable from the store like
``reproduce``, whose stage bars (:class:`~contact_skills.cli.stage_bars.StageBars`) they share.
The app (:mod:`contact_skills.cli.app`) adds this group as ``study``, and its error handling
applies."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from contact_skills.cli.common import Json, Workers, ctrl_c, emit, parse_seeds, progress_bar
from contact_skills.cli.stage_bars import StageBars

__all__ = ["study_app"]

study_app = typer.Typer(name="study", no_args_is_help=True, rich_markup_mode="markdown",
                        help="Studies beyond reproduce, each regenerating one results document "
                             "from the store (task-fidelity, convergence, cost).")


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
    db: Annotated[Path | None, typer.Option(
        "--db", dir_okay=False, help="SQLite database file (default: OUT/study.db, a store of "
        "the study's own, so that nothing an earlier model stored is reused).")] = None,
    as_json: Json = False,
) -> None:
    """Table I's fixed-stiffness rows (peg basis counts, strip stiffnesses at 0 and 1 mm) on
    every demonstration, with robot errors split by whether the task was done, and the
    sensitivity cells of the task knobs (issue 25); writes OUT/report.md. An interrupted run
    resumes from the store."""
    from contact_skills.experiments.studies import task_fidelity as run
    from contact_skills.runtime.engines import make_executor

    seeds = tuple(parse_seeds(demos, "'--demos'"))
    if db is None:
        out.mkdir(parents=True, exist_ok=True)
        db = out / "study.db"
    t0 = time.perf_counter()
    kept = f"every finished trial is kept in {db}; the same command resumes from them"
    with ctrl_c(kept), make_executor(workers) as engine, progress_bar(as_json) as progress:
        report = run(db, out, trials=trials, demo_seeds=seeds, workers=workers, executor=engine,
                     progress=StageBars(progress, quiet=as_json))
    emit(as_json, {"report": str(report), "db": str(db), "seconds": time.perf_counter() - t0},
         lambda c: c.print(f"report: {report}", markup=False, highlight=False))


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
