"""Bench: the timestep convergence study (issue 26; :mod:`contact_skills.convergence`).

Run from the repository root:  python bench/convergence.py [--out convergence] [--trials 5]
[--teachers 0,1,2] [--policy-steps 5000] [--workers 2] [--json]
(about an hour on 2 cores at the defaults; an interrupted run resumes from OUT/trials.jsonl).
Writes OUT/report.md (the table of settings against the reference) and OUT/results.json, and
prints the table. Exits non-zero if the tasks' default physics is not among the converged
settings (then the default must change to the study's choice).

Timing: beside the study's own CPU time per simulated second (its trials carry a probe after
every cycle), each setting runs two trials without the probe (the peg and the strip at the
middle stiffness, the first teacher's DMP, trial 0) in this process, one after the other: the
real-time factor of a finished trial.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from contact_skills import convergence as C
from contact_skills.robot.physics import Physics


def unprobed_speed(out: Path, settings: list[Physics], teacher: int) -> dict[str, float]:
    """Simulated seconds per CPU second of two plain trials per setting (module docstring)."""
    from contact_skills.runtime import FixedStiffness, get_task
    from contact_skills.runtime.trials import run_trial
    from contact_skills.tasks import adhesive_strip as A
    from contact_skills.tasks import peg_in_hole as P

    dmps = {P.NAME: C._dmp_file(out, P.NAME, teacher, 100),
            A.NAME: C._dmp_file(out, A.NAME, teacher, 500)}
    speed = {}
    for s in settings:
        sim = cpu = 0.0
        for task, path in dmps.items():
            r = run_trial(get_task(task), C._load_dmp(path), FixedStiffness(A.MIDDLE), seed=0,
                          trial=0, physics=s)
            sim += len(r.record) * 1e-3
            cpu += r.cpu_seconds
        speed[s.label] = sim / cpu
    return speed


def report(result: dict, speed: dict[str, float]) -> str:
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
            f"| {speed.get(s['setting'], float('nan')):.1f} | {'yes' if s['converged'] else 'no'} |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("convergence"))
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--teachers", default="0,1,2")
    ap.add_argument("--policy-steps", type=int, default=5_000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    teachers = [int(t) for t in args.teachers.split(",")]
    t0 = time.perf_counter()

    def progress(label: str, done: int, total: int) -> None:
        if not args.json and (done == total or done % 20 == 0):
            print(f"{label}: {done}/{total} trials ({time.perf_counter() - t0:.0f} s)",
                  file=sys.stderr, flush=True)

    result = C.run_study(args.out, trials=args.trials, teachers=teachers,
                         policy_steps=args.policy_steps, workers=args.workers, progress=progress)
    speed = unprobed_speed(args.out, list(C.SETTINGS), teachers[0])
    table = report(result, speed)
    default = Physics().label
    head = (f"Reference: {C.REFERENCE.label}. Tolerance: success and ending agree in >= "
            f"{100 * C.OUTCOME_AGREEMENT:g} % of trials, median force RMS difference <= "
            f"{C.FORCE_TOLERANCE:.3f} N. Choice (cheapest converged): {result['choice']}; the "
            f"tasks' default: {default}.")
    (args.out / "report.md").write_text(head + "\n\n" + table + "\n")
    (args.out / "results.json").write_text(json.dumps({**result, "speed": speed}, indent=1))
    if args.json:
        print(json.dumps({"summary": result["summary"], "choice": result["choice"],
                          "speed": speed}))
    else:
        print(head)
        print(table)
    converged = {s["setting"] for s in result["summary"] if s["converged"]}
    return 0 if default in converged else 1


if __name__ == "__main__":
    sys.exit(main())
