"""Contact-DMP fit and rollout benchmark: banded solver against a dense least-squares baseline.

Run from the repository root:  python bench/dmp_fit.py            (about 15 s; --quick skips the
dense baseline, the slow part; --ridge adds the ridge table, which simulates the tasks' teacher
demonstrations and needs MuJoCo). Prints each figure, its target, and the ratio against the dense
baseline run in the same process; exits non-zero if a target is missed.

Figures (synthetic 20 s, 1 kHz peg demonstration, all 12 channels:
3 position, 3 orientation, 6 wrench):
  fit N=10,000                 ContactDMP.fit, best of 3               target <= 0.3 s
  fit peak memory N=10,000     tracemalloc peak during one fit         target <= 300 MB
  solve N=2,000 banded/dense   eq. 16 on the same targets, best of 3 / one dense run
                                                                       target >= 100x
  rollout 20 s at 1 kHz        ContactDMP.rollout(dt=1e-3), best of 5  target <= 50 ms,
                                                                       for N = 100 .. 10,000
  settled end, N=10 .. 10,000  rollout(settle=True) to goals 10 cm and 180 deg away
                                                                       target <= 0.1 mm, 1e-3 rad
  moving end N=100             fit of moving_end_demonstration: worst and end error
                                                                       target worst <= 1 mm
  ridge table (--ridge)        position RMSE and max |w| / max |F| against the ridge, on the
                               moving-end, synthetic and both tasks' simulated demonstrations (no
                               target: the trade-off behind DEFAULT_RIDGE)
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
import tracemalloc
from collections.abc import Callable

import numpy as np

from contact_skills.core.demonstration import Demonstration
from contact_skills.core.examples import synthetic_demonstration
from contact_skills.core.spatial import quat_conj, quat_from_rotvec, quat_mul, quat_to_rotvec
from contact_skills.dmp import ContactDMP
from contact_skills.dmp.basis import DEFAULT_RIDGE, fit_weights, fit_weights_dense
from contact_skills.dmp.contact import regression_problem
from contact_skills.dmp.metrics import moving_end_demonstration, reproduction_errors

RIDGES = (1e-4, 1e-6, 1e-8, 1e-9, 1e-10, 1e-12)


def best_of(n: int, fn: Callable[[], object]) -> float:
    times = []
    for _ in range(n):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="skip the dense baseline")
    parser.add_argument("--ridge", action="store_true", help="print the ridge table (needs MuJoCo)")
    args = parser.parse_args()
    failures: list[str] = []

    def report(name: str, value: float, unit: str, target: str, ok: bool) -> None:
        print(f"{name:<38} {value:>10.4g} {unit:<3} target {target:<10} {'ok' if ok else 'MISSED'}")
        if not ok:
            failures.append(name)

    demo = synthetic_demonstration(duration=20.0, rate=1000.0, seed=0)
    ContactDMP.fit(synthetic_demonstration(duration=2.0), 50).rollout()  # compile the numba kernels
    print(f"demonstration: {len(demo)} samples, {demo.duration:.0f} s, 12 channels")

    fit_time = best_of(3, lambda: ContactDMP.fit(demo, 10_000))
    report("fit N=10,000", fit_time, "s", "<= 0.3", fit_time <= 0.3)
    tracemalloc.start()
    ContactDMP.fit(demo, 10_000)
    peak = tracemalloc.get_traced_memory()[1] / 1e6
    tracemalloc.stop()
    report("fit peak memory N=10,000 (tracemalloc)", peak, "MB", "<= 300", peak <= 300)
    print(
        f"{'  process max RSS so far':<38} "
        f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3:>10.4g} MB"
    )

    for n in (100, 1_000, 10_000):
        dmp = ContactDMP.fit(demo, n)
        dmp.rollout()
        rollout_time = best_of(5, lambda dmp=dmp: dmp.rollout(dt=1e-3))
        report(
            f"rollout 20 s at 1 kHz, N={n:,}",
            rollout_time * 1e3,
            "ms",
            "<= 50",
            rollout_time <= 0.05,
        )

    problem = regression_problem(demo, 2_000)
    basis, z, targets = problem.basis, problem.z, problem.targets
    banded_time = best_of(3, lambda: fit_weights(basis.rows(z), targets))
    report("solve N=2,000 banded", banded_time, "s", "", True)
    if not args.quick:
        start = time.perf_counter()
        w_dense = fit_weights_dense(basis, z, targets)
        dense_time = time.perf_counter() - start
        report("solve N=2,000 dense baseline", dense_time, "s", "", True)
        report(
            "  speed-up banded vs dense",
            dense_time / banded_time,
            "x",
            ">= 100",
            dense_time >= 100 * banded_time,
        )
        w_banded = fit_weights(basis.rows(z), targets)
        fitted = basis.evaluate(z, w_banded)
        diff_w = np.max(np.abs(w_banded - w_dense)) / np.max(np.abs(w_dense))
        diff_f = np.max(np.abs(fitted - basis.evaluate(z, w_dense))) / np.max(np.abs(fitted))
        report("  max rel. weight difference", diff_w, "", "<= 1e-8", diff_w <= 1e-8)
        report("  max rel. fitted-value difference", diff_f, "", "<= 1e-8", diff_f <= 1e-8)

    settled_ends(demo, report)
    moving = moving_end_demonstration()
    ref = ContactDMP.fit(moving, 100).rollout(dt=1.0 / moving.sample_rate)
    err = np.abs(ref.positions[:, 0] - moving.positions[:, 0])
    report("moving end N=100, worst error", err.max() * 1e3, "mm", "<= 1", err.max() <= 1e-3)
    report("moving end N=100, end error", err[-1] * 1e3, "mm", "", True)
    if args.ridge:
        ridge_table(demo, moving)

    if failures:
        print("MISSED: " + ", ".join(failures))
        return 1
    return 0


def settled_ends(demo: Demonstration, report: Callable[[str, float, str, str, bool], None]) -> None:
    """Worst settled end over goals 10 cm and 180 degrees away, in random directions (seeded)."""
    rng = np.random.default_rng(0)
    for n in (10, 100, 1_000, 10_000):
        dmp = ContactDMP.fit(demo, n)
        worst_p = worst_o = 0.0
        settle = 0.0
        for _ in range(4):
            shift, axis = rng.normal(size=3), rng.normal(size=3)
            goal_p = dmp.g + 0.1 * shift / np.linalg.norm(shift)
            goal_q = quat_mul(quat_from_rotvec(np.pi * axis / np.linalg.norm(axis)), dmp.q0)
            ref = dmp.rollout(dt=1e-3, goal=(goal_p, goal_q), settle=True)
            worst_p = max(worst_p, float(np.linalg.norm(ref.positions[-1] - goal_p)))
            dq = quat_mul(goal_q, quat_conj(ref.quaternions[-1]))
            worst_o = max(worst_o, float(np.linalg.norm(quat_to_rotvec(dq))))
            settle = max(settle, float(ref.t[-1]) - dmp.duration)
        report(f"settled end N={n:,}, position", worst_p * 1e3, "mm", "<= 0.1", worst_p <= 1e-4)
        report(f"settled end N={n:,}, orientation", worst_o, "rad", "<= 1e-3", worst_o <= 1e-3)
        report(f"  settling time after the end, N={n:,}", settle, "s", "", True)


def ridge_table(demo: Demonstration, moving: Demonstration) -> None:
    """Position RMSE (m) and max |w| / max |F| of the fit against the ridge (default marked)."""
    from contact_skills.tasks.demos import make_demonstration  # simulates the teacher: MuJoCo

    demos = {"moving end": moving, "synthetic": demo}
    for task in ("peg-in-hole", "adhesive-strip"):
        demos[task] = make_demonstration(task, seed=0)
    header = "".join(f"{r:>10.0e}{'*' if r == DEFAULT_RIDGE else ' '}" for r in RIDGES)
    print(f"ridge table: position RMSE (m) / max|w| over max|F|; * default\n{'':<22}{header}")
    for name, d in demos.items():
        for n in (100, 1_000, 10_000):
            if n > len(d):
                continue
            rmse, growth = [], []
            for ridge in RIDGES:
                dmp = ContactDMP.fit(d, n, ridge=ridge)
                rmse.append(reproduction_errors(dmp, d)["position_rmse"])
                w = np.hstack([dmp.w_position, dmp.w_orientation, dmp.w_wrench])
                target = regression_problem(d, n).targets
                growth.append(np.max(np.abs(w)) / np.max(np.abs(target)))
            print(f"{name + f' N={n:,}':<22}" + "".join(f"{e:>10.2e} " for e in rmse))
            print(f"{'':<22}" + "".join(f"{g:>10.3g} " for g in growth))


if __name__ == "__main__":
    sys.exit(main())
