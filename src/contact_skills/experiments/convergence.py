"""The timestep convergence study (issue 26): do the trials' outcomes and forces depend on how
finely MuJoCo integrates them?

The same trials run under several numerical settings (:data:`SETTINGS`: sub-steps per control
cycle, integrator, solver iterations and tolerance; :class:`~contact_skills.sim.physics.Physics`)
and each is compared with the finest, :data:`REFERENCE`, trial by trial. The trials are
validation trials (:data:`VALIDATION_SEED`), since the study makes a choice: on each
teacher's demonstration, both tasks at the strip's three fixed stiffnesses (low, middle, high;
the same levels on the peg, its low K^o at its limits' 1 Nm/rad), plus a time-varying source per
task: on the strip a SAC policy trained for the study at the tasks' default physics, on the peg
the paper's stiffness with 10,000 basis functions (the condition whose robot errors the paper
reports).

Per trial: the outcome (success, and the ending: finished / terminated with its element / the
robot error), the RMS difference of the measured force (N, the F/T sensor's 3 forces) from the
reference's over the cycles in which the reference's tool touches the fixture, the peak force
the sensor measured (N; the contact force on the tool as the controller sees it: a cycle ends
in ``mj_step1`` of the next state, whose contacts are found but whose constraint forces are not
yet solved, so ``mj_contactForce`` then reads no force of these contacts), the deepest
penetration of a tool contact (m), and whether the robot stopped on an FCI error.

Tolerance (declared before the study was run): a setting converges when, pooled over all its
trials, its success and its ending agree with the reference's in at least
:data:`OUTCOME_AGREEMENT` of the trials, and the median over the trials in contact of the force's
RMS difference is within the sensor's noise (:data:`FORCE_TOLERANCE`: the norm of the Axia80's
0.1 N per axis). The choice is the cheapest converged setting by CPU time per simulated second;
if none converges, the reference.

The floor (declared after the first two runs, in which no coarser setting reached 98 %, and
before the check below was run): outcome agreement can be no better than the reference's own
agreement with a finer setting, since refinement that does not raise it shows trials that are
sensitive to any perturbation (a force at the termination threshold), not a discretisation
error. So the reference is checked against 16 sub-steps (``--check-reference 16``); if the
reference's success and ending agreement with it, ``floor``, is below :data:`OUTCOME_AGREEMENT`,
a setting whose agreements with the reference are both at least ``floor`` (and whose force RMS is
within the tolerance) converges as far as refinement can show (:func:`floor_choice`).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from contact_skills.core.provenance import provenance, provenance_line
from contact_skills.experiments.baselines import validation_seed
from contact_skills.sim.physics import Physics

__all__ = ["FORCE_TOLERANCE", "OUTCOME_AGREEMENT", "REFERENCE", "SETTINGS", "Job", "choose",
           "floor_choice",
           "run_study", "summarise", "table", "unprobed_speed", "write_report"]

VALIDATION_SEED = validation_seed(0)
"""The trials' seed: the validation trials of the test seed 0, since the study chooses a
setting."""

REFERENCE = Physics(8)
"""The finest setting, the reference of every comparison."""

SETTINGS: tuple[Physics, ...] = (
    REFERENCE, Physics(4), Physics(2), Physics(1),
    Physics(4, "euler"), Physics(2, "euler"), Physics(1, "euler"),
    Physics(4, tolerance=1e-6), Physics(2, tolerance=1e-6),
    Physics(4, iterations=10), Physics(2, iterations=10),
)
"""The settings compared: implicitfast at 8, 4, 2 and 1 sub-steps, Euler at 4, 2 and 1, and the
solver's tolerance (1e-6 for MuJoCo's 1e-8) and iteration cap (10 for 100) at 4 and 2."""

OUTCOME_AGREEMENT = 0.98
"""Least fraction of trials whose success and ending must equal the reference's."""

FORCE_TOLERANCE = 0.1 * math.sqrt(3.0)
"""Largest median RMS force difference (N): the norm of the sensor's noise, 0.1 N per axis
(:class:`~contact_skills.sim.ft_sensor.Axia80`)."""


