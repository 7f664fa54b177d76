"""Stiffness sources: what sets ``K = diag(K^p, K^o)`` during an execution.

The execution loop (:meth:`~contact_skills.runtime.execution.Execution.run_with`) asks its source
for a stiffness every ``period`` control cycles (once, at the start, when ``period`` is ``None``)
and moves toward it through the gain limiter, so every source obeys the paper's range and rate
limits. A source is picklable: trials run in worker processes.

- :class:`FixedStiffness`: one ``K`` for the whole episode (the paper's low/middle/high).
- :class:`contact_skills.rl.policy.PolicyStiffness`: a trained SAC policy (paper Sec. V), which
  maps the observed state to ``K`` at its policy rate.

- :class:`contact_skills.runtime.schedule.ThresholdSchedule`: the hand-written baseline.

Every source describes itself as JSON-ready data (:meth:`StiffnessSource.description`, with its
``kind``), which is what an episode's record keeps of it; :func:`stiffness_source` builds the
source back from a description, finding its class by ``kind`` in :data:`SOURCES`. The registry
names classes by import string, as the task registry (:data:`~contact_skills.runtime.task.TASKS`)
and Gymnasium's entry points do: a layer below the policy's (the store, regenerating a SAC
episode) builds a policy without importing the learner, and a new kind is
:func:`register_source` away.
"""

from __future__ import annotations

import abc
import importlib
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from contact_skills.runtime.execution import Execution
    from contact_skills.runtime.task import Task

__all__ = ["SOURCES", "FixedStiffness", "StiffnessSource", "parse_stiffness", "register_source",
           "stiffness_source"]


def parse_stiffness(K: ArrayLike) -> NDArray[np.float64]:
    """``K`` as six values: ``(K^p, K^o)`` (isotropic) or ``(Kx, Ky, Kz, Krx, Kry, Krz)``,
    finite and positive; ``ValueError`` otherwise."""
    a = np.asarray(K, dtype=float).ravel()
    if a.shape == (2,):
        a = np.repeat(a, 3)
    if a.shape != (6,) or not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise ValueError(f"a stiffness is (Kp, Ko) or six positive values, got {K!r}")
    return a


class StiffnessSource(abc.ABC):
    """Sets the stiffness of an execution (module docstring)."""

    kind: ClassVar[str]
    """The source's name in :data:`SOURCES` (the ``kind`` of its description)."""

    period: int | None = None
    """Control cycles between requests; ``None``: one request, at the start."""

    @abc.abstractmethod
    def description(self) -> dict[str, Any]:
        """``{"kind": ..., **arguments}``, JSON-ready: :func:`stiffness_source` of it is an
        equal source."""

    @abc.abstractmethod
    def initial(self, task: Task) -> NDArray[np.float64]:
        """The stiffness (6,) an episode of ``task`` starts at (inside ``task.limits``)."""

    @abc.abstractmethod
    def request(self, execution: Execution) -> NDArray[np.float64]:
        """The stiffness (6,) to move toward from the current cycle of ``execution`` on."""

    @property
    @abc.abstractmethod
    def label(self) -> str:
        """A short name for tables, e.g. ``"K = 600,13"``."""

    def trial_options(self) -> dict[str, Any]:
        """Execution settings the source was made for (e.g. a policy's wrench low-pass), which a
        trial run with it must use; none by default."""
        return {}


class FixedStiffness(StiffnessSource):
    """One stiffness for the whole episode.

    Parameters
    ----------
    K
        ``(K^p, K^o)`` or six values (N/m, Nm/rad).
    """

    kind = "fixed"

    def __init__(self, K: ArrayLike) -> None:
        self.K = parse_stiffness(K)

    def description(self) -> dict[str, Any]:
        return {"kind": self.kind, "K": self.K.tolist()}

    def initial(self, task: Task) -> NDArray[np.float64]:
        return self.K.copy()

    def request(self, execution: Execution) -> NDArray[np.float64]:
        return self.K

    @property
    def label(self) -> str:
        K = self.K
        isotropic = np.all(K[:3] == K[0]) and np.all(K[3:] == K[3])
        return "K = " + ",".join(f"{k:g}" for k in (K[::3] if isotropic else K))

    def __repr__(self) -> str:
        return f"FixedStiffness({self.K.tolist()})"


SOURCES: dict[str, str] = {
    "fixed": "contact_skills.runtime.stiffness:FixedStiffness",
    "schedule": "contact_skills.runtime.schedule:ThresholdSchedule",
    "policy": "contact_skills.rl.policy:PolicyStiffness",
}
"""Stiffness source kind -> ``"module:Class"`` (module docstring)."""


def register_source(kind: str, entry_point: str) -> None:
    """Make :func:`stiffness_source` build ``kind`` with the class at ``entry_point``
    (``"module:Class"``, a :class:`StiffnessSource` whose ``kind`` is ``kind``)."""
    if kind in SOURCES and SOURCES[kind] != entry_point:
        raise ValueError(f"the stiffness source {kind!r} is {SOURCES[kind]} already")
    SOURCES[kind] = entry_point


def stiffness_source(description: Mapping[str, Any]) -> StiffnessSource:
    """The stiffness source a :meth:`~StiffnessSource.description` describes: the one place
    a source is built from data (a stored episode, a command line). ``ValueError`` for an
    unknown kind (listing the known ones) or arguments the source does not take or rejects."""
    arguments = dict(description)
    kind = arguments.pop("kind", None)
    if kind not in SOURCES:
        raise ValueError(f"unknown stiffness source {kind!r}; known: {', '.join(sorted(SOURCES))}")
    module, _, name = SOURCES[kind].partition(":")
    cls = getattr(importlib.import_module(module), name)
    try:
        return cls(**arguments)
    except TypeError as e:
        raise ValueError(f"a {kind} stiffness source cannot take {sorted(arguments)}: {e}"
                         ) from None
