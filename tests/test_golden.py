"""Behaviour pinned: golden trials, so that restructuring cannot change results.

Each case runs one trial end to end (simulated demonstration, DMP fit, robot, admittance loop,
task judgement). Two tiers pin it:

- **Bits** (:data:`GOLDEN_BITS`): a SHA-256 of everything the trial produced, the episode arrays
  bit for bit, the outcome, the reason, the success and the task's measurements. Floating-point
  results depend on the platform: MuJoCo's and numba's versions, the processor that numba
  compiles for, and the SIMD paths numpy and BLAS pick at run time. So the hashes are keyed by
  :func:`platform_key`; on a platform with no recorded hashes this tier is skipped, with the
  key in the reason, and ``python tests/test_golden.py`` prints the lines to add.
- **Behaviour** (:data:`GOLDEN_SUMMARY`), on every platform: the outcome, reason and success
  exactly, and the episode length, final position, peak force and the task's measurements within
  tolerances far above last-bit divergence and far below any behaviour change
  (:data:`TOLERANCES`).

A change that alters results on purpose (new physics, a new default) updates both tables in the
same commit and says why in its message.
"""

from __future__ import annotations

import hashlib
import json
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from recordings import recorded

from contact_skills.dmp import ContactDMP
from contact_skills.rl.policy import PolicyStiffness
from contact_skills.runtime import FixedStiffness, get_task, run_trials
from contact_skills.runtime.trials import TrialResult

PEG, STRIP = "peg-in-hole", "adhesive-strip"

# case -> (task, basis functions, stiffness, offset y (m), seed, trial)
FIXED_CASES = {
    "peg-100-K600-s0-t0": (PEG, 100, (600.0,) * 3 + (13.0,) * 3, 0.0, 0, 0),
    "peg-100-K600-s0-t1": (PEG, 100, (600.0,) * 3 + (13.0,) * 3, 0.0, 0, 1),
    "peg-10000-K600-s0-t0": (PEG, 10_000, (600.0,) * 3 + (13.0,) * 3, 0.0, 0, 0),
    "strip-500-high-s0-t0": (STRIP, 500, (2000.0,) * 3 + (40.0,) * 3, 0.0, 0, 0),
    "strip-500-middle-off1mm-s0-t2": (STRIP, 500, (605.0,) * 3 + (13.0,) * 3, 0.001, 0, 2),
}
POLICY_CASE = "strip-500-untrained-sac-seed0-s0-t0"

_BITS: dict[str, str] = {
    "peg-100-K600-s0-t0":
        "95aee9147f02016eac909750a9405d32322ad73f5281266171d00e9c9695c1c3",
    "peg-100-K600-s0-t1":
        "315660a922f291f3f72e77defd4bb74dd6fb547da79852864febccc0ffb2b5b9",
    "peg-10000-K600-s0-t0":
        "5347c00e0bd6f27012af97028276276b3b1cbd0933e0de4f7fbc61e8280c2ae5",
    "strip-500-high-s0-t0":
        "979f2f5eb0b26aac46fc1af119270ba6bbe16aea2f054fd7d88b33c3145c2cb4",
    "strip-500-middle-off1mm-s0-t2":
        "bf0c9081c54798b43bae162bd56ee92cd2773ab00ae33cb22c144d28eba400ac",
    "strip-500-untrained-sac-seed0-s0-t0":
        "02f7a32266b50957b33acc1cd8c9c1f5f4b05800b7c6354485eee6dd87512907",
}
GOLDEN_BITS: dict[str, dict[str, str]] = {
    # measured on 2026-12-24, after issue 26's convergence study: 8 physics sub-steps per
    # cycle, the strip's press-fit stage ends at the contacts' 2 ms, its termination at 7 N
    "mujoco 4.2.0, numba 0.68.1, numpy 2.4.6, torch 2.13.0+cpu, cpu znver5": _BITS,
}
"""Bit-exact hashes per :func:`platform_key`."""

