"""The paper's experiments (Table I, Figs. 4-7) and more beyond it, as resumable stages on a store:
:func:`reproduce` runs them all, then writes the figures and the report.

Stages (each returns a small JSON-ready dict)
---------------------------------------------
1. :func:`~contact_skills.experiments.dmps.stage_dmps`: the demonstrations and their DMPs.
2. :func:`~contact_skills.experiments.fixed_stiffness.stage_peg_sweep`: the peg with each basis
   count at ``K^p = 600``, ``K^o = 13``, on every demonstration's DMP
   (:func:`~contact_skills.experiments.rows.run_row` pools them and reports their spread).
3. :func:`~contact_skills.experiments.fixed_stiffness.stage_strip_fixed`: the strip at the low,
   middle and high fixed stiffness, original and shifted 1 mm, on every demonstration.
4. :func:`~contact_skills.experiments.sac.stage_sac`: SAC trained per training seed, its
   checkpoint chosen on validation trials and evaluated on the test trials; beyond the paper on
   the peg too, and its training variants (the ablation).
5. :func:`~contact_skills.experiments.offset_sweep.stage_offset_sweep` (beyond the paper):
   success against the offset per method.
   :func:`~contact_skills.experiments.baseline_stage.stage_baselines` (issue 12): the best
   constant stiffness and the best threshold schedule, run at every offset.
6. :func:`~contact_skills.experiments.auto_basis.stage_auto_basis` (the paper's future work):
   the basis count chosen automatically.
7. :func:`~contact_skills.experiments.sensitivity.stage_sensitivity` (issue 11): each declared
   knob (:data:`contact_skills.experiments.knobs.KNOBS`) swept around its chosen value.

Then :func:`~contact_skills.experiments.failure_analysis.failure_analysis` reads the evaluated
rows' stored episodes (where and why trials fail, the stiffness in contact), running nothing.
After the figures, :func:`~contact_skills.experiments.trial_videos.render_trial_videos` renders
each Table I cell's first success and first failure into ``videos/`` (skipped, with the reason in
the report, where no video can be rendered).

Every stage is made of conditions (:mod:`contact_skills.experiments.conditions`): what the store
has is reused, only the missing trials run. :func:`reproduce` meters the executor, so that each
stage's CPU-seconds (here and in the workers) are reported beside its wall time, with the time
predicted on ``N`` cores (:mod:`contact_skills.experiments.accounting`). It starts stage 4's
trainings in a process of their own once the DMPs exist
(:class:`~contact_skills.experiments.background_trainings.BackgroundTraining`; with a Ray
executor, as Ray tasks on the cluster), runs the stages that do not need them (2, 3, the
baselines, 6, 7) beside them, and the SAC stage and the offset sweep last.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from contact_skills.core.provenance import provenance
from contact_skills.experiments.accounting import background_cpu
from contact_skills.experiments.apparent_mass import apparent_masses
from contact_skills.experiments.auto_basis import stage_auto_basis
from contact_skills.experiments.background_trainings import BackgroundTraining
from contact_skills.experiments.baseline_stage import stage_baselines
from contact_skills.experiments.dmps import stage_dmps
from contact_skills.experiments.failure_analysis import failure_analysis
from contact_skills.experiments.figures import write_figures
from contact_skills.experiments.fixed_stiffness import (
    stage_peg_sweep,
    stage_strip_fixed,
    strip_checks,
)
from contact_skills.experiments.html_report import write_html
from contact_skills.experiments.knobs import KNOBS
from contact_skills.experiments.offset_sweep import stage_offset_sweep
from contact_skills.experiments.sac import stage_sac
from contact_skills.experiments.sensitivity import stage_sensitivity
from contact_skills.experiments.session import session, write_results
from contact_skills.experiments.settings import Progress, Settings
from contact_skills.experiments.trial_videos import render_trial_videos
from contact_skills.runtime.executor import Executor

__all__ = ["reproduce"]


def reproduce(db: str | Path, out_dir: str | Path, quick: bool = False, workers: int = 1,
              progress: Progress | None = None, settings: Settings | None = None,
              executor: Executor | None = None, paper: bool = False) -> Path:
    """Run every stage (reusing what the store has), write the figures, ``report.md`` and
    ``report.html``.

    Parameters
    ----------
    db
        The SQLite store (created if missing); everything run is kept in it.
    out_dir
        Where ``report.md``, ``results.json``, ``figures/``, ``videos/`` and the SAC run
        directory go.
    quick
        :meth:`~contact_skills.experiments.settings.Settings.quick_mode` instead of the full mode
        (ignored if ``settings``).
    paper
        :meth:`~contact_skills.experiments.settings.Settings.paper_mode`: the paper's counts only
        (ignored if ``settings``; not with ``quick``).
    workers
        Worker processes for trials (results do not depend on it).
    progress
        ``progress(label, done, total)`` (see :data:`Progress`).
    settings
        Explicit settings (e.g. a tiny budget for tests).
    executor
        Where the trials run (e.g. a :class:`~contact_skills.runtime.ray_executor.RayExecutor`,
        which runs the SAC trainings too:
        :class:`~contact_skills.experiments.background_trainings.BackgroundTraining`); default:
        ``workers`` processes. The caller closes it.

    Returns
    -------
    Path
        ``out_dir / "report.md"``.
    """
    from contact_skills.experiments import report

    settings = settings or Settings.of_mode(quick, paper)
    settings.check_sac_seeds()  # before hours of work, not when the SAC stage starts
    with session(db, out_dir, workers, executor, progress) as run:
        store, kw, timed, out = run.store, run.kw, run.timed, run.out
        dmps = timed("demonstrations and DMPs", lambda: stage_dmps(store, settings, **kw))
        with BackgroundTraining(db, dmps, settings, out / "runs", kw["progress"],
                                executor=executor) as training:
            peg = timed("peg basis sweep", lambda: stage_peg_sweep(store, dmps, settings, **kw))
            strip = timed("strip fixed stiffness",
                          lambda: stage_strip_fixed(store, dmps, settings, **kw))
            base = timed("baselines", lambda: stage_baselines(store, dmps, settings,
                                                              out / "baselines.json", **kw))
            auto = timed("automatic basis count",
                         lambda: stage_auto_basis(store, dmps, settings, **kw))
            checks = timed("strip pre-flight checks",
                           lambda: strip_checks(store, dmps, settings))
            sensitivity = timed("sensitivity",
                                lambda: stage_sensitivity(store, dmps, settings, **kw))
            timed("waiting for the SAC training", training.wait)
        background = "SAC training (in the background from the DMPs on)"
        run.timings[background] = training.wall_seconds
        run.cpu[background] = background_cpu(training.cpu_seconds, training.reused,
                                             training.chains)
        run.beside = {"beside": training.cpu_seconds, "beside_reused": training.reused,
                      "chains": training.chains}
        sac = timed("SAC", lambda: stage_sac(store, dmps, settings, out / "runs", **kw))
        sweep = timed("offset sweep",
                      lambda: stage_offset_sweep(store, dmps, sac, settings, **kw))
        masses = timed("apparent mass", apparent_masses)
        results = {"provenance": provenance(),
                   "apparent_mass": masses, "settings": asdict(settings), "workers": workers,
                   "dmps": dmps, "peg": peg,
                   "strip": strip, "sac": sac, "offset_sweep": sweep, "baselines": base,
                   "auto_basis": auto,
                   "strip_checks": checks, "sensitivity": sensitivity,
                   "knobs": [asdict(k) for k in KNOBS], "timings": run.timings, "cpu": run.cpu}
        # from the stored episodes of the rows above alone: a resumed run makes it again
        results["failure_analysis"] = timed("failure analysis",
                                            lambda: failure_analysis(store, results))
        figures = timed("figures", lambda: write_figures(store, results, settings, out))
        # once Table I's rows exist: a success and a failure of each cell, never fatal
        results["videos"] = timed("videos of Table I's trials", lambda: render_trial_videos(
            store, results, out, progress=kw["progress"]))
    results["figures"] = figures
    write_results(out, results)
    report_md = report.write_report(results, out)
    write_html(out)  # report.html beside it: the same report, its videos and episodes' commands
    return report_md
