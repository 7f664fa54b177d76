"""The paper's SAC (Sec. V) on Stable-Baselines3, and learning that overlaps with simulation.

Hyper-parameters
----------------
- policy and both critics: three fully connected layers of 256 units with ReLU
  (``net_arch=dict(pi=[256, 256, 256], qf=[256, 256, 256])``, ``activation_fn=ReLU``);
- fixed entropy coefficient ``alpha = 0.05`` (``ent_coef=0.05``: no automatic tuning);
- learning rate linear from 3.3e-3 at the start to 3e-4 at the end of the run
  (:func:`paper_learning_rate`, a function of SB3's ``progress_remaining``: it resumes where an
  interrupted run was, because SB3 counts progress in steps of the whole run);
- everything else SB3's defaults (``learning_starts=100``, ``batch_size=256``, ``tau=0.005``,
  ``gamma=0.99``, ``train_freq=1``, ``gradient_steps=1``), with two equivalences: with ``n``
  vectorised environments ``gradient_steps = n`` keeps SB3's one gradient step per transition
  (SB3 counts a vector step as one), and the replay buffer holds ``min(1e6, total steps)``
  transitions, SB3's 1e6 for runs shorter than that: nothing is ever overwritten either way, and
  the checkpoints stay small (SB3 pickles the whole preallocated buffer).

Overlap
-------
SB3 alternates: sample an action, step the environment, one gradient step. With the environment
in another process (``SubprocVecEnv``), :class:`PaperSAC` defers each gradient step and
:class:`OverlappedTraining` runs it while the environment simulates the next step: the same
updates on the same data (the transition of step ``t`` is in the buffer before update ``t``
runs), the only change being that the action of step ``t + 1`` is sampled before update ``t``
(a one-update policy lag, immaterial for an off-policy learner that already acts with a policy
one update old relative to its data).

Torch threads
-------------
On a 2-core machine, 2 torch threads are only slightly faster than 1 when the machine is idle,
and collapse when another process keeps a core busy, because torch's worker threads spin waiting
for each other (``bench/train_throughput.py`` measures both). :func:`torch_threads` therefore
picks 1 thread when the environment runs in a subprocess (it keeps the other core busy) or when
the machine is loaded, and otherwise all cores up to 2.

CrossQ (measured, not adopted)
------------------------------
``algo="crossq"`` (:func:`make_learner`; :func:`contact_skills.rl.train.train`'s ``algo``) trains
sb3-contrib's CrossQ (Bhatt et al., ICLR 2024: SAC without target networks, Batch
Renormalization in the critics and the actor, the critics' forward pass of ``(s, a)`` and
``(s', a')`` joined in one batch, the actor updated every third gradient step, Adam with
``beta1 = 0.5``) with the paper's networks (3 x 256 ReLU), entropy coefficient and learning-rate
schedule, one gradient step per transition, and the same overlap (:class:`PaperCrossQ`, made by
:func:`crossq_class`). It needs the ``crossq`` extra (``pip install contact-skills[crossq]``).
Its checkpoints are SB3 saves of another class: :meth:`PaperSAC.load` recognises them
(:func:`saved_algo`) and loads them as CrossQ, so code that loads a policy loads either.
``bench/train_throughput.py`` compares the two (and SBX's SAC). On this 2-core machine CrossQ was
not faster (docs/results/2026-12-24-learner-comparison.md): slower per update, no faster per
training step, and with the paper's hyper-parameters it did not learn the bench's trivial
environment; so it stays a measured alternative for the bench, not a ``train`` command option.
"""

from __future__ import annotations

import json
import os
import zipfile
from functools import lru_cache
from pathlib import Path
from typing import Any

import torch
from stable_baselines3 import SAC
from stable_baselines3.common.utils import LinearSchedule
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

__all__ = ["ALGOS", "PAPER_CROSSQ", "PAPER_SAC", "OverlappedTraining", "PaperSAC", "crossq_class",
           "make_crossq", "make_learner", "make_sac", "paper_learning_rate", "saved_algo",
           "torch_threads"]

ALGOS = ("sac", "crossq")
"""The learners :func:`make_learner` makes: the paper's SAC (default) and CrossQ (module
docstring)."""

LR_START, LR_END = 3.3e-3, 3e-4
"""The paper's learning-rate schedule: from 3.3e-3 to 3e-4 over the run."""


def paper_learning_rate() -> LinearSchedule:
    """The learning rate as a function of SB3's ``progress_remaining`` (1 at the start, 0 at the
    end): linear from 3.3e-3 to 3e-4 over the whole run (RL Zoo's ``lin_`` schedules go to 0)."""
    return LinearSchedule(LR_START, LR_END, end_fraction=1.0)


PAPER_SAC: dict[str, Any] = {
    "policy": "MlpPolicy",
    "policy_kwargs": {"net_arch": {"pi": [256, 256, 256], "qf": [256, 256, 256]},
                      "activation_fn": torch.nn.ReLU},
    "ent_coef": 0.05,
}
"""SAC keyword arguments of the paper (the learning rate is :func:`paper_learning_rate`)."""


class _Deferred:
    """Gradient steps that can be deferred to overlap the next environment step (a mixin before
    an SB3 off-policy algorithm). ``overlap = True`` (set by :class:`OverlappedTraining`) makes
    :meth:`train` record the requested steps instead of running them; :meth:`run_pending` runs
    them. Without an :class:`OverlappedTraining` environment it is exactly the algorithm."""

    overlap: bool = False
    _pending: tuple[int, int] | None = None

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        if self.overlap:
            steps = gradient_steps + (self._pending[0] if self._pending else 0)
            self._pending = (steps, batch_size)
            return
        super().train(gradient_steps, batch_size)

    def run_pending(self) -> None:
        """Run the deferred gradient steps (if any)."""
        if self._pending is not None:
            steps, batch = self._pending
            self._pending = None
            super().train(steps, batch)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "overlap", "_pending"]


