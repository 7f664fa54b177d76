"""The ``contact-skills`` command line (typer): the app, and the commands it is made of.

Every command takes ``--db PATH`` (default ``./contact-skills.db``) and ``--json`` (one JSON object
on stdout; a command that creates a record reports its ``"id"``). Errors exit non-zero with one
line on stderr and leave the database unchanged; set ``CONTACT_SKILLS_DEBUG=1`` for a traceback.

The commands live in one module per command or command group, on what they share
(:mod:`contact_skills.cli.common`); this module only builds the app and registers them, in the
order ``--help`` lists them, so that no command module imports it. Heavy modules (numpy, the
store, DMPs, later MuJoCo and torch) are imported inside the commands, so that ``--help`` and
unrelated commands stay fast.
"""

from __future__ import annotations

import typer

from contact_skills.cli import (
    check,
    demonstrations,
    execute,
    export,
    plot,
    reproduce,
    show,
    train,
    video,
)
from contact_skills.cli.common import Group
from contact_skills.cli.robot import robot_app
from contact_skills.cli.study import study_app

__all__ = ["app"]

app = typer.Typer(
    cls=Group,
    name="contact-skills",
    help="One-shot contact DMPs with impedance adapted by reinforcement learning.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode="markdown",
)

for _name, _command in (
    ("import", demonstrations.import_),
    ("record", demonstrations.record),
    ("fit", demonstrations.fit),
    ("list", demonstrations.list_),
    ("show", show.show),
    ("plot", plot.plot),
    ("video", video.video),
    ("export", export.export),
    ("example", demonstrations.example),
    ("demo", demonstrations.demo_),
    ("execute", execute.execute),
    ("train", train.train),
    ("check", check.check),
    ("reproduce", reproduce.reproduce),
):
    app.command(_name)(_command)
app.add_typer(robot_app)
app.add_typer(study_app)
