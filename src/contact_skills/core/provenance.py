"""What a result was measured with (issue 29): the versions of Python and of the libraries the
numbers depend on, the CPU model and the commit of the source tree. Every report, study and
``results.json`` records :func:`provenance` and prints :func:`provenance_line`, so a number can
be traced to its platform; ``requirements/constraints.txt`` pins the versions it should match.

Nothing here imports the libraries it names (their versions come from the installed
distributions' metadata), and nothing raises: what cannot be found is ``None``.
"""

from __future__ import annotations

import platform
import subprocess
from collections.abc import Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["LIBRARIES", "cpu_model", "git_commit", "provenance", "provenance_line"]

LIBRARIES = ("mujoco", "numpy", "scipy", "torch", "stable-baselines3", "numba", "gymnasium")
"""The distributions whose versions a result records, in the order the report line names them."""

_SOURCE = Path(__file__).resolve().parent
"""The package's own directory: a checkout's ``src/contact_skills`` in an editable install."""


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def cpu_model() -> str | None:
    """The CPU's model name from ``/proc/cpuinfo`` (Linux), else :func:`platform.processor`."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() in ("model name", "Model", "Hardware") and value.strip():
                    return " ".join(value.split())
    except OSError:
        pass
    return platform.processor() or None


def _git(*args: str) -> str | None:
    try:
        done = subprocess.run(["git", "-C", str(_SOURCE), *args], capture_output=True,
                              text=True, timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def git_commit() -> tuple[str | None, bool | None]:
    """``(commit, dirty)`` of the git checkout this package is imported from: ``git rev-parse
    HEAD`` and whether a tracked file differs from it; ``(None, None)`` when the package is not
    a tracked file of a checkout (an installed wheel) or git is absent."""
    if _git("ls-files", "--error-unmatch", "__init__.py") is None:
        return None, None
    commit = _git("rev-parse", "HEAD")
    if commit is None:
        return None, None
    status = _git("status", "--porcelain", "--untracked-files=no")
    return commit, None if status is None else bool(status)


def provenance() -> dict[str, Any]:
    """What this process measures with: ``python``, each of :data:`LIBRARIES` (its version, or
    ``None`` if not installed), ``contact-skills``, ``cpu`` (the model), ``machine`` (the
    architecture), ``system``, ``commit`` (40 hex digits, or ``None`` outside a git checkout)
    and ``dirty`` (tracked files changed since it; ``None`` when unknown)."""
    commit, dirty = git_commit()
    return {"python": platform.python_version(),
            **{dist: _version(dist) for dist in LIBRARIES},
            "contact-skills": _version("contact-skills"),
            "cpu": cpu_model(), "machine": platform.machine() or None,
            "system": platform.platform(), "commit": commit, "dirty": dirty}


def provenance_line(p: Mapping[str, Any] | None) -> str:
    """One line for a report's top: ``Measured with: commit abc1234 (dirty), Python 3.11.7,
    mujoco 3.3.0, ..., CPU ...``; a result without a record says so."""
    if not p:
        return "Measured with: not recorded (a result from before provenance was kept)."
    commit = p.get("commit")
    where = ("no git checkout" if not commit else f"commit {commit[:7]}"
             + (" (dirty)" if p.get("dirty") else ""))
    libs = ", ".join(f"{d} {p.get(d) or 'absent'}" for d in LIBRARIES)
    return (f"Measured with: {where}, Python {p.get('python')}, {libs}, "
            f"CPU {p.get('cpu') or 'unknown'}.")
