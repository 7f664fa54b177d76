"""Stage 4 of :func:`~contact_skills.experiments.reproduction.reproduce`: SAC, trained, its
checkpoint chosen, evaluated.

The paper's SAC is trained on the first demonstration's strip DMP
(:func:`contact_skills.rl.train.train`, 40,000 steps in full mode) once per training seed
(``sac_seeds``, trials of that seed); each run's checkpoint is chosen on validation trials (seed
``seed + 2``, :func:`_choose_checkpoint`), then evaluated on the *same* trials as the fixed
stiffnesses (seed ``seed``: held out from training and choice) on every demonstration's DMP,
original and offset (:func:`sac_row`). Beyond the paper: SAC on peg-in-hole too (``sac_peg``),
and training variants (``sac_variants``: shifted set-ups, the reward scaled to the termination
rule, more observations), each evaluated beside the paper's SAC at every offset (the ablation).
An interrupted training resumes from its last checkpoint
(:mod:`contact_skills.experiments.trainings`). With the tensorboard package, each checkpoint's
validation successes go to its run's TensorBoard folder (``validation/success_rate`` at the
checkpoint's step, beside the training's own scalars), from the counts the choice made."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from contact_skills.experiments.baselines import validation_seed
from contact_skills.experiments.conditions import Condition, run_conditions
from contact_skills.experiments.dmps import dmp_ids, learning_basis, sac_dmp, teacher_seeds
from contact_skills.experiments.rows import TABLE_OFFSETS, Row, aggregate, demos_at, run_rows
from contact_skills.experiments.settings import (
    PAPER_SAC_VARIANT,
    PEG,
    STRIP,
    Progress,
    SacVariant,
    Settings,
    quiet,
)
from contact_skills.experiments.trainings import log_validation, trained_run
from contact_skills.storage.store import Store

__all__ = ["sac_row", "stage_sac"]


def sac_row(dmps: dict[str, Any], settings: Settings, sac: dict[str, Any], offset_y: float,
            method: str = "SAC", task: str = STRIP, demos: int | None = None) -> Row:
    """The row (its conditions and how to make it, for
    :func:`~contact_skills.experiments.rows.run_rows`) of the policies of every training seed
    (``sac["runs"]``, each its chosen checkpoint) on every demonstration's DMP of ``task`` (the
    first ``demos`` if given) at ``offset_y``: one row pooling them, with ``per_train_seed``
    (each seed's counts over the demonstrations) and the spread of its rates."""
    from contact_skills.runtime import get_task

    ids = dmp_ids(dmps, task, learning_basis(settings, task))[:demos]
    seeds = teacher_seeds(dmps, task)[:demos]
    K0 = tuple(float(k) for k in get_task(task).stiffness)
    conds = [Condition(method, task, i, K0, offset_y, policy_id=int(run["checkpoint_id"]))
             for run in sac["runs"] for i in ids]

    def make(summaries: list[dict[str, Any]]) -> dict[str, Any]:
        row = aggregate(summaries, seeds * len(sac["runs"]))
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
              workers: int = 1, progress: Progress = quiet) -> dict[str, Any]:
    """Stage 4: train the paper's SAC on the first demonstration's strip DMP, once per training
    seed of ``sac_seeds`` (or resume / reuse the stored runs), choose each run's checkpoint on
    validation trials (:func:`_choose_checkpoint`), then evaluate those on the fixed
    stiffnesses' trials of every demonstration's DMP, original and 1 mm offset. The first
    seed's run is also given at the top level (``run_id``, ``checkpoint_id``...: the figures
    draw from it); ``runs`` lists every seed's, ``variants`` the runs of every variant of
    ``sac_variants`` (beyond the paper; evaluated in the offset sweep). With ``sac_peg`` the
    same on peg-in-hole under ``"peg"``, evaluated at ``peg_offsets`` (``"peg"["evaluations"]``,
    the variants' rows in ``"peg"["variant_rows"]``; beyond 0 and 1 mm on the first
    ``sweep_demos`` demonstrations, :func:`~contact_skills.experiments.rows.demos_at`)."""
    settings.check_sac_seeds()
    kw = {"workers": workers, "progress": progress}
    sac = _sac_task(store, dmps, settings, STRIP, run_root, **kw)
    sac["evaluations"] = run_rows(store, [sac_row(dmps, settings, sac, off)
                                          for off in TABLE_OFFSETS], settings, **kw)
    if settings.sac_peg:
        peg = _sac_task(store, dmps, settings, PEG, run_root, **kw)
        peg["evaluations"] = run_rows(
            store, [sac_row(dmps, settings, peg, off, task=PEG, demos=demos_at(settings, off))
                    for off in settings.peg_offsets], settings, **kw)
        peg["variant_rows"] = run_rows(
            store, [sac_row(dmps, settings, v, off, method=v["method"], task=PEG,
                            demos=demos_at(settings, off))
                    for v in peg["variants"] for off in settings.peg_offsets], settings, **kw)
        sac["peg"] = peg
    return sac


def _sac_run(store: Store, dmps: dict[str, Any], settings: Settings, task: str, seed: int,
             run_root: Path, *, variant: SacVariant = PAPER_SAC_VARIANT,
             workers: int = 1, progress: Progress = quiet) -> dict[str, Any]:
    """One training seed's run of :func:`stage_sac` on ``task`` (of ``variant``): trained (or
    resumed, or reused) and its checkpoint chosen on validation trials, whose counts go to the
    run's TensorBoard folder (``tensorboard``: its path, ``None`` without the package)."""
    run_id = trained_run(store, dmps, settings, task, seed, run_root, variant=variant,
                         progress=progress)
    curve = store.learning_curve(run_id)
    checkpoint, validation = _choose_checkpoint(store, dmps, settings, task, run_id,
                                                workers=workers, progress=progress)
    logs = log_validation(store.get_training_run(run_id)["config"]["run_dir"], validation)
    return {"run_id": run_id, "checkpoint_id": checkpoint["id"],
            "tensorboard": None if logs is None else str(logs),
            "steps": int(checkpoint["step"]), "validation": validation,
            "validation_seed": validation_seed(settings.seed), "episodes": len(curve["step"]),
            "train_seed": seed, "train_demo_seed": teacher_seeds(dmps, task)[0]}


def _choose_checkpoint(store: Store, dmps: dict[str, Any], settings: Settings, task: str,
                       run_id: int, *, workers: int = 1, progress: Progress = quiet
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
    dmp_id = sac_dmp(dmps, settings, task)
    K0 = tuple(float(k) for k in get_task(task).stiffness)
    conds = [Condition("SAC validation", task, dmp_id, K0, policy_id=int(cp["id"]))
             for cp in checkpoints]
    rows = [{"checkpoint_id": int(cp["id"]), "step": int(cp["step"]),
             "successes": r["successes"], "n": r["n"]}
            for cp, r in zip(checkpoints, run_conditions(store, conds, vset, workers=workers,
                                                         progress=progress), strict=True)]
    best = max(range(len(rows)), key=lambda i: (rows[i]["successes"], rows[i]["step"]))
    return checkpoints[best], rows
