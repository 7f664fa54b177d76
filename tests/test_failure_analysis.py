"""The failure analysis of the stored episodes (experiments/failure_analysis.py): failures per
trial and the stiffness in contact per policy, against numbers worked out by hand from synthetic
episodes stored through the Store API; a real trial's compact and full-rate copies agree; the
report section from the results alone, with what an older results file lacks."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from recordings import stored_schedule_episode

from contact_skills.core.demonstration import Demonstration
from contact_skills.experiments import failure_analysis as fa
from contact_skills.storage.persistence import CONTACT_FORCE, DECIMATION
from contact_skills.storage.store import Store

STRIP = "adhesive-strip"
TAU, ALPHA_Z, DURATION = 10.0, 1.0, 8.0  # the synthetic DMP's phase: z = exp(-t / 10) to 8 s
SENTINEL = 1e6  # K on the kept cycles between the evenly spaced ones: must never be counted


class _DMP:
    """Just what the store keeps of a DMP and the analysis reads: its phase parameters."""

    n_basis = 10

    def to_arrays(self):
        return ({"n_basis": 10, "tau": TAU, "alpha_z": ALPHA_Z, "duration": DURATION},
                {"w": np.zeros(10)})


def _demo() -> Demonstration:
    n = 20
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    return Demonstration(np.arange(n) * 1e-3, np.zeros((n, 3)), q, np.zeros((n, 6)),
                         task=STRIP, source="test", sample_rate=1000.0)


def _add(s: Store, dmp_id: int, trial: int, *, success: bool, t_end: float, kp: float,
         ko: float, outcome: str = "finished", reason: str = "", verdict: str | None = None,
         policy_id: int | None = None, peak: float = 5.0, contact_from: float = 0.5,
         free_kp: float = 2000.0, arrays: bool = True) -> int:
    """A compact-looking episode of ``t_end`` s: every 50th cycle and the last 100 at full rate;
    in contact (|F| = 5 N) from ``contact_from`` of the way on, K = (kp, kp + 1, kp + 2, ko,
    ko, ko) there and ``free_kp`` (and 20) before; the full-rate cycles off the 50-cycle grid
    carry the sentinel K; the last cycle's |F| is ``peak``."""
    n = round(t_end * 1e3) + 1
    cycles = np.union1d(np.arange(0, n, DECIMATION), np.arange(n - 100, n))
    touching = cycles >= contact_from * (n - 1)
    K = np.where(touching[:, None], [kp, kp + 1, kp + 2, ko, ko, ko],
                 [free_kp, free_kp + 1, free_kp + 2, 20.0, 20.0, 20.0])
    K[cycles % DECIMATION != 0] = SENTINEL
    wrench = np.zeros((len(cycles), 6))
    wrench[:, 2] = np.where(touching, 5.0, 0.2)
    wrench[-1, 2] = peak
    m = len(cycles)
    data = {"cycle": cycles.astype(np.uint32), "t": (cycles * 1e-3).astype(np.float32),
            "p": np.zeros((m, 3), np.float32), "q": np.tile([1, 0, 0, 0], (m, 1)).astype(
                np.float32), "wrench": wrench.astype(np.float32), "K": K.astype(np.float32),
            "p_c": np.zeros((m, 3), np.float32), "q_c": np.zeros((m, 4), np.float32)}
    return s.add_episode(dmp_id=dmp_id, task=STRIP, trial=trial, outcome=outcome,
                         success=success, seed=0, policy_id=policy_id, reason=reason,
                         stiffness=[kp] * 3 + [ko] * 3,
                         metadata={"condition": "c", "verdict": verdict,
                                   "info": {"task_done": success}},
                         arrays=data if arrays else None, full_rate=False, n_cycles=n,
                         record_hash="0" * 64, regeneration={})


