"""What every command of the ``contact-skills`` command line shares: the options they have in
common, the one-line error handling and Ctrl-C reporting, JSON or rich output, progress bars,
the database and executor a command opens, the parsers of its values, and the one parser of the
robot settings (``--robot``, ``--ft``, ``--tcp``, ...) by which every command that drives a
robot connects to it.

The command modules import from here, and the module that builds the app
(:mod:`contact_skills.cli.app`) imports them; nothing here imports a command. Heavy modules
(numpy, rich, the store, the robot backends) are imported inside the functions, so that
``--help`` stays fast.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from typer.core import TyperGroup

if TYPE_CHECKING:
    from contact_skills.franka.base import Guard
    from contact_skills.hardware.connection import RobotTarget, SensorTarget
    from contact_skills.storage.store import Store

__all__ = [
    "DEFAULT_DB", "Db", "Engine", "Group", "Json", "RayAddress", "Realtime", "Robot",
    "RobotSettings", "Tcp", "WithForce", "WithFt", "WithMaxForce", "WithRealtime", "WithRobot",
    "WithTcp", "WithWorkspace", "Workers", "ctrl_c", "emit", "error",
    "executor_from_options", "interrupted", "open_store", "parse_seeds", "parse_stiffness",
    "parse_vector", "parse_workspace", "progress_bar", "table", "when",
]

# the same as contact_skills.storage.store.DEFAULT_DB (a test pins it)
DEFAULT_DB = Path("contact-skills.db")


# --- errors ------------------------------------------------------------------------------------


def error(message: str) -> None:
    """``message`` as one line on stderr, after ``error: ``."""
    print("error: " + " ".join(str(message).split()), file=sys.stderr)


class Group(TyperGroup):
    """Runs a command and turns every failure into one line on stderr and a non-zero exit."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        try:
            rv = super().main(args=args, prog_name=prog_name, complete_var=complete_var,
                              standalone_mode=False, **extra)
            code = rv if isinstance(rv, int) else 0
        except typer.Abort:
            error("aborted")
            code = 1
        except Exception as e:
            if hasattr(e, "format_message") and hasattr(e, "exit_code"):
                # a (click or typer-vendored click) usage error: bad option, missing argument, ...
                ctx = getattr(e, "ctx", None)
                hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
                error(e.format_message() + hint)
                return self._exit(e.exit_code, standalone_mode)
            if os.environ.get("CONTACT_SKILLS_DEBUG"):
                raise
            expected = isinstance(e, (ValueError, OSError)) or (
                isinstance(e, LookupError) and not isinstance(e, KeyError)) or (
                type(e).__module__.startswith("contact_skills"))
            error(str(e) if expected else
                  f"internal error ({type(e).__name__}: {e}); "
                  "set CONTACT_SKILLS_DEBUG=1 for the traceback")
            code = 1
        return self._exit(code, standalone_mode)

    @staticmethod
    def _exit(code: int, standalone_mode: bool) -> int:
        if standalone_mode:
            sys.exit(code)
        return code


@contextlib.contextmanager
def ctrl_c(what: str | Callable[[], str]) -> Iterator[None]:
    """Ctrl-C during a long simulated command: one line saying what was kept and how to go on
    (``what``, or what it returns at that moment), and exit 130 (the shell's code for SIGINT),
    instead of typer's silent exit 130."""
    try:
        yield
    except KeyboardInterrupt:
        error(f"interrupted (Ctrl-C): {what() if callable(what) else what}")
        raise typer.Exit(130) from None


def interrupted(what: str, twice: bool = False) -> None:
    """Ctrl-C on the robot (``twice``: pressed again, which stops without saving more): the arm
    is at rest and ``what`` was kept; one line, exit 130 (the shell's code for SIGINT)."""
    error(f"interrupted{' twice' if twice else ''} (Ctrl-C): the arm is at rest; {what}")
    raise typer.Exit(130)


# --- options -----------------------------------------------------------------------------------

Db = Annotated[Path, typer.Option("--db", help="SQLite database file.", dir_okay=False)]
Json = Annotated[bool, typer.Option("--json", help="Print one JSON object on stdout.")]
Workers = Annotated[int, typer.Option("--workers", min=1, help="Worker processes.")]
Engine = Annotated[str, typer.Option(
    "--executor", help="Where the work runs: 'processes' (--workers processes on this machine) "
    "or 'ray' (Ray tasks, on a local Ray instance of --workers CPUs or on the cluster at "
    "--ray-address; needs the ray extra: pip install -e \".[ray]\"). Results do not depend on "
    "it.")]
