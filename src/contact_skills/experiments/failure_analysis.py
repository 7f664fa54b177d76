"""Where and why trials fail, and what stiffness is in force in contact: two report sections
computed from the stored episodes, never written by hand.

:func:`failure_analysis` is the stage of
:func:`~contact_skills.experiments.reproduction.reproduce` (and of the SAC studies) that fills
``results["failure_analysis"]`` once the evaluation stages have run. It reads only the store,
through the rows' ``episode_ids`` (:func:`~contact_skills.experiments.rows.aggregate`), so a
resumed ``reproduce`` on a finished store makes it again without running a trial. Two parts:

- :func:`failures_per_trial`: per condition (every row of :func:`analysed_rows`: the rows of the
  report's "Failures per condition" table and the baselines' test rows), every trial that did
  not succeed (its demonstration and training seed, trial, outcome, the stored cause, the time
  it ended, the DMP's phase then, the peak contact force, and for a termination the limit that
  fired), and per condition the counts by cause and the spread of the failure times;
- :func:`stiffness_in_contact`: per SAC policy (each training seed's evaluated checkpoint), and
  per fixed or scheduled row for reference, the stiffness ``K^p`` and ``K^o`` in force per axis
  (the stored ``K``: what the gain rate limiter let through, cycle by cycle; the policy's request
  itself is not stored) in contact and in free motion
  (:data:`~contact_skills.storage.persistence.CONTACT_FORCE`), median and 10-90 % range, for
  successes and failures apart.

Each analysed episode is read once: its policy and outcome from the store's episode listing (no
arrays), its arrays once for both parts (:class:`_Reads`). :func:`section` renders both from
the results alone (what an older results file lacks, it says is missing), so :mod:`.report`
writes it without the store.

What a stored episode holds decides what can be said: a compact episode
(:func:`~contact_skills.storage.persistence.compact_cycles`) keeps every
:data:`~contact_skills.storage.persistence.DECIMATION`-th cycle plus full-rate windows around the
first contact and before the end. The end time is its last cycle (always kept). The peak force
is over the kept cycles, so a spike between two kept cycles away from those windows is missed.
The stiffness statistics weight each kept cycle by the cycles it stands for, the spacing to the
next kept one (:func:`weighted_percentiles`), so the full-rate windows count for their length
and no more, and a compact and a full-rate copy of one trial describe the same time. Between the
windows the kept cycles fall at fixed points of a policy's step, ``P / gcd(P, DECIMATION)`` of
them for a policy asking every ``P`` cycles (2 at the default 100, 1 at 50, 2 at 20, 4 at 200):
the ``K`` there stands for the whole spacing, so a ramp of the rate limiter between two kept
cycles counts at its start's value; the section says so per policy period
(:func:`_period_note`), and a full-rate episode counts every cycle. The DMP's phase is not
stored per cycle; it follows from the end time and the stored DMP's ``tau``, ``alpha_z`` and
duration (eq. 13). A trial's reference ends with the movement, so its end time never exceeds the
duration; the phase is held at its end value past it only as a defence for a record that would.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from contact_skills.control.gains import PAPER_LIMITS
from contact_skills.dmp.basis import phase
from contact_skills.experiments.comparisons import peg_sac_rows
from contact_skills.runtime.episode import failure_label
from contact_skills.runtime.execution import STATE_ELEMENTS
from contact_skills.storage.persistence import CONTACT_FORCE, DECIMATION
from contact_skills.storage.store import NotFoundError

if TYPE_CHECKING:
    from contact_skills.storage.store import Store, StoredEpisode

__all__ = ["FIRST_FAILURES", "QUANTILES", "WEIGHTING", "analysed_rows", "cycle_weights",
           "failure_analysis", "failures_per_trial", "section", "stiffness_in_contact",
           "weighted_percentiles"]

FIRST_FAILURES = 10
"""Failing trials the report lists per condition (the first in the row's trial order);
``results.json`` keeps every one. Ten show whether a condition fails one way or several while a
report of some seventy conditions stays readable."""

QUANTILES = (10.0, 50.0, 90.0)
"""Percentiles of a stiffness distribution: the median and the 10-90 % range (the central 80 %
of the time: the level a policy holds, without its brief excursions)."""

WEIGHTING = "time"
"""How the stiffness statistics count a stored cycle: by the cycles it stands for (the spacing
to the next stored one). Results without it were counted over every :data:`DECIMATION`-th cycle
alone."""

DEFAULT_PERIOD = 100
"""The paper's SAC policy period (cycles, 10 Hz;
:data:`~contact_skills.rl.env.DEFAULT_POLICY_PERIOD`), whose phases the section names as the
reference case."""

_GROUPS = ("Table I", "SAC evaluations", "offset sweep", "automatic basis count",
           "baselines' test rows")
_UNITS = ((1e3, "mm"),) * 3 + ((1.0, "rad"),) + ((1.0, "N"),) * 3 + ((1.0, "Nm"),) * 3
"""(scale, unit) of each state element's threshold as the report gives it, in
:data:`~contact_skills.runtime.execution.STATE_ELEMENTS` order."""
_OUTCOMES = (("successes", True), ("failures", False))
_STATES = ("contact", "free")


def analysed_rows(results: Mapping[str, Any]) -> list[tuple[str, Mapping[str, Any]]]:
    """The rows the analysis covers, each once, with its group (:data:`_GROUPS`): the rows of
    the report's "Failures per condition" table (Table I's: the peg's basis counts, the strip's
    fixed stiffnesses and SAC at 0 and 1 mm; SAC and its variants on the peg
    (:func:`~contact_skills.experiments.comparisons.peg_sac_rows`); every row of the offset
    sweep, the paper's stiffnesses and SAC at each offset; the automatic basis count's row),
    then the baselines' test rows. Without Table I (a SAC study's results) SAC's evaluations
    are their own group. A row is left out when its episodes are among those of an earlier row
    of the same task and condition (the offset sweep reuses Table I's conditions, the automatic
    count one of the table's), or, without ``episode_ids``, when an earlier row has its task
    and condition."""
    sac = results.get("sac") or {}
    auto = (results.get("auto_basis") or {}).get("result")
    table = [*(results.get("peg") or ()), *(results.get("strip") or ())]
    evaluations = list(sac.get("evaluations", ()))
    groups = ((_GROUPS[0], table + (evaluations if table else [])),
              (_GROUPS[1], ([] if table else evaluations) + (peg_sac_rows(results) if sac
                                                             else [])),
              (_GROUPS[2], list(results.get("offset_sweep") or ())),
              (_GROUPS[3], [auto] if auto else []),
              (_GROUPS[4], [r for b in (results.get("baselines") or {}).values()
                            for r in b.get("rows", ())]))
    seen: dict[tuple[Any, Any], list[frozenset[int] | None]] = {}
    out = []
    for group, rows in groups:
        for r in rows:
            ids = r.get("episode_ids")
            mine = None if ids is None else frozenset(int(i) for i in ids)
            earlier = seen.setdefault((r.get("task"), r.get("condition")), [])
            if any(mine is None or (e is not None and mine <= e) for e in earlier):
                continue
            earlier.append(mine)
            out.append((group, r))
    return out


def row_label(row: Mapping[str, Any]) -> str:
    """``"adhesive-strip, SAC, 500 basis, 1 mm"``: a row's task, method, DMP basis count and
    offset."""
    return (f"{row.get('task', '?')}, {row.get('method', '?')}, {row.get('n_basis', 0):,} basis,"
            f" {1e3 * row.get('offset_y', 0.0):g} mm")


def failure_analysis(store: Store, results: Mapping[str, Any]) -> dict[str, Any]:
    """The stage: ``results["failure_analysis"]``, JSON-ready, from the store and the rows'
    episode ids alone: the rules it used, :func:`failures_per_trial` and
    :func:`stiffness_in_contact`, with each episode's arrays read once for both."""
    reads = _Reads(store, analysed_rows(results))
    stiffness = stiffness_in_contact(store, results, reads=reads)  # caches every failure
    return {"contact_force": CONTACT_FORCE, "every": DECIMATION, "weighting": WEIGHTING,
            "quantiles": list(QUANTILES), "first_failures": FIRST_FAILURES,
            "conditions": failures_per_trial(store, results, reads=reads),
            "stiffness": stiffness}


class _Reads:
    """What the analysis reads of the store, each once: the analysed rows, every analysed
    episode's policy and success (:func:`_heads`, no arrays), and per episode read with its
    arrays (:meth:`episode`) its :func:`_failure` if it failed, so the second part to need it
    does not read it again; with each DMP's phase parameters, each task's termination
    thresholds and each policy's period."""

    def __init__(self, store: Store, rows: list[tuple[str, Mapping[str, Any]]]) -> None:
        self.store, self.rows = store, rows
        self.heads = _heads(store, rows)
        self.failed: dict[int, dict[str, Any]] = {}
        self.phases: dict[int, dict[str, Any]] = {}
        self.rules: dict[str, NDArray[np.float64]] = {}
        self.periods: dict[int, int | None] = {}

    def episode(self, i: int) -> StoredEpisode:
        """Episode ``i`` with its arrays, its failure kept."""
        ep = self.store.get_episode(i)
        if not ep.success:
            self.failed[i] = _failure(self, ep)
        return ep

    def failure(self, i: int) -> dict[str, Any]:
        if i not in self.failed:
            self.episode(i)
        return self.failed[i]

    def period(self, policy: int) -> int | None:
        """The policy's period in cycles, from its training run's stored environment; ``None``
        where the store does not say."""
        if policy not in self.periods:
            try:
                run = self.store.get_training_run(self.store.get_checkpoint(policy)["run_id"])
                value = (run.get("config") or {}).get("env", {}).get("policy_period")
            except NotFoundError:
                value = None
            self.periods[policy] = None if value is None else int(value)
        return self.periods[policy]


def _heads(store: Store, rows: Iterable[tuple[str, Mapping[str, Any]]]
           ) -> dict[int, tuple[int | None, bool]]:
    """Episode id -> (policy id, success) for every episode the rows name, from the store's
    listing (:meth:`~contact_skills.storage.store.Store.list_episodes`, no arrays): one listing
    per DMP of the rows' demonstration blocks (``per_demo``), else of the row's DMP, else of its
    task, so what is listed at once is one DMP's episodes. An id none of them lists (a row
    naming another DMP's episodes) is read alone; one the store lacks is a
    :class:`~contact_skills.storage.store.NotFoundError`."""
    wanted: dict[tuple[str, Any], set[int]] = {}
    for _, row in rows:
        ids = {int(i) for i in row.get("episode_ids") or ()}
        for d in row.get("per_demo", ()):
            block = ids & {int(i) for i in d.get("episode_ids", ())}
            if block and d.get("dmp_id") is not None:
                wanted.setdefault(("dmp_id", d["dmp_id"]), set()).update(block)
                ids -= block
        if ids:
            key = (("dmp_id", row["dmp_id"]) if row.get("dmp_id") is not None
                   else ("task", row.get("task")))
            wanted.setdefault(key, set()).update(ids)
    heads: dict[int, tuple[int | None, bool]] = {}
    for (column, value), ids in wanted.items():
        heads.update({e["id"]: (e["policy_id"], e["success"])
                      for e in store.list_episodes(**{column: value}) if e["id"] in ids})
    for i in sorted(set().union(*wanted.values()) - heads.keys()):
        ep = store.get_episode(i, with_arrays=False)
        heads[i] = (ep.policy_id, ep.success)
    return heads


# --- failures per trial ------------------------------------------------------------------------


def failures_per_trial(store: Store, results: Mapping[str, Any], *,
                       reads: _Reads | None = None) -> list[dict[str, Any]]:
    """Per row of :func:`analysed_rows`: its label and group, ``n`` (its trials), ``failures``
    (every trial that did not succeed, in the row's trial order: :func:`_failure`), ``by_cause``
    (cause -> count, most common first) and ``failure_time`` (median, min, max of the end times,
    s; ``None`` without a failure with arrays). A row without ``episode_ids`` says so in
    ``missing``. Only the failed episodes are read with their arrays (none again that
    ``reads`` already read)."""
    reads = _Reads(store, analysed_rows(results)) if reads is None else reads
    out = []
    for group, row in reads.rows:
        entry: dict[str, Any] = {"group": group, "label": row_label(row),
                                 "task": row.get("task"), "method": row.get("method"),
                                 "n_basis": row.get("n_basis"), "offset_y": row.get("offset_y")}
        ids = row.get("episode_ids")
        if ids is None:
            out.append({**entry, "missing": "episode_ids (results written before rows kept "
                                            "them)"})
            continue
        demo_of = {int(i): d["demo_seed"] for d in row.get("per_demo", ())
                   for i in d.get("episode_ids", ())}
        seed_of = {s["checkpoint_id"]: s["train_seed"] for s in row.get("per_train_seed", ())}
        failures = [{"demo_seed": demo_of.get(i), "train_seed": seed_of.get(reads.heads[i][0]),
                     **reads.failure(i)}
                    for i in map(int, ids) if not reads.heads[i][1]]
        times = [f["t_end"] for f in failures if f["t_end"] is not None]
        causes = Counter(f["cause"] for f in failures)
        out.append({**entry, "n": len(ids), "failures": failures,
                    "by_cause": dict(causes.most_common()),
                    "failure_time": None if not times else {
                        "median": float(np.median(times)), "min": float(min(times)),
                        "max": float(max(times))}})
    return out


def _failure(reads: _Reads, ep: StoredEpisode) -> dict[str, Any]:
    """One failed trial: ``episode_id``, ``trial``, ``policy_id``, ``outcome``, ``reason`` (as
    stored), ``cause`` (:func:`~contact_skills.runtime.episode.failure_label`, the task's verdict
    for a finished one), ``limit`` (a termination's element and threshold, a robot error's name,
    else ``None``), ``task_done``, ``t_end`` (s), ``phase`` (the DMP's ``z`` then) and
    ``peak_force`` (the largest ``|F|`` of the kept cycles, N); the last three ``None`` for an
    episode stored without arrays."""
    verdict = ep.metadata.get("verdict")
    t_end = z = peak = None
    if "t" in ep.arrays and len(ep.arrays["t"]):
        t_end = float(ep.arrays["t"][-1])
        peak = float(np.linalg.norm(ep.arrays["wrench"][:, :3], axis=1).max())
        if ep.dmp_id not in reads.phases:
            reads.phases[ep.dmp_id] = reads.store.dmp_info(ep.dmp_id)["params"]
        z = _phase_at(t_end, reads.phases[ep.dmp_id])
    return {"episode_id": ep.id, "trial": ep.trial, "policy_id": ep.policy_id,
            "outcome": ep.outcome, "reason": ep.reason,
            "cause": failure_label(ep.outcome, ep.reason or None, False, verdict),
            "limit": _limit(ep, reads.rules),
            "task_done": ep.metadata.get("info", {}).get("task_done"),
            "t_end": t_end, "phase": z, "peak_force": peak}


def _phase_at(t: float, params: Mapping[str, Any]) -> float | None:
    """The DMP's phase ``z`` at time ``t`` (eq. 13); ``None`` for a DMP stored without ``tau``,
    ``alpha_z`` or ``duration``. A trial's reference ends with the movement (the rollout without
    ``settle``), so ``t`` is at most the duration; past it the phase is held at its end value,
    as :meth:`~contact_skills.dmp.contact.ContactDMP.rollout` holds it when it settles, only so
    that a record running longer gets the phase its reference had."""
    if not all(k in params for k in ("tau", "alpha_z", "duration")):
        return None
    at = np.array([min(t, float(params["duration"]))])
    return float(phase(at, float(params["tau"]), float(params["alpha_z"]))[0])


def _limit(ep: StoredEpisode, rules: dict[str, NDArray[np.float64]]) -> str | None:
    """The limit that ended the episode: for a termination its state element and the task's
    ``e_term`` for it (``"Fz deviation > 7 N"``; the rows analysed run on their task's own
    rule), for a robot error the error, else ``None``."""
    if ep.outcome == "error":
        return ep.reason or None
    if ep.outcome != "terminated" or ep.reason not in STATE_ELEMENTS:
        return None
    if ep.task not in rules:
        from contact_skills.runtime import get_task

        rules[ep.task] = get_task(ep.task).termination.as_array()
    k = STATE_ELEMENTS.index(ep.reason)
    scale, unit = _UNITS[k]
    return f"{ep.reason} deviation > {scale * rules[ep.task][k]:g} {unit}"


# --- stiffness in contact ----------------------------------------------------------------------


def stiffness_in_contact(store: Store, results: Mapping[str, Any], *,
                         reads: _Reads | None = None) -> dict[str, Any]:
    """The stiffness in force (after the gain rate limiter) in contact and in free motion,
    ``policies`` (one entry per SAC checkpoint evaluated, over all its rows of
    :func:`analysed_rows`, with its ``policy_period`` in cycles or ``None``) and ``references``
    (the fixed and scheduled rows, one entry per task, method and basis count, over their
    offsets). Each entry: its label, ``offsets`` (m), ``episodes`` (successes and failures
    counted), ``without_arrays`` and ``stats`` per outcome (:data:`_OUTCOMES`) and state
    (:func:`_stats`). One entry's episodes are read at a time, so that what is held is one
    policy's cycles, not a whole run's; each failed one's :func:`_failure` is kept in ``reads``
    for :func:`failures_per_trial`."""
    reads = _Reads(store, analysed_rows(results)) if reads is None else reads
    out: dict[str, list[dict[str, Any]]] = {"policies": [], "references": []}
    for key, g in _stiffness_groups(reads).items():
        samples = _empty()
        for i in g.pop("ids"):
            _add(samples, reads.episode(i))
        g["offsets"] = sorted(o for o in g["offsets"] if o is not None)
        g["episodes"] = {name: samples[name]["episodes"] for name, _ in _OUTCOMES}
        g["without_arrays"] = samples["without_arrays"]
        g["stats"] = {name: {state: _stats(samples[name][state]) for state in _STATES}
                      for name, _ in _OUTCOMES}
        out["policies" if key[0] == "policy" else "references"].append(g)
    return out


def _stiffness_groups(reads: _Reads) -> dict[Any, dict[str, Any]]:
    """The entries of :func:`stiffness_in_contact` before their episodes are read: by policy
    (each episode's stored checkpoint) or by reference row (task, method, basis count), with
    the label, the offsets and the episode ids (each once, in the rows' order)."""
    groups: dict[Any, dict[str, Any]] = {}
    for _, row in reads.rows:
        task, method = row.get("task"), row.get("method")
        seeds = {s["checkpoint_id"]: s["train_seed"] for s in row.get("per_train_seed", ())}
        for i in map(int, row.get("episode_ids") or ()):
            policy = reads.heads[i][0]
            if policy is not None:
                key: Any = ("policy", policy)
                head = {"label": f"{task}, {method}, training seed {seeds.get(policy, '?')} "
                                 f"(policy {policy})",
                        "policy_id": policy, "train_seed": seeds.get(policy),
                        "policy_period": reads.period(policy)}
            else:
                key = ("reference", task, method, row.get("n_basis"))
                head = {"label": f"{task}, {method}, {row.get('n_basis', 0):,} basis"}
            g = groups.setdefault(key, {**head, "task": task, "method": method,
                                        "offsets": set(), "ids": {}})
            g["offsets"].add(row.get("offset_y"))
            g["ids"][i] = None
    return groups


def _empty() -> dict[str, Any]:
    return {"without_arrays": 0, **{name: {"episodes": 0, **{s: [] for s in _STATES}}
                                    for name, _ in _OUTCOMES}}


def cycle_weights(ep: StoredEpisode) -> NDArray[np.float64]:
    """Per stored cycle, the cycles it stands for: the spacing to the next stored one, and for
    the last the cycles left of the record (``n_cycles``; one, as the last cycle is always
    kept). A full-rate episode (no ``cycle`` array) counts each cycle once."""
    n = len(ep.arrays["K"])
    if "cycle" not in ep.arrays:
        return np.ones(n)
    cycles = np.asarray(ep.arrays["cycle"], dtype=np.int64)
    if not n:
        return np.zeros(0)
    end = max(int(ep.n_cycles or 0), int(cycles[-1]) + 1)
    return np.diff(np.append(cycles, end)).astype(np.float64)


def _add(samples: dict[str, Any], ep: StoredEpisode) -> None:
    """The episode's stiffness in force ``K`` at its stored cycles with their
    :func:`cycle_weights`, split by contact (``|F| >`` :data:`CONTACT_FORCE`), into its
    outcome's samples."""
    if "K" not in ep.arrays or "wrench" not in ep.arrays:
        samples["without_arrays"] += 1
        return
    K = np.asarray(ep.arrays["K"], dtype=np.float64)
    w = cycle_weights(ep)
    touching = np.linalg.norm(ep.arrays["wrench"][:, :3], axis=1) > CONTACT_FORCE
    mine = samples["successes" if ep.success else "failures"]
    mine["episodes"] += 1
    mine["contact"].append((K[touching], w[touching]))
    mine["free"].append((K[~touching], w[~touching]))


def weighted_percentiles(values: ArrayLike, weights: ArrayLike, q: Sequence[float]
                         ) -> NDArray[np.float64]:
    """Per column of ``values`` (n, m), each percentile of ``q`` with row ``i`` counted
    ``weights[i]`` times: for integer weights exactly ``np.percentile`` (its default linear
    interpolation) of the rows repeated that often, without repeating them. The values are
    sorted per column and the ``k``-th of the repeated sequence found on the cumulative
    weights; (len(q), m). Rows of weight zero are left out."""
    v = np.asarray(values, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    keep = w > 0
    v, w = v[keep], w[keep]
    if not len(v):
        raise ValueError("no values of positive weight")
    order = np.argsort(v, axis=0, kind="stable")
    ranked = np.take_along_axis(v, order, axis=0)
    cum = np.cumsum(w[order], axis=0)
    total = cum[-1, 0]
    h = (total - 1.0) * np.asarray(q, dtype=np.float64) / 100.0
    lo = np.floor(h)
    frac = h - lo
    hi = np.minimum(lo + 1.0, total - 1.0)
    out = np.empty((len(h), v.shape[1]))
    last = len(v) - 1  # a float total summed in another order may end a hair short
    for j in range(v.shape[1]):
        a = ranked[np.minimum(np.searchsorted(cum[:, j], lo, side="right"), last), j]
        b = ranked[np.minimum(np.searchsorted(cum[:, j], hi, side="right"), last), j]
        out[:, j] = a + frac * (b - a)
    return out


def _stats(parts: Sequence[tuple[NDArray[Any], NDArray[np.float64]]]) -> dict[str, Any] | None:
    """``cycles`` (the control cycles the stored ones stand for), ``stored`` (the stored
    cycles) and per axis (``K^p`` x, y, z then ``K^o``) each percentile of :data:`QUANTILES`
    (``p10``, ``p50``, ``p90``) over the pooled cycles, each weighted by the cycles it stands
    for; ``None`` for none."""
    if not parts or not sum(len(w) for _, w in parts):
        return None
    K = np.concatenate([k for k, _ in parts])
    w = np.concatenate([w for _, w in parts])
    q = weighted_percentiles(K, w, QUANTILES)
    return {"cycles": int(w.sum()), "stored": len(K),
            **{f"p{p:g}": [float(v) for v in row] for p, row in zip(QUANTILES, q, strict=True)}}


# --- the report's sections ---------------------------------------------------------------------


def section(results: Mapping[str, Any]) -> str:
    """The report's two sections, ``### Where and why trials fail`` and ``### Stiffness in
    contact``, from ``results["failure_analysis"]`` alone; a line saying what is missing for
    results written before the analysis existed."""
    fa = results.get("failure_analysis")
    if not fa:
        return ("### Where and why trials fail\n\n*No failure analysis in these results "
                "(written before reproduce analysed the stored episodes).*")
    return "\n\n".join([_failures_section(fa), _stiffness_section(fa)])


def _failures_section(fa: Mapping[str, Any]) -> str:
    conds = [c for c in fa.get("conditions", ()) if "missing" not in c]
    n = sum(c["n"] for c in conds)
    k = sum(len(c["failures"]) for c in conds)
    causes: Counter[str] = Counter()
    for c in conds:
        causes.update(c["by_cause"])
    head = (f"Every trial that did not succeed, read from its stored episode: per condition the "
            f"count of each cause (the stored outcome and reason, the task's verdict for a "
            f"trial that finished) and when the failures ended; {k} of the {n} trials of "
            f"{len(conds)} conditions failed"
            + (f"; the most common causes: {_cause_list(causes, 3)}." if causes else "."))
    lines = ["### Where and why trials fail", "", head, "",
             "| group | condition | trials | failures | by cause | ended at, median [range] (s) |",
             "|---|---|---:|---:|---|---|"]
    for c in fa.get("conditions", ()):
        if "missing" in c:
            lines.append(f"| {c['group']} | {c['label']} | - | - | not stored: {c['missing']} "
                         "| - |")
            continue
        t = c["failure_time"]
        when = "-" if t is None else f"{t['median']:.2f} [{t['min']:.2f}-{t['max']:.2f}]"
        lines.append(f"| {c['group']} | {c['label']} | {c['n']} | {len(c['failures'])} | "
                     f"{_cause_list(c['by_cause']) or 'none'} | {when} |")
    first = fa.get("first_failures", FIRST_FAILURES)
    listed = [c for c in conds if c["failures"]]
    if listed:
        lines += ["", f"The first {first} failing trials of each condition in its trial order "
                      "(all of them in `results.json`, `failure_analysis`); the phase is the "
                      "DMP's z (eq. 13) at the end, the force the largest |F| of the stored "
                      "cycles."]
    for c in listed:
        lines += ["", f"**{c['label']}** ({c['group']}): {len(c['failures'])} of {c['n']}"
                      + ("" if len(c["failures"]) <= first else f", the first {first}"), "",
                  _trial_table(c["failures"][:first])]
    return "\n".join(lines)


def _trial_table(failures: Iterable[Mapping[str, Any]]) -> str:
    lines = ["| demo seed | training seed | trial | cause | limit | task done | ended at (s) "
             "| phase z | peak force (N) | episode |",
             "|---:|---:|---:|---|---|---|---:|---:|---:|---:|"]
    for f in failures:
        cells = [_opt(f["demo_seed"]), _opt(f["train_seed"]), str(f["trial"]), f["cause"],
                 _opt(f["limit"]), _opt(f["task_done"]), _num(f["t_end"], ".3f"),
                 _num(f["phase"], ".3f"), _num(f["peak_force"], ".1f"), str(f["episode_id"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _stiffness_section(fa: Mapping[str, Any]) -> str:
    st = fa.get("stiffness")
    if not st:
        return "### Stiffness in contact\n\n*Not in these results.*"
    q = [f"p{p:g}" for p in fa.get("quantiles", QUANTILES)]
    if fa.get("weighting") == WEIGHTING:
        over = (f"over the whole of each evaluated episode, each stored cycle counted for the "
                f"control cycles it stands for (the spacing to the next stored one: "
                f"{fa['every']} between a compact episode's full-rate windows around the first "
                f"contact and before the end, one within them)")
    else:
        over = (f"over every {fa['every']}th cycle of each evaluated episode (these results "
                f"predate counting every stored cycle by the time it stands for)")
    head = (f"The stiffness in force, after the gain rate limiter (the stored K; the policy's "
            f"request itself is not stored), in contact (|F| > {fa['contact_force']:g} N on the "
            f"delivered wrench) and in free motion, {over}: the median "
            f"[{q[0][1:]}-{q[2][1:]} %] per axis, for each SAC policy ({len(st['policies'])}) "
            f"and for the fixed and scheduled rows ({len(st['references'])}) for reference, "
            f"successes and failures apart.")
    parts = ["### Stiffness in contact", "", head]
    if st["policies"] and fa.get("weighting") == WEIGHTING:
        parts += ["", _period_note(st["policies"], fa["every"])]
    for title, entries in (("SAC policy", st["policies"]),
                           ("fixed or scheduled row", st["references"])):
        parts += ["", _stiffness_table(title, entries, q) if entries
                  else f"No {title} was evaluated."]
    return "\n".join(parts)


def _period_note(policies: Sequence[Mapping[str, Any]], every: int) -> str:
    """Where a compact episode's stored cycles fall in each policy's step, per policy period:
    between the full-rate windows a stored cycle's K stands for the ``every`` cycles after it,
    so a ramp of the rate limiter between two of them counts at the first one's value; the
    bias is named where a policy's period is not :data:`DEFAULT_PERIOD`."""
    by = Counter(p.get("policy_period") for p in policies)
    cases = []
    for period, count in sorted(by.items(), key=lambda kv: (kv[0] is None, kv[0] or 0)):
        policies_ = f"{count} {'policy' if count == 1 else 'policies'}"
        if period is None:
            cases.append(f"{policies_} whose period the store does not give")
            continue
        g = math.gcd(period, every)
        at = ", ".join(str(c) for c in range(0, period, g))
        cases.append(f"{policies_} asking every {period} cycles ({1e3 / period:g} Hz): cycle"
                     f"{'s' if period // g > 1 else ''} {at} of each of its steps")
    text = (f"Between a compact episode's full-rate windows its stored cycles are {every} apart "
            f"and each stands for the {every} cycles from it to the next, so a ramp of the rate "
            f"limiter (at most {PAPER_LIMITS.max_step_p:g} N/m and "
            f"{PAPER_LIMITS.max_step_o:g} Nm/rad per cycle) between two of them counts at the "
            f"first one's value; those cycles fall at fixed points of a policy's step: "
            + "; ".join(cases) + ".")
    if any(p != DEFAULT_PERIOD for p in by):
        text += (f" At a period other than {DEFAULT_PERIOD} cycles they are other points of the "
                 f"step than at the paper's, so a difference between policy rates may be in "
                 f"part where K was sampled; full-rate episodes (a real robot's) count every "
                 f"cycle.")
    return text


def _stiffness_table(title: str, entries: Sequence[Mapping[str, Any]], q: Sequence[str]
                     ) -> str:
    """One line per entry and outcome that has trials: the control cycles in contact and free
    and ``K^p``, ``K^o`` there (:func:`_axes`); a line for the episodes stored without
    arrays."""
    lines = [f"| {title} | outcome | trials | cycles in contact / free | K^p in contact x, y, z "
             "(N/m) | K^p free | K^o in contact x, y, z (Nm/rad) | K^o free |",
             "|---|---|---:|---:|---|---|---|---|"]
    for e in entries:
        label = f"{e['label']}, offsets {_mm(e['offsets'])}"
        for name, _ in _OUTCOMES:
            s = e["stats"][name]
            if not e["episodes"][name]:
                continue
            cycles = " / ".join("0" if s[k] is None else f"{s[k]['cycles']:,}" for k in _STATES)
            cells = [_axes(s[state], axes, q) for axes in (slice(0, 3), slice(3, 6))
                     for state in _STATES]
            lines.append(f"| {label} | {name} | {e['episodes'][name]} | {cycles} | "
                         + " | ".join(cells) + " |")
        if e.get("without_arrays"):
            lines.append(f"| {label} | stored without arrays | {e['without_arrays']} | - | - | "
                         "- | - | - |")
    return "\n".join(lines)


def _axes(s: Mapping[str, Any] | None, axes: slice, q: Sequence[str]) -> str:
    """``"1,315 [900-1,600]; ..."`` per axis (the median alone where the range is one value),
    ``"-"`` without cycles."""
    if s is None:
        return "-"

    def num(v: float) -> str:
        return f"{v:,.0f}" if abs(v) >= 100 else f"{v:.3g}"

    return "; ".join(num(m) if a == b else f"{num(m)} [{num(a)}-{num(b)}]"
                     for a, m, b in zip(s[q[0]][axes], s[q[1]][axes], s[q[2]][axes],
                                        strict=True))


def _cause_list(causes: Mapping[str, int], top: int | None = None) -> str:
    """``"terminated: Fz (4); finished: off strip (1)"``, the most common first (ties in the
    order given), the first ``top``."""
    items = sorted(causes.items(), key=lambda kv: -kv[1])[:top]
    return "; ".join(f"{k} ({v})" for k, v in items)


def _mm(offsets: Sequence[float]) -> str:
    return ", ".join(f"{1e3 * o:g}" for o in offsets) + " mm"


def _opt(v: Any) -> str:
    return "-" if v is None else "yes" if v is True else "no" if v is False else str(v)


def _num(v: float | None, fmt: str) -> str:
    return "not stored" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:{fmt}}"
