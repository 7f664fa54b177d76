"""``execute``: a DMP on its task at a fixed stiffness or under a trained policy, in simulation
(:func:`_run_simulated`, trials on an executor) or on a real robot (:func:`_run_on_robot`,
episodes after the pre-flight check); every episode is stored as it finishes."""

from __future__ import annotations

import math
import time
from collections import Counter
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
    WithRealtime,
    WithRobot,
    WithTcp,
    WithWorkspace,
    ctrl_c,
    emit,
    executor_from_options,
    interrupted,
    open_store,
    parse_stiffness,
    parse_vector,
    progress_bar,
    table,
)

if TYPE_CHECKING:
    from contact_skills.storage.store import Store

__all__ = ["execute"]

Dmp = Annotated[int, typer.Option("--dmp", help="DMP id; its demonstration names the task.")]
Stiffness = Annotated[str | None, typer.Option(
    "--stiffness", help="Fixed stiffness 'Kp,Ko' (N/m, Nm/rad; isotropic) or six values "
    "'Kx,Ky,Kz,Krx,Kry,Krz'.")]
Policy = Annotated[int | None, typer.Option(
    "--policy", help="Checkpoint id of a trained SAC policy (from 'train') that sets the "
    "stiffness online, instead of --stiffness.")]
Trials = Annotated[int, typer.Option("--trials", min=1, help="Number of trials.")]
OffsetY = Annotated[float, typer.Option(
    "--offset-y", help="Shift of the base frame along +y in m (the paper's 1 mm test: "
    "0.001).")]
GoalOffset = Annotated[str | None, typer.Option(
    "--goal-offset", help="Re-target the DMP: move its goal by 'dx,dy,dz' m (base frame), "
    "e.g. to a measured hole position; on axes the demonstration returns to its start the "
    "whole movement moves.")]
Seed = Annotated[int, typer.Option(help="Seed of the trials' variation.")]
Workers = Annotated[int, typer.Option(
    "--workers", min=1, help="Worker processes (default 1); results do not depend on it.")]
Condition = Annotated[str, typer.Option(
    help="Name of the experimental group, stored with each episode.")]
WrenchCutoff = Annotated[float | None, typer.Option(
    "--wrench-cutoff", help="Cut-off (Hz) of the first-order low-pass on the measured "
    "wrench before the admittance controller (default: off, as the paper); 0 is off.")]


def execute(
    dmp: Dmp,
    stiffness: Stiffness = None,
    policy: Policy = None,
    trials: Trials = 100,
    offset_y: OffsetY = 0.0,
    goal_offset: GoalOffset = None,
    seed: Seed = 0,
    workers: Workers = 1,
    executor: Engine = "processes",
    ray_address: RayAddress = None,
    condition: Condition = "fixed",
    wrench_cutoff: WrenchCutoff = None,
    robot: WithRobot = None,
    ft: WithFt = "robot",
    tcp: WithTcp = "0,0,0",
    workspace: WithWorkspace = None,
    max_force: WithMaxForce = None,
    force: WithForce = False,
    realtime: WithRealtime = True,
    db: Db = DEFAULT_DB,
    as_json: Json = False,
) -> None:
    """Execute a DMP on its task at a fixed stiffness or under a trained policy, store every
    episode, report the outcomes.

    Trial i of a run seeded N samples its variation (fixture placement, friction, start pose,
    sensor noise) from (N, i), so results are the same for any number of --workers, and a policy
    meets exactly the trials a fixed stiffness meets. Each episode (with K(t)) is stored as soon
    as it finishes: an interrupted run keeps what it finished. Failures are counted by kind:
    terminated by which state element, error by which libfranka error, or finished without
    completing the task.
    """
    _check_options(stiffness, policy, offset_y, wrench_cutoff)
    if robot is not None:
        robot_settings = RobotSettings.parse(robot, ft, tcp, workspace, max_force, realtime)
        return _execute_on_robot(dmp, stiffness, policy, trials, condition, wrench_cutoff,
                                 robot_settings, force, db, as_json)
    offset = [0.0, float(offset_y), 0.0]
    retarget = None if goal_offset is None else parse_vector(goal_offset, "'--goal-offset'")
    engine = executor_from_options(executor, workers, ray_address)
    from contact_skills.control.filters import DEFAULT_WRENCH_CUTOFF
    from contact_skills.runtime import get_task

    with open_store(db) as store:
        task = store.dmp_info(dmp)["task"]
        try:
            module = get_task(task)
        except ValueError as e:
            raise ValueError(f"DMP {dmp} was fitted to a {task!r} demonstration: {e}") from None
        options: dict[str, Any] = {} if retarget is None else {"goal_offset": retarget}
        source = _stiffness_source(store, module, stiffness, policy)
        if policy is None:
            cutoff = DEFAULT_WRENCH_CUTOFF if wrench_cutoff is None else (wrench_cutoff or None)
            options["wrench_cutoff"] = cutoff
        else:
            condition = "SAC" if condition == "fixed" else condition
        with engine:
            out = _run_simulated(store, dmp, module, source, trials, offset, seed, engine,
                                 condition, as_json, policy, options)
    out.update(workers=workers, executor=executor, ray_address=ray_address)
    title = (f"DMP {dmp} on {task}, {source.label}, offset y {1e3 * offset_y:g} mm, "
             f"{trials} trials (seed {seed}): success rate {100 * out['success_rate']:.1f} %")
    emit(as_json, out, lambda c: _render_trials(c, out, title, db))


