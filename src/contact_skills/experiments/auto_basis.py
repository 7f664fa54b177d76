"""Stage 6 of :func:`~contact_skills.experiments.reproduction.reproduce` (the paper's future
work): the peg's basis count chosen automatically (:func:`stage_auto_basis`); its success is
reported next to the fixed counts."""

from __future__ import annotations

from typing import Any

from contact_skills.experiments.conditions import Condition, run_condition, stiffness_label
from contact_skills.experiments.dmps import fit_errors, fitted_dmp
from contact_skills.experiments.settings import PEG, Progress, Settings, quiet
from contact_skills.storage.store import Store

__all__ = ["stage_auto_basis"]


def _score(errors: dict[str, float]) -> float:
    """Reproduction error of pose and wrench as one number: each RMS error over the paper's
    ``e_term`` for its element (0.01 m, 0.1 rad, 3 N, 1 Nm; the reward's normalisation, eq. 29)."""
    from contact_skills.runtime.execution import TerminationRule

    e = TerminationRule()
    return (errors["position_rmse"] / e.position + errors["orientation_rmse"] / e.orientation
            + errors["force_rmse"] / e.force + errors["torque_rmse"] / e.moment)


def stage_auto_basis(store: Store, dmps: dict[str, Any], settings: Settings, *,
                     workers: int = 1, progress: Progress = quiet) -> dict[str, Any]:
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
        dmp_id, _ = fitted_dmp(store, demo_id, n, quiet)
        dmp = store.get_dmp(dmp_id)
        errors = fit_errors(store, dmp_id)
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
    result = run_condition(store, Condition(stiffness_label(K), PEG, pick["dmp_id"], K), settings,
                           workers=workers, progress=progress)
    return {"grid": grid, "picked": pick["n_basis"], "picked_dmp_id": pick["dmp_id"],
            "any_passing": bool(passing), "margin": settings.auto_margin, "result": result}
