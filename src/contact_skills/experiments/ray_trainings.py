"""SAC trainings as Ray tasks: a task trains in a temporary directory of the node that runs it,
without a store, and returns the files it wrote; this process, which alone opens the store,
writes them into the run's directory and keeps the run, its checkpoints and learning curve as a
training with a store keeps them (:func:`store_ray_training`). So the nodes need no shared file
system for the store (SQLite must not be shared over a network file system), and the learning
curves and checkpoints are the process path's, bit for bit. A resumed run's config, DMP and last
checkpoint travel to its task (:func:`ray_job`). A task logs TensorBoard events when its node
has the package (:func:`~contact_skills.experiments.trainings.tensorboard_dir`); they come back
with the other files, into the run directory's ``tensorboard/`` folder."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from contact_skills.experiments.trainings import TrainingPlan, tensorboard_dir
from contact_skills.storage.store import Store

__all__ = ["TRAINING_CPUS", "RayTrained", "RayTraining", "ray_job", "store_ray_training",
           "train_on_node"]

TRAINING_CPUS = 1
"""CPUs a SAC training reserves as a Ray task: its learner and its environment's process take turns
more than they overlap, about one core in all
(:attr:`~contact_skills.experiments.settings.Settings.concurrent_trainings`; ``contact-skills study
cost`` measures a training's CPU-seconds per step). Ray reserves, it does not confine: a training
that used more would only share its node's cores with the task beside it."""


@dataclass(frozen=True)
class RayTraining:
    """One training as a Ray task (:func:`train_on_node`): ``files``, the run directory it
    resumes (relative path to contents: its config, DMP and last complete checkpoint), or none
    and ``kwargs``, :func:`~contact_skills.rl.train.train`'s settings of a new run with its DMP
    as an object (the node has no store)."""

    index: int
    files: dict[str, bytes]
    kwargs: dict[str, Any]


@dataclass(frozen=True)
class RayTrained:
    """What :func:`train_on_node` hands back: the files the training wrote or changed, its
    CPU-seconds (learner and environment processes) and the host it ran on."""

    index: int
    files: dict[str, bytes]
    cpu_seconds: float
    host: str


def train_on_node(job: RayTraining) -> RayTrained:
    """A Ray task's body: the training in a temporary directory of the node that runs it, without a
    store (module docstring of
    :class:`~contact_skills.experiments.background_trainings.BackgroundTraining`), its files
    returned."""
    import socket
    import tempfile

    from contact_skills.rl.train import train
    from contact_skills.runtime.executor import process_tree_cpu_seconds

    cpu = process_tree_cpu_seconds()
    with tempfile.TemporaryDirectory(prefix="contact-skills-sac-") as tmp:
        run_dir = Path(tmp) / "run"
        for name, data in job.files.items():
            (run_dir / name).parent.mkdir(parents=True, exist_ok=True)
            (run_dir / name).write_bytes(data)
        # TensorBoard events, if the node has the package, come back with the run's files
        train(run_dir=run_dir, tensorboard=tensorboard_dir(run_dir),
              **({} if job.files else job.kwargs))
        out = {}
        for path in sorted(run_dir.rglob("*")):
            name = path.relative_to(run_dir).as_posix()
            if path.is_file() and (data := path.read_bytes()) != job.files.get(name):
                out[name] = data
    return RayTrained(job.index, out, process_tree_cpu_seconds() - cpu, socket.gethostname())


def ray_job(store: Store, plan: TrainingPlan, index: int) -> RayTraining:
    """The Ray task of ``plan``: a new run's settings, or the files of the run it resumes."""
    if plan.run is None:
        return RayTraining(index, {}, {**plan.kwargs, "dmp": store.get_dmp(plan.dmp_id)})
    names = ["config.json", "dmp.npz"]
    latest = store.latest_checkpoint(plan.run["id"])
    if latest is not None:
        manifest = Path(latest["path"]).with_suffix(".json")
        kept = json.loads(manifest.read_text())
        names += [f"checkpoints/{n}" for n in (manifest.name, kept["model"],
                                               kept["replay_buffer"])]
    return RayTraining(index, {n: (plan.run_dir / n).read_bytes() for n in names}, {})


def store_ray_training(store: Store, plan: TrainingPlan, done: RayTrained) -> int:
    """Keep a training a Ray task finished as :func:`~contact_skills.rl.train.train` keeps one
    with a store: its files in its run directory, then in one transaction the run (a new one
    registered), every new checkpoint with its learning-curve rows, its step count, status
    ``finished`` and CPU-seconds; the run's ``config.json`` last (a new run's names its id).
    Returns the run's id."""
    from contact_skills.storage.persistence import atomic_write, write_text

    def put(name: str, data: bytes) -> None:
        atomic_write(plan.run_dir / name, lambda p: p.write_bytes(data))

    for name, data in done.files.items():
        if name != "config.json":
            put(name, data)
    manifests = sorted((m["step"], m) for name, data in done.files.items()
                       if name.startswith("checkpoints/model_") and name.endswith(".json")
                       for m in [json.loads(data)])
    with store.transaction():
        if plan.run is None:
            config = {**json.loads(done.files["config.json"]), "run_dir": str(plan.run_dir),
                      "dmp_id": plan.dmp_id}
            run_id = store.add_training_run(task=config["task"], dmp_id=plan.dmp_id,
                                            config=config)
            config["run_id"] = run_id
            store.update_training_run(run_id, config=config)
            last = 0
        else:
            config, run_id = None, plan.run["id"]
            latest = store.latest_checkpoint(run_id)
            last = 0 if latest is None else int(latest["step"])
        for step, manifest in manifests:
            store.add_learning_curve_rows(run_id, [r for r in manifest["curve"]
                                                   if r["step"] > last])
            store.add_checkpoint(run_id, step, plan.run_dir / "checkpoints" / manifest["model"])
            last = step
        store.update_training_run(run_id, status="finished", steps=last)
        store.add_training_cpu(run_id, done.cpu_seconds)
    if config is not None:
        write_text(plan.run_dir / "config.json", json.dumps(config, indent=1))
    if manifests:  # the last checkpoint's replay buffer is the one a run keeps
        keep = manifests[-1][1]["replay_buffer"]
        for old in (plan.run_dir / "checkpoints").glob("replay_*.pkl"):
            if old.name != keep:
                old.unlink()
    return run_id
