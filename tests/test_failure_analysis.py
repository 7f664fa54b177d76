"""The failure analysis of the stored episodes (experiments/failure_analysis.py): failures per
trial and the stiffness in force in contact per policy, against numbers worked out by hand from
synthetic episodes stored through the Store API; the rows it analyses are the report's failure
table's; each episode is read once; the time-weighted percentiles against the samples repeated
by their weights; a real trial's compact and full-rate copies agree and its phase is its DMP's;
the report section from the results alone, with what an older results file lacks."""

from __future__ import annotations

import json
import math
from collections import Counter

import numpy as np
import pytest

from recordings import stored_schedule_episode

from contact_skills.core.demonstration import Demonstration
from contact_skills.dmp.basis import phase
from contact_skills.experiments import failure_analysis as fa
from contact_skills.experiments.comparisons import peg_sac_rows
from contact_skills.storage.persistence import CONTACT_FORCE, DECIMATION
from contact_skills.storage.store import Store

STRIP = "adhesive-strip"
TAU, ALPHA_Z, DURATION = 10.0, 1.0, 8.0  # the synthetic DMP's phase: z = exp(-t / 10) to 8 s
WINDOW = 100  # the synthetic episodes' last cycles, kept at full rate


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
         free_kp: float = 2000.0, window_kp: float | None = None, arrays: bool = True) -> int:
    """A compact-looking episode of ``t_end`` s: every 50th cycle and the last :data:`WINDOW`
    at full rate; in contact (|F| = 5 N) from ``contact_from`` of the way on, K = (kp, kp + 1,
    kp + 2, ko, ko, ko) there and ``free_kp`` (and 20) before; the full-rate cycles off the
    50-cycle grid carry ``window_kp`` in K^p x if given; the last cycle's |F| is ``peak``."""
    n = round(t_end * 1e3) + 1
    cycles = np.union1d(np.arange(0, n, DECIMATION), np.arange(n - WINDOW, n))
    touching = cycles >= contact_from * (n - 1)
    K = np.where(touching[:, None], [kp, kp + 1, kp + 2, ko, ko, ko],
                 [free_kp, free_kp + 1, free_kp + 2, 20.0, 20.0, 20.0])
    if window_kp is not None:
        K[cycles % DECIMATION != 0, 0] = window_kp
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


def _row(method: str, ids: list[int], demo_seeds: list[int], *, offset: float = 0.0,
         dmp_id: int | None = None, condition: str | None = None, n_basis: int = 500,
         **extra) -> dict:
    """A pooled row: one demonstration block per episode, naming its DMP if ``dmp_id``."""
    per_demo = [{"demo_seed": d, "episode_ids": [i],
                 **({} if dmp_id is None else {"dmp_id": dmp_id})}
                for d, i in zip(demo_seeds, ids, strict=True)]
    return {"task": STRIP, "method": method, "n_basis": n_basis, "offset_y": offset,
            "condition": condition or f"{method}|off{1e3 * offset:g}mm", "episode_ids": ids,
            "trial_successes": [], "per_demo": per_demo, **extra}


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """A store with a fixed-stiffness row (a success, an F_z termination at 4 s, a finish off the
    strip at 9 s, a failure stored without arrays), a SAC row of two policies (training seeds 1
    and 11, asking every 100 and 50 cycles), the offset sweep's low stiffness at 2 mm (a success
    and an F_z termination at 3 s) and the automatic basis count's row (a success), and the
    results that name them."""
    db = tmp_path_factory.mktemp("fa") / "cs.db"
    with Store(db) as s:
        dmp_id = s.add_dmp(_DMP(), s.add_demonstration(_demo()))
        runs = [s.add_training_run(task=STRIP, dmp_id=dmp_id,
                                   config={"env": {"policy_period": p}}) for p in (100, 50)]
        p1, p2 = s.add_checkpoint(runs[0], 100, "a.zip"), s.add_checkpoint(runs[1], 200, "b.zip")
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
                    outcome="error", reason="cartesian_reflex", peak=60.0, window_kp=1800)]
        low = [_add(s, dmp_id, 0, success=True, t_end=6.0, kp=300, ko=10, free_kp=300),
               _add(s, dmp_id, 1, success=False, t_end=3.0, kp=300, ko=10, free_kp=300,
                    outcome="terminated", reason="Fz", peak=12.0)]
        auto = [_add(s, dmp_id, 0, success=True, t_end=6.0, kp=2000, ko=40)]
    seeds = [{"checkpoint_id": p1, "train_seed": 1}, {"checkpoint_id": p2, "train_seed": 11}]
    sac_row = _row("SAC", sac, [0, 1, 2, 0], dmp_id=dmp_id, per_train_seed=seeds)
    low_row = _row("low", low, [0, 1], offset=0.002, dmp_id=dmp_id)
    results = {"peg": [], "strip": [_row("high", high, [0, 0, 1, 1])],
               "sac": {"evaluations": [sac_row]},
               # the table's SAC row again (counted once) and a fixed row of its own
               "offset_sweep": [dict(sac_row), low_row],
               "auto_basis": {"result": _row("high", auto, [0], n_basis=200,
                                             condition="high|auto")},
               "baselines": {STRIP: {"rows": [{"task": STRIP, "method": "old", "n_basis": 500,
                                               "offset_y": 0.0, "condition": "old|off0mm"}]}}}
    return {"db": db, "results": results, "high": high, "sac": sac, "low": low, "auto": auto,
            "p1": p1, "p2": p2, "dmp_id": dmp_id}


