"""A run's opening and closing, the same for
:func:`~contact_skills.experiments.reproduction.reproduce` and every study
(:mod:`contact_skills.experiments.studies`): the output folder, the store, one metered executor
for the whole run, the stage timer, the kernels compiled before any worker forks, and the
``results.json`` every run writes."""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from contact_skills.experiments.accounting import Timed, cpu_summary, stage_timer
from contact_skills.experiments.settings import PEG, STRIP, Progress, quiet
from contact_skills.runtime.engines import make_executor
from contact_skills.runtime.executor import Executor, MeteredExecutor
from contact_skills.storage.store import Store

__all__ = ["Session", "json_default", "session", "write_results"]


@dataclass
class Session:
    """A run (:func:`session`): its output folder, store, the keyword arguments every stage
    takes (``workers``: the executor, metered, and ``progress``), its stage runner, and the
    stages' wall seconds and CPU-seconds (:func:`~.accounting.stage_timer`). ``beside``: the
    keyword arguments of :func:`~.accounting.cpu_summary` for the trainings that ran beside the
    stages, counted in the run's ``total`` on leaving (``reproduce``'s background trainings)."""

    out: Path
    store: Store
    kw: dict[str, Any]
    timed: Timed
    timings: dict[str, float]
    cpu: dict[str, dict[str, float]]
    beside: dict[str, Any] = field(default_factory=dict)


@contextlib.contextmanager
def session(db: str | Path, out_dir: str | Path, workers: int, executor: Executor | None,
            progress: Progress | None) -> Iterator[Session]:
    """Open a run: ``out_dir`` made, the store opened, the executor its trials run on
    (``executor``, the caller's, who closes it; else ``workers`` processes opened and closed
    here, once for the whole run, so its workers start once, not per condition), metered so that
    each stage's CPU-seconds, here and in the workers, predict its time on ``N`` cores, and
    numba's kernels compiled in this process before any worker forks (they inherit them). The
    timings and CPU-seconds get the run's ``total`` on leaving."""
    from contact_skills.runtime import get_task
    from contact_skills.runtime.trials import compile_kernels

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    progress = progress or quiet
    timings: dict[str, float] = {}
    cpu: dict[str, dict[str, float]] = {}
    t_all = time.perf_counter()
    engine = MeteredExecutor(executor or make_executor(workers))
    run = Session(out, Store(db), {"workers": engine, "progress": progress},
                  stage_timer(progress, engine, timings, cpu), timings, cpu)
    with (run.store, engine.measure() as whole,
          engine if executor is None else contextlib.nullcontext()):
        run.timed("compiling the kernels",
                  lambda: compile_kernels([get_task(PEG), get_task(STRIP)]))
        yield run
    timings["total"] = time.perf_counter() - t_all
    cpu["total"] = cpu_summary(whole, **run.beside)


def write_results(out: Path, results: dict[str, Any]) -> None:
    """``out / "results.json"``: the run's results, numpy scalars and paths as JSON."""
    (out / "results.json").write_text(json.dumps(results, indent=1, default=json_default))


def json_default(o: Any) -> Any:
    if isinstance(o, (np.integer, np.floating, np.bool_)):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"{type(o).__name__} is not JSON-serialisable")
