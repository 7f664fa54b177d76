"""The commands that make demonstrations and fit DMPs to them: ``import`` (a CSV), ``record``
(hand-guided on a real Franka), ``demo`` (a simulated teacher), ``example`` (the built-in
demonstration and its fits), ``fit`` and ``list``. They share the reading of a demonstration,
its summary and the fit with its table, which live here."""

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
    Json,
    Realtime,
    Robot,
    RobotSettings,
    Tcp,
    emit,
    error,
    open_store,
    progress_bar,
    table,
    when,
)

if TYPE_CHECKING:
    from contact_skills.core.demonstration import Demonstration

__all__ = ["demo_", "demo_summary", "example", "fit", "import_", "list_", "record"]

EXAMPLE_BASIS = (100, 1_000, 10_000)


def _read_csv(path: Path, task: str, sample_rate: float | None, **kw: Any) -> Demonstration:
    """The demonstration in the CSV at ``path``, validated (``import``'s and ``example``'s one
    way in)."""
    from contact_skills.core.demonstration import Demonstration

    return Demonstration.from_csv(path, task=task, sample_rate=sample_rate, **kw)


def demo_summary(demo: Demonstration) -> dict[str, Any]:
    """A demonstration's fields as a command reports them (without its samples)."""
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
    """The fits (:func:`_fit`'s measures with their DMP ids) as one table."""
    return table(
        title,
        ["DMP", "basis", "pos RMSE [mm]", "ori RMSE [deg]", "F RMSE [N]", "M RMSE [Nm]",
         "fit [s]"],
        [[f["id"], f"{f['n_basis']:,}", f"{1e3 * f['position_rmse']:.3g}",
          f"{math.degrees(f['orientation_rmse']):.3g}", f"{f['force_rmse']:.3g}",
          f"{f['torque_rmse']:.3g}", f"{f['fit_seconds']:.2f}"] for f in fits],
    )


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
    out = {"id": demo_id, "file": str(file), **demo_summary(demo)}
    message = (f"imported {file} as demonstration {demo_id}: {len(demo)} samples, "
               f"{demo.duration:.3f} s at {demo.sample_rate:g} Hz, task {demo.task}"
               + (" (resampled to a uniform grid)" if demo.meta.get("resampled") else ""))
    emit(as_json, out, lambda c: c.print(message, markup=False, highlight=False))


def record(
    task: Annotated[str, typer.Argument(help="Task the demonstration is of, e.g. peg-in-hole.")],
    robot: Robot,
    ft: Annotated[str, typer.Option(
        "--ft", help="The wrench source, netft:IP[:PORT][,cpf=N,cpt=N] (a flange sensor over "
        "RDT) or robot (the robot's own estimate, which also reads the guiding hand).")
    ] = "robot",
    tcp: Tcp = "0,0,0",
    duration: Annotated[float | None, typer.Option(
        "--duration", help="Record this many seconds from the start of guiding (default: "
        "from Enter to Enter or s).")] = None,
    workspace: Annotated[str | None, typer.Option(
        "--workspace", help="The box the TCP must stay in, 'xmin,ymin,zmin,xmax,ymax,zmax' m "
        "(base frame): leaving it brakes the arm and stores nothing.")] = None,
    max_force: Annotated[float | None, typer.Option(
        "--max-force", help="The force (N) on the tool that brakes the arm.")] = None,
    notes: Annotated[str, typer.Option(help="Free text stored with the demonstration.")] = "",
    realtime: Realtime = True,
    db: Db = DEFAULT_DB,
    as_json: Json = False,
) -> None:
    """Record a hand-guided demonstration on a real Franka and store it.

    The sensor is zeroed with the arm at rest (do not touch it), then the arm is in a guiding
    mode: gravity-compensated, lightly damped. Enter starts the recording, Enter or s stops it
    (or --duration); the TCP pose and the wrench are kept at 1 kHz with the loop's timing.
    Ctrl-C brakes the arm and stores nothing; so does a reflex or a guard stop.
    """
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
    robot_settings = RobotSettings.parse(robot, ft, tcp, workspace, max_force, realtime)
    if not db.resolve().parent.is_dir():  # found now, not after the demonstration
        raise typer.BadParameter(f"no directory for {db}", param_hint="'--db'")
    meta = {"robot": robot, "ft": ft, "tcp": list(robot_settings.tcp)}
    with robot_settings.connect() as arm, contextlib.ExitStack() as terminal:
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
    out = {"id": demo_id, **demo_summary(demo)}
    message = (f"recorded demonstration {demo_id} of {task} on {robot}: {len(demo)} samples, "
               f"{demo.duration:.3f} s at {demo.sample_rate:g} Hz; "
               f"{result.timing.get('late_cycles', 0):.0f} late and "
               f"{result.timing.get('lost_cycles', 0):.0f} lost cycles")
    emit(as_json, out, lambda c: c.print(message, markup=False, highlight=False))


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
    out = {"id": demo_id, "demo_id": demo_id, "db": str(db), **demo_summary(demo),
           "dmp_ids": [f["id"] for f in fits], "fits": fits}

    def render(c) -> None:
        c.print(f"example demonstration {demo_id} ({demo.task}, {len(demo)} samples, "
                f"{demo.duration:.1f} s at {demo.sample_rate:g} Hz) in {db}", markup=False,
                highlight=False)
        c.print(_fit_table("DMP fit against the demonstration", fits))

    emit(as_json, out, render)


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
