"""``train``: the paper's SAC learning to set the stiffness online, as one run in this process
(:func:`_train_one`), several runs at once on an executor (:func:`_train_seeds`), or one run on
a real robot (:func:`_train_on_robot`, whose episodes run in :func:`_run_robot_training`).
A resumed run keeps its settings, a robot run's robot settings included."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from contact_skills.cli.common import (
    DEFAULT_DB,
    Db,
    Engine,
    Json,
    RayAddress,
    RobotSettings,
    WithForce,
    WithFt,
    WithMaxForce,
    WithRobot,
    WithTcp,
    WithWorkspace,
    ctrl_c,
    emit,
    executor_from_options,
    interrupted,
    open_store,
    parse_seeds,
    parse_vector,
    parse_workspace,
    progress_bar,
    table,
)

if TYPE_CHECKING:
    from contact_skills.storage.store import Store

__all__ = ["train"]

RESUME_TRAINING = ("each training run keeps its last checkpoint; 'contact-skills list' shows "
                   "the runs and 'contact-skills train --resume RUN' continues one")
"""What an interrupted training keeps, and how to go on."""

Task = Annotated[str, typer.Option("--task", help="Task to learn, e.g. adhesive-strip.")]
Dmp = Annotated[int | None, typer.Option(
    "--dmp", help="DMP id (default: the task's own simulated demonstration, fitted and "
    "cached).")]
Steps = Annotated[int, typer.Option("--steps", min=1, help="Environment steps (paper: 40k).")]
Seed = Annotated[int, typer.Option(
    help="Seed of the training trials and the learner (default 1: evaluation uses seed 0, "
    "so the trials a policy is evaluated on are held out).")]
Seeds = Annotated[str | None, typer.Option(
    "--seeds", help="Several training runs at once, one per seed, e.g. '1,2,3' (instead of "
    "--seed): each a job of --executor, in RUN_DIR/seed<N>.")]
Workers = Annotated[int, typer.Option(
    "--workers", min=1, help="With --seeds: runs at once on this machine (processes, or "
    "the CPUs of a local Ray); each run is a learner and its environment process.")]
Envs = Annotated[int, typer.Option("--envs", min=1, help="Parallel environments.")]
Resume = Annotated[int | None, typer.Option(
    "--resume", help="Training run id to continue from its last checkpoint.")]
RunDir = Annotated[Path | None, typer.Option(
    "--run-dir", help="Directory of the run's files (default runs/<task>-<unix time>).")]
CheckpointEvery = Annotated[int | None, typer.Option(
    "--checkpoint-every", min=1, help="Steps between checkpoints (default 5000; a resumed "
    "run keeps its own).")]
PolicyPeriod = Annotated[int | None, typer.Option(
    "--policy-period", min=1, help="Control cycles (1 ms) per policy step (default: the "
    "environment's, 100 = 10 Hz).")]
OffsetRange = Annotated[str | None, typer.Option(
    "--offset-range", metavar="LO,HI", help="Shift each training episode along base +y by "
    "a draw from LO..HI mm (default: the paper's unshifted training).")]
RewardScale = Annotated[str, typer.Option(
    "--reward-scale", help="'paper': the reward's e_term as the paper gives them; "
    "'termination': each set to the task's own termination threshold (the strip's 7 N).")]
Completion = Annotated[str, typer.Option(
    "--completion", help="'paper': the reward's completion term pays every episode that "
    "ran to its end; 'task': only those the task judges successful (a finished failure "
    "scores as terminated).")]
Realtime = Annotated[bool | None, typer.Option(
    "--realtime/--no-realtime", help="With --robot: require a real-time kernel (default; "
    "a resumed run keeps its own); --no-realtime for a simulator such as franka-sim.")]
Tensorboard = Annotated[Path | None, typer.Option(
    "--tensorboard", metavar="DIR", file_okay=False, help="Log TensorBoard events to DIR "
    "(with --seeds, DIR/seedN for the seed N's run): SB3's own scalars (rollout/, "
    "train/, time/) after every episode, the task's task/success, task/return and "
    "task/length per episode, and checkpoint/success_rate (the share of the training "
    "episodes since the previous checkpoint that succeeded) per checkpoint. View with: "
    "tensorboard --logdir DIR. Needs the viz extra: pip install -e \".[viz]\".")]


def train(
    task: Task = "adhesive-strip",
    dmp: Dmp = None,
    steps: Steps = 40_000,
    seed: Seed = 1,
    seeds: Seeds = None,
    workers: Workers = 2,
    executor: Engine = "processes",
    ray_address: RayAddress = None,
    envs: Envs = 1,
    resume: Resume = None,
    run_dir: RunDir = None,
    checkpoint_every: CheckpointEvery = None,
    policy_period: PolicyPeriod = None,
    offset_range: OffsetRange = None,
    reward_scale: RewardScale = "paper",
    completion: Completion = "paper",
    robot: WithRobot = None,
    ft: WithFt = None,
    tcp: WithTcp = None,
    workspace: WithWorkspace = None,
    max_force: WithMaxForce = None,
    force: WithForce = False,
    realtime: Realtime = None,
    tensorboard: Tensorboard = None,
    db: Db = DEFAULT_DB,
    as_json: Json = False,
) -> None:
    """Train the paper's SAC to set the stiffness online (checkpoints and learning curve in the
    store; resume with --resume RUN after any interruption, kill -9 included). With --seeds,
    several runs train at once, as worker processes or Ray tasks. With --robot, SAC trains on a
    real robot, the task being the --dmp's: one episode of the DMP per training episode, each
    stored; Ctrl-C brakes the arm to rest, writes a checkpoint and stops. A resumed run keeps
    its settings (--robot's included): options given again must agree with them. With
    --tensorboard DIR, the training's curves go to DIR as TensorBoard events."""
    from contact_skills.rl.train import require_tensorboard

    if tensorboard is not None:
        require_tensorboard()  # before any work
    env_kwargs = _env_kwargs(policy_period, offset_range, reward_scale, completion)
    if robot is None and resume is not None and seeds is None and _robot_settings_of(db, resume):
        robot = ""  # trained on a robot: resumed there, with the run's settings
    if robot is not None:
        if seeds is not None or envs != 1 or offset_range is not None or executor != "processes":
            raise typer.BadParameter("a robot trains one run in one environment, where it "
                                     "stands: no --seeds, --envs, --offset-range or --executor",
                                     param_hint="'--robot'")
        given = {"robot": robot or None, "ft": ft,
                 "tcp": None if tcp is None else parse_vector(tcp, "'--tcp'"),
                 "workspace": parse_workspace(workspace), "max_force": max_force,
                 "realtime": realtime}
        _train_on_robot(dmp, steps, seed, resume, run_dir, checkpoint_every, env_kwargs, given,
                        force, db, as_json, tensorboard)
        return
    if seeds is not None:
        _train_seeds(task, dmp, steps, parse_seeds(seeds), envs, run_dir, checkpoint_every,
                     env_kwargs, executor_from_options(executor, workers, ray_address), resume,
                     db, as_json, tensorboard)
        return
    if executor != "processes" or ray_address is not None:
        raise typer.BadParameter("a single run trains in this process; give --seeds to train "
                                 "several at once on an executor", param_hint="'--executor'")
    _train_one(task, dmp, steps, seed, envs, resume, run_dir, checkpoint_every, env_kwargs, db,
               as_json, tensorboard)


def _env_kwargs(policy_period: int | None, offset_range: str | None, reward_scale: str,
                completion: str) -> dict[str, Any]:
    """The training environment's settings the options change (none: the environment's
    own)."""
    from contact_skills.rl.reward import COMPLETIONS, REWARD_SCALES

    env_kwargs: dict[str, Any] = {}
    if policy_period is not None:
        env_kwargs["policy_period"] = policy_period
    if offset_range is not None:
        env_kwargs["offset_range"] = _parse_range_mm(offset_range)
    for name, value, choices in (("reward_scale", reward_scale, REWARD_SCALES),
                                 ("completion", completion, COMPLETIONS)):
        if value not in choices:
            raise typer.BadParameter(f"expected one of {', '.join(choices)}, got {value!r}",
                                     param_hint=f"'--{name.replace('_', '-')}'")
        if value != "paper":
            env_kwargs[name] = value
    return env_kwargs


def _parse_range_mm(text: str) -> tuple[float, float]:
    """``"0,3"`` (mm) -> ``(0.0, 0.003)`` (m), low <= high."""
    try:
        lo, hi = (float(v) * 1e-3 for v in text.split(","))
    except ValueError:
        lo = hi = math.nan
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise typer.BadParameter(f"expected LO,HI in mm with LO <= HI, got {text!r}",
                                 param_hint="'--offset-range'")
    return lo, hi


def _train_one(task: str, dmp: int | None, steps: int, seed: int, envs: int, resume: int | None,
               run_dir: Path | None, checkpoint_every: int | None, env_kwargs: dict[str, Any],
               db: Path, as_json: bool, tensorboard: Path | None) -> None:
    """``train`` without ``--seeds`` or ``--robot``: one run (new, or ``resume``d with its own
    settings) in this process, a bar of its steps."""
    from contact_skills.rl.train import train as train_run

    with open_store(db, create=True) as store:
        if resume is None:
            if dmp is not None:
                store.dmp_info(dmp)  # unknown id: one line, before any work
            folder = run_dir or Path("runs") / f"{task}-{int(time.time())}"
        else:
            store.get_training_run(resume)
            folder = run_dir
        with ctrl_c(RESUME_TRAINING), progress_bar(as_json) as progress:
            job = progress.add_task(f"SAC on {task}", total=steps)

            def on_progress(info: dict[str, Any]) -> None:
                progress.update(job, completed=info.get("step", 0), total=info["total_steps"])

            info = train_run(None if resume is not None else task,
                             None if resume is not None else dmp,
                             steps=None if resume is not None else steps,
                             seed=None if resume is not None else seed,
                             envs=None if resume is not None else envs, run_dir=folder,
                             store=store, run_id=resume, checkpoint_every=checkpoint_every,
                             progress=on_progress,
                             env_kwargs=None if resume is not None or not env_kwargs
                             else env_kwargs, tensorboard=tensorboard)
    out = {"id": info.run_id, "run_dir": str(info.run_dir), "steps": info.steps,
           "total_steps": info.total_steps, "episodes": info.episodes,
           "checkpoint_id": info.checkpoint_id, "checkpoint": str(info.checkpoint),
           "resumed_from": info.resumed_from, "steps_per_second": info.steps_per_second,
           "seconds": info.wall_time}

    def render(c) -> None:
        c.print(f"training run {out['id']}: {out['steps']}/{out['total_steps']} steps, "
                f"{out['episodes']} episodes, {out['steps_per_second']:.1f} steps/s; "
                f"policy = checkpoint {out['checkpoint_id']} ({out['checkpoint']})",
                markup=False, highlight=False)

    emit(as_json, out, render)


def _train_seeds(task: str, dmp: int | None, steps: int, seeds: list[int], envs: int,
                 run_dir: Path | None, checkpoint_every: int | None, env_kwargs: dict[str, Any],
                 engine, resume: int | None, db: Path, as_json: bool,
                 tensorboard: Path | None = None) -> None:
    """``train --seeds``: one new run per seed on ``engine``, a bar of runs done and their ETA
    (a run's steps are counted where it runs)."""
    from contact_skills.rl.train import train_seeds

    if resume is not None:
        raise typer.BadParameter("--resume continues one run; resume each of several by its id",
                                 param_hint="'--seeds'")
    with open_store(db, create=True) as store:
        if dmp is not None:
            store.dmp_info(dmp)  # unknown id: one line, before any work
    root = run_dir or Path("runs") / f"{task}-{int(time.time())}"
    t0 = time.perf_counter()
    with ctrl_c(RESUME_TRAINING), engine, progress_bar(as_json) as progress:
        job = progress.add_task(f"SAC on {task}, {len(seeds)} seeds (runs)", total=len(seeds))
        runs = train_seeds(task, dmp, seeds, root, db=db, workers=engine,
                           on_run=lambda info: progress.advance(job), steps=steps, envs=envs,
                           checkpoint_every=checkpoint_every,
                           env_kwargs=env_kwargs or None,
                           **({} if tensorboard is None else {"tensorboard": tensorboard}))
    out = {"runs": [{"id": r.run_id, "seed": s, "run_dir": str(r.run_dir), "steps": r.steps,
                     "episodes": r.episodes, "checkpoint_id": r.checkpoint_id,
                     "checkpoint": str(r.checkpoint), "steps_per_second": r.steps_per_second,
                     "seconds": r.wall_time} for s, r in zip(seeds, runs, strict=True)],
           "seeds": seeds, "seconds": time.perf_counter() - t0}

    def render(c) -> None:
        c.print(table(f"{len(seeds)} training runs of SAC on {task} "
                      f"({out['seconds']:.1f} s)",
                      ["run", "seed", "steps", "episodes", "steps/s", "checkpoint"],
                      [[r["id"], r["seed"], r["steps"], r["episodes"],
                        f"{r['steps_per_second']:.1f}", r["checkpoint_id"]]
                       for r in out["runs"]]))

    emit(as_json, out, render)


def _robot_settings_of(db: Path, run_id: int) -> dict[str, Any] | None:
    """The robot settings training run ``run_id`` keeps, or None if it trained in simulation."""
    with open_store(db) as store:
        return store.get_training_run(run_id)["config"].get("robot")


def _robot_of_run(db: Path, resume: int | None,
                  given: dict[str, Any]) -> tuple[RobotSettings, dict[str, Any]]:
    """The robot a run trains on and the settings it keeps
    (:data:`~contact_skills.hardware.training.ROBOT_SETTINGS`): a new run's are the options
    ``given`` (None where not given) over the defaults, a resumed run's its own, which the
    options given may only confirm."""
    from contact_skills.hardware.training import resolve_settings

    kept = None if resume is None else _robot_settings_of(db, resume)
    if resume is not None and kept is None:
        raise ValueError(f"training run {resume} was trained in simulation; resume it without "
                         "--robot")
    settings = resolve_settings(given, kept, resume)
    return RobotSettings.of(**settings), settings if kept is None else kept


def _train_on_robot(dmp: int | None, steps: int, seed: int, resume: int | None,
                    run_dir: Path | None, checkpoint_every: int | None,
                    env_kwargs: dict[str, Any], given: dict[str, Any], force: bool, db: Path,
                    as_json: bool, tensorboard: Path | None = None) -> None:
    """``train --robot``: the pre-flight check (unless ``--force``), then SAC on the robot
    (:func:`_run_robot_training`), every episode stored at full rate. A resumed run takes its
    robot settings from the run (``given["robot"]`` None: not given)."""
    from contact_skills.hardware import connection as hw
    from contact_skills.hardware.training import run_episode_count
    from contact_skills.runtime import get_task

    robot, settings = _robot_of_run(db, resume, given)
    with open_store(db) as store:
        if resume is None:
            if dmp is None:
                raise typer.BadParameter("train --robot needs the skill's --dmp",
                                         param_hint="'--dmp'")
            dmp_id = dmp
        else:
            dmp_id = store.get_training_run(resume)["dmp_id"]
        task = get_task(store.dmp_info(dmp_id)["task"])
        skill = store.get_dmp(dmp_id)
        K0 = env_kwargs.get("K0", task.stiffness)
        kind = robot.target.kind
        verdict = hw.preflight(skill, task, K0, kind, force=force, policy=True)
        folder = run_dir or (None if resume is not None
                             else Path("runs") / f"{task.name}-{kind}-{int(time.time())}")
        new = resume is None
        info, episodes = _run_robot_training(
            store, robot, task, skill, dmp_id, settings, force=force,
            steps=steps if new else None, seed=seed if new else None, run_dir=folder,
            run_id=resume, checkpoint_every=checkpoint_every, progress=_episode_lines(as_json),
            env_kwargs=(env_kwargs or None) if new else None, tensorboard=tensorboard)
        in_store = run_episode_count(store, dmp_id, info.run_id)
    out = {"id": info.run_id, "run_dir": str(info.run_dir), "steps": info.steps,
           "total_steps": info.total_steps, "episodes": info.episodes,
           "checkpoint_id": info.checkpoint_id, "checkpoint": str(info.checkpoint),
           "resumed_from": info.resumed_from, "steps_per_second": info.steps_per_second,
           "seconds": info.wall_time, "robot": robot.robot, "ft": robot.ft, "dmp": dmp_id,
           "task": task.name, "check": verdict.verdict, "episode_ids": episodes,
           "stored_episodes": in_store}
    emit(as_json, out, lambda c: c.print(
        f"training run {out['id']} on {robot.robot}: {out['steps']}/{out['total_steps']} "
        f"steps, {out['episodes']} episodes learnt from; {in_store} of the run's episodes in "
        f"{db}, {len(episodes)} of them from this session; policy = checkpoint "
        f"{out['checkpoint_id']} ({out['checkpoint']})", markup=False, highlight=False))


def _episode_lines(quiet: bool) -> Callable[[dict[str, Any]], None]:
    """The robot training's progress: one line per episode and checkpoint on stderr, printed
    between episodes (a progress bar would redraw from a thread beside the 1 kHz loop); none
    with ``quiet``."""

    def on_progress(info: dict[str, Any]) -> None:
        if quiet:
            return
        if "checkpoint" in info:
            line = f"checkpoint at step {info['step']}: {info['checkpoint']}"
        else:
            why = f" ({info['reason']})" if info.get("reason") else ""
            line = (f"step {info['step']}/{info['total_steps']}: episode {info['episode']} "
                    f"{info['outcome']}{why}, return {info['ret']:.3g}")
        typer.echo(line, err=True)

    return on_progress


def _run_robot_training(store: Store, robot: RobotSettings, task, skill, dmp_id: int,
                        settings: dict[str, Any], *, force: bool, **training: Any):
    """Connect, check that the arm is at the skill's start (unless ``force``), and train on it
    (:func:`~contact_skills.hardware.training.train_on_robot` with ``training``'s arguments):
    the run's info and the ids of the episodes stored. Ctrl-C: one line with what was kept and
    how to go on, exit 130."""
    from contact_skills.hardware import connection as hw
    from contact_skills.hardware.training import train_on_robot
    from contact_skills.rl.train import TrainingInterrupted

    with robot.connect() as arm:
        hw.check_start(arm, skill, force=force)
        try:
            return train_on_robot(arm, task, store, dmp_id, robot.target.kind, settings,
                                  **training)
        except TrainingInterrupted as e:
            run = e.info
            interrupted(f"training run {run.run_id} at step {run.steps}, checkpoint "
                        f"{run.checkpoint_id} ({run.checkpoint}), {len(e.episode_ids)} "
                        f"episode(s) stored; continue with --resume {run.run_id}")
        except KeyboardInterrupt as e:
            interrupted(f"{len(getattr(e, 'episode_ids', []))} episode(s) stored, not the "
                        "one the second Ctrl-C ended, and no checkpoint since the last; "
                        + RESUME_TRAINING, twice=True)
