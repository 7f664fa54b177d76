"""The ``contact-skills`` command line (typer).

Every command takes ``--db PATH`` (default ``./contact-skills.db``) and ``--json`` (one JSON object
on stdout; a command that creates a record reports its ``"id"``). Errors exit non-zero with one
line on stderr and leave the database unchanged; set ``CONTACT_SKILLS_DEBUG=1`` for a traceback.

What the commands share (options, output, errors, progress bars, the parsers and the robot
settings) is in :mod:`contact_skills.cli.common`, the stage bars in
:mod:`contact_skills.cli.stage_bars`. Heavy modules (numpy, the store, DMPs, later MuJoCo and
torch) are imported inside the commands, so that ``--help`` and unrelated commands stay fast.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from contact_skills.cli.common import (
    DEFAULT_DB,
    Db,
    Engine,
    Group,
    Json,
    RayAddress,
    WithForce,
    WithFt,
    WithMaxForce,
    WithRealtime,
    WithRobot,
    WithTcp,
    WithWorkspace,
    ctrl_c,
    emit,
    error,
    executor_from_options,
    interrupted,
    open_store,
    parse_seeds,
    parse_stiffness,
    parse_vector,
    progress_bar,
    table,
    when,
)
from contact_skills.cli.robot import robot_app
from contact_skills.cli.stage_bars import StageBars
from contact_skills.cli.study import study_app

if TYPE_CHECKING:
    from contact_skills.core.demonstration import Demonstration
    from contact_skills.storage.store import Store

__all__ = ["app"]

EXAMPLE_BASIS = (100, 1_000, 10_000)

app = typer.Typer(
    cls=Group,
    name="contact-skills",
    help="One-shot contact DMPs with impedance adapted by reinforcement learning.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="markdown",
)


def _read_csv(path: Path, task: str, sample_rate: float | None, **kw: Any) -> Demonstration:
    from contact_skills.core.demonstration import Demonstration

    return Demonstration.from_csv(path, task=task, sample_rate=sample_rate, **kw)


def _demo_summary(demo: Demonstration) -> dict[str, Any]:
    return {"task": demo.task, "source": demo.source, "sample_rate": demo.sample_rate,
            "n_samples": len(demo), "duration": demo.duration, "notes": demo.notes,
            "meta": demo.meta}


def _fit(demo: Demonstration, n_basis: int) -> tuple[Any, dict[str, Any]]:
    """Fit a ContactDMP and measure it against the demonstration; nothing is stored here."""
    from contact_skills.dmp import ContactDMP
    from contact_skills.dmp.metrics import reproduction_errors

    t0 = time.perf_counter()
    dmp = ContactDMP.fit(demo, n_basis)
    seconds = time.perf_counter() - t0
    return dmp, {"n_basis": int(n_basis), "fit_seconds": seconds, **reproduction_errors(dmp, demo)}


def _fit_table(title: str, fits: list[dict[str, Any]]):
    return table(
        title,
        ["DMP", "basis", "pos RMSE [mm]", "ori RMSE [deg]", "F RMSE [N]", "M RMSE [Nm]",
         "fit [s]"],
        [[f["id"], f"{f['n_basis']:,}", f"{1e3 * f['position_rmse']:.3g}",
          f"{math.degrees(f['orientation_rmse']):.3g}", f"{f['force_rmse']:.3g}",
          f"{f['torque_rmse']:.3g}", f"{f['fit_seconds']:.2f}"] for f in fits],
    )


@app.command("import")
def import_(
    file: Annotated[Path, typer.Argument(
        help="CSV with header t,x,y,z,qw,qx,qy,qz,fx,fy,fz,mx,my,mz.", dir_okay=False)],
    task: Annotated[str, typer.Option(help="Task name, e.g. peg_in_hole.")] = "unknown",
    sample_rate: Annotated[float | None, typer.Option(
        help="Nominal sample rate in Hz; default: estimated from the time column.")] = None,
    db: Db = DEFAULT_DB,
    as_json: Json = False,
) -> None:
    """Validate a demonstration CSV and store it."""
    demo = _read_csv(file, task, sample_rate)  # before touching the database
    with open_store(db, create=True) as store:
        demo_id = store.add_demonstration(demo)
    out = {"id": demo_id, "file": str(file), **_demo_summary(demo)}
    message = (f"imported {file} as demonstration {demo_id}: {len(demo)} samples, "
               f"{demo.duration:.3f} s at {demo.sample_rate:g} Hz, task {demo.task}"
               + (" (resampled to a uniform grid)" if demo.meta.get("resampled") else ""))
    emit(as_json, out, lambda c: c.print(message, markup=False, highlight=False))


@app.command()
def record(
    task: Annotated[str, typer.Argument(help="Task the demonstration is of, e.g. peg-in-hole.")],
    robot: Annotated[str, typer.Option(
        "--robot", help="The robot: fr3:IP or panda:IP (see 'Run it on your robot' in the "
        "README).")],
    ft: Annotated[str, typer.Option(
        "--ft", help="The wrench source, netft:IP[:PORT][,cpf=N,cpt=N] (a flange sensor over "
        "RDT) or robot (the robot's own estimate, which also reads the guiding hand).")
    ] = "robot",
    tcp: Annotated[str, typer.Option("--tcp", help="The TCP in the flange frame 'x,y,z' m.")
                   ] = "0,0,0",
    duration: Annotated[float | None, typer.Option(
        "--duration", help="Record this many seconds from the start of guiding (default: "
        "from Enter to Enter or s).")] = None,
    workspace: Annotated[str | None, typer.Option(
        "--workspace", help="The box the TCP must stay in, 'xmin,ymin,zmin,xmax,ymax,zmax' m "
        "(base frame): leaving it brakes the arm and stores nothing.")] = None,
    max_force: Annotated[float | None, typer.Option(
        "--max-force", help="The force (N) on the tool that brakes the arm.")] = None,
    notes: Annotated[str, typer.Option(help="Free text stored with the demonstration.")] = "",
    realtime: Annotated[bool, typer.Option(
        "--realtime/--no-realtime", help="Require a real-time kernel (libfranka's default); "
        "--no-realtime for a simulator such as franka-sim.")] = True,
    db: Db = DEFAULT_DB,
    as_json: Json = False,
) -> None:
    """Record a hand-guided demonstration on a real Franka and store it.

    The sensor is zeroed with the arm at rest (do not touch it), then the arm is in a guiding
    mode: gravity-compensated, lightly damped. Enter starts the recording, Enter or s stops it
    (or --duration); the TCP pose and the wrench are kept at 1 kHz with the loop's timing.
    Ctrl-C brakes the arm and stores nothing; so does a reflex or a guard stop.
    """
    from contact_skills.hardware import episodes as hw
    from contact_skills.hardware import recording as rec
    from contact_skills.runtime.task import task_names

    if task not in task_names():
        raise typer.BadParameter(f"unknown task {task!r}; known: {', '.join(task_names())}",
                                 param_hint="'TASK'")
    if duration is not None and not (math.isfinite(duration)
                                     and 0 < duration <= rec.MAX_RECORDING):
        raise typer.BadParameter(f"must be in (0, {rec.MAX_RECORDING:g}] s, got {duration}",
                                 param_hint="'--duration'")
    interactive = sys.stdin is not None and sys.stdin.isatty()
    if duration is None and not interactive:
        raise typer.BadParameter("no terminal to start and stop from: give a duration",
                                 param_hint="'--duration'")
    target, sensor = hw.parse_robot(robot), hw.parse_ft(ft)
    tcp_pos = tuple(parse_vector(tcp, "'--tcp'"))
    box = None if workspace is None else [float(v) for v in workspace.split(",")]
    guard = hw.workspace_guard(box, max_force)
    if not db.resolve().parent.is_dir():  # found now, not after the demonstration
        raise typer.BadParameter(f"no directory for {db}", param_hint="'--db'")
    meta = {"robot": robot, "ft": ft, "tcp": list(tcp_pos)}
    with hw.connect(target, sensor, tcp=tcp_pos, guard=guard, realtime=realtime) as arm, \
            contextlib.ExitStack() as terminal:
        keyboard = terminal.enter_context(rec.Keyboard()) if interactive else None
        readout = terminal.enter_context(rec.Readout()) if sys.stderr.isatty() else None
        result = rec.record(arm, task, duration=duration, keyboard=keyboard, readout=readout,
                            notes=notes, meta=meta)
    if result.stopped_by == "interrupt":
        error("interrupted: the arm was braked to rest; nothing stored")
        raise typer.Exit(130)
    if result.error is not None:
        raise rec.RecordingError(f"the robot stopped ({result.error}: {result.error_message}); "
                                 "nothing stored")
    if result.demonstration is None:
        raise rec.RecordingError("stopped before the recording started; nothing stored")
    demo = result.demonstration
    with open_store(db, create=True) as store:
        demo_id = store.add_demonstration(demo)
    out = {"id": demo_id, **_demo_summary(demo)}
    message = (f"recorded demonstration {demo_id} of {task} on {robot}: {len(demo)} samples, "
               f"{demo.duration:.3f} s at {demo.sample_rate:g} Hz; "
               f"{result.timing.get('late_cycles', 0):.0f} late and "
               f"{result.timing.get('lost_cycles', 0):.0f} lost cycles")
    emit(as_json, out, lambda c: c.print(message, markup=False, highlight=False))


@app.command()
def fit(
    demo: Annotated[int, typer.Option("--demo", help="Demonstration id.")],
    basis: Annotated[int, typer.Option("--basis", min=1, help="Number of basis functions.")],
    db: Db = DEFAULT_DB,
    as_json: Json = False,
) -> None:
    """Fit a contact DMP (pose and wrench) to a stored demonstration and store it."""
    with open_store(db) as store:
        d = store.get_demonstration(demo)
        dmp, result = _fit(d, basis)
        dmp_id = store.add_dmp(dmp, demo)
    out = {"id": dmp_id, "demo_id": demo, **result}
    emit(as_json, out, lambda c: c.print(_fit_table(f"DMP {dmp_id} of demonstration {demo}",
                                                    [out])))


@app.command("list")
def list_(db: Db = DEFAULT_DB, as_json: Json = False) -> None:
    """List stored demonstrations and DMPs."""
    with open_store(db) as store:
        demos, dmps = store.list_demonstrations(), store.list_dmps()

    def render(c) -> None:
        c.print(table("Demonstrations", ["id", "task", "source", "samples", "duration [s]",
                                         "rate [Hz]", "DMPs", "created"],
                      [[d["id"], d["task"], d["source"], d["n_samples"], f"{d['duration']:.3f}",
                        f"{d['sample_rate']:g}", d["n_dmps"], when(d["created"])]
                       for d in demos]))
        c.print(table("DMPs", ["id", "demonstration", "task", "basis functions", "size [kB]",
                               "created"],
                      [[m["id"], m["demo_id"], m["task"], f"{m['n_basis']:,}",
                        f"{m['weights_bytes'] / 1e3:.1f}", when(m["created"])] for m in dmps]))

    emit(as_json, {"demonstrations": demos, "dmps": dmps}, render)


@app.command()
def show(
    demo_id: Annotated[int | None, typer.Argument(metavar="ID", help="Demonstration id.")] = None,
    dmp: Annotated[int | None, typer.Option("--dmp", help="Show this DMP instead.")] = None,
    episode: Annotated[int | None, typer.Option("--episode", help="Show this episode instead.")
                       ] = None,
    full: Annotated[bool, typer.Option(
        "--full", help="With --episode: re-run the simulated trial and verify its full 1 kHz "
        "record against the stored hash.")] = False,
    db: Db = DEFAULT_DB,
    as_json: Json = False,
) -> None:
    """Show a demonstration (show ID), a DMP (show --dmp ID) or an episode (show --episode ID
    [--full])."""
    if sum(x is not None for x in (demo_id, dmp, episode)) != 1:
        raise typer.BadParameter(
            "give a demonstration ID or --dmp ID or --episode ID, exactly one")
    if full and episode is None:
        raise typer.BadParameter("--full re-runs an episode; give --episode ID",
                                 param_hint="'--full'")
    with open_store(db) as store:
        if episode is not None:
            out = _episode_summary(store, episode, full)
            emit(as_json, out, lambda c: _render_episode(c, out))
            return
        if dmp is not None:
            info = store.dmp_info(dmp)
            _, arrays = store.get_dmp_arrays(dmp)
            info["arrays"] = {k: {"shape": list(v.shape), "dtype": str(v.dtype)}
                              for k, v in arrays.items()}
            emit(as_json, info, lambda c: _render_dmp(c, info))
            return
        demo = store.get_demonstration(demo_id)
        row = next(r for r in store.list_demonstrations() if r["id"] == demo_id)
    import numpy as np

    from contact_skills.core.demonstration import COLUMNS

    data = np.hstack([demo.t[:, None], demo.positions, demo.quaternions, demo.wrenches])
    channels = {c: {"min": float(data[:, i].min()), "max": float(data[:, i].max()),
                    "mean": float(data[:, i].mean())} for i, c in enumerate(COLUMNS)}
    out = {"id": demo_id, **_demo_summary(demo), "created": row["created"],
           "n_dmps": row["n_dmps"], "channels": channels}

    def render(c) -> None:
        c.print(table(f"Demonstration {demo_id}", ["name", "value"],
                      [[k, v] for k, v in out.items() if k not in ("channels", "id")]))
        c.print(table("Channels", ["column", "min", "max", "mean"],
                      [[k, f"{v['min']:.6g}", f"{v['max']:.6g}", f"{v['mean']:.6g}"]
                       for k, v in channels.items()]))

    emit(as_json, out, render)


def _episode_summary(store: Store, episode_id: int, full: bool) -> dict[str, Any]:
    """An episode's columns and metadata, its stored form and size, and with ``full`` the
    verified re-run of its full record."""
    from contact_skills.storage.persistence import SIMULATED, load_record, regenerate_record

    ep = store.get_episode(episode_id, with_arrays=False)
    record = load_record(store, episode_id)
    out = {"id": ep.id, "task": ep.task, "dmp": ep.dmp_id, "policy": ep.policy_id,
           "trial": ep.trial, "seed": ep.seed, "stiffness": ep.stiffness,
           "offset": ep.metadata.get("offset"), "condition": ep.metadata.get("condition"),
           "source": ep.metadata.get("source", SIMULATED),
           "outcome": ep.outcome, "reason": ep.reason or None, "success": ep.success,
           "verdict": ep.metadata.get("verdict"), "info": ep.metadata.get("info"),
           "form": "full rate" if ep.full_rate else "compact", "cycles": record.meta["n_cycles"],
           "samples": len(record), "duration": float(record.t[-1] - record.t[0]),
           "bytes": store.episode_bytes(episode_id), "record_hash": ep.record_hash,
           "created": ep.created}
    if full:
        out["verified"] = regenerate_record(store, episode_id).meta["verified"]
    return out


def _render_episode(c, out: dict[str, Any]) -> None:
    c.print(table(f"Episode {out['id']}", ["name", "value"],
                  [[k, v] for k, v in out.items() if k not in ("id", "verified")]))
    if "verified" in out:
        c.print(f"full {out['cycles']}-cycle record regenerated and verified against "
                f"{out['verified']}", markup=False, highlight=False)


def _render_dmp(c, info: dict[str, Any]) -> None:
    c.print(table(f"DMP {info['id']}", ["name", "value"],
                  [["demonstration", info["demo_id"]], ["task", info["task"]],
                   ["basis functions", f"{info['n_basis']:,}"], ["created", info["created"]],
                   *[[f"params.{k}", v] for k, v in info["params"].items()]]))
    c.print(table("Arrays", ["name", "shape", "dtype"],
                  [[k, "x".join(map(str, v["shape"])) or "scalar", v["dtype"]]
                   for k, v in info["arrays"].items()]))


@app.command()
def plot(
    episode: Annotated[list[int] | None, typer.Option(
        "--episode", metavar="ID", help="Episode to draw; repeat it to overlay several "
        "(--episode 3 --episode 7).")] = None,
    episodes: Annotated[str | None, typer.Option(
        "--episodes", metavar="ID,ID,...", help="Several episodes to overlay, e.g. '3,7'.")
    ] = None,
    out: Annotated[Path | None, typer.Option(
        "--out", metavar="FILE.png", dir_okay=False,
        help="The PNG to write (default: episode-ID.png, e.g. episode-3-7.png for two).")] = None,
    align: Annotated[bool | None, typer.Option(
        "--align/--no-align", help="Shift each episode's time so that its first contact is at "
        "0 (default: when there are several).")] = None,
    full: Annotated[bool, typer.Option(
        "--full", help="Re-run each compact simulated episode and draw its full, verified 1 kHz "
        "record (show --episode --full's re-run); default: the stored cycles (every 50th, "
        "and every one within 0.1 s of first contact and of the end).")] = False,
    db: Db = DEFAULT_DB,
    as_json: Json = False,
) -> None:
    """Draw F_ext against F_d and K^p per axis over time (TCP frame; the paper's Figs. 6-8)
    for one episode or several overlaid, and print the PNG's path. F_d is the wrench reference
    of the episode's DMP at each cycle. Several episodes are time-aligned at their first
    contact: the first cycle where the force (F_x, F_y, F_z) differs from its free-space level,
    its per-axis median over the episode's first 0.1 s, by more than 1 N (norm); an episode
    that never does stays unshifted."""
    from contact_skills.experiments.plots import first_contact, plot_episodes

    ids = list(episode or []) + (parse_seeds(episodes, "'--episodes'") if episodes else [])
    if not ids:
        raise typer.BadParameter("give --episode ID (repeatable) or --episodes ID,ID,...",
                                 param_hint="'--episode'")
    twice = sorted({i for i in ids if ids.count(i) > 1})
    if twice:
        raise typer.BadParameter(f"episode {', '.join(map(str, twice))} given twice",
                                 param_hint="'--episode'")
    path = out or Path(f"episode-{'-'.join(map(str, ids))}.png")
    with open_store(db) as store:
        references: dict[int, Any] = {}
        series = {_episode_label(store, i): _episode_series(store, i, full, references)
                  for i in ids}
    path = plot_episodes(series, path, align=align)
    contacts = [first_contact(r.t, r.wrench) for r, _ in series.values()]
    result = {"path": str(path), "episodes": [
        {"id": i, "samples": len(r), "first_contact": None if k is None else float(r.t[k])}
        for i, (r, _), k in zip(ids, series.values(), contacts, strict=True)],
        "aligned": len(ids) > 1 if align is None else align}
    emit(as_json, result, lambda c: typer.echo(str(path)))


def _episode_label(store: Store, episode_id: int) -> str:
    """``episode 3: peg-in-hole trial 0, terminated (Fz), failed`` (an unknown id: one line)."""
    ep = store.get_episode(episode_id, with_arrays=False)
    why = f" ({ep.reason})" if ep.reason else ""
    return (f"episode {ep.id}: {ep.task} trial {ep.trial}, {ep.outcome}{why}, "
            f"{'success' if ep.success else 'failed'}")


def _episode_series(store: Store, episode_id: int, full: bool, references: dict[int, Any]):
    """The episode's record (re-run at full rate with ``full`` if it is stored compact) and its
    DMP's wrench reference F_d at the record's cycles (F_d depends on the phase only, so the
    DMP's own rollout at 1 ms gives it, whatever the trial's start or offset; ``references``
    keeps each DMP's, by id)."""
    import numpy as np

    from contact_skills.storage.persistence import load_record, regenerate_record

    record = load_record(store, episode_id)
    if full and not record.meta["full_rate"]:
        record = regenerate_record(store, episode_id)
    dmp_id = record.meta["dmp_id"]
    if dmp_id not in references:
        references[dmp_id] = store.get_dmp(dmp_id).rollout(dt=1e-3).wrenches
    F_d = references[dmp_id]
    cycles = np.minimum(np.asarray(record.meta["cycles"]), len(F_d) - 1)
    return record, F_d[cycles]


@app.command()
def example(
    basis: Annotated[list[int] | None, typer.Option(
        "--basis", min=1,
        help="Basis counts to fit (repeatable); default 100, 1000, 10000.")] = None,
    seed: Annotated[int, typer.Option(help="Seed of the synthetic demonstration.")] = 0,
    db: Db = DEFAULT_DB,
    as_json: Json = False,
) -> None:
    """Main job: import the built-in demonstration, fit 100, 1,000 and 10,000 basis functions.

    The demonstration goes through a CSV and the same import path as `import`; the table
    compares each DMP's rollout with it. Nothing is stored unless every fit succeeds.
    """
    import tempfile

    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from contact_skills.core.examples import synthetic_demonstration

    counts = list(basis or EXAMPLE_BASIS)
    original = synthetic_demonstration(seed=seed)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"example_demonstration_seed{seed}.csv"
        original.to_csv(path)
        demo = _read_csv(path, original.task, None, source=original.source,
                         notes=original.notes or f"contact-skills example, seed {seed}")
    fitted = []
    with Progress(TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(),
                  console=Console(stderr=True), transient=True,
                  disable=as_json or not sys.stderr.isatty()) as progress:
        job = progress.add_task("fitting", total=len(counts))
        for n in counts:
            progress.update(job, description=f"fitting {n:,} basis functions")
            fitted.append(_fit(demo, n))
            progress.advance(job)
    # Written only once everything has worked, in one transaction: an error leaves no trace.
    with open_store(db, create=True) as store, store.transaction():
        demo_id = store.add_demonstration(demo)
        fits = [{"id": store.add_dmp(dmp, demo_id), **result} for dmp, result in fitted]
    out = {"id": demo_id, "demo_id": demo_id, "db": str(db), **_demo_summary(demo),
           "dmp_ids": [f["id"] for f in fits], "fits": fits}

    def render(c) -> None:
        c.print(f"example demonstration {demo_id} ({demo.task}, {len(demo)} samples, "
                f"{demo.duration:.1f} s at {demo.sample_rate:g} Hz) in {db}", markup=False,
                highlight=False)
        c.print(_fit_table("DMP fit against the demonstration", fits))

    emit(as_json, out, render)


@app.command("demo")
def demo_(
    task: Annotated[str, typer.Argument(help="Task to demonstrate, e.g. peg-in-hole.")],
    seed: Annotated[int, typer.Option(help="Seed of the simulated person and sensor.")] = 0,
    db: Db = DEFAULT_DB,
    as_json: Json = False,
) -> None:
    """Record a simulated hand-guided demonstration of a task and store it.

    A simulated person guides the MuJoCo Panda through the task (kinesthetic teaching); the
    robot records its TCP pose and flange wrench at 1 kHz.
    """
    from contact_skills.runtime import get_task
    from contact_skills.tasks.demos import make_demonstration

    get_task(task)  # an unknown task fails here, before any simulation or database
    with progress_bar(as_json) as progress:
        job = progress.add_task(f"demonstrating {task}", total=None)
        d = make_demonstration(task, seed,
                               progress=lambda i, n: progress.update(job, completed=i, total=n))
    with open_store(db, create=True) as store:
        demo_id = store.add_demonstration(d)
    out = {"id": demo_id, "task": d.task, "samples": len(d), "duration": d.duration,
           "seed": seed, "db": str(db)}
    message = (f"recorded demonstration {demo_id}: {d.task}, {len(d)} samples, "
               f"{d.duration:.3f} s at {d.sample_rate:g} Hz (simulated teacher, seed {seed})")
    emit(as_json, out, lambda c: c.print(message, markup=False, highlight=False))


@app.command()
def execute(
    dmp: Annotated[int, typer.Option("--dmp", help="DMP id; its demonstration names the task.")],
    stiffness: Annotated[str | None, typer.Option(
        "--stiffness", help="Fixed stiffness 'Kp,Ko' (N/m, Nm/rad; isotropic) or six values "
        "'Kx,Ky,Kz,Krx,Kry,Krz'.")] = None,
    policy: Annotated[int | None, typer.Option(
        "--policy", help="Checkpoint id of a trained SAC policy (from 'train') that sets the "
        "stiffness online, instead of --stiffness.")] = None,
    trials: Annotated[int, typer.Option("--trials", min=1, help="Number of trials.")] = 100,
    offset_y: Annotated[float, typer.Option(
        "--offset-y", help="Shift of the base frame along +y in m (the paper's 1 mm test: "
        "0.001).")] = 0.0,
    goal_offset: Annotated[str | None, typer.Option(
        "--goal-offset", help="Re-target the DMP: move its goal by 'dx,dy,dz' m (base frame), "
        "e.g. to a measured hole position; on axes the demonstration returns to its start the "
        "whole movement moves.")] = None,
    seed: Annotated[int, typer.Option(help="Seed of the trials' variation.")] = 0,
    workers: Annotated[int, typer.Option(
        "--workers", min=1, help="Worker processes (default 1); results do not depend on it.")
    ] = 1,
    executor: Engine = "processes",
    ray_address: RayAddress = None,
    condition: Annotated[str, typer.Option(
        help="Name of the experimental group, stored with each episode.")] = "fixed",
    wrench_cutoff: Annotated[float | None, typer.Option(
        "--wrench-cutoff", help="Cut-off (Hz) of the first-order low-pass on the measured "
        "wrench before the admittance controller (default: off, as the paper); 0 is off.")] = None,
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
    if robot is not None:
        return _execute_on_robot(dmp, stiffness, policy, trials, condition, wrench_cutoff, robot,
                                 ft, tcp, workspace, max_force, force, realtime, db, as_json)
    offset = [0.0, float(offset_y), 0.0]
    retarget = None if goal_offset is None else parse_vector(goal_offset, "'--goal-offset'")
    engine = executor_from_options(executor, workers, ray_address)
    from contact_skills.control.filters import DEFAULT_WRENCH_CUTOFF
    from contact_skills.runtime import FixedStiffness, get_task

    with open_store(db) as store:
        task = store.dmp_info(dmp)["task"]
        try:
            module = get_task(task)
        except ValueError as e:
            raise ValueError(f"DMP {dmp} was fitted to a {task!r} demonstration: {e}") from None
        options: dict[str, Any] = {} if retarget is None else {"goal_offset": retarget}
        if policy is None:
            source = FixedStiffness(parse_stiffness(stiffness, module.limits))
            cutoff = DEFAULT_WRENCH_CUTOFF if wrench_cutoff is None else (wrench_cutoff or None)
            options["wrench_cutoff"] = cutoff
        else:
            from contact_skills.rl.policy import PolicyStiffness

            # an unknown checkpoint fails here, before any simulation
            source = PolicyStiffness(store.get_checkpoint(policy)["path"])
            condition = "SAC" if condition == "fixed" else condition
        with engine:
            out = _execute(store, dmp, module, source, trials, offset, seed, engine, condition,
                           as_json, policy, options)
    out.update(workers=workers, executor=executor, ray_address=ray_address)

    def render(c) -> None:
        n = out["trials"]
        rows = [["success", out["successes"], f"{100 * out['successes'] / n:.1f}"]]
        rows += [[kind, k, f"{100 * k / n:.1f}"] for kind, k in out["failures"].items()]
        c.print(table(f"DMP {dmp} on {task}, {source.label}, offset y {1e3 * offset_y:g} mm, "
                      f"{n} trials (seed {seed}): success rate {100 * out['success_rate']:.1f} %",
                      ["outcome", "trials", "%"], rows))
        ids = out["episode_ids"]
        c.print(f"episodes {ids[0]}-{ids[-1]} in {db} ({out['seconds']:.1f} s)", markup=False,
                highlight=False)

    emit(as_json, out, render)


def _execute(store: Store, dmp_id: int, task, source, n: int, offset: list[float], seed: int,
             executor, condition: str, quiet: bool, policy: int | None,
             options: dict[str, Any]) -> dict[str, Any]:
    """Run trials ``0 .. n - 1`` of ``task`` under the stiffness ``source`` on ``executor``,
    storing each episode as it finishes."""
    from collections import Counter

    from contact_skills.runtime import run_trials
    from contact_skills.storage.persistence import store_result

    dmp = store.get_dmp(dmp_id)
    K0 = [float(k) for k in source.initial(task)]
    ids: dict[int, int] = {}
    t0 = time.perf_counter()

    def kept() -> str:
        return f"{len(ids)} of {n} episode(s) stored in {store.path}"

    with ctrl_c(kept), progress_bar(quiet) as progress:
        job = progress.add_task(f"{task.name} trials", total=n)

        def on_result(r) -> None:
            ids[r.trial] = store_result(store, r, dmp_id=dmp_id, task=task.name, stiffness=K0,
                                        offset=offset, condition=condition, policy_id=policy,
                                        options=options)
            progress.advance(job)

        results = run_trials(task, dmp, source, range(n), seed=seed, offset=offset,
                             workers=executor, on_result=on_result, **options)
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
                      condition: str, wrench_cutoff: float | None, robot_text: str, ft_text: str,
                      tcp_text: str, workspace: str | None, max_force: float | None,
                      force: bool, realtime: bool, db: Path, as_json: bool) -> None:
    """``execute --robot``: the pre-flight check (unless ``--force``), then ``n`` episodes on the
    robot, each stored at full rate as it ends (:mod:`contact_skills.hardware.episodes`)."""
    from collections import Counter

    from contact_skills.core.interruption import InterruptedAtRest
    from contact_skills.hardware import episodes as hw
    from contact_skills.runtime import FixedStiffness, get_task
    from contact_skills.storage.persistence import store_result

    target, sensor = hw.parse_robot(robot_text), hw.parse_ft(ft_text)
    tcp = tuple(parse_vector(tcp_text, "'--tcp'"))
    box = None if workspace is None else [float(v) for v in workspace.split(",")]
    guard = hw.workspace_guard(box, max_force)
    with open_store(db) as store:
        task = get_task(store.dmp_info(dmp_id)["task"])
        skill = store.get_dmp(dmp_id)
        if policy is None:
            source = FixedStiffness(parse_stiffness(stiffness, task.limits))
        else:
            from contact_skills.rl.policy import PolicyStiffness

            source = PolicyStiffness(store.get_checkpoint(policy)["path"])
            condition = "SAC" if condition == "fixed" else condition  # as in simulation
        K0 = [float(k) for k in source.initial(task)]
        verdict = hw.preflight(skill, task, K0, target.kind, force=force,
                               policy=policy is not None)
        episodes: list[int] = []
        with hw.connect(target, sensor, tcp=tcp, guard=guard, realtime=realtime) as arm:
            hw.check_start(arm, skill, force=force)

            def keep(ep) -> None:
                episodes.append(store_result(
                    store, hw.as_trial_result(ep), dmp_id=dmp_id, task=task.name, stiffness=K0,
                    offset=[0.0, 0.0, 0.0], condition=condition, policy_id=policy, options=None,
                    source=target.kind))

            try:
                runs = hw.run_episodes(arm, skill, task, source, n, on_episode=keep,
                                       wrench_cutoff=wrench_cutoff or None)
            except InterruptedAtRest:
                interrupted(f"{len(episodes)} episode(s) stored ({episodes})")
            except KeyboardInterrupt:
                interrupted(f"{len(episodes)} episode(s) stored ({episodes}), not the one "
                            "the second Ctrl-C ended", twice=True)
    outcomes = Counter(ep.record.reason or ep.record.outcome.value for ep in runs)
    out = {"robot": robot_text, "ft": ft_text, "dmp": dmp_id, "task": task.name,
           "episodes": n, "episode_ids": episodes, "outcomes": dict(outcomes),
           "check": verdict.verdict, "timing": [ep.timing for ep in runs]}
    emit(as_json, out, lambda c: c.print(
       f"{n} episode(s) of DMP {dmp_id} on {robot_text}: {dict(outcomes)}; episodes "
       f"{episodes} in {db}", markup=False, highlight=False))


_RESUME_TRAINING = ("each training run keeps its last checkpoint; 'contact-skills list' shows "
                    "the runs and 'contact-skills train --resume RUN' continues one")


@app.command()
def train(
    task: Annotated[str, typer.Option("--task", help="Task to learn, e.g. adhesive-strip.")
                    ] = "adhesive-strip",
    dmp: Annotated[int | None, typer.Option(
        "--dmp", help="DMP id (default: the task's own simulated demonstration, fitted and "
        "cached).")] = None,
    steps: Annotated[int, typer.Option("--steps", min=1, help="Environment steps (paper: 40k).")
                     ] = 40_000,
    seed: Annotated[int, typer.Option(
        help="Seed of the training trials and the learner (default 1: evaluation uses seed 0, "
        "so the trials a policy is evaluated on are held out).")] = 1,
    seeds: Annotated[str | None, typer.Option(
        "--seeds", help="Several training runs at once, one per seed, e.g. '1,2,3' (instead of "
        "--seed): each a job of --executor, in RUN_DIR/seed<N>.")] = None,
    workers: Annotated[int, typer.Option(
        "--workers", min=1, help="With --seeds: runs at once on this machine (processes, or "
        "the CPUs of a local Ray); each run is a learner and its environment process.")] = 2,
    executor: Engine = "processes",
    ray_address: RayAddress = None,
    envs: Annotated[int, typer.Option("--envs", min=1, help="Parallel environments.")] = 1,
    resume: Annotated[int | None, typer.Option(
        "--resume", help="Training run id to continue from its last checkpoint.")] = None,
    run_dir: Annotated[Path | None, typer.Option(
        "--run-dir", help="Directory of the run's files (default runs/<task>-<unix time>).")
    ] = None,
    checkpoint_every: Annotated[int | None, typer.Option(
        "--checkpoint-every", min=1, help="Steps between checkpoints (default 5000; a resumed "
        "run keeps its own).")] = None,
    policy_period: Annotated[int | None, typer.Option(
        "--policy-period", min=1, help="Control cycles (1 ms) per policy step (default: the "
        "environment's, 100 = 10 Hz).")] = None,
    offset_range: Annotated[str | None, typer.Option(
        "--offset-range", metavar="LO,HI", help="Shift each training episode along base +y by "
        "a draw from LO..HI mm (default: the paper's unshifted training).")] = None,
    reward_scale: Annotated[str, typer.Option(
        "--reward-scale", help="'paper': the reward's e_term as the paper gives them; "
        "'termination': each set to the task's own termination threshold (the strip's 7 N).")
    ] = "paper",
    completion: Annotated[str, typer.Option(
        "--completion", help="'paper': the reward's completion term pays every episode that "
        "ran to its end; 'task': only those the task judges successful (a finished failure "
        "scores as terminated).")] = "paper",
    robot: WithRobot = None,
    ft: WithFt = None,
    tcp: WithTcp = None,
    workspace: WithWorkspace = None,
    max_force: WithMaxForce = None,
    force: WithForce = False,
    realtime: Annotated[bool | None, typer.Option(
        "--realtime/--no-realtime", help="With --robot: require a real-time kernel (default; "
        "a resumed run keeps its own); --no-realtime for a simulator such as franka-sim.")
    ] = None,
    tensorboard: Annotated[Path | None, typer.Option(
        "--tensorboard", metavar="DIR", file_okay=False, help="Log TensorBoard events to DIR "
        "(with --seeds, DIR/seedN for the seed N's run): SB3's own scalars (rollout/, "
        "train/, time/) after every episode, the task's task/success, task/return and "
        "task/length per episode, and checkpoint/success_rate (the share of the training "
        "episodes since the previous checkpoint that succeeded) per checkpoint. View with: "
        "tensorboard --logdir DIR. Needs the viz extra: pip install -e \".[viz]\".")] = None,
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
    from contact_skills.rl.train import train as train_run

    if tensorboard is not None:
        require_tensorboard()  # before any work

    env_kwargs: dict[str, Any] = {}
    if policy_period is not None:
        env_kwargs["policy_period"] = policy_period
    if offset_range is not None:
        env_kwargs["offset_range"] = _parse_range_mm(offset_range)
    from contact_skills.rl.reward import COMPLETIONS, REWARD_SCALES

    for name, value, choices in (("reward_scale", reward_scale, REWARD_SCALES),
                                 ("completion", completion, COMPLETIONS)):
        if value not in choices:
            raise typer.BadParameter(f"expected one of {', '.join(choices)}, got {value!r}",
                                     param_hint=f"'--{name.replace('_', '-')}'")
        if value != "paper":
            env_kwargs[name] = value
    if robot is None and resume is not None and seeds is None and _robot_settings_of(db, resume):
        robot = ""  # trained on a robot: resumed there, with the run's settings
    if robot is not None:
        if seeds is not None or envs != 1 or offset_range is not None or executor != "processes":
            raise typer.BadParameter("a robot trains one run in one environment, where it "
                                     "stands: no --seeds, --envs, --offset-range or --executor",
                                     param_hint="'--robot'")
        _train_on_robot(dmp, steps, seed, resume, run_dir, checkpoint_every, env_kwargs, robot,
                        ft, tcp, workspace, max_force, force, realtime, db, as_json,
                        tensorboard)
        return
    if seeds is not None:
        _train_seeds(task, dmp, steps, parse_seeds(seeds), envs, run_dir, checkpoint_every,
                     env_kwargs, executor_from_options(executor, workers, ray_address), resume, db,
                     as_json, tensorboard)
        return
    if executor != "processes" or ray_address is not None:
        raise typer.BadParameter("a single run trains in this process; give --seeds to train "
                                 "several at once on an executor", param_hint="'--executor'")
    with open_store(db, create=True) as store:
        if resume is None:
            if dmp is not None:
                store.dmp_info(dmp)  # unknown id: one line, before any work
            folder = run_dir or Path("runs") / f"{task}-{int(time.time())}"
        else:
            store.get_training_run(resume)
            folder = run_dir
        with ctrl_c(_RESUME_TRAINING), progress_bar(as_json) as progress:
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


def _robot_settings_of(db: Path, run_id: int) -> dict[str, Any] | None:
    """The robot settings training run ``run_id`` keeps, or None if it trained in simulation."""
    with open_store(db) as store:
        return store.get_training_run(run_id)["config"].get("robot")


def _train_on_robot(dmp: int | None, steps: int, seed: int, resume: int | None,
                    run_dir: Path | None, checkpoint_every: int | None,
                    env_kwargs: dict[str, Any], robot_text: str, ft_text: str | None,
                    tcp_text: str | None, workspace: str | None, max_force: float | None,
                    force: bool, realtime: bool | None, db: Path, as_json: bool,
                    tensorboard: Path | None = None) -> None:
    """``train --robot``: the pre-flight check (unless ``--force``), then SAC on the robot
    (:mod:`contact_skills.hardware.training`), every episode stored at full rate. A resumed
    run takes its robot settings from the run (``robot_text`` empty: not given)."""
    from contact_skills.hardware import episodes as hw
    from contact_skills.hardware.training import (
        resolve_settings,
        run_episode_count,
        train_on_robot,
    )
    from contact_skills.rl.train import TrainingInterrupted
    from contact_skills.runtime import get_task

    given = {"robot": robot_text or None, "ft": ft_text,
             "tcp": None if tcp_text is None else parse_vector(tcp_text, "'--tcp'"),
             "workspace": None if workspace is None else [float(v) for v in workspace.split(",")],
             "max_force": max_force, "realtime": realtime}
    kept = None if resume is None else _robot_settings_of(db, resume)
    if resume is not None and kept is None:
        raise ValueError(f"training run {resume} was trained in simulation; resume it without "
                         "--robot")
    settings = resolve_settings(given, kept, resume)
    robot_text, ft_text = settings["robot"], settings["ft"]
    target, sensor = hw.parse_robot(robot_text), hw.parse_ft(ft_text)
    tcp, realtime = tuple(settings["tcp"]), settings["realtime"]
    guard = hw.workspace_guard(settings["workspace"], settings["max_force"])
    if kept is not None:
        settings = kept  # the run's own, as train() compares them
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
        verdict = hw.preflight(skill, task, K0, target.kind, force=force, policy=True)
        folder = run_dir or (None if resume is not None
                             else Path("runs") / f"{task.name}-{target.kind}-{int(time.time())}")

        def on_progress(info: dict[str, Any]) -> None:
            """One line per episode and checkpoint on stderr, printed between episodes (a
            progress bar would redraw from a thread beside the 1 kHz loop)."""
            if as_json:
                return
            if "checkpoint" in info:
                line = f"checkpoint at step {info['step']}: {info['checkpoint']}"
            else:
                why = f" ({info['reason']})" if info.get("reason") else ""
                line = (f"step {info['step']}/{info['total_steps']}: episode {info['episode']} "
                        f"{info['outcome']}{why}, return {info['ret']:.3g}")
            typer.echo(line, err=True)

        new = resume is None
        with hw.connect(target, sensor, tcp=tcp, guard=guard, realtime=realtime) as arm:
            hw.check_start(arm, skill, force=force)
            try:
                info, episodes = train_on_robot(
                    arm, task, store, dmp_id, target.kind, settings,
                    steps=steps if new else None, seed=seed if new else None, run_dir=folder,
                    run_id=resume, checkpoint_every=checkpoint_every, progress=on_progress,
                    env_kwargs=(env_kwargs or None) if new else None, tensorboard=tensorboard)
            except TrainingInterrupted as e:
                run = e.info
                interrupted(f"training run {run.run_id} at step {run.steps}, checkpoint "
                            f"{run.checkpoint_id} ({run.checkpoint}), {len(e.episode_ids)} "
                            f"episode(s) stored; continue with --resume {run.run_id}")
            except KeyboardInterrupt as e:
                interrupted(f"{len(getattr(e, 'episode_ids', []))} episode(s) stored, not the "
                            "one the second Ctrl-C ended, and no checkpoint since the last; "
                            + _RESUME_TRAINING, twice=True)
        in_store = run_episode_count(store, dmp_id, info.run_id)
    out = {"id": info.run_id, "run_dir": str(info.run_dir), "steps": info.steps,
           "total_steps": info.total_steps, "episodes": info.episodes,
           "checkpoint_id": info.checkpoint_id, "checkpoint": str(info.checkpoint),
           "resumed_from": info.resumed_from, "steps_per_second": info.steps_per_second,
           "seconds": info.wall_time, "robot": robot_text, "ft": ft_text, "dmp": dmp_id,
           "task": task.name, "check": verdict.verdict, "episode_ids": episodes,
           "stored_episodes": in_store}
    emit(as_json, out, lambda c: c.print(
       f"training run {out['id']} on {robot_text}: {out['steps']}/{out['total_steps']} steps, "
       f"{out['episodes']} episodes learnt from; {in_store} of the run's episodes in {db}, "
       f"{len(episodes)} of them from this session; policy = checkpoint "
       f"{out['checkpoint_id']} ({out['checkpoint']})", markup=False, highlight=False))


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


def _train_seeds(task: str, dmp: int | None, steps: int, seeds: list[int], envs: int,
                 run_dir: Path | None, checkpoint_every: int, env_kwargs: dict[str, Any],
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
    with ctrl_c(_RESUME_TRAINING), engine, progress_bar(as_json) as progress:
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


@app.command()
def check(
    dmp: Annotated[int, typer.Option("--dmp", help="DMP id to check.")],
    stiffness: Annotated[str | None, typer.Option(
        "--stiffness", help="Also predict the admittance response to F_d at this stiffness "
        "('Kp,Ko' or six values).")] = None,
    margin: Annotated[float, typer.Option(
        help="Fraction of the FCI limits that counts as a violation.")] = 0.8,
    plot: Annotated[Path | None, typer.Option(
        "--plot", help="Write the check plot (PNG) here.")] = None,
    robot: Annotated[str, typer.Option(
        "--robot", help="Whose FCI limits: panda (the paper's) or fr3 (an address after a "
        "colon, as execute --robot takes it, is ignored).")] = "panda",
    db: Db = DEFAULT_DB,
    as_json: Json = False,
) -> None:
    """Predict from the reference alone which FCI limits a DMP's motion would violate, and when
    (before anything runs on a robot). Exits 1 when a violation is predicted."""
    from contact_skills.experiments.plots import plot_check
    from contact_skills.runtime import get_task
    from contact_skills.runtime.check import check_dmp

    if not 0 < margin <= 1:
        raise typer.BadParameter(f"must be in (0, 1], got {margin}", param_hint="'--margin'")
    with open_store(db) as store:
        task = store.dmp_info(dmp)["task"]
        module = get_task(task)
        K = None if stiffness is None else parse_stiffness(stiffness, module.limits)
        result = check_dmp(store.get_dmp(dmp), module, K, margin=margin,
                           robot=robot.partition(":")[0])
    if plot is not None:
        plot_check(result, plot)
    out = {"dmp": dmp, "task": task, "ok": result.ok, **result.summary(),
           "plot": None if plot is None else str(plot)}
    emit(as_json, out, lambda c: c.print(result.verdict, markup=False, highlight=False))
    if not result.ok:
        raise typer.Exit(1)


@app.command()
def reproduce(
    quick: Annotated[bool, typer.Option(
        "--quick", help="A smoke run, not a reproduction: 1-2 trials per condition and a short "
        "SAC training (a few minutes on 2 cores); the report says so.")] = False,
    paper: Annotated[bool, typer.Option(
        "--paper", help="The paper's counts and nothing beyond: one demonstration, one SAC "
        "training, 100 trials per condition, no sensitivity sweep.")
    ] = False,
    out: Annotated[Path, typer.Option("--out", help="Directory of report.md and figures.")
                   ] = Path("reproduce"),
    sac_seeds: Annotated[str | None, typer.Option(
        "--sac-seeds", help="SAC's training seeds, one run each, e.g. '1,11,21' (default: 1 "
        "in quick and paper mode, 1,11,21 in full mode); every SAC row pools them.")] = None,
    sac_peg: Annotated[bool | None, typer.Option(
        "--sac-peg/--no-sac-peg", help="Also train SAC on peg-in-hole (each of --sac-seeds) and "
        "run it at the peg's offsets beside the peg's baselines (default: in full mode "
        "only).")] = None,
    workers: Annotated[int, typer.Option("--workers", min=1, help="Worker processes.")] = 2,
    concurrent_trainings: Annotated[int, typer.Option(
        "--concurrent-trainings", min=1, help="SAC trainings run at once, each using about "
        "one core, beside the trial stages' workers (default 1: one after the other): "
        "processes of their own, or with --executor ray Ray tasks of one CPU each.")] = 1,
    executor: Engine = "processes",
    ray_address: RayAddress = None,
    db: Db = DEFAULT_DB,
    as_json: Json = False,
) -> None:
    """Reproduce the paper: demonstrations, DMP fits, the basis sweep, fixed stiffness and SAC on
    the strip (original and 1 mm offset), an offset sweep and the automatic basis count, then
    write OUT/report.md with the table and figures. An interrupted run resumes where it stopped
    (finished stages are reused from the store; every trial is stored as it finishes). Shows the
    stage, and each condition's trials done / total with an ETA."""
    from contact_skills.experiments import Settings
    from contact_skills.experiments import reproduce as run_all

    if quick and paper:
        raise typer.BadParameter("choose one of --quick and --paper", param_hint="'--paper'")
    overrides: dict[str, Any] = {"concurrent_trainings": concurrent_trainings}
    if sac_seeds is not None:
        overrides["sac_seeds"] = tuple(parse_seeds(sac_seeds, "'--sac-seeds'"))
    if sac_peg is not None:
        overrides["sac_peg"] = sac_peg
    settings = Settings.of_mode(quick, paper, **overrides)
    try:
        settings.check_sac_seeds()
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint="'--sac-seeds'") from None
    engine = executor_from_options(executor, workers, ray_address)
    t0 = time.perf_counter()
    kept = (f"every finished trial, stage and training checkpoint is kept in {db}; the same "
            "command resumes from them")
    with ctrl_c(kept), engine, progress_bar(as_json) as progress:
        report = run_all(db, out, settings=settings, workers=workers, executor=engine,
                         progress=StageBars(progress, quiet=as_json))
    result = {"report": str(report), "quick": quick, "paper": paper,
              "sac_seeds": list(settings.sac_seeds), "db": str(db),
              "seconds": time.perf_counter() - t0}
    emit(as_json, result, lambda c: c.print(f"report: {report}", markup=False, highlight=False))


app.add_typer(robot_app)
app.add_typer(study_app)
