"""What a ``reproduce`` mode costs, predicted before it is run (issue 26).

:func:`plan` counts the trials each stage of a mode runs, from the mode's :class:`Settings`
and the stages' rules (the basis counts, the table's offsets and the sweep's, the baselines'
grids, the knobs' values, the trainings' checkpoints), and the trainings. :func:`measure` runs a
sample of trials of each task (the paper's stiffness, test seed, the first teacher's DMP) and a
short SAC training at today's physics and learner, and takes their CPU-seconds per trial and per
training step. :func:`predict` multiplies the two: CPU-hours, and wall hours on ``n`` cores as
``CPU-seconds / n``, with ``n`` trainings at once (``--concurrent-trainings n``; a training is
one learner beside its environment, about one core) and no less than the trainings one core
runs in series. A lower estimate: worker start-up and the waits between dependent stages are
left out, and the sensitivity cells' new demonstrations and fits are not counted.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from contact_skills.core.provenance import provenance, provenance_line
from contact_skills.experiments.rows import TABLE_OFFSETS, demos_at
from contact_skills.experiments.settings import PEG, STRIP, Settings

__all__ = ["Stage", "measure", "plan", "predict", "trainings"]


@dataclass(frozen=True)
class Stage:
    """One stage's trials: ``trials`` of ``task``, ``how`` the count is made up."""

    name: str
    task: str
    trials: int
    how: str


def _demos(settings: Settings, offset: float, cap: int | None = None) -> int:
    n = demos_at(settings, offset, cap)
    return len(settings.demo_seeds) if n is None else min(n, len(settings.demo_seeds))


def trainings(settings: Settings) -> int:
    """SAC trainings: each task SAC learns (the strip, the peg with ``sac_peg``) x the paper's
    SAC and each variant x the training seeds."""
    tasks = 1 + int(settings.sac_peg)
    return tasks * (1 + len(settings.sac_variants)) * len(settings.sac_seeds)


def plan(settings: Settings) -> list[Stage]:
    """The trials of each stage of ``reproduce`` under ``settings`` (module docstring)."""
    from contact_skills.experiments import baselines
    from contact_skills.experiments.knobs import KNOBS

    n, d = settings.trials, len(settings.demo_seeds)
    strip_offsets = [o for o in settings.sweep_offsets if o not in TABLE_OFFSETS]
    stages = [
        Stage("peg basis sweep", PEG, len(settings.peg_basis) * d * n,
              f"{len(settings.peg_basis)} basis counts x {d} demonstrations x {n}"),
        Stage("strip fixed stiffness", STRIP, 3 * len(TABLE_OFFSETS) * d * n,
              f"3 stiffnesses x {len(TABLE_OFFSETS)} offsets x {d} x {n}"),
    ]
    sweep = sum(_demos(settings, o) for o in strip_offsets) * n
    policies = (1 + len(settings.sac_variants)) * len(settings.sac_seeds)
    stages.append(Stage("offset sweep, fixed rows", STRIP, 3 * sweep,
                        f"3 stiffnesses x {len(strip_offsets)} more offsets, on "
                        f"{[_demos(settings, o) for o in strip_offsets]} demonstrations x {n}"))
    if settings.validation_trials > 0:
        for task in settings.baseline_tasks:
            cells = sum(math.prod(len(axis) for axis in grids[task])
                        for grids in (baselines.CONSTANT_GRIDS, baselines.SCHEDULE_GRIDS))
            stages.append(Stage(f"baselines {task}, validation", task,
                                cells * settings.validation_trials,
                                f"{cells} candidates x {settings.validation_trials}"))
            offsets = settings.sweep_offsets if task == STRIP else settings.peg_offsets
            methods = 2 + int(task == PEG)
            runs = sum(_demos(settings, o, settings.baseline_demos) for o in offsets)
            stages.append(Stage(f"baselines {task}, test", task, methods * runs * n,
                                f"{methods} methods x {len(offsets)} offsets, {runs} "
                                f"demonstration-offsets x {n}"))
    stages.append(Stage("automatic basis count", PEG, d * n,
                        f"at most one peg condition x {d} x {n}"))
    if settings.sensitivity_trials > 0:
        cells = {PEG: 0, STRIP: 0}
        methods = {PEG: len(settings.peg_basis), STRIP: 3}
        if settings.sensitivity_methods is not None:
            methods = {PEG: sum("basis" in m for m in settings.sensitivity_methods),
                       STRIP: sum("basis" not in m for m in settings.sensitivity_methods)}
        for k in KNOBS:
            if settings.sensitivity_knobs is not None and k.key not in settings.sensitivity_knobs:
                continue
            for task in k.tasks:
                cells[task] += (len(k.values) - 1) * methods[task]
        for task in (PEG, STRIP):
            stages.append(Stage(f"sensitivity {task}", task,
                                cells[task] * settings.sensitivity_trials,
                                f"{cells[task]} knob cells x {settings.sensitivity_trials}"))
    checkpoints = math.ceil(settings.sac_steps / settings.checkpoint_every)
    for task in (STRIP, PEG) if settings.sac_peg else (STRIP,):
        stages.append(Stage(f"SAC {task}, validation", task,
                            policies * checkpoints * settings.validation_trials,
                            f"{policies} runs x {checkpoints} checkpoints x "
                            f"{settings.validation_trials}"))
        offsets = settings.sweep_offsets if task == STRIP else settings.peg_offsets
        runs = sum(_demos(settings, o) for o in offsets)
        stages.append(Stage(f"SAC {task}, test and offsets", task, policies * runs * n,
                            f"{policies} policies x {runs} demonstration-offsets x {n}"))
    return [s for s in stages if s.trials > 0]


