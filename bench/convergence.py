"""Bench: the timestep convergence study (issue 26; :mod:`contact_skills.experiments.convergence`).

Run from the repository root:  python bench/convergence.py [--out convergence] [--trials 5]
[--teachers 0,1,2] [--policy-steps 5000] [--workers 2] [--check-reference 16] [--json]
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

from contact_skills.experiments import convergence as C
from contact_skills.sim.physics import Physics


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("convergence"))
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--teachers", default="0,1,2")
    ap.add_argument("--policy-steps", type=int, default=5_000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--check-reference", type=int, default=0, metavar="N",
                    help="also compare the reference with implicitfast at N sub-steps")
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
    check = None
    if args.check_reference:
        finer = Physics(args.check_reference)
        check = C.run_study(args.out, trials=args.trials, teachers=teachers,
                            settings=(finer, C.REFERENCE), reference=finer,
                            policy_steps=args.policy_steps, workers=args.workers,
                            progress=progress)
    settings = [*C.SETTINGS, *([Physics(args.check_reference)] if check else [])]
    speed = C.unprobed_speed(args.out, settings, teachers[0])
    text = C.write_report(args.out, result, speed, check)
    print(json.dumps({"summary": result["summary"], "choice": result["choice"], "speed": speed})
          if args.json else text)
    converged = {s["setting"] for s in result["summary"] if s["converged"]}
    return 0 if Physics().label in converged else 1


if __name__ == "__main__":
    sys.exit(main())
