"""Where and why trials fail, and what stiffness the policies command in contact: two report
sections computed from the stored episodes, never written by hand.

:func:`failure_analysis` is the stage of
:func:`~contact_skills.experiments.reproduction.reproduce` that fills
``results["failure_analysis"]`` once the evaluation stages have run. It reads only the store,
through the rows' ``episode_ids`` (:func:`~contact_skills.experiments.rows.aggregate`), so a
resumed ``reproduce`` on a finished store makes it again without running a trial. Two parts:

- :func:`failures_per_trial`: per condition (each of Table I's rows, each SAC evaluation row,
  each baseline's test row; :func:`analysed_rows`), every trial that did not succeed (its
  demonstration and training seed, trial, outcome, the stored cause, the time it ended, the
  DMP's phase then, the peak contact force, and for a termination the limit that fired), and
  per condition the counts by cause and the spread of the failure times;
- :func:`stiffness_in_contact`: per SAC policy (each training seed's evaluated checkpoint), and
  per fixed or scheduled row for reference, the commanded ``K^p`` and ``K^o`` per axis in
  contact and in free motion (:data:`~contact_skills.storage.persistence.CONTACT_FORCE`),
  median and 10-90 % range, for successes and failures apart.

:func:`section` renders both from the results alone (what an older results file lacks, it says
is missing), so :mod:`.report` writes it without the store.

What a stored episode holds decides what can be said: a compact episode
(:func:`~contact_skills.storage.persistence.compact_cycles`) keeps every
:data:`~contact_skills.storage.persistence.DECIMATION`-th cycle plus full-rate windows around the
first contact and before the end. The end time is its last cycle (always kept). The peak force
is over the kept cycles, so a spike between two kept cycles away from those windows is missed.
The stiffness statistics use only the cycles every episode keeps at the same spacing (the
decimated ones), so the full-rate windows do not outweigh the rest of the episode. The DMP's
phase is not stored per cycle; it follows from the end time and the stored DMP's ``tau``,
``alpha_z`` and duration (eq. 13, held after the movement's end as the rollout holds it).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from contact_skills.dmp.basis import phase
from contact_skills.runtime.episode import failure_label
from contact_skills.runtime.execution import STATE_ELEMENTS
from contact_skills.storage.persistence import CONTACT_FORCE, DECIMATION

if TYPE_CHECKING:
    from contact_skills.storage.store import Store, StoredEpisode

__all__ = ["FIRST_FAILURES", "QUANTILES", "analysed_rows", "failure_analysis",
           "failures_per_trial", "section", "stiffness_in_contact"]

FIRST_FAILURES = 10
"""Failing trials the report lists per condition (the first in the row's trial order);
``results.json`` keeps every one. Ten show whether a condition fails one way or several while a
report of some seventy conditions stays readable."""

QUANTILES = (10.0, 50.0, 90.0)
"""Percentiles of a stiffness distribution: the median and the 10-90 % range (the central 80 %
of the cycles: the level a policy holds, without its brief excursions)."""

_GROUPS = ("Table I", "SAC evaluations", "baselines' test rows")
_UNITS = ((1e3, "mm"),) * 3 + ((1.0, "rad"),) + ((1.0, "N"),) * 3 + ((1.0, "Nm"),) * 3
"""(scale, unit) of each state element's threshold as the report gives it, in
:data:`~contact_skills.runtime.execution.STATE_ELEMENTS` order."""
_OUTCOMES = (("successes", True), ("failures", False))


def analysed_rows(results: Mapping[str, Any]) -> list[tuple[str, Mapping[str, Any]]]:
    """The rows the analysis covers, each once, with its group (:data:`_GROUPS`): Table I's
    (the peg's basis counts, the strip's fixed stiffnesses and SAC at 0 and 1 mm), every SAC
    evaluation row (SAC and its variants on the peg, and in the strip's offset sweep), and the
    baselines' test rows. A row that holds the same episodes as one before it (the offset sweep
    reuses Table I's conditions) is left out."""
    sac = results.get("sac") or {}
    peg_sac = sac.get("peg") or {}
    sweep = [r for r in results.get("offset_sweep") or () if r.get("per_train_seed")]
    baselines = [r for b in (results.get("baselines") or {}).values() for r in b.get("rows", ())]
    groups = ((_GROUPS[0], [*(results.get("peg") or ()), *(results.get("strip") or ()),
                            *sac.get("evaluations", ())]),
              (_GROUPS[1], [*peg_sac.get("evaluations", ()), *peg_sac.get("variant_rows", ()),
                            *sweep]),
              (_GROUPS[2], baselines))
    seen, out = set(), []
    for group, rows in groups:
        for r in rows:
            key = (r.get("task"), r.get("condition"), tuple(r.get("episode_ids") or ()))
            if key not in seen:
                seen.add(key)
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
    :func:`stiffness_in_contact`."""
    return {"contact_force": CONTACT_FORCE, "every": DECIMATION, "quantiles": list(QUANTILES),
            "first_failures": FIRST_FAILURES,
            "conditions": failures_per_trial(store, results),
            "stiffness": stiffness_in_contact(store, results)}


# --- failures per trial ------------------------------------------------------------------------


def failures_per_trial(store: Store, results: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Per row of :func:`analysed_rows`: its label and group, ``n`` (its trials), ``failures``
    (every trial that did not succeed, in the row's trial order: :func:`_failure`), ``by_cause``
    (cause -> count, most common first) and ``failure_time`` (median, min, max of the end times,
    s; ``None`` without a failure with arrays). A row without ``episode_ids`` says so in
    ``missing``."""
    phases: dict[int, dict[str, Any]] = {}
    rules: dict[str, NDArray[np.float64]] = {}
    out = []
    for group, row in analysed_rows(results):
        entry: dict[str, Any] = {"group": group, "label": row_label(row),
                                 "task": row.get("task"), "method": row.get("method"),
                                 "n_basis": row.get("n_basis"), "offset_y": row.get("offset_y")}
        ids = row.get("episode_ids")
        if ids is None:
            out.append({**entry, "missing": "episode_ids (results written before rows kept "
                                            "them)"})
            continue
        demo_of = {i: d["demo_seed"] for d in row.get("per_demo", ())
                   for i in d.get("episode_ids", ())}
        seed_of = {s["checkpoint_id"]: s["train_seed"] for s in row.get("per_train_seed", ())}
        failures = []
        for i in ids:
            head = store.get_episode(int(i), with_arrays=False)
            if head.success:
                continue
            ep = store.get_episode(int(i))
            failures.append({"demo_seed": demo_of.get(i),
                             "train_seed": seed_of.get(ep.policy_id),
                             **_failure(store, ep, phases, rules)})
        times = [f["t_end"] for f in failures if f["t_end"] is not None]
        causes = Counter(f["cause"] for f in failures)
        out.append({**entry, "n": len(ids), "failures": failures,
                    "by_cause": dict(causes.most_common()),
                    "failure_time": None if not times else {
                        "median": float(np.median(times)), "min": float(min(times)),
                        "max": float(max(times))}})
    return out


def _failure(store: Store, ep: StoredEpisode, phases: dict[int, dict[str, Any]],
             rules: dict[str, NDArray[np.float64]]) -> dict[str, Any]:
    """One failed trial: ``episode_id``, ``trial``, ``policy_id``, ``outcome``, ``reason`` (as
    stored), ``cause`` (:func:`~contact_skills.runtime.episode.failure_label`, the task's verdict
    for a finished one), ``limit`` (a termination's element and threshold, a robot error's name,
    else ``None``), ``task_done``, ``t_end`` (s), ``phase`` (the DMP's ``z`` then) and
    ``peak_force`` (the largest ``|F|`` of the kept cycles, N); the last three ``None`` for an
    episode stored without arrays. ``phases`` and ``rules`` keep each DMP's phase parameters
    and each task's termination thresholds across calls."""
    verdict = ep.metadata.get("verdict")
    t_end = z = peak = None
    if "t" in ep.arrays and len(ep.arrays["t"]):
        t_end = float(ep.arrays["t"][-1])
        peak = float(np.linalg.norm(ep.arrays["wrench"][:, :3], axis=1).max())
        if ep.dmp_id not in phases:
            phases[ep.dmp_id] = store.dmp_info(ep.dmp_id)["params"]
        z = _phase_at(t_end, phases[ep.dmp_id])
    return {"episode_id": ep.id, "trial": ep.trial, "policy_id": ep.policy_id,
            "outcome": ep.outcome, "reason": ep.reason,
            "cause": failure_label(ep.outcome, ep.reason or None, False, verdict),
            "limit": _limit(ep, rules), "task_done": ep.metadata.get("info", {}).get("task_done"),
            "t_end": t_end, "phase": z, "peak_force": peak}


def _phase_at(t: float, params: Mapping[str, Any]) -> float | None:
    """The DMP's phase ``z`` at time ``t`` (eq. 13), held at its value at the movement's end
    after it, as :meth:`~contact_skills.dmp.contact.ContactDMP.rollout` holds it; ``None`` for
    a DMP stored without ``tau``, ``alpha_z`` or ``duration``."""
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


def stiffness_in_contact(store: Store, results: Mapping[str, Any]) -> dict[str, Any]:
    """The commanded stiffness in contact and in free motion, ``policies`` (one entry per SAC
    checkpoint evaluated, over all its rows of :func:`analysed_rows`) and ``references`` (the
    fixed and scheduled rows, one entry per task, method and basis count, over their offsets).
    Each entry: its label, ``offsets`` (m), ``episodes`` (successes and failures counted),
    ``without_arrays`` and ``stats`` per outcome (:data:`_OUTCOMES`) and state
    (:func:`_stats`). One entry's episodes are read at a time, so that what is held is one
    policy's cycles, not a whole run's."""
    out: dict[str, list[dict[str, Any]]] = {"policies": [], "references": []}
    for key, g in _stiffness_groups(store, results).items():
        samples = _empty()
        for i in g.pop("ids"):
            _add(samples, store.get_episode(i))
        g["offsets"] = sorted(o for o in g["offsets"] if o is not None)
        g["episodes"] = {name: samples[name]["episodes"] for name, _ in _OUTCOMES}
        g["without_arrays"] = samples["without_arrays"]
        g["stats"] = {name: {state: _stats(samples[name][state]) for state in ("contact", "free")}
                      for name, _ in _OUTCOMES}
        out["policies" if key[0] == "policy" else "references"].append(g)
    return out


def _stiffness_groups(store: Store, results: Mapping[str, Any]) -> dict[Any, dict[str, Any]]:
    """The entries of :func:`stiffness_in_contact` before their episodes are read: by policy
    (each episode's stored checkpoint) or by reference row (task, method, basis count), with
    the label, the offsets and the episode ids (each once, in the rows' order)."""
    groups: dict[Any, dict[str, Any]] = {}
    for _, row in analysed_rows(results):
        task, method = row.get("task"), row.get("method")
        seeds = {s["checkpoint_id"]: s["train_seed"] for s in row.get("per_train_seed", ())}
        for i in row.get("episode_ids") or ():
            policy = store.get_episode(int(i), with_arrays=False).policy_id
            if policy is not None:
                key: Any = ("policy", policy)
                head = {"label": f"{task}, {method}, training seed {seeds.get(policy, '?')} "
                                 f"(policy {policy})",
                        "policy_id": policy, "train_seed": seeds.get(policy)}
            else:
                key = ("reference", task, method, row.get("n_basis"))
                head = {"label": f"{task}, {method}, {row.get('n_basis', 0):,} basis"}
            g = groups.setdefault(key, {**head, "task": task, "method": method,
                                        "offsets": set(), "ids": {}})
            g["offsets"].add(row.get("offset_y"))
            g["ids"][int(i)] = None
    return groups


def _empty() -> dict[str, Any]:
    return {"without_arrays": 0, **{name: {"episodes": 0, "contact": [], "free": []}
                                    for name, _ in _OUTCOMES}}


def _add(samples: dict[str, Any], ep: StoredEpisode) -> None:
    """The episode's commanded ``K`` at its evenly spaced cycles (every :data:`DECIMATION`-th of
    the full record, which a compact episode keeps and a full-rate one has), split by contact
    (``|F| >`` :data:`CONTACT_FORCE`), into its outcome's samples."""
    if "K" not in ep.arrays or "wrench" not in ep.arrays:
        samples["without_arrays"] += 1
        return
    K, wrench = ep.arrays["K"], ep.arrays["wrench"]
    cycles = ep.arrays.get("cycle", np.arange(len(K)))
    even = np.asarray(cycles) % DECIMATION == 0
    touching = np.linalg.norm(wrench[:, :3], axis=1) > CONTACT_FORCE
    mine = samples["successes" if ep.success else "failures"]
    mine["episodes"] += 1
    mine["contact"].append(K[even & touching])
    mine["free"].append(K[even & ~touching])


def _stats(parts: Sequence[NDArray[Any]]) -> dict[str, Any] | None:
    """``cycles`` and per axis (``K^p`` x, y, z then ``K^o``) each percentile of
    :data:`QUANTILES` (``p10``, ``p50``, ``p90``) over the pooled cycles; ``None`` for none."""
    K = np.concatenate(list(parts)) if parts else np.zeros((0, 6))
    if not len(K):
        return None
    q = np.percentile(K.astype(np.float64), QUANTILES, axis=0)
    return {"cycles": len(K), **{f"p{p:g}": [float(v) for v in row]
                                 for p, row in zip(QUANTILES, q, strict=True)}}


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
    head = (f"The stiffness commanded in contact (|F| > {fa['contact_force']:g} N on the "
            f"delivered wrench) and in free motion, over every {fa['every']}th cycle of each "
            f"evaluated episode: the median [{q[0][1:]}-{q[2][1:]} %] per axis, for each SAC "
            f"policy ({len(st['policies'])}) and for the fixed and scheduled rows "
            f"({len(st['references'])}) for reference, successes and failures apart.")
    parts = ["### Stiffness in contact", "", head]
    for title, entries in (("SAC policy", st["policies"]),
                           ("fixed or scheduled row", st["references"])):
        parts += ["", _stiffness_table(title, entries, q) if entries
                  else f"No {title} was evaluated."]
    return "\n".join(parts)


def _stiffness_table(title: str, entries: Sequence[Mapping[str, Any]], q: Sequence[str]
                     ) -> str:
    """One line per entry and outcome that has trials: the cycles counted and ``K^p``, ``K^o``
    in contact and free (:func:`_axes`); a line for the episodes stored without arrays."""
    lines = [f"| {title} | outcome | trials | cycles in contact / free | K^p in contact x, y, z "
             "(N/m) | K^p free | K^o in contact x, y, z (Nm/rad) | K^o free |",
             "|---|---|---:|---:|---|---|---|---|"]
    for e in entries:
        label = f"{e['label']}, offsets {_mm(e['offsets'])}"
        for name, _ in _OUTCOMES:
            s = e["stats"][name]
            if not e["episodes"][name]:
                continue
            cycles = " / ".join("0" if s[k] is None else f"{s[k]['cycles']:,}"
                                for k in ("contact", "free"))
            cells = [_axes(s[state], axes, q) for axes in (slice(0, 3), slice(3, 6))
                     for state in ("contact", "free")]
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