def _row(method: str, ids: list[int], demo_seeds: list[int], **extra) -> dict:
    per_demo = [{"demo_seed": d, "episode_ids": [i]} for d, i in zip(demo_seeds, ids,
                                                                     strict=True)]
    return {"task": STRIP, "method": method, "condition": f"{method}|off0mm", "n_basis": 500,
            "offset_y": 0.0, "episode_ids": ids, "per_demo": per_demo, **extra}


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """A store with a fixed-stiffness row (a success, an F_z termination at 4 s, a finish off the
    strip at 9 s, a failure stored without arrays) and a SAC row of two policies (training
    seeds 1 and 11), and the results that name them."""
    db = tmp_path_factory.mktemp("fa") / "cs.db"
    with Store(db) as s:
        dmp_id = s.add_dmp(_DMP(), s.add_demonstration(_demo()))
        run = s.add_training_run(task=STRIP, dmp_id=dmp_id, config={})
        p1, p2 = s.add_checkpoint(run, 100, "a.zip"), s.add_checkpoint(run, 200, "b.zip")
        high = [_add(s, dmp_id, 0, success=True, t_end=10.0, kp=2000, ko=40, free_kp=2000),
                _add(s, dmp_id, 1, success=False, t_end=4.0, kp=2000, ko=40, free_kp=2000,
                     outcome="terminated", reason="Fz", peak=23.5),
                _add(s, dmp_id, 2, success=False, t_end=9.0, kp=2000, ko=40, free_kp=2000,
                     verdict="off strip", peak=8.0),
                _add(s, dmp_id, 3, success=False, t_end=1.0, kp=2000, ko=40, arrays=False,
                     outcome="terminated", reason="Fz")]
        sac = [_add(s, dmp_id, 0, success=True, t_end=6.0, kp=1000, ko=10, policy_id=p1),
               _add(s, dmp_id, 1, success=True, t_end=6.0, kp=1400, ko=30, policy_id=p1),
               _add(s, dmp_id, 2, success=False, t_end=5.0, kp=500, ko=5, policy_id=p1,
                    outcome="terminated", reason="Fz", peak=30.0),
               _add(s, dmp_id, 0, success=False, t_end=2.5, kp=800, ko=8, policy_id=p2,
                    outcome="error", reason="cartesian_reflex", peak=60.0)]
    seeds = [{"checkpoint_id": p1, "train_seed": 1}, {"checkpoint_id": p2, "train_seed": 11}]
    sac_row = _row("SAC", sac, [0, 1, 2, 0], per_train_seed=seeds)
    results = {"peg": [], "strip": [_row("high", high, [0, 0, 1, 1])],
               "sac": {"evaluations": [sac_row]},
               "offset_sweep": [dict(sac_row)],  # the table's SAC row again: counted once
               "baselines": {STRIP: {"rows": [{"task": STRIP, "method": "old", "n_basis": 500,
                                               "offset_y": 0.0, "condition": "old|off0mm"}]}}}
    return {"db": db, "results": results, "high": high, "sac": sac, "p1": p1, "p2": p2}


def test_failures_per_trial(stored):
    with Store(stored["db"]) as s:
        conds = fa.failures_per_trial(s, stored["results"])
    high, sac, old = conds  # the offset sweep's copy of the SAC row is left out
    assert (high["group"], sac["group"], old["group"]) == ("Table I", "Table I",
                                                           "baselines' test rows")
    assert high["label"] == "adhesive-strip, high, 500 basis, 0 mm"
    assert high["n"] == 4 and [f["trial"] for f in high["failures"]] == [1, 2, 3]
    term, off, bare = high["failures"]
    assert term["cause"] == "terminated: Fz" and term["limit"] == "Fz deviation > 7 N"
    assert term["t_end"] == pytest.approx(4.0) and term["peak_force"] == pytest.approx(23.5)
    assert term["phase"] == pytest.approx(math.exp(-4.0 / TAU))
    assert off["cause"] == "finished: off strip" and off["limit"] is None
    # past the movement's end the phase is held at its end value
    assert off["phase"] == pytest.approx(math.exp(-DURATION / TAU))
    assert (off["demo_seed"], off["train_seed"], off["task_done"]) == (1, None, False)
    assert bare["t_end"] is bare["phase"] is bare["peak_force"] is None
    assert high["by_cause"] == {"terminated: Fz": 2, "finished: off strip": 1}
    # the median of the two end times stored (4 s and 9 s), the third has none
    assert high["failure_time"] == pytest.approx({"median": 6.5, "min": 4.0, "max": 9.0})
    assert [f["train_seed"] for f in sac["failures"]] == [1, 11]
    assert sac["failures"][1]["limit"] == "cartesian_reflex"
    assert sac["by_cause"] == {"terminated: Fz": 1, "error: cartesian_reflex": 1}
    assert sac["failure_time"] == pytest.approx({"median": 3.75, "min": 2.5, "max": 5.0})
    assert "episode_ids" in old["missing"] and "failures" not in old