def _check_options(stiffness: str | None, policy: int | None, offset_y: float,
                   wrench_cutoff: float | None) -> None:
    """The options' consistency and formats, before the database is opened."""
    if (stiffness is None) == (policy is None):
        raise typer.BadParameter("give exactly one of --stiffness and --policy",
                                 param_hint="'--stiffness' / '--policy'")
    if policy is not None and wrench_cutoff is not None:
        raise typer.BadParameter("a policy runs with the settings of its training run",
                                 param_hint="'--wrench-cutoff'")
    if stiffness is not None:
        parse_stiffness(stiffness)  # the format, before the database is opened
    if not math.isfinite(offset_y):
        raise typer.BadParameter(f"must be finite, got {offset_y}", param_hint="'--offset-y'")
    if wrench_cutoff is not None and not (math.isfinite(wrench_cutoff) and wrench_cutoff >= 0):
        raise typer.BadParameter(f"must be >= 0 Hz, got {wrench_cutoff}",
                                 param_hint="'--wrench-cutoff'")


def _stiffness_source(store: Store, task, stiffness: str | None, policy: int | None):
    """``--stiffness`` within the task's gain limits, or ``--policy``'s checkpoint (an unknown
    one fails here, before any simulation or motion)."""
    from contact_skills.runtime import stiffness_source

    if policy is None:
        return stiffness_source({"kind": "fixed", "K": parse_stiffness(stiffness, task.limits)})
    return stiffness_source({"kind": "policy", "checkpoint": store.get_checkpoint(policy)["path"]})


def _render_trials(c, out: dict[str, Any], title: str, db: Path) -> None:
    n = out["trials"]
    rows = [["success", out["successes"], f"{100 * out['successes'] / n:.1f}"]]
    rows += [[kind, k, f"{100 * k / n:.1f}"] for kind, k in out["failures"].items()]
    c.print(table(title, ["outcome", "trials", "%"], rows))
    ids = out["episode_ids"]
    c.print(f"episodes {ids[0]}-{ids[-1]} in {db} ({out['seconds']:.1f} s)", markup=False,
            highlight=False)


