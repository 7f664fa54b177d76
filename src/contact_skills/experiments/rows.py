"""Table rows: a method's conditions on every demonstration run in one batch and pooled into one
row (the pooled counts with their spread across the demonstrations), and on how many
demonstrations a row at an offset runs."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np

from contact_skills.experiments.conditions import Condition, run_conditions
from contact_skills.experiments.settings import Progress, Settings, quiet
from contact_skills.runtime.executor import Executor
from contact_skills.storage.store import Store

__all__ = ["TABLE_OFFSETS", "Row", "aggregate", "demos_at", "run_row", "run_rows", "table_row"]

TABLE_OFFSETS = (0.0, 0.001)
"""The offsets (m, base ``+y``) of Table I's strip rows: the original and the paper's 1 mm."""


def aggregate(summaries: list[dict[str, Any]], seeds: list[int]) -> dict[str, Any]:
    """One table row from its conditions on each demonstration: the pooled counts (trials of all
    demonstrations together) with the first condition's fields, and ``per_demo`` (each
    demonstration's seed, DMP, counts and rate) with the spread of the rates across them
    (``rate_mean``, ``rate_sd``, ``rate_min``, ``rate_max``)."""
    first = summaries[0]
    n = sum(r["n"] for r in summaries)
    k = sum(r["successes"] for r in summaries)
    failures: Counter[str] = Counter()
    errors_when_done: Counter[str] = Counter()
    for r in summaries:
        failures.update(r["failures"])
        errors_when_done.update(r["successes_not_completed"])
    rates = np.array([r["success_rate"] for r in summaries], dtype=float)
    return {**first, "n": n, "successes": k, "success_rate": k / n if n else float("nan"),
            "failures": dict(failures.most_common()),
            "successes_not_completed": dict(errors_when_done.most_common()),
            "errors_before_task": sum(r.get("errors_before_task", 0) for r in summaries),
            "errors_after_task": sum(r.get("errors_after_task", 0) for r in summaries),
            "errors_task_unknown": sum(r.get("errors_task_unknown", 0) for r in summaries),
            "episode_ids": [i for r in summaries for i in r["episode_ids"]],
            "trial_successes": [k for r in summaries for k in r["trial_successes"]],
            "ran": sum(r["ran"] for r in summaries),
            "seconds": max(r["seconds"] for r in summaries),
            "per_demo": [{"demo_seed": seed, "dmp_id": r["dmp_id"], "n": r["n"],
                          "successes": r["successes"], "success_rate": r["success_rate"],
                          "episode_ids": r["episode_ids"]}
                         for seed, r in zip(seeds, summaries, strict=True)],
            "rate_mean": float(rates.mean()), "rate_sd": float(rates.std(ddof=1))
            if len(rates) > 1 else 0.0, "rate_min": float(rates.min()),
            "rate_max": float(rates.max())}


Row = tuple[list[Condition], Callable[[list[dict[str, Any]]], dict[str, Any]]]
"""A row of a stage's table before it runs: its conditions and what makes the row of their
summaries (:func:`run_rows`)."""


def table_row(conds: list[Condition], seeds: list[int]) -> Row:
    """A table row of ``conds[i]``, the same method on demonstration ``seeds[i]``'s DMP,
    :func:`aggregate`-d."""
    return conds, lambda summaries: aggregate(summaries, seeds)


def run_rows(store: Store, rows: list[Row], settings: Settings, *,
             workers: int | Executor = 1, progress: Progress = quiet) -> list[dict[str, Any]]:
    """Every row's conditions in one :func:`~contact_skills.experiments.conditions.run_conditions`
    batch, then each row made of its own summaries."""
    summaries = run_conditions(store, [c for conds, _ in rows for c in conds], settings,
                               workers=workers, progress=progress)
    out, start = [], 0
    for conds, make in rows:
        out.append(make(summaries[start:start + len(conds)]))
        start += len(conds)
    return out


def run_row(store: Store, conds: list[Condition], seeds: list[int], settings: Settings, *,
            workers: int | Executor = 1, progress: Progress = quiet) -> dict[str, Any]:
    """A table row: ``conds[i]`` (the same method on demonstration ``seeds[i]``'s DMP) run by
    :func:`~contact_skills.experiments.conditions.run_conditions` in one batch, then
    :func:`aggregate`-d."""
    return run_rows(store, [table_row(conds, seeds)], settings, workers=workers,
                    progress=progress)[0]


def demos_at(settings: Settings, offset_y: float, demos: int | None = None) -> int | None:
    """On how many of the first demonstrations a row at ``offset_y`` runs: every one (``None``)
    at :data:`TABLE_OFFSETS`, the first ``sweep_demos`` beyond them; at most ``demos``."""
    counts = [n for n in (demos, None if offset_y in TABLE_OFFSETS else settings.sweep_demos)
              if n is not None]
    return min(counts) if counts else None