@dataclass(frozen=True)
class Job:
    """One trial under one setting. ``source`` is ``("fixed", K)`` or ``("policy", path)``;
    ``traces`` is the folder of ``reference``'s traces, which the reference's own job writes and
    every other job compares with."""

    setting: Physics
    task: str
    condition: str
    teacher: int
    trial: int
    dmp_path: str
    source: tuple[str, Any]
    traces: str
    reference: Physics = REFERENCE
    seed: int = VALIDATION_SEED

    @property
    def is_reference(self) -> bool:
        return self.setting == self.reference

    @property
    def key(self) -> str:
        against = "" if self.reference == REFERENCE else f"{self.reference.label}>"
        return (f"{against}{self.setting.label}|{self.task}|{self.condition}|{self.teacher}|"
                f"{self.trial}")

    @property
    def trace_file(self) -> Path:
        name = f"{self.task}_{self.condition}_{self.teacher}_{self.trial}.npz".replace(" ", "_")
        return Path(self.traces) / name


@lru_cache(maxsize=8)
def _load_dmp(path: str):
    import pickle

    with open(path, "rb") as f:
        return pickle.load(f)


@lru_cache(maxsize=2)
def _policy(path: str):
    from contact_skills.rl.policy import PolicyStiffness

    return PolicyStiffness(path)


def _tool_geoms(model) -> np.ndarray:
    """Per geom, whether it belongs to the tool: the body ``tool`` and the bodies below it."""
    import mujoco

    tool = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "tool")
    inside = np.zeros(model.nbody, bool)
    for b in range(model.nbody):
        a = b
        while a > 0 and a != tool:
            a = model.body_parentid[a]
        inside[b] = a == tool
    return inside[model.geom_bodyid]


def run_job(job: Job) -> dict[str, Any]:
    """Run one trial of the study with a probe after every control cycle; returns its row."""
    from contact_skills.runtime import FixedStiffness, get_task
    from contact_skills.runtime.trials import start_trial

    task = get_task(job.task)
    dmp = _load_dmp(job.dmp_path)
    kind, value = job.source
    source = FixedStiffness(tuple(value)) if kind == "fixed" else _policy(value)
    t0 = time.process_time()
    trial = start_trial(task, dmp, source.initial(task), seed=job.seed, trial=job.trial,
                        physics=job.setting)
    robot = trial.robot
    m, d = robot.model, robot.data
    tool = _tool_geoms(m)
    touching: list[bool] = []
    deepest = 0.0
    command = robot.command

    def probed(p, q) -> None:
        nonlocal deepest
        command(p, q)
        n = d.ncon
        hit = False
        if n:
            c = d.contact
            # a tool contact in the solver (an excluded or inactive one has no constraint row)
            mask = (tool[c.geom1[:n]] | tool[c.geom2[:n]]) & (c.efc_address[:n] >= 0)
            if mask.any():
                hit = True
                deepest = max(deepest, float(-c.dist[:n][mask].min()))
        touching.append(hit)

    robot.command = probed  # type: ignore[method-assign]
    trial.execution.run_with(source)
    result = trial.result(keep_record=True)
    cpu = time.process_time() - t0
    record = result.record
    f = np.asarray(record.wrench[:, :3], np.float32)
    row = {"key": job.key, "setting": job.setting.label, "task": job.task,
           "condition": job.condition, "teacher": job.teacher, "trial": job.trial,
           "success": bool(result.success), "ending": _ending(result.outcome, result.reason),
           "error": result.outcome == "error",
           "peak_force": float(np.linalg.norm(f, axis=1).max()) if len(f) else 0.0,
           "penetration": deepest,
           "cycles": len(record), "cpu_seconds": cpu, "rms_force": None}
    # a cycle that ends the episode (terminated, robot error) records a row but sends no command
    ref_touch = np.zeros(len(record), bool)
    ref_touch[:min(len(record), len(touching))] = touching[:len(record)]
    if job.is_reference:
        np.savez_compressed(job.trace_file, force=f, touching=ref_touch)
    else:
        ref = np.load(job.trace_file)
        n = min(len(f), len(ref["force"]))
        mask = np.zeros(n, bool)
        mask[:min(n, len(ref["touching"]))] = ref["touching"][:n]
        if mask.any():
            diff = (f[:n] - ref["force"][:n])[mask]
            row["rms_force"] = float(np.sqrt(np.mean(np.sum(diff.astype(float) ** 2, axis=1))))
    return row