RayAddress = Annotated[str | None, typer.Option(
    "--ray-address", metavar="ADDRESS", help="With --executor ray: the running cluster to use "
    "(HOST:PORT of its head, from 'ray start --head'); default: start Ray on this machine.")]

# the robot of a command that always runs on one
Robot = Annotated[str, typer.Option(
    "--robot", help="The robot: fr3:IP or panda:IP (see 'Run it on your robot' in the README).")]
Tcp = Annotated[str, typer.Option("--tcp", help="The TCP in the flange frame 'x,y,z' m.")]
Realtime = Annotated[bool, typer.Option(
    "--realtime/--no-realtime", help="Require a real-time kernel (libfranka's default); "
    "--no-realtime for a simulator such as franka-sim.")]

# the robot of a command that runs in simulation unless given one
WithRobot = Annotated[str | None, typer.Option(
    "--robot", help="Run on a real robot instead of the simulation: fr3:IP or panda:IP "
    "(see 'Run it on your robot' in the README).")]
WithFt = Annotated[str | None, typer.Option(
    "--ft", help="With --robot: the wrench source, netft:IP[:PORT][,cpf=N,cpt=N] (a flange "
    "sensor over RDT) or robot (the robot's own estimate).")]
WithTcp = Annotated[str | None, typer.Option(
    "--tcp", help="With --robot: the TCP in the flange frame 'x,y,z' m.")]
WithWorkspace = Annotated[str | None, typer.Option(
    "--workspace", help="With --robot: the box the TCP must stay in, "
    "'xmin,ymin,zmin,xmax,ymax,zmax' m (base frame).")]
WithMaxForce = Annotated[float | None, typer.Option(
    "--max-force", help="With --robot: the force (N) on the tool that stops the arm.")]
WithForce = Annotated[bool, typer.Option(
    "--force", help="With --robot: run even if the pre-flight check predicts a violation "
    "or the arm is far from the demonstrated start.")]
WithRealtime = Annotated[bool, typer.Option(
    "--realtime/--no-realtime", help="With --robot: require a real-time kernel (libfranka's "
    "default); --no-realtime for a simulator such as franka-sim.")]


# --- output ------------------------------------------------------------------------------------


def emit(as_json: bool, obj: dict[str, Any], render: Callable[[Any], None]) -> None:
    """``obj`` as one JSON object on stdout (``--json``), or ``render`` on a rich console."""
    if as_json:
        typer.echo(json.dumps(obj, allow_nan=True))
    else:
        from rich.console import Console

        render(Console())


def table(title: str, columns: list[str], rows: list[list[Any]]):
    """A rich table: text columns left-aligned, numbers right-aligned, every cell escaped."""
    from rich.markup import escape
    from rich.table import Table

    out = Table(title=escape(title), title_justify="left")
    for c in columns:
        out.add_column(escape(c), no_wrap=c in ("task", "created"), justify="left" if c in (
            "task", "source", "notes", "created", "name", "value", "column", "shape", "dtype",
            "outcome")
            else "right")
    for r in rows:
        out.add_row(*(escape(_cell(v)) for v in r))
    return out


def _cell(v: Any) -> str:
    if v is None:
        return ""
    return json.dumps(v) if isinstance(v, (dict, list)) else str(v)


def when(created: str) -> str:
    """A stored ISO 8601 UTC time as ``"2026-01-31 12:34"``."""
    return created[:16].replace("T", " ")


def _eta(task) -> str:
    """Time left at the mean rate since the bar started, counting only the work done since
    (a bar's ``reused`` field: what was already done, e.g. trials reused from the store); none
    for a bar with ``eta=False``. Rich's own estimate needs two updates within 30 s and follows
    the bursts in which parallel workers finish; a trial of minutes gets no estimate from it."""
    if (task.total is None or task.finished or not task.elapsed
            or not task.fields.get("eta", True)):
        return ""
    done = task.completed - task.fields.get("reused", 0)
    if done <= 0:
        return "ETA -:--:--"
    left = round(task.elapsed * (task.total - task.completed) / done)
    return f"ETA {left // 3600}:{left // 60 % 60:02d}:{left % 60:02d}"