def saved_algo(path) -> str:
    """``"crossq"`` if the SB3 save at ``path`` (a path or a seekable binary file) is a CrossQ
    model, else ``"sac"`` (read from the save's ``data``: its policy class's module)."""
    if hasattr(path, "read"):
        at = path.tell()
        try:
            data = zipfile.ZipFile(path).read("data")
        finally:
            path.seek(at)
    else:
        p = Path(path)
        if not p.exists() and p.with_suffix(".zip").exists():
            p = p.with_suffix(".zip")  # SB3's load adds the suffix too
        with zipfile.ZipFile(p) as z:
            data = z.read("data")
    module = json.loads(data).get("policy_class", {}).get("__module__", "")
    return "crossq" if "crossq" in str(module) else "sac"


class PaperSAC(_Deferred, SAC):
    """SB3's SAC whose gradient steps can be deferred to overlap the next environment step
    (:class:`_Deferred`). :meth:`load` also loads a CrossQ checkpoint (module docstring)."""

    @classmethod
    def load(cls, path, env=None, device="auto", **kwargs):
        if cls is PaperSAC and saved_algo(path) == "crossq":
            return crossq_class().load(path, env=env, device=device, **kwargs)
        return super().load(path, env=env, device=device, **kwargs)


@lru_cache(maxsize=1)
def crossq_class() -> type:
    """:class:`PaperCrossQ`: sb3-contrib's CrossQ with the deferred gradient steps of
    :class:`PaperSAC`; a clear error when sb3-contrib is not installed."""
    try:
        from sb3_contrib import CrossQ
    except ImportError as e:
        raise ImportError("CrossQ needs sb3-contrib: pip install 'contact-skills[crossq]' "
                          "(or pip install 'sb3-contrib>=2.4')") from e

    class PaperCrossQ(_Deferred, CrossQ):
        """sb3-contrib's CrossQ whose gradient steps can be deferred (:class:`_Deferred`)."""

    PaperCrossQ.__module__, PaperCrossQ.__qualname__ = __name__, "PaperCrossQ"
    return PaperCrossQ


class OverlappedTraining(VecEnvWrapper):
    """Runs ``model``'s deferred gradient steps between ``step_async`` and ``step_wait`` of the
    wrapped vectorised environment (module docstring). Attach the model with :meth:`attach`;
    call ``model.run_pending()`` after ``learn`` returns and before saving."""

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.model: _Deferred | None = None

    def attach(self, model: _Deferred) -> None:
        self.model = model
        model.overlap = True

    def step_wait(self):
        if self.model is not None:
            self.model.run_pending()
        return self.venv.step_wait()

    def reset(self):
        return self.venv.reset()


def make_sac(env, *, total_steps: int, n_envs: int = 1, seed: int | None = None,
             verbose: int = 0, **overrides: Any) -> PaperSAC:
    """The paper's SAC (module docstring) on ``env``; ``overrides`` replace SB3 arguments."""
    return PaperSAC(env=env, **_kwargs(PAPER_SAC, total_steps, n_envs, seed, verbose, overrides))


PAPER_CROSSQ: dict[str, Any] = {
    "policy": "MlpPolicy",
    "policy_kwargs": {"net_arch": {"pi": [256, 256, 256], "qf": [256, 256, 256]},
                      "activation_fn": torch.nn.ReLU},
    "ent_coef": 0.05,
}
"""CrossQ keyword arguments: the paper's networks and entropy coefficient, CrossQ's defaults
otherwise (Batch Renorm, ``policy_delay = 3``, Adam ``betas = (0.5, 0.999)``)."""


def make_crossq(env, *, total_steps: int, n_envs: int = 1, seed: int | None = None,
                verbose: int = 0, **overrides: Any):
    """CrossQ with the paper's networks, entropy coefficient and learning rate (module
    docstring) on ``env``; ``overrides`` replace CrossQ's arguments."""
    return crossq_class()(env=env, **_kwargs(PAPER_CROSSQ, total_steps, n_envs, seed, verbose,
                                             overrides))


def make_learner(algo: str, env, **kwargs: Any):
    """:func:`make_sac` (``"sac"``) or :func:`make_crossq` (``"crossq"``)."""
    if algo not in ALGOS:
        raise ValueError(f"unknown learner {algo!r}; expected one of {', '.join(ALGOS)}")
    return (make_sac if algo == "sac" else make_crossq)(env, **kwargs)


def _kwargs(base: dict[str, Any], total_steps: int, n_envs: int, seed: int | None, verbose: int,
            overrides: dict[str, Any]) -> dict[str, Any]:
    kwargs: dict[str, Any] = dict(base)
    kwargs.update(learning_rate=paper_learning_rate(), gradient_steps=n_envs,
                  buffer_size=int(min(1_000_000, max(total_steps, 1))), seed=seed,
                  verbose=verbose, device="cpu")
    kwargs.update(overrides)
    return kwargs


def torch_threads(env_in_subprocess: bool) -> int:
    """Torch threads for the learner (module docstring): 1 when the environment runs in a
    subprocess or another process already loads the machine, else ``min(2, cores)``."""
    cores = os.cpu_count() or 1
    if env_in_subprocess or cores < 2:
        return 1
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    return 1 if load > cores - 1.5 else min(2, cores)
