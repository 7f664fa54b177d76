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


def stored_schedule_episode(db, seconds: float, period: int) -> dict:
    """A store at ``db`` holding the seed-0 peg-in-hole demonstration cut to its first
    ``seconds``, a 30-basis DMP of it, and trial 0 under a threshold schedule that asks every
    ``period`` cycles, stored twice: as simulated (compact) and as if it had run on a real
    robot (full rate). Returns their ids, the result, the demonstration and the DMP."""
    from dataclasses import replace

    from contact_skills.dmp import ContactDMP
    from contact_skills.runtime import get_task, run_trials
    from contact_skills.runtime.schedule import ThresholdSchedule
    from contact_skills.storage.persistence import save
    from contact_skills.storage.store import Store

    task, demo = get_task("peg-in-hole"), recorded("peg-in-hole")
    keep = demo.t < seconds
    demo = replace(demo, t=demo.t[keep], positions=demo.positions[keep],
                   quaternions=demo.quaternions[keep], wrenches=demo.wrenches[keep])
    dmp = ContactDMP.fit(demo, 30)
    source = ThresholdSchedule(task.stiffness, (300.0,) * 3 + (13.0,) * 3, threshold=3.0,
                               period=period)
    with Store(db) as s:
        demo_id = s.add_demonstration(demo)
        dmp_id = s.add_dmp(dmp, demo_id)
        (r,) = run_trials(task, dmp, source, [0], seed=0, dmp_id=dmp_id, condition="schedule")
        simulated = save(s, r)
        real = save(s, replace(r, spec=replace(r.spec, rig="fr3-lab-2")))
    return {"db": db, "episode": simulated, "real": real, "demo": demo_id, "result": r,
            "demonstration": demo, "dmp": dmp}
