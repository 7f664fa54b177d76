"""contact-skills: contact DMPs with online impedance adaptation by reinforcement learning.

A Python implementation of Chang, Haninger et al., *Impedance Adaptation by Reinforcement
Learning with Contact Dynamic Movement Primitives*, on a simulated Franka Panda. Conventions
(units, frames, quaternion order) are stated once, in :mod:`contact_skills.core.spatial`; the layers
and the data flow of a trial are in ``docs/architecture.md``.

Importing the package registers the Gymnasium environments (:data:`ENV_IDS`) with string entry
points, as panda-gym or gymnasium-robotics do, and imports neither MuJoCo nor torch: those load
only with :mod:`contact_skills.robot` and :mod:`contact_skills.rl`.
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["ENV_IDS", "Demonstration", "__version__"]

ENV_IDS = {"contact_skills/PegInHole-v0": "peg-in-hole",
           "contact_skills/AdhesiveStrip-v0": "adhesive-strip"}
"""Registered Gymnasium environment id -> task name
(:class:`contact_skills.rl.env.ContactSkillEnv` with ``task=`` that name)."""


def _register_envs() -> None:
    import gymnasium

    for env_id, task in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="contact_skills.rl.env:ContactSkillEnv",
                               kwargs={"task": task})


_register_envs()


def __getattr__(name: str):  # lazy, so that ``import contact_skills`` stays light
    if name == "Demonstration":
        from contact_skills.core.demonstration import Demonstration

        return Demonstration
    raise AttributeError(f"module 'contact_skills' has no attribute {name!r}")
