"""A trained SAC policy as a stiffness source (paper Sec. V: the policy adapts ``K`` online).

:class:`PolicyStiffness` drives an execution exactly as the training environment does: every
``policy_period`` cycles it observes the state (:func:`contact_skills.rl.env.observe`), asks the
policy for its action (the mean action by default) and requests the action's stiffness
(:func:`contact_skills.rl.env.requested_stiffness`). A trial under a policy is therefore the
training environment's episode of the same ``(seed, trial)``, and
:func:`contact_skills.runtime.trials.run_trials` evaluates a policy like any other source.

The environment settings come from the checkpoint's training run (its ``config.json``): the
policy period, the rate-limit reading and the extra observations shape what the policy sees and
does, and the wrench low-pass is a trial option the run was trained with
(:meth:`PolicyStiffness.trial_options`). The model is loaded once per process and evaluated on
one torch thread, so its actions do not depend on the number of worker processes.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from contact_skills.rl.env import (
    DEFAULT_POLICY_PERIOD,
    observation_bounds,
    observe,
    requested_stiffness,
)
from contact_skills.runtime.stiffness import StiffnessSource

if TYPE_CHECKING:
    from contact_skills.runtime.execution import Execution
    from contact_skills.runtime.task import Task

__all__ = ["PolicyStiffness", "load_policy", "run_env_kwargs"]


def run_env_kwargs(policy_path: str | Path) -> dict[str, Any]:
    """The environment settings a checkpoint was trained with (its run's ``config.json``),
    without the offset (an evaluation chooses its own); ``{}`` if there is no run config."""
    config = Path(policy_path).parent.parent / "config.json"
    if not config.exists():
        return {}
    env = dict(json.loads(config.read_text())["env"])
    env.pop("offset", None)
    env.pop("offset_range", None)  # where training episodes were shifted, not how to act
    return env


@lru_cache(maxsize=4)
def load_policy(path: str):
    """The SAC model saved at ``path``, loaded once per process, on one torch thread."""
    import torch

    from contact_skills.rl.sac import PaperSAC

    torch.set_num_threads(1)
    return PaperSAC.load(path, device="cpu")


class PolicyStiffness(StiffnessSource):
    """The stiffness set online by a trained policy (module docstring).

    Parameters
    ----------
    checkpoint
        Path of a saved model (``model_<step>.zip`` of a training run, or any SB3 SAC save).
    deterministic
        Act with the policy's mean action (default) rather than sampling.
    settings
        Environment settings; default: those of the checkpoint's run (:func:`run_env_kwargs`).
    """

    kind = "policy"

    def __init__(self, checkpoint: str | Path, *, deterministic: bool = True,
                 settings: dict[str, Any] | None = None) -> None:
        self.checkpoint = Path(checkpoint)
        if not self.checkpoint.exists():
            raise ValueError(f"no policy at {self.checkpoint}")
        self.deterministic = bool(deterministic)
        self.settings = run_env_kwargs(self.checkpoint) if settings is None else dict(settings)
        known = {"policy_period", "rate_limit", "extra_observations", "K0", "wrench_cutoff",
                 "reward_params", "reward_scale", "completion", "nominal", "n_basis",
                 "cache_dir"}
        unknown = set(self.settings) - known
        if unknown:
            raise ValueError(f"unknown policy settings {sorted(unknown)}")
        self.period = int(self.settings.get("policy_period", DEFAULT_POLICY_PERIOD))
        self.rate_limit = self.settings.get("rate_limit", "cycle")
        self.extra_observations = tuple(self.settings.get("extra_observations", ()))
        self._low, self._high = observation_bounds(self.extra_observations)

    def description(self) -> dict[str, Any]:
        """The checkpoint and how to act; the settings are its run's, read again with it (an
        evaluation's own ``settings`` are kept too)."""
        own = self.settings != run_env_kwargs(self.checkpoint)
        return {"kind": self.kind, "checkpoint": str(self.checkpoint),
                "deterministic": self.deterministic, **({"settings": self.settings} if own else {})}

    @property
    def label(self) -> str:
        return f"SAC policy {self.checkpoint.name}"

    def initial(self, task: Task) -> NDArray[np.float64]:
        K0 = self.settings.get("K0")
        return np.asarray(task.stiffness if K0 is None else K0, dtype=float).reshape(6)

    def request(self, execution: Execution) -> NDArray[np.float64]:
        obs, _, _ = observe(execution, self.extra_observations, self._low, self._high)
        action, _ = load_policy(str(self.checkpoint)).predict(obs,
                                                               deterministic=self.deterministic)
        return requested_stiffness(action, execution, self.rate_limit)

    def trial_options(self) -> dict[str, Any]:
        options = {}
        if "wrench_cutoff" in self.settings:
            options["wrench_cutoff"] = self.settings["wrench_cutoff"]
        if self.settings.get("nominal"):
            options["nominal"] = True
        return options

    def __repr__(self) -> str:
        return f"PolicyStiffness({str(self.checkpoint)!r}, deterministic={self.deterministic})"