GOLDEN_SUMMARY: dict[str, dict] = {
    "peg-100-K600-s0-t0": {'outcome': 'finished',
     'reason': None,
     'success': True,
     'steps': 13267,
     'p_end': [0.499952, 8e-06, 0.092964],
     'fmax': 16.458,
     'info': {'completed': 1.0, 'depth': 0.007036, 'task_done': 1.0}},
    "peg-100-K600-s0-t1": {'outcome': 'finished',
     'reason': None,
     'success': True,
     'steps': 13267,
     'p_end': [0.499958, 7.1e-05, 0.092964],
     'fmax': 16.456,
     'info': {'completed': 1.0, 'depth': 0.007036, 'task_done': 1.0}},
    "peg-10000-K600-s0-t0": {'outcome': 'finished',
     'reason': None,
     'success': True,
     'steps': 13267,
     'p_end': [0.499946, 1.3e-05, 0.092976],
     'fmax': 16.001,
     'info': {'completed': 1.0, 'depth': 0.007024, 'task_done': 1.0}},
    "strip-500-high-s0-t0": {'outcome': 'finished',
     'reason': None,
     'success': True,
     'steps': 14699,
     'p_end': [0.512399, 0.077695, 0.11999],
     'fmax': 12.09,
     'info': {'max_lateral': 0.001664,
              'off_strip': 0.0,
              'seated[0]': 1.0,
              'seated[1]': 1.0,
              'seated[2]': 1.0,
              'seated[3]': 1.0,
              'seated[4]': 1.0,
              'seated[5]': 1.0,
              'seated[6]': 1.0,
              'seated[7]': 1.0,
              'seated[8]': 1.0,
              'seated[9]': 1.0,
              'seated[10]': 1.0,
              'seated[11]': 1.0,
              'seated[12]': 1.0,
              'seated[13]': 1.0,
              'seated[14]': 1.0,
              'seated[15]': 1.0,
              'seated[16]': 1.0,
              'seated_fraction': 1.0,
              'seating[0]': 1.0206,
              'seating[1]': 1.0251,
              'seating[2]': 1.0251,
              'seating[3]': 1.0253,
              'seating[4]': 1.0254,
              'seating[5]': 1.0257,
              'seating[6]': 1.0258,
              'seating[7]': 1.0253,
              'seating[8]': 1.0262,
              'seating[9]': 1.0257,
              'seating[10]': 1.0266,
              'seating[11]': 1.0262,
              'seating[12]': 1.0271,
              'seating[13]': 1.027,
              'seating[14]': 1.027,
              'seating[15]': 1.0273,
              'seating[16]': 1.0276,
              'task_done': 1.0}},
    "strip-500-middle-off1mm-s0-t2": {'outcome': 'terminated',
     'reason': 'Fz',
     'success': False,
     'steps': 4040,
     'p_end': [0.51306, -0.077251, 0.098895],
     'fmax': 17.593,
     'info': {'max_lateral': 0.000849,
              'off_strip': 0.0,
              'seated[0]': 1.0,
              'seated[1]': 0.0,
              'seated[2]': 0.0,
              'seated[3]': 0.0,
              'seated[4]': 0.0,
              'seated[5]': 0.0,
              'seated[6]': 0.0,
              'seated[7]': 0.0,
              'seated[8]': 0.0,
              'seated[9]': 0.0,
              'seated[10]': 0.0,
              'seated[11]': 0.0,
              'seated[12]': 0.0,
              'seated[13]': 0.0,
              'seated[14]': 0.0,
              'seated[15]': 0.0,
              'seated[16]': 0.0,
              'seated_fraction': 0.058824,
              'seating[0]': 1.0375,
              'seating[1]': 0.8504,
              'seating[2]': -0.0,
              'seating[3]': -0.0,
              'seating[4]': -0.0,
              'seating[5]': -0.0,
              'seating[6]': -0.0,
              'seating[7]': -0.0,
              'seating[8]': -0.0,
              'seating[9]': -0.0,
              'seating[10]': -0.0,
              'seating[11]': -0.0,
              'seating[12]': -0.0,
              'seating[13]': -0.0,
              'seating[14]': -0.0,
              'seating[15]': -0.0,
              'seating[16]': -0.0,
              'task_done': 0.0}},
    "strip-500-untrained-sac-seed0-s0-t0": {'outcome': 'finished',
     'reason': None,
     'success': True,
     'steps': 14699,
     'p_end': [0.512401, 0.077695, 0.119987],
     'fmax': 12.921,
     'info': {'max_lateral': 0.001791,
              'off_strip': 0.0,
              'seated[0]': 1.0,
              'seated[1]': 1.0,
              'seated[2]': 1.0,
              'seated[3]': 1.0,
              'seated[4]': 1.0,
              'seated[5]': 1.0,
              'seated[6]': 1.0,
              'seated[7]': 1.0,
              'seated[8]': 1.0,
              'seated[9]': 1.0,
              'seated[10]': 1.0,
              'seated[11]': 1.0,
              'seated[12]': 1.0,
              'seated[13]': 1.0,
              'seated[14]': 1.0,
              'seated[15]': 1.0,
              'seated[16]': 1.0,
              'seated_fraction': 1.0,
              'seating[0]': 1.0248,
              'seating[1]': 1.0251,
              'seating[2]': 1.0251,
              'seating[3]': 1.0253,
              'seating[4]': 1.0254,
              'seating[5]': 1.0257,
              'seating[6]': 1.0259,
              'seating[7]': 1.0253,
              'seating[8]': 1.0262,
              'seating[9]': 1.0257,
              'seating[10]': 1.0266,
              'seating[11]': 1.0262,
              'seating[12]': 1.0271,
              'seating[13]': 1.027,
              'seating[14]': 1.027,
              'seating[15]': 1.0273,
              'seating[16]': 1.0276,
              'task_done': 1.0}},
}
"""Per case: outcome, reason, success, steps, final position (m), peak |F| (N), measurements."""

