"""The baselines stage of :func:`~contact_skills.experiments.reproduction.reproduce` (issue 12):
the best constant stiffness and the best threshold schedule
(:mod:`contact_skills.experiments.baselines`' searches), chosen on validation trials (seed
``seed + 2``) and run on the test trials at every offset, so that SAC is judged against them
and not only against the paper's three."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from contact_skills.experiments.conditions import Condition, stiffness_label
from contact_skills.experiments.dmps import dmp_ids, learning_basis, teacher_seeds
from contact_skills.experiments.rows import demos_at, run_rows, table_row
from contact_skills.experiments.settings import PEG, STRIP, TRIALS, Progress, Settings, quiet
from contact_skills.storage.store import Store

__all__ = ["stage_baselines"]


def _baseline_search(store: Store, dmps: dict[str, Any], settings: Settings, task: str,
                     n_basis: int, kind: str, cache: Path, workers: int,
                     progress: Progress) -> dict[str, Any]:
    """One search of :mod:`contact_skills.experiments.baselines` (``kind``: ``"constant"`` or
    ``"schedule"``, over the task's default grid) on the first demonstration's DMP, or its result
    saved in ``cache`` by a run with the same DMP, grid and settings (the searches store no
    episodes: an interrupted run would otherwise redo them)."""
    from contact_skills.experiments import baselines
    from contact_skills.runtime.executor import count_reused
    from contact_skills.storage.persistence import write_text

    dmp_id = dmps[task]["dmps"][str(n_basis)]["dmp_id"]
    search = baselines.grid_constant if kind == "constant" else baselines.grid_schedule
    grid = (baselines.CONSTANT_GRIDS if kind == "constant" else baselines.SCHEDULE_GRIDS)[task]
    # the grid is part of the key: a search saved with another grid is not this one
    key = json.dumps({"task": task, "kind": kind, "dmp_id": dmp_id, "seed": settings.seed,
                      "trials": settings.validation_trials, "grid": grid._asdict(),
                      "wrench_cutoff": settings.wrench_cutoff}, sort_keys=True)
    saved = json.loads(cache.read_text()) if cache.exists() else {}
    if key in saved:
        count_reused(workers, [f for cell in saved[key]["cells"]
                               for f in cell.get("cpu_seconds", [None] * cell["n"])])
        return saved[key]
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
                    workers: int = 1, progress: Progress = quiet) -> dict[str, Any]:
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
        n = learning_basis(settings, task)
        searches = {kind: _baseline_search(store, dmps, settings, task, n, kind, cache, **kw)
                    for kind in ("constant", "schedule")}
        constant = searches["constant"]["cells"][searches["constant"]["best"]]["params"]["K"]
        schedule = searches["schedule"]["cells"][searches["schedule"]["best"]]["params"]
        methods = [(f"best constant {stiffness_label(constant)}", tuple(constant), None),
                   (searches["schedule"]["label"], tuple(schedule["free"]), schedule)]
        if task == PEG:
            methods.insert(0, (stiffness_label(peg_in_hole.STIFFNESS), tuple(peg_in_hole.STIFFNESS),
                               None))
        offsets = settings.sweep_offsets if task == STRIP else settings.peg_offsets
        ids, seeds = dmp_ids(dmps, task, n), teacher_seeds(dmps, task)
        at = {off: demos_at(settings, off, settings.baseline_demos) for off in offsets}
        rows = run_rows(store, [table_row([Condition(m, task, i, K, off, schedule=sch)
                                           for i in ids[:at[off]]], seeds[:at[off]])
                                for off in offsets for m, K, sch in methods], settings, **kw)
        out[task] = {"n_basis": n, "searches": searches, "rows": rows}
    return out