def progress_bar(disable: bool):
    """A rich progress bar on stderr with done / total, elapsed time and :func:`_eta` (off for
    --json and when stderr is not a terminal)."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        ProgressColumn,
        TextColumn,
        TimeElapsedColumn,
    )
    from rich.text import Text

    class ETA(ProgressColumn):
        def render(self, task) -> Text:
            return Text(_eta(task), style="progress.remaining")

    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), ETA(), console=Console(stderr=True), transient=True,
                    disable=disable or not sys.stderr.isatty())


# --- what a command opens ----------------------------------------------------------------------


def open_store(db: Path, *, create: bool = False) -> Store:
    """The store at ``db`` (``create``: a new one if there is none)."""
    from contact_skills.storage.store import Store

    return Store(db, create=create)


def executor_from_options(engine: str, workers: int, address: str | None):
    """The executor of ``--executor``/``--workers``/``--ray-address`` (a context manager: a
    local Ray instance stops at its end), checked before any work."""
    from contact_skills.runtime.engines import ENGINES, make_executor

    if engine not in ENGINES:
        raise typer.BadParameter(f"{engine!r} is not one of {', '.join(ENGINES)}",
                                 param_hint="'--executor'")
    if address is not None and engine != "ray":
        raise typer.BadParameter("a cluster address needs --executor ray",
                                 param_hint="'--ray-address'")
    return make_executor(workers, engine=engine, address=address)


# --- values ------------------------------------------------------------------------------------


def parse_seeds(text: str, hint: str = "'--seeds'") -> list[int]:
    """``"1,2,3"`` -> distinct integers (``hint``: the option, for the error)."""
    try:
        values = [int(v) for v in text.split(",")]
    except ValueError:
        values = []
    if not values or len(set(values)) != len(values):
        raise typer.BadParameter(f"expected distinct comma-separated integers, got {text!r}",
                                 param_hint=hint)
    return values


def parse_vector(text: str, hint: str) -> list[float]:
    """``"dx,dy,dz"`` -> three finite floats (m)."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise typer.BadParameter(f"expected three comma-separated numbers in m, got {text!r}",
                                 param_hint=hint)
    return values


def parse_stiffness(text: str, limits=None) -> list[float]:
    """``"Kp,Ko"`` (isotropic) or six values ``"Kx,Ky,Kz,Krx,Kry,Krz"`` -> (6,), checked against
    the task's ``limits`` (a :class:`~contact_skills.control.GainLimits`) when given."""
    L = limits
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) == 2:
        values = [values[0]] * 3 + [values[1]] * 3
    if len(values) != 6:
        raise typer.BadParameter(f"expected 'Kp,Ko' or six comma-separated numbers, got {text!r}",
                                 param_hint="'--stiffness'")
    if L is not None and not L.contains(values):
        raise typer.BadParameter(
            f"{text!r} is outside the gain limits K^p in [{L.kp_min:g}, {L.kp_max:g}] N/m, "
            f"K^o in [{L.ko_min:g}, {L.ko_max:g}] Nm/rad", param_hint="'--stiffness'")
    return values


def parse_workspace(text: str | None) -> list[float] | None:
    """``--workspace "xmin,ymin,zmin,xmax,ymax,zmax"`` -> its numbers (None: not given; their
    count is checked where the guard is built)."""
    return None if text is None else [float(v) for v in text.split(",")]


# --- the robot ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class RobotSettings:
    """The robot a command drives and how it connects to it: ``--robot``, ``--ft`` (as given,
    and parsed), the TCP, the guard of ``--workspace`` and ``--max-force``, and whether a
    real-time kernel is required. :meth:`parse` reads them from the options' text; :meth:`of`
    from values (a training run's kept settings); :meth:`connect` opens the backend."""

    robot: str
    ft: str
    target: RobotTarget
    sensor: SensorTarget
    tcp: tuple[float, float, float]
    guard: Guard
    realtime: bool

    @classmethod
    def parse(cls, robot: str, ft: str, tcp: str, workspace: str | None = None,
              max_force: float | None = None, realtime: bool = True) -> RobotSettings:
        """From the options' text (``tcp`` ``"x,y,z"``, ``workspace`` six numbers)."""
        from contact_skills.hardware import connection as hw

        target, sensor = hw.parse_robot(robot), hw.parse_ft(ft)
        return cls(robot, ft, target, sensor, tuple(parse_vector(tcp, "'--tcp'")),
                   hw.workspace_guard(parse_workspace(workspace), max_force), realtime)

    @classmethod
    def of(cls, robot: str, ft: str, tcp: Sequence[float], workspace: list[float] | None,
           max_force: float | None, realtime: bool) -> RobotSettings:
        """From values, as :data:`~contact_skills.hardware.training.ROBOT_SETTINGS` holds
        them."""
        from contact_skills.hardware import connection as hw

        return cls(robot, ft, hw.parse_robot(robot), hw.parse_ft(ft), tuple(tcp),
                   hw.workspace_guard(workspace, max_force), realtime)

    def connect(self, **options: Any):
        """The connected backend (a context manager), with the backend's further ``options``."""
        from contact_skills.hardware import connection as hw

        return hw.connect(self.target, self.sensor, tcp=self.tcp, guard=self.guard,
                          realtime=self.realtime, **options)