def test_failures_per_trial(stored):
    with Store(stored["db"]) as s:
        conds = fa.failures_per_trial(s, stored["results"])
    high, sac, low, auto, old = conds  # the offset sweep's copy of the SAC row is left out
    assert [c["group"] for c in conds] == ["Table I", "Table I", "offset sweep",
                                           "automatic basis count", "baselines' test rows"]
    assert high["label"] == "adhesive-strip, high, 500 basis, 0 mm"
    assert high["n"] == 4 and [f["trial"] for f in high["failures"]] == [1, 2, 3]
    term, off, bare = high["failures"]
    assert term["cause"] == "terminated: Fz" and term["limit"] == "Fz deviation > 7 N"
    assert term["t_end"] == pytest.approx(4.0) and term["peak_force"] == pytest.approx(23.5)
    assert term["phase"] == pytest.approx(math.exp(-4.0 / TAU))
    assert off["cause"] == "finished: off strip" and off["limit"] is None
    # the defence only (a real reference ends with the movement): held at its end value past it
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
    # the fixed stiffness at the sweep's other offset, and the automatic count's row
    assert low["label"] == "adhesive-strip, low, 500 basis, 2 mm" and low["n"] == 2
    assert [f["episode_id"] for f in low["failures"]] == stored["low"][1:]
    assert low["failure_time"] == pytest.approx({"median": 3.0, "min": 3.0, "max": 3.0})
    assert auto["n"] == 1 and auto["failures"] == [] and auto["failure_time"] is None
    assert "episode_ids" in old["missing"] and "failures" not in old


def test_stiffness_in_contact(stored):
    with Store(stored["db"]) as s:
        st = fa.stiffness_in_contact(s, stored["results"])
    one, eleven = st["policies"]
    assert (one["policy_id"], one["train_seed"], eleven["train_seed"]) == (stored["p1"], 1, 11)
    assert (one["policy_period"], eleven["policy_period"]) == (100, 50)
    assert one["episodes"] == {"successes": 2, "failures": 1}
    c = one["stats"]["successes"]["contact"]
    # two 6 s episodes (6,001 cycles), in contact from cycle 3,000: 3,001 cycles each, at
    # 1000 and 1400 N/m in x: half the time each, median 1200, 10-90 % the two; stored, the 61
    # grid cycles from 3,000 on and the window's cycles off the grid
    assert c["cycles"] == 2 * 3001 and c["stored"] == 2 * (61 + WINDOW - 2)
    assert c["p50"] == pytest.approx([1200, 1201, 1202, 20, 20, 20])
    assert c["p10"][:4] == pytest.approx([1000, 1001, 1002, 10])
    assert c["p90"][:4] == pytest.approx([1400, 1401, 1402, 30])
    free = one["stats"]["successes"]["free"]
    assert free["cycles"] == 2 * 3000
    assert free["p50"] == pytest.approx([2000, 2001, 2002] + [20] * 3)
    assert one["stats"]["failures"]["contact"]["p50"][:4] == pytest.approx([500, 501, 502, 5])
    assert eleven["stats"]["successes"]["contact"] is None  # no success to count
    # 2.5 s, in contact from cycle 1,250: 1,251 cycles, of which the 98 full-rate ones off the
    # grid at 1800 N/m (8 % of the time, though most of the stored cycles) and 1,153 at 800
    e = eleven["stats"]["failures"]["contact"]
    assert (e["cycles"], e["stored"]) == (1251, 26 + 98)
    assert [e[p][0] for p in ("p10", "p50", "p90")] == pytest.approx([800] * 3)
    high, low, auto = st["references"]  # the row without episode ids has nothing to count
    assert high["label"] == "adhesive-strip, high, 500 basis" and high["without_arrays"] == 1
    fixed = [2000, 2001, 2002, 40, 40, 40]
    assert high["stats"]["failures"]["contact"]["p50"] == pytest.approx(fixed)
    assert high["offsets"] == [0.0]
    assert (low["label"], low["offsets"]) == ("adhesive-strip, low, 500 basis", [0.002])
    assert low["episodes"] == {"successes": 1, "failures": 1}
    assert auto["label"] == "adhesive-strip, high, 200 basis"


