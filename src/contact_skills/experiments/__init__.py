"""The paper's experiments and the studies beyond them: Table I, the sensitivity sweeps, the
baselines, the report and its figures.

The package exports what the command line drives: :func:`reproduce`, its :class:`Settings` and
the progress labels' prefixes :data:`TRIALS` and :data:`BACKGROUND`. They are loaded on first
use, so that importing one module of the package (a figure, a study) does not import every stage
with it.

The modules, from the bottom up: :mod:`.settings` (what a run runs), :mod:`.conditions` (the
experimental groups, run or reused from the store), :mod:`.rows` (a table row over the
demonstrations), the stages (:mod:`.dmps`, :mod:`.fixed_stiffness`, :mod:`.sac` with the
trainings of :mod:`.trainings`, :mod:`.ray_trainings` and :mod:`.background_trainings`,
:mod:`.offset_sweep`, :mod:`.baseline_stage`, :mod:`.auto_basis`, :mod:`.sensitivity`,
:mod:`.apparent_mass`), :mod:`.accounting` (CPU-seconds), :mod:`.figures` and :mod:`.report`,
and :mod:`.reproduction`, which runs them all. Beside them: the baselines' searches
(:mod:`.baselines`), the knobs (:mod:`.knobs`), the studies (:mod:`.studies`, :mod:`.cost`,
:mod:`.convergence`) and the plots (:mod:`.plots`)."""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from contact_skills.experiments.reproduction import reproduce
    from contact_skills.experiments.settings import BACKGROUND, TRIALS, Settings

__all__ = ["BACKGROUND", "TRIALS", "Settings", "reproduce"]

_HOMES = {"BACKGROUND": "contact_skills.experiments.settings",
          "TRIALS": "contact_skills.experiments.settings",
          "Settings": "contact_skills.experiments.settings",
          "reproduce": "contact_skills.experiments.reproduction"}


def __getattr__(name: str) -> Any:
    if name not in _HOMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(import_module(_HOMES[name]), name)
