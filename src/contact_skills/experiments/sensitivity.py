"""Stage 7 of :func:`~contact_skills.experiments.reproduction.reproduce` (issue 11): each
declared knob (:data:`contact_skills.experiments.knobs.KNOBS`) swept around its chosen value."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from contact_skills.experiments.conditions import Condition, run_conditions, stiffness_label
from contact_skills.experiments.dmps import demonstrations, fitted_dmp, sac_dmp
from contact_skills.experiments.fixed_stiffness import STRIP_METHODS, strip_stiffness
from contact_skills.experiments.knobs import KNOBS, fit_options, teacher_overrides
from contact_skills.experiments.settings import PEG, STRIP, Progress, Settings, quiet
from contact_skills.storage.store import Store

__all__ = ["basis_count", "basis_label", "cells", "stage_sensitivity"]


def basis_label(n_basis: int) -> str:
    """The sweep's name of a peg method: its basis count, ``"1,000 basis"``."""
    return f"{n_basis:,} basis"


def basis_count(label: str) -> int:
    """The basis count a peg method's name (:func:`basis_label`) gives."""
    return int(label.split()[0].replace(",", ""))


def cells(settings: Settings, methods: list[tuple[str, str, Any, Any]]) -> list[tuple]:
    """The sweep's cells, ``(knob, value, task, method, dmp_id, K)`` for each swept knob of
    ``settings`` at each of its values and each of ``methods`` (``(task, name, dmp_id, K)``,
    those of ``sensitivity_methods`` if given) whose task the knob applies to."""
    if settings.sensitivity_methods is not None:
        methods = [m for m in methods if m[1] in settings.sensitivity_methods]
    swept = [k for k in KNOBS if settings.sensitivity_knobs is None
             or k.key in settings.sensitivity_knobs]
    return [(which, value, task, method, dmp_id, K) for which in swept for value in which.values
            for task, method, dmp_id, K in methods if task in which.tasks]


def stage_sensitivity(store: Store, dmps: dict[str, Any], settings: Settings, *,
                      workers: int = 1, progress: Progress = quiet) -> list[dict[str, Any]]:
    """Stage 7 (issue 11): every declared knob of :data:`~contact_skills.experiments.knobs.KNOBS`
    (those of ``sensitivity_knobs`` if given) at each of its values, every other knob at its
    chosen value, for the peg's basis counts at the paper's stiffness and the strip's three fixed
    stiffnesses, on the first demonstration, ``sensitivity_trials`` trials a cell (the same trials
    in every cell; the chosen values' cell is the table's own condition, whose first trials are
    reused). Returns one row per (knob, value, method)."""
    from contact_skills.tasks import peg_in_hole

    if settings.sensitivity_trials < 1:
        return []
    cell = replace(settings, trials=settings.sensitivity_trials)
    K_peg = tuple(peg_in_hole.STIFFNESS)
    swept = cells(settings, [(PEG, basis_label(n), dmps[PEG]["dmps"][str(n)]["dmp_id"], K_peg)
                             for n in settings.peg_basis]
                  + [(STRIP, m, sac_dmp(dmps, settings, STRIP), strip_stiffness(m))
                     for m in STRIP_METHODS])
    # the teacher knobs' demonstrations first, in parallel (they are most of the stage's
    # serial work); each cell's DMP is then fitted in cell order, as when run one by one
    taught = [i for i, (which, value, *_) in enumerate(swept)
              if which.where == "teacher" and value != which.chosen]
    demo_ids = dict(zip(taught, demonstrations(
        store, [(swept[i][2], dmps[swept[i][2]]["seed"],
                 teacher_overrides(swept[i][2], swept[i][0], swept[i][1])) for i in taught],
        workers, progress), strict=True))
    conds = []
    for i, (which, value, task, method, dmp_id, K) in enumerate(swept):
        name = stiffness_label(K) if task == PEG else method
        if value == which.chosen:  # every knob at its chosen value: the table's own cell
            conds.append(Condition(name, task, dmp_id, K))
            continue
        n = basis_count(method) if task == PEG else settings.strip_basis
        if i in demo_ids:  # the first teacher seed's demonstration by the changed arm
            dmp_id = fitted_dmp(store, demo_ids[i], n, progress)[0]
        elif which.where == "fit":  # the same demonstration, fitted with the knob's phase
            dmp_id = fitted_dmp(store, dmps[task]["demo_id"], n, progress,
                                **fit_options(which, value))[0]
        conds.append(Condition(name, task, dmp_id, K, knob=which.key, value=value))
    summaries = run_conditions(store, conds, cell, workers=workers, progress=progress)
    return [{**r, "knob": which.key, "value": value, "chosen": value == which.chosen,
             "label": method}
            for (which, value, _, method, *_), r in zip(swept, summaries, strict=True)]
