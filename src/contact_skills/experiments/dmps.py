"""Stage 1 of :func:`~contact_skills.experiments.reproduction.reproduce`: the simulated
teacher's demonstrations and their DMPs, taken from the store or made now, and the look-ups into
the stage's result that the later stages run on (a task's DMPs by basis count, its teacher
seeds, the DMP SAC and the baselines learn on).

One demonstration per task and teacher seed (``demo_seeds``, kept in the demonstration's
``meta``) and its DMPs: peg-in-hole with 100, 1,000 and 10,000 basis functions, the strip with
500 (Sec. VI-B, VI-C). Reused from the store by (task, seed, basis count); the missing
demonstrations are recorded in parallel (:func:`demonstrations`)."""

from __future__ import annotations

import json
from dataclasses import asdict, replace
from typing import Any

from contact_skills.experiments.settings import PEG, STRIP, Progress, Settings, quiet
from contact_skills.runtime.executor import Executor
from contact_skills.storage.store import Store

__all__ = ["demonstrations", "dmp_ids", "fit_errors", "fitted_dmp", "learning_basis",
           "sac_dmp", "stage_dmps", "teacher_seeds"]


def demonstrations(store: Store, wanted: list[tuple[str, int, dict[str, Any] | None]],
                   workers: int | Executor, progress: Progress) -> list[int]:
    """The stored demonstration of each ``(task, teacher seed, teacher)`` of ``wanted`` (the
    arm's fields changed by ``teacher``, a knob of the sensitivity sweep; ``None``: the task's
    arm). The missing ones are recorded now, in parallel (each teacher is independent: its seed
    alone decides its demonstration), and stored in the order of ``wanted``, each as soon as
    those before it are, so that the ids are those of a serial run whatever the workers."""
    from contact_skills.runtime.engines import executor_for

    ids: list[int | None] = []
    keys: list[tuple[str, int, str]] = []
    jobs: list[tuple[int, str, int, Any]] = []
    first: dict[tuple[str, int, str], int] = {}  # a missing demonstration's first index
    for i, (task, seed, teacher) in enumerate(wanted):
        arm = None if not teacher else _teacher_arm(task, teacher)
        key = None if arm is None else json.loads(json.dumps(asdict(arm)))
        ids.append(store.find_demonstration(task, "simulated teacher", seed=seed, teacher=key))
        keys.append((task, int(seed), json.dumps(key, sort_keys=True)))
        if ids[-1] is None and keys[-1] not in first:
            first[keys[-1]] = i
            jobs.append((i, task, int(seed), arm))
    if jobs:
        label = f"{len(jobs)} demonstrations by the simulated teacher"
        progress(label, 0, len(jobs))
        order, recorded, stored = [job[0] for job in jobs], {}, 0
        with executor_for(workers) as executor:
            for i, demo in executor.imap_unordered(_record_demonstration, jobs):
                recorded[i] = demo
                while stored < len(order) and order[stored] in recorded:
                    ids[order[stored]] = store.add_demonstration(recorded.pop(order[stored]))
                    stored += 1
                progress(label, stored, len(jobs))
    return [int(ids[first[k]] if i is None else i)  # repeats too
            for i, k in zip(ids, keys, strict=True)]


def _record_demonstration(job: tuple[int, str, int, Any]) -> tuple[int, Any]:
    """An executor's job: ``(index, task, teacher seed, arm)`` -> ``(index, demonstration)``."""
    from contact_skills.tasks.demos import make_demonstration

    i, task, seed, arm = job
    return i, make_demonstration(task, seed, arm=arm)


def _teacher_arm(task: str, teacher: dict[str, Any]):
    from contact_skills.runtime import get_task

    return replace(get_task(task).teacher_arm, **teacher)


def fitted_dmp(store: Store, demo_id: int, n_basis: int, progress: Progress,
               alpha_z: float = 1.0) -> tuple[int, bool]:
    """``(dmp id, fitted now)``; ``alpha_z``: the phase decay of a ``phase_end`` knob."""
    dmp_id = store.find_dmp(demo_id, n_basis, alpha_z)
    if dmp_id is not None:
        return dmp_id, False
    from contact_skills.dmp import ContactDMP

    progress(f"fitting {n_basis:,} basis functions", 0, 1)
    dmp_id = store.add_dmp(ContactDMP.fit(store.get_demonstration(demo_id), n_basis,
                                          alpha_z=alpha_z), demo_id)
    progress(f"fitting {n_basis:,} basis functions", 1, 1)
    return dmp_id, True


def fit_errors(store: Store, dmp_id: int) -> dict[str, float]:
    """RMS errors of the DMP's rollout against its demonstration (the ``fit`` command's)."""
    from contact_skills.dmp.metrics import reproduction_errors

    demo = store.get_demonstration(store.dmp_info(dmp_id)["demo_id"])
    return reproduction_errors(store.get_dmp(dmp_id), demo)


def stage_dmps(store: Store, settings: Settings, progress: Progress = quiet, *,
               workers: int | Executor = 1) -> dict[str, Any]:
    """Stage 1: demonstrations and DMPs (module docstring), with each DMP's reproduction errors.
    The demonstrations are recorded in parallel on ``workers`` (:func:`demonstrations`), the
    DMPs fitted here in order (a fit takes a fraction of a second; the ids are a serial run's).

    ``out[task]["demos"]`` lists every teacher seed's demonstration and DMPs; ``demo_id`` and
    ``dmps`` at the top are the first seed's (the figures use it)."""
    tasks = ((PEG, settings.peg_basis), (STRIP, (settings.strip_basis,)))
    demo_ids = iter(demonstrations(store, [(task, seed, None) for task, _ in tasks
                                           for seed in settings.demo_seeds], workers, progress))
    out: dict[str, Any] = {}
    for task, counts in tasks:
        demos = []
        for seed in settings.demo_seeds:
            demo_id = next(demo_ids)
            dmps = {}
            for n in counts:
                dmp_id, _ = fitted_dmp(store, demo_id, n, progress)
                dmps[str(n)] = {"dmp_id": dmp_id, **fit_errors(store, dmp_id)}
            demos.append({"demo_id": demo_id, "seed": seed, "dmps": dmps})
        out[task] = {**demos[0], "demos": demos}
    return out


def dmp_ids(dmps: dict[str, Any], task: str, n_basis: int) -> list[int]:
    """The DMP with ``n_basis`` of every demonstration of ``task``, in teacher-seed order."""
    return [d["dmps"][str(n_basis)]["dmp_id"] for d in dmps[task]["demos"]]


def teacher_seeds(dmps: dict[str, Any], task: str) -> list[int]:
    return [d["seed"] for d in dmps[task]["demos"]]


def learning_basis(settings: Settings, task: str) -> int:
    """The basis count SAC and the baselines run on: the strip's ``strip_basis``, the peg's
    first ``peg_basis`` count."""
    return settings.strip_basis if task == STRIP else settings.peg_basis[0]


def sac_dmp(dmps: dict[str, Any], settings: Settings, task: str) -> int:
    """The DMP SAC trains on: the first demonstration's, with :func:`learning_basis`."""
    return dmps[task]["dmps"][str(learning_basis(settings, task))]["dmp_id"]