def test_stiffness_in_contact(stored):
    with Store(stored["db"]) as s:
        st = fa.stiffness_in_contact(s, stored["results"])
    one, eleven = st["policies"]
    assert (one["policy_id"], one["train_seed"], eleven["train_seed"]) == (stored["p1"], 1, 11)
    assert one["episodes"] == {"successes": 2, "failures": 1}
    c = one["stats"]["successes"]["contact"]
    # two episodes of equal length pooled, 1000 and 1400 N/m in x: median 1200, 10-90 % the two
    assert c["p50"] == pytest.approx([1200, 1201, 1202, 20, 20, 20])
    assert c["p10"][:4] == pytest.approx([1000, 1001, 1002, 10])
    assert c["p90"][:4] == pytest.approx([1400, 1401, 1402, 30])
    # the evenly spaced cycles only: 6 s is 121 of them, 61 from cycle 3000 on in contact
    assert c["cycles"] == 2 * 61
    assert one["stats"]["successes"]["free"]["p50"] == pytest.approx([2000, 2001, 2002] + [20] * 3)
    assert one["stats"]["failures"]["contact"]["p50"][:4] == pytest.approx([500, 501, 502, 5])
    assert eleven["stats"]["successes"]["contact"] is None  # no success to count
    assert max(max(x["p90"]) for e in st["policies"] for o in e["stats"].values()
               for x in o.values() if x) < SENTINEL
    (ref,) = st["references"]  # the row without episode ids has nothing to count
    assert ref["label"] == "adhesive-strip, high, 500 basis" and ref["without_arrays"] == 1
    fixed = [2000, 2001, 2002, 40, 40, 40]
    assert ref["stats"]["failures"]["contact"]["p50"] == pytest.approx(fixed)
    assert ref["offsets"] == [0.0]


def test_reads_only_the_store(stored):
    """The same output twice and from a reopened store, and JSON as it is."""
    with Store(stored["db"]) as s:
        first = fa.failure_analysis(s, stored["results"])
        again = fa.failure_analysis(s, stored["results"])
    with Store(stored["db"]) as s:
        reopened = fa.failure_analysis(s, stored["results"])
    assert first == again == reopened
    assert json.loads(json.dumps(first)) == first
    assert first["contact_force"] == CONTACT_FORCE and first["every"] == DECIMATION


def test_section(stored):
    with Store(stored["db"]) as s:
        results = {"failure_analysis": fa.failure_analysis(s, stored["results"])}
    text = fa.section(results)
    assert text.startswith("### Where and why trials fail")
    assert "5 of the 8 trials of 2 conditions failed" in text
    assert "| Table I | adhesive-strip, high, 500 basis, 0 mm | 4 | 3 | terminated: Fz (2); " \
           "finished: off strip (1) | 6.50 [4.00-9.00] |" in text
    assert "not stored: episode_ids" in text
    assert "| 1 | - | 3 | terminated: Fz | Fz deviation > 7 N | no | not stored | not stored |" \
        in text
    assert "### Stiffness in contact" in text and "1,200 [1,000-1,400]" in text
    assert "| stored without arrays | 1 |" in text
    assert "| failures | 1 | 51 / 50 | 500; 501; 502 | 2,000; 2,001; 2,002 | 5; 5; 5 |" in text
    # the first FIRST_FAILURES of a condition only
    many = {**results["failure_analysis"], "first_failures": 1}
    assert "3 of 4, the first 1" in fa.section({"failure_analysis": many})
    assert "No failure analysis in these results" in fa.section({})


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    """A real peg-in-hole trial, stored compact and at full rate: the demonstration's first 8 s,
    whose first contact is at 5.5 s."""
    return stored_schedule_episode(tmp_path_factory.mktemp("real") / "cs.db", 8.0, 10)


def test_a_real_episode_compact_and_full_rate(real):
    """Both copies of one trial give the same stiffness in contact: the evenly spaced cycles are
    the same rows whether the episode is compact or at full rate."""
    rows = [{"task": "peg-in-hole", "method": m, "condition": m, "n_basis": 30, "offset_y": 0.0,
             "episode_ids": [i]} for m, i in (("compact", real["episode"]),
                                              ("full rate", real["real"]))]
    with Store(real["db"]) as s:
        st = fa.stiffness_in_contact(s, {"baselines": {"peg-in-hole": {"rows": rows}}})
    compact, full = (e["stats"] for e in st["references"])
    assert compact == full
    outcome = "successes" if real["result"].success else "failures"
    assert compact[outcome]["contact"] is not None  # the trial reaches contact