def _run_simulated(store: Store, dmp_id: int, task, source, n: int, offset: list[float],
                   seed: int, executor, condition: str, quiet: bool, policy: int | None,
                   options: dict[str, Any]) -> dict[str, Any]:
    """Run trials ``0 .. n - 1`` of ``task`` under the stiffness ``source`` on ``executor``,
    storing each episode as it finishes."""
    from contact_skills.runtime import run_trials
    from contact_skills.storage.persistence import save

    dmp = store.get_dmp(dmp_id)
    K0 = [float(k) for k in source.initial(task)]
    ids: dict[int, int] = {}
    t0 = time.perf_counter()

    def kept() -> str:
        return f"{len(ids)} of {n} episode(s) stored in {store.path}"

    with ctrl_c(kept), progress_bar(quiet) as progress:
        job = progress.add_task(f"{task.name} trials", total=n)

        def on_result(r) -> None:
            ids[r.trial] = save(store, r)
            progress.advance(job)

        results = run_trials(task, dmp, source, range(n), seed=seed, offset=offset,
                             workers=executor, on_result=on_result, dmp_id=dmp_id,
                             policy_id=policy, condition=condition, **options)
    failures = Counter(r.failure for r in results if not r.success)
    successes = sum(r.success for r in results)
    return {"trials": n, "successes": successes, "success_rate": successes / n,
            "failures": dict(failures.most_common()),
            "episode_ids": [ids[r.trial] for r in results],
            "dmp": dmp_id, "task": task.name, "stiffness": K0, "offset": offset, "seed": seed,
            "condition": condition, "policy": policy,
            "wrench_cutoff": options.get("wrench_cutoff"),
            "seconds": time.perf_counter() - t0}


def _execute_on_robot(dmp_id: int, stiffness: str | None, policy: int | None, n: int,
                      condition: str, wrench_cutoff: float | None, robot: RobotSettings,
                      force: bool, db: Path, as_json: bool) -> None:
    """``execute --robot``: the pre-flight check (unless ``--force``), then ``n`` episodes on the
    robot (:func:`_run_on_robot`)."""
    from contact_skills.hardware import connection as hw
    from contact_skills.runtime import get_task

    with open_store(db) as store:
        task = get_task(store.dmp_info(dmp_id)["task"])
        skill = store.get_dmp(dmp_id)
        source = _stiffness_source(store, task, stiffness, policy)
        if policy is not None:
            condition = "SAC" if condition == "fixed" else condition  # as in simulation
        K0 = [float(k) for k in source.initial(task)]
        verdict = hw.preflight(skill, task, K0, robot.target.kind, force=force,
                               policy=policy is not None)
        runs, episodes = _run_on_robot(store, robot, dmp_id, skill, task, source, n,
                                       condition, policy, wrench_cutoff, force)
    outcomes = Counter(r.reason or r.outcome for r in runs)
    out = {"robot": robot.robot, "ft": robot.ft, "dmp": dmp_id, "task": task.name,
           "episodes": n, "episode_ids": episodes, "outcomes": dict(outcomes),
           "check": verdict.verdict, "timing": [r.info["timing"] for r in runs]}
    emit(as_json, out, lambda c: c.print(
        f"{n} episode(s) of DMP {dmp_id} on {robot.robot}: {dict(outcomes)}; episodes "
        f"{episodes} in {db}", markup=False, highlight=False))


def _run_on_robot(store: Store, robot: RobotSettings, dmp_id: int, skill, task, source, n: int,
                  condition: str, policy: int | None, wrench_cutoff: float | None,
                  force: bool) -> tuple[list, list[int]]:
    """Connect, check that the arm is at the skill's start (unless ``force``), and run ``n``
    episodes on its rig (:class:`~contact_skills.runtime.franka_rig.FrankaRig`), each stored at
    full rate as it ends; the results and their ids. Ctrl-C: one line with what was stored,
    exit 130."""
    from contact_skills.core.interruption import InterruptedAtRest
    from contact_skills.hardware import connection as hw
    from contact_skills.runtime import run_trials
    from contact_skills.runtime.franka_rig import FrankaRig
    from contact_skills.storage.persistence import save

    episodes: list[int] = []
    options = {} if not wrench_cutoff else {"wrench_cutoff": wrench_cutoff}
    with robot.connect() as arm:
        hw.check_start(arm, skill, force=force)
        try:
            runs = run_trials(task, skill, source, range(n), rig=FrankaRig(arm, robot.target.kind),
                              on_result=lambda r: episodes.append(save(store, r)),
                              dmp_id=dmp_id, policy_id=policy, condition=condition, **options)
        except InterruptedAtRest:
            interrupted(f"{len(episodes)} episode(s) stored ({episodes})")
        except KeyboardInterrupt:
            interrupted(f"{len(episodes)} episode(s) stored ({episodes}), not the one "
                        "the second Ctrl-C ended", twice=True)
    return runs, episodes
