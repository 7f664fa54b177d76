"""What decides an episode and what came of it: :class:`EpisodeSpec` and :class:`TrialResult`.

An :class:`EpisodeSpec` is built once, where a run starts (a command, a stage of the
experiments, an environment's reset), and travels with the episode: a rig
(:mod:`~contact_skills.runtime.rig`) begins the episode from it, the result carries it, and
storing the episode (:func:`contact_skills.storage.persistence.save`) reads everything it keeps
from it. Regenerating a stored simulated episode is running its spec again.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from contact_skills.dmp import ContactDMP
    from contact_skills.runtime.execution import EpisodeRecord
    from contact_skills.runtime.stiffness import StiffnessSource
    from contact_skills.runtime.task import Task, TrialSample

__all__ = ["ERROR_IS_FAILURE", "SIMULATED", "EpisodeSpec", "TrialResult", "failure_label"]

SIMULATED = "simulated"
"""The rig name of the simulation (:class:`~contact_skills.runtime.sim_rig.SimRig`); any other
rig is a real robot's, whose episodes cannot be re-run."""

ERROR_IS_FAILURE = True
"""Whether a trial that ended in a robot error fails, whatever the task's own criterion says (a
declared knob, ``error_is_failure``). The paper labels every episode finished, terminated or
error ("if an error such as joint discontinuity occurs and robot is stopped during moving, the
status is labeled as error", Sec. V, reward -100) and says of 10,000 basis functions that they
"can cause errors when used on the robot (joint acceleration discontinuity error)": its 50 % are
those errors, so an error is a failure. ``False`` is the peg's depth criterion read alone, the
earlier judge (the strip's own criterion already asks for a finished episode)."""


@dataclass(frozen=True, eq=False)
class EpisodeSpec:
    """Everything that decides one episode (module docstring).

    ``task`` carries its parameters; ``dmp`` is the skill (``dmp_id`` its id in the store, if it
    is stored there); ``source`` sets the stiffness (``policy_id``: the store's id of a policy's
    checkpoint); trial ``trial`` of a run seeded ``seed`` draws the variation; ``offset`` (m, 3)
    is the paper's shifted base frame; ``options`` are the rig's settings of the trial, the
    declared knobs among them (for the simulation
    :func:`~contact_skills.runtime.sim_rig.start_trial`'s keyword arguments besides ``offset``);
    ``condition`` names the experimental group; ``rig`` is where the episode ran
    (:data:`SIMULATED` or a robot's name; the rig sets it).

    Two specs are the same episode when their :meth:`description` is equal (the DMP stands by
    its id, the source by its description); ``==`` is identity, as the DMP and the source have
    no value equality.
    """

    task: Task
    dmp: ContactDMP = field(repr=False)
    source: StiffnessSource
    seed: int = 0
    trial: int = 0
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    options: Mapping[str, Any] = field(default_factory=dict)
    dmp_id: int | None = None
    policy_id: int | None = None
    condition: str = ""
    rig: str = SIMULATED

    def __post_init__(self) -> None:
        off = np.asarray(self.offset, dtype=float)
        if off.shape != (3,) or not np.all(np.isfinite(off)):
            raise ValueError(f"an offset is three finite values (m), got {self.offset!r}")
        if int(self.trial) != self.trial or self.trial < 0:
            raise ValueError(f"a trial index is a whole number >= 0, got {self.trial!r}")
        if "offset" in self.options:
            raise ValueError("the offset is the spec's own field, not one of its options")
        object.__setattr__(self, "offset", tuple(float(x) for x in off))
        object.__setattr__(self, "seed", int(self.seed))
        object.__setattr__(self, "trial", int(self.trial))

    def description(self) -> dict[str, Any]:
        """What the spec says, as plain values: the task's name and parameters, the ids, the
        source's :meth:`~contact_skills.runtime.stiffness.StiffnessSource.description` and the
        other fields as they are."""
        return {"task": self.task.name, "task_params": self.task.params, "dmp_id": self.dmp_id,
                "policy_id": self.policy_id, "source": self.source.description(),
                "seed": self.seed, "trial": self.trial, "offset": self.offset,
                "options": dict(self.options), "condition": self.condition, "rig": self.rig}


def failure_label(outcome: str | None, reason: str | None, success: bool,
                  verdict: str | None = None) -> str | None:
    """The one failure vocabulary: ``None`` for a success, else ``"<outcome>: <why>"``, e.g.
    ``"terminated: Fz"``, ``"error: cartesian_reflex"``, ``"finished: off strip"`` (the task's
    ``verdict``; ``"task not done"`` when it gives none)."""
    if success:
        return None
    if outcome == "finished":
        return f"finished: {verdict or 'task not done'}"
    return f"{outcome}: {reason}" if reason else str(outcome)


@dataclass
class TrialResult:
    """One episode: its index and seed, the outcome, the task's verdict and the record.

    ``info`` holds the task's measurements (:attr:`Judgement.measurements`; a real robot's loop
    timing), ``verdict`` the task's reason for a failed task (:attr:`Judgement.reason`),
    ``cpu_seconds`` the CPU time the trial took in the process that ran it (stored with the
    episode, so that a run that reuses the trial can still count its cost; ``None`` when not
    measured). ``spec`` is what the episode ran (:class:`EpisodeSpec`) and ``sample`` the
    variation the task drew for it (``None`` on a real robot).
    """

    trial: int
    seed: int
    outcome: str | None
    reason: str | None
    success: bool
    info: dict[str, Any]
    verdict: str | None = None
    record: EpisodeRecord | None = field(default=None, repr=False)
    cpu_seconds: float | None = None
    spec: EpisodeSpec | None = field(default=None, repr=False)
    sample: TrialSample | None = field(default=None, repr=False)

    @property
    def failure(self) -> str | None:
        """:func:`failure_label` of this result."""
        return failure_label(self.outcome, self.reason, self.success, self.verdict)
