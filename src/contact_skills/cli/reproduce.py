"""``reproduce``: the whole paper, stage by stage, resumable from the store, ending in
OUT/report.md (:func:`contact_skills.experiments.reproduce`), with its stages' progress as
:class:`~contact_skills.cli.stage_bars.StageBars`."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated, Any

import typer

from contact_skills.cli.common import (
    DEFAULT_DB,
    Db,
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

__all__ = ["reproduce"]


def reproduce(
    quick: Annotated[bool, typer.Option(
        "--quick", help="A smoke run, not a reproduction: 1-2 trials per condition and a short "
        "SAC training (a few minutes on 2 cores); the report says so.")] = False,
    paper: Annotated[bool, typer.Option(
        "--paper", help="The paper's counts and nothing beyond: one demonstration, one SAC "
        "training, 100 trials per condition, no sensitivity sweep.")
    ] = False,
    out: Annotated[Path, typer.Option("--out", help="Directory of report.md and figures.")
                   ] = Path("reproduce"),
    sac_seeds: Annotated[str | None, typer.Option(
        "--sac-seeds", help="SAC's training seeds, one run each, e.g. '1,11,21' (default: 1 "
        "in quick and paper mode, 1,11,21 in full mode); every SAC row pools them.")] = None,
    sac_peg: Annotated[bool | None, typer.Option(
        "--sac-peg/--no-sac-peg", help="Also train SAC on peg-in-hole (each of --sac-seeds) and "
        "run it at the peg's offsets beside the peg's baselines (default: in full mode "
        "only).")] = None,
    workers: Workers = 2,
    concurrent_trainings: Annotated[int, typer.Option(
        "--concurrent-trainings", min=1, help="SAC trainings run at once, each using about "
        "one core, beside the trial stages' workers (default 1: one after the other): "
        "processes of their own, or with --executor ray Ray tasks of one CPU each.")] = 1,
    executor: Engine = "processes",
    ray_address: RayAddress = None,
    db: Db = DEFAULT_DB,
    as_json: Json = False,
) -> None:
    """Reproduce the paper: demonstrations, DMP fits, the basis sweep, fixed stiffness and SAC on
    the strip (original and 1 mm offset), an offset sweep and the automatic basis count, then
    write OUT/report.md with the table and figures. An interrupted run resumes where it stopped
    (finished stages are reused from the store; every trial is stored as it finishes). Shows the
    stage, and each condition's trials done / total with an ETA."""
    from contact_skills.experiments import Settings
    from contact_skills.experiments import reproduce as run_all

    if quick and paper:
        raise typer.BadParameter("choose one of --quick and --paper", param_hint="'--paper'")
    overrides: dict[str, Any] = {"concurrent_trainings": concurrent_trainings}
    if sac_seeds is not None:
        overrides["sac_seeds"] = tuple(parse_seeds(sac_seeds, "'--sac-seeds'"))
    if sac_peg is not None:
        overrides["sac_peg"] = sac_peg
    settings = Settings.of_mode(quick, paper, **overrides)
    try:
        settings.check_sac_seeds()
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint="'--sac-seeds'") from None
    engine = executor_from_options(executor, workers, ray_address)
    t0 = time.perf_counter()
    kept = (f"every finished trial, stage and training checkpoint is kept in {db}; the same "
            "command resumes from them")
    with ctrl_c(kept), engine, progress_bar(as_json) as progress:
        report = run_all(db, out, settings=settings, workers=workers, executor=engine,
                         progress=StageBars(progress, quiet=as_json))
    result = {"report": str(report), "quick": quick, "paper": paper,
              "sac_seeds": list(settings.sac_seeds), "db": str(db),
              "seconds": time.perf_counter() - t0}
    emit(as_json, result, lambda c: c.print(f"report: {report}", markup=False, highlight=False))
