"""``check``: which FCI limits a DMP's motion would violate, predicted from its reference alone,
before anything runs on a robot."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from contact_skills.cli.common import DEFAULT_DB, Db, Json, emit, open_store, parse_stiffness

__all__ = ["check"]


def check(
    dmp: Annotated[int, typer.Option("--dmp", help="DMP id to check.")],
    stiffness: Annotated[str | None, typer.Option(
        "--stiffness", help="Also predict the admittance response to F_d at this stiffness "
        "('Kp,Ko' or six values).")] = None,
    margin: Annotated[float, typer.Option(
        help="Fraction of the FCI limits that counts as a violation.")] = 0.8,
    plot: Annotated[Path | None, typer.Option(
        "--plot", help="Write the check plot (PNG) here.")] = None,
    robot: Annotated[str, typer.Option(
        "--robot", help="Whose FCI limits: panda (the paper's) or fr3 (an address after a "
        "colon, as execute --robot takes it, is ignored).")] = "panda",
    db: Db = DEFAULT_DB,
    as_json: Json = False,
) -> None:
    """Predict from the reference alone which FCI limits a DMP's motion would violate, and when
    (before anything runs on a robot). Exits 1 when a violation is predicted."""
    from contact_skills.experiments.plots import plot_check
    from contact_skills.runtime import get_task
    from contact_skills.runtime.check import check_dmp

    if not 0 < margin <= 1:
        raise typer.BadParameter(f"must be in (0, 1], got {margin}", param_hint="'--margin'")
    with open_store(db) as store:
        task = store.dmp_info(dmp)["task"]
        module = get_task(task)
        K = None if stiffness is None else parse_stiffness(stiffness, module.limits)
        result = check_dmp(store.get_dmp(dmp), module, K, margin=margin,
                           robot=robot.partition(":")[0])
    if plot is not None:
        plot_check(result, plot)
    out = {"dmp": dmp, "task": task, "ok": result.ok, **result.summary(),
           "plot": None if plot is None else str(plot)}
    emit(as_json, out, lambda c: c.print(result.verdict, markup=False, highlight=False))
    if not result.ok:
        raise typer.Exit(1)