def _ending(outcome: str | None, reason: str | None) -> str:
    return str(outcome) if reason is None else f"{outcome}: {reason}"


def summarise(rows: list[dict[str, Any]], reference: Physics = REFERENCE
              ) -> list[dict[str, Any]]:
    """One summary per setting against the reference's rows of the same trials: agreement of
    success and of the ending, the median and 90th percentile of the RMS force difference, the
    median relative difference of the peak contact force, the median and largest penetration,
    the robot errors, the CPU time per simulated second, and whether it converged."""
    by_key = {(r["task"], r["condition"], r["teacher"], r["trial"]): r
              for r in rows if r["setting"] == reference.label}
    out = []
    for label in dict.fromkeys(r["setting"] for r in rows):
        mine = [r for r in rows if r["setting"] == label]
        pairs = [(r, by_key[(r["task"], r["condition"], r["teacher"], r["trial"])])
                 for r in mine if (r["task"], r["condition"], r["teacher"], r["trial"]) in by_key]
        if not pairs:
            continue
        success = np.mean([a["success"] == b["success"] for a, b in pairs])
        ending = np.mean([a["ending"] == b["ending"] for a, b in pairs])
        rms = [a["rms_force"] for a, _ in pairs if a["rms_force"] is not None]
        peaks = [abs(a["peak_force"] - b["peak_force"]) / b["peak_force"]
                 for a, b in pairs if b["peak_force"] > 0]
        sim = sum(a["cycles"] for a, _ in pairs) * 1e-3
        cpu = sum(a["cpu_seconds"] for a, _ in pairs)
        entry = {
            "setting": label, "trials": len(pairs),
            "success_agreement": float(success), "ending_agreement": float(ending),
            "rms_force_median": float(np.median(rms)) if rms else 0.0,
            "rms_force_p90": float(np.percentile(rms, 90)) if rms else 0.0,
            "peak_force_rel_median": float(np.median(peaks)) if peaks else 0.0,
            "penetration_median": float(np.median([a["penetration"] for a, _ in pairs])),
            "penetration_max": float(max(a["penetration"] for a, _ in pairs)),
            "errors": int(sum(a["error"] for a, _ in pairs)),
            "reference_errors": int(sum(b["error"] for _, b in pairs)),
            "success_rate": float(np.mean([a["success"] for a, _ in pairs])),
            "cpu_per_sim_second": cpu / sim,
        }
        entry["converged"] = bool(label == reference.label or (
            min(success, ending) >= OUTCOME_AGREEMENT
            and entry["rms_force_median"] <= FORCE_TOLERANCE))
        out.append(entry)
    return out


def choose(summary: list[dict[str, Any]]) -> str:
    """The cheapest converged setting's label (module docstring)."""
    ok = [s for s in summary if s["converged"]]
    return min(ok, key=lambda s: s["cpu_per_sim_second"])["setting"]


def floor_choice(summary: list[dict[str, Any]], check: list[dict[str, Any]]
                 ) -> tuple[float, str]:
    """``(floor, choice)``: the reference's outcome agreement with the finer setting of
    ``check`` (the lower of success and ending), and the cheapest setting of ``summary`` whose
    agreements reach the floor (or :data:`OUTCOME_AGREEMENT`, whichever is lower) with its force
    RMS within :data:`FORCE_TOLERANCE` (module docstring)."""
    finer = [s for s in check if s["setting"] != check[0]["setting"]]
    if len(finer) != 1:
        raise ValueError("the check must compare the reference with one finer setting")
    floor = min(finer[0]["success_agreement"], finer[0]["ending_agreement"])
    bar = min(floor, OUTCOME_AGREEMENT)
    ok = [s for s in summary if s["setting"] == summary[0]["setting"]
          or (min(s["success_agreement"], s["ending_agreement"]) >= bar
              and s["rms_force_median"] <= FORCE_TOLERANCE)]
    return floor, min(ok, key=lambda s: s["cpu_per_sim_second"])["setting"]


