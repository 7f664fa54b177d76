"""A hand-written stiffness schedule: stiff in free space, compliant once in contact.

:class:`ThresholdSchedule` is the baseline a person would write before reaching for learning
(issue 12): track the reference stiffly while nothing touches the tool, and become compliant
once the measured contact force says the tool has met the part. It is the schedule kind of
:class:`~contact_skills.runtime.stiffness.StiffnessSource` that the stiffness module leaves open.

Design choices, and why
-----------------------
- **What it measures.** The force norm ``|F| = |(Fx, Fy, Fz)|`` of the wrench as the robot
  delivers it (:meth:`Robot.read_state`, the F/T sensor's signal path included), not the
  controller's low-passed copy: a real schedule would read the same sensor, and the force is
  a norm so that the rule needs no knowledge of the contact's direction.
- **Latching, not hysteresis.** Once ``|F|`` has passed the threshold the schedule stays at
  the contact stiffness to the end of the episode. A person keeps compliant once in contact;
  a switch back whenever the force dips (the ball rolling over a seated segment, a peg
  sliding down the chamfer) would re-stiffen the arm in the middle of the contact and make the
  next touch an impact at the free-space stiffness. A hysteresis band would need a second
  threshold to search, for a behaviour the task does not ask for.
- **The latch lives in the execution.** Whether the episode is in contact is read from the
  execution's own latest request (:attr:`Execution.K_target`, the one owner of the requested
  stiffness): it is the contact stiffness exactly when the schedule has latched. The source
  holds no per-episode state, so one object serves any number of trials in turn (the serial
  executor reuses it) and pickles as plain arrays for worker processes.
- **A switch is a ramp.** The request jumps, but the gain limiter moves ``K`` at the task's
  rate limits (the paper's 40 N/m and 1 Nm/rad per cycle), so ``K`` ramps from ``free`` to
  ``contact`` over the cycles those limits need, with the damping re-derived every cycle
  (eq. 11), exactly as any other source's request would.
- **Every cycle by default.** ``period = 1`` reads the force every 1 ms control cycle, so the
  switch starts in the cycle whose measurement passes the threshold. A longer period reads it
  only every ``period`` cycles and can miss a contact shorter than that.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_skills.runtime.stiffness import FixedStiffness, StiffnessSource, parse_stiffness

if TYPE_CHECKING:
    from contact_skills.runtime.execution import Execution
    from contact_skills.runtime.task import Task

__all__ = ["ThresholdSchedule"]


def _short(K: NDArray[np.float64]) -> str:
    """``K`` as a table's fixed stiffness writes it, without the ``"K = "`` (one format)."""
    return FixedStiffness(K).label.removeprefix("K = ")


class ThresholdSchedule(StiffnessSource):
    """``free`` stiffness until the measured force passes ``threshold``, then ``contact``.

    Parameters
    ----------
    free, contact
        Stiffness before and after contact: ``(K^p, K^o)`` or six values (N/m, Nm/rad), as
        :func:`~contact_skills.runtime.stiffness.parse_stiffness` reads them. Both must lie
        inside the task's ``limits`` (checked by :meth:`initial`): a request outside them would
        be clipped silently by the gain limiter, and the schedule would not be the one labelled.
    threshold
        The contact force (N, norm of the delivered force) that must be exceeded (strictly) to
        switch; finite and positive, so that sensor noise at rest cannot trip it at zero.
    period
        Control cycles between force readings (module docstring), at least 1.

    Raises
    ------
    ValueError
        For a stiffness that is not positive and finite of shape (2,) or (6,), a threshold that
        is not finite and positive, or a period below 1.
    """

    kind = "schedule"

    def __init__(self, free: ArrayLike, contact: ArrayLike, threshold: float,
                 period: int = 1) -> None:
        self.free = parse_stiffness(free)
        self.contact = parse_stiffness(contact)
        threshold = float(threshold)
        if not (math.isfinite(threshold) and threshold > 0.0):
            raise ValueError(f"the contact threshold must be finite and positive (N), got "
                             f"{threshold!r}")
        if int(period) != period or period < 1:
            raise ValueError(f"period must be a whole number of cycles >= 1, got {period!r}")
        self.threshold = threshold
        self.period = int(period)

    def initial(self, task: Task) -> NDArray[np.float64]:
        for name, K in (("free", self.free), ("contact", self.contact)):
            if not task.limits.contains(K):
                raise ValueError(f"the {name} stiffness {K.tolist()} is outside the gain limits "
                                 f"of {task.name}: {task.limits}")
        return self.free.copy()

    def in_contact(self, execution: Execution) -> bool:
        """Whether ``execution`` is past its contact: latched already (its latest request is the
        contact stiffness) or its measured force now exceeds the threshold."""
        if np.array_equal(execution.K_target, self.contact):
            return True
        force = execution.robot.read_state().wrench[:3]
        return bool(np.linalg.norm(force) > self.threshold)

    def request(self, execution: Execution) -> NDArray[np.float64]:
        return self.contact if self.in_contact(execution) else self.free

    @property
    def params(self) -> dict[str, Any]:
        """The constructor's arguments, JSON-ready: ``ThresholdSchedule(**s.params)`` is ``s``
        again (for stored search results and episode metadata)."""
        return {"free": self.free.tolist(), "contact": self.contact.tolist(),
                "threshold": self.threshold, "period": self.period}

    def description(self) -> dict[str, Any]:
        return {"kind": self.kind, **self.params}

    @property
    def label(self) -> str:
        every = "" if self.period == 1 else f", every {self.period} cycles"
        return (f"schedule {_short(self.free)} -> {_short(self.contact)} at "
                f"{self.threshold:g} N{every}")

    def __repr__(self) -> str:
        return "ThresholdSchedule(" + ", ".join(f"{k}={v!r}" for k, v in self.params.items()) + ")"