TOLERANCES = {"steps": 0.01, "p_end": 5e-4, "fmax": 0.10, "info": 5e-4}
"""Behaviour tier: steps and peak force relative, final position and measurements absolute (m;
the tasks' measurements are depths and offsets in metres)."""


def platform_key() -> str:
    """What decides the bits of a trial: library versions and the processor numba targets."""
    import llvmlite.binding as llvm
    import mujoco
    import numba
    import torch

    return (f"mujoco {mujoco.__version__}, numba {numba.__version__}, numpy {np.__version__}, "
            f"torch {torch.__version__}, cpu {llvm.get_host_cpu_name()}")


def summary(r: TrialResult) -> dict:
    """The behaviour tier's view of a trial (:data:`GOLDEN_SUMMARY`)."""
    a = r.record.arrays()
    return {"outcome": r.outcome, "reason": r.reason, "success": bool(r.success),
            "steps": int(len(a["t"])), "p_end": [round(float(x), 6) for x in a["p"][-1]],
            "fmax": round(float(np.abs(a["wrench"][:, :3]).max()), 3),
            "info": _flat(r.info)}


def _flat(info: dict) -> dict[str, float]:
    """The task's measurements as scalars (lists element-wise, booleans as 0/1), rounded."""
    out = {}
    for k, v in sorted(info.items()):
        for i, x in enumerate(v) if isinstance(v, list | tuple) else [(None, v)]:
            out[k if i is None else f"{k}[{i}]"] = round(float(x), 6)
    return out


def result_hash(r: TrialResult) -> str:
    """SHA-256 of a trial's record arrays (bitwise), outcome, reason, success and measurements."""
    h = hashlib.sha256()
    summary = {"trial": r.trial, "seed": r.seed, "outcome": r.outcome, "reason": r.reason,
               "success": r.success, "info": r.info}
    h.update(json.dumps(summary, sort_keys=True, default=float).encode())
    for name, a in r.record.arrays().items():
        h.update(name.encode())
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()


@cache
def _dmp(task: str, n_basis: int) -> ContactDMP:
    return ContactDMP.fit(recorded(task), n_basis)


@cache
def case_result(name: str) -> TrialResult:
    """The trial of case ``name`` (run once per session; both tiers read it)."""
    if name == POLICY_CASE:
        return _policy_result()
    task, n, K, off, seed, trial = FIXED_CASES[name]
    (r,) = run_trials(get_task(task), _dmp(task, n), FixedStiffness(K), [trial], seed=seed,
                      offset=(0.0, off, 0.0))
    return r


def _policy_result() -> TrialResult:
    """An untrained SAC (the paper's networks, seed 0) acting on a strip trial: pins the policy
    path (observation, action -> stiffness, rate limiting, policy period) without a training run."""
    import tempfile

    from stable_baselines3.common.utils import set_random_seed

    from contact_skills.rl.env import ContactSkillEnv
    from contact_skills.rl.sac import make_sac

    dmp = _dmp(STRIP, 500)
    set_random_seed(0)
    model = make_sac(ContactSkillEnv(STRIP, dmp), total_steps=1000, seed=0)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "untrained.zip"
        model.save(path)
        (r,) = run_trials(get_task(STRIP), dmp, PolicyStiffness(path), [0], seed=0)
    return r


CASES = sorted(FIXED_CASES) + [POLICY_CASE]


@pytest.mark.parametrize("name", CASES)
def test_trial_behaviour_is_pinned(name):
    got, want = summary(case_result(name)), GOLDEN_SUMMARY[name]
    assert (got["outcome"], got["reason"], got["success"]) == (
        want["outcome"], want["reason"], want["success"])
    assert got["steps"] == pytest.approx(want["steps"], rel=TOLERANCES["steps"])
    assert got["p_end"] == pytest.approx(want["p_end"], abs=TOLERANCES["p_end"])
    assert got["fmax"] == pytest.approx(want["fmax"], rel=TOLERANCES["fmax"])
    assert got["info"].keys() == want["info"].keys()
    assert got["info"] == pytest.approx(want["info"], abs=TOLERANCES["info"])


@pytest.mark.parametrize("name", CASES)
def test_trial_bits_are_pinned(name):
    key = platform_key()
    if key not in GOLDEN_BITS:
        pytest.skip(f"no bit-exact hashes recorded for this platform ({key}); "
                    "`python tests/test_golden.py` prints them")
    assert result_hash(case_result(name)) == GOLDEN_BITS[key][name]


if __name__ == "__main__":  # print both tables' entries, for a deliberate update
    print(f'GOLDEN_BITS["{platform_key()}"] = {{')
    for case in CASES:
        print(f'    "{case}": "{result_hash(case_result(case))}",')
    print("}\nGOLDEN_SUMMARY = {")
    for case in CASES:
        print(f'    "{case}": {summary(case_result(case))!r},')
    print("}")