def _conditions(policy: str | None) -> list[tuple[str, str, tuple[str, Any], int]]:
    """``(task, condition, source, n_basis)`` of the study (module docstring)."""
    from contact_skills.tasks import adhesive_strip as A
    from contact_skills.tasks import peg_in_hole as P

    levels = {"low": A.LOW, "middle": A.MIDDLE, "high": A.HIGH}
    peg_low = A.LOW[:3] + (P.PegInHole.limits.ko_min,) * 3  # K^o within the peg's limits
    conds = [(task, name, ("fixed", peg_low if (task, name) == (P.NAME, "low") else K), n)
             for task, n in ((P.NAME, 100), (A.NAME, 500)) for name, K in levels.items()]
    conds.append((P.NAME, "paper 10,000 basis", ("fixed", P.STIFFNESS), 10_000))
    if policy is not None:
        conds.append((A.NAME, "SAC policy", ("policy", policy), 500))
    return conds


def _dmp_file(out: Path, task: str, teacher: int, n_basis: int) -> str:
    """The teacher's demonstration of ``task`` fitted with ``n_basis``, pickled once."""
    import pickle

    from contact_skills.dmp import ContactDMP
    from contact_skills.tasks.demos import make_demonstration

    path = out / "dmps" / f"{task}_{teacher}_{n_basis}.pkl"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        dmp = ContactDMP.fit(make_demonstration(task, teacher), n_basis)
        tmp = path.with_suffix(".tmp")
        tmp.write_bytes(pickle.dumps(dmp))
        tmp.replace(path)
    return str(path)


