"""The paper's experiments and the studies beyond them: Table I, the sensitivity sweeps, the
baselines, the report and its figures.

The package exports what the command line drives: :func:`reproduce`, its :class:`Settings` and
the progress labels' prefixes :data:`TRIALS` and :data:`BACKGROUND`. They are loaded on first
use, so that importing one module of the package (a figure, a study) does not import the whole
pipeline with it."""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from contact_skills.experiments.pipeline import BACKGROUND, TRIALS, Settings, reproduce

__all__ = ["BACKGROUND", "TRIALS", "Settings", "reproduce"]

_HOMES = {"BACKGROUND": "contact_skills.experiments.pipeline",
          "TRIALS": "contact_skills.experiments.pipeline",
          "Settings": "contact_skills.experiments.pipeline",
          "reproduce": "contact_skills.experiments.pipeline"}


def __getattr__(name: str) -> Any:
    if name not in _HOMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(import_module(_HOMES[name]), name)
