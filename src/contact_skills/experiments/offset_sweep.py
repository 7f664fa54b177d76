"""Stage 5 of :func:`~contact_skills.experiments.reproduction.reproduce` (beyond the paper):
success against the offset, per strip method."""

from __future__ import annotations

from typing import Any

from contact_skills.experiments.fixed_stiffness import fixed_strip_rows
from contact_skills.experiments.rows import demos_at, run_rows
from contact_skills.experiments.sac import sac_row
from contact_skills.experiments.settings import Progress, Settings, quiet
from contact_skills.storage.store import Store

__all__ = ["stage_offset_sweep"]


def stage_offset_sweep(store: Store, dmps: dict[str, Any], sac: dict[str, Any],
                       settings: Settings, *, workers: int = 1,
                       progress: Progress = quiet) -> list[dict[str, Any]]:
    """Stage 5 (beyond the paper): each strip method (the paper's three, SAC and every SAC
    variant) at every offset of ``sweep_offsets``: at the table's 0 and 1 mm on every
    demonstration, at the others on the first ``sweep_demos``."""
    rows = []
    for off in settings.sweep_offsets:
        n = demos_at(settings, off)
        rows += fixed_strip_rows(dmps, settings, off, n)
        rows.append(sac_row(dmps, settings, sac, off, demos=n))
        rows += [sac_row(dmps, settings, v, off, method=v["method"], demos=n)
                 for v in sac.get("variants", [])]
    return run_rows(store, rows, settings, workers=workers, progress=progress)