def measure(out_dir: str | Path, *, sample: int = 10, train_steps: int = 1_500,
            workers: int = 2) -> dict[str, Any]:
    """CPU-seconds per trial of each task (``sample`` test trials at the paper's stiffness on
    the first teacher's DMP: the peg's 100 basis functions, the strip's 500) and per SAC step
    (a ``train_steps`` training of the strip, learner and environment processes)."""
    from contact_skills.dmp import ContactDMP
    from contact_skills.rl.train import train
    from contact_skills.runtime import FixedStiffness, get_task
    from contact_skills.runtime.executor import process_tree_cpu_seconds
    from contact_skills.runtime.trials import run_trials
    from contact_skills.tasks.demos import make_demonstration

    out = Path(out_dir)
    per_trial = {}
    dmps = {}
    for task, basis in ((PEG, 100), (STRIP, 500)):
        t = get_task(task)
        dmps[task] = ContactDMP.fit(make_demonstration(t, 0), basis)
        results = run_trials(t, dmps[task], FixedStiffness(t.stiffness), range(sample), seed=0,
                             workers=workers, keep_records=False)
        per_trial[task] = sum(r.cpu_seconds for r in results) / len(results)
    cpu0, t0 = process_tree_cpu_seconds(), time.perf_counter()
    train(STRIP, dmps[STRIP], steps=train_steps, seed=1, run_dir=out / f"train-{time.time_ns()}",
          checkpoint_every=train_steps)
    step = (process_tree_cpu_seconds() - cpu0) / train_steps
    return {"cpu_per_trial": per_trial, "cpu_per_step": step, "sample": sample,
            "train_steps": train_steps, "train_wall": time.perf_counter() - t0}


def predict(settings: Settings, measured: dict[str, Any],
            cores: tuple[int, ...] = (2, 8, 32)) -> dict[str, Any]:
    """CPU-hours and wall hours on ``cores`` of ``settings``' mode (module docstring)."""
    stages = plan(settings)
    per_trial = measured["cpu_per_trial"]
    trial_cpu = sum(s.trials * per_trial[s.task] for s in stages)
    n_train = trainings(settings)
    train_cpu = n_train * settings.sac_steps * measured["cpu_per_step"]
    one = settings.sac_steps * measured["cpu_per_step"]  # a training: about one core
    # on c cores, c trainings at once (--concurrent-trainings c): no wall time below the chain
    # of trainings one core runs one after the other
    wall = {str(c): max((trial_cpu + train_cpu) / c, math.ceil(n_train / c) * one) / 3600
            for c in cores}
    return {"stages": [s.__dict__ | {"cpu_hours": s.trials * per_trial[s.task] / 3600}
                       for s in stages],
            "trials": sum(s.trials for s in stages), "trainings": n_train,
            "trial_cpu_hours": trial_cpu / 3600, "training_cpu_hours": train_cpu / 3600,
            "cpu_hours": (trial_cpu + train_cpu) / 3600, "wall_hours": wall}


def write_report(out_dir: str | Path, measured: dict[str, Any],
                 modes: dict[str, Settings]) -> Path:
    """``out_dir/report.md`` (and ``results.json``): each mode's stages with their trials and
    CPU-hours, its trainings, and the predicted wall hours."""
    import json

    out = Path(out_dir)
    per = measured["cpu_per_trial"]
    prov = measured.get("provenance") or provenance()
    lines = [provenance_line(prov), "",
             (f"Measured at today's physics and learner: {per[PEG]:.2f} CPU-s per peg trial, "
             f"{per[STRIP]:.2f} per strip trial ({measured['sample']} trials each), "
             f"{measured['cpu_per_step'] * 1e3:.1f} CPU-ms per SAC step "
             f"({measured['train_steps']}-step training, learner and environment)."), ""]
    results = {"provenance": prov, "measured": measured, "modes": {}}
    for name, settings in modes.items():
        p = predict(settings, measured)
        results["modes"][name] = p
        lines += [f"## {name}", "", "| stage | trials | how | CPU-hours |", "|---|---:|---|---:|"]
        lines += [f"| {s['name']} | {s['trials']:,} | {s['how']} | {s['cpu_hours']:.2f} |"
                  for s in p["stages"]]
        wall = ", ".join(f"{c} cores {h:.1f} h" for c, h in p["wall_hours"].items())
        lines += [f"| **all trials** | **{p['trials']:,}** | | **{p['trial_cpu_hours']:.1f}** |",
                  "", (f"Trainings: {p['trainings']} x {settings.sac_steps:,} steps, "
                  f"{p['training_cpu_hours']:.1f} CPU-hours. **Together {p['cpu_hours']:.1f} "
                  f"CPU-hours; wall time at least, with as many trainings at once as cores "
                  f"(--concurrent-trainings): {wall}.**"), ""]
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.md").write_text("\n".join(lines))
    (out / "results.json").write_text(json.dumps(results, indent=1))
    return out / "report.md"