def test_weighted_percentiles_are_the_repeated_samples():
    """Against ``np.percentile`` of each row repeated by its integer weight, with ties, weights
    of zero and one, and the extreme percentiles."""
    rng = np.random.default_rng(0)
    q = [0.0, 10.0, 25.0, 50.0, 77.7, 90.0, 100.0]
    for n in (1, 2, 3, 8, 60):
        v = np.column_stack([rng.integers(0, 4, n), rng.normal(size=n), np.full(n, 7.0)])
        w = rng.integers(0, 60, n)
        w[rng.integers(n)] += 1
        expected = np.percentile(np.repeat(v, w, axis=0), q, axis=0)
        assert fa.weighted_percentiles(v, w, q) == pytest.approx(expected, abs=1e-12)
        ones = np.ones(n)
        assert fa.weighted_percentiles(v, ones, q) == pytest.approx(np.percentile(v, q, axis=0))
    with pytest.raises(ValueError, match="positive weight"):
        fa.weighted_percentiles(np.zeros((2, 1)), [0, 0], q)


def test_the_rows_are_the_report_failure_table(stored):
    """The rows analysed, less the baselines', are the conditions of the report's "Failures per
    condition" table, for results shaped as ``reproduce``'s: the peg SAC rows through
    :func:`~contact_skills.experiments.comparisons.peg_sac_rows`, every sweep row, the
    automatic count's row; a row within an earlier one of its condition counted once."""
    from contact_skills.experiments.report import _failures

    def row(task, method, off, ids, n_basis=500, condition=None):
        return {"task": task, "method": method, "offset_y": off, "n_basis": n_basis,
                "episode_ids": ids, "condition": condition or f"{task}|{method}|{off}|{n_basis}",
                "dmp_id": 1, "policy_id": None, "n": len(ids), "success_rate": 1.0,
                "failures": {}}

    peg = [row("peg-in-hole", "fixed", 0.0, [i, i + 1], n_basis=n)
           for i, n in ((1, 30), (3, 300))]
    strip = [row(STRIP, m, o, [10 + i]) for i, (m, o) in
             enumerate((m, o) for o in (0.0, 0.001) for m in ("low", "high"))]
    sac = [row(STRIP, "SAC", o, [20 + i]) for i, o in enumerate((0.0, 0.001))]
    sweep = [*(dict(r) for r in strip + sac), row(STRIP, "low", 0.002, [30]),
             row(STRIP, "high", 0.003, [31]), row(STRIP, "SAC", 0.002, [32])]
    results = {"peg": peg, "strip": strip,
               "sac": {"evaluations": sac,
                       "peg": {"evaluations": [row("peg-in-hole", "SAC", 0.0, [40])],
                               "variant_rows": [row("peg-in-hole", "SAC v", 0.0, [41])]}},
               "offset_sweep": sweep,
               # the automatic count reusing the table's 30-basis condition on one demonstration
               "auto_basis": {"result": {**peg[0], "episode_ids": [1]}},
               "baselines": {STRIP: {"rows": [row(STRIP, "old", 0.0, [50])]}}}
    rows = fa.analysed_rows(results)
    assert all(any(r is mine for _, mine in rows) for r in peg_sac_rows(results))
    ours = sorted((r["task"], f"{r['n_basis']:,}", r["method"], f"{1e3 * r['offset_y']:g} mm")
                  for group, r in rows if group != "baselines' test rows")
    table = [line.split(" | ") for line in _failures(results).splitlines()[2:]]
    assert ours == sorted((t[0].lstrip("| "), t[1], t[2], t[3]) for t in table)
    assert Counter(g for g, _ in rows) == {"Table I": 8, "SAC evaluations": 2,
                                           "offset sweep": 3, "baselines' test rows": 1}


