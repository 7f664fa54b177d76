"""Stages 2 and 3 of :func:`~contact_skills.experiments.reproduction.reproduce`, the paper's
fixed stiffnesses: the peg with each basis count at ``K^p = 600``, ``K^o = 13``, and the strip
at the low, middle and high stiffness on the original base frame and shifted 1 mm along base
``+y`` (Sec. VI-C), every row on every demonstration's DMP; and the strip DMP's pre-flight checks
at those three stiffnesses."""

from __future__ import annotations

from typing import Any

from contact_skills.experiments.conditions import Condition, stiffness_label
from contact_skills.experiments.dmps import dmp_ids, sac_dmp, teacher_seeds
from contact_skills.experiments.rows import TABLE_OFFSETS, Row, run_rows, table_row
from contact_skills.experiments.settings import PEG, STRIP, Progress, Settings, quiet
from contact_skills.storage.store import Store

__all__ = ["STRIP_METHODS", "fixed_strip_rows", "stage_peg_sweep", "stage_strip_fixed",
           "strip_checks", "strip_stiffness"]

STRIP_METHODS = ("low", "middle", "high")
"""The paper's fixed strip stiffnesses, by name."""


def stage_peg_sweep(store: Store, dmps: dict[str, Any], settings: Settings, *, workers: int = 1,
                    progress: Progress = quiet) -> list[dict[str, Any]]:
    """Stage 2: the peg with each basis count at the paper's ``K^p = 600``, ``K^o = 13``, on
    every demonstration."""
    from contact_skills.tasks import peg_in_hole

    K = tuple(peg_in_hole.STIFFNESS)
    rows = [table_row([Condition(stiffness_label(K), PEG, i, K) for i in dmp_ids(dmps, PEG, n)],
                      teacher_seeds(dmps, PEG)) for n in settings.peg_basis]
    return run_rows(store, rows, settings, workers=workers, progress=progress)


def strip_stiffness(method: str) -> tuple[float, ...]:
    from contact_skills.tasks import adhesive_strip as S

    return tuple({"low": S.LOW, "middle": S.MIDDLE, "high": S.HIGH}[method])


def fixed_strip_rows(dmps: dict[str, Any], settings: Settings, offset_y: float,
                     demos: int | None = None) -> list[Row]:
    """The paper's three fixed strip stiffnesses at ``offset_y``, on every demonstration (the
    first ``demos`` if given)."""
    ids = dmp_ids(dmps, STRIP, settings.strip_basis)[:demos]
    seeds = teacher_seeds(dmps, STRIP)[:demos]
    return [table_row([Condition(m, STRIP, i, strip_stiffness(m), offset_y) for i in ids],
                      seeds) for m in STRIP_METHODS]


def stage_strip_fixed(store: Store, dmps: dict[str, Any], settings: Settings, *,
                      workers: int = 1, progress: Progress = quiet) -> list[dict[str, Any]]:
    """Stage 3: the strip at the paper's fixed stiffnesses, original and 1 mm offset, on every
    demonstration."""
    rows = [r for off in TABLE_OFFSETS for r in fixed_strip_rows(dmps, settings, off)]
    return run_rows(store, rows, settings, workers=workers, progress=progress)


def strip_checks(store: Store, dmps: dict[str, Any], settings: Settings) -> dict[str, Any]:
    """Pre-flight checks of the strip DMP at the three fixed stiffnesses (``F_ext = 0``)."""
    from contact_skills.runtime.check import check_dmp
    from contact_skills.tasks import adhesive_strip as S

    dmp = store.get_dmp(sac_dmp(dmps, settings, STRIP))
    return {name: check_dmp(dmp, STRIP, K, margin=settings.auto_margin,
                            wrench_cutoff=settings.wrench_cutoff).summary()
            for name, K in (("low", S.LOW), ("middle", S.MIDDLE), ("high", S.HIGH))}