def _policy_checkpoint(out: Path, dmp_path: str, steps: int) -> str:
    """A SAC policy for the strip, trained for ``steps`` on the first teacher's DMP at the
    tasks' default physics (resumed if interrupted)."""
    from contact_skills.rl.train import train
    from contact_skills.tasks import adhesive_strip as A

    run_dir = out / "policy"
    final = run_dir / "checkpoints" / f"model_{steps}.zip"
    if not final.exists():
        info = train(A.NAME, _load_dmp(dmp_path), steps=steps, seed=1, run_dir=run_dir,
                     checkpoint_every=max(250, steps // 4))
        final = Path(info.checkpoint)
    return str(final)


def run_study(out_dir: str | Path, *, trials: int = 5, teachers: Iterable[int] = (0, 1, 2),
              settings: Iterable[Physics] = SETTINGS, reference: Physics = REFERENCE,
              policy_steps: int = 5_000,
              workers: int = 2, progress: Callable[[str, int, int], None] | None = None
              ) -> dict[str, Any]:
    """Run the study into ``out_dir`` (rows appended to ``trials.jsonl`` as they finish, so an
    interrupted run resumes) and return ``{"rows", "summary", "choice", ...}``; ``policy_steps``
    0 leaves the policy out."""
    from contact_skills.runtime.engines import make_executor

    out = Path(out_dir)
    traces = out / f"traces-{reference.label.replace(' ', '_')}"
    traces.mkdir(parents=True, exist_ok=True)
    teachers = [int(t) for t in teachers]
    settings = list(settings)
    if reference not in settings:
        settings.insert(0, reference)
    rows_file = out / "trials.jsonl"
    done = {}
    if rows_file.exists():
        for line in rows_file.read_text().splitlines():
            if line.strip():
                row = json.loads(line)
                done[row["key"]] = row
    policy = None
    if policy_steps > 0:
        from contact_skills.tasks import adhesive_strip as A

        policy = _policy_checkpoint(out, _dmp_file(out, A.NAME, teachers[0], 500), policy_steps)
    conds = _conditions(policy)
    dmp_files = {(task, t, n): _dmp_file(out, task, t, n)
                 for task, _, _, n in conds for t in teachers}
    t0 = time.perf_counter()
    with make_executor(workers) as engine, rows_file.open("a") as sink:
        for setting in sorted(settings, key=lambda s: s != reference):  # the reference first
            jobs = [Job(setting, task, name, t, i, dmp_files[(task, t, n)], source,
                        str(traces), reference)
                    for task, name, source, n in conds for t in teachers for i in range(trials)]
            todo = [j for j in jobs if j.key not in done]
            for k, row in enumerate(engine.imap_unordered(run_job, todo), 1):
                done[row["key"]] = row
                sink.write(json.dumps(row) + "\n")
                sink.flush()
                if progress is not None:
                    progress(setting.label, k, len(todo))
    wanted = {Job(s, task, name, t, i, "", source, "", reference).key for s in settings
              for task, name, source, _ in conds for t in teachers for i in range(trials)}
    rows = [r for k, r in done.items() if k in wanted]
    summary = summarise(rows, reference)
    return {"rows": rows, "summary": summary, "choice": choose(summary),
            "reference": reference.label,
            "settings": [asdict(s) | {"label": s.label} for s in settings],
            "trials": trials, "teachers": teachers, "policy_steps": policy_steps,
            "seconds": time.perf_counter() - t0}


def unprobed_speed(out: Path, settings: Iterable[Physics], teacher: int) -> dict[str, float]:
    """Simulated seconds per CPU second of two trials per setting without the probe: the peg and
    the strip at the middle stiffness, the ``teacher``'s DMPs, trial 0, in this process."""
    from contact_skills.runtime import FixedStiffness, get_task
    from contact_skills.runtime.trials import compile_kernels, run_trial
    from contact_skills.tasks import adhesive_strip as A
    from contact_skills.tasks import peg_in_hole as P

    dmps = {P.NAME: _dmp_file(out, P.NAME, teacher, 100),
            A.NAME: _dmp_file(out, A.NAME, teacher, 500)}
    compile_kernels([get_task(P.NAME), get_task(A.NAME)])  # numba's compilation is not a trial's
    speed = {}
    for s in settings:
        sim = cpu = 0.0
        for task, path in dmps.items():
            r = run_trial(get_task(task), _load_dmp(path), FixedStiffness(A.MIDDLE),
                          seed=VALIDATION_SEED, trial=0, physics=s)
            sim += len(r.record) * 1e-3
            cpu += r.cpu_seconds
        speed[s.label] = sim / cpu
    return speed


def table(result: dict[str, Any], speed: dict[str, float]) -> str:
    """The study's table in Markdown: one row per setting (:func:`summarise`), with the
    real-time factor of its plain trials (:func:`unprobed_speed`)."""
    lines = [
        ("| setting | trials | success agrees | ending agrees | force RMS diff median / p90 (N) "
         "| peak force diff (median) | penetration median / max (mm) | robot errors (ref) "
         "| success rate | x real time (plain trial) | converged |"),
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in result["summary"]:
        lines.append(
            f"| {s['setting']} | {s['trials']} | {100 * s['success_agreement']:.1f} % "
            f"| {100 * s['ending_agreement']:.1f} % | {s['rms_force_median']:.3f} / "
            f"{s['rms_force_p90']:.3f} | {100 * s['peak_force_rel_median']:.1f} % "
            f"| {1e3 * s['penetration_median']:.3f} / {1e3 * s['penetration_max']:.3f} "
            f"| {s['errors']} ({s['reference_errors']}) | {100 * s['success_rate']:.0f} % "
            f"| {speed.get(s['setting'], float('nan')):.1f} "
            f"| {'yes' if s['converged'] else 'no'} |")
    return "\n".join(lines)

def write_report(out: Path, result: dict[str, Any], speed: dict[str, float],
                 check: dict[str, Any] | None = None) -> str:
    """Write ``out/report.md`` and ``out/results.json``; returns the report's text. ``check`` is
    a second study of the reference against a finer setting, tabled below the first."""
    head = (f"Reference: {result['reference']}. Tolerance: success and ending agree in >= "
            f"{100 * OUTCOME_AGREEMENT:g} % of trials, median force RMS difference <= "
            f"{FORCE_TOLERANCE:.3f} N. Choice (cheapest converged): {result['choice']}; the "
            f"tasks' default: {Physics().label}.")
    prov = result.get("provenance") or provenance()
    text = provenance_line(prov) + "\n\n" + head + "\n\n" + table(result, speed) + "\n"
    if check is not None:
        floor, choice = floor_choice(result["summary"], check["summary"])
        text += (f"\nThe reference against a finer setting, {check['reference']}, on the same "
                 f"trials:\n\n{table(check, speed)}\n\nFloor (the reference's outcome agreement "
                 f"with {check['reference']}): {100 * floor:.1f} %. Choice by the floor rule: "
                 f"{choice}.\n")
    (out / "report.md").write_text(text)
    (out / "results.json").write_text(json.dumps({**result, "provenance": prov, "speed": speed,
                                                  "check": check}, indent=1))
    return text
