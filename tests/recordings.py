"""The simulated teacher's recordings the suite shares: each once per test session.

A recording is deterministic in (task, seed), which ``tests/test_demos.py`` checks on
:func:`contact_skills.tasks.demos.make_demonstration` itself; the modules that only need the seed-0
demonstration of a task take it from :func:`recorded` instead of recording it again (about 7 s
each on 2 cores).
"""

from __future__ import annotations

import copy
from functools import cache

from contact_skills.core.demonstration import Demonstration
from contact_skills.tasks.demos import make_demonstration


@cache
def _recording(task: str, seed: int) -> Demonstration:
    return make_demonstration(task, seed)


def recorded(task: str, seed: int = 0) -> Demonstration:
    """The teacher's demonstration of ``task`` (its name) for ``seed``: a copy of this session's
    one recording, so that a test may change it."""
    return copy.deepcopy(_recording(task, seed))