def test_a_sac_study_analyses_its_fixed_rows(stored):
    """A SAC study's results (``sac``, ``offset_sweep``, ``baselines``; no Table I): its SAC
    evaluations are their own group and the sweep's fixed rows are the references."""
    r = stored["results"]
    results = {"sac": r["sac"], "offset_sweep": [dict(r["strip"][0]), *r["offset_sweep"]],
               "baselines": {}}
    with Store(stored["db"]) as s:
        out = fa.failure_analysis(s, results)
    assert [(c["group"], c["method"]) for c in out["conditions"]] == [
        ("SAC evaluations", "SAC"), ("offset sweep", "high"), ("offset sweep", "low")]
    assert [e["label"] for e in out["stiffness"]["references"]] == [
        "adhesive-strip, high, 500 basis", "adhesive-strip, low, 500 basis"]
    assert "No fixed or scheduled row was evaluated." not in fa.section(
        {"failure_analysis": out})


class _Counting:
    """A store that counts what is read of it."""

    def __init__(self, store: Store) -> None:
        self.store, self.with_arrays, self.without, self.listings = store, Counter(), 0, 0

    def get_episode(self, i, *, with_arrays=True):
        if with_arrays:
            self.with_arrays[i] += 1
        else:
            self.without += 1
        return self.store.get_episode(i, with_arrays=with_arrays)

    def list_episodes(self, **where):
        self.listings += 1
        return self.store.list_episodes(**where)

    def __getattr__(self, name):
        return getattr(self.store, name)


def test_each_episode_is_read_once(stored):
    """Both parts from one read of each episode's arrays; the policies and outcomes from the
    store's listing, not from the episodes."""
    with Store(stored["db"]) as s:
        counting = _Counting(s)
        fa.failure_analysis(counting, stored["results"])
        alone = _Counting(s)
        fa.failures_per_trial(alone, stored["results"])
        every = {i for k in ("high", "sac", "low", "auto") for i in stored[k]}
        failed = {i for i in every if not s.get_episode(i, with_arrays=False).success}
    assert counting.with_arrays == dict.fromkeys(every, 1) and counting.without == 0
    assert counting.listings == 2  # the SAC and low rows name their DMP, the others their task
    assert alone.with_arrays == dict.fromkeys(failed, 1) and alone.without == 0


def test_reads_only_the_store(stored):
    """The same output twice and from a reopened store, JSON as it is, and nothing written."""
    with Store(stored["db"]) as s:
        counts = s.counts()
        first = fa.failure_analysis(s, stored["results"])
        again = fa.failure_analysis(s, stored["results"])
        assert s.counts() == counts
    with Store(stored["db"]) as s:
        reopened = fa.failure_analysis(s, stored["results"])
        assert s.counts() == counts
    assert first == again == reopened
    assert json.loads(json.dumps(first)) == first
    assert first["contact_force"] == CONTACT_FORCE and first["every"] == DECIMATION
    assert first["weighting"] == fa.WEIGHTING


def test_section(stored):
    with Store(stored["db"]) as s:
        results = {"failure_analysis": fa.failure_analysis(s, stored["results"])}
    text = fa.section(results)
    assert text.startswith("### Where and why trials fail")
    assert "6 of the 11 trials of 4 conditions failed" in text
    assert "| Table I | adhesive-strip, high, 500 basis, 0 mm | 4 | 3 | terminated: Fz (2); " \
           "finished: off strip (1) | 6.50 [4.00-9.00] |" in text
    assert "| offset sweep | adhesive-strip, low, 500 basis, 2 mm | 2 | 1 |" in text
    assert "not stored: episode_ids" in text
    assert "| 1 | - | 3 | terminated: Fz | Fz deviation > 7 N | no | not stored | not stored |" \
        in text
    assert "### Stiffness in contact" in text and "1,200 [1,000-1,400]" in text
    assert "after the gain rate limiter" in text and "request itself is not stored" in text
    assert "commanded" not in text
    assert "| stored without arrays | 1 |" in text
    assert ("| failures | 1 | 2,501 / 2,500 | 500; 501; 502 | 2,000; 2,001; 2,002 | 5; 5; 5 |"
            in text)
    # where the stored cycles fall in each policy's step, and the bias beyond the paper's rate
    assert "1 policy asking every 50 cycles (20 Hz): cycle 0 of each of its steps" in text
    assert "1 policy asking every 100 cycles (10 Hz): cycles 0, 50 of each of its steps" in text
    assert "At a period other than 100 cycles" in text
    # the first FIRST_FAILURES of a condition only
    many = {**results["failure_analysis"], "first_failures": 1}
    assert "3 of 4, the first 1" in fa.section({"failure_analysis": many})
    assert "No failure analysis in these results" in fa.section({})


