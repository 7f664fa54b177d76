"""Training runs of the paper's SAC with checkpoints and resume.

A run lives in ``run_dir``::

    config.json                  what was trained (task, steps, seed, envs, env settings, SAC,
                                 the learner: ``algo``, ``"sac"`` when absent)
    dmp.npz                      the DMP the run executes, as a DMP file
                                 (:func:`contact_skills.storage.persistence.save_dmp`), so that a
                                 resume and an evaluation use the same one
    learning_curve.csv           step, episode, ret, success, length: one row per episode
    checkpoints/model_<step>.zip     policy, critics, optimisers, step count (``model.save``)
    checkpoints/replay_<step>.pkl    the replay buffer (``save_replay_buffer``; older ones are
                                     deleted once a newer checkpoint is complete)
    checkpoints/model_<step>.json    the checkpoint's manifest: written last, so its presence
                                     marks the checkpoint complete; it holds the learning curve
                                     up to the step and each environment's next trial

Every file is written to a temporary name and renamed into place, so a ``kill -9`` at any moment
leaves the previous complete checkpoint intact. With a store, the checkpoint row (``checkpoints``
table), the new learning-curve rows and the run's step count are written in one transaction after
the files exist. A resume (:func:`train` on the same ``run_dir``, or with the store's ``run_id``)
loads the last complete checkpoint (the store's latest when there is a store), and continues the
step count (``reset_num_timesteps=False``) and with it the learning-rate schedule; the episode that
was running when the run stopped is lost (its transitions stay in the buffer) and each environment
continues with its next trial.

Trials: with ``envs = n`` environment ``i`` runs trials ``i, i + n, i + 2 n, ...`` of the run's
seed (:mod:`contact_skills.rl.env`), all distinct. With ``envs = 1`` the environment still runs in
a subprocess (``subprocess=True``) so that the learner's gradient steps overlap its simulation
(:class:`contact_skills.rl.sac.OverlappedTraining`).

On a real robot (``robot_env``, :mod:`contact_skills.hardware.training`) the environment runs in
this process, one robot episode per episode, and nothing may pause an episode: the robot expects a
command every millisecond and stops the motion after 20 lost ones
(``communication_constraints_violation``), while one gradient step takes tens of milliseconds and
a checkpoint far more. So SAC updates after each episode instead of after each step, as many
updates as the episode had steps (:data:`BETWEEN_EPISODES`: the same number of updates, on the
arm at rest), and checkpoints wait for the end of an episode. Ctrl-C there
(:class:`~contact_skills.core.interruption.InterruptedAtRest`, raised by the environment between
episodes) writes a checkpoint of the run as it is before the run stops
(:class:`TrainingInterrupted`); the run's config keeps the robot's settings (``robot``), and a
resume must give the same.

The learner is the paper's SAC unless the run was started with ``algo="crossq"``
(:mod:`contact_skills.rl.sac`: CrossQ with the paper's networks, an option); a resume keeps the
run's learner, and its checkpoints load through the same
:meth:`~contact_skills.rl.sac.PaperSAC.load`.

TensorBoard (``tensorboard=DIR``, the ``viz`` extra): SB3's own scalars (``rollout/ep_rew_mean``,
``rollout/success_rate``, ``train/actor_loss``, ``train/critic_loss``, ``train/ent_coef``,
``train/learning_rate``, ``time/fps``, ...; dumped after every episode) and the task's, at the
step each is known: ``task/success`` (1 or 0, the task's judgement: the environment's
``info["is_success"]``), ``task/return`` and ``task/length`` of every episode, and
``checkpoint/success_rate``, the fraction of the training episodes since the previous checkpoint
that succeeded, at each checkpoint. Training itself runs no validation trials: ``reproduce``
validates the checkpoints afterwards and its process adds ``validation/success_rate`` at each
checkpoint's step to the same folder
(:func:`contact_skills.experiments.trainings.log_validation`). The events go into ``DIR`` itself;
a resume given the same ``DIR`` adds a file there whose steps continue the run's. Logging changes
nothing of the training: the same learning curve and checkpoints with or without it.

Several seeds at once: :func:`train_seeds` starts one run per seed, each a job of an
:class:`~contact_skills.runtime.executor.Executor` (worker processes, or Ray tasks on a cluster).
A job opens the store itself (SQLite in WAL mode takes the runs' writes one at a time), so on a
cluster of several machines the store and the run directories must be on a shared file system.
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from contact_skills.core.extras import MissingExtra
from contact_skills.core.interruption import InterruptedAtRest
from contact_skills.dmp import ContactDMP
from contact_skills.rl.env import DEFAULT_POLICY_PERIOD, ContactSkillEnv, resolve_dmp
from contact_skills.runtime.executor import process_tree_cpu_seconds
from contact_skills.runtime.task import Task, get_task
from contact_skills.storage.persistence import atomic_write, load_dmp, save_dmp, write_text

__all__ = ["BETWEEN_EPISODES", "EnvFactory", "RunInfo", "SeedRun",
           "TrainingInterrupted", "require_tensorboard", "tensorboard_available", "train",
           "train_seeds"]

CURVE_FIELDS = ("step", "episode", "ret", "success", "length")
_MANIFEST = re.compile(r"model_(\d+)\.json$")
BETWEEN_EPISODES: dict[str, Any] = {"train_freq": (1, "episode"), "gradient_steps": -1}
"""SAC's settings on a robot (module docstring): update after every episode, one gradient step
per environment step it took."""
EnvFactory = Callable[[dict[str, Any], ContactDMP], Any]
"""Makes a run's in-process environment from its config (with its ``run_id`` when it is in a
store) and its DMP (a robot's: :class:`contact_skills.hardware.training.RobotTraining`)."""


@dataclass
class RunInfo:
    """What :func:`train` did: the run's id (store) and directory, steps reached of the total,
    episodes finished, the last checkpoint's model path and store id, and this session's wall
    time and training rate (environment steps per second)."""

    run_id: int | None
    run_dir: Path
    steps: int
    total_steps: int
    episodes: int
    checkpoint: Path | None
    checkpoint_id: int | None
    resumed_from: int | None
    wall_time: float
    steps_per_second: float


class TrainingInterrupted(InterruptedAtRest):
    """Ctrl-C stopped a run between episodes; ``info`` is its :class:`RunInfo`, with the
    checkpoint written as it stopped."""

    def __init__(self, info: RunInfo) -> None:
        super().__init__(f"training run interrupted at step {info.steps}")
        self.info = info


def tensorboard_available() -> bool:
    """Whether the tensorboard package (the ``viz`` extra) is importable here."""
    import importlib.util

    return importlib.util.find_spec("tensorboard") is not None


def require_tensorboard() -> None:
    """:class:`MissingExtra` unless tensorboard (the ``viz`` extra) is installed."""
    if not tensorboard_available():
        raise MissingExtra("--tensorboard needs the tensorboard package, in the viz extra: "
                           "pip install -e \".[viz]\" (or pip install 'tensorboard>=2.14')")


def _tensorboard_writer(logger):
    """The ``SummaryWriter`` of an SB3 logger configured with ``"tensorboard"``, for scalars
    written at a step of their own (SB3's ``record`` keeps only the last value until a dump)."""
    from stable_baselines3.common.logger import TensorBoardOutputFormat

    return next(f.writer for f in logger.output_formats if isinstance(f, TensorBoardOutputFormat))


# --- files ---------------------------------------------------------------------------------------


def _to_file(path: Path, save: Callable[[Any], None]) -> None:
    """``save`` (SB3's ``model.save`` or ``save_replay_buffer``) into an open file: SB3 would
    otherwise append its own suffix to the temporary name."""
    with open(path, "wb") as f:
        save(f)


def _curve_csv(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CURVE_FIELDS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def _latest_manifest(run_dir: Path) -> Path | None:
    found = [(int(m.group(1)), p) for p in (run_dir / "checkpoints").glob("model_*.json")
             if (m := _MANIFEST.search(p.name))]
    return max(found)[1] if found else None


# --- environments --------------------------------------------------------------------------------


def _make_env(task: str, dmp: ContactDMP, env_kwargs: dict[str, Any], seed: int,
              first_trial: int, stride: int) -> Callable[[], Any]:
    def make():
        from stable_baselines3.common.monitor import Monitor

        return Monitor(ContactSkillEnv(task, dmp, seed=seed, first_trial=first_trial,
                                       trial_stride=stride, **env_kwargs))

    return make


def _vec_env(task: str, dmp: ContactDMP, env_kwargs: dict[str, Any], seed: int,
             next_trials: list[int], subprocess: bool):
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    n = len(next_trials)
    fns = [_make_env(task, dmp, env_kwargs, seed, first, n) for first in next_trials]
    if not subprocess:
        return DummyVecEnv(fns)
    # fork: no re-import of __main__ (works from `python -c`, stdin, notebooks) and a fast start;
    # the children never run torch, so forking after torch's import is safe
    return SubprocVecEnv(fns, start_method="fork" if os.name == "posix" else "spawn")


def _robot_vec_env(make_env: EnvFactory, config: dict[str, Any], dmp: ContactDMP):
    """The robot's environment, in this process (module docstring)."""
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    return DummyVecEnv([lambda: Monitor(make_env(config, dmp))])


# --- training ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SeedRun:
    """One of the runs :func:`train_seeds` starts: :func:`train`'s arguments for one seed, with
    the store as its path (a job opens its own connection)."""

    seed: int
    run_dir: Path
    db: str | None
    kwargs: dict[str, Any]


def _train_seed(job: SeedRun) -> RunInfo:
    if job.db is None:
        return train(seed=job.seed, run_dir=job.run_dir, **job.kwargs)
    from contact_skills.storage.store import Store

    with Store(job.db, create=False) as store:
        return train(seed=job.seed, run_dir=job.run_dir, store=store, **job.kwargs)


def train_seeds(task: str, dmp: ContactDMP | int | None, seeds: list[int], run_root: str | Path,
                *, db: str | Path | None = None, workers=1,
                on_run: Callable[[RunInfo], None] | None = None,
                **kwargs: Any) -> list[RunInfo]:
    """One new training run per seed of ``seeds``, run as jobs of ``workers`` (a process count
    or an :class:`~contact_skills.runtime.executor.Executor`), in ``run_root/seed<seed>``.

    ``db`` is the store's path (registered runs) or ``None``; ``kwargs`` go to every
    :func:`train` (``steps``, ``envs``, ``checkpoint_every``, ``env_kwargs``, ...; not
    ``progress``: a run's steps are reported where it runs; ``tensorboard``, a folder, gets one
    subfolder ``seed<seed>`` per run). ``on_run`` is called with each run's
    :class:`RunInfo` as it finishes. Returns the runs in the order of ``seeds``. A run
    interrupted here resumes on its own (:func:`train` with its ``run_dir`` or ``run_id``).
    """
    from contact_skills.runtime.engines import executor_for

    seeds = [int(s) for s in seeds]
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"need distinct seeds, got {seeds}")
    if "progress" in kwargs or "store" in kwargs or "run_id" in kwargs:
        raise ValueError("train_seeds starts new runs in a store given by path; no progress, "
                         "store or run_id")
    root = Path(run_root).resolve()
    tb = kwargs.pop("tensorboard", None)
    if tb is not None:
        require_tensorboard()
    jobs = [SeedRun(seed=s, run_dir=root / f"seed{s}",
                    db=None if db is None else str(Path(db).resolve()),
                    kwargs={"task": task, "dmp": dmp, **kwargs,
                            **({} if tb is None else
                               {"tensorboard": Path(tb).resolve() / f"seed{s}"})})
            for s in seeds]
    for job in jobs:
        if (job.run_dir / "config.json").exists():
            raise ValueError(f"{job.run_dir} already holds a run; resume it with train")
    runs: dict[Path, RunInfo] = {}
    with executor_for(workers) as engine:  # a pool made here is closed here
        for info in engine.imap_unordered(_train_seed, jobs):
            runs[info.run_dir.resolve()] = info
            if on_run is not None:
                on_run(info)
    return [runs[job.run_dir] for job in jobs]



def _new_config(task: str, dmp: ContactDMP, dmp_id: int | None, steps: int, seed: int, envs: int,
                checkpoint_every: int, env_kwargs: dict[str, Any], sac_kwargs: dict[str, Any],
                run_dir: Path, robot: dict[str, Any] | None,
                algo: str = "sac") -> dict[str, Any]:
    env = {"policy_period": DEFAULT_POLICY_PERIOD, "rate_limit": "cycle", **env_kwargs}
    env["offset"] = [float(x) for x in np.asarray(env.get("offset", (0.0, 0.0, 0.0)), float)]
    if "extra_observations" in env:
        env["extra_observations"] = list(env["extra_observations"])
    if env.get("offset_range") is not None:
        env["offset_range"] = [float(x) for x in env["offset_range"]]
    return {"task": task, "dmp_id": dmp_id, "n_basis": dmp.n_basis, "steps": int(steps),
            "seed": int(seed), "envs": int(envs), "checkpoint_every": int(checkpoint_every),
            "env": env, "sac": sac_kwargs, "algo": algo, "run_dir": str(run_dir),
            "robot": robot}


def train(task: str | Task | None = None, dmp: ContactDMP | int | None = None, *,
          steps: int | None = None, seed: int | None = None, envs: int | None = None,
          run_dir: str | Path | None = None, store=None, run_id: int | None = None,
          checkpoint_every: int | None = None,
          progress: Callable[[dict[str, Any]], None] | None = None,
          env_kwargs: dict[str, Any] | None = None, sac_kwargs: dict[str, Any] | None = None,
          subprocess: bool = True, threads: int | None = None,
          robot_env: EnvFactory | None = None, robot: dict[str, Any] | None = None,
          algo: str | None = None, tensorboard: str | Path | None = None) -> RunInfo:
    """Train the paper's SAC on ``task``, or resume the run in ``run_dir`` / ``run_id``.

    Parameters
    ----------
    task, dmp
        Task name and DMP (object, store id in ``store``, or ``None`` for the task's default).
        On a resume both come from the run (``task`` must match if given).
    steps, seed, envs, checkpoint_every
        Environment steps of the whole run (default 40,000, the paper's), seed of the trials and
        of the learner (0), vectorised environments (1) and steps between checkpoints (5,000).
        Stored with the run; a resume uses the stored values (a different one is an error).
    run_dir
        The run's directory (module docstring); required unless the store knows ``run_id``.
    store, run_id
        A :class:`contact_skills.storage.store.Store` to register the run, its checkpoints and
        learning curve in; ``run_id`` resumes that run.
    progress
        Called with a dict (``step, total_steps, episodes, ret, success, length, outcome,
        reason``) after every episode and ``{"checkpoint": path, "step": ...}`` after every
        checkpoint.
    env_kwargs, sac_kwargs
        Extra :class:`~contact_skills.rl.env.ContactSkillEnv` and SB3 SAC arguments (stored
        with the run; SAC arguments must be JSON values).
    subprocess
        Run the environments in subprocesses (learning overlaps simulation); ``False``: in this
        process (no overlap; for debugging).
    threads
        Torch threads of the learner; default :func:`contact_skills.rl.sac.torch_threads`.
    robot_env, robot
        Train on a real robot (module docstring): the factory of its environment and the
        robot's settings (JSON values) kept with the run; a resume must give the same settings.
    algo
        The learner, one of :data:`contact_skills.rl.sac.ALGOS`: ``"sac"`` (the paper's, the
        default) or ``"crossq"`` (sb3-contrib's CrossQ with the paper's networks; needs the
        ``crossq`` extra). Stored with the run; a resume keeps it (a different one is an error).
        ``sac_kwargs`` then go to that learner.
    tensorboard
        A folder to log SB3's scalars and the task's success per episode to, as TensorBoard
        events (module docstring); needs the ``viz`` extra (else :class:`MissingExtra`, before
        any file is written). Not kept with the run: a resume logs only if given one again.

    Raises
    ------
    TrainingInterrupted
        When the robot's environment reports Ctrl-C between episodes, after the checkpoint.
    """
    import torch

    from contact_skills.rl.sac import OverlappedTraining, torch_threads

    t_start, cpu_start = time.perf_counter(), process_tree_cpu_seconds()
    if (robot is None) != (robot_env is None):
        raise ValueError("training on a robot needs both its environment and its settings")
    if tensorboard is not None:
        require_tensorboard()
    config, run_dir, manifest, run_id = _resolve_run(
        task, dmp, steps, seed, envs, run_dir, store, run_id, checkpoint_every, env_kwargs,
        sac_kwargs, robot, algo)
    dmp_obj = load_dmp(run_dir / "dmp.npz")
    n_envs = config["envs"]
    rows: list[dict[str, Any]] = list(manifest["curve"]) if manifest else []
    next_trials = manifest["next_trials"] if manifest else list(range(n_envs))
    on_robot = robot_env is not None
    if on_robot:
        subprocess = False  # the robot is this process's
        # one thread: torch's idle workers spin, beside a loop that needs its core every 1 ms
        threads = 1 if threads is None else threads

    torch.set_num_threads(threads if threads is not None else torch_threads(subprocess))
    if on_robot:
        venv = _robot_vec_env(robot_env, config, dmp_obj)
    else:
        venv = _vec_env(config["task"], dmp_obj, config["env"], config["seed"], next_trials,
                        subprocess)
    if subprocess:
        venv = OverlappedTraining(venv)
    state: dict[str, Any] = {"ended": [0] * n_envs, "last": manifest["step"] if manifest else 0,
                             "checkpoint": None, "checkpoint_id": None}
    if manifest:
        state["checkpoint"] = run_dir / "checkpoints" / manifest["model"]
    session = _Session(run_dir=run_dir, run_id=run_id, store=store, total=config["steps"],
                       n_envs=n_envs, rows=rows, next_trials=next_trials, state=state,
                       progress=progress, resumed_from=manifest["step"] if manifest else None,
                       t_start=t_start, since=len(rows))
    return _learn(session, venv, config, manifest, tensorboard, on_robot, subprocess, cpu_start)


@dataclass
class _Session:
    """One call of :func:`train`: the run, what this call has done to it so far (``state``:
    episodes ended per environment, the last checkpoint's step, path and store id; the learner
    once it is built) and the TensorBoard writer, shared by the checkpoints, the learning-curve
    callback and the :class:`RunInfo` it returns."""

    run_dir: Path
    run_id: int | None
    store: Any
    total: int
    n_envs: int
    rows: list[dict[str, Any]]
    next_trials: list[int]
    state: dict[str, Any]
    progress: Callable[[dict[str, Any]], None] | None
    resumed_from: int | None
    t_start: float
    since: int
    """Rows before this index were in an earlier checkpoint's ``checkpoint/success_rate``."""
    model: Any = None
    start_steps: int = 0
    writer: Any = None

    def checkpoint(self) -> None:
        """Write a checkpoint of the learner as it is (module docstring), and report it."""
        model, state, rows = self.model, self.state, self.rows
        model.run_pending()
        step = int(model.num_timesteps)
        n_envs = self.n_envs
        nt = [self.next_trials[i] + (state["ended"][i] + 1) * n_envs for i in range(n_envs)]
        path, cid = _write_checkpoint(model, self.run_dir, step, rows, nt, self.store,
                                      self.run_id, state["last"])
        state.update(last=step, checkpoint=path, checkpoint_id=cid)
        if self.writer is not None:
            ended = rows[self.since:]
            if ended:
                self.writer.add_scalar("checkpoint/success_rate",
                                       sum(r["success"] for r in ended) / len(ended), step)
            self.since = len(rows)
            self.writer.flush()
        if self.progress:
            self.progress({"checkpoint": str(path), "step": step, "total_steps": self.total})

    def checkpoint_if_new(self) -> None:
        """:meth:`checkpoint`, unless the last one is of the learner's current step."""
        if self.state["last"] != self.model.num_timesteps or self.state["checkpoint"] is None:
            self.checkpoint()

    def info(self) -> RunInfo:
        """What this call has done so far, as :func:`train` returns it."""
        model, state = self.model, self.state
        wall = time.perf_counter() - self.t_start
        return RunInfo(run_id=self.run_id, run_dir=self.run_dir, steps=int(model.num_timesteps),
                       total_steps=self.total, episodes=len(self.rows),
                       checkpoint=state["checkpoint"], checkpoint_id=state["checkpoint_id"],
                       resumed_from=self.resumed_from, wall_time=wall,
                       steps_per_second=(model.num_timesteps - self.start_steps)
                       / max(wall, 1e-9))


def _learn(session: _Session, venv, config: dict[str, Any], manifest: dict[str, Any] | None,
           tensorboard: str | Path | None, on_robot: bool, subprocess: bool,
           cpu_start: float) -> RunInfo:
    """Build the learner (new, or from the last checkpoint), train it to the run's total steps,
    checkpoint it and return what was done; on Ctrl-C between episodes checkpoint it as it is
    and raise :class:`TrainingInterrupted`. Closes ``venv`` and books the run's CPU time."""
    store, run_id = session.store, session.run_id
    try:
        session.model = model = _model(venv, config, manifest, session.run_dir, on_robot)
        if tensorboard is not None:
            from stable_baselines3.common.logger import configure

            model.set_logger(configure(str(tensorboard), ["tensorboard"]))
            session.writer = _tensorboard_writer(model.logger)
        if on_robot:
            _warm_up(model)
        if subprocess:
            venv.attach(model)
        session.start_steps = model.num_timesteps

        if store is not None:
            store.update_training_run(run_id, status="running")
        remaining = session.total - model.num_timesteps
        if remaining > 0:
            callback = _curve_callback(session.rows, session.state, session.progress,
                                       session.total, config["checkpoint_every"],
                                       session.checkpoint, between_episodes=on_robot,
                                       writer=session.writer)
            # with TensorBoard, SB3 dumps its scalars after every episode (default: every 4th)
            model.learn(remaining, callback=callback, reset_num_timesteps=False,
                        **({} if session.writer is None else {"log_interval": 1}))
        model.run_pending()
        session.checkpoint_if_new()
        if store is not None:
            store.update_training_run(run_id, status="finished", steps=int(model.num_timesteps))
        return session.info()
    except InterruptedAtRest as e:
        if session.model is None:
            raise
        session.checkpoint_if_new()  # the learner is between updates: its state is whole
        if store is not None:
            store.update_training_run(run_id, status="interrupted")
        raise TrainingInterrupted(session.info()) from e
    except BaseException:
        if store is not None:
            store.update_training_run(run_id, status="interrupted")
        raise
    finally:
        if session.writer is not None:
            session.model.logger.close()
        venv.close()  # joins the environments' processes, so that their CPU time counts
        if store is not None:
            store.add_training_cpu(run_id, process_tree_cpu_seconds() - cpu_start)


def _warm_up(model) -> None:
    """Run the policy once on a zero observation, with the arm at rest, both as it acts after
    ``learning_starts`` (sampled) and deterministically: torch's first pass through each sets up
    its kernels (tens of ms), which inside a robot's 1 kHz motion stalls the loop into a motion
    error. Under a forked RNG, so it draws none of the run's random numbers."""
    import torch

    obs = np.zeros(model.observation_space.shape, dtype=np.float32)
    with torch.random.fork_rng():
        for deterministic in (False, True):
            model.policy.predict(obs, deterministic=deterministic)


def _model(venv, config: dict[str, Any], manifest: dict[str, Any] | None, run_dir: Path,
           on_robot: bool = False):
    """A new SAC for the run (updating between episodes on a robot, :data:`BETWEEN_EPISODES`),
    or the one of its last checkpoint with its replay buffer, seeded reproducibly (a resume gets
    fresh exploration noise, seeded by the step it resumes at)."""
    from stable_baselines3.common.utils import set_random_seed

    from contact_skills.rl.sac import PaperSAC, make_learner

    seed = config["seed"]
    if manifest is None:
        set_random_seed(seed)
        model = make_learner(config.get("algo", "sac"), venv, total_steps=config["steps"],
                             n_envs=config["envs"], **config["sac"],
                             **(BETWEEN_EPISODES if on_robot else {}))
        model.action_space.seed(seed)
        return model
    ckpt_dir = run_dir / "checkpoints"
    model = PaperSAC.load(ckpt_dir / manifest["model"], env=venv, device="cpu")  # or CrossQ
    model.load_replay_buffer(ckpt_dir / manifest["replay_buffer"])
    set_random_seed(seed + manifest["step"])
    model.action_space.seed(seed + manifest["step"])
    return model


def _curve_callback(rows: list[dict[str, Any]], state: dict[str, Any],
                    progress: Callable[[dict[str, Any]], None] | None, total: int,
                    checkpoint_every: int, checkpoint: Callable[[], None], *,
                    between_episodes: bool = False, writer=None):
    """An SB3 callback that appends a learning-curve row per finished episode (and reports it to
    ``progress``, and to the TensorBoard ``writer`` if one is given) and writes a checkpoint
    every ``checkpoint_every`` steps (with ``between_episodes``, at the first end of an episode
    after that)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class _Curve(BaseCallback):
        def _on_step(self) -> bool:
            for i, (done, info) in enumerate(zip(self.locals["dones"], self.locals["infos"],
                                                 strict=True)):
                if done and "episode" in info:
                    state["ended"][i] += 1
                    row = {"step": int(self.num_timesteps), "episode": len(rows),
                           "ret": float(info["episode"]["r"]),
                           "success": int(bool(info.get("is_success", False))),
                           "length": int(info["episode"]["l"])}
                    rows.append(row)
                    if writer is not None:
                        for key in ("success", "ret", "length"):
                            writer.add_scalar(f"task/{'return' if key == 'ret' else key}",
                                              row[key], row["step"])
                    if progress:
                        progress({**row, "total_steps": total, "episodes": len(rows),
                                  "outcome": info.get("outcome"),
                                  "reason": info.get("reason")})
            due = self.num_timesteps - state["last"] >= checkpoint_every
            if due and (not between_episodes or any(self.locals["dones"])):
                checkpoint()
            return True

    return _Curve()


def _resolve_run(task, dmp, steps, seed, envs, run_dir, store, run_id, checkpoint_every,
                 env_kwargs, sac_kwargs, robot, algo=None):
    """``(config, run_dir, manifest or None, run_id)`` of a new or resumed run."""
    from contact_skills.rl.sac import ALGOS, crossq_class

    if algo is not None and algo not in ALGOS:
        raise ValueError(f"unknown learner {algo!r}; expected one of {', '.join(ALGOS)}")
    if run_id is not None:
        if store is None:
            raise ValueError("run_id needs the store that holds the run")
        config = store.get_training_run(run_id)["config"]
        run_dir = Path(config["run_dir"]) if run_dir is None else Path(run_dir)
    elif run_dir is None:
        raise ValueError("train needs run_dir (or a store and the run_id to resume)")
    else:
        run_dir = Path(run_dir)
        config = (json.loads((run_dir / "config.json").read_text())
                  if (run_dir / "config.json").exists() else None)
        if config is not None and store is not None:
            run_id = config.get("run_id")
            if run_id is None:
                raise ValueError(f"the run in {run_dir} was not registered in a store; resume "
                                 "it without one")
    if config is None:  # a new run
        if task is None:
            raise ValueError("a new training run needs a task")
        mod = get_task(task)
        dmp_id = int(dmp) if dmp is not None and not isinstance(dmp, ContactDMP) else None
        dmp_obj = (store.get_dmp(dmp_id) if dmp_id is not None and store is not None
                   else resolve_dmp(dmp, mod))
        config = _new_config(mod.name, dmp_obj, dmp_id, 40_000 if steps is None else steps,
                             0 if seed is None else seed, 1 if envs is None else envs,
                             5_000 if checkpoint_every is None else checkpoint_every,
                             dict(env_kwargs or {}), dict(sac_kwargs or {}), run_dir, robot,
                             algo or "sac")
        if config["algo"] == "crossq":
            crossq_class()  # sb3-contrib missing: one clear error, before any file is written
        if config["steps"] < 1 or config["envs"] < 1 or config["checkpoint_every"] < 1:
            raise ValueError(f"steps, envs and checkpoint_every must be positive, got "
                             f"{config['steps']}, {config['envs']}, {config['checkpoint_every']}")
        if robot is not None and config["envs"] != 1:
            raise ValueError("a robot is one environment: envs must be 1")
        run_dir.mkdir(parents=True, exist_ok=True)
        save_dmp(run_dir / "dmp.npz", dmp_obj)
        if store is not None:
            run_id = store.add_training_run(task=mod.name, dmp_id=dmp_id, config=config)
            config["run_id"] = run_id
            store.update_training_run(run_id, config=config)
        write_text(run_dir / "config.json", json.dumps(config, indent=1))
        return config, run_dir, None, run_id
    # a resume: the run's own settings
    given = {"task": None if task is None else get_task(task).name, "steps": steps,
             "seed": seed, "envs": envs, "checkpoint_every": checkpoint_every, "algo": algo}
    config.setdefault("algo", "sac")  # runs from before the option trained SAC
    for key, value in given.items():
        if value is not None and value != config[key]:
            raise ValueError(f"run in {run_dir} has {key}={config[key]!r}; cannot resume it with "
                             f"{key}={value!r}")
    if env_kwargs or sac_kwargs:
        raise ValueError("a resumed run keeps its environment and SAC settings")
    if robot != config.get("robot"):
        where = (f"on the robot {json.dumps(config['robot'])}" if config.get("robot")
                 else "in simulation")
        raise ValueError(f"run in {run_dir} was trained {where}; resume it the same way")
    if store is not None and run_id is not None:
        latest = store.latest_checkpoint(run_id)
        manifest_path = None if latest is None else Path(latest["path"]).with_suffix(".json")
    else:
        manifest_path = _latest_manifest(run_dir)
    manifest = None if manifest_path is None else json.loads(manifest_path.read_text())
    return config, run_dir, manifest, run_id


def _write_checkpoint(model, run_dir: Path, step: int, rows: list[dict[str, Any]],
                      next_trials: list[int], store, run_id: int | None,
                      previous_step: int) -> tuple[Path, int | None]:
    """Write checkpoint ``step`` (module docstring); returns its model path and store id."""
    ckpt = run_dir / "checkpoints"
    model_path, replay_path = ckpt / f"model_{step}.zip", ckpt / f"replay_{step}.pkl"
    atomic_write(model_path, lambda p: _to_file(p, model.save))
    atomic_write(replay_path, lambda p: _to_file(p, model.save_replay_buffer))
    write_text(run_dir / "learning_curve.csv", _curve_csv(rows))
    manifest = {"step": step, "model": model_path.name, "replay_buffer": replay_path.name,
                "next_trials": next_trials, "curve": rows}
    write_text(model_path.with_suffix(".json"), json.dumps(manifest))
    cid = None
    if store is not None:
        with store.transaction():
            store.add_learning_curve_rows(run_id, [r for r in rows if r["step"] > previous_step])
            cid = store.add_checkpoint(run_id, step, model_path)
            store.update_training_run(run_id, steps=step)
    for old in ckpt.glob("replay_*.pkl"):
        if old != replay_path:
            old.unlink()
    return model_path, cid
