"""How MuJoCo integrates a simulated trial: sub-steps per control cycle, integrator, solver.

A task's scene is built at its own ``N_SUBSTEPS`` physics steps of ``1 ms / N_SUBSTEPS`` per
1 ms control cycle with MuJoCo's ``implicitfast`` integrator and its default Newton solver
(100 iterations at most, tolerance 1e-8). :class:`Physics` replaces these numerical settings
on a built scene, and nothing else: every contact's ``solref`` time constant stays what the task
chose, except where MuJoCo itself raises it to two time steps at a coarser step (its
``refsafe`` rule, on by default), which is part of what a coarser step does. The timestep
convergence study (``bench/convergence.py``) runs the same trials at several of them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["INTEGRATORS", "Physics"]

INTEGRATORS = ("euler", "implicitfast", "implicit", "rk4")
"""MuJoCo's integrators by their MJCF names."""

CONTROL_PERIOD = 1e-3
"""The control cycle (s) the sub-steps divide: libfranka's 1 kHz."""


@dataclass(frozen=True)
class Physics:
    """MuJoCo's numerical settings of a trial.

    Attributes
    ----------
    n_substeps
        Physics steps per 1 ms control cycle (timestep ``1 ms / n_substeps``).
    integrator
        One of :data:`INTEGRATORS`.
    iterations
        The constraint solver's iteration cap (MuJoCo's default 100).
    tolerance
        The solver's early-exit tolerance on the cost's relative improvement (MuJoCo's default
        1e-8).
    """

    n_substeps: int = 8
    integrator: str = "implicitfast"
    iterations: int = 100
    tolerance: float = 1e-8

    def __post_init__(self) -> None:
        if int(self.n_substeps) != self.n_substeps or self.n_substeps < 1:
            raise ValueError(f"n_substeps must be a positive integer, got {self.n_substeps!r}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"unknown integrator {self.integrator!r}; known: "
                             f"{', '.join(INTEGRATORS)}")
        if int(self.iterations) != self.iterations or self.iterations < 1:
            raise ValueError(f"iterations must be a positive integer, got {self.iterations!r}")
        if not self.tolerance >= 0.0:
            raise ValueError(f"tolerance must be >= 0, got {self.tolerance!r}")

    @property
    def timestep(self) -> float:
        """The physics step (s)."""
        return CONTROL_PERIOD / self.n_substeps

    @property
    def label(self) -> str:
        """Short name, e.g. ``"implicitfast x4"`` (solver settings shown where not default)."""
        text = f"{self.integrator} x{self.n_substeps}"
        if self.iterations != 100:
            text += f" it{self.iterations}"
        if self.tolerance != 1e-8:
            text += f" tol{self.tolerance:g}"
        return text

    def apply(self, spec: Any) -> Any:
        """Write these settings into ``spec`` (an ``mujoco.MjSpec``, before it is compiled);
        returns it."""
        import mujoco

        spec.option.timestep = self.timestep
        spec.option.integrator = getattr(mujoco.mjtIntegrator,
                                         f"mjINT_{self.integrator.upper()}")
        spec.option.iterations = int(self.iterations)
        spec.option.tolerance = float(self.tolerance)
        return spec