def test_the_period_note():
    note = fa._period_note([{"policy_period": 100}] * 2, DECIMATION)
    assert "2 policies asking every 100 cycles (10 Hz): cycles 0, 50" in note
    assert "period other than" not in note
    note = fa._period_note([{"policy_period": 20}, {"policy_period": 200}, {}], DECIMATION)
    assert "every 20 cycles (50 Hz): cycles 0, 10 of" in note
    assert "every 200 cycles (5 Hz): cycles 0, 50, 100, 150 of" in note
    assert "1 policy whose period the store does not give" in note
    assert "period other than 100 cycles" in note


def test_an_older_results_file():
    """Results counted over the decimated cycles alone say so."""
    old = {"contact_force": 1.0, "every": 50, "quantiles": [10.0, 50.0, 90.0],
           "conditions": [], "stiffness": {"policies": [], "references": []}}
    text = fa.section({"failure_analysis": old})
    assert "over every 50th cycle" in text and "predate" in text


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    """A real peg-in-hole trial, stored compact and at full rate: the demonstration's first 8 s,
    whose first contact is at 5.5 s."""
    return stored_schedule_episode(tmp_path_factory.mktemp("real") / "cs.db", 8.0, 10)


def test_a_real_episode_compact_and_full_rate(real):
    """Both copies of one trial describe the same time: the same cycles in contact and free to
    within the spacing of the compact one's stored cycles, and about the same stiffness."""
    rows = [{"task": "peg-in-hole", "method": m, "condition": m, "n_basis": 30, "offset_y": 0.0,
             "episode_ids": [i]} for m, i in (("compact", real["episode"]),
                                              ("full rate", real["real"]))]
    with Store(real["db"]) as s:
        st = fa.stiffness_in_contact(s, {"baselines": {"peg-in-hole": {"rows": rows}}})
        n = s.get_episode(real["real"], with_arrays=False).n_cycles
    compact, full = (e["stats"] for e in st["references"])
    outcome = "successes" if real["result"].success else "failures"
    c, f = compact[outcome], full[outcome]
    assert c["contact"] is not None  # the trial reaches contact
    assert c["contact"]["cycles"] + c["free"]["cycles"] == n == f["contact"]["cycles"] \
        + f["free"]["cycles"]
    assert c["contact"]["cycles"] == pytest.approx(f["contact"]["cycles"], abs=2 * DECIMATION)
    assert c["contact"]["stored"] < f["contact"]["stored"]
    # (this trial stays at one stiffness throughout, so here the percentiles agree exactly)
    for state in fa._STATES:
        for p in ("p10", "p50", "p90"):
            assert c[state][p] == pytest.approx(f[state][p], rel=0.05)


def test_a_real_episode_phase_is_its_dmp(real):
    """A real trial ends within its DMP's movement (the defence never engages), and the phase
    at its end is the stored DMP's at its last cycle."""
    with Store(real["db"]) as s:
        ep = s.get_episode(real["episode"])
        dmp = s.get_dmp(ep.dmp_id)
        got = fa._failure(fa._Reads(s, []), ep)
    ref = dmp.rollout(dt=1e-3)
    assert ref.t[-1] == pytest.approx(dmp.duration)
    last = ep.n_cycles - 1
    # the stored time is float32: up to its rounding (about 1e-7 s) past the duration
    assert got["t_end"] == pytest.approx(ref.t[last], rel=1e-6)
    assert got["t_end"] <= dmp.duration * (1 + 1e-6)
    z = phase(ref.t, dmp.tau, dmp.alpha_z)[last]
    assert got["phase"] == pytest.approx(z, rel=1e-6)
