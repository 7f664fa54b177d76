"""The SAC trainings of :func:`~contact_skills.experiments.sac.stage_sac` as runs in the store:
which trainings a run's settings ask for, the stored run of each (found by its exact settings),
what is left to train of it (:class:`TrainingPlan`), and the training itself in this process,
new or resumed from its last checkpoint (:func:`trained_run`).

TensorBoard: whenever the tensorboard package is importable where a training runs (the ``viz``
or ``test`` extra), it logs into its run directory's ``tensorboard/`` folder
(:func:`tensorboard_dir`; :mod:`contact_skills.rl.train` says what), and the process that
validates the run's checkpoints adds their validation successes there
(:func:`log_validation`). Without the package nothing is logged and nothing else changes:
``reproduce`` needs no extra, and a run trains the same either way."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from contact_skills.experiments.dmps import sac_dmp
from contact_skills.experiments.settings import (
    PAPER_SAC_VARIANT,
    PEG,
    STRIP,
    Progress,
    SacVariant,
    Settings,
    quiet,
)
from contact_skills.storage.store import Store

__all__ = ["TENSORBOARD", "VALIDATION_EVENTS", "TrainingPlan", "find_run", "log_validation",
           "plan_training", "sac_env", "sac_trainings", "tensorboard_dir", "trained_run"]

TENSORBOARD = "tensorboard"
"""The folder of a run directory that its TensorBoard events go to."""
VALIDATION_EVENTS = "events.out.tfevents.validation"
"""The event file of :func:`log_validation` in it: one fixed name, rewritten whole each time, so
that validating the same checkpoints again (a resumed ``reproduce``) logs them once."""


def tensorboard_dir(run_dir: str | Path) -> Path | None:
    """``run_dir/tensorboard`` when the tensorboard package is importable here, else ``None``
    (no logging: ``reproduce`` must not need the ``viz`` extra)."""
    from contact_skills.rl.train import tensorboard_available

    return Path(run_dir) / TENSORBOARD if tensorboard_available() else None


def log_validation(run_dir: str | Path, rows: list[dict[str, Any]]) -> Path | None:
    """Log the validation successes of a run's checkpoints (``rows``: ``step``, ``successes``,
    ``n`` each, as :func:`~contact_skills.experiments.sac.stage_sac` counts them) to its
    TensorBoard folder as ``validation/success_rate`` at each checkpoint's step, in the file
    :data:`VALIDATION_EVENTS` (written atomically, replacing an earlier one). Runs nothing.
    Returns the folder, or ``None`` (nothing written) without the tensorboard package."""
    import time

    from contact_skills.storage.persistence import atomic_write

    folder = tensorboard_dir(run_dir)
    if folder is None:
        return None
    from tensorboard.compat.proto.event_pb2 import Event
    from tensorboard.compat.proto.summary_pb2 import Summary
    from tensorboard.summary.writer.record_writer import RecordWriter

    now = time.time()
    events = [Event(wall_time=now, file_version="brain.Event:2")]
    events += [Event(wall_time=now, step=int(r["step"]), summary=Summary(value=[Summary.Value(
        tag="validation/success_rate", simple_value=r["successes"] / r["n"])]))
        for r in sorted(rows, key=lambda r: r["step"]) if r["n"]]

    def write(path: Path) -> None:
        with open(path, "wb") as f:
            writer = RecordWriter(f)
            for event in events:
                writer.write(event.SerializeToString())
            writer.flush()

    atomic_write(folder / VALIDATION_EVENTS, write)
    return folder


def sac_env(settings: Settings, variant: SacVariant = PAPER_SAC_VARIANT) -> dict[str, Any]:
    """The environment settings of a run as :func:`~contact_skills.rl.train.train` stores them
    (JSON: tuples become lists): its defaults, with this run's wrench low-pass, no offset and
    the variant's changes."""
    from contact_skills.rl.env import DEFAULT_POLICY_PERIOD

    env = {"policy_period": DEFAULT_POLICY_PERIOD, "rate_limit": "cycle",
           "wrench_cutoff": settings.wrench_cutoff, "offset": [0.0, 0.0, 0.0],
           **variant.env_kwargs()}
    return json.loads(json.dumps(env))


