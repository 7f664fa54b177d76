"""Studies beyond ``reproduce``: each a named, resumable command (``contact-skills study NAME``)
that regenerates one results document from a fresh store.

``task-fidelity`` (issue 25): Table I's fixed-stiffness rows (the peg's basis counts at the
paper's stiffness, the strip's three stiffnesses at 0 and 1 mm) on every demonstration, with each
row's robot errors split by whether the task was already done, and the sensitivity cells of the
task-fidelity knobs (:data:`FIDELITY_KNOBS`) on the first demonstration. It runs the stages of
:func:`contact_skills.experiments.reproduction.reproduce` that these need and nothing else (no
SAC, no baselines), so every number of its document comes from this one command.
"""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

from contact_skills.core.provenance import provenance
from contact_skills.experiments.dmps import stage_dmps
from contact_skills.experiments.figures import peg_force_figures
from contact_skills.experiments.fixed_stiffness import stage_peg_sweep, stage_strip_fixed
from contact_skills.experiments.knobs import KNOBS
from contact_skills.experiments.reproduction import json_default
from contact_skills.experiments.sensitivity import stage_sensitivity
from contact_skills.experiments.settings import PEG, STRIP, Progress, Settings, quiet
from contact_skills.runtime.engines import make_executor
from contact_skills.runtime.executor import Executor
from contact_skills.storage.store import Store

__all__ = ["FIDELITY_KNOBS", "STUDIES", "task_fidelity"]

FIDELITY_KNOBS = ("strip_profile", "channel_recess", "press_fit_stages", "press_fit",
                  "error_is_failure", "tremor", "vibration", "phase_end")
"""The knobs issue 25 declared: the strip's profile and press fit, the error rule, the
demonstration's force content and the DMP's phase end."""


def task_fidelity(db: str | Path, out_dir: str | Path, *, trials: int = 20,
                  demo_seeds: tuple[int, ...] = (0, 1, 2, 3, 4), workers: int = 1,
                  executor: Executor | None = None, progress: Progress | None = None,
                  knobs: tuple[str, ...] = FIDELITY_KNOBS) -> Path:
    """Run the task-fidelity study (module docstring) and write ``out_dir/report.md`` with
    ``results.json`` and ``figures/``; ``trials`` per condition and demonstration, and per
    sensitivity cell of ``knobs``. Reuses whatever the store already holds (an interrupted run
    resumes)."""
    from contact_skills.experiments import report
    from contact_skills.runtime import get_task
    from contact_skills.runtime.trials import compile_kernels

    if trials < 1 or not demo_seeds:
        raise ValueError("the study needs at least one trial and one demonstration seed")
    settings = Settings(trials=trials, demo_seeds=tuple(demo_seeds), sac_variants=(),
                        sac_peg=False, sensitivity_trials=trials,
                        sensitivity_knobs=tuple(knobs))
    progress = progress or quiet
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    engine = executor or make_executor(workers)

    def timed(name: str, fn: Callable[[], Any]) -> Any:
        t0 = time.perf_counter()
        progress(f"stage: {name}", 0, 1)
        value = fn()
        timings[name] = time.perf_counter() - t0
        progress(f"stage: {name}", 1, 1)
        return value

    t_all = time.perf_counter()
    with Store(db) as store, engine if executor is None else contextlib.nullcontext():
        kw = {"workers": engine, "progress": progress}
        timed("compiling the kernels", lambda: compile_kernels([get_task(PEG), get_task(STRIP)]))
        dmps = timed("demonstrations and DMPs", lambda: stage_dmps(store, settings, **kw))
        peg = timed("peg basis sweep", lambda: stage_peg_sweep(store, dmps, settings, **kw))
        strip = timed("strip fixed stiffness",
                      lambda: stage_strip_fixed(store, dmps, settings, **kw))
        sensitivity = timed("sensitivity", lambda: stage_sensitivity(store, dmps, settings, **kw))
        results = {"study": "task-fidelity", "provenance": provenance(),
                   "settings": asdict(settings), "workers": workers,
                   "dmps": dmps, "peg": peg, "strip": strip, "sensitivity": sensitivity,
                   "knobs": [asdict(k) for k in KNOBS if k.key in knobs],
                   "timings": timings}
        results["figures"] = timed("figures", lambda: _figures(store, results, out))
    timings["total"] = time.perf_counter() - t_all
    (out / "results.json").write_text(json.dumps(results, indent=1, default=json_default))
    return report.write_fidelity_report(results, out)


def _figures(store: Store, results: dict[str, Any], out: Path) -> dict[str, str]:
    """The study's figures: the first peg demonstration's force against each DMP's ``F_d`` and
    their spectra (paper Fig. 5), and the sensitivity cells; name -> path relative to ``out``."""
    from contact_skills.experiments import plots
    fig_dir = out / "figures"
    peg = results["dmps"][PEG]
    demo = store.get_demonstration(peg["demo_id"])
    rollouts = {int(n): store.get_dmp(d["dmp_id"]).rollout(dt=1 / demo.sample_rate)
                for n, d in peg["dmps"].items()}
    figs = {**peg_force_figures(demo, rollouts, fig_dir),
            "sensitivity": plots.plot_sensitivity(results["sensitivity"],
                                                  fig_dir / "sensitivity.png")}
    return {k: str(v.relative_to(out)) for k, v in figs.items()}


STUDIES: dict[str, Callable[..., Path]] = {"task-fidelity": task_fidelity}
"""Study name -> the function that runs it (``contact-skills study NAME``)."""
