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
        "5558ccb94857b6171a9c97a98042b5cfc1597134ba1c03e9e061757e99a4b9cc",
    "peg-100-K600-s0-t1":
        "fd6d722f85d93c84481a55be7fd1b5d6a84fa3312cf61af7924f0c76e65bcbc0",
    "peg-10000-K600-s0-t0":
        "69cc0795094f1ceaaf086674d42c1f94b9af74911b8f4618d02fec28d70f8a7d",
    "strip-500-high-s0-t0":
        "96da824ee2abe23d7d633419c3460b4a591ef3bdc400f48ce389d63308d63560",
    "strip-500-middle-off1mm-s0-t2":
        "c40141ee4c014ce54245deedc0bfe2f30e295b32f9042a1b18f874b38c4f7ad1",
    "strip-500-untrained-sac-seed0-s0-t0":
        "11f82e5d1814ecc9b39c9d71d5b6062197f6cdc844b0cce9192c293afe9c8cd9",
}
GOLDEN_BITS: dict[str, dict[str, str]] = {
    # measured on 2026-12-21, after the strip became a tape in a channel with a staged press
    # fit and the teacher's arm gained the sensor mount's vibration (issue 25)
    "mujoco 4.2.0, numba 0.68.1, numpy 2.4.6, torch 2.13.0+cpu, cpu znver4": _BITS,
}
"""Bit-exact hashes per :func:`platform_key`."""

GOLDEN_SUMMARY: dict[str, dict] = {
    "peg-100-K600-s0-t0": {'outcome': 'finished',
     'reason': None,
     'success': True,
     'steps': 13267,
     'p_end': [0.499953, 8e-06, 0.092965],
     'fmax': 16.46,
     'info': {'completed': 1.0, 'depth': 0.007035, 'task_done': 1.0}},
    "peg-100-K600-s0-t1": {'outcome': 'finished',
     'reason': None,
     'success': True,
     'steps': 13267,
     'p_end': [0.499959, 7.1e-05, 0.092964],
     'fmax': 16.45,
     'info': {'completed': 1.0, 'depth': 0.007036, 'task_done': 1.0}},
    "peg-10000-K600-s0-t0": {'outcome': 'finished',
     'reason': None,
     'success': True,
     'steps': 13267,
     'p_end': [0.499946, 1.3e-05, 0.092976],
     'fmax': 16.005,
     'info': {'completed': 1.0, 'depth': 0.007024, 'task_done': 1.0}},
    "strip-500-high-s0-t0": {'outcome': 'finished',
     'reason': None,
     'success': True,
     'steps': 14699,
     'p_end': [0.512402, 0.077697, 0.11999],
     'fmax': 13.977,
     'info': {'max_lateral': 0.001655,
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
              'seating[0]': 1.0212,
              'seating[1]': 1.0283,
              'seating[2]': 1.028,
              'seating[3]': 1.0282,
              'seating[4]': 1.0281,
              'seating[5]': 1.0286,
              'seating[6]': 1.0286,
              'seating[7]': 1.0275,
              'seating[8]': 1.0288,
              'seating[9]': 1.0277,
              'seating[10]': 1.0288,
              'seating[11]': 1.0281,
              'seating[12]': 1.0292,
              'seating[13]': 1.0288,
              'seating[14]': 1.0286,
              'seating[15]': 1.0288,
              'seating[16]': 1.0284,
              'task_done': 1.0}},
    "strip-500-middle-off1mm-s0-t2": {'outcome': 'terminated',
     'reason': 'Fz',
     'success': False,
     'steps': 4039,
     'p_end': [0.51307, -0.077251, 0.098896],
     'fmax': 20.17,
     'info': {'max_lateral': 0.000858,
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
              'seating[0]': 1.0359,
              'seating[1]': 0.8495,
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
     'p_end': [0.512404, 0.077696, 0.119988],
     'fmax': 15.029,
     'info': {'max_lateral': 0.001781,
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
              'seating[0]': 1.0272,
              'seating[1]': 1.0283,
              'seating[2]': 1.028,
              'seating[3]': 1.0282,
              'seating[4]': 1.0281,
              'seating[5]': 1.0286,
              'seating[6]': 1.0286,
              'seating[7]': 1.0275,
              'seating[8]': 1.0288,
              'seating[9]': 1.0277,
              'seating[10]': 1.0288,
              'seating[11]': 1.0281,
              'seating[12]': 1.0292,
              'seating[13]': 1.0288,
              'seating[14]': 1.0286,
              'seating[15]': 1.0288,
              'seating[16]': 1.0284,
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