def find_run(store: Store, task: str, dmp_id: int, settings: Settings, seed: int,
             variant: SacVariant = PAPER_SAC_VARIANT) -> dict[str, Any] | None:
    """The latest stored SAC run of ``task``, training seed ``seed`` and exactly these settings
    (paper's SAC, the variant's environment) whose run directory still exists."""
    for run in reversed(store.list_training_runs()):
        c = run["config"]
        if (c.get("task") == task and c.get("dmp_id") == dmp_id
                and c.get("steps") == settings.sac_steps and c.get("seed") == seed
                and c.get("env") == sac_env(settings, variant) and not c.get("sac")
                and (Path(c["run_dir"]) / "dmp.npz").exists()):
            return run
    return None


@dataclass(frozen=True)
class TrainingPlan:
    """A training :func:`trained_run` has to run: its progress label and step total, the
    stored run it resumes (``None``: a new one), its run directory, its store DMP id and, for a
    new run, :func:`~contact_skills.rl.train.train`'s settings; ``start``: the step it starts
    at."""

    label: str
    total: int
    run: dict[str, Any] | None
    run_dir: Path
    dmp_id: int
    kwargs: dict[str, Any]
    start: int


def plan_training(store: Store, dmps: dict[str, Any], settings: Settings, task: str, seed: int,
                  run_root: Path, variant: SacVariant = PAPER_SAC_VARIANT) -> int | TrainingPlan:
    """The id of the store's finished run of ``task``, ``seed`` and ``variant``, or the
    :class:`TrainingPlan` of the training that finishes it (a resume) or trains it (a new run)."""
    dmp_id = sac_dmp(dmps, settings, task)
    run = find_run(store, task, dmp_id, settings, seed, variant)
    total = settings.sac_steps
    checkpoint = None if run is None else store.latest_checkpoint(run["id"])
    if not (checkpoint is None or checkpoint["step"] < total or run["status"] != "finished"):
        return run["id"]
    if run is None:
        tag = "".join(f"-{c}" for c in variant.method.lower().replace(",", "").split()[1:])
        short = "strip" if task == STRIP else "peg"
        run_dir = run_root.resolve() / f"sac-{short}-dmp{dmp_id}-seed{seed}-{total}steps{tag}"
    else:
        run_dir = Path(run["config"]["run_dir"])
    kwargs = {"task": task, "steps": total, "seed": seed,
              "checkpoint_every": settings.checkpoint_every,
              "env_kwargs": {"wrench_cutoff": settings.wrench_cutoff, **variant.env_kwargs()}}
    return TrainingPlan(label=f"{variant.method} training on {task}, seed {seed} (env steps)",
                        total=total, run=run, run_dir=run_dir, dmp_id=dmp_id, kwargs=kwargs,
                        start=0 if checkpoint is None else int(checkpoint["step"]))


def trained_run(store: Store, dmps: dict[str, Any], settings: Settings, task: str, seed: int,
                run_root: Path, *, variant: SacVariant = PAPER_SAC_VARIANT,
                progress: Progress = quiet) -> int:
    """The id of the finished training run of ``task``, ``seed`` and ``variant``: the store's,
    resumed to its end if it was interrupted, or trained now (in this process), logging to its
    run directory's TensorBoard folder when it can (:func:`tensorboard_dir`)."""
    from contact_skills.rl.train import train

    plan = plan_training(store, dmps, settings, task, seed, run_root, variant)
    if isinstance(plan, int):
        return plan

    def on_train(info: dict[str, Any]) -> None:
        progress(plan.label, min(int(info.get("step", 0)), plan.total), plan.total)

    progress(plan.label, plan.start, plan.total)
    logs = tensorboard_dir(plan.run_dir)
    if plan.run is None:
        info = train(dmp=plan.dmp_id, run_dir=plan.run_dir, store=store, progress=on_train,
                     tensorboard=logs, **plan.kwargs)
    else:
        info = train(store=store, run_id=plan.run["id"], progress=on_train, tensorboard=logs)
    progress(plan.label, plan.total, plan.total)
    return info.run_id


def sac_trainings(settings: Settings) -> list[tuple[str, int, SacVariant]]:
    """Every ``(task, training seed, variant)`` :func:`~contact_skills.experiments.sac.stage_sac`
    trains, in its order."""
    tasks = [STRIP, PEG] if settings.sac_peg else [STRIP]
    return [(task, seed, variant) for task in tasks
            for variant in (PAPER_SAC_VARIANT, *settings.sac_variants)
            for seed in settings.sac_seeds]
